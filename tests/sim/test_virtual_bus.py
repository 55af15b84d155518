"""sim/virtual_bus.py through the real dynamixel_sdk: PortHandler, PacketHandler(2.0), GroupSyncWrite,
GroupSyncRead (and fastSyncRead), GroupBulkRead/GroupBulkWrite against VirtualBus.port at 1 Mbit/s.

One bus (one emulator process) serves most tests; an autouse fixture resets its servos. Timing
assertions are loose: the machine may be busy, and dynamixel_sdk busy-waits on a core of its own.
"""

from __future__ import annotations

import os
import signal
import statistics
import struct
import subprocess
import sys
import time
from pathlib import Path

import pytest

from controller.dynamixel.tables import CONTROL_TABLES, HardwareError, Item
from kinematics import load_rig
from kinematics.servos import SERVO_MODELS
from controller.cli.emulate import main
from sim.virtual_bus import VirtualBus, VirtualBusError

sdk = pytest.importorskip("dynamixel_sdk")

ROOT = Path(__file__).resolve().parents[2]
ARM3 = ROOT / "configs" / "rigs" / "arm3.yaml"
BAUD = 1_000_000
XM, XL = "XM430-W350", "XL430-W250"
SERVOS = {1: XM, 2: XM, 3: XL}
START_TICKS = 2048
INDIRECT_DATA_1 = 224


def addr(item: Item, model: str = XM) -> int:
    return CONTROL_TABLES[model][item].address


def open_port(path: str):
    port = sdk.PortHandler(path)
    assert port.openPort()
    assert port.setBaudRate(BAUD)
    return port


@pytest.fixture(scope="module")
def bus():
    with VirtualBus(SERVOS) as bus:
        yield bus


@pytest.fixture(scope="module")
def port(bus):
    port = open_port(bus.port)
    yield port
    port.closePort()


PATIENCE_S = 30.0  # a test process (or emulator) descheduled this long is a real fault


class PatientPacketHandler(sdk.Protocol2PacketHandler):
    """dynamixel_sdk's Protocol 2.0 handler, except that a unicast exchange that times out is sent again.

    Its rxPacket checks the timeout (on time.time) right after an empty read without reading again,
    so a test process descheduled for more than the 34 ms timeout on a loaded machine misses a
    reply that did arrive (and an emulator descheduled as long answers late): sent again until
    `PATIENCE_S`. Tests about lost replies use `strict` instead.
    """

    retries = 0

    def txRxPacket(self, port, txpacket):
        original, end = list(txpacket), time.monotonic() + PATIENCE_S
        rxpacket, result, error = super().txRxPacket(port, txpacket)
        while result == sdk.COMM_RX_TIMEOUT and original[4] != sdk.BROADCAST_ID and time.monotonic() < end:
            type(self).retries += 1
            rxpacket, result, error = super().txRxPacket(port, list(original))
        return rxpacket, result, error


def patient(exchange):
    """Run a group exchange (sync/bulk read), again while it times out (see PatientPacketHandler)."""
    result, end = exchange(), time.monotonic() + PATIENCE_S
    while result == sdk.COMM_RX_TIMEOUT and time.monotonic() < end:
        PatientPacketHandler.retries += 1
        result = exchange()
    return result


@pytest.fixture(scope="module")
def ph():
    return PatientPacketHandler()


@pytest.fixture(scope="module")
def strict():
    return sdk.PacketHandler(2.0)


@pytest.fixture(autouse=True)
def fresh(request):
    """Factory-reset (keeping ID and baud) and re-centre every servo of the shared bus before a test."""
    if "bus" not in request.fixturenames:
        yield
        return
    bus = request.getfixturevalue("bus")
    bus.clear_faults()
    for id in SERVOS:
        bus.reappear(id)
        bus.servo(id).factory_reset(0x02)
        bus.move_by_hand(id, START_TICKS)
    yield


def eventually(read, want, timeout_s: float = 30.0):
    """Poll ``read()`` until it returns ``want`` (the emulator runs in real time on a maybe-busy machine)."""
    deadline = time.monotonic() + timeout_s
    while (got := read()) != want and time.monotonic() < deadline:
        time.sleep(0.002)
    return got


def ok(result, error=0):
    assert result == sdk.COMM_SUCCESS, sdk.PacketHandler(2.0).getTxRxResult(result)
    assert error == 0, sdk.PacketHandler(2.0).getRxPacketError(error)


