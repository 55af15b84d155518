"""sim/servo_emulator.py: every instruction, every status error, EEPROM lock, status return level,
reboot / factory reset, byte stuffing, motion profiles, faults, and line-noise robustness.

Pure and fast: packets are built with controller.dynamixel.protocol and fed to a ServoBank; no
process, no pty, no clock.
"""

from __future__ import annotations

import math
import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.dynamixel import protocol as p
from controller.dynamixel.protocol import ALERT_BIT, BROADCAST_ID, FrameError, Instruction, StatusError
from controller.dynamixel.tables import (
    BAUD_CODE_BY_RATE,
    CONTROL_TABLES,
    DEFAULTS,
    HardwareError,
    Item,
    MovingStatus,
    OperatingMode,
)
from kinematics.servos import SERVO_MODELS
from sim.emulated_servo import EmulatedServo
from sim.servo_emulator import ServoBank, bank_from_models
from sim.servo_profile import trapezoid_step

PROPERTY = settings(max_examples=60, derandomize=True, deadline=None)
XM = "XM430-W350"
XM_TABLE = CONTROL_TABLES[XM]
INDIRECT_DATA_1 = 224  # XM430 Indirect Data 1..28: plain RW bytes
TICKS_PER_S_PER_RPM = 4096 / 60.0


def addr(item: Item) -> int:
    return XM_TABLE[item].address


def i32(value: int) -> bytes:
    return struct.pack("<i", value)


def status(reply) -> p.StatusPacket:
    packet = p.decode_packet(reply.data)
    assert isinstance(packet, p.StatusPacket)
    return packet


def one(bank: ServoBank, packet: bytes) -> p.StatusPacket:
    replies = bank.receive(packet)
    assert len(replies) == 1, replies
    return status(replies[0])


def frame(id: int, instruction: int, params: bytes) -> bytes:
    """An instruction packet framed WITHOUT byte stuffing, as dynamixel_sdk 4.1.0 sends it."""
    body = bytes([instruction]) + params
    head = p.HEADER + bytes([id]) + struct.pack("<H", len(body) + 2) + body
    return head + struct.pack("<H", p.crc16(head))


@pytest.fixture
def bank() -> ServoBank:
    return ServoBank({1: XM, 2: XM, 3: "XL430-W250"})


def torque_on(bank: ServoBank, id: int = 1) -> None:
    assert one(bank, p.write(id, addr(Item.TORQUE_ENABLE), b"\x01")).error == 0


# --- the table ---------------------------------------------------------------------------------------------
def test_a_new_servo_holds_its_factory_defaults():
    servo = EmulatedServo(7, XM, position_ticks=1000)
    for item, value in DEFAULTS[XM].items():
        expected = 7 if item is Item.ID else value
        assert servo.read(item) == expected, item
    assert servo.read(Item.FIRMWARE_VERSION) > 0
    assert servo.read(Item.PRESENT_POSITION) == 1000
    assert servo.read(Item.GOAL_POSITION) == 1000  # boots with goal = present
    assert servo.read(Item.GOAL_CURRENT) == DEFAULTS[XM][Item.CURRENT_LIMIT]
    assert servo.read(Item.PRESENT_INPUT_VOLTAGE) == 120


def test_direct_access_checks_size_and_item():
    servo = EmulatedServo(1, "XL430-W250")
    with pytest.raises(ValueError, match="does not fit"):
        servo.write(Item.LED, 256)
    with pytest.raises(KeyError, match="no goal_current"):
        servo.read(Item.GOAL_CURRENT)
    with pytest.raises(ValueError, match="unknown servo model"):
        EmulatedServo(1, "XM999")
    servo.write(Item.PRESENT_TEMPERATURE, 50)  # direct writes skip the read-only check
    assert servo.read(Item.PRESENT_TEMPERATURE) == 50


# --- instructions ---------------------------------------------------------------------------------------
def test_ping_answers_model_number_and_firmware(bank):
    reply = one(bank, p.ping(3))
    assert reply.id == 3 and reply.error == 0
    model_number, firmware = p.parse_ping_status(reply.params)
    assert model_number == SERVO_MODELS["XL430-W250"].model_number and firmware > 0
    assert bank.receive(p.ping(9)) == []  # nobody has id 9


def test_broadcast_ping_every_servo_answers_in_id_order():
    bank = ServoBank({5: XM, 2: XM, 9: "XL330-M288"})
    bank.servo(9).write(Item.STATUS_RETURN_LEVEL, 0)  # ping is answered at every level
    replies = bank.receive(p.ping(BROADCAST_ID))
    assert [status(r).id for r in replies] == [2, 5, 9]
    assert [r.servo_id for r in replies] == [2, 5, 9]


def test_read_and_write(bank):
    reply = one(bank, p.read(1, addr(Item.MODEL_NUMBER), 2))
    assert struct.unpack("<H", reply.params)[0] == SERVO_MODELS[XM].model_number
    reply = one(bank, p.write(1, addr(Item.GOAL_POSITION), i32(3000)))
    assert reply.error == 0 and reply.params == b""
    assert bank.servo(1).read(Item.GOAL_POSITION) == 3000
    # One read may span several items and the gaps between them (read as 0).
    reply = one(bank, p.read(1, addr(Item.GOAL_POSITION), 12))
    assert struct.unpack_from("<i", reply.params)[0] == 3000
    # A write may span several whole items.
    data = bytes([1]) + bytes([1])  # Torque Enable 64, LED 65
    assert one(bank, p.write(1, addr(Item.TORQUE_ENABLE), data)).error == 0
    assert bank.servo(1).read(Item.LED) == 1 and bank.servo(1).torque_on


