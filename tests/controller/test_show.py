"""Show files: parsing every key form, semantics of sampling, and one test per class of bad show."""

import math

import numpy as np
import pytest
import yaml
from scipy.interpolate import PchipInterpolator

from controller.show import load_show
from kinematics import ConfigError, load_rig

from ..kinematics.rigs import CONFIGS

ARM3 = load_rig(CONFIGS / "rigs" / "arm3.yaml")


def write(tmp_path, show: dict, name="show.yaml"):
    path = tmp_path / name
    path.write_text(yaml.safe_dump(show, sort_keys=False))
    return path


def show_of(tmp_path, tracks=None, keyframes=None, poses=None, loop=False):
    data = {"name": "t", "rig": str(CONFIGS / "rigs" / "arm3.yaml"), "loop": loop}
    if poses is not None:
        data["poses"] = poses
    if tracks is not None:
        data["tracks"] = tracks
    if keyframes is not None:
        data["keyframes"] = keyframes
    return write(tmp_path, data)


def problems(path):
    with pytest.raises(ConfigError) as info:
        load_show(path)
    assert all(line.startswith("show.yaml: ") and "\n" not in line for line in info.value.problems)
    return "\n".join(info.value.problems)


@pytest.mark.parametrize("name", ["wave", "conversation", "bow"])
def test_example_shows_load_and_stay_in_range(name):
    show = load_show(CONFIGS / "shows" / f"{name}.yaml")
    frames = show.sample(np.arange(0, show.duration + 0.5, 0.01))
    assert np.all(frames >= show.rig.lower - 1e-12) and np.all(frames <= show.rig.upper + 1e-12)


def test_default_cubic_is_scipy_pchip_in_radians(tmp_path):
    keys = [[0, 0], [0.7, 40], [1.1, 35], [2.0, -20], [3.2, 60]]
    show = load_show(show_of(tmp_path, {"shoulder": {"keys": keys}}))
    t = np.linspace(0, 3.2, 97)
    ref = PchipInterpolator([k[0] for k in keys], np.radians([k[1] for k in keys]))(t)
    np.testing.assert_allclose(show.sample(t)[:, 0], ref, atol=1e-9)


def test_untracked_joints_hold_rest_and_ends_hold(tmp_path):
    show = load_show(show_of(tmp_path, {"elbow": {"keys": [[1.0, 10], [2.0, 30]]}}))
    frames = np.degrees(show.sample([0.0, 0.5, 1.0, 2.0, 9.0]))
    np.testing.assert_allclose(frames[:, 0], 0)  # shoulder: no track, rest angle
    np.testing.assert_allclose(frames[:, 1], [10, 10, 10, 30, 30])
    assert show.duration == 2.0


def test_short_and_mapping_key_forms(tmp_path):
    tracks = {"elbow": {"interp": "cubic", "keys": [
        [0.0, 0], [1.0, 40, "step"], {"t": 2.0, "deg": 10, "interp": "linear"}, {"t": 3.0, "deg": 30}]}}
    show = load_show(show_of(tmp_path, tracks))
    deg = np.degrees(show.sample([1.5, 1.999, 2.5]))[:, 1]
    np.testing.assert_allclose(deg, [40, 40, 20], atol=1e-9)


def test_ease_in_out_midpoint_and_explicit_handles_win(tmp_path):
    tracks = {"elbow": {"keys": [{"t": 0, "deg": 0, "ease": "in_out"}, {"t": 2, "deg": 40}]}}
    show = load_show(show_of(tmp_path, tracks))
    assert math.isclose(math.degrees(show.sample([1.0])[0, 1]), 20, abs_tol=1e-9)
    # An explicit `in` handle replaces the preset's: a flat handle a whole segment long at the
    # end pulls the curve toward 40 earlier than the symmetric preset does.
    tracks["elbow"]["keys"][1]["in"] = [-2.0, 0]
    pulled = load_show(show_of(tmp_path, tracks)).sample([1.0])[0, 1]
    assert math.degrees(pulled) > 20.5


