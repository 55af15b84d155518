"""Dynamixel X-series servos as data: instruction packets in, status packets out, no I/O.

Data form: an `EmulatedServo` is one servo's control table, a ``bytearray`` laid out as the
model's ``controller.dynamixel.tables.CONTROL_TABLES`` entry says (little-endian, signed
items in two's complement), plus its shaft state in floats (position in ticks, velocity in
ticks/s). A `ServoBank` is the servos on one bus: `ServoBank.receive` takes wire bytes and
returns the `Reply` objects (status packet bytes, and the delay before each) that the
servos would send, in the order they would send them; `ServoBank.step` advances time.
Nothing here reads a clock, sleeps or touches a file: ``sim/virtual_bus.py`` puts a bank on
a pseudo-terminal and the tests drive one directly.

What a servo checks, and the status error it answers (Protocol 2.0 e-manual, "Status
Packet"; numbers are `protocol.StatusError`):

- an undefined instruction, or Action with nothing registered: INSTRUCTION (2);
- a whole frame whose CRC is wrong: CRC (3), from the addressed servo;
- parameters of the wrong size, a write that covers only part of an item: DATA_LENGTH (5);
- a value outside the item's range (`VALUE_RANGES`): DATA_RANGE (4);
- a goal outside its limit item (Goal Position outside Min/Max Position Limit in position
  mode, Goal Velocity above Velocity Limit, ...: `goal_limits`): DATA_LIMIT (6);
- a write to a read-only item or to an address no item holds, an EEPROM item while Torque
  Enable is 1, a read past the end of the table: ACCESS (7).

A write is checked whole before any byte changes. Every status packet carries
`protocol.ALERT_BIT` while Hardware Error Status is not 0. Status Return Level 0 answers
only ping, 1 ping and reads, 2 everything; broadcast instructions other than ping and the
(fast) sync and bulk reads are never answered.

Uncertain (the e-manual does not say; chosen to be the least surprising for a controller):
a refused read answers its error with ``length`` zero bytes, so dynamixel_sdk's
``read4ByteTxRx`` does not index an empty list; writing Torque Enable = 1 while a
hardware error has shut the torque down is acknowledged but leaves torque off (the alert
bit tells); enabling torque sets Goal Position to Present Position so the horn does not
jump (ROBOTIS forum reports); a write that changes ID is answered from the old ID.
Indirect Address / Indirect Data are plain storage: the indirection is not modelled.

Motion (`ProfileMotion`, the default): with torque on in a position mode each servo's
present position follows its goal on a trapezoidal profile, Profile Velocity
(0.229 rev/min) and Profile Acceleration (214.577 rev/min^2) as limits, 0 meaning
unlimited: the model's no-load speed and an instant change of speed. Drive Mode bit 2
(time-based profile) reads them as milliseconds instead. Velocity mode follows Goal
Velocity. A `Motion` of your own (a MuJoCo model) replaces it: read `ServoBank.commands`,
write `ServoBank.set_state`.
"""

from __future__ import annotations

import math
import operator
import struct
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Protocol

from controller.dynamixel import protocol
from controller.dynamixel.protocol import (
    ALERT_BIT,
    BROADCAST_ID,
    MAX_ID,
    FactoryResetOption,
    Instruction,
    InstructionPacket,
    PacketParser,
    ParamError,
    RejectReason,
    Rejected,
    StatusError,
    StatusPacket,
)
from controller.dynamixel.tables import (
    BAUD_RATE_BY_CODE,
    CONTROL_TABLES,
    DEFAULTS,
    FACTORY_RESET_KEEPS,
    INDIRECT_BLOCKS,
    MAX_BAUD_CODE,
    MOVING_STATUS_PROFILE_SHIFT,
    OPERATING_MODES,
    PROFILE_ACCELERATION_UNIT_RPM2,
    RETURN_DELAY_UNIT_US,
    VELOCITY_UNIT_RPM,
    DriveMode,
    HardwareError,
    Item,
    MovingStatus,
    OperatingMode,
    Register,
    StatusReturnLevel,
)
from kinematics.servos import SERVO_MODELS, ServoModel

__all__ = [
    "EXTENDED_POSITION_LIMIT_TICKS",
    "FIRMWARE_VERSION",
    "VALUE_RANGES",
    "Command",
    "EmulatedServo",
    "Motion",
    "MotionFactory",
    "ProfileMotion",
    "Refused",
    "Reply",
    "ServoBank",
    "bank_from_models",
    "goal_limits",
    "trapezoid_step",
    "value_range",
]

FIRMWARE_VERSION = 52  # what Firmware Version(6) reads; >= 42, so a broadcast Factory Reset 0xFF is ignored
MODEL_INFORMATION = 0
ROOM_TEMPERATURE_C = 25
# Extended Position / Current-based Position modes: Goal Position range (e-manual, Goal Position).
EXTENDED_POSITION_LIMIT_TICKS = 1_048_575
REALTIME_TICK_WRAP = 32768  # Realtime Tick counts milliseconds 0..32767
# A profile that is this close to its goal (ticks) has arrived: snap, stop, In-Position.
ARRIVED_TICKS = 1e-6
POSITION_MODES = frozenset({OperatingMode.POSITION, OperatingMode.EXTENDED_POSITION,
                            OperatingMode.CURRENT_BASED_POSITION})
ANSWERED_AT_PING_AND_READ = frozenset({Instruction.PING, Instruction.READ, Instruction.SYNC_READ,
                                       Instruction.BULK_READ, Instruction.FAST_SYNC_READ,
                                       Instruction.FAST_BULK_READ})
