"""The dynamixel backend (real dynamixel-sdk code) against emulated servos on the virtual bus."""

import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

from controller.backend import BackendError
from controller.dynamixel.bus import LOST_AFTER_S, LOST_AFTER_TICKS, DynamixelBackend
from controller.dynamixel.scan import reboot
from controller.dynamixel.tables import HardwareError, Item
from controller.clock import MonotonicClock
from controller.safety import check_commands, limits_of
from controller.player import Player, PlayOptions
from controller.dynamixel.servo_map import ServoMap
from controller.show import load_show
from kinematics import rig_from_dict
from sim.virtual_bus import VirtualBus

from ..kinematics.rigs import CONFIGS

WAVE = CONFIGS / "shows" / "wave.yaml"


class Recording(DynamixelBackend):
    """Remembers the goals the host sent, to check them against the limits."""

    def open(self):
        self.sent = []
        super().open()

    def write_goals(self, angles):
        self.sent.append(np.array(angles))
        super().write_goals(angles)


def rig_with(on_stop="hold", on_fault="stop", **bus):
    data = yaml.safe_load((CONFIGS / "rigs" / "arm3.yaml").read_text())
    data.update(on_stop=on_stop, on_fault=on_fault)
    data["bus"].update(bus)
    return rig_from_dict(data, "arm3.yaml")


def play(rig, bus, end_s=1.6, during=None):
    show = load_show(WAVE, rig=rig)
    backend = Recording(rig, port=bus.port)
    ticks = []

    def on_tick(report, t):
        ticks.append(t)
        if during:
            during(len(ticks))

    report = Player(show, backend, clock=MonotonicClock(), options=PlayOptions(end_s=end_s), on_tick=on_tick).run()
    return report, backend


def _poll(condition, what: str, proc=None, deadline_s: float = 30.0) -> None:
    """Wait until `condition()` holds; a generous deadline that only a real fault misses."""
    end = time.monotonic() + deadline_s
    while not condition():
        if proc is not None and proc.poll() is not None:
            pytest.fail(f"it ended (exit {proc.returncode}) before {what}: {proc.communicate()}")
        if time.monotonic() > end:
            pytest.fail(f"no {what} within {deadline_s:g} s")
        time.sleep(0.01)  # polling, not synchronisation: the condition decides


def test_open_configures_servos_and_plays_a_show():
    rig = rig_with()
    with VirtualBus.from_rig(rig) as bus:
        report, backend = play(rig, bus)
        # However slow the machine: the show reached its end (late ticks are skipped, not counted here).
        assert report.exit_code == 0 and report.show_time_s == pytest.approx(1.6)
        lo, hi = ServoMap.from_rig(rig).position_limits(rig)
        for j, joint in enumerate(rig.joints):
            servo = bus.servo(joint.servo.id)
            assert servo.read(Item.RETURN_DELAY_TIME) == 0
            assert servo.read(Item.OPERATING_MODE) == 3
            assert (servo.read(Item.MIN_POSITION_LIMIT), servo.read(Item.MAX_POSITION_LIMIT)) == (lo[j], hi[j])
            assert servo.read(Item.TORQUE_ENABLE) == 1  # on_stop: hold
        # The elbow's last goal arrived, and the emulated servo followed it there.
        elbow = bus.servo(2)
        last = ServoMap.from_rig(rig).to_ticks(backend.sent[-1])[1]
        assert elbow.read(Item.GOAL_POSITION) == pytest.approx(float(last), abs=1)
        _poll(lambda: abs(elbow.read(Item.PRESENT_POSITION) - last) < 12, "the elbow within a degree of its goal")
        assert check_commands(np.array(backend.sent), limits_of(rig), rig.dt, np.zeros(3)) == []


def test_relax_on_stop_turns_torque_off():
    rig = rig_with(on_stop="relax")
    with VirtualBus.from_rig(rig) as bus:
        report, _ = play(rig, bus, end_s=0.2)
        assert report.exit_code == 0
        assert [bus.servo(i).read(Item.TORQUE_ENABLE) for i in (1, 2, 3)] == [0, 0, 0]


def test_missing_servo_and_wrong_model_name_the_joint():
    rig = rig_with()
    with VirtualBus({1: "XL430-W250", 2: "XM430-W350"}) as bus:
        with pytest.raises(BackendError) as info:
            DynamixelBackend(rig, port=bus.port).open()
        assert str(info.value) == (
            f"1 of 3 servos does not answer on {bus.port} at 1000000 baud: IDs 3 (wrist); check power, wiring, ID "
            f"and baud (`puppetrig scan --port {bus.port}` lists what answers); "
            "wrong servo model: ID 2 (elbow) is XM430-W350 (1020), the rig says XL430-W250 (1060)")


def test_a_vanished_servo_stops_the_show_by_name_with_on_fault_stop():
    rig = rig_with(on_fault="stop")
    with VirtualBus.from_rig(rig) as bus:
        report, backend = play(rig, bus, during=lambda n: n == 40 and bus.vanish(2))
        assert report.exit_code == 4 and "joint elbow: servo 2 stopped answering" in report.fault
        # Lost after LOST_AFTER_TICKS silent reads in a row and LOST_AFTER_S of silence; ticks come no faster
        # than the rig's rate, so that is within LOST_AFTER_S / dt ticks (and one for the read's jitter).
        assert 40 < report.ticks <= 41 + max(LOST_AFTER_TICKS, math.ceil(LOST_AFTER_S / rig.dt) + 1)
        assert check_commands(np.array(backend.sent), limits_of(rig), rig.dt, np.zeros(3)) == []
        # The others were put in on_stop (hold): torque on.
        assert bus.servo(1).read(Item.TORQUE_ENABLE) == 1