def test_a_write_that_changes_id_is_answered_from_the_old_id(bank):
    reply = one(bank, p.write(2, addr(Item.ID), bytes([20])))
    assert reply.id == 2 and reply.error == 0
    assert bank.receive(p.ping(2)) == []
    assert one(bank, p.ping(20)).id == 20


def test_reg_write_waits_for_action(bank):
    servo = bank.servo(1)
    assert one(bank, p.reg_write(1, addr(Item.GOAL_POSITION), i32(1500))).error == 0
    assert servo.read(Item.GOAL_POSITION) == 2048
    assert servo.read(Item.REGISTERED_INSTRUCTION) == 1
    assert one(bank, p.action(1)).error == 0
    assert servo.read(Item.GOAL_POSITION) == 1500
    assert servo.read(Item.REGISTERED_INSTRUCTION) == 0
    # Action with nothing registered is an instruction error.
    assert one(bank, p.action(1)).error == StatusError.INSTRUCTION
    # A broadcast Action fires every registered write, with no reply.
    one(bank, p.reg_write(1, addr(Item.LED), b"\x01"))
    one(bank, p.reg_write(2, addr(Item.LED), b"\x01"))
    assert bank.receive(p.action(BROADCAST_ID)) == []
    assert bank.servo(1).read(Item.LED) == bank.servo(2).read(Item.LED) == 1
    # A refused reg write registers nothing.
    assert one(bank, p.reg_write(1, addr(Item.PRESENT_POSITION), i32(0))).error == StatusError.ACCESS
    assert servo.registered is None


def test_sync_write_and_sync_read(bank):
    assert bank.receive(p.sync_write(addr(Item.GOAL_POSITION), 4, {1: i32(100), 2: i32(200)})) == []
    assert bank.servo(1).read(Item.GOAL_POSITION) == 100
    assert bank.servo(2).read(Item.GOAL_POSITION) == 200
    replies = bank.receive(p.sync_read(addr(Item.GOAL_POSITION), 4, [2, 1, 9]))  # 9 is absent
    assert [(status(r).id, struct.unpack("<i", status(r).params)[0]) for r in replies] == [(2, 200), (1, 100)]


def test_bulk_write_and_bulk_read(bank):
    writes = [(1, addr(Item.GOAL_POSITION), i32(1234)), (3, addr(Item.LED), b"\x01")]
    assert bank.receive(p.bulk_write(writes)) == []
    replies = bank.receive(p.bulk_read([(3, addr(Item.LED), 1), (1, addr(Item.GOAL_POSITION), 4)]))
    assert [status(r).id for r in replies] == [3, 1]
    assert status(replies[0]).params == b"\x01"
    assert struct.unpack("<i", status(replies[1]).params)[0] == 1234


def test_fast_sync_read_is_one_combined_packet(bank):
    bank.servo(2).write(Item.GOAL_POSITION, 77)
    replies = bank.receive(p.fast_sync_read(addr(Item.GOAL_POSITION), 4, [1, 2, 3]))
    assert len(replies) == 1
    blocks = p.decode_fast_sync_read_status(replies[0].data, 4)
    assert [(b.id, b.error, struct.unpack("<i", b.data)[0]) for b in blocks] == [(1, 0, 2048), (2, 0, 77), (3, 0, 2048)]


def test_fast_bulk_read_is_one_combined_packet(bank):
    requests = [(1, addr(Item.GOAL_POSITION), 4), (3, addr(Item.MODEL_NUMBER), 2)]
    replies = bank.receive(p.fast_bulk_read(requests))
    blocks = p.decode_fast_bulk_read_status(replies[0].data, [4, 2])
    assert [b.id for b in blocks] == [1, 3]
    assert struct.unpack("<H", blocks[1].data)[0] == SERVO_MODELS["XL430-W250"].model_number


def test_fast_sync_read_with_a_missing_servo_is_cut_short(bank):
    bank.vanish(2)
    replies = bank.receive(p.fast_sync_read(addr(Item.GOAL_POSITION), 4, [1, 2, 3]))
    assert len(replies) == 1
    with pytest.raises(FrameError):
        p.decode_packet(replies[0].data)  # LEN promises three blocks, two came
    assert bank.receive(p.fast_sync_read(addr(Item.GOAL_POSITION), 4, [2, 1])) == []  # no header


def test_broadcast_write_reaches_every_servo_silently(bank):
    assert bank.receive(p.write(BROADCAST_ID, addr(Item.LED), b"\x01")) == []
    assert all(s.read(Item.LED) == 1 for s in bank.servos)


def test_clear_and_backup(bank):
    servo = bank.servo(1)
    servo.write(Item.OPERATING_MODE, OperatingMode.EXTENDED_POSITION)
    servo.set_present_position_ticks(4096 * 3 + 100)
    assert one(bank, p.clear_multi_turn(1)).error == 0
    assert servo.read(Item.PRESENT_POSITION) == 100
    assert one(bank, p.control_table_backup(1, p.BACKUP_RESTORE)).error == StatusError.RESULT_FAIL  # none stored
    assert one(bank, p.control_table_backup(1, p.BACKUP_STORE)).error == 0
    servo.write(Item.RETURN_DELAY_TIME, 10)
    assert one(bank, p.control_table_backup(1, p.BACKUP_RESTORE)).error == 0
    assert servo.read(Item.RETURN_DELAY_TIME) == 250


# --- every status error number ----------------------------------------------------------------------------
def _moving(bank):
    torque_on(bank)
    one(bank, p.write(1, addr(Item.PROFILE_VELOCITY), i32(10)))
    one(bank, p.write(1, addr(Item.GOAL_POSITION), i32(3000)))
    bank.step(0.05)


