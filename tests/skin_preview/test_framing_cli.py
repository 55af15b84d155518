"""`preview --frame pose|show` and `--focus BONE`: a still frames its own pose, a focus frames one bone's skin."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from controller.cli.preview_frames import camera_points
from controller.show import load_show
from kinematics import load_rig
from skin_preview.camera import FILL_HEIGHT, FILL_WIDTH, View, focus_bones, focus_vertices, look_at_points
from skin_preview.render import puppet_forward
from skin_preview.shell import shell_for

from .cli import one_line_error, run
from .test_preview_cli import ARM3, WAVE
from .test_studio import bbox, foam

W, H = 160, 120


def foam_height(path) -> float:
    import imageio.v3 as iio

    top, bottom, _, _ = bbox(foam(iio.imread(path)))
    return (bottom - top + 1) / H


def test_a_still_frames_its_own_pose_and_show_framing_is_smaller(gl, tmp_path):
    run("preview", WAVE, "--size", f"{W}x{H}", "--at", "2.0", "--out", tmp_path / "pose.png")
    run("preview", WAVE, "--size", f"{W}x{H}", "--at", "2.0", "--frame", "show", "--out", tmp_path / "show.png")
    pose, show = foam_height(tmp_path / "pose.png"), foam_height(tmp_path / "show.png")
    assert 0.60 <= pose <= 0.80  # FILL_HEIGHT of the pose's projected box, a pixel or two of shading aside
    assert show < pose - 0.1  # the whole wave's reach is larger than one moment of it


def test_focus_takes_the_bone_and_its_descendants():
    rig = load_rig(ARM3)
    shell = shell_for(rig)
    names = list(rig.bone_names)
    assert [names[b] for b in focus_bones(rig, ["forearm"])] == ["forearm", "hand"]
    chosen = focus_vertices(rig, shell, ["hand"])
    on_hand = (shell.bone_weights * (shell.bone_indices == names.index("hand"))).sum(axis=1)
    assert len(chosen) > 50 and np.all(on_hand[chosen] >= 0.5)
    assert np.all(on_hand[np.setdiff1d(np.arange(shell.n_vertices), chosen)] < 0.5)


def test_focus_fills_the_frame_with_that_skin_and_the_floor_stays_under_the_show():
    """The camera aims at the focused vertices at the still's pose: their projected box fills FILL_HEIGHT of the
    height (or FILL_WIDTH of the width), projected here by hand through the pinhole of the camera's pose."""
    show = load_show(WAVE)
    rig = show.rig
    shell = shell_for(rig)
    args = SimpleNamespace(fps=20.0, frame=None, focus="hand")
    angles = show.sample(np.array([2.0]))
    floor, aim = camera_points(args, show, shell, ["dqs"], angles)
    assert floor.min(axis=0)[2] < aim.min(axis=0)[2]  # the floor sits under the whole arm, not under the hand
    cam = look_at_points(aim, puppet_forward(rig), W / H, View())
    x, y = cam.xyaxes[:3], cam.xyaxes[3:]
    z = np.cross(x, y)
    rel = aim - cam.pos
    depth = -(rel @ z)
    tan_v = math.tan(math.radians(cam.fovy_deg) / 2)
    u, v = (rel @ x) / (depth * tan_v * W / H), (rel @ y) / (depth * tan_v)
    fill = max((v.max() - v.min()) / (2 * FILL_HEIGHT), (u.max() - u.min()) / (2 * FILL_WIDTH))
    assert fill == pytest.approx(1.0, abs=1e-3)


def test_bad_focus_is_one_line_naming_the_rig_file_and_the_bones(tmp_path):
    line = one_line_error("preview", WAVE, "--at", "2", "--focus", "hnad", "--out", tmp_path / "x.png")
    assert line.startswith("--focus: 'hnad' is not a bone of rig 'arm3'") and "arm3.yaml" in line
    assert "allowed: base, upper_arm, forearm, hand" in line
    assert not (tmp_path / "x.png").exists()
    line = one_line_error("preview", WAVE, "--focus", "hand", "--out", tmp_path / "x.npz")
    assert line.startswith("--focus: a rendering option")


def test_graded_rings_crowd_toward_the_joints():
    """joint_grading 1: ring k of n at (1 - cos(pi k / n)) / 2 of each bone, hand-worked for n = 4: 0, 0.1464,
    0.5, 0.8536; the radii follow the same fractions (taper 0.25)."""
    from skin_preview.meshes import tube

    rig = load_rig(ARM3)
    v, _, _ = tube(rig, ring_segments=8, rings_per_bone=4, taper=0.25, radius=0.02, joint_grading=1.0)
    base = rig.bones[0].length
    rho = np.hypot(v[:, 0], v[:, 1])  # arm3 stands on the z axis at rest
    for s in (0.0, 0.14644660940672624, 0.5, 0.8535533905932737):
        ring = np.isclose(v[:, 2], s * base, atol=1e-9) & (rho > 1e-6)
        assert ring.sum() == 8
        np.testing.assert_allclose(rho[ring], 0.02 * (1 - 0.25 * s), rtol=1e-9)
    with pytest.raises(ValueError, match="joint_grading"):
        tube(rig, joint_grading=1.5)