_GAIN = (0, 16383)
# Enum members the per-servo paths use, looked up once: reading ``Item.X`` off the class costs
# about 0.1 us on Python 3.11, and a 32-servo tick would make hundreds of such lookups.
_TORQUE_ENABLE, _GOAL_POSITION, _OPERATING_MODE = Item.TORQUE_ENABLE, Item.GOAL_POSITION, Item.OPERATING_MODE
_MIN_POSITION_LIMIT, _MAX_POSITION_LIMIT = Item.MIN_POSITION_LIMIT, Item.MAX_POSITION_LIMIT
_PROFILE_VELOCITY, _PROFILE_ACCELERATION = Item.PROFILE_VELOCITY, Item.PROFILE_ACCELERATION
_DRIVE_MODE, _HOMING_OFFSET, _TEMPERATURE_LIMIT = Item.DRIVE_MODE, Item.HOMING_OFFSET, Item.TEMPERATURE_LIMIT
_PRESENT_POSITION = Item.PRESENT_POSITION
_REALTIME_TICK, _HARDWARE_ERROR_STATUS = Item.REALTIME_TICK, Item.HARDWARE_ERROR_STATUS
_STATUS_RETURN_LEVEL, _RETURN_DELAY_TIME = Item.STATUS_RETURN_LEVEL, Item.RETURN_DELAY_TIME
_POSITION_MODE = int(OperatingMode.POSITION)
_ANSWERS_READS = int(StatusReturnLevel.PING_AND_READ)
_IN_POSITION = int(MovingStatus.IN_POSITION)
_PROFILE_ONGOING = int(MovingStatus.PROFILE_ONGOING)
_TIME_BASED = int(DriveMode.TIME_BASED_PROFILE)

# Raw value ranges of writable items (e-manual "Range" column): a write outside is a DATA_RANGE
# error. Model-dependent ranges come from `value_range`; items absent here take any value that fits.
VALUE_RANGES: dict[Item, tuple[int, int]] = {
    Item.ID: (0, MAX_ID),
    Item.RETURN_DELAY_TIME: (0, 254),
    Item.DRIVE_MODE: (0, 0x0F),
    Item.SECONDARY_ID: (0, 255),
    Item.PROTOCOL_TYPE: (1, 2),
    Item.HOMING_OFFSET: (-1_044_479, 1_044_479),
    Item.MOVING_THRESHOLD: (0, 1023),
    Item.TEMPERATURE_LIMIT: (0, 100),
    Item.PWM_LIMIT: (0, 885),
    Item.MAX_POSITION_LIMIT: (0, 4095),
    Item.MIN_POSITION_LIMIT: (0, 4095),
    Item.EXTERNAL_PORT_MODE_1: (0, 3),
    Item.EXTERNAL_PORT_MODE_2: (0, 3),
    Item.EXTERNAL_PORT_MODE_3: (0, 3),
    Item.STARTUP_CONFIGURATION: (0, 3),
    Item.PWM_SLOPE: (1, 255),
    Item.TORQUE_ENABLE: (0, 1),
    Item.LED: (0, 1),
    Item.STATUS_RETURN_LEVEL: (0, 2),
    Item.VELOCITY_I_GAIN: _GAIN,
    Item.VELOCITY_P_GAIN: _GAIN,
    Item.POSITION_D_GAIN: _GAIN,
    Item.POSITION_I_GAIN: _GAIN,
    Item.POSITION_P_GAIN: _GAIN,
    Item.FEEDFORWARD_2ND_GAIN: _GAIN,
    Item.FEEDFORWARD_1ST_GAIN: _GAIN,
    Item.BUS_WATCHDOG: (0, 127),
    Item.PROFILE_ACCELERATION: (0, 32767),
    Item.PROFILE_VELOCITY: (0, 32767),
}


def value_range(model: str, item: Item) -> tuple[int, int] | None:
    """Raw (min, max) a write of ``item`` on ``model`` must lie in; None: anything that fits."""
    defaults = DEFAULTS[model]
    if item is Item.BAUD_RATE:
        return 0, MAX_BAUD_CODE[model]
    if item in (Item.MAX_VOLTAGE_LIMIT, Item.MIN_VOLTAGE_LIMIT):
        # Both limits share the model's supply range, e.g. 95..160 (9.5..16 V) on an XM430.
        return defaults[Item.MIN_VOLTAGE_LIMIT], defaults[Item.MAX_VOLTAGE_LIMIT]
    if item is Item.CURRENT_LIMIT:
        return 0, defaults[Item.CURRENT_LIMIT]  # the default is the maximum
    if item is Item.VELOCITY_LIMIT:
        return 0, max(1023, defaults[Item.VELOCITY_LIMIT])
    return VALUE_RANGES.get(item)


_value_range = lru_cache(maxsize=None)(value_range)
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


class Refused(Exception):
    """A servo refuses an instruction; ``error`` is the status error number it answers."""

    def __init__(self, message: str, error: StatusError):
        super().__init__(message)
        self.error = error

    def __reduce__(self):  # picklable, so it crosses the virtual bus's control pipe
        return type(self), (str(self), self.error)


@dataclass(frozen=True)
class Reply:
    """A status packet one servo (or, for a fast read, a chain of servos) puts on the wire.

    data : the packet's bytes. servo_id : who sends it (the first servo of a fast read).
    return_delay_s : the servo's Return Delay Time, waited after the instruction (or after
    the previous reply of the same instruction). extra_delay_s : an injected delay fault.
    """

    servo_id: int
    data: bytes
    return_delay_s: float = 0.0
    extra_delay_s: float = 0.0


@dataclass(frozen=True)
class Command:
    """What a servo's controller asks of its motor, for a `Motion` to carry out.

    Positions in ticks (Present Position's frame), velocities in ticks/s, accelerations in
    ticks/s^2 (math.inf: unlimited). goal_current, goal_pwm : raw register values.
    """

    torque_on: bool
    mode: int
    goal_position_ticks: int
    goal_velocity_ticks_s: float
    goal_current: int
    goal_pwm: int
    max_velocity_ticks_s: float
    max_acceleration_ticks_s2: float