def _velocity_mode(bank):
    bank.servo(1).write(Item.OPERATING_MODE, OperatingMode.VELOCITY)


ERROR_CASES = [
    # (name, setup, packet to servo 1, status error)
    ("clear while moving", _moving, p.clear_multi_turn(1), StatusError.RESULT_FAIL),
    ("undefined instruction", None, frame(1, 0x7F, b""), StatusError.INSTRUCTION),
    ("sync read sent to one id", None, frame(1, Instruction.SYNC_READ, struct.pack("<HH", 132, 4) + b"\x01"),
     StatusError.INSTRUCTION),
    ("bad CRC", None, p.ping(1)[:-1] + bytes([p.ping(1)[-1] ^ 0x55]), StatusError.CRC),
    ("torque enable 2", None, p.write(1, addr(Item.TORQUE_ENABLE), b"\x02"), StatusError.DATA_RANGE),
    ("operating mode 2", None, p.write(1, addr(Item.OPERATING_MODE), b"\x02"), StatusError.DATA_RANGE),
    ("id 253", None, p.write(1, addr(Item.ID), bytes([253])), StatusError.DATA_RANGE),
    ("baud code 9", None, p.write(1, addr(Item.BAUD_RATE), bytes([9])), StatusError.DATA_RANGE),
    ("factory reset option 3", None, frame(1, Instruction.FACTORY_RESET, b"\x03"), StatusError.DATA_RANGE),
    ("2 bytes into a 4-byte item", None, p.write(1, addr(Item.GOAL_POSITION), b"\x00\x08"), StatusError.DATA_LENGTH),
    ("write starting inside an item", None, p.write(1, addr(Item.GOAL_POSITION) + 1, b"\x00"), StatusError.DATA_LENGTH),
    ("ping with parameters", None, frame(1, Instruction.PING, b"\x00"), StatusError.DATA_LENGTH),
    ("read with 3 parameter bytes", None, frame(1, Instruction.READ, b"\x84\x00\x04"), StatusError.DATA_LENGTH),
    ("write without data", None, frame(1, Instruction.WRITE, b"\x74\x00"), StatusError.DATA_LENGTH),
    ("goal above max position limit", None, p.write(1, addr(Item.GOAL_POSITION), i32(4096)), StatusError.DATA_LIMIT),
    ("goal below min position limit", None, p.write(1, addr(Item.GOAL_POSITION), i32(-1)), StatusError.DATA_LIMIT),
    ("goal velocity above velocity limit", _velocity_mode, p.write(1, addr(Item.GOAL_VELOCITY), i32(201)),
     StatusError.DATA_LIMIT),
    ("write to read-only present position", None, p.write(1, addr(Item.PRESENT_POSITION), i32(0)), StatusError.ACCESS),
    ("write to an address no item holds", None, p.write(1, 14, b"\x00"), StatusError.ACCESS),
    ("EEPROM while torque is on", torque_on, p.write(1, addr(Item.RETURN_DELAY_TIME), b"\x00"), StatusError.ACCESS),
    ("read past the end of the table", None, p.read(1, 660, 10), StatusError.ACCESS),
]


@pytest.mark.parametrize("name, setup, packet, error", ERROR_CASES, ids=[c[0] for c in ERROR_CASES])
def test_status_error_numbers(bank, name, setup, packet, error):
    if setup:
        setup(bank)
    before = bytes(bank.servo(1).control)
    reply = one(bank, packet)
    assert reply.id == 1
    assert reply.error == error
    if error not in (StatusError.RESULT_FAIL,):
        assert bytes(bank.servo(1).control) == before  # a refused instruction changes nothing


def test_a_refused_read_answers_zeros_of_the_asked_length(bank):
    reply = one(bank, p.read(1, 660, 10))
    assert reply.error == StatusError.ACCESS and reply.params == bytes(10)


def test_eeprom_is_locked_while_torque_is_on(bank):
    torque_on(bank)
    assert one(bank, p.write(1, addr(Item.MAX_POSITION_LIMIT), i32(3000))).error == StatusError.ACCESS
    assert one(bank, p.write(1, addr(Item.TORQUE_ENABLE), b"\x00")).error == 0
    assert one(bank, p.write(1, addr(Item.MAX_POSITION_LIMIT), i32(3000))).error == 0
    # The new limit refuses goals above it.
    assert one(bank, p.write(1, addr(Item.GOAL_POSITION), i32(3001))).error == StatusError.DATA_LIMIT
    assert one(bank, p.write(1, addr(Item.GOAL_POSITION), i32(3000))).error == 0


def test_extended_position_mode_takes_multi_turn_goals(bank):
    bank.servo(1).write(Item.OPERATING_MODE, OperatingMode.EXTENDED_POSITION)
    assert one(bank, p.write(1, addr(Item.GOAL_POSITION), i32(-40_000))).error == 0
    assert one(bank, p.write(1, addr(Item.GOAL_POSITION), i32(1_048_576))).error == StatusError.DATA_LIMIT


def test_bad_crc_to_broadcast_or_a_missing_servo_gets_no_answer(bank):
    for packet in (p.ping(BROADCAST_ID), p.ping(9)):
        assert bank.receive(packet[:-1] + bytes([packet[-1] ^ 1])) == []


def test_broadcast_instructions_with_bad_parameters_are_ignored(bank):
    assert bank.receive(frame(BROADCAST_ID, Instruction.SYNC_WRITE, b"\x74\x00\x04\x00\x01\x00")) == []
    assert bank.receive(frame(BROADCAST_ID, Instruction.WRITE, b"\x41\x00")) == []


