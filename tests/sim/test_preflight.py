"""Preflight on the MuJoCo puppet: slow shows pass, impossible ones fail with the joint named."""

import numpy as np
import yaml

from controller.cli import main
from controller.show import load_show
from kinematics import rig_from_dict
from sim.preflight import find_collisions, run_preflight, segment_distance

from ..kinematics.rigs import CONFIGS


def _show(tmp_path, rig_data, tracks, name="show.yaml"):
    rig_path = tmp_path / "rig.yaml"
    rig_path.write_text(yaml.safe_dump(rig_data, sort_keys=False))
    path = tmp_path / name
    path.write_text(yaml.safe_dump({"name": "t", "rig": str(rig_path), "tracks": tracks}))
    return path


def arm3():
    return yaml.safe_load((CONFIGS / "rigs" / "arm3.yaml").read_text())


def test_slow_show_is_followed_closely(tmp_path):
    path = _show(tmp_path, arm3(), {"elbow": {"keys": [{"t": 0, "deg": 0, "ease": "in_out"}, [3.0, 40]]}})
    result = run_preflight(load_show(path))
    elbow = result.joints[1]
    # 40 deg in 3 s peaks near 20 deg/s: a servo lags by a degree or two at most (gravity and damping).
    assert elbow.peak_error_deg < 2.5
    assert result.passed
    np.testing.assert_allclose(np.degrees(result.present[-1, 1]), 40, atol=2.0)


def test_show_beyond_stall_torque_fails_and_exits_1(tmp_path, capsys):
    data = arm3()
    data["bones"][1]["mass_kg"] = 1.5           # a heavy upper arm: 1.5 kg at 0.1 m is 1.5 N m at horizontal
    data["bones"][1]["joint"]["range_deg"] = [-120, 120]
    path = _show(tmp_path, data, {"shoulder": {"keys": [{"t": 0, "deg": 0, "ease": "in_out"}, [2.0, 90], [4.0, 90]]}})
    result = run_preflight(load_show(path))
    shoulder = result.joints[0]
    assert not result.passed
    assert shoulder.torque_fraction > 0.9 and shoulder.saturated_s > 0.1
    assert any(f.startswith("shoulder: needs") for f in result.failures)
    assert main(["check", str(path), "--sim"]) == 1
    assert "FAILED" in capsys.readouterr().out


def test_plot_is_written(tmp_path):
    path = _show(tmp_path, arm3(), {"elbow": {"keys": [[0, 0], [1.0, 30]]}})
    png = tmp_path / "pf.png"
    assert main(["check", str(path), "--sim", "--plot", str(png)]) == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000


def test_segment_distance_against_dense_sampling():
    rng = np.random.default_rng(4)
    p1, q1, p2, q2 = rng.normal(size=(4, 100, 3))  # 100 pairs: the brute force holds 100 x 401 x 401 distances
    q2[:10] = p2[:10]  # some point segments
    got = segment_distance(p1, q1, p2, q2)
    s = np.linspace(0, 1, 401)
    a = p1[:, None] + (q1 - p1)[:, None] * s[None, :, None]
    b = p2[:, None] + (q2 - p2)[:, None] * s[None, :, None]
    brute = np.linalg.norm(a[:, :, None] - b[:, None, :], axis=-1).min(axis=(1, 2))
    assert np.all(got <= brute + 1e-12) and np.all(brute - got < 5e-3)


def test_arms_in_parallel_planes_never_collide():
    rig = rig_from_dict({"name": "v", "bones": [
        {"name": "base", "length": 0.1, "origin": [0, 0, 0], "tangent": [0, 0, 1], "normal": [1, 0, 0]},
        {"name": "left", "parent": "base", "attach": [0.1, 0, 0.1], "length": 0.3,
         "joint": {"name": "l", "axis": "binormal", "range_deg": [-90, 90], "max_speed_dps": 90,
                   "max_accel_dps2": 500, "servo": {"id": 1, "model": "XL430-W250"}}},
        {"name": "right", "parent": "base", "attach": [0.1, 0, -0.1], "length": 0.3,
         "joint": {"name": "r", "axis": "binormal", "range_deg": [-90, 90], "max_speed_dps": 90,
                   "max_accel_dps2": 500, "servo": {"id": 2, "model": "XL430-W250"}}}]})
    # Both arms swing about the base's binormal in planes 0.2 m apart: however they swing, they never touch.
    angles = np.radians([[0, 0], [80, -80], [-90, 90]])
    assert find_collisions(rig, angles, np.arange(3) * 0.01) == []


def test_bones_meeting_collide(tmp_path):
    rig = rig_from_dict({"name": "v", "bones": [
        {"name": "base", "length": 0.1, "origin": [0, 0, 0], "tangent": [0, 0, 1], "normal": [1, 0, 0]},
        {"name": "front", "parent": "base", "attach": [0.1, 0.1, 0], "length": 0.3,
         "joint": {"name": "f", "axis": "binormal", "range_deg": [-90, 90], "max_speed_dps": 90,
                   "max_accel_dps2": 500, "servo": {"id": 1, "model": "XL430-W250"}}},
        {"name": "back", "parent": "base", "attach": [0.1, -0.1, 0], "length": 0.3,
         "joint": {"name": "b", "axis": "binormal", "range_deg": [-90, 90], "max_speed_dps": 90,
                   "max_accel_dps2": 500, "servo": {"id": 2, "model": "XL430-W250"}}}]})
    # Both stand upright 0.2 m apart; tipping them toward each other by 45 deg makes them cross.
    hits = find_collisions(rig, np.radians([[0, 0], [-45, 45]]), np.array([0.0, 1.0]))
    assert [(c.bone_a, c.bone_b, c.first_t) for c in hits] == [("front", "back", 1.0)]


# --- an interrupted preflight never passes (issue 15) ------------------------------------------------------------

def test_interrupted_preflight_is_neither_passed_nor_failed(tmp_path, capsys):
    """Regression (issue 15): a Ctrl-C stopped the player, and the partial run was reported PASSED (exit 0)."""
    import os
    import signal

    from sim.preflight import plot_title, preflight_report

    path = _show(tmp_path, arm3(), {"elbow": {"keys": [{"t": 0, "deg": 0, "ease": "in_out"}, [3.0, 40]]}})
    show = load_show(path)

    def ctrl_c_at_one_second(t):  # a real SIGINT to this process, as a terminal sends it, mid-show
        if t >= 1.0 and not fired:
            fired.append(t)
            os.kill(os.getpid(), signal.SIGINT)

    fired = []
    result = run_preflight(show, on_tick=ctrl_c_at_one_second)
    assert result.stopped_by == signal.SIGINT and not result.passed and result.failures == []
    assert 1.0 <= result.stopped_at_s < 3.0 and result.times[-1] == result.stopped_at_s
    assert f"interrupted at t={result.stopped_at_s:.2f} s" in result.verdict and "PASSED" not in result.verdict
    assert "interrupted at t=" in plot_title(result) and "passed" not in plot_title(result)
    from rich.console import Console

    console = Console(width=140, record=True)
    console.print(preflight_report(result))
    assert "PASSED" not in console.export_text()
