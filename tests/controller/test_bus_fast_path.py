"""The dynamixel backend's fast path against dynamixel-sdk's own route, on the same bytes.

The fast path packs each Sync Write with `protocol.SyncWritePacker` and reads a Fast Sync Read's reply
whole, checking it with `protocol.FastSyncReadStatus`; anything it does not recognise goes to the SDK's
parser. The reference is the SDK: its packet handler for the bytes sent, its GroupSyncRead for what a
reply decodes to, and the backend with ``fast_path = False`` (the SDK's route for every tick transaction)
for what a bad reply leads to, servo by servo, byte by byte on the wire.
"""

from __future__ import annotations

import os
import select
import struct
import threading
import tty

import dynamixel_sdk as sdk
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.clock import SimulatedClock
from controller.dynamixel import protocol as p
from controller.dynamixel.bus import DynamixelBackend
from kinematics import rig_from_dict
from sim.servo_emulator import bank_from_models

PROPERTY = settings(max_examples=60, derandomize=True, deadline=None)
POSITION, GOAL = (132, 4), (116, 4)
ids_st = st.lists(st.integers(1, p.MAX_ID), min_size=1, max_size=40, unique=True)


class Tap(sdk.PortHandler):
    """A port that keeps what the SDK writes and serves `reply` to its reads."""

    def __init__(self, reply: bytes = b""):
        super().__init__("tap")
        self.sent, self.reply = b"", reply

    def clearPort(self):  # noqa: N802 (SDK names)
        pass

    def writePort(self, packet):  # noqa: N802
        self.sent += bytes(packet)
        return len(packet)

    def readPort(self, length):  # noqa: N802
        data, self.reply = self.reply[:length], self.reply[length:]
        return data

    def isPacketTimeout(self):  # noqa: N802 (SDK name); what is not there by now never comes
        return True


# --- the codec: fixed-layout packets ----------------------------------------------------------------
@PROPERTY
@given(st.binary(min_size=1, max_size=300))
def test_fixed_length_crc_is_crc16(data):
    assert p.FixedLengthCRC(len(data))(data) == p.crc16(data)


@PROPERTY
@given(ids_st, st.data(), st.sampled_from([(116, 4, True), (64, 1, False), (126, 2, True), (132, 4, False)]))
def test_sync_write_packer_sends_the_sdks_bytes(ids, data, register):
    address, size, signed = register
    lo, hi = (-(1 << (8 * size - 1)), (1 << (8 * size - 1)) - 1) if signed else (0, (1 << (8 * size)) - 1)
    values = data.draw(st.lists(st.integers(lo, hi), min_size=len(ids), max_size=len(ids)))
    param = []
    for servo_id, value in zip(ids, values):
        param += [servo_id, *value.to_bytes(size, "little", signed=signed)]
    tap = Tap()
    assert sdk.Protocol2PacketHandler().syncWriteTxOnly(tap, address, size, param, len(param)) == sdk.COMM_SUCCESS
    packet = p.SyncWritePacker(address, size, ids, signed).pack(values)
    assert packet == tap.sent
    if b"\xff\xff\xfd" not in packet[7:]:  # then nothing needs stuffing and the codec agrees too
        assert packet == p.sync_write(address, size, {i: v.to_bytes(size, "little", signed=signed)
                                                      for i, v in zip(ids, values)})


def test_sync_write_packer_refuses_what_the_sdk_route_must_judge():
    packer = p.SyncWritePacker(116, 4, [1, 2], signed=True)
    for values in ([1.0, 2], [1 << 31, 0], [1], [1, 2, 3]):
        with pytest.raises((struct.error, ValueError)):
            packer.pack(values)


@PROPERTY
@given(ids_st, st.booleans())
def test_the_sync_read_requests_are_the_sdks(ids, fast):
    tap = Tap()
    group = sdk.GroupSyncRead(tap, sdk.Protocol2PacketHandler(), *POSITION)
    for servo_id in ids:
        group.addParam(servo_id)
    assert (group.fastSyncReadTxPacket() if fast else group.txPacket()) == sdk.COMM_SUCCESS
    assert (p.fast_sync_read if fast else p.sync_read)(*POSITION, ids) == tap.sent