# --- ping, read, write -----------------------------------------------------------------------------------
def test_ping_each_servo(port, ph, strict):
    for id, model in SERVOS.items():
        model_number, result, error = ph.ping(port, id)
        ok(result, error)
        assert model_number == SERVO_MODELS[model].model_number
    _, result, _ = strict.ping(port, 9)
    assert result == sdk.COMM_RX_TIMEOUT


def test_broadcast_ping_finds_every_servo(port, ph):
    found, result = ph.broadcastPing(port)
    ok(result)
    assert {id: found[id][0] for id in found} == {id: SERVO_MODELS[m].model_number for id, m in SERVOS.items()}


def test_read_and_write_one_two_and_four_bytes(bus, port, ph):
    ok(*ph.write1ByteTxRx(port, 1, addr(Item.LED), 1))
    ok(*ph.write2ByteTxRx(port, 1, addr(Item.POSITION_P_GAIN), 900))
    ok(*ph.write4ByteTxRx(port, 1, addr(Item.GOAL_POSITION), 3000))
    value, result, error = ph.read1ByteTxRx(port, 1, addr(Item.LED))
    ok(result, error)
    assert value == 1
    assert ph.read2ByteTxRx(port, 1, addr(Item.POSITION_P_GAIN))[0] == 900
    assert ph.read4ByteTxRx(port, 1, addr(Item.GOAL_POSITION))[0] == 3000
    assert bus.servo(1).read(Item.GOAL_POSITION) == 3000


def test_byte_stuffing_both_ways(bus, port, ph):
    # Little-endian 0x00FDFFFF is FF FF FD 00 on the wire: dynamixel_sdk sends it unstuffed, the
    # emulator answers stuffed and the SDK unstuffs it.
    ok(*ph.write4ByteTxRx(port, 2, INDIRECT_DATA_1, 0x00FDFFFF))
    assert bus.servo(2).read_bytes(INDIRECT_DATA_1, 4) == b"\xff\xff\xfd\x00"
    value, result, error = ph.read4ByteTxRx(port, 2, INDIRECT_DATA_1)
    ok(result, error)
    assert value == 0x00FDFFFF


def test_error_status_through_the_sdk(port, ph):
    result, error = ph.write4ByteTxRx(port, 1, addr(Item.GOAL_POSITION), 5000)  # above Max Position Limit
    assert result == sdk.COMM_SUCCESS
    assert error == sdk.ERRNUM_DATA_LIMIT
    assert "exceeds the limit" in ph.getRxPacketError(error)
    result, error = ph.write4ByteTxRx(port, 1, addr(Item.PRESENT_POSITION), 0)
    assert error == sdk.ERRNUM_ACCESS
    result, error = ph.write2ByteTxRx(port, 1, addr(Item.GOAL_POSITION), 0)  # half an item
    assert error == sdk.ERRNUM_DATA_LENGTH


def test_eeprom_locked_while_torque_is_on(port, ph):
    ok(*ph.write1ByteTxRx(port, 3, addr(Item.TORQUE_ENABLE, XL), 1))
    result, error = ph.write1ByteTxRx(port, 3, addr(Item.RETURN_DELAY_TIME, XL), 0)
    assert result == sdk.COMM_SUCCESS and error == sdk.ERRNUM_ACCESS
    ok(*ph.write1ByteTxRx(port, 3, addr(Item.TORQUE_ENABLE, XL), 0))
    ok(*ph.write1ByteTxRx(port, 3, addr(Item.RETURN_DELAY_TIME, XL), 0))


def test_hardware_error_alert_and_reboot(bus, port, ph):
    ok(*ph.write1ByteTxRx(port, 1, addr(Item.TORQUE_ENABLE), 1))
    bus.raise_hardware_error(1, HardwareError.OVERLOAD)
    value, result, error = ph.read1ByteTxRx(port, 1, addr(Item.HARDWARE_ERROR_STATUS))
    assert result == sdk.COMM_SUCCESS and error & sdk.ERRBIT_ALERT and value == HardwareError.OVERLOAD
    assert "Hardware error" in ph.getRxPacketError(error)
    assert ph.read1ByteTxRx(port, 1, addr(Item.TORQUE_ENABLE))[0] == 0  # shut down
    result, error = ph.reboot(port, 1)
    assert result == sdk.COMM_SUCCESS
    ok(*ph.read1ByteTxRx(port, 1, addr(Item.HARDWARE_ERROR_STATUS))[1:])


