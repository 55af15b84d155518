"""The player on a fake clock: timing without drift, limits on every command, stop handling, logs."""

import csv
import math
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from controller.backend import DryBackend
from controller.clock import SimulatedClock
from controller.safety import StartRefused, check_commands, limits_of
from controller.player import Player, PlayOptions
from controller.show import load_show
from kinematics import load_rig, rig_from_dict

from ..kinematics.rigs import CONFIGS, random_rig_dict

ROOT = CONFIGS.parent


class RecordingBackend(DryBackend):
    """A dry backend that remembers every clock reading and goal, like a logic analyser on the bus."""

    def __init__(self, rig, start=None, lag=False):
        super().__init__(rig, start)
        self.times, self.goals = [], []

    def advance(self, t_s):
        self.times.append(t_s)

    def write_goals(self, angles):
        super().write_goals(angles)
        self.goals.append(np.array(angles))


class JitterClock(SimulatedClock):
    """Sleeps overshoot by up to 30% of a tick, as a loaded machine's do."""

    def __init__(self, dt, seed=0):
        super().__init__(0.0)
        self.rng, self.dt = np.random.default_rng(seed), dt

    def sleep_until(self, t):
        super().sleep_until(t + self.rng.uniform(0, 0.3 * self.dt))


def write_show(tmp_path, rig_path, tracks, name="s.yaml", loop=False):
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"name": "t", "rig": str(rig_path), "loop": loop, "tracks": tracks}))
    return path


def play(show, backend, clock=None, **options):
    return Player(show, backend, clock=clock or SimulatedClock(), options=PlayOptions(**options)).run()


def test_tick_k_is_at_exactly_k_over_rate(tmp_path):
    show = load_show(CONFIGS / "shows" / "wave.yaml")
    backend = RecordingBackend(show.rig)
    report = play(show, backend)
    times = np.array(backend.times)
    np.testing.assert_array_equal(times, np.arange(len(times)) * show.rig.dt)
    assert report.late_ticks == 0 and report.exit_code == 0
    assert backend.events[-2:] == ["hold", "close"]


def test_ten_minute_show_accumulates_no_drift(tmp_path):
    rig = CONFIGS / "rigs" / "arm3.yaml"
    show = load_show(write_show(tmp_path, rig, {"elbow": {"keys": [[0, 0], [300, 90], [600, 0]]}}))
    dt = show.rig.dt
    backend = RecordingBackend(show.rig)
    clock = JitterClock(dt)
    report = play(show, backend, clock=clock)
    times = np.array(backend.times)
    deadlines = np.arange(len(times)) * dt
    # Every tick starts within its own sleep's jitter of k / rate: errors never add up.
    assert report.ticks == 60_001 + report.soft_start_ticks - report.skipped_ticks
    assert np.all(times - deadlines >= 0) and np.all(times - deadlines < 0.3 * dt + 1e-9)
    # The last tick, show time 600 s, comes exactly 600 s after the first show tick.
    assert abs(times[-1] - 600.0 - report.soft_start_ticks * dt) < 0.3 * dt


def test_the_report_keeps_bounded_memory_however_long_the_show(monkeypatch):
    """A show looping all day: the report keeps the last LATENESS_KEPT ticks' lateness, not every tick's."""
    import controller.player as player_module

    monkeypatch.setattr(player_module, "LATENESS_KEPT", 100)
    show = load_show(CONFIGS / "shows" / "wave.yaml")
    report = play(show, RecordingBackend(show.rig), loops=3)
    assert report.ticks > 1000 and len(report.lateness_s) == 100


def test_speed_and_section(tmp_path):
    show = load_show(CONFIGS / "shows" / "wave.yaml")
    backend = RecordingBackend(show.rig)
    report = play(show, backend, speed=2.0, start_s=1.0, end_s=3.0)
    assert report.show_time_s == pytest.approx(3.0)
    assert report.ticks - report.soft_start_ticks == 101  # 2 s of show at 2x: 1 s of ticks, both ends


def test_soft_start_from_a_displaced_pose_respects_limits():
    show = load_show(CONFIGS / "shows" / "wave.yaml")
    rig = show.rig
    start = np.radians([60.0, 100.0, -120.0])
    backend = RecordingBackend(rig, start=start)
    report = play(show, backend)
    goals = np.array(backend.goals)
    assert report.soft_start_ticks > 10
    assert check_commands(goals, limits_of(rig), rig.dt, start) == []
    np.testing.assert_allclose(goals[report.soft_start_ticks - 1], show.start_pose, atol=1e-12)


def test_start_far_outside_range_is_refused_and_names_joint():
    show = load_show(CONFIGS / "shows" / "wave.yaml")
    backend = RecordingBackend(show.rig, start=np.radians([0.0, -60.0, 0.0]))
    with pytest.raises(StartRefused, match=r"joint elbow \(servo 2\) reads -60.0 deg, far outside its range -10..135"):
        play(show, backend)
    assert backend.goals == [] and backend.events[-1] == "close"