@PROPERTY
@given(ids_st, st.data(), st.sampled_from([(1, False), (2, True), (4, True)]))
def test_sync_read_replies_decode_as_the_sdk_decodes_them(ids, data, register):
    size, signed = register
    lo, hi = (-(1 << (8 * size - 1)), (1 << (8 * size - 1)) - 1) if signed else (0, (1 << (8 * size)) - 1)
    values = data.draw(st.lists(st.integers(lo, hi), min_size=len(ids), max_size=len(ids)))
    errors = data.draw(st.lists(st.sampled_from([0, 0x80, 0x81, 7]), min_size=len(ids), max_size=len(ids)))
    train = b"".join(p.encode_status(i, e, v.to_bytes(size, "little", signed=signed))
                     for i, e, v in zip(ids, errors, values))
    tap = Tap(train)
    group = sdk.GroupSyncRead(tap, sdk.Protocol2PacketHandler(), 0, size)
    for servo_id in ids:
        group.addParam(servo_id)
    assert group.txRxPacket() == sdk.COMM_SUCCESS
    theirs = [int.from_bytes(bytes(group.data_dict[i]), "little", signed=signed) for i in ids]
    layout = p.SyncReadStatuses(size, ids, signed)
    if len(train) == layout.size:
        assert layout.unpack(train) == (tuple(errors), tuple(values)) and list(values) == theirs
    else:  # a value holding FF FF FD was stuffed: not the plain layout, the SDK's parser's to judge
        with pytest.raises(p.FrameError):
            layout.unpack(train)


def test_sync_read_replies_the_sdk_refuses_are_refused():
    ids = [1, 2, 3]
    packets = [p.encode_status(i, 0, bytes([i, 0])) for i in ids]
    layout = p.SyncReadStatuses(2, ids, signed=True)
    bad_crc = packets[1][:-1] + bytes([packets[1][-1] ^ 1])
    for train, reason in ((packets[0] + bad_crc + packets[2], p.RejectReason.CRC),
                          (b"".join(packets)[:-1], p.RejectReason.TRUNCATED),
                          (packets[1] + packets[0] + packets[2], p.RejectReason.HEADER),
                          (packets[0] + p.encode_status(2, 7, bytes(3)) + packets[2][1:], p.RejectReason.HEADER)):
        with pytest.raises(p.FrameError) as info:
            layout.unpack(train)
        assert info.value.reason == reason


def _sdk_fast_read(reply: bytes, ids, size=4, signed=True):
    """What the SDK's GroupSyncRead.fastSyncRead makes of `reply`: (result, {id: value or None})."""
    tap = Tap(reply)
    group = sdk.GroupSyncRead(tap, sdk.Protocol2PacketHandler(), POSITION[0], size)
    for servo_id in ids:
        group.addParam(servo_id)
    try:
        result = group.fastSyncRead()
    except IndexError:  # its trap on a short block list
        return sdk.COMM_RX_CORRUPT, {}
    values = {i: int.from_bytes(bytes(group.data_dict[i]), "little", signed=signed)
              for i in ids if len(group.data_dict[i]) == size}
    return result, values


@PROPERTY
@given(ids_st, st.data())
def test_a_fast_sync_read_reply_decodes_as_the_sdk_decodes_it(ids, data):
    values = data.draw(st.lists(st.integers(-(1 << 31), (1 << 31) - 1), min_size=len(ids), max_size=len(ids)))
    errors = data.draw(st.lists(st.sampled_from([0, 0x80, 0x81, 7]), min_size=len(ids), max_size=len(ids)))
    reply = p.encode_fast_sync_read_status([(i, e, struct.pack("<i", v)) for i, e, v in zip(ids, errors, values)])
    result, theirs = _sdk_fast_read(reply, ids)
    assert result == sdk.COMM_SUCCESS
    ours = p.FastSyncReadStatus(4, ids, signed=True).unpack(reply)
    assert ours == (tuple(errors), tuple(values)) and list(ours[1]) == [theirs[i] for i in ids]