# --- group reads and writes --------------------------------------------------------------------------------
def test_group_sync_write_and_sync_read(bus, port, ph):
    write = sdk.GroupSyncWrite(port, ph, addr(Item.GOAL_POSITION), 4)
    for id, goal in ((1, 1000), (2, 2000), (3, 3000)):
        assert write.addParam(id, list(struct.pack("<i", goal)))
    ok(write.txPacket())
    read = sdk.GroupSyncRead(port, ph, addr(Item.GOAL_POSITION), 4)
    for id in SERVOS:
        assert read.addParam(id)
    ok(patient(read.txRxPacket))
    assert [read.getData(id, addr(Item.GOAL_POSITION), 4) for id in SERVOS] == [1000, 2000, 3000]


def test_fast_sync_read(bus, port, ph):
    for id, ticks in ((1, 100), (2, 200), (3, 300)):
        bus.move_by_hand(id, ticks)
    read = sdk.GroupSyncRead(port, ph, addr(Item.PRESENT_POSITION), 4)
    for id in SERVOS:
        read.addParam(id)
    ok(patient(read.fastSyncRead))
    assert [read.getData(id, addr(Item.PRESENT_POSITION), 4) for id in SERVOS] == [100, 200, 300]


def test_group_bulk_write_and_bulk_read(port, ph):
    write = sdk.GroupBulkWrite(port, ph)
    write.addParam(1, addr(Item.GOAL_POSITION), 4, list(struct.pack("<i", 1111)))
    write.addParam(3, addr(Item.LED, XL), 1, [1])
    ok(write.txPacket())
    read = sdk.GroupBulkRead(port, ph)
    read.addParam(1, addr(Item.GOAL_POSITION), 4)
    read.addParam(3, addr(Item.LED, XL), 1)
    read.addParam(2, addr(Item.MODEL_NUMBER), 2)
    ok(patient(read.txRxPacket))
    assert read.getData(1, addr(Item.GOAL_POSITION), 4) == 1111
    assert read.getData(3, addr(Item.LED, XL), 1) == 1
    assert read.getData(2, addr(Item.MODEL_NUMBER), 2) == SERVO_MODELS[XM].model_number
    ok(patient(read.fastBulkRead))
    assert read.getData(1, addr(Item.GOAL_POSITION), 4) == 1111


# --- motion -------------------------------------------------------------------------------------------------
def test_a_goal_moves_the_present_position_at_the_profile_velocity(bus, port, ph):
    profile = 40  # 9.16 rev/min = 625 ticks/s
    speed = profile * 0.229 * 4096 / 60
    ok(*ph.write4ByteTxRx(port, 1, addr(Item.PROFILE_VELOCITY), profile))
    ok(*ph.write1ByteTxRx(port, 1, addr(Item.TORQUE_ENABLE), 1))
    target = START_TICKS + 250
    start = time.monotonic()
    ok(*ph.write4ByteTxRx(port, 1, addr(Item.GOAL_POSITION), target))
    # The profile's timing, step by step, is test_servo_emulator's (no wall clock there). Through the
    # pty, on a machine that may stall either process for any time, only what no delay can change is
    # asserted: Present Velocity read while the position is seen moving before and after it is the
    # profile's speed; the horn never runs ahead of the profile (each emulator step moves it by the
    # time since the last, so it is at most a step gap ahead of the time since the goal was sent);
    # and it arrives, within a deadline only a frozen emulator misses.
    ahead, moving_velocities = [], []
    position = START_TICKS
    while position != target:
        assert time.monotonic() - start < 30, f"the servo did not arrive: at {position}, goal {target}"
        velocity = ph.read4ByteTxRx(port, 1, addr(Item.PRESENT_VELOCITY))[0]
        position, result, error = ph.read4ByteTxRx(port, 1, addr(Item.PRESENT_POSITION))
        ok(result, error)
        since_s = time.monotonic() - start
        if START_TICKS + 10 < position < target - 10 and ahead and ahead[-1][1] > START_TICKS:
            moving_velocities.append(velocity)  # moving at a read before it and one after
        ahead.append((since_s, position))
        time.sleep(0.005)  # polling, not synchronisation: the position decides
    step_gap_s = bus.stats()["max_step_gap_s"]
    for since_s, position in ahead:
        assert position - START_TICKS <= speed * (since_s + step_gap_s) + 1
    if moving_velocities:  # none if the machine stalled through the whole 0.4 s of travel
        assert statistics.median(moving_velocities) == pytest.approx(profile, abs=1)
    assert ph.read4ByteTxRx(port, 1, addr(Item.PRESENT_VELOCITY))[0] == 0
    assert ph.read1ByteTxRx(port, 1, addr(Item.MOVING))[0] == 0


