"""Live puppeteering on a fake clock: limits on every command, poses by soft start, stop, watchdog, OSC, MIDI."""

import math
import signal
import subprocess
import sys
import time

import mido
import numpy as np
import pytest
from pythonosc.udp_client import SimpleUDPClient

from controller.backend import DryBackend
from controller.live.controller import LiveController
from controller.live.inputs import OscInput, apply_midi, load_midi_map
from controller.clock import SimulatedClock
from controller.safety import Limits, check_commands, limits_of, soft_start
from controller.show import load_show
from kinematics import ConfigError, load_rig

from ..kinematics.rigs import CONFIGS

ROOT = CONFIGS.parent
RIG = CONFIGS / "rigs" / "arm3.yaml"
SHOW = CONFIGS / "shows" / "wave.yaml"


class RecordingBackend(DryBackend):
    def __init__(self, rig, start=None):
        super().__init__(rig, start)
        self.goals = []

    def write_goals(self, angles):
        super().write_goals(angles)
        self.goals.append(np.array(angles))


@pytest.fixture
def rig():
    return load_rig(RIG)


def make(rig, timeout=0.5, poses=None, start=None):
    backend = RecordingBackend(rig, start)
    ctl = LiveController(rig, backend, clock=SimulatedClock(), input_timeout_s=timeout, poses=poses)
    ctl.open()
    return ctl, backend


def within_limits(rig, backend, start=None):
    start = np.zeros(rig.n_joints) if start is None else start
    return check_commands(np.array(backend.goals), limits_of(rig), rig.dt, start, names=rig.joint_names)


def test_slider_jump_is_reached_within_limits(rig):
    ctl, backend = make(rig, timeout=10.0)
    assert ctl.set_joint("shoulder", 80.0)
    assert ctl.set_joint("wrist", -500.0)  # beyond the range: clamped to -150
    ctl.run(max_ticks=300)
    s = ctl.state()
    assert math.degrees(s.command[0]) == pytest.approx(80.0, abs=1e-6)
    assert math.degrees(s.command[2]) == pytest.approx(-150.0, abs=1e-6)
    assert math.degrees(s.target[2]) == pytest.approx(-150.0)
    assert within_limits(rig, backend) == []
    # Not at once: a jump of 80 deg at 180 deg/s takes at least 0.44 s.
    assert math.degrees(backend.goals[10][0]) < 80.0 - 1.0


def test_non_finite_inputs_are_ignored(rig):
    ctl, backend = make(rig, timeout=10.0)
    assert not ctl.set_joint("elbow", math.nan)
    assert not ctl.set_joint("elbow", math.inf)
    ctl.run(max_ticks=5)
    s = ctl.state()
    assert s.rejected == 2 and np.all(s.command == 0)
    with pytest.raises(KeyError, match="no joint 'knee'"):
        ctl.set_joint("knee", 1.0)


def test_set_pose_follows_the_soft_start(rig):
    poses = load_show(SHOW, rig=rig).poses
    ctl, backend = make(rig, timeout=0.1, poses=poses)
    assert ctl.set_pose("up")  # shoulder 35, elbow 95, wrist left alone
    ctl.run(max_ticks=400)
    expected = soft_start(np.zeros(3), np.radians([35, 95, 0]), limits_of(rig), rig.dt)
    n = len(expected)
    assert n > 10
    np.testing.assert_allclose(np.array(backend.goals[:n]), expected, atol=1e-9)
    assert within_limits(rig, backend) == []
    # The watchdog did not cut the move short, though it lasted longer than the timeout.
    np.testing.assert_allclose(np.degrees(ctl.state().command), [35, 95, 0], atol=1e-6)
    with pytest.raises(KeyError, match="no pose 'wave'"):
        ctl.set_pose("wave")


def test_stop_applies_on_stop_and_ignores_inputs_until_resume(rig):
    ctl, backend = make(rig, timeout=10.0)
    ctl.set_joint("shoulder", 60.0)
    ctl.run(max_ticks=20)
    written = len(backend.goals)
    ctl.stop()
    assert backend.stopped_with == rig.on_stop and backend.events[-1] == rig.on_stop
    assert not ctl.set_joint("shoulder", -60.0)
    ctl.run(max_ticks=50)
    assert len(backend.goals) == written  # nothing written while stopped
    s = ctl.state()
    assert s.mode == "stopped" and s.ignored == 1
    ctl.resume()
    assert ctl.set_joint("shoulder", 0.0)
    ctl.run(max_ticks=300)
    assert math.degrees(ctl.state().command[0]) == pytest.approx(0.0, abs=1e-6)
    # The stop itself was instantaneous (an emergency stop), so check the limits after the resume only.
    resumed = backend.goals[written:]
    assert check_commands(np.array(resumed), limits_of(rig), rig.dt, backend.goals[written - 1]) == []


