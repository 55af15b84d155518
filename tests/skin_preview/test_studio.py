"""The preview's camera and studio, judged on real pixels: framing, backdrop, shadow, presets, labels, report text."""

from __future__ import annotations

import math

import numpy as np
import pytest

from kinematics import load_rig
from skin_preview.camera import CAMERA_PRESETS, FILL_HEIGHT, View, framing_points, look_at_points
from skin_preview.shell import deform, shell_for

from .conftest import ARM3

W, H = 160, 120


@pytest.fixture(scope="module")
def arm3():
    rig = load_rig(ARM3)
    return rig, shell_for(rig)


def shot(arm3, deg, **options):
    """One frame of arm3 at ``deg``, framed on that pose alone."""
    from skin_preview.render import RenderOptions, ShellRenderer

    rig, shell = arm3
    angles = np.radians(deg)
    frame = framing_points(rig, shell, [angles])
    with ShellRenderer(rig, shell, RenderOptions(width=W, height=H, **options), frame) as r:
        return r.render(deform(shell, rig, angles, "dqs"), rig.forward(angles))


def foam(image):
    """Pixels of the foam shell's warm colour (the floor and the backdrop are neutral grey)."""
    rgb = image.astype(int)
    return (rgb[..., 0] - rgb[..., 2] > 35) & (rgb[..., 0] > 60)


def bbox(mask):
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    return rows[0], rows[-1], cols[0], cols[-1]


# --------------------------------------------------------------------------- camera geometry (no GL)


def test_the_camera_fills_70_percent_of_the_height_and_centres_the_points():
    rng = np.random.default_rng(3)
    points = rng.uniform([-0.1, -0.1, 0.0], [0.1, 0.1, 1.2], size=(500, 3))  # a tall figure
    for preset in CAMERA_PRESETS:
        pose = look_at_points(points, np.array([0.0, 1.0, 0.0]), 4 / 3, View(preset))
        x, y = pose.xyaxes[:3], pose.xyaxes[3:]
        z = np.cross(x, y)  # from the target toward the camera
        rel = points - pose.pos
        depth = -(rel @ z)
        tan_v = math.tan(math.radians(pose.fovy_deg) / 2)
        v = (rel @ y) / (depth * tan_v)
        u = (rel @ x) / (depth * tan_v * 4 / 3)
        span_v, span_u = v.max() - v.min(), u.max() - u.min()
        assert max(span_v / 2, span_u / 2 / 0.9 * FILL_HEIGHT) == pytest.approx(FILL_HEIGHT, abs=0.01), preset
        assert abs(v.max() + v.min()) < 0.01 and abs(u.max() + u.min()) < 0.01, preset


def test_presets_stand_where_they_say_round_the_puppets_front():
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.1, 0.1, 0.5]])
    front = np.array([0.0, 1.0, 0.0])
    where = {p: look_at_points(points, front, 1.0, View(p)) for p in CAMERA_PRESETS}
    toward = {p: (c.pos - c.target) / c.distance for p, c in where.items()}
    assert toward["front"] @ front > 0.99                                   # in front, nearly level
    assert abs(toward["side"] @ front) < 0.01 and abs(toward["side"][2]) < 0.1  # beside it
    assert toward["top"][2] > 0.99                                          # above
    az = math.degrees(math.atan2(-toward["three-quarter"][0], toward["three-quarter"][1]))
    el = math.degrees(math.asin(toward["three-quarter"][2]))
    assert 20 < abs(az) < 60 and 5 < el < 30                                # front-right, slightly above


def test_fov_and_distance_overrides():
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    fixed = look_at_points(points, np.array([0.0, 1.0, 0.0]), 1.0, View(distance_m=7.5))
    assert fixed.distance == pytest.approx(7.5)
    narrow = look_at_points(points, np.array([0.0, 1.0, 0.0]), 1.0, View(fovy_deg=15.0))
    wide = look_at_points(points, np.array([0.0, 1.0, 0.0]), 1.0, View(fovy_deg=60.0))
    assert narrow.fovy_deg == 15.0 and narrow.distance > 2.5 * wide.distance  # the same fill from farther back
    with pytest.raises(ValueError, match="fov"):
        View(fovy_deg=200.0)
    with pytest.raises(ValueError, match="camera"):
        View("isometric")


def test_framing_covers_the_whole_show_not_only_its_first_pose(arm3):
    rig, shell = arm3
    angles = np.radians(np.linspace([0, 0, 0], [0, 120, 0], 200))  # the elbow folds the arm over
    points = framing_points(rig, shell, angles)
    last = deform(shell, rig, angles[-1], "dqs")
    assert np.all(points.min(axis=0) <= last.min(axis=0) + 1e-9)
    assert np.all(points.max(axis=0) >= last.max(axis=0) - 1e-9)
    first = deform(shell, rig, angles[0], "dqs")
    assert np.all(points.max(axis=0) >= first.max(axis=0) - 1e-9)


# --------------------------------------------------------------------------- pixels


def test_the_puppet_is_about_70_percent_of_the_picture_height(gl, arm3):
    top, bottom, _, _ = bbox(foam(shot(arm3, [0, 0, 0], shadows=False)))  # arm3 stands straight up at rest
    assert 0.6 < (bottom - top + 1) / H < 0.8
    assert abs((top + bottom) / 2 - H / 2) < 0.1 * H  # centred