def test_torque_off_a_hand_moves_the_servo(bus, port, ph):
    bus.move_by_hand(2, 1234)
    assert ph.read4ByteTxRx(port, 2, addr(Item.PRESENT_POSITION))[0] == 1234
    steps = bus.stats()["steps"]
    assert eventually(lambda: bus.stats()["steps"] >= steps + 20, True)  # the emulator's motion ran on
    assert ph.read4ByteTxRx(port, 2, addr(Item.PRESENT_POSITION))[0] == 1234


# --- faults -------------------------------------------------------------------------------------------------
def test_a_dropped_reply_is_a_timeout_then_the_servo_answers_again(bus, port, ph, strict):
    bus.drop_replies(2)
    _, result, _ = strict.read4ByteTxRx(port, 2, addr(Item.PRESENT_POSITION))
    assert result == sdk.COMM_RX_TIMEOUT
    ok(*ph.read4ByteTxRx(port, 2, addr(Item.PRESENT_POSITION))[1:])


def test_a_corrupted_crc_is_rx_corrupt(bus, port, ph, strict):
    bus.corrupt_next_crc(1)
    _, result, _ = strict.read4ByteTxRx(port, 1, addr(Item.PRESENT_POSITION))
    assert result == sdk.COMM_RX_CORRUPT
    ok(*ph.read4ByteTxRx(port, 1, addr(Item.PRESENT_POSITION))[1:])


def test_a_vanished_servo_times_out_and_reappears_torque_off(bus, port, ph, strict):
    ok(*ph.write1ByteTxRx(port, 3, addr(Item.TORQUE_ENABLE, XL), 1))
    bus.vanish(3)
    assert strict.ping(port, 3)[1] == sdk.COMM_RX_TIMEOUT
    read = sdk.GroupSyncRead(port, ph, addr(Item.PRESENT_POSITION), 4)
    for id in SERVOS:
        read.addParam(id)
    assert read.fastSyncRead() != sdk.COMM_SUCCESS
    bus.reappear(3)
    ok(*ph.ping(port, 3)[1:])
    assert ph.read1ByteTxRx(port, 3, addr(Item.TORQUE_ENABLE, XL))[0] == 0


def test_a_delayed_reply_past_the_sdk_timeout_is_a_timeout(bus, port, ph, strict):
    # The SDK waits 34 ms for a read; 1 s, so that no deschedule of this process lets it see the reply.
    bus.inject("delay_replies", 1.0, id=1)
    sent = bus.stats()["bytes_out"]
    assert strict.read1ByteTxRx(port, 1, addr(Item.LED))[1] == sdk.COMM_RX_TIMEOUT
    # The late reply (12 bytes) arrives; the SDK flushes it before its next packet.
    assert eventually(lambda: bus.stats()["bytes_out"] >= sent + 12, True)
    ok(*ph.read1ByteTxRx(port, 1, addr(Item.LED))[1:])


def test_a_stalled_half_packet_is_dropped_after_the_inter_byte_timeout(bus, port, ph):
    half = bytes([0xFF, 0xFF, 0xFD, 0x00, 0x01, 0x07, 0x00, 0x02])  # a read, cut off
    rejected = bus.stats()["rejected"]
    port.writePort(half)
    # Dropped once the inter-byte timeout passes with nothing more (a ping sent sooner would be
    # read as the rest of it).
    assert eventually(lambda: bus.stats()["rejected"] >= rejected + 1, True)
    ok(*ph.ping(port, 1)[1:])


def test_unknown_fault_and_servo(bus):
    with pytest.raises(ValueError, match="unknown fault"):
        bus.inject("explode")
    with pytest.raises(KeyError, match="no servo with id 9"):
        bus.servo(9).read(Item.LED)


