"""Principal stretches of the skin (skin_preview.strain) against hand-worked deformations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from skin_preview.shell import ShellMesh
from skin_preview.skinning import skin
from skin_preview.strain import (
    RestTriangles,
    principal_stretches,
    strain_by_bone,
    strain_colors,
    vertex_strain,
)
from skin_preview.weights import blend_weights

from .test_heat import cylinder, line_rig


def sheet(n=6):
    """A flat n x n grid of unit squares in the z = 0.3 plane, each cut into two triangles."""
    x, y = np.meshgrid(np.arange(n + 1.0), np.arange(n + 1.0), indexing="ij")
    v = np.column_stack([x.ravel(), y.ravel(), np.full(x.size, 0.3)])
    i = np.arange(n)[:, None] * (n + 1) + np.arange(n)[None, :]
    a, b, c, d = i.ravel(), i.ravel() + n + 1, i.ravel() + n + 2, i.ravel() + 1
    return v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * K + (1 - math.cos(angle)) * K @ K


def test_a_uniform_stretch_along_one_axis_is_one_and_a_half_by_one():
    v, f = sheet()
    rest = RestTriangles.of(v, f)
    s = principal_stretches(rest, v * [1.5, 1.0, 1.0])
    np.testing.assert_allclose(s, np.broadcast_to([1.5, 1.0], s.shape), atol=1e-12)
    np.testing.assert_allclose(vertex_strain(rest, s), np.broadcast_to([1.5, 1.0], (len(v), 2)), atol=1e-12)


def test_a_rotation_and_a_shift_are_no_strain():
    v, f = sheet()
    moved = v @ rotation([1, 2, -0.5], 1.1).T + [3, -1, 2]
    np.testing.assert_allclose(principal_stretches(RestTriangles.of(v, f), moved), 1.0, atol=1e-12)


def test_shear_and_any_in_plane_map_against_numpy_svd():
    """The in-plane map A (2 x 2) on the sheet, then rotated out of plane: the singular values of A."""
    v, f = sheet()
    rng = np.random.default_rng(4)
    for A in (np.array([[1.0, 0.7], [0.0, 1.0]]), rng.normal(size=(2, 2)) + 2 * np.eye(2)):
        moved = v.copy()
        moved[:, :2] = v[:, :2] @ A.T
        moved = moved @ rotation([0.3, 1, 0.2], 0.8).T
        s = principal_stretches(RestTriangles.of(v, f), moved)
        np.testing.assert_allclose(s, np.broadcast_to(np.linalg.svd(A, compute_uv=False), s.shape), atol=1e-12)


def test_several_frames_at_once_and_a_degenerate_triangle():
    v, f = sheet(2)
    f = np.concatenate([f, [[0, 1, 2]]])  # three points on one line: no area
    rest = RestTriangles.of(v, f)
    frames = np.stack([v, v * [1, 2, 1]])
    s = principal_stretches(rest, frames)
    assert s.shape == (2, len(f), 2)
    np.testing.assert_allclose(s[1, :-1], np.broadcast_to([2.0, 1.0], (len(f) - 1, 2)), atol=1e-12)
    np.testing.assert_allclose(s[:, -1], 1.0)


def test_colours_blue_white_red():
    c = strain_colors(np.array([[1.0, 1.0], [1.3, 1.0], [2.0, 0.9], [1.0, 1 / 1.3], [1.05, 0.5]]), limit=1.3)
    np.testing.assert_allclose(c[0], [1, 1, 1])
    np.testing.assert_allclose(c[1], [1, 0, 0])
    np.testing.assert_allclose(c[2], [1, 0, 0])
    np.testing.assert_allclose(c[3], [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(c[4], [0, 0, 1])  # 0.5 departs further from 1 than 1.05
    with pytest.raises(ValueError, match="limit"):
        strain_colors(np.ones((1, 2)), limit=1.0)


@pytest.fixture(scope="module")
def twisted_tube():
    rig = line_rig(axis="tangent")
    v, f = cylinder(-0.03, 0.43, segments=32)
    idx, w = blend_weights(v, rig, k=2)
    rest = RestTriangles.of(v, f)
    pose = rig.forward(np.array([math.radians(150)]))
    return {m: principal_stretches(rest, skin(v, idx, w, rig.rest(), pose, m)) for m in ("lbs", "dqs")}


def test_lbs_candy_wrapper_compresses_where_dqs_keeps_the_skin(twisted_tube):
    """A 150 degree twist: LBS shrinks the joint ring (half of each bone's weight) to cos 75 deg of its
    radius while the rings stay apart, so the area there is cos 75 deg ~ 0.26 of rest. DQS turns each ring
    rigidly: areas kept (s1 s2 = 1 within 3 %), only the shear of the twist, a far milder compression."""
    lbs, dqs = twisted_tube["lbs"], twisted_tube["dqs"]
    np.testing.assert_allclose((lbs[:, 0] * lbs[:, 1]).min(), math.cos(math.radians(75)), atol=5e-3)
    np.testing.assert_allclose(dqs[:, 0] * dqs[:, 1], 1.0, atol=0.03)
    assert lbs[:, 1].min() < 0.3
    assert dqs[:, 1].min() > 2 * lbs[:, 1].min()


def test_strain_by_bone_reports_the_worst_frame_and_its_time():
    rig = line_rig(axis="tangent")
    v, f = cylinder(-0.03, 0.43, segments=16)
    idx, w = blend_weights(v, rig, k=2)
    shell = ShellMesh(v, f, np.zeros_like(v), idx, w)
    times = np.linspace(0, 2, 9)
    angles = np.radians(150 * np.sin(np.pi * times / 2))[:, None]  # the peak twist at t = 1 s
    rows = {r.bone: r for r in strain_by_bone(rig, shell, times, angles, method="lbs")}
    assert set(rows) == {"b0", "b1"}
    for r in rows.values():
        assert r.min_stretch < 0.5 and r.min_stretch_t == pytest.approx(1.0)
        assert r.max_stretch >= 1.0
    assert rows["b0"].vertices + rows["b1"].vertices == len(v)
    with pytest.raises(ValueError, match="angles"):
        strain_by_bone(rig, shell, times, angles[:-1])


def test_a_vertex_averages_its_triangles_by_rest_area():
    """Triangles of area 0.5 (stretched 1.5x along x) and 2 (unchanged) share vertex 0: (0.5 * 1.5 + 2) / 2.5."""
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [-2, 0, 0], [0, -2, 0], [5, 5, 5]], dtype=float)
    f = np.array([[0, 1, 2], [0, 3, 4]])
    rest = RestTriangles.of(v, f)
    moved = v.copy()
    moved[[1, 2]] *= [1.5, 1, 1]
    per_vertex = vertex_strain(rest, principal_stretches(rest, moved))
    np.testing.assert_allclose(per_vertex[:, 0], [1.1, 1.5, 1.5, 1, 1, 1], atol=1e-12)
    np.testing.assert_allclose(per_vertex[:, 1], 1, atol=1e-12)