# --- alert bit, hardware errors, reboot ---------------------------------------------------------------------
def test_hardware_error_sets_the_alert_bit_and_shuts_torque_down(bank):
    torque_on(bank)
    bank.raise_hardware_error(1, HardwareError.OVERLOAD)  # in Shutdown's default bits
    reply = one(bank, p.read(1, addr(Item.HARDWARE_ERROR_STATUS), 1))
    assert reply.error == ALERT_BIT and reply.params == bytes([HardwareError.OVERLOAD])
    assert not bank.servo(1).torque_on
    # Torque stays off until a reboot (the write is acknowledged, the alert bit tells).
    assert one(bank, p.write(1, addr(Item.TORQUE_ENABLE), b"\x01")).error == ALERT_BIT
    assert not bank.servo(1).torque_on
    # Errors answered while the alert is up carry both.
    assert one(bank, p.write(1, addr(Item.PRESENT_POSITION), i32(0))).error == ALERT_BIT | StatusError.ACCESS
    assert one(bank, p.ping(2)).error == 0  # the others are fine


def test_a_hardware_error_outside_shutdown_keeps_torque_on(bank):
    torque_on(bank)
    bank.raise_hardware_error(1, HardwareError.INPUT_VOLTAGE)  # not in the XM430's default Shutdown (52)
    assert bank.servo(1).torque_on
    assert one(bank, p.ping(1)).error == ALERT_BIT


def test_reboot_clears_the_error_and_turns_torque_off_keeping_eeprom(bank):
    servo = bank.servo(1)
    servo.write(Item.RETURN_DELAY_TIME, 0)  # EEPROM
    torque_on(bank)
    one(bank, p.write(1, addr(Item.LED), b"\x01"))
    one(bank, p.write(1, addr(Item.GOAL_POSITION), i32(2100)))
    bank.raise_hardware_error(1, HardwareError.ELECTRICAL_SHOCK)
    reply = one(bank, p.reboot(1))
    assert reply.error == ALERT_BIT  # sent before the reboot
    assert servo.hardware_error == 0 and not servo.torque_on
    assert servo.read(Item.LED) == 0
    assert servo.read(Item.RETURN_DELAY_TIME) == 0
    assert servo.read(Item.GOAL_POSITION) == servo.read(Item.PRESENT_POSITION)
    assert one(bank, p.ping(1)).error == 0
    torque_on(bank)
    assert servo.torque_on


@pytest.mark.parametrize("option, keeps_id, keeps_baud",
                         [(0xFF, False, False), (0x01, True, False), (0x02, True, True)])
def test_factory_reset_options(option, keeps_id, keeps_baud):
    bank = bank_from_models({5: XM}, baud_bps=1_000_000)
    servo = bank.servo(5)
    servo.write(Item.RETURN_DELAY_TIME, 0)
    servo.write(Item.MAX_POSITION_LIMIT, 3000)
    servo.write(Item.LED, 1)
    assert one(bank, p.factory_reset(5, option)).error == 0
    assert servo.id == (5 if keeps_id else 1)
    assert servo.read(Item.BAUD_RATE) == (BAUD_CODE_BY_RATE[1_000_000] if keeps_baud else DEFAULTS[XM][Item.BAUD_RATE])
    assert servo.read(Item.RETURN_DELAY_TIME) == 250
    assert servo.read(Item.MAX_POSITION_LIMIT) == 4095
    assert servo.read(Item.LED) == 0


def test_broadcast_factory_reset_of_everything_is_ignored(bank):
    for s in bank.servos:
        s.write(Item.RETURN_DELAY_TIME, 0)
    assert bank.receive(p.factory_reset(BROADCAST_ID, 0xFF)) == []
    assert all(s.read(Item.RETURN_DELAY_TIME) == 0 for s in bank.servos)
    assert bank.receive(p.factory_reset(BROADCAST_ID, 0x02)) == []
    assert all(s.read(Item.RETURN_DELAY_TIME) == 250 for s in bank.servos)
    assert bank.ids == [1, 2, 3]


# --- status return level ------------------------------------------------------------------------------------
@pytest.mark.parametrize("level, answers_read, answers_write", [(0, False, False), (1, True, False), (2, True, True)])
def test_status_return_level(bank, level, answers_read, answers_write):
    bank.servo(1).write(Item.STATUS_RETURN_LEVEL, level)
    assert len(bank.receive(p.ping(1))) == 1
    assert len(bank.receive(p.read(1, addr(Item.LED), 1))) == int(answers_read)
    assert len(bank.receive(p.sync_read(addr(Item.LED), 1, [1]))) == int(answers_read)
    assert len(bank.receive(p.write(1, addr(Item.LED), b"\x01"))) == int(answers_write)
    assert bank.servo(1).read(Item.LED) == 1  # executed either way
    # Errors are not answered either when the level says so.
    assert len(bank.receive(p.write(1, addr(Item.PRESENT_POSITION), i32(0)))) == int(answers_write)


# --- byte stuffing ------------------------------------------------------------------------------------------
NASTY = b"\xff\xff\xfd\x00"  # a header inside the data


@pytest.mark.parametrize("how", ["stuffed", "unstuffed"])
def test_a_value_that_looks_like_a_header_survives_the_trip(bank, how):
    params = struct.pack("<H", INDIRECT_DATA_1) + NASTY
    packet = p.write(1, INDIRECT_DATA_1, NASTY) if how == "stuffed" else frame(1, Instruction.WRITE, params)
    assert (b"\xff\xff\xfd\xfd" in packet) == (how == "stuffed")
    assert one(bank, packet).error == 0
    assert bank.servo(1).read_bytes(INDIRECT_DATA_1, 4) == NASTY
    reply = bank.receive(p.read(1, INDIRECT_DATA_1, 4))[0]
    assert b"\xff\xff\xfd\xfd" in reply.data  # the status is stuffed on the wire
    assert status(reply).params == NASTY