class Motion(Protocol):
    """Moves servos between steps: read `ServoBank.commands` (or the servos), call
    `ServoBank.set_state` (or `EmulatedServo.set_state`). `ProfileMotion` is the default."""

    def __call__(self, bank: ServoBank, dt_s: float) -> None: ...


# --- Control table layout ----------------------------------------------------------------------------
@dataclass(frozen=True)
class _Slot:
    start: int
    register: Register
    item: Item | None  # None: an Indirect Address / Indirect Data byte pair


@lru_cache(maxsize=None)
def _layout(model: str) -> tuple[tuple[_Slot | None, ...], dict[int, int]]:
    """Per address of the model's table: the slot covering it (None in gaps); and the
    Indirect Address defaults {address: value} (each points at its own Indirect Data)."""
    slots: list[_Slot] = []
    for item, reg in CONTROL_TABLES[model].items():
        slots.append(_Slot(reg.address, reg, item))
    indirect_defaults: dict[int, int] = {}
    for addr0, data0, count in INDIRECT_BLOCKS[model]:
        for k in range(count):
            slots.append(_Slot(addr0 + 2 * k, Register(addr0 + 2 * k, 2, "RW", "EEPROM"), None))
            slots.append(_Slot(data0 + k, Register(data0 + k, 1, "RW", "RAM"), None))
            indirect_defaults[addr0 + 2 * k] = data0 + k
    size = max(s.start + s.register.size_bytes for s in slots)
    owner: list[_Slot | None] = [None] * size
    for slot in slots:
        for a in range(slot.start, slot.start + slot.register.size_bytes):
            assert owner[a] is None, f"{model}: address {a} is in two items"
            owner[a] = slot
    return tuple(owner), indirect_defaults


_FORMATS = {(1, False): "<B", (2, False): "<H", (4, False): "<I", (1, True): "<b", (2, True): "<h", (4, True): "<i"}
_BOUNDS = {f: ((-(1 << (8 * n - 1)), (1 << (8 * n - 1)) - 1) if signed else (0, (1 << (8 * n)) - 1))
           for (n, signed), f in _FORMATS.items()}


@lru_cache(maxsize=None)
def _codecs(model: str) -> dict[Item, tuple[int, struct.Struct]]:
    """{item: (address, struct codec)} of the model's table, for fast reads and writes."""
    return {item: (reg.address, struct.Struct(_FORMATS[reg.size_bytes, reg.signed]))
            for item, reg in CONTROL_TABLES[model].items()}


# What `EmulatedServo._publish` writes from the shaft state (Realtime Tick apart, written on every
# publish), in the order of its values, and the table items it reads to do it.
_PUBLISHED = (Item.MOVING, Item.MOVING_STATUS, Item.PRESENT_CURRENT, Item.PRESENT_LOAD, Item.PRESENT_VELOCITY,
              Item.PRESENT_POSITION, Item.VELOCITY_TRAJECTORY, Item.POSITION_TRAJECTORY,
              Item.PRESENT_INPUT_VOLTAGE, Item.PRESENT_TEMPERATURE)
_PUBLISHED_ITEMS = frozenset(_PUBLISHED) | {Item.REALTIME_TICK}
_PUBLISH_INPUTS = (Item.TORQUE_ENABLE, Item.GOAL_POSITION, Item.OPERATING_MODE, Item.PROFILE_VELOCITY,
                   Item.PROFILE_ACCELERATION, Item.MOVING_THRESHOLD, Item.DRIVE_MODE)
# What `EmulatedServo.limits` depends on, besides the time-based plan.
_LIMIT_INPUTS = (Item.VELOCITY_LIMIT, Item.DRIVE_MODE, Item.PROFILE_VELOCITY, Item.PROFILE_ACCELERATION)
# Items that decide who hears a packet (`ServoBank._listening`).
_IDENTITY_ITEMS = frozenset({Item.ID, Item.BAUD_RATE, Item.PROTOCOL_TYPE})


@lru_cache(maxsize=None)
def _gather(model: str, items: tuple[Item, ...]) -> tuple[int, struct.Struct, Callable]:
    """Read ``items`` of the model's table with one unpack: (address, codec, reorder), where
    ``reorder(codec.unpack_from(table, address))`` are their values in ``items`` order."""
    regs = CONTROL_TABLES[model]
    by_address = sorted((regs[item].address, k) for k, item in enumerate(items))
    fmt, at = "<", by_address[0][0]
    for address, k in by_address:
        reg = regs[items[k]]
        fmt += (f"{address - at}x" if address > at else "") + _FORMATS[reg.size_bytes, reg.signed][1]
        at = address + reg.size_bytes
    unpacked = [k for _, k in by_address]
    return by_address[0][0], struct.Struct(fmt), operator.itemgetter(*(unpacked.index(k) for k in range(len(items))))


@lru_cache(maxsize=None)
def _scatter(model: str, items: tuple[Item, ...]) -> tuple[tuple[int, struct.Struct, tuple[int, ...]], ...]:
    """Write ``items`` (those the model has) in runs of adjacent items, one pack a run:
    (address, codec, indices into ``items`` of the run's values). Bytes between runs are left alone."""
    regs = CONTROL_TABLES[model]
    runs: list[list] = []
    for address, k in sorted((regs[item].address, k) for k, item in enumerate(items) if item in regs):
        reg = regs[items[k]]
        code = _FORMATS[reg.size_bytes, reg.signed][1]
        if runs and runs[-1][3] == address:
            runs[-1][1] += code
            runs[-1][2].append(k)
            runs[-1][3] = address + reg.size_bytes
        else:
            runs.append([address, "<" + code, [k], address + reg.size_bytes])
    return tuple((address, struct.Struct(fmt), tuple(ks)) for address, fmt, ks, _ in runs)


