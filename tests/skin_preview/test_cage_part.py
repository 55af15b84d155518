"""The rig's `cages:` (kinematics.cage_file) on its shell (skin_preview.cage_part): the head's lips."""

from __future__ import annotations

import argparse

import numpy as np
import pytest
import trimesh
import yaml

from controller.cli.preview import add_preview_parser
from kinematics import ConfigError, load_rig, rig_from_dict
from skin_preview.cage import mean_value_coordinates
from skin_preview.cage_part import (
    cage_mask,
    inside_cage,
    posed_cage,
    read_cage_obj,
    surface_distance,
)
from skin_preview.shell import ShellMesh, deform, shell_for
from skin_preview.skinning import skin
from skin_preview.strain import RestTriangles, principal_stretches

from ..kinematics.rigs import CONFIGS
from .test_cage import mean_vector_coordinates

HEAD = CONFIGS / "rigs" / "head.yaml"
EXPRESSIONS = CONFIGS / "shows" / "expressions.yaml"
JAW_OPEN = np.radians(30.0)


@pytest.fixture(scope="module")
def head():
    rig = load_rig(HEAD)
    return rig, shell_for(rig)


def jaw_open(rig) -> np.ndarray:
    angles = np.zeros(rig.n_joints)
    angles[rig.joint_index("jaw")] = JAW_OPEN
    return angles


def head_rig(tmp_path, cages):
    """head.yaml with its `cages:` block replaced, written beside copies of its cage meshes."""
    data = yaml.safe_load(HEAD.read_text())
    data["cages"] = cages
    for obj in CONFIGS.joinpath("rigs").glob("head_*_cage.obj"):
        (tmp_path / obj.name).write_text(obj.read_text())
    path = tmp_path / "head.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_cube_inside_distance_and_mask_hand_worked():
    box = trimesh.creation.box(extents=(2, 2, 2))
    v, f = np.asarray(box.vertices), np.asarray(box.faces)
    points = np.array([[0, 0, 0], [0.5, 0, 0], [0.9, 0.9, 0], [2, 0, 0], [2, 2, 0], [0, 0, -1.5]])
    np.testing.assert_array_equal(inside_cage(points, v, f), [True, True, True, False, False, False])
    np.testing.assert_array_equal(inside_cage(points, v, f[:, ::-1]), inside_cage(points, v, f))  # either winding
    np.testing.assert_allclose(surface_distance(points, v, f), [1, 0.5, 0.1, 1, np.sqrt(2), 0.5], atol=1e-12)
    mask = cage_mask(points, v, f, falloff_m=0.2)
    t = 0.1 / 0.2
    np.testing.assert_allclose(mask, [1, 1, t * t * (3 - 2 * t), 0, 0, 0], atol=1e-12)  # smoothstep of the depth


def test_cage_obj_is_read_in_file_order(tmp_path):
    path = tmp_path / "quad.obj"
    path.write_text("# a tetrahedron, one face a polygon\nv 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\n"
                    "f 1 3 2\nf 1/1 2/2 4/4\nf 2 3 4\nf -4 -1 -2\n")
    v, f = read_cage_obj(path)
    np.testing.assert_array_equal(v[1], [1, 0, 0])
    np.testing.assert_array_equal(f, [[0, 2, 1], [0, 1, 3], [1, 2, 3], [0, 3, 2]])


def test_cage_vertices_follow_their_bones(head):
    rig, shell = head
    lower = next(c for c in shell.cages if c.name == "lower_lip")
    rest, posed = rig.rest(), rig.forward(jaw_open(rig))
    moved = posed_cage(lower, rest, posed)
    jaw, top = rig.bone_index("jaw"), rig.bone_index("head")
    move_jaw, move_head = (posed[b] @ np.linalg.inv(rest[b]) for b in (jaw, top))
    by_jaw = lower.rest @ move_jaw[:3, :3].T + move_jaw[:3, 3]
    by_head = lower.rest @ move_head[:3, :3].T + move_head[:3, 3]
    corners, others = [6, 8, 9, 11], [0, 1, 2, 3, 4, 5, 7, 10]
    np.testing.assert_allclose(moved[others], by_jaw[others], atol=1e-12)
    np.testing.assert_allclose(moved[corners], 0.5 * (by_jaw[corners] + by_head[corners]), atol=1e-12)
    # the jaw turns about a left-right axis, so a corner (at the lower lip's depth and height) moves half as far
    step = np.linalg.norm(moved - lower.rest, axis=1)
    assert step[10] > 0.005  # the lower lip's middle, in front: about 1.5 cm at 30 degrees
    np.testing.assert_allclose(step[[9, 11]], 0.5 * step[10], rtol=1e-9)
    np.testing.assert_allclose(step[[6, 8]], 0.5 * step[7], rtol=1e-9)