# --- wire timing --------------------------------------------------------------------------------------------
def _read_times_ms(path: str, n: int = 30) -> list[float]:
    port = open_port(path)
    ph = PatientPacketHandler()
    try:
        times = []
        for _ in range(n):
            start = time.perf_counter()
            ok(*ph.read4ByteTxRx(port, 1, addr(Item.PRESENT_POSITION))[1:])
            times.append((time.perf_counter() - start) * 1000)
        return times
    finally:
        port.closePort()


def test_wire_timing_answers_as_slowly_as_a_real_bus(bus):
    instant = _read_times_ms(bus.port)
    with VirtualBus({1: XM}, wire_timing=True, latency_ms=2.0) as slow:
        timed = _read_times_ms(slow.port)
    # 14 + 15 bytes at 10 us, Return Delay Time 500 us, 2 ms latency: no reply comes sooner, however
    # busy the machine (which only ever adds). How close to the model the fastest comes is a speed,
    # measured by tests/benchmarks/bench_bus.py; the model's due times, exactly, by the tests below.
    wire_ms = 29 * 0.01 + 0.5 + 2.0
    assert wire_ms <= min(timed)
    assert statistics.median(timed) >= wire_ms
    assert len(instant) == 30  # without wire timing the same reads answer (their speed: not asserted)


def _wire_model(servos: dict[int, str], baud: int, latency_ms: float):
    """The emulator loop's scheduler and a bank, in this process: the wire model without a pty or a clock."""
    from sim.servo_emulator import bank_from_models
    from sim.emulator_process import EmulatorConfig as _Config, EmulatorServer as _Server

    config = _Config(dict(servos), {}, baud, True, latency_ms / 1000.0, 1e-3, None)
    bank = bank_from_models(servos, baud_bps=baud)
    return _Server(None, -1, bank, config), bank


@pytest.mark.parametrize("n, baud", [(16, 1_000_000), (32, 4_000_000)])
def test_wire_model_cycle_is_the_bus_limit_the_benchmark_computes(n, baud):
    """Sync Write then Fast Sync Read, the tick's two transactions: the reply is due after the write's,
    the read's and the reply's bytes and one latency, even when the write arrives on its own first."""
    from controller.dynamixel import protocol as p
    from tests.benchmarks.bench_bus import bus_limit_s

    server, bank = _wire_model({i: XM for i in range(1, n + 1)}, baud, latency_ms=1.0)
    ids = list(range(1, n + 1))
    for servo in bank.servos:
        servo.write(Item.RETURN_DELAY_TIME, 0)  # as the dynamixel backend sets it
    write = p.sync_write(addr(Item.GOAL_POSITION), 4, {i: struct.pack("<i", 2048) for i in ids})
    read = p.fast_sync_read(addr(Item.PRESENT_POSITION), 4, ids)
    t0 = 100.0
    server._schedule(bank.receive(write, t0, baud_bps=baud), t0, len(write), baud)
    assert not server.pending  # a Sync Write has no reply, but it holds the wire
    t1 = t0 + 20e-6  # the host sends the read at once, while the write is still on the wire
    server._schedule(bank.receive(read, t1, baud_bps=baud), t1, len(read), baud)
    (reply,) = server.pending
    assert p.decode_fast_sync_read_status(reply.data, 4)[0].id == 1
    fast_s, _ = bus_limit_s(n, baud, 1e-3, 2.0)
    assert reply.due_s - t0 == pytest.approx(fast_s, abs=1e-9)
    # Once the wire is free again, a read alone takes only its own bytes.
    server.pending.clear()
    t2 = reply.due_s
    server._schedule(bank.receive(read, t2, baud_bps=baud), t2, len(read), baud)
    assert server.pending[0].due_s - t2 == pytest.approx((len(read) + len(reply.data)) * 10 / baud + 1e-3)


def test_wire_model_a_delay_fault_holds_its_reply_not_the_wire():
    from controller.dynamixel import protocol as p

    server, bank = _wire_model({1: XM}, BAUD, latency_ms=0.0)
    bank.servo(1).write(Item.RETURN_DELAY_TIME, 0)
    bank.delay_replies(0.05, id=1)
    ping = p.ping(1)
    server._schedule(bank.receive(ping), 0.0, len(ping), BAUD)
    server._schedule(bank.receive(ping), 1e-3, len(ping), BAUD)  # the host gave up and asked again
    late, on_time = sorted(server.pending, key=lambda item: item.seq)
    assert late.due_s == pytest.approx(0.05 + 24e-5)  # 10 + 14 bytes at 10 us, then the fault's 50 ms
    assert on_time.due_s == pytest.approx(1e-3 + 24e-5)