def test_no_black_band_the_backdrop_is_a_light_gradient(gl, arm3):
    image = shot(arm3, [0, 0, 0]).astype(float)
    top_rows = image[:8].mean(axis=(1, 2))
    assert top_rows.min() > 60  # not black: a grey studio backdrop
    assert image[:8].std(axis=(0, 1)).max() < 20  # even across the width (no puppet up there)


def test_the_key_light_casts_a_shadow_on_the_floor(gl, arm3):
    lit, unlit = shot(arm3, [40, 60, 0]), shot(arm3, [40, 60, 0], shadows=False)
    floor = ~foam(lit) & ~foam(unlit)
    darker = (unlit.astype(int) - lit.astype(int)).sum(axis=-1) > 45
    assert (darker & floor).mean() > 0.01  # a patch of floor the puppet shades
    assert (darker & floor)[: H // 3].mean() < 0.002  # on the floor below it, not on the backdrop


def test_presets_give_different_pictures(gl, arm3):
    views = {p: shot(arm3, [40, 60, 0], shadows=False, view=View(p)) for p in CAMERA_PRESETS}
    names = list(views)
    for i, a in enumerate(names):
        for b in names[i + 1:]:
            differ = np.mean(np.abs(views[a].astype(int) - views[b].astype(int)).sum(axis=-1) > 30)
            assert differ > 0.03, (a, b)
        assert foam(views[a]).mean() > 0.01, a  # each one shows the puppet


def test_shading_is_smooth_across_the_tube_not_faceted(gl, arm3, monkeypatch):
    """The shared-vertex shell shades smoothly; the same shell with every face's corners split (so each face
    has its own flat normal) shows steps. Measured as the 95th percentile brightness jump between neighbouring foam
    pixels across the upright arm, on a coarse tube (16 x 8: the rig file's finer one has facets too small to step)."""
    import skin_preview.shell as shells
    from skin_preview.render import RenderOptions, ShellRenderer
    from skin_preview.shell import ShellMesh

    monkeypatch.setattr(shells, "RIG_TUBE", dict(ring_segments=16, rings_per_bone=8))
    rig = arm3[0]
    shell = shell_for(rig)
    split = ShellMesh(vertices=shell.vertices[shell.faces].reshape(-1, 3),
                      faces=np.arange(3 * len(shell.faces)).reshape(-1, 3),
                      normals=shell.normals[shell.faces].reshape(-1, 3),
                      bone_indices=shell.bone_indices[shell.faces].reshape(-1, shell.bone_indices.shape[1]),
                      bone_weights=shell.bone_weights[shell.faces].reshape(-1, shell.bone_weights.shape[1]))
    frame = framing_points(rig, shell)

    def jump(mesh):
        with ShellRenderer(rig, mesh, RenderOptions(width=320, height=240, shadows=False), frame) as r:
            image = r.render(mesh.vertices, rig.rest()).astype(int)
        mask = foam(image)
        grey = image.sum(axis=-1)
        both = mask[:, 1:] & mask[:, :-1]
        return np.percentile(np.abs(np.diff(grey, axis=1))[both], 95)

    assert jump(shell) < 0.6 * jump(split)


# --------------------------------------------------------------------------- labels and text


def test_each_half_of_a_comparison_carries_its_label(gl, arm3):
    from skin_preview.images import side_by_side

    image = shot(arm3, [0, 0, 0], shadows=False)
    pair = side_by_side([image, image], ["DQS", "LBS"])
    box = (slice(0, H // 5), slice(0, W // 3))  # the top-left corner of each half
    for half in (pair[:, :W], pair[:, W:]):
        assert np.mean(np.abs(half[box].astype(int) - image[box].astype(int)).sum(axis=-1) > 60) > 0.05
    assert np.any(pair[:, :W][box] != pair[:, W:][box])  # two different words
    assert np.all(pair[:, W - 1:W + 1].astype(int).sum(axis=-1) < 100)  # a dark rule between the halves


def test_text_block_is_a_legible_table_in_its_corner():
    from skin_preview.images import text_block

    image = np.full((240, 320, 3), 200, dtype=np.uint8)
    out = text_block(image, [["", "volume"], ["DQS", "-1.4 %"], ["LBS", "-14.5 %"]], where="top-right", size_px=16)
    changed = np.abs(out.astype(int) - image.astype(int)).sum(axis=-1) > 30
    rows, cols = np.flatnonzero(changed.any(axis=1)), np.flatnonzero(changed.any(axis=0))
    assert cols.min() > 320 // 3 and cols.max() > 300 and rows.min() < 20 and rows.max() < 120
    white = (out.astype(int).min(axis=-1) > 240) & changed
    assert white.sum() > 100  # the white letters on the dark box


def test_edge_candidates_hold_the_extreme_point_from_any_distance():
    from skin_preview.camera import _edge_candidates

    rng = np.random.default_rng(8)
    px, py, pz = rng.normal(size=(3, 5000))
    edge = set(_edge_candidates(px, py, pz).tolist())
    assert len(edge) < 500
    for distance in (pz.max() + 0.3, 6.0, 20.0, 1e3):  # the camera stands beyond the nearest point
        depth = distance - pz
        for t in (-0.3, 0.0, 0.4):  # the look-at point, inside the box
            for across in (px, py):
                w = (across - t) / depth
                assert int(np.argmax(w)) in edge and int(np.argmin(w)) in edge