def test_shell_inside_follows_the_cage_and_outside_the_skin(head):
    rig, shell = head
    rest, posed = rig.rest(), rig.forward(jaw_open(rig))
    skinned = skin(shell.vertices, shell.bone_indices, shell.bone_weights, rest, posed, "dqs")
    out = deform(shell, rig, jaw_open(rig), "dqs")
    carried = np.zeros(shell.n_vertices, bool)
    for part in shell.cages:
        full = part.carried[part.mask == 1.0]
        assert len(full) > 100
        phi = mean_value_coordinates(shell.vertices[full], part.rest, part.faces)
        np.testing.assert_allclose(out[full], phi @ posed_cage(part, rest, posed), atol=1e-12)
        # the blend: skinned + mask (caged - skinned), with the cage's coordinates at rest
        caged = part.phi @ posed_cage(part, rest, posed)
        np.testing.assert_allclose(out[part.carried], skinned[part.carried]
                                   + part.mask[:, None] * (caged - skinned[part.carried]), atol=1e-12)
        carried[part.carried] = True
    assert not np.any(carried[np.isclose(shell.vertices[:, 2], shell.vertices[:, 2].max())])
    np.testing.assert_array_equal(out[~carried], skinned[~carried])  # outside the masks: the skin, unchanged
    assert np.abs(out[carried] - skinned[carried]).max() > 1e-3  # and the cages do move what they carry