def test_keyframes_put_a_key_on_every_pose_joint(tmp_path):
    poses = {"up": {"shoulder": 30, "elbow": 60}}
    show = load_show(show_of(tmp_path, {"shoulder": {"keys": [[0, 0]]}}, [{"t": 2.0, "pose": "up"}], poses))
    np.testing.assert_allclose(np.degrees(show.sample([2.0])[0]), [30, 60, 0], atol=1e-12)


def test_loop_wraps(tmp_path):
    show = load_show(show_of(tmp_path, {"elbow": {"interp": "linear", "keys": [[0, 0], [2, 40]]}}, loop=True))
    np.testing.assert_allclose(np.degrees(show.sample([1.0, 3.0, 5.0])[:, 1]), [20, 20, 20], atol=1e-9)


# --- bad shows -----------------------------------------------------------------------

def test_times_must_increase(tmp_path):
    path = show_of(tmp_path, {"elbow": {"keys": [[0, 0], [2, 10], [1, 5]]}})
    assert "tracks.elbow.keys[2]: t 1 s does not come after the previous key's 2 s" in problems(path)


def test_unknown_joint_suggests(tmp_path):
    path = show_of(tmp_path, {"elbo": {"keys": [[0, 0]]}})
    assert "tracks.elbo: no joint named 'elbo' in rig arm3; did you mean 'elbow'?" in problems(path)


def test_unknown_pose(tmp_path):
    path = show_of(tmp_path, {}, [{"t": 1, "pose": "upp"}], {"up": {"elbow": 10}})
    assert "keyframes[0].pose: no pose named 'upp'; did you mean 'up'?" in problems(path)


def test_key_outside_range_says_by_how_much(tmp_path):
    path = show_of(tmp_path, {"elbow": {"keys": [[0, 0], [1, 150]]}})
    assert "tracks.elbow.keys[1]: 150 deg is outside elbow's range -10..135 by 15 deg" in problems(path)


def test_pose_outside_range(tmp_path):
    path = show_of(tmp_path, {}, [], {"up": {"shoulder": -100}})
    assert "poses.up.shoulder: -100 deg is outside shoulder's range -90..90 by 10 deg" in problems(path)


def test_handle_running_backwards(tmp_path):
    tracks = {"elbow": {"keys": [{"t": 0, "deg": 0, "out": [-0.2, 5]}, {"t": 1, "deg": 10}]}}
    assert "tracks.elbow.keys[0].out: handle time -0.2 s must lie in 0..1 s" in problems(show_of(tmp_path, tracks))


def test_handle_past_previous_key(tmp_path):
    tracks = {"elbow": {"keys": [[0, 0], {"t": 0.5, "deg": 10, "in": [-0.8, 0]}]}}
    assert "tracks.elbow.keys[1].in: handle time -0.8 s must lie in -0.5..0 s" in problems(show_of(tmp_path, tracks))


def test_keyframe_clashing_with_track_key(tmp_path):
    path = show_of(tmp_path, {"elbow": {"keys": [[0, 0], [1, 10]]}}, [{"t": 1, "pose": "p"}], {"p": {"elbow": 5}})
    assert "a key at t 1 s is already set by" in problems(path)


def test_bad_key_shapes_and_names(tmp_path):
    path = show_of(tmp_path, {"elbow": {"keys": [[0], [1, 2, "cubicc"], {"t": 2, "deg": 1, "eaze": "in"}]}})
    msg = problems(path)
    assert "tracks.elbow.keys[0]: a key is [t_s, deg] or [t_s, deg, interp], got 1 items" in msg
    assert "tracks.elbow.keys[1].interp: Input should be 'step', 'linear', 'cubic', 'bezier' or 'min_jerk'" in msg
    assert "tracks.elbow.keys[2].eaze: unknown key; did you mean 'ease'?" in msg


