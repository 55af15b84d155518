"""Dynamixel X-series servos as data: instruction packets in, status packets out, no I/O.

Data form: a `ServoBank` is the servos on one bus, each an `sim.emulated_servo.EmulatedServo` (its
control table, a ``bytearray`` laid out as the model's ``controller.dynamixel.tables.CONTROL_TABLES``
entry says, and its shaft state in floats). `ServoBank.receive` takes wire bytes and returns the
`Reply` objects (status packet bytes, and the delay before each) that the servos would send, in the
order they would send them; `ServoBank.step` advances time; the fault injectors (`drop_replies`,
`corrupt_next_crc`, `delay_replies`, `vanish`, ...) change what the next replies are. Nothing here
reads a clock, sleeps or touches a file: ``sim/virtual_bus.py`` puts a bank on a pseudo-terminal and
the tests drive one directly. The control tables' layout is `sim.servo_table`'s, the motion profile
`sim.servo_profile`'s.

What a servo checks, and the status error it answers (Protocol 2.0 e-manual, "Status
Packet"; numbers are `protocol.StatusError`):

- an undefined instruction, or Action with nothing registered: INSTRUCTION (2);
- a whole frame whose CRC is wrong: CRC (3), from the addressed servo;
- parameters of the wrong size, a write that covers only part of an item: DATA_LENGTH (5);
- a value outside the item's range (`sim.servo_table.VALUE_RANGES`): DATA_RANGE (4);
- a goal outside its limit item (Goal Position outside Min/Max Position Limit in position
  mode, Goal Velocity above Velocity Limit, ...: `sim.emulated_servo.goal_limits`): DATA_LIMIT (6);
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

Motion: `ProfileMotion`, the default, moves each servo with torque on along its own trapezoidal
profile (`sim.servo_profile`, Profile Velocity and Acceleration as limits). A `Motion` of your own (a
MuJoCo model) replaces it: read `ServoBank.commands`, write `ServoBank.set_state`.
"""

from __future__ import annotations

import struct
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Protocol

from controller.dynamixel import protocol
from controller.dynamixel.protocol import (
    ALERT_BIT,
    BROADCAST_ID,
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
from controller.dynamixel.tables import BAUD_CODE_BY_RATE, BAUD_RATE_BY_CODE, MAX_BAUD_CODE, Item, StatusReturnLevel

from sim.emulated_servo import EmulatedServo, identity_epoch
from sim.servo_profile import Command
from sim.servo_table import Refused

__all__ = [
    "Motion",
    "MotionFactory",
    "ProfileMotion",
    "Reply",
    "ServoBank",
    "bank_from_models",
]

ANSWERED_AT_PING_AND_READ = frozenset({Instruction.PING, Instruction.READ, Instruction.SYNC_READ,
                                       Instruction.BULK_READ, Instruction.FAST_SYNC_READ,
                                       Instruction.FAST_BULK_READ})
_ANSWERS_READS = int(StatusReturnLevel.PING_AND_READ)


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


class Motion(Protocol):
    """Moves servos between steps: read `ServoBank.commands` (or the servos), call
    `ServoBank.set_state` (or `EmulatedServo.set_state`). `ProfileMotion` is the default."""

    def __call__(self, bank: ServoBank, dt_s: float) -> None: ...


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
        key = (identity_epoch(), baud_bps, id(self.servos), len(self.servos))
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