def test_the_lip_servo_curls_the_upper_lip_alone(head):
    """Turning the lip joint 20 deg: the upper cage's middle follows the lip bone rigidly and its corners a fifth
    of the way; the shell inside goes where the paper's mean-value coordinates of that cage say; the lower lip,
    the crown and everything outside the upper cage stay where they were."""
    rig, shell = head
    still, curl = np.zeros(rig.n_joints), np.zeros(rig.n_joints)
    curl[rig.joint_index("lip")] = np.radians(20.0)
    rest, posed = rig.rest(), rig.forward(curl)
    upper = next(c for c in shell.cages if c.name == "upper_lip")
    lip = rig.bone_index("upper_lip")
    move = posed[lip] @ np.linalg.inv(rest[lip])
    by_lip = upper.rest @ move[:3, :3].T + move[:3, 3]
    moved = posed_cage(upper, rest, posed)
    np.testing.assert_allclose(moved[[1, 4]], by_lip[[1, 4]], atol=1e-12)
    np.testing.assert_allclose(moved[[0, 2, 3, 5]], 0.8 * upper.rest[[0, 2, 3, 5]] + 0.2 * by_lip[[0, 2, 3, 5]],
                               atol=1e-12)  # the head and the jaw are still: only the lip's fifth moves them
    np.testing.assert_allclose(moved[6:], upper.rest[6:], atol=1e-12)  # under the nose: with the head
    assert moved[4, 2] - upper.rest[4, 2] > 0.004  # the lip's front edge rises (z up), about 5 mm

    before, after = deform(shell, rig, still), deform(shell, rig, curl)
    full = upper.carried[upper.mask == 1.0]
    sample = full[:: max(1, len(full) // 40)]
    expected = np.array([mean_vector_coordinates(x, upper.rest, upper.faces) @ moved for x in shell.vertices[sample]])
    np.testing.assert_allclose(after[sample], expected, atol=1e-9)
    assert np.abs(after[full] - before[full]).max() > 0.002
    in_upper = np.zeros(shell.n_vertices, bool)
    in_upper[upper.carried] = True
    np.testing.assert_array_equal(after[~in_upper], before[~in_upper])  # the lower lip, the crown, the rest
    lower = next(c for c in shell.cages if c.name == "lower_lip")
    assert not np.any(in_upper[lower.carried])
    crown = np.isclose(shell.vertices[:, 2], shell.vertices[:, 2].max())
    assert crown.any() and not np.any(in_upper[crown])


def test_the_cages_spare_the_lips_the_seam(head):
    """Opening the jaw 30 deg: in front (the lips and chin, outside the mouth's slot) no triangle stretches or is
    compressed past 1.3x with the cages; with the parts' weights alone the seam between jaw and head tears."""
    rig, shell = head
    plain = ShellMesh(shell.vertices, shell.faces, shell.normals, shell.bone_indices, shell.bone_weights)
    rest = RestTriangles.of(shell.vertices, shell.faces)
    centre = shell.vertices[shell.faces].mean(axis=1)
    front = (centre[:, 0] > 0.045) & (np.abs(centre[:, 1]) < 0.05) & (centre[:, 2] > 0.01) & (centre[:, 2] < 0.09)
    slot = (np.abs(centre[:, 2] - 0.06) < 0.0045) & (centre[:, 0] < 0.066)  # inside the mouth: it must open
    worst = {}
    for name, s in (("cages", shell), ("weights alone", plain)):
        st = principal_stretches(rest, deform(s, rig, jaw_open(rig), "dqs"))[front & ~slot]
        worst[name] = np.maximum(st[:, 0], 1 / st[:, 1]).max()
    assert worst["cages"] < 1.3 and worst["weights alone"] > 1.5, worst


def test_preview_of_expressions_renders_with_the_cages(gl, tmp_path, head):
    rig, shell = head
    parser = argparse.ArgumentParser(prog="puppetrig")
    add_preview_parser(parser.add_subparsers(dest="command", required=True))
    for out in (tmp_path / "head.png", tmp_path / "head.npz"):
        args = parser.parse_args(["preview", str(EXPRESSIONS), "--at", "1.5", "--size", "96x72", "--out", str(out)])
        assert args.func(args) == 0
    with np.load(tmp_path / "head.npz") as npz:
        from controller.show import load_show

        show = load_show(EXPRESSIONS)
        np.testing.assert_allclose(npz["vertices"][0], deform(shell, rig, show.sample([1.5])[0]), atol=1e-6)


CORNER = {"bones": {"head": 0.5, "jaw": 0.5}}


@pytest.mark.parametrize(("cages", "told"), [
    ({"lips": {"mesh": "head_lower_lip_cage.obj", "default": {"bone": "jwa"}}},
     "cages.lips.default: no bone named 'jwa'; did you mean 'jaw'?"),
    ({"lips": {"mesh": "head_lower_lip_cage.obj", "default": {"bone": "jaw", "bones": {"head": 1}}}},
     "give one of `bone: <name>` or `bones:"),
    ({"lips": {"mesh": "head_lower_lip_cage.obj", "default": {"bones": {"jaw": 0}}}}, "every weight must be > 0"),
    ({"lips": {"mesh": "head_lower_lip_cage.obj", "default": {"bone": "jaw"}, "vertices": {"3-1": CORNER}}},
     "'3-1' is not a cage vertex index"),
    ({"lips": {"mesh": "head_lower_lip_cage.obj", "default": {"bone": "jaw"},
               "vertices": {"0-3": CORNER, 2: {"bone": "head"}}}}, "cage vertex 2 is under both '0-3' and 2"),
    ({"lips": {"mesh": "head_lower_lip_cage.obj", "default": {"bone": "jaw"}, "part": {"bones": ["chin"]}}},
     "cages.lips.part.bones: no bone named 'chin'"),
    ({"lips": {"mesh": "head_lower_lip_cage.obj", "default": {"bone": "jaw"}, "falloff": 0.01}}, "falloff"),
])
def test_bad_cages_are_one_line_each(tmp_path, cages, told):
    with pytest.raises(ConfigError) as err:
        load_rig(head_rig(tmp_path, cages))
    assert len(err.value.problems) == 1 and told in err.value.problems[0], err.value.problems


@pytest.mark.parametrize(("mesh", "vertices", "told"), [
    ("head_lower_lip_cage.obj", {12: CORNER}, "cages.lips.vertices: cage vertex 12: head_lower_lip_cage.obj has 12"),
    ("missing.obj", {}, "cages.lips.mesh:"),
    ("open.obj", {}, "not closed"),
])
def test_bad_cage_meshes_are_one_line_when_the_shell_is_made(tmp_path, mesh, vertices, told):
    (tmp_path / "open.obj").write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 3 2\nf 1 2 4\nf 2 3 4\nf 1 2 3\n")
    rig = load_rig(head_rig(tmp_path, {"lips": {"mesh": mesh, "default": {"bone": "jaw"}, "vertices": vertices}}))
    with pytest.raises(ConfigError) as err:
        shell_for(rig, "nearest")
    assert len(err.value.problems) == 1 and told in err.value.problems[0], err.value.problems


def test_a_rig_without_cages_builds_none():
    data = yaml.safe_load(HEAD.read_text())
    data.pop("cages")
    assert rig_from_dict(data, HEAD).cages == ()


def test_check_lists_the_lip_servo(capsys):
    from controller.cli import main

    assert main(["check", str(HEAD)]) == 0
    rows = [line for line in capsys.readouterr().out.splitlines() if "upper_lip" in line]
    assert len(rows) == 1 and " lip " in rows[0] and "-10 .. 25" in rows[0] and " 8 " in rows[0], rows


@pytest.mark.slow
def test_expressions_with_the_sneer_pass_preflight(capsys):
    from controller.cli import main

    assert main(["check", str(EXPRESSIONS), "--sim"]) == 0
    out = capsys.readouterr().out
    assert "lip: 0 s: 0" in out and "22" in out.split("lip: 0 s: 0", 1)[1].splitlines()[0]
    assert "PASSED" in out
