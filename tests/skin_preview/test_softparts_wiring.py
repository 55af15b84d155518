"""`shell: {weights: heat, max_stretch: R}` in a rig file, end to end: the loader, shell_for, check and preview."""

from __future__ import annotations


import numpy as np
import pytest
import yaml

from kinematics import ConfigError, load_rig
from skin_preview.heat import heat_weights
from skin_preview.shell import shell_for
from skin_preview.weights import blend_weights

from ..kinematics.rigs import CONFIGS
from .cli import run

ARM3 = CONFIGS / "rigs" / "arm3.yaml"


def arm3_with(tmp_path, **shell) -> tuple:
    """arm3 with its shell block updated by ``shell``, and a show that twists its wrist to 150 degrees and back."""
    data = yaml.safe_load(ARM3.read_text())
    data["shell"].update(shell)
    rig_path = tmp_path / "arm3.yaml"
    rig_path.write_text(yaml.safe_dump(data))
    show = {"name": "twist", "rig": str(rig_path), "tracks": {
        "wrist": {"interp": "linear", "keys": [[0, 0], [0.5, 150], [1.0, 0]]}}}
    show_path = tmp_path / "twist.yaml"
    show_path.write_text(yaml.safe_dump(show))
    return rig_path, show_path


def test_heat_in_the_rig_file_is_bone_heat(tmp_path, capsys):
    rig_path, show_path = arm3_with(tmp_path, weights="heat")
    rig = load_rig(rig_path)
    assert rig.shell.weights == "heat"
    shell = shell_for(rig)
    idx, w = heat_weights(shell.vertices, shell.faces, rig)
    assert np.array_equal(shell.bone_indices, idx) and np.allclose(shell.bone_weights, w)
    _, blend_w = blend_weights(shell.vertices, rig)
    assert not np.allclose(shell.bone_weights, blend_w)  # heat is not the default blend under another name
    assert run("check", rig_path) == 0
    assert run("preview", show_path, "--at", "0.5", "--out", tmp_path / "heat.npz") == 0
    with np.load(tmp_path / "heat.npz") as npz:
        assert npz["vertices"].shape == (1, shell.n_vertices, 3)
    assert "wrote" in capsys.readouterr().out


def test_preview_weights_heat_renders(gl, tmp_path):
    _, show_path = arm3_with(tmp_path)
    out = tmp_path / "heat.png"
    assert run("preview", show_path, "--weights", "heat", "--size", "64x48", "--out", out) == 0
    assert out.stat().st_size > 0


def test_max_stretch_in_the_rig_is_the_strain_limit(tmp_path, capsys):
    rig_path, show_path = arm3_with(tmp_path, max_stretch=10.0)
    assert load_rig(rig_path).shell.max_stretch == 10.0
    assert run("check", show_path, "--strain", "--skinning", "lbs") == 0
    assert "limit 10x stretch" in capsys.readouterr().out
    assert run("check", show_path, "--strain", "--skinning", "lbs", "--max-stretch", "1.3") == 1  # the flag wins
    _, default_show = arm3_with(tmp_path / "default" if (tmp_path / "default").mkdir() is None else tmp_path)
    assert load_rig(default_show.parent / "arm3.yaml").shell.max_stretch == 1.3
    assert run("check", default_show, "--strain", "--skinning", "lbs") == 1


@pytest.mark.parametrize("value", [1.0, 0.5, 11.0])
def test_bad_max_stretch_is_one_line(tmp_path, value):
    rig_path, _ = arm3_with(tmp_path, max_stretch=value)
    with pytest.raises(ConfigError) as err:
        load_rig(rig_path)
    assert len(err.value.problems) == 1 and "shell.max_stretch" in err.value.problems[0]