def test_a_sync_write_with_a_header_in_its_data_unstuffed(bank):
    params = struct.pack("<HH", INDIRECT_DATA_1, 4) + b"\x01" + NASTY + b"\x02" + NASTY
    assert bank.receive(frame(BROADCAST_ID, Instruction.SYNC_WRITE, params)) == []
    assert bank.servo(2).read_bytes(INDIRECT_DATA_1, 4) == NASTY


# --- robustness: line noise and malformed packets -----------------------------------------------------------
def _valid_writes(rng, n):
    """n well-formed instruction packets (writes that succeed, refused ones, reads, pings)."""
    packets = []
    for _ in range(n):
        id = int(rng.integers(1, 4))
        kind = rng.integers(0, 6)
        if kind == 0:
            packets.append(p.write(id, addr(Item.LED), bytes([int(rng.integers(0, 2))])))
        elif kind == 1:
            packets.append(p.write(id, addr(Item.GOAL_POSITION), i32(int(rng.integers(0, 4096)))))
        elif kind == 2:
            packets.append(p.write(id, INDIRECT_DATA_1, rng.integers(0, 256, 4, dtype=np.uint8).tobytes()))
        elif kind == 3:
            packets.append(p.read(id, addr(Item.GOAL_POSITION), 4))
        elif kind == 4:
            packets.append(p.write(id, addr(Item.GOAL_POSITION), b"\x01\x02"))  # data length error
        else:
            packets.append(frame(id, int(rng.choice([0x07, 0x30, 0x77])), b"\x00"))  # undefined instruction
    return packets


def _malformed(rng, packet):
    """A broken copy of a valid packet: bad CRC, absurd LEN, truncated, or plain noise."""
    kind = rng.integers(0, 4)
    if kind == 0:
        return packet[:-2] + bytes([packet[-2] ^ 0xA5, packet[-1]])
    if kind == 1:
        return packet[:5] + struct.pack("<H", int(rng.choice([0, 1, 2, 1025, 0xFFFF]))) + packet[7:]
    if kind == 2:
        return packet[: int(rng.integers(1, len(packet) - 1))]
    return rng.integers(0, 256, int(rng.integers(1, 200)), dtype=np.uint8).tobytes()


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_line_noise_and_malformed_packets_change_nothing(seed):
    rng = np.random.default_rng(seed)
    noisy, clean = ServoBank({1: XM, 2: XM, 3: "XL430-W250"}), ServoBank({1: XM, 2: XM, 3: "XL430-W250"})
    valid = _valid_writes(rng, 300)
    got, want = [], []
    now = 0.0
    noise_bytes = 0
    for packet in valid:
        junk = _malformed(rng, packet)
        noise_bytes += len(junk)
        # Sometimes the line goes quiet after the junk: the parser times a half packet out.
        got += noisy.receive(junk, now)
        now += 0.01 if rng.random() < 0.3 else 1e-5
        got += noisy.receive(packet, now)
        now += 1e-5
        want += clean.receive(packet)
    got += noisy.poll(now + 1.0)
    assert noise_bytes > 5000
    for a, b in zip(noisy.servos, clean.servos):
        assert bytes(a.control) == bytes(b.control)
    # Every valid packet got its answer; the extra answers are CRC errors for broken frames.
    answers = [r.data for r in got if status(r).error_number != StatusError.CRC]
    assert answers == [r.data for r in want]
    assert noisy.rejected > 0
    for id in (1, 2, 3):
        assert one(noisy, p.ping(id)).error == 0


@PROPERTY
@given(st.binary(min_size=1, max_size=600))
def test_arbitrary_bytes_never_break_a_servo(data):
    bank = ServoBank({1: XM})
    before = bytes(bank.servo(1).control)
    bank.receive(data, 0.0)
    bank.receive(b"\xff\xff\xfd\x00\x01" + data[:40], 0.0)  # a header followed by junk
    bank.poll(1.0)
    assert bytes(bank.servo(1).control) == before
    assert one(bank, p.ping(1)).error == 0


def test_a_packet_split_across_feeds_is_assembled_but_a_stalled_one_is_dropped(bank):
    packet = p.write(1, addr(Item.LED), b"\x01")
    assert bank.receive(packet[:5], 0.0) == []
    assert len(bank.receive(packet[5:], 0.001)) == 1  # within the 1.5 ms inter-byte timeout
    packet = p.write(1, addr(Item.LED), b"\x00")
    assert bank.receive(packet[:5], 1.0) == []
    assert bank.receive(packet[5:], 1.01) == []  # 10 ms later: the first half was dropped
    assert bank.servo(1).read(Item.LED) == 1


# --- motion -------------------------------------------------------------------------------------------------
def run(bank, seconds, dt=1e-3):
    for _ in range(round(seconds / dt)):
        bank.step(dt)


def test_trapezoid_reaches_the_goal_in_the_textbook_time():
    v, a, d = 1000.0, 4000.0, 2000.0  # ticks/s, ticks/s^2, ticks
    expected = d / v + v / a  # cruise + one ramp
    pos, vel, t, dt = 0.0, 0.0, 0.0, 1e-4
    top = 0.0
    while pos != d:
        pos, vel = trapezoid_step(pos, vel, d, v, a, dt)
        top = max(top, vel)
        t += dt
    assert t == pytest.approx(expected, rel=0.01)
    assert top == pytest.approx(v)
    # Unlimited acceleration: constant speed from the first step; a short move never cruises.
    assert trapezoid_step(0.0, 0.0, 100.0, 500.0, math.inf, 0.01) == (5.0, 500.0)
    assert trapezoid_step(0.0, 0.0, 1.0, 500.0, math.inf, 0.01) == (1.0, 0.0)


