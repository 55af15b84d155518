"""A late reply is never read as another register or another servo (issue 15).

When a reply comes after its request has timed out, it lands in a later transaction. dynamixel-sdk takes
any status packet from the asked ID for the answer: a Present Position's low byte read as a temperature,
a Present Velocity as a position. Here each reading path (Fast Sync Read, Sync Read, the rotating slow
reads, plain reads, Ping) has its replies held back and delivered with a later reply: before it (late),
inside its train or after it (reordered). The scripted bus answers from a thread without wire timing and
without motion, so every value a servo can give is known: distinct per servo and per register. Whatever
the bus does, read_state() gives those values or keeps the last ones, never another register's.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.dynamixel import protocol as p
from controller.dynamixel.bus import SLOW_READS, DynamixelBackend
from controller.dynamixel.tables import Item

from .test_bus_fast_path import BankOnPty, SdkRoute, _packets, _rig

N = 3
POSITIONS = {i + 1: 1000.0 + 211 * i for i in range(N)}  # ticks, none a temperature or a voltage
TEMPERATURES = {1: 31.0, 2: 42.0, 3: 53.0}  # 53 = 0x35: as hardware error bits, an alarm
VOLTAGES = {1: 11.1, 2: 12.2, 3: 11.7}
POSITION = 132


class LateBus(BankOnPty):
    """A scripted bus that holds back the replies to the next `count` packets `hold` picks and delivers
    each with the next reply that goes out (to a packet `deliver` picks): `where` "before" it, "inside"
    its train (after its first packet) or "after" it."""

    def __init__(self, *args, **kwargs):
        self.pick, self.count, self.where, self.held, self.delivered = None, 0, "before", [], 0
        self.deliver = None
        super().__init__(*args, **kwargs)

    def hold(self, pick, count: int, where: str, deliver=None) -> None:
        self.pick, self.count, self.where, self.deliver = pick, count, where, deliver or (lambda packet: True)

    def _route(self, event, reply: bytes) -> bytes:
        if not reply:
            return reply
        if self.count > 0 and isinstance(event, p.InstructionPacket) and self.pick(event):
            self.count -= 1
            self.held.append(reply)  # the host's request times out
            return b""
        if self.held and self.deliver(event):
            late, self.held = b"".join(self.held), []
            self.delivered += 1
            if self.where == "before":
                return late + reply
            if self.where == "after":
                return reply + late
            packets = _packets(reply)
            return b"".join(packets[:1]) + late + b"".join(packets[1:])
        return reply


def _is(instruction, address=None):
    def pick(packet):
        if packet.instruction != instruction:
            return False
        return address is None or int.from_bytes(packet.params[:2], "little") == address
    return pick


def _not_position_sync_read(packet):
    return packet.instruction == p.Instruction.SYNC_READ and int.from_bytes(packet.params[:2], "little") != POSITION


def _truth(backend):
    """What each slow item may read: {item: (J,)} in the backend's units (raw counts)."""
    ids = backend.ids
    return {Item.PRESENT_POSITION: np.array([POSITIONS[i] for i in ids]),
            Item.PRESENT_TEMPERATURE: np.array([TEMPERATURES[i] for i in ids]),
            Item.PRESENT_INPUT_VOLTAGE: np.array([round(VOLTAGES[i] * 10) for i in ids], dtype=float),
            Item.PRESENT_VELOCITY: np.zeros(N), Item.PRESENT_CURRENT: np.zeros(N),
            Item.HARDWARE_ERROR_STATUS: np.zeros(N)}


def _assert_no_misread(backend, state, truth):
    np.testing.assert_array_equal(np.rint(backend._present_ticks), truth[Item.PRESENT_POSITION])
    np.testing.assert_allclose(state.position, backend.map.to_angles(truth[Item.PRESENT_POSITION]))
    for item, values in backend._slow.items():
        seen = np.isfinite(values)  # NaN: not read yet (its read failed every time so far)
        np.testing.assert_array_equal(values[seen], truth[item][seen], err_msg=str(item))
    assert state.errors == ("",) * N  # no hardware error or temperature made of another register's bytes


def _open(bus_class=LateBus, backend_class=DynamixelBackend):
    bus = bus_class({i: "XM430-W350" for i in POSITIONS}, POSITIONS)
    for servo_id in POSITIONS:
        servo = bus.bank.servo(servo_id)
        servo.heat(TEMPERATURES[servo_id])
        servo.input_voltage_v = VOLTAGES[servo_id]
    return bus, backend_class(_rig(N), port=bus.port)