def _packers(runs) -> tuple[tuple[Callable, int, Callable], ...]:
    """`_scatter` runs as (pack_into, address, values -> the run's values as a tuple)."""
    return tuple((codec.pack_into, address,
                  operator.itemgetter(*ks) if len(ks) > 1 else (lambda values, k=ks[0]: (values[k],)))
                 for address, codec, ks in runs)


@lru_cache(maxsize=4096)  # bounded: line noise can ask for any range
def _write_plan(model: str, address: int, length: int) -> tuple[tuple, tuple[str, StatusError] | None]:
    """What a write of ``length`` bytes at ``address`` covers, worked out once per model and range:
    ((slot, offset in the data, size, signed) per item, in order), and the (message, error) of the
    first structural refusal (past the end, a gap, part of an item), None if there is none."""
    owner, _ = _layout(model)
    end = address + length
    if not length:
        return (), ("write of no bytes", StatusError.DATA_LENGTH)
    if end > len(owner):
        return (), (f"write of {address}..{end - 1} runs past the end of the {model} table", StatusError.ACCESS)
    covered = []
    a = address
    while a < end:
        slot = owner[a]
        if slot is None:
            return (), (f"address {a} of the {model} table holds no item", StatusError.ACCESS)
        reg = slot.register
        if slot.start != a or slot.start + reg.size_bytes > end:
            return (), (f"write of {address}..{end - 1} covers part of "
                        f"{slot.item.value if slot.item else 'an indirect item'} "
                        f"({slot.start}..{slot.start + reg.size_bytes - 1})", StatusError.DATA_LENGTH)
        covered.append((slot, a - address, reg.size_bytes, reg.signed))
        a += reg.size_bytes
    return tuple(covered), None


_identity_epoch = 0  # bumped whenever any servo's ID, baud rate, protocol or connection may have changed


def _identity_changed() -> None:
    global _identity_epoch
    _identity_epoch += 1


def _velocity_unit_ticks_s(model: ServoModel) -> float:
    return VELOCITY_UNIT_RPM * model.resolution_ticks / 60.0


def _acceleration_unit_ticks_s2(model: ServoModel) -> float:
    return PROFILE_ACCELERATION_UNIT_RPM2 * model.resolution_ticks / 3600.0


def trapezoid_step(position: float, velocity: float, goal: float, max_velocity: float,
                   max_acceleration: float, dt_s: float) -> tuple[float, float]:
    """One step of a trapezoidal move toward ``goal``: (position, velocity) after ``dt_s``.

    Units are the caller's (ticks, ticks/s, ticks/s^2). max_acceleration may be math.inf
    (speed changes at once). The speed is the largest that still lets the move stop at the
    goal, capped at max_velocity; a step that would pass the goal ends on it, stopped.
    """
    error = goal - position
    if abs(error) <= ARRIVED_TICKS and abs(velocity) * dt_s <= ARRIVED_TICKS:
        return goal, 0.0
    stop_speed = math.sqrt(2.0 * max_acceleration * abs(error)) if math.isfinite(max_acceleration) else math.inf
    wanted = math.copysign(min(max_velocity, stop_speed), error)
    if math.isfinite(max_acceleration):
        dv = max_acceleration * dt_s
        velocity = velocity + min(max(wanted - velocity, -dv), dv)
    else:
        velocity = wanted
    new_position = position + velocity * dt_s
    if (goal - new_position) * error <= 0.0:
        return goal, 0.0
    return new_position, velocity


def _velocity_step(velocity: float, wanted: float, max_acceleration: float, dt_s: float) -> float:
    if not math.isfinite(max_acceleration):
        return wanted
    dv = max_acceleration * dt_s
    return velocity + min(max(wanted - velocity, -dv), dv)