def test_goal_moves_present_position_at_the_profile_velocity(bank):
    servo = bank.servo(1)
    torque_on(bank)
    one(bank, p.write(1, addr(Item.PROFILE_VELOCITY), i32(50)))  # 11.45 rev/min
    one(bank, p.write(1, addr(Item.PROFILE_ACCELERATION), i32(100)))  # 21458 rev/min^2
    one(bank, p.write(1, addr(Item.GOAL_POSITION), i32(2048 + 1000)))
    v = 50 * 0.229 * TICKS_PER_S_PER_RPM
    a = 100 * 214.577 * 4096 / 3600
    run(bank, 0.5)
    assert servo.read(Item.PRESENT_VELOCITY) == 50
    assert servo.read(Item.MOVING) == 1
    assert servo.read(Item.MOVING_STATUS) & MovingStatus.PROFILE_ONGOING
    expected = 2048 + v * (0.5 - v / a / 2)
    assert servo.read(Item.PRESENT_POSITION) == pytest.approx(expected, abs=3)
    run(bank, 1000 / v + v / a - 0.5 + 0.01)
    assert servo.read(Item.PRESENT_POSITION) == 3048
    assert servo.read(Item.MOVING) == 0 and servo.read(Item.PRESENT_VELOCITY) == 0
    assert servo.read(Item.MOVING_STATUS) & MovingStatus.IN_POSITION


def test_profile_velocity_zero_runs_at_the_models_top_speed(bank):
    servo = bank.servo(1)
    torque_on(bank)
    one(bank, p.write(1, addr(Item.GOAL_POSITION), i32(4000)))
    bank.step(0.1)
    top_rpm = min(SERVO_MODELS[XM].no_load_speed_rpm, DEFAULTS[XM][Item.VELOCITY_LIMIT] * 0.229)
    assert servo.position_ticks - 2048 == pytest.approx(top_rpm * TICKS_PER_S_PER_RPM * 0.1)


def test_time_based_profile_takes_the_given_time(bank):
    servo = bank.servo(1)
    servo.write(Item.DRIVE_MODE, 0x04)
    torque_on(bank)
    one(bank, p.write(1, addr(Item.PROFILE_VELOCITY), i32(800)))  # ms for the whole move
    one(bank, p.write(1, addr(Item.PROFILE_ACCELERATION), i32(200)))  # ms of ramp
    one(bank, p.write(1, addr(Item.GOAL_POSITION), i32(2048 + 600)))
    run(bank, 0.78)
    assert servo.read(Item.MOVING) == 1
    run(bank, 0.04)
    assert servo.read(Item.PRESENT_POSITION) == 2648


def test_velocity_mode_follows_goal_velocity(bank):
    servo = bank.servo(1)
    servo.write(Item.OPERATING_MODE, OperatingMode.VELOCITY)
    torque_on(bank)
    one(bank, p.write(1, addr(Item.GOAL_VELOCITY), i32(-100)))
    run(bank, 0.2)
    assert servo.read(Item.PRESENT_VELOCITY) == -100
    assert servo.position_ticks == pytest.approx(2048 - 100 * 0.229 * TICKS_PER_S_PER_RPM * 0.2, rel=1e-6)


def test_torque_off_the_servo_stays_but_a_hand_can_move_it(bank):
    servo = bank.servo(1)
    one(bank, p.write(1, addr(Item.GOAL_POSITION), i32(3000)))
    run(bank, 0.1)
    assert servo.read(Item.PRESENT_POSITION) == 2048
    bank.set_present_position_ticks(1, 1500)
    assert one(bank, p.read(1, addr(Item.PRESENT_POSITION), 4)).params == i32(1500)
    torque_on(bank)  # goal becomes present: no jump
    run(bank, 0.1)
    assert servo.read(Item.PRESENT_POSITION) == 1500 == servo.read(Item.GOAL_POSITION)
    bank.set_present_position_ticks(1, 1400)  # pushed with torque on: it pulls back
    run(bank, 0.2)
    assert servo.read(Item.PRESENT_POSITION) == 1500


def test_realtime_tick_counts_milliseconds_and_wraps(bank):
    servo = bank.servo(2)
    run(bank, 0.25, dt=0.005)
    assert servo.read(Item.REALTIME_TICK) == pytest.approx(250, abs=1)
    bank.step(32.767)
    assert 240 <= servo.read(Item.REALTIME_TICK) <= 251


def test_homing_offset_shifts_present_position(bank):
    servo = bank.servo(1)
    assert one(bank, p.write(1, addr(Item.HOMING_OFFSET), i32(100))).error == 0
    assert servo.read(Item.PRESENT_POSITION) == 2148


def test_a_motion_of_your_own_drives_the_servos():
    def teleport(bank, dt_s):  # what a MuJoCo model would do, in one line
        commands = bank.commands()
        bank.set_state({id: c.goal_position_ticks for id, c in commands.items() if c.torque_on},
                       currents={id: 42 for id in commands})

    bank = ServoBank({1: XM, 2: XM}, motion=teleport)
    torque_on(bank, 1)
    one(bank, p.write(1, addr(Item.GOAL_POSITION), i32(100)))
    one(bank, p.write(2, addr(Item.GOAL_POSITION), i32(100)))
    bank.step(1e-3)
    assert bank.servo(1).read(Item.PRESENT_POSITION) == 100
    assert bank.servo(1).read(Item.PRESENT_CURRENT) == 42
    assert bank.servo(2).read(Item.PRESENT_POSITION) == 2048  # torque off: the motion left it
    command = bank.servo(1).command()
    assert command.torque_on and command.mode == OperatingMode.POSITION and command.goal_position_ticks == 100