def test_watchdog_holds_after_the_timeout(rig):
    ctl, backend = make(rig, timeout=0.5)
    ctl.set_joint("wrist", 150.0)  # 0.8 s away at 240 deg/s
    ctl.run(max_ticks=45)
    assert not ctl.state().watchdog
    ctl.run(max_ticks=10)  # past the 0.5 s timeout: the target freezes where the joint can brake to rest
    s = ctl.state()
    assert s.watchdog
    held = math.degrees(s.target[2])
    assert math.degrees(s.command[2]) <= held < 150.0 - 1.0
    ctl.run(max_ticks=100)
    assert math.degrees(ctl.state().command[2]) == pytest.approx(held, abs=1e-6)
    ctl.run(max_ticks=100)
    assert math.degrees(ctl.state().command[2]) == pytest.approx(held, abs=1e-6)
    assert within_limits(rig, backend) == []
    assert ctl.set_joint("wrist", 150.0) and not ctl.state().watchdog  # the next input clears it


def test_torque_off_one_joint_leaves_the_others_live(rig):
    ctl, backend = make(rig)
    ctl.torque("elbow", False)
    assert backend.torque_mask.tolist() == [True, False, True] and ctl.state().mode == "live"
    assert not ctl.set_joint("elbow", 10.0)  # the hand has it
    assert ctl.set_joint("shoulder", 10.0)
    backend.position = np.radians([0.0, 33.0, 0.0])  # the elbow moved by hand
    ctl.run(max_ticks=200)
    s = ctl.state()
    assert math.degrees(s.command[0]) == pytest.approx(10.0, abs=1e-6)
    assert math.degrees(s.command[1]) == pytest.approx(33.0, abs=1e-9)  # follows the hand
    assert s.limp.tolist() == [False, True, False]
    # Torque on: the elbow holds where the hand left it; a slider then moves it from there, limited.
    ctl.torque("elbow", True)
    assert backend.torque_mask.all()
    on_at = len(backend.goals)
    assert ctl.set_joint("elbow", 40.0)
    ctl.run(max_ticks=1)
    assert 33.0 < math.degrees(ctl.state().command[1]) < 33.1
    ctl.run(max_ticks=200)
    goals = np.array(backend.goals)
    lim = limits_of(rig)
    assert check_commands(goals[:, [0, 2]], Limits(*(getattr(lim, f)[[0, 2]] for f in ('lower', 'upper', 'max_speed', 'max_accel'))), rig.dt, np.zeros(2)) == []
    assert check_commands(goals[on_at:], lim, rig.dt, goals[on_at - 1]) == []


def test_torque_off_every_joint_is_limp_mode(rig):
    ctl, backend = make(rig)
    ctl.torque(None, False)
    assert not backend.torque_on and ctl.state().mode == "limp"
    assert not ctl.set_joint("elbow", 10.0)
    written = backend.goals_written
    backend.position = np.radians([5.0, 6.0, 7.0])  # moved by hand while limp
    ctl.tick()
    assert backend.goals_written == written  # nothing is written to a limp puppet
    ctl.torque(None, True)
    assert backend.torque_on and ctl.state().mode == "live"
    np.testing.assert_allclose(np.degrees(ctl.state().command), [5, 6, 7])


def test_a_take_records_the_present_angles_every_tick(rig):
    ctl, backend = make(rig)
    ctl.torque("wrist", False)
    ctl.start_take()
    for k in range(50):
        backend.position = np.radians([0.0, 0.0, k * 0.5])
        ctl.tick()
        ctl.clock.sleep_until(ctl.clock.now() + rig.dt)
    t, angles = ctl.end_take()
    assert angles.shape == (50, 3) and not ctl.recording
    np.testing.assert_allclose(t, np.arange(50) * rig.dt, atol=1e-9)
    np.testing.assert_allclose(np.degrees(angles[:, 2]), np.arange(50) * 0.5)


def test_play_runs_a_show_through_the_limits(rig):
    show = load_show(SHOW)
    ctl, backend = make(rig, start=np.radians([10.0, 20.0, 0.0]))
    ctl.shows = {"wave": show}
    assert ctl.play("wave")
    ctl.run(max_ticks=5)
    assert ctl.state().playing == "wave"
    n = int(round(show.duration / rig.dt)) + 400
    ctl.run(max_ticks=n)  # far past the input timeout: the watchdog must not freeze a show in progress
    np.testing.assert_allclose(ctl.state().command, show.sample([show.duration])[0], atol=1e-6)
    assert within_limits(rig, backend, start=np.radians([10.0, 20.0, 0.0])) == []
    with pytest.raises(KeyError, match="no show 'bow'"):
        ctl.play("bow")


def _poll(predicate, timeout_s=30.0):  # generous: only a real fault misses it
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.005)
    return predicate()