# --- One servo -------------------------------------------------------------------------------------------
class EmulatedServo:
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
        self._owner, self._indirect_defaults = _layout(model)
        self._codecs = _codecs(model)
        self._published: tuple | None = None
        self._stale = False  # the shaft state changed since the present values were written
        self._limits_memo: tuple[tuple, tuple[float, float]] | None = None  # (what they depend on, limits)
        self._limit_inputs_at, self._limit_inputs, _ = _gather(model, _LIMIT_INPUTS)
        self._tick = self._codecs.get(Item.REALTIME_TICK)
        self._velocity_unit = _velocity_unit_ticks_s(self.model)
        self._inputs_at, self._inputs, self._inputs_order = _gather(model, _PUBLISH_INPUTS)
        self._present_runs = _scatter(model, _PUBLISHED)
        self._present_packers = _packers(self._present_runs)
        self._motion_items = _gather(model, (_TORQUE_ENABLE, _GOAL_POSITION, _OPERATING_MODE))
        self._reply_items = _gather(model, (_STATUS_RETURN_LEVEL, _HARDWARE_ERROR_STATUS))
        position = self.registers[_PRESENT_POSITION]
        self._present_position = (position.address, position.address + position.size_bytes,
                                  self._codecs[_PRESENT_POSITION][1])
        self._position_limit_items = _gather(model, (_OPERATING_MODE, _MIN_POSITION_LIMIT, _MAX_POSITION_LIMIT))
        self._table = bytearray(len(self._owner))
        self._connected = True
        _identity_changed()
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
        _identity_changed()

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
        if self._stale and item in _PUBLISHED_ITEMS:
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
        data = _encode(reg, int(value), item)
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
        lo, hi = _BOUNDS[codec.format]
        codec.pack_into(self._table, address, min(max(int(value), lo), hi))
        if item in _IDENTITY_ITEMS:
            _identity_changed()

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
            codec.pack_into(self._table, address, _clamp(round(self.position_ticks), codec.format[1:]))
        self._published = None

    def check_write(self, address: int, data: bytes) -> list[tuple[_Slot, int]]:
        """The (slot, new value) pairs a write would set; raises `Refused` as the servo would."""
        covered, refusal = _write_plan(self.model_name, address, len(data))
        if refusal is not None:
            raise Refused(*refusal)
        changes = []
        for slot, at, size, signed in covered:
            value = int.from_bytes(data[at: at + size], "little", signed=signed)
            changes.append((slot, value))
        for slot, value in changes:
            self._check_value(slot, value)
        return changes

    def _check_value(self, slot: _Slot, value: int) -> None:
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
        bounds = _value_range(self.model_name, item)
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
        if not _IDENTITY_ITEMS.isdisjoint(old):
            _identity_changed()
        self._publish()

    def _plan_time_based(self) -> None:
        # Drive Mode bit 2: Profile Velocity is the move's time and Profile Acceleration its
        # acceleration time, both in ms; turn them into a speed and an acceleration for this goal.
        self._plan = None
        if not self.read(_DRIVE_MODE) & _TIME_BASED:
            return
        total_s = self.read(Item.PROFILE_VELOCITY) / 1000.0
        accel_s = min(self.read(Item.PROFILE_ACCELERATION) / 1000.0, total_s / 2.0)
        if total_s <= 0.0:
            return
        distance = abs(self.read(Item.GOAL_POSITION) - self.position_ticks)
        v = distance / (total_s - accel_s) if distance else 0.0
        self._plan = (v, v / accel_s if accel_s > 0 else math.inf)

    # --- what the motor is asked to do -------------------------------------------------------------
    def limits(self) -> tuple[float, float]:
        """(max velocity ticks/s, max acceleration ticks/s^2) of the present profile (math.inf: none)."""
        key = (self._limit_inputs.unpack_from(self._table, self._limit_inputs_at), self._plan)
        memo = self._limits_memo
        if memo is not None and memo[0] == key:
            return memo[1]  # nothing they depend on changed
        limits = self._limits()
        self._limits_memo = (key, limits)
        return limits

    def _limits(self) -> tuple[float, float]:
        no_load = self.model.no_load_speed_rpm * self.model.resolution_ticks / 60.0
        cap = no_load
        if self.read(Item.VELOCITY_LIMIT) > 0:
            cap = min(cap, self.read(Item.VELOCITY_LIMIT) * _velocity_unit_ticks_s(self.model))
        if self._plan is not None:
            v, a = self._plan
            return min(v, cap), a
        if self.read(Item.DRIVE_MODE) & _TIME_BASED:
            return cap, math.inf
        pv, pa = self.read(Item.PROFILE_VELOCITY), self.read(Item.PROFILE_ACCELERATION)
        v = min(cap, pv * _velocity_unit_ticks_s(self.model)) if pv else cap
        a = pa * _acceleration_unit_ticks_s2(self.model) if pa else math.inf
        return v, a

    def command(self) -> Command:
        v, a = self.limits()
        get = self.read
        return Command(
            torque_on=self.torque_on,
            mode=get(Item.OPERATING_MODE),
            goal_position_ticks=get(Item.GOAL_POSITION),
            goal_velocity_ticks_s=get(Item.GOAL_VELOCITY) * _velocity_unit_ticks_s(self.model),
            goal_current=get(Item.GOAL_CURRENT) if Item.GOAL_CURRENT in self.registers else 0,
            goal_pwm=get(Item.GOAL_PWM),
            max_velocity_ticks_s=v,
            max_acceleration_ticks_s2=a,
        )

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
        _identity_changed()
        self._publish()

    # --- time ---------------------------------------------------------------------------------------------
    def advance_clock(self, dt_s: float) -> None:
        """Advance Realtime Tick; the motion is a `Motion`'s job."""
        self._tick_ms = (self._tick_ms + dt_s * 1000.0) % REALTIME_TICK_WRAP

    def step_profile(self, dt_s: float) -> None:
        """`ProfileMotion` for this servo: follow the goal (position modes) or Goal Velocity."""
        on, goal, mode = self._motion_inputs()
        if not on:
            if self.velocity_ticks_s:
                self.velocity_ticks_s = 0.0
                self._publish()
            return  # an idle servo costs next to nothing: a bank may hold dozens
        if mode in POSITION_MODES:
            if self.velocity_ticks_s == 0.0 and self.position_ticks == goal:
                return  # holding its goal
            v_max, a_max = self.limits()
            self.position_ticks, self.velocity_ticks_s = trapezoid_step(
                self.position_ticks, self.velocity_ticks_s, float(goal), v_max, a_max, dt_s)
        elif mode == OperatingMode.VELOCITY:
            v_max, a_max = self.limits()
            wanted = self.read(Item.GOAL_VELOCITY) * self._velocity_unit
            wanted = min(max(wanted, -v_max), v_max)
            self.velocity_ticks_s = _velocity_step(self.velocity_ticks_s, wanted, a_max, dt_s)
            self.position_ticks += self.velocity_ticks_s * dt_s
        else:  # current / PWM control: no load model here, the horn stays
            self.velocity_ticks_s = 0.0
        self._publish()

    def _motion_inputs(self) -> tuple[int, int, int]:
        """(Torque Enable, Goal Position, Operating Mode), read at once."""
        address, codec, order = self._motion_items
        return order(codec.unpack_from(self._table, address))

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
                  round(self.input_voltage_v * 10), round(self.temperature_c))  # in `_PUBLISHED` order
        try:
            for pack_into, address, run in self._present_packers:
                pack_into(table, address, *run(values))
        except struct.error:  # a value past what its register holds: clamped, as `_put` does
            for address, codec, indices in self._present_runs:
                codec.pack_into(table, address, *[_clamp(values[k], code)
                                                  for k, code in zip(indices, codec.format[1:])])

    def alert(self) -> int:
        """ALERT_BIT when Hardware Error Status is not 0, else 0."""
        return ALERT_BIT if self.hardware_error else 0


def _clamp(value: int, code: str) -> int:
    lo, hi = _BOUNDS["<" + code]
    return min(max(value, lo), hi)


