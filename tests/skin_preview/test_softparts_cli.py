"""`puppetrig weights RIG --method heat` and `puppetrig check SHOW --strain`."""

from __future__ import annotations


import numpy as np
import pytest
import yaml

from controller.cli.strain import show_times
from kinematics import load_rig
from skin_preview.heat import heat_weights
from skin_preview.shell import shell_for

from ..kinematics.rigs import CONFIGS
from .cli import one_line_error, run

ARM3 = CONFIGS / "rigs" / "arm3.yaml"


def test_heat_weights_file_is_what_from_file_reads(tmp_path, capsys):
    data = yaml.safe_load(ARM3.read_text())
    data["shell"]["weights"] = "from-file"
    rig_path = tmp_path / "arm3.yaml"
    rig_path.write_text(yaml.safe_dump(data))
    assert run("weights", rig_path, "--method", "heat") == 0
    assert "heat weights" in capsys.readouterr().out
    rig = load_rig(rig_path)
    mesh = shell_for(rig, "nearest")
    idx, w = heat_weights(mesh.vertices, mesh.faces, rig)
    shell = shell_for(rig)  # from-file
    assert np.array_equal(shell.bone_indices, idx) and np.allclose(shell.bone_weights, w)
    assert "unknown suffix" in one_line_error("weights", ARM3, "--method", "heat", "--out", tmp_path / "w.txt")


@pytest.fixture
def twist(tmp_path):
    """arm3's wrist twists to 150 degrees and back: LBS wrings the skin at the wrist."""
    show = {"name": "twist", "rig": str(ARM3), "tracks": {
        "wrist": {"interp": "linear", "keys": [[0, 0], [0.5, 150], [1.0, 0]]}}}
    path = tmp_path / "twist.yaml"
    path.write_text(yaml.safe_dump(show))
    return path


def test_strain_passes_a_loose_limit_and_fails_a_tight_one(twist, capsys):
    assert run("check", twist, "--strain", "--max-stretch", "10") == 0
    out = capsys.readouterr().out
    assert "strain: passed" in out and "forearm" in out
    assert run("check", twist, "--strain", "--skinning", "lbs", "--max-stretch", "1.3") == 1
    out = capsys.readouterr().out
    assert "strain: FAILED" in out and "over: compression" in out
    assert "0.50" in out  # the worst compression is at the peak twist, 0.5 s


def test_strain_option_errors_are_one_line(twist):
    assert "--strain" in one_line_error("check", twist, "--max-stretch", "1.2")
    assert "> 1" in one_line_error("check", twist, "--strain", "--max-stretch", "0.8")
    assert "is a rig, not a show" in one_line_error("check", ARM3, "--strain")


def test_show_times_cover_the_show():
    t = show_times(1.0)
    assert t[0] == 0 and t[-1] == 1.0 and np.allclose(np.diff(t[:-1]), 1 / 30)
    assert np.array_equal(show_times(0.0), [0.0])