def test_osc_over_loopback_moves_the_joint(rig):
    ctl, backend = make(rig, timeout=10.0)
    with OscInput(ctl, host="127.0.0.1", port=0) as osc:
        client = SimpleUDPClient("127.0.0.1", osc.port)
        client.send_message("/puppetrig/joint/elbow", 30.0)
        assert _poll(lambda: osc.counts["handled"] == 1)
        client.send_message("/puppetrig/play", "wave")  # no show of that name was given
        client.send_message("/puppetrig/joint/knee", 1.0)
        assert _poll(lambda: osc.counts["bad"] == 2)
    ctl.run(max_ticks=200)
    assert math.degrees(ctl.state().command[1]) == pytest.approx(30.0, abs=1e-6)
    assert within_limits(rig, backend) == []


def test_osc_play_cues_a_show(rig):
    show = load_show(SHOW)
    ctl, backend = make(rig, timeout=0.5)
    ctl.shows["wave"] = show
    with OscInput(ctl, host="127.0.0.1", port=0) as osc:
        SimpleUDPClient("127.0.0.1", osc.port).send_message("/puppetrig/play", "wave")
        assert _poll(lambda: osc.counts["handled"] == 1)
    ctl.run(max_ticks=int(show.duration / rig.dt) + 300)
    np.testing.assert_allclose(ctl.state().command, show.sample([show.duration])[0], atol=1e-6)
    assert within_limits(rig, backend) == []


def test_osc_token_refuses_messages_without_it(rig):
    ctl, backend = make(rig, timeout=10.0)
    with OscInput(ctl, host="127.0.0.1", port=0, token="s3cret") as osc:
        client = SimpleUDPClient("127.0.0.1", osc.port)
        client.send_message("/puppetrig/joint/elbow", 30.0)
        client.send_message("/puppetrig/stop", [])
        client.send_message("/puppetrig/joint/elbow", ["wrong", 30.0])
        assert _poll(lambda: osc.counts["refused"] == 3)
        client.send_message("/puppetrig/joint/shoulder", ["s3cret", -20.0])
        assert _poll(lambda: osc.counts["handled"] == 1)
    assert ctl.state().mode == "live"
    ctl.run(max_ticks=200)
    np.testing.assert_allclose(np.degrees(ctl.state().command), [-20, 0, 0], atol=1e-6)


def test_midi_cc_maps_onto_the_degree_range(rig, tmp_path):
    path = tmp_path / "knobs.yaml"
    path.write_text("controls:\n"
                    "  - {channel: 2, cc: 7, joint: elbow, min_deg: 0, max_deg: 127}\n"
                    "  - {channel: 1, cc: 1, joint: wrist}\n")
    midi_map = load_midi_map(path, rig)
    ctl, backend = make(rig, timeout=10.0)
    assert apply_midi(mido.Message("control_change", channel=1, control=7, value=64), ctl, midi_map)
    assert apply_midi(mido.Message("control_change", channel=0, control=1, value=127), ctl, midi_map)
    assert not apply_midi(mido.Message("control_change", channel=0, control=7, value=64), ctl, midi_map)
    assert not apply_midi(mido.Message("note_on", note=60), ctl, midi_map)
    np.testing.assert_allclose(np.degrees(ctl.state().target), [0, 64, 150])
    ctl.run(max_ticks=300)
    np.testing.assert_allclose(np.degrees(ctl.state().command), [0, 64, 150], atol=1e-6)
    assert within_limits(rig, backend) == []