def _encode(reg: Register, value: int, item: Item) -> bytes:
    try:
        return value.to_bytes(reg.size_bytes, "little", signed=reg.signed)
    except OverflowError:
        kind = "signed" if reg.signed else "unsigned"
        raise ValueError(f"{item.value} = {value} does not fit its {reg.size_bytes}-byte {kind} register") from None


# --- Motion ------------------------------------------------------------------------------------------------
class ProfileMotion:
    """The default `Motion`: every connected servo follows its own trapezoidal profile."""

    def __call__(self, bank: ServoBank, dt_s: float) -> None:
        for servo in bank.servos:
            if servo.connected:
                servo.step_profile(dt_s)


# --- Faults -------------------------------------------------------------------------------------------------
@dataclass
class _Fault:
    kind: str  # "drop" | "corrupt" | "delay"
    id: int | None  # None: any servo
    count: int | None  # None: until cleared
    delay_s: float = 0.0


# --- The bus's servos ---------------------------------------------------------------------------------------
class ServoBank:
    """The servos on one bus, answering instruction packets as they would.

    servos : EmulatedServo objects, or {id: model name}. motion : a `Motion` (default
    `ProfileMotion`). inter_byte_timeout_s : passed to the `PacketParser` of `receive`.

    ``receive(data, now_s)`` parses wire bytes and returns the replies; ``handle(packet)``
    answers one decoded packet. ``baud_bps`` (to either): the host's baud rate, so servos set
    to another rate do not hear; None: everyone hears.
    """

    def __init__(self, servos: Iterable[EmulatedServo] | Mapping[int, str], *, motion: Motion | None = None,
                 inter_byte_timeout_s: float | None = protocol.INTER_BYTE_TIMEOUT_S):
        if isinstance(servos, Mapping):
            servos = [EmulatedServo(id, model) for id, model in servos.items()]
        self.servos: list[EmulatedServo] = list(servos)
        self.motion: Motion = motion if motion is not None else ProfileMotion()
        self.parser = PacketParser(inter_byte_timeout_s)
        self._faults: list[_Fault] = []
        self._heard: tuple | None = None  # (key, listening, {id: servo}) of the last `_listening`
        self.packets = 0  # instruction packets handled
        self.rejected = 0  # frames the parser threw away

    # --- servos ---------------------------------------------------------------------------------------
    def servo(self, id: int) -> EmulatedServo:
        """The servo whose ID item is ``id`` now (connected or not)."""
        for servo in self.servos:
            if servo.id == id:
                return servo
        raise KeyError(f"no servo with id {id} on the bus; ids: {sorted(s.id for s in self.servos)}")

    @property
    def ids(self) -> list[int]:
        return sorted(s.id for s in self.servos)

    def _listening(self, baud_bps: int | None) -> list[EmulatedServo]:
        return self._hearing(baud_bps)[0]

    def _hearing(self, baud_bps: int | None) -> tuple[list[EmulatedServo], dict[int, EmulatedServo]]:
        # Who hears the host at its baud rate, lowest ID first, and them by ID. Worked out again
        # only when a servo's ID, baud rate, protocol or connection may have changed.
        key = (_identity_epoch, baud_bps, id(self.servos), len(self.servos))
        heard = self._heard
        if heard is not None and heard[0] == key:
            return heard[1], heard[2]
        listening = sorted((s for s in self.servos if s.connected and s.read(Item.PROTOCOL_TYPE) == 2
                            and (baud_bps is None or s.baud_bps == baud_bps)), key=lambda s: s.id)
        by_id = {s.id: s for s in listening}
        self._heard = (key, listening, by_id)
        return listening, by_id

    # --- motion hook ------------------------------------------------------------------------------------
    def step(self, dt_s: float) -> None:
        """Advance every servo's clock by ``dt_s`` seconds, then move them with `motion`."""
        if dt_s < 0:
            raise ValueError(f"step of {dt_s} s; time runs forward")
        for servo in self.servos:
            if servo.connected:
                servo.advance_clock(dt_s)
        self.motion(self, dt_s)

    def commands(self) -> dict[int, Command]:
        """{id: Command} of the connected servos: what a Motion should do."""
        return {s.id: s.command() for s in self.servos if s.connected}

    def set_state(self, positions_ticks: Mapping[int, float], velocities_ticks_s: Mapping[int, float] | None = None,
                  currents: Mapping[int, int] | None = None) -> None:
        """Shaft states from a Motion, by servo id (ticks, ticks/s, raw Present Current)."""
        for id, position in positions_ticks.items():
            self.servo(id).set_state(position, (velocities_ticks_s or {}).get(id, 0.0),
                                     None if currents is None else currents.get(id))

    def set_present_position_ticks(self, id: int, ticks: float) -> None:
        """A person turns servo ``id``'s horn to ``ticks``."""
        self.servo(id).set_present_position_ticks(ticks)

    # --- faults ---------------------------------------------------------------------------------------------
    def drop_replies(self, id: int | None = None, count: int | None = 1) -> None:
        """The next ``count`` replies (of servo ``id``, or any) are not sent; count None: all, until cleared."""
        self._faults.append(_Fault("drop", id, count))

    def corrupt_next_crc(self, id: int | None = None, count: int | None = 1) -> None:
        """The next ``count`` replies (of servo ``id``, or any) carry a wrong CRC."""
        self._faults.append(_Fault("corrupt", id, count))

    def delay_replies(self, delay_s: float, id: int | None = None, count: int | None = 1) -> None:
        """The next ``count`` replies (of servo ``id``, or any) come ``delay_s`` late."""
        if delay_s < 0:
            raise ValueError(f"delay of {delay_s} s; use 0 or more")
        self._faults.append(_Fault("delay", id, count, delay_s))

    def clear_faults(self) -> None:
        """Forget pending drop / corrupt / delay faults (hardware errors stay until reboot)."""
        self._faults.clear()

    def vanish(self, id: int) -> None:
        """Unplug servo ``id``: it hears nothing and says nothing."""
        self.servo(id).connected = False

    def reappear(self, id: int) -> None:
        """Plug servo ``id`` back in: it boots (RAM defaults, torque off)."""
        servo = self.servo(id)
        servo.connected = True
        servo.reboot()

    def raise_hardware_error(self, id: int, bits: int) -> None:
        self.servo(id).raise_hardware_error(bits)

    def heat(self, id: int, temperature_c: float) -> None:
        self.servo(id).heat(temperature_c)

    def _take_fault(self, kind: str, ids: Sequence[int]) -> _Fault | None:
        for fault in self._faults:
            if fault.kind == kind and (fault.id is None or fault.id in ids):
                if fault.count is not None:
                    fault.count -= 1
                    if fault.count <= 0:
                        self._faults.remove(fault)
                return fault
        return None

    def _deliver(self, servo_ids: Sequence[int], data: bytes, return_delay_s: float) -> list[Reply]:
        if self._take_fault("drop", servo_ids):
            return []
        if self._take_fault("corrupt", servo_ids):
            data = data[:-1] + bytes([data[-1] ^ 0xFF])
        delay = self._take_fault("delay", servo_ids)
        return [Reply(servo_ids[0], data, return_delay_s, delay.delay_s if delay else 0.0)]

    def _status(self, servo: EmulatedServo, error: int = 0, params: bytes = b"", *, error_id: int | None = None
                ) -> list[Reply]:
        data = protocol.encode_status(servo.id if error_id is None else error_id, error | servo.alert(), params)
        return self._deliver([servo.id], data, servo.return_delay_s)

    # --- packets --------------------------------------------------------------------------------------------
    def receive(self, data: bytes, now_s: float | None = None, *, baud_bps: int | None = None) -> list[Reply]:
        """Feed wire bytes; the replies to every packet they complete, in order."""
        replies: list[Reply] = []
        for event in self.parser.feed(data, now_s):
            replies += self.handle(event, baud_bps=baud_bps)
        return replies

    def poll(self, now_s: float) -> list[Reply]:
        """Let the parser drop a partial packet older than its inter-byte timeout."""
        replies: list[Reply] = []
        for event in self.parser.poll(now_s):
            replies += self.handle(event)
        return replies

    def handle(self, packet: InstructionPacket | StatusPacket | Rejected, *, baud_bps: int | None = None
               ) -> list[Reply]:
        """The replies to one parser event (an instruction, a stray status, a rejected frame)."""
        if isinstance(packet, Rejected):
            self.rejected += 1
            return self._crc_error(packet, baud_bps)
        if isinstance(packet, StatusPacket):
            return []  # another device's status: servos ignore it
        self.packets += 1
        listening, by_id = self._hearing(baud_bps)
        if packet.id == BROADCAST_ID:
            return self._broadcast(packet, listening, by_id)
        replies: list[Reply] = []
        for servo in listening:
            if servo.id == packet.id:
                replies += self._unicast(servo, packet)
        return replies

    def _answers(self, servo: EmulatedServo, instruction: int) -> bool:
        level = servo.status_return_level
        if instruction == Instruction.PING or level >= StatusReturnLevel.ALL:
            return True
        return level >= StatusReturnLevel.PING_AND_READ and instruction in ANSWERED_AT_PING_AND_READ

    def _crc_error(self, rejected: Rejected, baud_bps: int | None) -> list[Reply]:
        # A servo answers a whole frame with its ID and a wrong CRC with a CRC error.
        raw = rejected.raw
        if rejected.reason is not RejectReason.CRC or len(raw) < 8 or raw[4] == BROADCAST_ID:
            return []
        if raw[7] == Instruction.STATUS:
            return []
        return [r for s in self._listening(baud_bps) if s.id == raw[4] and self._answers(s, raw[7])
                for r in self._status(s, StatusError.CRC)]

    def _unicast(self, servo: EmulatedServo, packet: InstructionPacket) -> list[Reply]:
        instruction = packet.instruction
        alert = servo.alert()  # the status goes out before a reboot or reset clears the error
        try:
            args = protocol.parse_params(instruction, packet.params)
            params = self._execute(servo, Instruction(instruction), args)
            error = 0
        except (ParamError, Refused) as exc:
            error = exc.status_error if isinstance(exc, ParamError) else exc.error
            params = b""
            if instruction == Instruction.READ and isinstance(exc, Refused) and len(packet.params) == 4:
                params = _error_padding(protocol.parse_read(packet.params)[1])
        if params is None or not self._answers(servo, instruction):
            return []
        return self._status(servo, error | alert | servo.alert(), params, error_id=packet.id)

    def _execute(self, servo: EmulatedServo, instruction: Instruction, args) -> bytes | None:
        # One servo carries out an instruction meant for it alone; the status params, or None: no reply.
        if instruction == Instruction.PING:
            return struct.pack("<HB", servo.read(Item.MODEL_NUMBER), servo.read(Item.FIRMWARE_VERSION))
        if instruction == Instruction.READ:
            address, length = args
            return servo.read_bytes(address, length)
        if instruction == Instruction.WRITE:
            servo.write_bytes(*args)
            return b""
        if instruction == Instruction.REG_WRITE:
            servo.register_write(*args)
            return b""
        if instruction == Instruction.ACTION:
            servo.action()
            return b""
        if instruction == Instruction.REBOOT:
            servo.reboot()
            return b""
        if instruction == Instruction.FACTORY_RESET:
            servo.factory_reset(args)
            return b""
        if instruction == Instruction.CLEAR:
            servo.clear_multi_turn()
            return b""
        if instruction == Instruction.CONTROL_TABLE_BACKUP:
            servo.backup(args)
            return b""
        # Sync / bulk instructions are broadcast only; addressed to one servo they are undefined.
        raise Refused(f"instruction {instruction.name} sent to one servo", StatusError.INSTRUCTION)

    def _broadcast(self, packet: InstructionPacket, listening: list[EmulatedServo],
                   by_id: Mapping[int, EmulatedServo]) -> list[Reply]:
        instruction = packet.instruction
        try:
            args = protocol.parse_params(instruction, packet.params)
        except ParamError:
            return []  # nobody answers a broadcast
        if instruction == Instruction.PING:
            # Every servo answers a broadcast ping, lowest ID first.
            return [r for s in listening for r in self._status(s, 0, self._execute(s, Instruction.PING, None))]
        if instruction in (Instruction.WRITE, Instruction.REG_WRITE, Instruction.ACTION, Instruction.REBOOT,
                           Instruction.CLEAR, Instruction.CONTROL_TABLE_BACKUP):
            for servo in listening:
                try:
                    self._execute(servo, Instruction(instruction), args)
                except Refused:
                    pass
            return []
        if instruction == Instruction.FACTORY_RESET:
            if args != FactoryResetOption.ALL:  # firmware >= 42 ignores a broadcast reset of everything
                for servo in listening:
                    servo.factory_reset(args)
            return []
        if instruction == Instruction.SYNC_WRITE:
            address, _, data_by_id = args
            for id, data in data_by_id.items():
                self._quiet_write(by_id.get(id), address, data)
            return []
        if instruction == Instruction.BULK_WRITE:
            for id, address, data in args:
                self._quiet_write(by_id.get(id), address, data)
            return []
        if instruction in (Instruction.SYNC_READ, Instruction.FAST_SYNC_READ):
            address, length, ids = args
            requests = [(id, address, length) for id in ids]
        elif instruction in (Instruction.BULK_READ, Instruction.FAST_BULK_READ):
            requests = args
        else:  # READ (no broadcast read exists)
            return []
        if instruction in (Instruction.FAST_SYNC_READ, Instruction.FAST_BULK_READ):
            return self._fast_read(requests, by_id)
        replies: list[Reply] = []
        for id, address, length in requests:
            servo = by_id.get(id)
            if servo is None or not self._answers(servo, instruction):
                continue
            error, data = self._read_for_reply(servo, address, length)
            replies += self._status(servo, error, data)
        return replies

    @staticmethod
    def _quiet_write(servo: EmulatedServo | None, address: int, data: bytes) -> None:
        if servo is not None:
            try:
                servo.write_bytes(address, data)
            except Refused:
                pass  # a sync or bulk write has no status to carry the error

    @staticmethod
    def _read_for_reply(servo: EmulatedServo, address: int, length: int) -> tuple[int, bytes]:
        try:
            return servo.alert(), servo.read_bytes(address, length)
        except Refused as exc:
            return exc.error | servo.alert(), _error_padding(length)

    def _fast_read(self, requests: Sequence[tuple[int, int, int]], by_id: Mapping[int, EmulatedServo]
                   ) -> list[Reply]:
        # One packet, each servo adding its block in turn. An absent (or silent) servo leaves its
        # block out; the first one sends the header, so without it nothing readable is sent.
        blocks_in = []
        present = []
        for id, address, length in requests:
            servo = by_id.get(id)
            if servo is not None:
                at, codec, order = servo._reply_items  # Status Return Level, Hardware Error Status: at once
                level, hardware_error = order(codec.unpack_from(servo._table, at))
            # `_answers(servo, FAST_SYNC_READ)`: a fast read is a read, answered from level 1 up.
            if servo is not None and level >= _ANSWERS_READS:
                alert = ALERT_BIT if hardware_error else 0  # `_read_for_reply`, inlined
                try:
                    error, data = alert, servo.read_bytes(address, length)
                except Refused as exc:
                    error, data = exc.error | alert, _error_padding(length)
                present.append(True)
            else:
                error, data = 0, bytes(length)
                present.append(False)
            blocks_in.append((id, error, data))
        if not any(present):
            return []
        try:
            blocks = protocol.encode_fast_read_status_blocks(blocks_in)
        except ValueError:
            return []  # more than one packet can hold: the servos cannot answer
        if not present[0]:
            return []
        wire = b"".join(block for block, here in zip(blocks, present) if here)
        senders = [id for (id, _, _), here in zip(requests, present) if here]
        return self._deliver(senders, wire, by_id[senders[0]].return_delay_s)