def test_on_fault_continue_plays_on_without_the_lost_joint():
    rig = rig_with(on_fault="continue")
    with VirtualBus.from_rig(rig) as bus:
        report, _ = play(rig, bus, end_s=1.0, during=lambda n: n == 30 and bus.vanish(3))
        assert report.exit_code == 0 and report.show_time_s == pytest.approx(1.0)
        assert any(f.startswith("joint wrist: servo 3 stopped answering") for f in report.faults)


def test_hardware_error_is_reported_and_reboot_clears_it():
    rig = rig_with(on_fault="stop")
    with VirtualBus.from_rig(rig) as bus:
        report, _ = play(rig, bus, during=lambda n: n == 20 and bus.raise_hardware_error(1, int(HardwareError.OVERLOAD)))
        assert report.exit_code == 4
        assert "joint shoulder: hardware error overload" in report.fault
        assert bus.servo(1).read(Item.HARDWARE_ERROR_STATUS) != 0
        reboot(bus.port, rig.bus_baudrate, 1)
        _poll(lambda: bus.servo(1).read(Item.HARDWARE_ERROR_STATUS) == 0, "the error cleared by the reboot")


def test_overheating_servo_is_a_fault():
    rig = rig_with(on_fault="stop", max_temperature_c=60)
    with VirtualBus.from_rig(rig) as bus:
        report, _ = play(rig, bus, during=lambda n: n == 20 and bus.heat(2, 65))
        assert report.exit_code == 4 and "joint elbow: servo 2 at 65 C, over the rig's 60 C" in report.fault


def test_transient_noise_is_retried_not_a_fault():
    rig = rig_with(on_fault="stop")
    with VirtualBus.from_rig(rig) as bus:
        def noise(n):
            if n in (20, 50):
                bus.corrupt_next_crc()
            if n == 35:
                bus.drop_replies(count=1)
        report, _ = play(rig, bus, end_s=0.8, during=noise)
        assert report.exit_code == 0 and report.faults == []


def test_sigint_applies_on_stop_on_the_mock_backend(tmp_path):
    exe = Path(sys.executable).with_name("puppetrig")
    log = tmp_path / "run.csv"
    proc = subprocess.Popen([exe, "play", str(WAVE), "--backend", "mock", "--log", str(log), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    _poll(lambda: log.exists() and log.read_text().count("\n") > 40, "a growing log", proc)
    proc.send_signal(signal.SIGINT)
    out, err = proc.communicate(timeout=60)  # generous: a loaded machine
    assert proc.returncode == 130, err
    assert "servos left in hold" in out


def test_a_servo_slightly_outside_its_range_is_brought_in_without_a_jump():
    """Regression: with the limits at the range, a servo 5 deg outside refused every soft-start goal
    until one fell inside, then jumped there at full speed. The limits now take in the present pose."""
    rig = rig_with()
    elbow_lo_ticks = 2048 + round(-10 * 4096 / 360)  # the elbow's range starts at -10 deg
    start = elbow_lo_ticks - round(5 * 4096 / 360)   # 5 deg below it
    with VirtualBus.from_rig(rig, positions_ticks={1: 2048, 2: start, 3: 2048}) as bus:
        backend = Recording(rig, port=bus.port)
        backend.open()
        try:
            assert bus.servo(2).read(Item.MIN_POSITION_LIMIT) <= start
            assert bus.servo(2).read(Item.GOAL_POSITION) == pytest.approx(start, abs=1)
        finally:
            backend.close()
        report, backend = play(rig, bus, end_s=0.3)
        assert report.exit_code == 0
        # The soft start's goals run from the present pose into the range inside every limit (the
        # range rule lets a start outside come back), and the servo follows them: no jump.
        sent = np.array(backend.sent)
        present = np.radians([0.0, (start - 2048) * 360 / 4096, 0.0])
        assert check_commands(sent, limits_of(rig), rig.dt, present, tol=1e-6) == []
        assert np.degrees(sent[0, 1]) < -10 and np.degrees(sent[-1, 1]) > -10


def test_the_fast_packet_handler_sends_the_sdks_bytes():
    """`_PacketHandler` (table CRC, no stuffing pass) against dynamixel-sdk's own handler, byte for byte."""
    import dynamixel_sdk as sdk
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from controller.dynamixel.port import PacketHandler as _PacketHandler

    class Tap:
        is_using = False

        def __init__(self):
            self.sent = b""

        def clearPort(self):  # noqa: N802 (SDK name)
            pass

        def writePort(self, packet):  # noqa: N802
            self.sent = bytes(packet)
            return len(packet)

    @settings(max_examples=60, deadline=None)
    @given(st.lists(st.tuples(st.integers(1, 252), st.integers(0, 4095)), min_size=1, max_size=32, unique_by=lambda t: t[0]))
    def check(goals):
        param = []
        for servo_id, ticks in goals:
            param += [servo_id, *ticks.to_bytes(4, "little")]
        ours, theirs = Tap(), Tap()
        assert _PacketHandler().syncWriteTxOnly(ours, 116, 4, list(param), len(param)) == sdk.COMM_SUCCESS
        assert sdk.Protocol2PacketHandler().syncWriteTxOnly(theirs, 116, 4, list(param), len(param)) == sdk.COMM_SUCCESS
        assert ours.sent == theirs.sent
        data = list(ours.sent[:-2])
        assert _PacketHandler().updateCRC(0, data, len(data)) == sdk.Protocol2PacketHandler().updateCRC(0, data, len(data))

    check()