# --- faults -------------------------------------------------------------------------------------------------
def test_dropped_replies(bank):
    bank.drop_replies(1, count=2)
    assert bank.receive(p.ping(1)) == []
    assert len(bank.receive(p.ping(2))) == 1  # only servo 1's
    assert bank.receive(p.ping(1)) == []
    assert len(bank.receive(p.ping(1))) == 1
    bank.drop_replies(count=None)
    assert bank.receive(p.ping(1)) == bank.receive(p.ping(3)) == []
    bank.clear_faults()
    assert len(bank.receive(p.ping(1))) == 1


def test_corrupted_crc_and_delayed_reply(bank):
    bank.corrupt_next_crc(2)
    with pytest.raises(FrameError) as err:
        p.decode_packet(bank.receive(p.ping(2))[0].data)
    assert err.value.reason == p.RejectReason.CRC
    status(bank.receive(p.ping(2))[0])  # only the next one
    bank.delay_replies(0.05, id=1)
    assert bank.receive(p.ping(1))[0].extra_delay_s == 0.05
    assert bank.receive(p.ping(1))[0].extra_delay_s == 0.0


def test_a_servo_vanishes_and_comes_back_booted(bank):
    torque_on(bank, 2)
    bank.vanish(2)
    assert bank.receive(p.ping(2)) == []
    assert [status(r).id for r in bank.receive(p.ping(BROADCAST_ID))] == [1, 3]
    bank.reappear(2)
    assert one(bank, p.ping(2)).error == 0
    assert not bank.servo(2).torque_on


def test_overheating_latches_and_shuts_torque_down(bank):
    servo = bank.servo(1)
    torque_on(bank)
    bank.heat(1, 75)
    assert servo.hardware_error == 0 and servo.read(Item.PRESENT_TEMPERATURE) == 75
    bank.heat(1, 81)  # Temperature Limit 80
    assert servo.hardware_error == HardwareError.OVERHEATING and not servo.torque_on
    bank.heat(1, 40)
    bank.step(0.01)
    assert servo.hardware_error == HardwareError.OVERHEATING  # latched
    assert one(bank, p.ping(1)).error == ALERT_BIT
    one(bank, p.reboot(1))
    assert servo.hardware_error == 0


def test_servos_at_another_baud_rate_do_not_hear():
    bank = bank_from_models({1: XM, 2: XM}, baud_bps=1_000_000)
    bank.servo(2).write(Item.BAUD_RATE, BAUD_CODE_BY_RATE[57_600])
    assert [status(r).id for r in bank.receive(p.ping(BROADCAST_ID), baud_bps=1_000_000)] == [1]
    assert [status(r).id for r in bank.receive(p.ping(BROADCAST_ID), baud_bps=57_600)] == [2]
    with pytest.raises(ValueError, match="cannot run at"):
        bank_from_models({1: "XL330-M288"}, baud_bps=4_500_000)


# --- the emulator's shortcuts give the answers working everything out afresh would -------------------------
def _fresh_view(servo: EmulatedServo) -> tuple[bytes, tuple[float, float]]:
    """The table (Realtime Tick apart: it is written when read) and the profile limits, every cache forgotten."""
    servo._published, servo._stale, servo._limits_memo = None, True, None
    return _without_tick(servo), servo.limits()


def _without_tick(servo: EmulatedServo) -> bytes:
    table = bytearray(servo.control)
    tick = XM_TABLE[Item.REALTIME_TICK]
    table[tick.address: tick.address + tick.size_bytes] = bytes(tick.size_bytes)
    return bytes(table)


_OPERATIONS = st.lists(st.tuples(st.sampled_from(
    ["torque", "goal", "profile_velocity", "profile_acceleration", "drive_mode", "operating_mode", "step", "hand",
     "state", "hardware_error", "reboot", "heat", "homing_offset", "velocity_limit", "read", "read_position"]),
    st.integers(0, 4095)), max_size=40)


def test_each_thing_the_present_values_and_limits_depend_on_is_seen():
    bank = ServoBank({1: XM})
    servo = bank.servo(1)

    def check(what):
        cached = (_without_tick(servo), servo.limits())
        assert cached == _fresh_view(servo), what

    def write(item, value):
        reg = XM_TABLE[item]
        status_ = one(bank, p.write(1, reg.address, value.to_bytes(reg.size_bytes, "little", signed=reg.signed)))
        assert status_.error == 0, (item, value)
        check(item)

    check("start")
    write(Item.PROFILE_VELOCITY, 50)
    write(Item.PROFILE_ACCELERATION, 20)
    write(Item.VELOCITY_LIMIT, 40)
    write(Item.MOVING_THRESHOLD, 3)
    write(Item.DRIVE_MODE, 4)  # time-based profile
    write(Item.DRIVE_MODE, 0)
    write(Item.OPERATING_MODE, 4)
    write(Item.TORQUE_ENABLE, 1)
    write(Item.GOAL_POSITION, 3000)
    for what, change in [("position", lambda: servo.set_state(2100.0)),
                         ("velocity", lambda: servo.set_state(2100.0, 55.0)),
                         ("current", lambda: servo.set_state(2100.0, 55.0, 40)),
                         ("heat", lambda: servo.heat(45.0)),
                         ("voltage", lambda: (setattr(servo, "input_voltage_v", 11.1),
                                              servo.set_state(2100.0, 55.0, 40))),
                         ("step", lambda: bank.step(0.01))]:
        change()
        check(what)
    # A read of Present Position alone writes just that; the rest follows on the next full look,
    # even when the shaft is back where it was at the last one.
    servo.set_state(2100.0)
    check("there")
    servo.set_state(2500.0)
    bank.receive(p.fast_sync_read(XM_TABLE[Item.PRESENT_POSITION].address, 4, [1]))
    servo.set_state(2100.0)
    check("and back")
    write(Item.TORQUE_ENABLE, 0)
    write(Item.DRIVE_MODE, 4)
    write(Item.TORQUE_ENABLE, 1)
    write(Item.GOAL_POSITION, 1000)  # a time-based plan for this goal
    write(Item.PROFILE_VELOCITY, 500)