def _blocks(reply: bytes):
    return [(r.id, r.error, r.data) for r in p.decode_fast_sync_read_status(reply, 4)]


def test_a_fast_sync_read_reply_the_sdk_refuses_is_refused():
    ids = [1, 2, 3]
    good = p.encode_fast_sync_read_status([(i, 0, struct.pack("<i", 100 * i)) for i in ids])
    stranger = p.encode_fast_sync_read_status([(1, 0, bytes(4)), (9, 0, bytes(4)), (3, 0, bytes(4))])
    flipped = good[:12] + bytes([good[12] ^ 1]) + good[13:]
    status = p.FastSyncReadStatus(4, ids, signed=True)
    for bad, reason in ((flipped, p.RejectReason.CRC), (good[:-1], p.RejectReason.TRUNCATED),
                        (b"\x00" + good[:-1], p.RejectReason.HEADER)):
        with pytest.raises(p.FrameError) as info:
            status.unpack(bad)
        assert info.value.reason == reason
    with pytest.raises(p.ProtocolError):
        status.unpack(stranger)
    for bad in (flipped, good[:-1], stranger):
        assert _sdk_fast_read(bad, ids)[0] != sdk.COMM_SUCCESS


# --- the backend on a scripted bus ------------------------------------------------------------------
@pytest.fixture(autouse=True)
def _patient_reads(monkeypatch):
    """A reply's timeout of ~40 ms, not a pseudo-terminal's ~4: the scripted bus answers from a thread, which
    a loaded machine may not run within 4 ms, and these tests compare the two routes' traffic byte for byte
    (a late reply there is a retry on one route only). Silent replies are the faults' own, and wait it out."""
    from controller.dynamixel import port

    monkeypatch.setattr(port, "NO_ADAPTER_LATENCY_MS", 20.0)


class BankOnPty:
    """Emulated servos (`ServoBank`) answering on a pseudo-terminal from a thread, no wire timing.

    received : every byte the host wrote. `fault(instruction, edit, count)`: the replies to the next
    `count` packets of that instruction are rewritten by edit (bytes in, bytes out), as a bus fault would.
    """

    def __init__(self, models: dict[int, str], positions_ticks: dict[int, float]):
        self.bank = bank_from_models(models, positions_ticks)
        self.master, self._slave = os.openpty()
        tty.setraw(self._slave)
        self.port = os.ttyname(self._slave)
        self.received = bytearray()
        self.edit, self.edits, self.instruction = None, 0, None
        self._stop_r, self._stop_w = os.pipe()
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self):
        while self._stop_r not in select.select([self.master, self._stop_r], [], [])[0]:
            data = os.read(self.master, 4096)
            self.received += data
            for event in self.bank.parser.feed(data):
                reply = b"".join(r.data for r in self.bank.handle(event))
                hit = isinstance(event, p.InstructionPacket) and event.instruction == self.instruction
                if hit and self.edits > 0:
                    self.edits -= 1
                    reply = self.edit(reply)
                os.write(self.master, self._route(event, reply))

    def _route(self, event, reply: bytes) -> bytes:
        """The bytes that go out now for `event`'s reply (a subclass may hold them back or reorder them)."""
        return reply

    def fault(self, instruction: p.Instruction, edit, count: int):
        self.instruction, self.edit, self.edits = instruction, edit, count

    def close(self):
        os.write(self._stop_w, b"x")
        self._thread.join()
        for fd in (self.master, self._slave, self._stop_r, self._stop_w):
            os.close(fd)


class SdkRoute(DynamixelBackend):
    fast_path = False