def _error_padding(length: int) -> bytes:
    # The zero bytes a refused read answers with, if its status packet can hold them.
    return bytes(length) if length + protocol.MIN_STATUS_LENGTH <= protocol.MAX_LENGTH_FIELD else b""


def bank_from_models(models: Mapping[int, str], positions_ticks: Mapping[int, float] | None = None,
                     *, baud_bps: int | None = None, motion: Motion | None = None) -> ServoBank:
    """A bank of fresh servos {id: model}, each at positions_ticks[id] (default mid-turn), set to baud_bps."""
    from controller.dynamixel.tables import BAUD_CODE_BY_RATE

    servos = []
    for id, model in models.items():
        servo = EmulatedServo(id, model, position_ticks=(positions_ticks or {}).get(id))
        if baud_bps is not None:
            if baud_bps not in BAUD_CODE_BY_RATE or BAUD_CODE_BY_RATE[baud_bps] > MAX_BAUD_CODE[model]:
                rates = [b for c, b in BAUD_RATE_BY_CODE.items() if c <= MAX_BAUD_CODE[model]]
                raise ValueError(f"servo {id} ({model}) cannot run at {baud_bps} bps; use one of {rates}")
            servo.write(Item.BAUD_RATE, BAUD_CODE_BY_RATE[baud_bps])
        servos.append(servo)
    return ServoBank(servos, motion=motion)


MotionFactory = Callable[[ServoBank], Motion]