@settings(max_examples=150, derandomize=True, deadline=None)
@given(_OPERATIONS)
def test_cached_present_values_and_limits_equal_a_fresh_computation(operations):
    bank = ServoBank({1: XM})
    servo = bank.servo(1)
    writes = {"torque": (Item.TORQUE_ENABLE, lambda v: v % 2), "goal": (Item.GOAL_POSITION, lambda v: v),
              "profile_velocity": (Item.PROFILE_VELOCITY, lambda v: v % 300),
              "profile_acceleration": (Item.PROFILE_ACCELERATION, lambda v: v % 50),
              "drive_mode": (Item.DRIVE_MODE, lambda v: 4 * (v % 2)),
              "operating_mode": (Item.OPERATING_MODE, lambda v: (1, 3, 4)[v % 3]),
              "homing_offset": (Item.HOMING_OFFSET, lambda v: v - 2048),
              "velocity_limit": (Item.VELOCITY_LIMIT, lambda v: v % 1024)}
    for name, value in operations:
        if name in writes:
            item, raw = writes[name]
            reg = XM_TABLE[item]
            bank.receive(p.write(1, reg.address, raw(value).to_bytes(reg.size_bytes, "little", signed=reg.signed)))
        elif name == "step":
            bank.step((value % 20) * 1e-3)
        elif name == "hand":
            bank.set_present_position_ticks(1, value)
        elif name == "state":
            servo.set_state(value + 0.25, value - 2000.0, value % 300)
        elif name == "hardware_error":
            servo.raise_hardware_error(HardwareError.OVERLOAD if value % 2 else HardwareError.INPUT_VOLTAGE)
        elif name == "reboot":
            bank.receive(p.reboot(1))
        elif name == "heat":
            servo.heat(20 + value % 70)
        elif name == "read_position":  # what the backend reads each tick: Present Position alone
            (reply,) = bank.receive(p.fast_sync_read(XM_TABLE[Item.PRESENT_POSITION].address, 4, [1]))
            (block,) = p.decode_fast_sync_read_status(reply.data, 4)
            assert struct.unpack("<i", block.data)[0] == round(servo.position_ticks)
        else:
            bank.receive(p.fast_sync_read(XM_TABLE[Item.PRESENT_POSITION].address, 30, [1]))
        cached = (_without_tick(servo), servo.limits())
        assert cached == _fresh_view(servo), name


def test_who_hears_follows_id_baud_protocol_and_the_plug():
    bank = bank_from_models({1: XM, 2: XM, 3: XM}, baud_bps=1_000_000)

    def heard(baud: int = 1_000_000) -> list[int]:
        return [status(r).id for r in bank.receive(p.ping(BROADCAST_ID), baud_bps=baud)]

    assert heard() == [1, 2, 3]
    bank.receive(p.write(3, addr(Item.ID), bytes([9])), baud_bps=1_000_000)
    assert heard() == [1, 2, 9]
    bank.servo(2).write(Item.PROTOCOL_TYPE, 1)
    assert heard() == [1, 9]
    bank.servo(2).write(Item.PROTOCOL_TYPE, 2)
    bank.vanish(1)
    assert heard() == [2, 9]
    bank.reappear(1)
    bank.servo(9).write(Item.BAUD_RATE, BAUD_CODE_BY_RATE[57_600])
    assert heard() == [1, 2] and heard(57_600) == [9]
    bank.servo(9).factory_reset(p.FactoryResetOption.ALL)  # back to ID 1 at 57600 bps
    assert heard() == [1, 2] and heard(57_600) == [1]
    servo = bank.servo(2)
    assert one(bank, p.control_table_backup(2, p.BACKUP_STORE)).error == 0
    servo.write(Item.ID, 7)
    assert heard() == [1, 7]
    servo.backup(p.BACKUP_RESTORE)  # the stored table had ID 2
    assert heard() == [1, 2]
    plugged_in = EmulatedServo(5, XM)
    plugged_in.write(Item.BAUD_RATE, BAUD_CODE_BY_RATE[1_000_000])
    bank.servos.append(plugged_in)
    assert heard() == [1, 2, 5]


@pytest.mark.parametrize("kind", [bytes, bytearray, memoryview, list])
def test_crc16_two_bytes_a_step_equals_the_emanuals_byte_loop(kind):
    rng = np.random.default_rng(7)

    def byte_loop(data: bytes, crc: int) -> int:  # update_crc as the e-manual prints it
        for byte in data:
            crc = ((crc << 8) ^ p._CRC_TABLE[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
        return crc

    for n in [*range(40), 263, 264, 1024]:
        data = rng.integers(0, 256, n, dtype=np.uint8).tobytes()
        crc = int(rng.integers(0, 1 << 16))
        assert p.crc16(kind(data), crc) == byte_loop(data, crc), n
