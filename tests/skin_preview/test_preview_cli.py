"""Tests for controller.cli.preview: `puppetrig preview SHOW --out FILE` and `puppetrig weights RIG`."""

from __future__ import annotations


import numpy as np
import pytest
import yaml

from controller.cli.preview import frame_times
from kinematics import load_rig
from skin_preview import load_weights
from skin_preview.shell import shell_for

from ..kinematics.rigs import CONFIGS
from .cli import one_line_error, run

WAVE = CONFIGS / "shows" / "wave.yaml"
ARM3 = CONFIGS / "rigs" / "arm3.yaml"


def test_png_frame_and_compare_double_width(gl, tmp_path, capsys):
    import imageio.v3 as iio

    run("preview", WAVE, "--size", "160x120", "--at", "2.0", "--out", tmp_path / "one.png")
    assert iio.imread(tmp_path / "one.png").shape == (120, 160, 3)
    run("preview", WAVE, "--size", "160x120", "--compare", "lbs", "--skeleton", "--out", tmp_path / "two.png")
    assert iio.imread(tmp_path / "two.png").shape == (120, 320, 3)
    assert "wrote" in capsys.readouterr().out


def test_contact_sheet(gl, tmp_path):
    import imageio.v3 as iio

    run("preview", WAVE, "--size", "64x48", "--sheet", "4", "--out", tmp_path / "sheet.png")
    assert iio.imread(tmp_path / "sheet.png").shape == (2 * 48 + 3 * 4, 2 * 64 + 3 * 4, 3)


def test_gif_has_one_frame_per_tick(gl, sweep, tmp_path):
    import imageio.v3 as iio

    run("preview", sweep, "--size", "80x60", "--fps", "8", "--out", tmp_path / "sweep.gif")
    frames = iio.imread(tmp_path / "sweep.gif", index=None)
    assert frames.shape == (len(frame_times(0.5, 8)), 60, 80, 3) == (5, 60, 80, 3)


def test_mp4(gl, sweep, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v3 as iio

    run("preview", sweep, "--size", "81x61", "--fps", "6", "--out", tmp_path / "sweep.mp4")
    frames = iio.imread(tmp_path / "sweep.mp4", index=None)
    assert frames.shape == (4, 62, 82, 3)  # padded to even sides for yuv420p


def test_npz_shapes_without_rendering(sweep, tmp_path, capsys):
    run("preview", sweep, "--fps", "10", "--compare", "lbs", "--report", "--out", tmp_path / "v.npz")
    shell = shell_for(load_rig(ARM3))
    with np.load(tmp_path / "v.npz") as data:
        assert data["vertices"].shape == data["compare_vertices"].shape == (6, shell.n_vertices, 3)
        assert data["vertices"].dtype == np.float32
        assert np.allclose(data["times"], np.arange(6) / 10)
        assert np.array_equal(data["faces"], shell.faces)
        assert data["angles"].shape == (6, 3) and str(data["method"]) == "dqs"
    out = capsys.readouterr().out
    assert "wrist" in out and "lbs" in out  # the --report table
    run("preview", sweep, "--at", "0.25", "--out", tmp_path / "at.npz")
    with np.load(tmp_path / "at.npz") as data:
        assert data["vertices"].shape == (1, shell.n_vertices, 3) and data["times"].tolist() == [0.25]


def test_errors_are_one_line(sweep, tmp_path):
    assert "unknown suffix '.jpg'" in one_line_error("preview", sweep, "--out", tmp_path / "x.jpg")
    assert "does not exist" in one_line_error("preview", sweep, "--out", tmp_path / "no" / "x.png")
    assert "outside the show" in one_line_error("preview", sweep, "--at", "3", "--out", tmp_path / "x.png")
    assert "--at" in one_line_error("preview", sweep, "--at", "0.1", "--out", tmp_path / "x.gif")
    assert "WxH" in one_line_error("preview", sweep, "--size", "big", "--out", tmp_path / "x.png")
    assert "--compare" in one_line_error("preview", sweep, "--compare", "dqs", "--out", tmp_path / "x.png")
    assert list(tmp_path.iterdir()) == [sweep]


def test_weights_writes_a_loadable_file_that_from_file_reads(tmp_path, capsys):
    data = yaml.safe_load(ARM3.read_text())
    data["shell"]["weights"] = "from-file"
    rig_path = tmp_path / "arm3.yaml"
    rig_path.write_text(yaml.safe_dump(data))
    assert run("weights", rig_path) == 0  # default: where from-file reads, beside the rig
    out = capsys.readouterr().out
    rig = load_rig(rig_path)
    idx, w, names = load_weights(tmp_path / "arm3.weights.npz", rig=rig)
    blended = shell_for(rig, "blend")
    assert names == rig.bone_names and idx.shape == (blended.n_vertices, 4)
    assert np.array_equal(idx, blended.bone_indices) and np.allclose(w, blended.bone_weights)
    assert f"{blended.n_vertices} vertices" in out and "upper_arm" in out
    assert np.array_equal(shell_for(rig).bone_indices, blended.bone_indices)  # from-file
    run("weights", ARM3, "--method", "nearest", "--out", tmp_path / "n.npz")
    assert np.all(load_weights(tmp_path / "n.npz")[1][:, 0] == 1.0)
    assert "unknown suffix" in one_line_error("weights", ARM3, "--out", tmp_path / "w.txt")


def test_the_option_lists_the_parser_restates_are_skin_previews_own():
    """`preview`'s parser spells out the weight methods and camera presets so that building it imports no
    renderer or numba; they must be the ones skin_preview takes."""
    from controller.cli import preview, weights
    from skin_preview.camera import CAMERA_PRESETS
    from skin_preview.shell import WEIGHT_METHODS

    assert set(preview.WEIGHT_METHODS) == set(WEIGHT_METHODS)
    assert set(preview.CAMERAS) == set(CAMERA_PRESETS)
    assert set(weights.METHODS) == set(WEIGHT_METHODS) - {"from-file"}