def _rig(n: int):
    bones = [{"name": "base", "length": 0.05, "origin": [0, 0, 0], "tangent": [0, 0, 1], "normal": [1, 0, 0]}]
    for i in range(n):
        bones.append({"name": f"b{i}", "parent": "base", "length": 0.05, "attach": [0.05, 0.01 * i, 0],
                      "joint": {"name": f"j{i}", "axis": "binormal", "range_deg": [-90, 90],
                                "max_speed_dps": 180, "max_accel_dps2": 900,
                                "servo": {"id": i + 1, "model": "XM430-W350"}}})
    return rig_from_dict({"name": f"fast{n}", "on_fault": "continue", "bones": bones})


def _reencode(reply: bytes, change) -> bytes:
    """The reply with its blocks changed, every CRC made right (IDs may repeat, which encoders refuse)."""
    blocks = change(_blocks(reply))
    packet = bytearray(reply[:8])  # header, ID 0xFE, LEN, INST: the first block's ERR is the status ERR
    for servo_id, error, data in blocks:
        packet += bytes([error, servo_id]) + data
        packet += struct.pack("<H", p.crc16(bytes(packet)))
    return bytes(packet)


# name -> what the bus does to a Fast Sync Read's reply
FAST_FAULTS = {
    "none": lambda r: r,
    "crc": lambda r: r[:12] + bytes([r[12] ^ 0x10]) + r[13:],
    "short": lambda r: r[:-3],
    "silent": lambda r: b"",
    "stranger_id": lambda r: _reencode(r, lambda b: [b[0], (99, *b[1][1:]), *b[2:]]),
    "id_twice": lambda r: _reencode(r, lambda b: [b[0], (b[0][0], *b[1][1:]), *b[2:]]),
    "ids_swapped": lambda r: _reencode(r, lambda b: [b[1], b[0], *b[2:]]),
    "alert_bits": lambda r: _reencode(r, lambda b: [(i, e | p.ALERT_BIT, d) for i, e, d in b]),
    "error_number": lambda r: _reencode(r, lambda b: [b[0], (b[1][0], 7, b[1][2]), *b[2:]]),
    "noise_first": lambda r: b"\x00\xff\x13" + r,
    "twice": lambda r: r + r,
    "plain_status": lambda r: p.encode_status(1, 0, bytes(4)),
    "header_only": lambda r: r[:8],
}


def _packets(replies: bytes) -> list[bytes]:
    return [e.raw for e in p.PacketParser(inter_byte_timeout_s=None).feed(replies)]


def _replace(k: int, make):
    """The train with its packet k (from servo k + 1) replaced by make(its StatusPacket)."""
    def edit(replies):
        packets = _packets(replies)
        packets[k] = make(p.decode_packet(packets[k]))
        return b"".join(packets)
    return edit


# name -> what the bus does to the servos' replies to a plain Sync Read (of 1, 2 or 4 bytes)
SYNC_FAULTS = {
    "none": lambda r: r,
    "crc": lambda r: r[:20] + bytes([r[20] ^ 0x10]) + r[21:],
    "short": lambda r: r[:-1],
    "silent": lambda r: b"",
    "one_silent": _replace(1, lambda s: b""),
    "swapped": lambda r: b"".join((lambda q: [q[1], q[0], *q[2:]])(_packets(r))),
    "stuffed": _replace(1, lambda s: p.encode_status(2, 0, b"\xff\xff\xfd" + bytes(len(s.params) - 3))
                        if len(s.params) >= 3 else s.raw),
    "error_no_data": _replace(1, lambda s: p.encode_status(2, 7)),
    "alert_bit": _replace(2, lambda s: p.encode_status(3, p.ALERT_BIT, s.params)),
    "stranger": _replace(1, lambda s: p.encode_status(9, 0, s.params)),
    "noise_first": lambda r: b"\x00\xff\x13" + r,
}


