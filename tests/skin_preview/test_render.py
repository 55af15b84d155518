"""Tests for skin_preview.render (MuJoCo offscreen frames), skin_preview.images (panels, writers),
skin_preview.shell and skin_preview.report (volume, collapse and bulge)."""

from __future__ import annotations

import math
import os

import numpy as np
import pytest

from kinematics import ConfigError, load_rig
from skin_preview import tube
from skin_preview.report import artifact_report, artifact_rows, closed, enclosed_volume
from skin_preview.shell import ShellMesh, deform, shell_for

from ..kinematics.rigs import CONFIGS

SMALL = dict(width=160, height=120)


@pytest.fixture(scope="module")
def arm3():
    rig = load_rig(CONFIGS / "rigs" / "arm3.yaml")
    return rig, shell_for(rig)


@pytest.fixture(scope="module")
def renderer(arm3):
    """One small renderer for the module; skips (with the reason) where offscreen GL is missing."""
    from skin_preview.render import RenderOptions, ShellRenderer

    rig, shell = arm3
    try:
        r = ShellRenderer(rig, shell, RenderOptions(**SMALL))
    except RuntimeError as exc:
        pytest.skip(f"no offscreen OpenGL (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): {exc}")
    yield r
    r.close()


def frame(renderer, rig, shell, deg, method="dqs"):
    angles = np.radians(deg)
    return renderer.render(deform(shell, rig, angles, method), rig.forward(angles))


def warm_fraction(image):
    """Pixels of the foam shell's warm colour; the floor and the backdrop are neutral grey."""
    rgb = image.astype(int)
    return float(np.mean((rgb[..., 0] > 80) & (rgb[..., 0] - rgb[..., 2] > 40)))


def changed_fraction(a, b, level=30):
    return float(np.mean(np.abs(a.astype(int) - b.astype(int)).sum(axis=-1) > level))


# --------------------------------------------------------------------------- frames


def test_frame_is_not_blank_and_shows_the_shell(renderer, arm3):
    image = frame(renderer, *arm3, [0, 0, 0])
    assert image.shape == (120, 160, 3) and image.dtype == np.uint8
    assert image.std() > 10.0  # a blank frame is one flat colour; the grey studio has little contrast of its own
    assert warm_fraction(image) > 0.01


def test_frame_follows_the_pose_every_time(renderer, arm3):
    rest = frame(renderer, *arm3, [0, 0, 0])
    bent = frame(renderer, *arm3, [40, 110, 0])
    again = frame(renderer, *arm3, [0, 0, 0])
    assert changed_fraction(rest, bent) > 0.03
    assert changed_fraction(rest, again) == 0.0  # the vertices are re-uploaded, never stale


def test_skeleton_shows_through_a_translucent_shell(arm3):
    from skin_preview.render import RenderOptions, render_frames

    rig, shell = arm3
    try:
        (image,) = render_frames(rig, shell, np.radians([[30, 60, 0]]), options=RenderOptions(skeleton=True, **SMALL))
    except RuntimeError as exc:
        pytest.skip(f"no offscreen OpenGL: {exc}")
    rgb = image.astype(int)
    assert np.mean(rgb[..., 2] > rgb[..., 0] + 20) > 0.002  # the blue bones (BONE_RGB) inside


def test_compare_gives_labelled_halves_of_double_width(renderer, arm3):
    from skin_preview.render import RenderOptions, render_frames

    rig, shell = arm3
    (image,) = render_frames(rig, shell, np.radians([[0, 0, 150]]), ("dqs", "lbs"), RenderOptions(**SMALL))
    assert image.shape == (120, 320, 3)
    left, right = image[20:, :160], image[20:, 160:]  # below the labels
    assert changed_fraction(left, right) > 0.002  # the wrist's candy wrapper


def test_contact_sheet_grid_and_labels():
    from skin_preview.images import contact_sheet

    frames = [np.full((30, 40, 3), 60 * k, dtype=np.uint8) for k in range(5)]
    sheet = contact_sheet(frames, [0.0, 0.5, 1.0, 1.5, 2.0], pad_px=2)
    assert sheet.shape == (2 * 30 + 3 * 2, 3 * 40 + 4 * 2, 3)  # ceil(sqrt(5)) = 3 columns, 2 rows
    cell = sheet[2:32, 2:42]
    assert np.any(cell != 0)  # the white time label on the black first frame


def test_vertex_normals_point_out_of_the_tube(arm3):
    from skin_preview.render import vertex_normals

    rig, _ = arm3
    v, f, n = tube(rig)
    assert np.mean(np.einsum("vi,vi->v", vertex_normals(v, f), n)) > 0.98