def test_wire_timing_a_sync_write_holds_the_wire_for_the_read_after_it():
    """At 57600 baud a byte is 174 us: the read that follows a Sync Write waits for the write's bytes."""
    baud = 57_600
    with VirtualBus({1: XM}, baud=baud, wire_timing=True) as slow:
        port = sdk.PortHandler(slow.port)
        assert port.openPort() and port.setBaudRate(baud)
        ph = PatientPacketHandler()
        group = sdk.GroupSyncWrite(port, ph, addr(Item.LED), 1)
        group.addParam(1, [1])
        times = []
        try:
            for _ in range(15):
                start = time.perf_counter()
                assert group.txPacket() == sdk.COMM_SUCCESS
                ok(*ph.read4ByteTxRx(port, 1, addr(Item.PRESENT_POSITION))[1:])
                times.append((time.perf_counter() - start) * 1000)
        finally:
            port.closePort()
    byte_ms = 10 / baud * 1000
    # Sync Write (14 + id + data bytes), Read (14), the servo's Return Delay Time (500 us), status (15).
    wire_ms = (14 + len(bytes(group.param)) + 14 + 15) * byte_ms + 0.5
    # The median, not the least: on a loaded machine a reply later than the SDK's timeout can be
    # taken for the answer to the next read, which then looks early.
    assert wire_ms <= statistics.median(times)  # how close it comes: bench_bus.py, not a test


# --- life cycle ---------------------------------------------------------------------------------------------
def _open_fds() -> set[str]:
    return set(os.listdir("/proc/self/fd"))


def test_from_rig_starts_at_rest_and_closes_cleanly():
    rig = load_rig(ARM3)
    before = _open_fds()
    with VirtualBus.from_rig(rig) as bus:
        path, pid = bus.port, bus.pid
        port = open_port(path)
        ph = PatientPacketHandler()
        for joint in rig.joints:
            value, result, error = ph.read4ByteTxRx(port, joint.servo.id, addr(Item.PRESENT_POSITION, XL))
            ok(result, error)
            assert value == joint.servo.zero_ticks
        port.closePort()
    with pytest.raises(ChildProcessError):
        os.waitpid(pid, os.WNOHANG)  # exited and already reaped: no zombie
    assert _open_fds() <= before
    assert not bus.alive
    with pytest.raises(VirtualBusError, match="not started"):
        bus.port
    bus.close()  # twice is fine


def test_a_bad_servo_table_is_refused_before_any_process_starts():
    with pytest.raises(ValueError, match="unknown servo model"):
        VirtualBus({1: "XM999"})
    with pytest.raises(ValueError, match="cannot run at"):
        VirtualBus({1: XM}, baud=123)


def _default_sigint():
    signal.signal(signal.SIGINT, signal.SIG_DFL)  # a shell's background job would inherit it ignored


@pytest.mark.parametrize("how", ["SIGTERM", "Ctrl-C"])
def test_cli_serves_until_stopped(how):
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    process = subprocess.Popen([sys.executable, "-m", "controller.cli.emulate", str(ARM3), "--latency-ms", "1"],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, cwd=ROOT, env=env,
                               start_new_session=True, preexec_fn=_default_sigint)
    try:
        path = process.stdout.readline().strip()
        assert path.startswith("/dev/"), process.stderr.read()
        port = open_port(path)
        ok(*PatientPacketHandler().ping(port, 1)[1:])
        port.closePort()
        emulator = int(Path(f"/proc/{process.pid}/task/{process.pid}/children").read_text().split()[0])
        if how == "SIGTERM":
            process.send_signal(signal.SIGTERM)
        else:  # a terminal's Ctrl-C reaches the whole process group, the emulator process too
            os.killpg(process.pid, signal.SIGINT)
        assert process.wait(30) == 0
        assert "Traceback" not in process.stderr.read()
        with pytest.raises(ProcessLookupError):
            os.kill(emulator, 0)  # the emulator process went with it
    finally:
        if process.poll() is None:
            process.kill()
            process.wait()
        process.stdout.close()
        process.stderr.close()