def test_midi_map_errors_are_one_line_each(rig, tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("controls:\n"
                    "  - {channel: 1, cc: 1, joint: elbo}\n"
                    "  - {channel: 1, cc: 2, joint: elbow, max_deg: 200}\n")
    with pytest.raises(ConfigError) as err:
        load_midi_map(path, rig)
    assert err.value.problems == [
        "bad.yaml: controls[0].joint: no joint 'elbo' in rig arm3; did you mean 'elbow'?",
        "bad.yaml: controls[1].max_deg: 200 is outside joint elbow's range -10..135; give a value inside it",
    ]
    path.write_text("controls:\n  - {channel: 17, cc: 1, joint: elbow, knob: 3}\n")
    with pytest.raises(ConfigError) as err:
        load_midi_map(path, rig)
    assert len(err.value.problems) == 2 and all(p.startswith("bad.yaml: controls[0].") for p in err.value.problems)


CLI = """
import argparse, sys
from controller.cli.live import add_live_parser
p = argparse.ArgumentParser(); sub = p.add_subparsers()
add_live_parser(sub)
args = p.parse_args(sys.argv[1:])
sys.exit(args.func(args))
"""


def test_cli_runs_until_sigterm_and_applies_on_stop():
    proc = subprocess.Popen([sys.executable, "-c", CLI, "live", str(RIG), "--osc-port", "0", "--host", "0.0.0.0",
                             "--http-port", "0"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = proc.stdout.readline()
        assert "not loopback: token" in first  # not loopback, no --token: one is generated and printed
        token = first.split("token ")[1].split()[0]
        assert f"?token={token}" in proc.stdout.readline()  # the desk's URL carries it
        assert "Ctrl-C stops" in proc.stdout.readline()
        proc.send_signal(signal.SIGTERM)
        out, err = proc.communicate(timeout=30)  # generous: a loaded machine
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 143, err
    assert "servos left in hold" in out


def test_threaded_loop_on_the_real_clock(rig):
    backend = RecordingBackend(rig)
    with LiveController(rig, backend, input_timeout_s=5.0) as ctl:
        ctl.start()
        assert ctl.running
        ctl.set_joint("elbow", 20.0)  # from this thread while the loop ticks in its own
        assert _poll(lambda: abs(math.degrees(ctl.state().command[1]) - 20.0) < 1e-6)
    assert not ctl.running and backend.stopped_with == rig.on_stop and backend.events[-1] == "close"
    goals = np.array(backend.goals)
    assert check_commands(goals, limits_of(rig), rig.dt, np.zeros(3)) == []


def test_an_attached_input_lets_a_slow_move_finish_and_its_going_holds(rig):
    ctl, backend = make(rig, timeout=0.5)
    ctl.attach_input()  # a desk page
    ctl.set_joint("wrist", 150.0)  # 0.8 s away at 240 deg/s: longer than the input timeout
    ctl.run(max_ticks=150)
    assert not ctl.state().watchdog
    assert math.degrees(ctl.state().command[2]) == pytest.approx(150.0, abs=1e-6)
    ctl.set_joint("wrist", -150.0)
    ctl.run(max_ticks=20)
    ctl.detach_input("the page closed")  # mid-move: holds where it can brake to rest
    ctl.run(max_ticks=150)
    s = ctl.state()
    assert s.watchdog and -150.0 + 1.0 < math.degrees(s.command[2]) < 150.0
    assert within_limits(rig, backend) == []


def test_run_paused_lends_the_backend_with_the_loop_paused_then_adopts_the_new_rig(rig):
    """Issue 12: the desk's dry run gets the backend through a public method, not the controller's lock."""
    import yaml

    from kinematics import rig_from_dict

    data = yaml.safe_load(RIG.read_text())
    data["bones"][2]["joint"]["range_deg"] = [-20, 100]  # the elbow calibrated anew
    new_rig = rig_from_dict(data, RIG)
    backend = RecordingBackend(rig)
    with LiveController(rig, backend, input_timeout_s=5.0) as ctl:
        ctl.start()
        seen = {}

        def job(b):
            seen["running"], seen["backend"], seen["goals"] = ctl.running, b, len(backend.goals)
            b.rig = new_rig  # the backend now speaks the new calibration, as reopen_with leaves it
            b.write_goals(np.zeros(3))  # the job drives the servos itself
            seen["after"] = len(backend.goals)
            return "report"

        assert ctl.run_paused(job, adopt=new_rig, stop_if=lambda r: r == "stopped early") == "report"
        assert seen["running"] is False and seen["backend"] is backend and seen["after"] == seen["goals"] + 1
        assert ctl.running and ctl.rig is new_rig and ctl.state().mode == "live"
        assert math.degrees(ctl.limits.lower[1]) == pytest.approx(-20)
        assert not ctl.set_joint("elbow", float("nan")) and ctl.set_joint("elbow", -50.0)
        assert _poll(lambda: math.degrees(ctl.state().target[1]) == pytest.approx(-20))  # the new range

        assert ctl.run_paused(lambda b: "stopped early", stop_if=lambda r: r == "stopped early") == "stopped early"
        assert ctl.running and ctl.state().mode == "stopped" and backend.stopped_with == rig.on_stop

        def broken(b):
            raise RuntimeError("bus gone")

        with pytest.raises(RuntimeError, match="bus gone"):
            ctl.run_paused(broken, adopt=rig)
        assert ctl.running and ctl.rig is new_rig  # nothing adopted; the loop goes on

        def switched_then_broken(b):
            b.rig = rig  # the servos were switched to a calibration, then the job failed
            raise RuntimeError("far outside its new range")

        with pytest.raises(RuntimeError, match="far outside"):
            ctl.run_paused(switched_then_broken, adopt=rig)
        assert ctl.running and ctl.rig is rig  # the controller's limits follow the servo map the backend has
        # two of arm3's bones, without its shell (whose radius_m names the bones left out)
        other = rig_from_dict({**data, "bones": data["bones"][:2], "shell": None}, RIG)
        with pytest.raises(ValueError, match="other joints"):
            ctl.run_paused(job, adopt=other)