def _run(backend_class, fault: str, edits: int, vanish: int | None = None, sync: bool = False):
    """Open a backend on a scripted bus, fault the replies to the next `edits` Fast Sync Reads (or plain
    Sync Reads: `sync`), read and write a few ticks: (per tick: positions, velocities, temperatures;
    the last errors; every byte sent after open)."""
    n = 4
    rig = _rig(n)
    positions = {i + 1: 1000.0 + 37 * i for i in range(n)}
    bus = BankOnPty({i + 1: "XM430-W350" for i in range(n)}, positions)
    backend = backend_class(rig, port=bus.port)
    clock = SimulatedClock()  # silence is timed on it: both routes lose a servo on the same tick
    backend.now = clock.now
    try:
        backend.open()
        backend.read_state()  # answered: so the bus has taken in every byte of the open
        start = len(bus.received)
        if sync:
            bus.fault(p.Instruction.SYNC_READ, SYNC_FAULTS[fault], edits)
        else:
            bus.fault(p.Instruction.FAST_SYNC_READ, FAST_FAULTS[fault], edits)
        if vanish is not None:
            bus.bank.vanish(vanish)
        ticks = []
        for k in range(edits + 6):  # 5 slow items in rotation: each read at least once after the faults
            clock.t += 1 / 64  # a tick, exact in binary
            state = backend.read_state()
            ticks.append([np.full(n, np.nan) if x is None else x  # None: not read yet
                          for x in (state.position, state.velocity, state.temperature_c)])
            backend.write_goals(np.full(n, 0.01 * k))
        backend.relax()
        backend.hold()
        backend.read_state()  # answered: so the bus has taken in every byte before it
        return np.array(ticks), state.errors, bytes(bus.received[start:])
    finally:
        backend.close()
        bus.close()


def _same(ours, theirs):
    np.testing.assert_array_equal(ours[0], theirs[0])  # positions, velocities, temperatures, tick by tick
    assert ours[1] == theirs[1]
    assert ours[2] == theirs[2]  # the same packets, retries and fallbacks, byte for byte


@pytest.mark.parametrize("fault", sorted(FAST_FAULTS))
def test_a_faulty_fast_sync_read_reply_comes_to_what_it_came_to_through_the_sdk(fault):
    # 4 faulty ticks: past FAST_READ_FAILURES, so the switch to plain Sync Read is compared too.
    _same(_run(DynamixelBackend, fault, edits=4), _run(SdkRoute, fault, edits=4))


@pytest.mark.parametrize("fault", sorted(SYNC_FAULTS))
def test_faulty_sync_read_replies_come_to_what_they_came_to_through_the_sdk(fault):
    # The rotating slow items: 5 faulty ticks, one of each (1, 2 and 4-byte registers).
    _same(_run(DynamixelBackend, fault, edits=5, sync=True), _run(SdkRoute, fault, edits=5, sync=True))


@pytest.mark.slow  # ~40 silent reads, each waiting out its timeout, on both routes
def test_a_vanished_servo_is_found_and_reported_as_through_the_sdk():
    ours, theirs = _run(DynamixelBackend, "none", 6, vanish=3), _run(SdkRoute, "none", 6, vanish=3)
    assert "servo 3 stopped answering" in ours[1][2]
    _same(ours, theirs)


def test_a_good_reply_gives_the_servos_positions_in_one_transaction():
    ticks, errors, wire = _run(DynamixelBackend, "none", 0)
    want = ((1000.0 + 37 * np.arange(4)) - 2048) * 2 * np.pi / 4096
    np.testing.assert_allclose(ticks[0][0], want)
    assert errors == ("",) * 4
    events = p.PacketParser(inter_byte_timeout_s=None).feed(wire)
    kinds = [e.instruction for e in events]
    assert kinds[:3] == [p.Instruction.FAST_SYNC_READ, p.Instruction.SYNC_READ, p.Instruction.SYNC_WRITE]
    assert p.Instruction.READ not in kinds  # nobody needed asking on their own

