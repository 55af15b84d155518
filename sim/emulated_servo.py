"""One emulated Dynamixel X-series servo: its control table and its shaft, no I/O.

Data form: an `EmulatedServo` is one servo's control table, a ``bytearray`` laid out as the model's
``controller.dynamixel.tables.CONTROL_TABLES`` entry says (little-endian, signed items in two's
complement; `sim.servo_table`), plus its shaft state in floats (position in ticks, velocity in
ticks/s). ``read_bytes`` / ``write_bytes`` are what instructions do, checked as a servo checks them
(`sim.servo_emulator` lists the status errors); its motion profile is `sim.servo_profile`'s
`MotorProfile`. `goal_limits` are the limits a goal item must lie in, from the servo's limit items.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping

from controller.dynamixel import protocol
from controller.dynamixel.protocol import ALERT_BIT, MAX_ID, FactoryResetOption, StatusError
from controller.dynamixel.tables import (BAUD_RATE_BY_CODE, CONTROL_TABLES, DEFAULTS, FACTORY_RESET_KEEPS,
                                         MOVING_STATUS_PROFILE_SHIFT, OPERATING_MODES, RETURN_DELAY_UNIT_US,
                                         HardwareError, Item, MovingStatus, OperatingMode, Register)
from kinematics.servos import SERVO_MODELS, ServoModel

from sim.servo_profile import POSITION_MODES, MotorProfile, velocity_unit_ticks_s
from sim.servo_table import (BOUNDS, FIRMWARE_VERSION, IDENTITY_ITEMS, LIMIT_INPUTS, MODEL_INFORMATION, PUBLISH_INPUTS,
                             PUBLISHED, PUBLISHED_ITEMS, ROOM_TEMPERATURE_C, Refused, Slot, cached_value_range, clamp,
                             codecs, encode, gather, layout, packers, scatter, write_plan)

__all__ = ["EXTENDED_POSITION_LIMIT_TICKS", "EmulatedServo", "goal_limits", "identity_epoch"]

# Extended Position / Current-based Position modes: Goal Position range (e-manual, Goal Position).
EXTENDED_POSITION_LIMIT_TICKS = 1_048_575
# Enum members the per-servo paths use, looked up once: reading ``Item.X`` off the class costs
# about 0.1 us on Python 3.11, and a 32-servo tick would make hundreds of such lookups.
_TORQUE_ENABLE, _GOAL_POSITION, _OPERATING_MODE = Item.TORQUE_ENABLE, Item.GOAL_POSITION, Item.OPERATING_MODE
_MIN_POSITION_LIMIT, _MAX_POSITION_LIMIT = Item.MIN_POSITION_LIMIT, Item.MAX_POSITION_LIMIT
_PROFILE_VELOCITY, _PROFILE_ACCELERATION = Item.PROFILE_VELOCITY, Item.PROFILE_ACCELERATION
_HOMING_OFFSET, _TEMPERATURE_LIMIT = Item.HOMING_OFFSET, Item.TEMPERATURE_LIMIT
_PRESENT_POSITION = Item.PRESENT_POSITION
_REALTIME_TICK, _HARDWARE_ERROR_STATUS = Item.REALTIME_TICK, Item.HARDWARE_ERROR_STATUS
_STATUS_RETURN_LEVEL, _RETURN_DELAY_TIME = Item.STATUS_RETURN_LEVEL, Item.RETURN_DELAY_TIME
_POSITION_MODE = int(OperatingMode.POSITION)
_IN_POSITION = int(MovingStatus.IN_POSITION)
_PROFILE_ONGOING = int(MovingStatus.PROFILE_ONGOING)

_GOAL_LIMIT_ITEMS = {Item.GOAL_VELOCITY: Item.VELOCITY_LIMIT, Item.GOAL_CURRENT: Item.CURRENT_LIMIT,
                     Item.GOAL_PWM: Item.PWM_LIMIT}


def goal_limits(servo: EmulatedServo, item: Item) -> tuple[int, int] | None:
    """Raw (min, max) a goal item must lie in, from the servo's limit items; None: no limit.

    Outside is a DATA_LIMIT error (e-manual: Goal Position in position mode lies within
    Min/Max Position Limit; Goal Velocity, Goal Current, Goal PWM within their limits).
    """
    if item is _GOAL_POSITION:
        address, codec, order = servo._position_limit_items  # Operating Mode, Min and Max Position Limit
        mode, lo, hi = order(codec.unpack_from(servo._table, address))
        if mode == _POSITION_MODE:
            return lo, hi
        return -EXTENDED_POSITION_LIMIT_TICKS, EXTENDED_POSITION_LIMIT_TICKS
    limit_item = _GOAL_LIMIT_ITEMS.get(item)
    if limit_item is None or limit_item not in servo.registers:
        return None
    limit = servo.read(limit_item)
    return -limit, limit


_identity_epoch = 0  # bumped whenever any servo's ID, baud rate, protocol or connection may have changed


def identity_changed() -> None:
    """Some servo's ID, baud rate, protocol or connection may have changed."""
    global _identity_epoch
    _identity_epoch += 1