def random_show(rng, rig, path):
    tracks = {}
    for joint in rig.joints:
        if rng.random() < 0.2:
            continue
        n = int(rng.integers(1, 7))
        times = np.cumsum(rng.uniform(0.02, 0.6, n)) - 0.02
        lo, hi = math.degrees(joint.lower), math.degrees(joint.upper)
        kinds = ["step", "linear", "cubic", "min_jerk", "bezier"]
        keys = [[float(t), float(rng.uniform(lo, hi)), str(rng.choice(kinds))] for t in times]
        tracks[joint.name] = {"keys": keys}
    path.write_text(yaml.safe_dump({"name": "random", "tracks": tracks}))
    return load_show(path, rig=rig)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1))
def test_no_command_ever_leaves_the_limits(tmp_path_factory, seed):
    rng = np.random.default_rng(seed)
    data = random_rig_dict(rng)
    data["control_rate_hz"] = float(rng.choice([50, 100, 200]))
    for bone in data["bones"]:
        if "joint" in bone:
            bone["joint"]["max_speed_dps"] = float(rng.uniform(20, 400))
            bone["joint"]["max_accel_dps2"] = float(rng.uniform(50, 5000))
    rig = rig_from_dict(data)
    assume(rig.n_joints > 0)
    show = random_show(rng, rig, tmp_path_factory.mktemp("s") / "show.yaml")
    start = rng.uniform(rig.lower, rig.upper)
    backend = RecordingBackend(rig, start=start)
    play(show, backend, speed=float(rng.choice([0.5, 1, 3])))
    goals = np.array(backend.goals).reshape(-1, rig.n_joints)
    assert check_commands(goals, limits_of(rig), rig.dt, start) == []
    assert np.all(np.isfinite(goals))


def test_commands_equal_the_show_where_it_is_within_limits():
    show = load_show(CONFIGS / "shows" / "wave.yaml")  # `puppetrig check` says it is within limits
    backend = RecordingBackend(show.rig)
    report = play(show, backend)
    goals = np.array(backend.goals)[report.soft_start_ticks:]
    expected = show.sample(np.arange(len(goals)) * show.rig.dt)
    np.testing.assert_allclose(goals, expected, atol=1e-12)
    assert report.limited_ticks == 0


def test_looping_plays_n_times(tmp_path):
    show = load_show(write_show(tmp_path, CONFIGS / "rigs" / "arm3.yaml",
                                {"elbow": {"interp": "linear", "keys": [[0, 0], [1, 10], [2, 0]]}}))
    backend = RecordingBackend(show.rig)
    report = play(show, backend, loops=3)
    assert report.show_time_s == pytest.approx(6.0)
    goals = np.degrees(np.array(backend.goals)[report.soft_start_ticks:, 1])
    np.testing.assert_allclose(goals[[100, 300, 500]], [10, 10, 10], atol=1e-9)


# --- a real process, real signals --------------------------------------------------------

def _start(tmp_path, show, *extra):
    exe = Path(sys.executable).with_name("puppetrig")
    log = tmp_path / "run.csv"
    proc = subprocess.Popen([exe, "play", str(show), "--log", str(log), "--quiet", *extra],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while time.monotonic() < deadline:  # wait until it is playing: 30 rows of log
        if log.exists() and log.read_text().count("\n") > 30:
            return proc, log
        time.sleep(0.02)
    proc.kill()
    pytest.fail(f"player did not start: {proc.communicate()}")


def _rows(log):
    with open(log) as f:
        return list(csv.DictReader(f))


@pytest.mark.parametrize("sig,code,on_stop", [(signal.SIGINT, 130, "hold"), (signal.SIGTERM, 143, "relax")])
def test_signal_stops_within_limits_and_applies_on_stop(tmp_path, sig, code, on_stop):
    rig = (CONFIGS / "rigs" / "arm3.yaml").read_text().replace("on_stop: hold", f"on_stop: {on_stop}")
    (tmp_path / "rig.yaml").write_text(rig)
    # Looped 1000 times (6500 s): the signal comes before the end however late this process sends it.
    proc, log = _start(tmp_path, CONFIGS / "shows" / "wave.yaml", "--rig", str(tmp_path / "rig.yaml"),
                       "--loops", "1000")
    proc.send_signal(sig)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == code, err
    assert f"stopped by signal {int(sig)}" in out and f"servos left in {on_stop}" in out
    rows = _rows(log)
    t = np.array([float(r["t_s"]) for r in rows])
    assert t[-1] < 6500  # it stopped before the end
    # The log is complete: one row per tick played up to the stop (braking rows repeat the last show
    # time); a loaded machine skips whole ticks, never part of one.
    ticks = np.diff(t) / 0.01
    assert np.all(ticks >= 0) and np.allclose(ticks, np.rint(ticks), atol=1e-3)
    goals = np.radians([[float(r[f"{j}.goal_deg"]) for j in ("shoulder", "elbow", "wrist")] for r in rows])
    arm3 = load_rig(CONFIGS / "rigs" / "arm3.yaml")
    # The log keeps 1e-6 deg: a second difference of that is 0.02 deg/s^2, far below 0.1 % of a limit.
    assert check_commands(goals, limits_of(arm3), 0.01, np.zeros(3), tol=1e-3) == []