def test_cli_prints_a_bad_rig_in_one_line(tmp_path, capsys):
    assert main([str(tmp_path / "missing.yaml")]) == 2
    err = capsys.readouterr().err.strip()
    assert "missing.yaml" in err and "Traceback" not in err and len(err.splitlines()) == 1


def test_refusals_and_state_cross_the_control_pipe(bus):
    from controller.dynamixel.protocol import StatusError
    from sim.servo_table import Refused

    with pytest.raises(Refused) as err:
        bus.servo(1).write_bytes(addr(Item.PRESENT_POSITION), b"\x00\x00\x00\x00")
    assert err.value.error == StatusError.ACCESS
    snapshot = bus.servo(1).snapshot()
    assert snapshot["model"] == XM and snapshot["connected"] and not snapshot["torque_on"]
    assert bus.commands()[1].goal_position_ticks == START_TICKS


def _teleport(bank, dt_s):
    """A stand-in for a MuJoCo model: torqued servos reach their goal at once."""
    bank.set_state({id: c.goal_position_ticks for id, c in bank.commands().items() if c.torque_on})


def teleport_motion(bank):
    return _teleport


def test_a_motion_hook_drives_the_present_positions():
    with VirtualBus({4: XM}, motion=teleport_motion) as bus:
        port = open_port(bus.port)
        ph = PatientPacketHandler()
        ok(*ph.write1ByteTxRx(port, 4, addr(Item.TORQUE_ENABLE), 1))
        ok(*ph.write4ByteTxRx(port, 4, addr(Item.GOAL_POSITION), 4000))
        assert eventually(lambda: ph.read4ByteTxRx(port, 4, addr(Item.PRESENT_POSITION))[0], 4000) == 4000
        port.closePort()


def test_a_host_at_another_baud_rate_hears_nothing(bus, strict):
    port = sdk.PortHandler(bus.port)
    assert port.openPort() and port.setBaudRate(57_600)
    try:
        assert strict.ping(port, 1)[1] == sdk.COMM_RX_TIMEOUT
    finally:
        port.closePort()


def test_a_motion_that_cannot_reach_the_process_is_refused():
    with pytest.raises(ValueError, match="picklable"):
        VirtualBus({1: XM}, motion=lambda bank: None)


@pytest.mark.slow
def test_cli_fault_schedule_makes_a_servo_vanish(tmp_path):
    """`puppetrig emulate RIG --fault vanish:2@T`: the servo answers, then stops answering at T (said on
    stderr as it happens: the test waits for that line, not for T)."""
    import queue
    import subprocess
    import sys
    import threading
    from pathlib import Path

    import dynamixel_sdk as sdk

    rig = Path(__file__).resolve().parents[2] / "configs" / "rigs" / "arm3.yaml"
    exe = Path(sys.executable).with_name("puppetrig")
    # 5 s: the first ping has that long after the port is printed, on however busy a machine.
    proc = subprocess.Popen([exe, "emulate", str(rig), "--instant", "--fault", "vanish:2@5"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stderr], daemon=True).start()
    try:
        port_path = proc.stdout.readline().strip()
        port = sdk.PortHandler(port_path)
        assert port.openPort() and port.setBaudRate(1_000_000)
        packets = sdk.PacketHandler(2.0)
        assert packets.ping(port, 2)[1] == sdk.COMM_SUCCESS
        while not (line := lines.get(timeout=30)).startswith("t="):
            pass
        assert line.strip() == "t=5 s: vanish 2"
        assert packets.ping(port, 2)[1] == sdk.COMM_RX_TIMEOUT
        assert packets.ping(port, 1)[1] == sdk.COMM_SUCCESS
        port.closePort()
    finally:
        proc.terminate()
        proc.wait(timeout=30)


def test_cli_fault_syntax_errors_are_one_line():
    from kinematics import ConfigError
    from controller.cli.emulate import parse_fault

    assert parse_fault("heat:2:85@3.5") == (3.5, "heat", (2, 85.0))
    with pytest.raises(ConfigError, match=r"^--fault heat:2@1: heat needs a VALUE"):
        parse_fault("heat:2@1")
    with pytest.raises(ConfigError, match=r"^--fault melt:2@1: not a fault"):
        parse_fault("melt:2@1")