PATHS = {
    "fast sync read": (_is(p.Instruction.FAST_SYNC_READ), True),
    "sync read": (_is(p.Instruction.SYNC_READ, POSITION), False),
    "slow items": (_not_position_sync_read, True),
    "plain reads": (_is(p.Instruction.READ), True),
}


@pytest.mark.parametrize("where", ["before", "inside", "after"])
@pytest.mark.parametrize("path", sorted(PATHS))
@pytest.mark.parametrize("backend_class", [DynamixelBackend, SdkRoute], ids=["fast path", "sdk route"])
def test_a_late_reply_is_never_read_as_another_register(path, where, backend_class):
    pick, fast = PATHS[path]
    bus, backend = _open(backend_class=backend_class)
    try:
        backend.open()
        backend._use_fast_read = fast
        truth = _truth(backend)
        for _ in range(len(SLOW_READS)):  # every slow item read once: the reference values are right
            _assert_no_misread(backend, backend.read_state(), truth)
        if path == "plain reads":
            bus.hold(_is(p.Instruction.FAST_SYNC_READ), 1, where)  # a lost group read: everyone asked alone
            backend.read_state()
        for round_ in range(4):
            bus.hold(pick, 2 + round_, where)  # 2 to 5 replies late in a row: past the tick's 3 tries
            for _ in range(2 * len(SLOW_READS)):
                state = backend.read_state()
                _assert_no_misread(backend, state, truth)
                backend.write_goals(state.position)
            bus.held.clear()  # a reply still held is never delivered: lost
        assert bus.delivered > 0
    finally:
        backend.close()
        bus.close()


@pytest.mark.parametrize("where", ["before", "after"])
def test_a_late_reply_to_a_ping_is_not_taken_for_a_write_acknowledgement(where):
    """Open pings each servo, then writes its configuration: late pings' replies (3 parameters) during
    the writes (none) are bad replies, retried; the configuration is written all the same."""
    bus, backend = _open()
    try:
        last = max(POSITIONS)  # its pings come last: its late reply lands in its own configuration writes
        bus.hold(lambda packet: packet.instruction == p.Instruction.PING and packet.id == last, 1, where,
                 deliver=lambda packet: packet.instruction == p.Instruction.WRITE and packet.id == last)
        backend.open()
        assert bus.delivered == 1
        assert backend.packets.bad_replies == (1 if where == "before" else 0)  # after: dropped before the next
        # Torque on is a Sync Write, which no servo acknowledges: a read's reply first proves the bus
        # thread has handled every packet before it (it answers them in order).
        _assert_no_misread(backend, backend.read_state(), _truth(backend))
        for servo_id in POSITIONS:
            servo = bus.bank.servo(servo_id)
            assert servo.read(Item.RETURN_DELAY_TIME) == 0 and servo.read(Item.TORQUE_ENABLE) == 1
    finally:
        backend.close()
        bus.close()


def test_a_reply_of_another_length_from_the_asked_servo_is_a_bad_reply_not_a_value():
    """The SDK's readTxRx took the first bytes of any status from the asked ID: here a 4-byte Present
    Position answering a 1-byte read is refused and counted."""
    from controller.dynamixel.errors import BadReply

    bus, backend = _open()
    try:
        backend.open()
        backend.port.latency_ms = 50.0  # a generous timeout: on a busy host a reply is slow, never silent, here
        bus.fault(p.Instruction.READ, lambda r: p.encode_status(2, 0, int(POSITIONS[2]).to_bytes(4, "little")), 1)
        before = backend.packets.bad_replies
        with pytest.raises(BadReply):
            backend._read_one(1, Item.PRESENT_TEMPERATURE)
        assert backend.packets.bad_replies == before + 1
        assert backend._read_one(1, Item.PRESENT_TEMPERATURE) == TEMPERATURES[2]  # the fault is spent
    finally:
        backend.close()
        bus.close()


def test_replies_that_did_not_fit_are_told_once_when_the_bus_closes(caplog):
    from controller.dynamixel.errors import BadReply

    bus, backend = _open()
    try:
        backend.open()
        backend.port.latency_ms = 50.0  # as above
        bus.fault(p.Instruction.READ, lambda r: p.encode_status(1, 0, int(POSITIONS[1]).to_bytes(4, "little")), 2)
        for _ in range(2):
            with pytest.raises(BadReply):  # a 4-byte reply to a 1-byte read
                backend._read_one(0, Item.PRESENT_TEMPERATURE)
    finally:
        with caplog.at_level("WARNING", logger="controller.dynamixel.bus"):
            backend.close()
        bus.close()
    assert [r.getMessage().split(": ", 1)[1] for r in caplog.records] == [
        "2 replies did not fit their request (late, or of another shape) and were retried; none was taken as a value"]
