"""Where DQS and LBS part most (skin_preview.compare), and the preview options that use it and the camera."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from kinematics import load_rig
from skin_preview import largest_difference_time
from skin_preview.compare import method_differences
from skin_preview.shell import shell_for

from .conftest import ARM3
from .cli import one_line_error, run


@pytest.fixture(scope="module")
def arm3():
    rig = load_rig(ARM3)
    return rig, shell_for(rig)


def test_the_largest_difference_is_at_the_twist_peak(arm3):
    """A hand-built show: the elbow bends to 60 deg over the first second (DQS and LBS nearly agree on a bend),
    then the wrist twists 0 -> 150 deg by t = 1.7 s and back by 2.5 s: the candy wrapper is worst at 1.7 s."""
    rig, shell = arm3
    times = np.round(np.arange(0.0, 2.51, 0.05), 2)
    elbow = np.interp(times, [0.0, 1.0, 2.5], [0.0, 60.0, 60.0])
    wrist = np.interp(times, [0.0, 1.0, 1.7, 2.5], [0.0, 0.0, 150.0, 0.0])
    angles = np.radians(np.stack([np.zeros_like(times), elbow, wrist], axis=1))
    assert largest_difference_time(rig, shell, times, angles) == pytest.approx(1.7)
    gaps = method_differences(rig, shell, angles)
    assert gaps[0] == pytest.approx(0.0, abs=1e-12)  # at rest both methods give the rest shell
    assert gaps[times == 1.7][0] > 3 * gaps[times == 1.0][0]  # the twist, not the bend, parts them


def test_the_same_method_never_differs_and_the_first_time_wins(arm3):
    rig, shell = arm3
    times = np.array([0.0, 0.5, 1.0])
    angles = np.radians([[0, 30, 90], [0, 60, 0], [0, 0, 0]])
    assert np.all(method_differences(rig, shell, angles, ("dqs", "dqs")) == 0.0)
    assert largest_difference_time(rig, shell, times, angles, ("lbs", "lbs")) == 0.0
    with pytest.raises(ValueError, match="same positive number"):
        largest_difference_time(rig, shell, times[:2], angles)


@pytest.fixture
def twist(tmp_path):
    show = {"name": "twist", "rig": str(ARM3), "tracks": {
        "elbow": {"interp": "linear", "keys": [[0, 0], [1.0, 60], [2.5, 60]]},
        "wrist": {"interp": "linear", "keys": [[0, 0], [1.0, 0], [1.7, 150], [2.5, 0]]}}}
    path = tmp_path / "twist.yaml"
    path.write_text(yaml.safe_dump(show))
    return path


def test_compare_without_at_renders_the_twist_peak_and_says_so(gl, twist, tmp_path, capsys):
    import imageio.v3 as iio

    run("preview", twist, "--size", "96x72", "--compare", "lbs", "--out", tmp_path / "peak.png")
    out = capsys.readouterr().out
    assert "t = 1.70 s" in out and "differ most" in out
    run("preview", twist, "--size", "96x72", "--compare", "lbs", "--at", "1.7", "--out", tmp_path / "at.png")
    assert "differ most" not in capsys.readouterr().out
    assert np.array_equal(iio.imread(tmp_path / "peak.png"), iio.imread(tmp_path / "at.png"))


def test_report_on_image_draws_the_figures(gl, twist, tmp_path, capsys):
    import imageio.v3 as iio

    run("preview", twist, "--size", "160x120", "--at", "1.7", "--out", tmp_path / "plain.png")
    run("preview", twist, "--size", "160x120", "--at", "1.7", "--report-on-image", "--out", tmp_path / "figs.png")
    assert "min radius" in capsys.readouterr().out  # the table is printed too
    plain, figs = iio.imread(tmp_path / "plain.png").astype(int), iio.imread(tmp_path / "figs.png").astype(int)
    changed = np.abs(plain - figs).sum(axis=-1) > 30
    assert changed[: 120 // 2, 160 // 3:].mean() > 0.05 and not changed[120 // 2:, : 160 // 2].any()


def test_one_camera_for_a_png_and_a_contact_sheet(gl, sweep, tmp_path):
    """The PNG at a moment and the sheet's tile at that moment are the same picture: one framing per show."""
    import imageio.v3 as iio

    run("preview", sweep, "--size", "64x48", "--camera", "side", "--at", "0.25", "--out", tmp_path / "one.png")
    run("preview", sweep, "--size", "64x48", "--camera", "side", "--sheet-times", "0.25", "--out", tmp_path / "s.png")
    one, sheet = iio.imread(tmp_path / "one.png"), iio.imread(tmp_path / "s.png")
    assert np.array_equal(sheet[4:52, 4:68], one)
    run("preview", sweep, "--size", "64x48", "--camera", "top", "--at", "0.25", "--out", tmp_path / "top.png")
    assert not np.array_equal(iio.imread(tmp_path / "top.png"), one)


def test_camera_options_are_checked(sweep, tmp_path):
    assert "--fov" in one_line_error("preview", sweep, "--fov", "200", "--out", tmp_path / "a.png")
    assert "--distance" in one_line_error("preview", sweep, "--distance", "-1", "--out", tmp_path / "a.png")
    assert "--camera" in one_line_error("preview", sweep, "--camera", "side", "--out", tmp_path / "a.npz")
    assert not (tmp_path / "a.png").exists() and not (tmp_path / "a.npz").exists()