def test_negative_time_and_nan(tmp_path):
    path = show_of(tmp_path, {"elbow": {"keys": [[-1, 0], [1, float("nan")]]}})
    msg = problems(path)
    assert "tracks.elbow.keys[0].t: Input should be greater than or equal to 0" in msg
    assert "tracks.elbow.keys[1].deg: must be a finite number" in msg


def test_missing_rig(tmp_path):
    path = write(tmp_path, {"name": "t", "tracks": {}})
    assert "rig: missing; give `rig: ../rigs/<name>.yaml` or --rig" in problems(path)


def test_rig_override(tmp_path):
    path = write(tmp_path, {"name": "t", "tracks": {"jaw": {"keys": [[0, 0], [1, 20]]}}})
    show = load_show(path, rig_path=CONFIGS / "rigs" / "head.yaml")
    assert show.rig.name == "head"


# --- every problem at once (issue 15) ----------------------------------------------------------------------------

def test_nan_misspelled_joint_and_out_of_range_key_in_one_pass(tmp_path):
    """Regression (issue 15): a NaN stopped the check, so the other two were told only one fix later."""
    path = show_of(tmp_path, {"elbow": {"keys": [[0, 0], [1, float("nan")], [2, 300]]},
                              "elbo": {"keys": [[0, 0]]}})
    lines = problems(path).splitlines()
    assert lines == ["show.yaml: tracks.elbow.keys[1].deg: must be a finite number, not nan",
                     "show.yaml: tracks.elbo: no joint named 'elbo' in rig arm3; did you mean 'elbow'?",
                     # keys[2] as written in the file, though keys[1] was left out of the checks
                     "show.yaml: tracks.elbow.keys[2]: 300 deg is outside elbow's range -10..135 by 165 deg"]


def test_schema_problems_in_keyframes_and_poses_still_check_the_rest(tmp_path):
    path = show_of(tmp_path, {"wrist": {"interp": "cubicc", "keys": [[0, 0], [1, 500]]}},
                   [{"t": -1, "pose": "up"}, {"t": 2, "pose": "upp"}], {"up": {"shoulder": float("inf"), "elbw": 5}})
    msg = problems(path)
    assert "tracks.wrist.interp: Input should be" in msg
    assert "keyframes[0].t: Input should be greater than or equal to 0" in msg
    assert "poses.up.shoulder: must be a finite number" in msg
    assert "poses.up.elbw: no joint named 'elbw' in rig arm3; did you mean 'elbow'?" in msg
    assert "keyframes[1].pose: no pose named 'upp'; did you mean 'up'?" in msg
    assert "tracks.wrist.keys[1]: 500 deg is outside wrist's range" in msg


def test_a_misspelled_required_key_is_one_line(tmp_path):
    path = write(tmp_path, {"nmae": "t", "rig": str(CONFIGS / "rigs" / "arm3.yaml"), "tracks": {}})
    assert problems(path).splitlines() == ["show.yaml: nmae: unknown key; did you mean 'name'? (required, and not given)"]


def test_empty_show_file_is_told_so(tmp_path):
    path = tmp_path / "show.yaml"
    path.write_text("# nothing yet\n")
    assert problems(path).splitlines() == ["show.yaml: (top level): the file is empty; a show is a mapping with "
                                           "`name`, `rig` and `tracks`"]


def test_key_written_twice_is_told_with_the_rest(tmp_path):
    path = tmp_path / "show.yaml"
    path.write_text(f"name: t\nrig: {CONFIGS / 'rigs' / 'arm3.yaml'}\ntracks:\n"
                    "  elbow: {keys: [[0, 0], [1, 300]]}\n  elbow: {keys: [[0, 0], [1, 200]]}\n")
    lines = problems(path).splitlines()
    assert len(lines) == 2
    assert lines[0].startswith("show.yaml: line 5 column 3: YAML syntax: key 'elbow' appears twice")
    assert "200 deg is outside elbow's range" in lines[1]  # the last one written, as PyYAML keeps it