def identity_epoch() -> int:
    """A count that changes whenever any servo's ID, baud rate, protocol or connection may have: a bank
    works out again who hears the host only then (`sim.servo_emulator.ServoBank`)."""
    return _identity_epoch


# --- One servo -------------------------------------------------------------------------------------------
class EmulatedServo(MotorProfile):
    """One X-series servo: its control table and its shaft.

    id : the ID it starts with (written into the table after the factory defaults).
    model : a `kinematics.servos.SERVO_MODELS` name.
    position_ticks : where the horn stands at power-on (default: the middle of one turn).

    ``read(item)`` / ``write(item, value)`` reach the table directly, as a test or a person
    with a debugger would: no access, lock, range or limit checks (but the same side effects
    a bus write has). ``read_bytes`` / ``write_bytes`` are what instructions use and raise
    `Refused` with the status error a servo answers. ``control`` is the table itself; change
    it through these, not in place.

    Present values (Present Position, Velocity, Current, Moving, ...) are derived from the shaft
    state when the table is next looked at, not at every motion step or write: a bank of servos
    moving every millisecond costs a float update each until the host reads them.
    """

    def __init__(self, id: int, model: str, *, position_ticks: float | None = None):
        if model not in CONTROL_TABLES:
            raise ValueError(f"unknown servo model {model!r}; known: {', '.join(CONTROL_TABLES)}")
        if not 0 <= id <= MAX_ID:
            raise ValueError(f"servo id {id} is out of range; use 0..{MAX_ID}")
        self.model_name = model
        self.model: ServoModel = SERVO_MODELS[model]
        self.registers: dict[Item, Register] = CONTROL_TABLES[model]
        self._owner, self._indirect_defaults = layout(model)
        self._codecs = codecs(model)
        self._published: tuple | None = None
        self._stale = False  # the shaft state changed since the present values were written
        self._limits_memo: tuple[tuple, tuple[float, float]] | None = None  # (what they depend on, limits)
        self._limit_inputs_at, self._limit_inputs, _ = gather(model, LIMIT_INPUTS)
        self._tick = self._codecs.get(Item.REALTIME_TICK)
        self._velocity_unit = velocity_unit_ticks_s(self.model)
        self._inputs_at, self._inputs, self._inputs_order = gather(model, PUBLISH_INPUTS)
        self._present_runs = scatter(model, PUBLISHED)
        self._present_packers = packers(self._present_runs)
        self._motion_items = gather(model, (_TORQUE_ENABLE, _GOAL_POSITION, _OPERATING_MODE))
        self._reply_items = gather(model, (_STATUS_RETURN_LEVEL, _HARDWARE_ERROR_STATUS))
        position = self.registers[_PRESENT_POSITION]
        self._present_position = (position.address, position.address + position.size_bytes,
                                  self._codecs[_PRESENT_POSITION][1])
        self._position_limit_items = gather(model, (_OPERATING_MODE, _MIN_POSITION_LIMIT, _MAX_POSITION_LIMIT))
        self._table = bytearray(len(self._owner))
        self._connected = True
        identity_changed()
        self.position_ticks = float(position_ticks if position_ticks is not None
                                    else self.model.resolution_ticks // 2)
        self.velocity_ticks_s = 0.0
        self.current = 0
        self.temperature_c = float(ROOM_TEMPERATURE_C)
        self.input_voltage_v = self.model.voltage_v
        self._registered: tuple[int, bytes] | None = None
        self._shutdown = False  # torque shut down by a hardware error until reboot
        self._tick_ms = 0.0
        self._plan: tuple[float, float] | None = None  # time-based profile: (v, a) for the current goal
        self._backup: bytes | None = None
        self.factory_reset(FactoryResetOption.ALL)
        self.write(Item.ID, id)

    def __repr__(self) -> str:
        return f"EmulatedServo(id={self.id}, model={self.model_name!r}, position_ticks={self.position_ticks:.1f})"

    # --- direct table access --------------------------------------------------------------------
    @property
    def control(self) -> bytearray:
        """The control table (the model's layout), present values up to date."""
        if self._stale:
            self._materialise()
        return self._table

    @property
    def connected(self) -> bool:
        """False: unplugged, hears and says nothing."""
        return self._connected

    @connected.setter
    def connected(self, value: bool) -> None:
        self._connected = bool(value)
        identity_changed()

    @property
    def id(self) -> int:
        return self._table[self.registers[Item.ID].address]

    def register(self, item: Item) -> Register:
        try:
            return self.registers[item]
        except KeyError:
            raise KeyError(f"{self.model_name} has no {item.value} item") from None

    def read(self, item: Item) -> int:
        """The raw value of ``item`` (signed items decoded)."""
        if self._stale and item in PUBLISHED_ITEMS:
            self._materialise()
        if item is _REALTIME_TICK:
            self._put(item, int(self._tick_ms))
        try:
            address, codec = self._codecs[item]
        except KeyError:
            self.register(item)
            raise
        return codec.unpack_from(self._table, address)[0]

    def write(self, item: Item, value: int) -> None:
        """Set ``item`` directly (no checks but that the value fits its size), with side effects."""
        reg = self.register(item)
        data = encode(reg, int(value), item)
        if self._stale:  # a present value written by hand overrides the one pending
            self._materialise()
        old = {item: self.read(item)}
        self._table[reg.address: reg.address + reg.size_bytes] = data
        self._after_write(old)

    def _put(self, item: Item, value: int) -> None:
        # Internal: store a value, clamped to what the register holds; no side effects.
        entry = self._codecs.get(item)
        if entry is None:
            return
        address, codec = entry
        lo, hi = BOUNDS[codec.format]
        codec.pack_into(self._table, address, min(max(int(value), lo), hi))
        if item in IDENTITY_ITEMS:
            identity_changed()

    @property
    def torque_on(self) -> bool:
        return bool(self.read(_TORQUE_ENABLE))

    @property
    def hardware_error(self) -> int:
        return self.read(_HARDWARE_ERROR_STATUS)

    @property
    def baud_bps(self) -> int | None:
        return BAUD_RATE_BY_CODE.get(self.read(Item.BAUD_RATE))

    @property
    def return_delay_s(self) -> float:
        return self.read(_RETURN_DELAY_TIME) * RETURN_DELAY_UNIT_US * 1e-6

    @property
    def status_return_level(self) -> int:
        return self.read(_STATUS_RETURN_LEVEL)

    @property
    def registered(self) -> tuple[int, bytes] | None:
        """The Reg Write waiting for Action: (address, data), or None."""
        return self._registered

    # --- bus access (what instructions do) ------------------------------------------------------------
    def read_bytes(self, address: int, length: int) -> bytes:
        """Bytes ``address .. address + length - 1`` (gaps read 0); Refused(ACCESS) past the end."""
        table = self._table
        if length < 1:
            raise Refused(f"read of {length} bytes", StatusError.DATA_LENGTH)
        if address + length > len(table):
            raise Refused(f"read of {address}..{address + length - 1} runs past the end of the "
                          f"{self.model_name} table ({len(table)} bytes)", StatusError.ACCESS)
        if self._stale:
            at, end, codec = self._present_position
            if at <= address and address + length <= end:
                self._put_present_position(at, codec)  # all a host's position read can see
            else:
                self._materialise()
        if self._tick is not None:  # kept as a float in 0..32767.x; written when read
            self._tick[1].pack_into(table, self._tick[0], int(self._tick_ms))
        return bytes(table[address: address + length])

    def _put_present_position(self, address: int, codec: struct.Struct) -> None:
        # Present Position alone, which depends on nothing but the shaft; the other present
        # values stay pending, and the next full `_materialise` writes every one again.
        try:
            codec.pack_into(self._table, address, round(self.position_ticks))
        except struct.error:
            codec.pack_into(self._table, address, clamp(round(self.position_ticks), codec.format[1:]))
        self._published = None

    def check_write(self, address: int, data: bytes) -> list[tuple[Slot, int]]:
        """The (slot, new value) pairs a write would set; raises `Refused` as the servo would."""
        covered, refusal = write_plan(self.model_name, address, len(data))
        if refusal is not None:
            raise Refused(*refusal)
        changes = []
        for slot, at, size, signed in covered:
            value = int.from_bytes(data[at: at + size], "little", signed=signed)
            changes.append((slot, value))
        for slot, value in changes:
            self._check_value(slot, value)
        return changes

    def _check_value(self, slot: Slot, value: int) -> None:
        reg, item = slot.register, slot.item
        if reg.access != "RW":
            raise Refused(f"{item.value if item else f'address {slot.start}'} is read-only", StatusError.ACCESS)
        if reg.area == "EEPROM" and self.torque_on:
            raise Refused(f"{item.value if item else f'address {slot.start}'} is in EEPROM, which is locked "
                          "while torque is on", StatusError.ACCESS)
        if item is None:
            return
        if item is _OPERATING_MODE:
            if value not in OPERATING_MODES[self.model_name]:
                raise Refused(f"operating mode {value} is not one of the {self.model_name}'s", StatusError.DATA_RANGE)
            return
        bounds = cached_value_range(self.model_name, item)
        if bounds is not None and not bounds[0] <= value <= bounds[1]:
            raise Refused(f"{item.value} {value} is outside {bounds[0]}..{bounds[1]}", StatusError.DATA_RANGE)
        limits = goal_limits(self, item)
        if limits is not None and not limits[0] <= value <= limits[1]:
            raise Refused(f"{item.value} {value} is outside its limits {limits[0]}..{limits[1]}",
                          StatusError.DATA_LIMIT)

    def write_bytes(self, address: int, data: bytes) -> None:
        """Write as a Write instruction does: all checked first, then applied."""
        changes = self.check_write(address, bytes(data))
        old = {}
        for slot, _ in changes:
            if slot.item is not None:
                old[slot.item] = self.read(slot.item)
        self._table[address: address + len(data)] = data
        self._after_write(old)

    def register_write(self, address: int, data: bytes) -> None:
        """Reg Write: check now, apply on `action`."""
        self.check_write(address, bytes(data))
        self._registered = (address, bytes(data))
        self._put(Item.REGISTERED_INSTRUCTION, 1)

    def action(self) -> None:
        """Apply the registered write; Refused(INSTRUCTION) when none is registered."""
        if self._registered is None:
            raise Refused("action without a registered instruction", StatusError.INSTRUCTION)
        address, data = self._registered
        self._registered = None
        self._put(Item.REGISTERED_INSTRUCTION, 0)
        self.write_bytes(address, data)

    def _after_write(self, old: Mapping[Item, int]) -> None:
        # Side effects of items just written; old : their values before.
        if _HOMING_OFFSET in old:
            self.position_ticks += self.read(_HOMING_OFFSET) - old[_HOMING_OFFSET]
        if _PRESENT_POSITION in old:
            self.position_ticks = float(self.read(_PRESENT_POSITION))
        if _TORQUE_ENABLE in old:
            on = self.read(_TORQUE_ENABLE)
            if on and self._shutdown:
                self._put(_TORQUE_ENABLE, 0)  # shut down by a hardware error: only a reboot helps
            elif on and not old[_TORQUE_ENABLE]:
                self._put(_GOAL_POSITION, round(self.position_ticks))
                self._plan = None
            if not self.read(_TORQUE_ENABLE):
                self.velocity_ticks_s = 0.0
        if _GOAL_POSITION in old or _PROFILE_VELOCITY in old or _PROFILE_ACCELERATION in old:
            self._plan_time_based()
        if _TEMPERATURE_LIMIT in old:
            self._check_temperature()
        if not IDENTITY_ITEMS.isdisjoint(old):
            identity_changed()
        self._publish()

    # --- state from outside (motion, tests, faults) --------------------------------------------------
    def set_state(self, position_ticks: float, velocity_ticks_s: float = 0.0, current: int | None = None) -> None:
        """Where the shaft is now (a Motion's output, or a hand turning the horn)."""
        self.position_ticks = float(position_ticks)
        self.velocity_ticks_s = float(velocity_ticks_s)
        if current is not None:
            self.current = int(current)
        self._publish()

    def set_present_position_ticks(self, ticks: float) -> None:
        """Turn the horn to ``ticks`` (by hand, torque on or off)."""
        self.set_state(ticks, 0.0)

    def raise_hardware_error(self, bits: int) -> None:
        """Set Hardware Error Status bits; those also in Shutdown turn torque off until reboot."""
        bits = int(HardwareError(bits))
        self._put(Item.HARDWARE_ERROR_STATUS, self.hardware_error | bits)
        if bits & self.read(Item.SHUTDOWN):
            self._shutdown = True
            self._put(Item.TORQUE_ENABLE, 0)
            self.velocity_ticks_s = 0.0
            self._publish()

    def heat(self, temperature_c: float) -> None:
        """Set the servo's temperature; above Temperature Limit it latches the overheating error."""
        self.temperature_c = float(temperature_c)
        self._check_temperature()
        self._publish()

    def _check_temperature(self) -> None:
        too_hot = self.temperature_c > self.read(Item.TEMPERATURE_LIMIT)
        if too_hot and not self.hardware_error & HardwareError.OVERHEATING:
            self.raise_hardware_error(HardwareError.OVERHEATING)

    # --- power, reboot, reset -------------------------------------------------------------------------
    def reboot(self) -> None:
        """Power cycle: RAM back to its defaults (torque off, errors cleared), EEPROM kept, horn where it is."""
        defaults = DEFAULTS[self.model_name]
        for item, reg in self.registers.items():
            if reg.area == "RAM" and item in defaults:
                self._put(item, defaults[item])
        for a, slot in enumerate(self._owner):
            if slot is not None and slot.item is None and slot.register.area == "RAM":
                self._table[a] = 0
        self._put(Item.GOAL_POSITION, round(self.position_ticks))
        self._put(Item.GOAL_PWM, self.read(Item.PWM_LIMIT))
        if Item.CURRENT_LIMIT in self.registers:
            self._put(Item.GOAL_CURRENT, self.read(Item.CURRENT_LIMIT))
        self._put(Item.GOAL_VELOCITY, 0)
        self._registered = None
        self._shutdown = False
        self._plan = None
        self._tick_ms = 0.0
        self.velocity_ticks_s = 0.0
        self.current = 0
        self._check_temperature()
        self._publish()

    def factory_reset(self, option: FactoryResetOption | int) -> None:
        """EEPROM back to the factory defaults but the items FACTORY_RESET_KEEPS[option]; then reboot."""
        option = FactoryResetOption(option)
        keep = FACTORY_RESET_KEEPS[option]
        defaults = DEFAULTS[self.model_name]
        kept = {item: self.read(item) for item in keep}
        for item, reg in self.registers.items():
            if reg.area == "EEPROM" and item in defaults and item not in keep:
                self._put(item, defaults[item])
        for address, value in self._indirect_defaults.items():
            self._table[address: address + 2] = value.to_bytes(2, "little")
        for item, value in kept.items():
            self._put(item, value)
        self._put(Item.MODEL_NUMBER, self.model.model_number)
        self._put(Item.MODEL_INFORMATION, MODEL_INFORMATION)
        self._put(Item.FIRMWARE_VERSION, FIRMWARE_VERSION)
        self._put(Item.TORQUE_ENABLE, 0)
        self.reboot()

    def clear_multi_turn(self) -> None:
        """Clear instruction: Present Position back within one turn; Refused(RESULT_FAIL) while moving."""
        if self.read(Item.MOVING):
            raise Refused("clear while moving", StatusError.RESULT_FAIL)
        self.position_ticks %= self.model.resolution_ticks
        self._put(Item.GOAL_POSITION, round(self.position_ticks))
        self._publish()

    def backup(self, option: int) -> None:
        """Control Table Backup: store the table, or restore its EEPROM part (torque off)."""
        eeprom = [a for a, slot in enumerate(self._owner) if slot is not None and slot.register.area == "EEPROM"]
        if option == protocol.BACKUP_STORE:
            self._backup = bytes(self.control)
            self._put(Item.BACKUP_READY, 1)
            return
        if self.torque_on:
            raise Refused("restore while torque is on", StatusError.ACCESS)
        if self._backup is None:
            raise Refused("restore without a stored backup", StatusError.RESULT_FAIL)
        for a in eeprom:
            self._table[a] = self._backup[a]
        identity_changed()
        self._publish()

    # --- present values, from the shaft state ---------------------------------------------------------
    def _publish(self) -> None:
        # The shaft state (or an item the present values depend on) changed: the present
        # values are rewritten when the table is next looked at (`_materialise`).
        self._stale = True

    def _materialise(self) -> None:
        # Present values and flags from the shaft state into the table (only the tick when
        # nothing they depend on changed: a bank of idle servos answers cheaply).
        self._stale = False
        table = self._table
        tick = self._tick
        if tick is not None:
            tick[1].pack_into(table, tick[0], int(self._tick_ms))
        inputs = self._inputs.unpack_from(table, self._inputs_at)
        position_ticks, velocity_ticks_s = self.position_ticks, self.velocity_ticks_s
        key = (position_ticks, velocity_ticks_s, self.current, self.temperature_c, self.input_voltage_v,
               inputs, self._plan)
        if key == self._published:
            return
        self._published = key
        on, goal, mode, profile_velocity, profile_acceleration, moving_threshold, _ = self._inputs_order(inputs)
        position = round(position_ticks)
        velocity_raw = round(velocity_ticks_s / self._velocity_unit)
        arrived = abs(goal - position_ticks) <= 0.5
        position_mode = mode in POSITION_MODES
        moving = bool(on) and (abs(velocity_raw) > moving_threshold or (position_mode and not arrived))
        status = 0
        if on and position_mode:
            if arrived and not moving:
                status = _IN_POSITION
            elif not arrived:
                status = _PROFILE_ONGOING
            finite_v, finite_a = profile_velocity > 0, profile_acceleration > 0
            profile = 3 if finite_v and finite_a else 1 if finite_v else 2 if finite_a else 0
            status |= profile << MOVING_STATUS_PROFILE_SHIFT
        current = int(self.current)
        values = (int(moving), status, current, current, velocity_raw, position, velocity_raw, position,
                  round(self.input_voltage_v * 10), round(self.temperature_c))  # in `PUBLISHED` order
        try:
            for pack_into, address, run in self._present_packers:
                pack_into(table, address, *run(values))
        except struct.error:  # a value past what its register holds: clamped, as `_put` does
            for address, codec, indices in self._present_runs:
                codec.pack_into(table, address, *[clamp(values[k], code)
                                                  for k, code in zip(indices, codec.format[1:])])

    def alert(self) -> int:
        """ALERT_BIT when Hardware Error Status is not 0, else 0."""
        return ALERT_BIT if self.hardware_error else 0