def test_png_is_written_atomically(tmp_path):
    import imageio.v3 as iio

    from skin_preview.images import write_png

    image = np.random.default_rng(0).integers(0, 255, (20, 30, 3), dtype=np.uint8)
    write_png(tmp_path / "a.png", image)
    assert np.array_equal(iio.imread(tmp_path / "a.png"), image)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.png"]  # no temporary left behind
    with pytest.raises(ConfigError, match="does not exist"):
        write_png(tmp_path / "missing" / "a.png", image)


# --------------------------------------------------------------------------- shell


def test_shell_for_defaults_to_a_blended_tube(arm3):
    from skin_preview.shell import RIG_TUBE

    rig, shell = arm3
    v, f, _ = tube(rig, **RIG_TUBE)  # the rig file's tube: its rings and segments (radii aside)
    assert shell.vertices.shape == v.shape and np.array_equal(shell.faces, f)
    assert shell.bone_indices.shape == shell.bone_weights.shape == (len(v), 4)
    assert np.allclose(shell.bone_weights.sum(axis=1), 1.0)
    assert not shell.vertices.flags.writeable
    assert isinstance(shell_for(rig, "nearest"), ShellMesh)


def test_from_file_without_a_file_is_one_line(arm3, tmp_path):
    import yaml

    data = yaml.safe_load((CONFIGS / "rigs" / "arm3.yaml").read_text())
    data["shell"]["weights"] = "from-file"
    (tmp_path / "arm3.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError) as err:
        shell_for(load_rig(tmp_path / "arm3.yaml"))
    assert len(err.value.problems) == 1 and "arm3.weights.npz" in str(err.value) and "puppetrig weights" in str(err.value)


# --------------------------------------------------------------------------- report


def twist_and_bend(rig, wrist_deg=150.0, elbow_deg=0.0, frames=6):
    times = np.linspace(0.0, 1.0, frames)
    angles = np.zeros((frames, rig.n_joints))
    angles[:, rig.joint_index("wrist")] = math.radians(wrist_deg) * times
    angles[:, rig.joint_index("elbow")] = math.radians(elbow_deg) * times
    return times, angles


def test_volume_of_the_closed_tube_is_its_capsules(arm3):
    rig, shell = arm3
    assert closed(shell.faces) and not closed(shell.faces[1:])
    # arm3 is one straight chain at rest, a ring at every eighth of each bone; ring radius r_b (1 - taper s)
    # (arm3.yaml: radius_m per bone, taper 0.25): frusta between rings, hemispheres at both ends.
    lengths, radii, n = (0.05, 0.20, 0.18, 0.08), (0.04, 0.035, 0.03, 0.026), 8
    z = np.concatenate([z0 + np.arange(n) / n * L for z0, L in zip(np.cumsum((0,) + lengths[:-1]), lengths)] + [[0.51]])
    rho = np.concatenate([r * (1 - 0.25 * np.arange(n) / n) for r in radii] + [[0.026 * 0.75]])
    h, r1, r2 = np.diff(z), rho[:-1], rho[1:]
    volume = np.sum(math.pi * h / 3 * (r1**2 + r1 * r2 + r2**2)) + 2 / 3 * math.pi * (rho[0] ** 3 + rho[-1] ** 3)
    assert float(enclosed_volume(shell.vertices, shell.faces)) == pytest.approx(volume, rel=0.05)


def test_report_candy_wrapper_lbs_collapses_and_dqs_does_not(arm3):
    rig, shell = arm3
    times, angles = twist_and_bend(rig, wrist_deg=150.0)
    rows, table = artifact_report(rig, shell, times, angles, "dqs")
    wrist = {row.method: row for row in rows if row.joint == "wrist"}
    assert set(wrist) == {"dqs", "lbs"}
    assert wrist["lbs"].collapse < 0.4 < 0.9 < wrist["dqs"].collapse  # cos(75 deg) = 0.26 at the joint ring
    assert wrist["lbs"].collapse_t == 1.0
    assert wrist["lbs"].volume_change < -0.05 and abs(wrist["dqs"].volume_change) < 0.03
    assert [row.joint for row in rows] == ["wrist", "wrist", "(all joints)", "(all joints)"]  # elbow is still
    assert table.row_count == 4


def test_report_dqs_bulges_the_outside_of_a_sharp_bend(arm3):
    rig, shell = arm3
    times, angles = twist_and_bend(rig, wrist_deg=0.0, elbow_deg=150.0)
    rows = artifact_rows(rig, shell, times, angles, "dqs")
    elbow = {row.method: row for row in rows if row.joint == "elbow"}
    assert 1.25 < elbow["dqs"].bulge < 1.45  # ~1.37 r one ring from the joint
    assert elbow["lbs"].bulge < elbow["dqs"].bulge
    assert elbow["lbs"].collapse < elbow["dqs"].collapse
