"""Bone heat weights (skin_preview.heat) and the segment visibility test (skin_preview.visibility)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from kinematics import rig_from_dict
from skin_preview.heat import heat_sources, heat_weights, lumped_areas
from skin_preview.visibility import TriangleGrid, segments_blocked

from ..kinematics.rigs import servo


def line_rig(lengths=(0.2, 0.2), axis="binormal"):
    """Bones end to end along world z from the origin."""
    bones = [{"name": "b0", "length": lengths[0], "origin": [0, 0, 0], "tangent": [0, 0, 1], "normal": [1, 0, 0]}]
    for i, length in enumerate(lengths[1:], start=1):
        bones.append({"name": f"b{i}", "parent": f"b{i - 1}", "length": length,
                      "joint": {"name": f"j{i}", "axis": axis, "range_deg": [-170, 170],
                                "max_speed_dps": 90, "max_accel_dps2": 500, "servo": servo(i)}})
    return rig_from_dict({"name": "line", "bones": bones})


def cylinder(z0, z1, radius=0.03, segments=24, rings=None, x=0.0):
    """A closed cylinder along z (rings of `segments` vertices, a fan at each end), outward winding."""
    rings = rings or max(2, round((z1 - z0) / 0.005) + 1)
    a = 2 * np.pi * np.arange(segments) / segments
    z = np.linspace(z0, z1, rings)
    ring = np.stack([x + radius * np.cos(a), radius * np.sin(a)], axis=1)
    v = np.concatenate([np.column_stack([np.tile(ring, (rings, 1)), np.repeat(z, segments)]),
                        [[x, 0, z0], [x, 0, z1]]])
    faces = []
    for r in range(rings - 1):
        for s in range(segments):
            a0, a1 = r * segments + s, r * segments + (s + 1) % segments
            faces += [[a0, a1, a1 + segments], [a0, a1 + segments, a0 + segments]]
    bottom, top = len(v) - 2, len(v) - 1
    last = (rings - 1) * segments
    for s in range(segments):
        faces += [[bottom, (s + 1) % segments, s], [top, last + s, last + (s + 1) % segments]]
    return v, np.array(faces, dtype=np.int64)


# --------------------------------------------------------------------------- visibility


def test_segments_blocked_matches_brute_force_plane_solve():
    """Random triangles and segments against a per-pair 3x3 solve of o + t d = v0 + u e1 + v e2."""
    rng = np.random.default_rng(3)
    tri = rng.uniform(-1, 1, (40, 1, 3)) + rng.normal(0, 0.3, (40, 3, 3))
    vertices, faces = tri.reshape(-1, 3), np.arange(120).reshape(40, 3)
    starts, ends = rng.uniform(-1.5, 1.5, (300, 3)), rng.uniform(-1.5, 1.5, (300, 3))
    got = segments_blocked(starts, ends, TriangleGrid(vertices, faces))
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    want = np.zeros(300, dtype=bool)
    for s in range(300):
        A = np.stack([np.broadcast_to(ends[s] - starts[s], e1.shape), -e1, -e2], axis=-1)  # (40, 3, 3)
        t, u, v = np.linalg.solve(A, (tri[:, 0] - starts[s])[..., None])[..., 0].T
        want[s] = np.any((t > 1e-6) & (t < 1 - 1e-9) & (u >= 0) & (v >= 0) & (u + v <= 1))
    assert want.sum() > 20
    np.testing.assert_array_equal(got, want)


def test_a_neighbouring_limb_hides_its_bone():
    """Two parallel bones X, Y in boxes A, B: A's face near B is nearer Y, but B's wall hides Y."""
    base = {"name": "base", "length": 0.02, "origin": [0, 0, 0], "tangent": [0, 0, 1], "normal": [1, 0, 0]}
    limb = {"length": 0.2, "parent": "base", "joint": {"axis": "binormal", "range_deg": [-90, 90],
                                                       "max_speed_dps": 90, "max_accel_dps2": 500}}
    rig = rig_from_dict({"name": "fork", "bones": [
        base, {**limb, "name": "X", "joint": {**limb["joint"], "name": "jx", "servo": servo(1)}},
        {**limb, "name": "Y", "attach": [0.02, 0.06, 0], "joint": {**limb["joint"], "name": "jy", "servo": servo(2)}}]})
    a = trimesh.creation.box(bounds=[[-0.01, -0.01, 0.05], [0.04, 0.01, 0.2]])
    b = trimesh.creation.box(bounds=[[0.045, -0.01, 0.05], [0.075, 0.01, 0.2]])
    vertices = np.concatenate([a.vertices, b.vertices])
    faces = np.concatenate([a.faces, b.faces + len(a.vertices)])
    facing = np.flatnonzero(np.isclose(vertices[:, 0], 0.04))
    _, blind = heat_sources(vertices, faces, rig, visibility=False)
    H, seeing = heat_sources(vertices, faces, rig)
    assert len(facing) == 4 and np.all(blind[facing, 2] == 1)  # nearest by distance: Y
    assert np.all(seeing[facing, 1] == 1)  # nearest visible: X, 0.041 m away
    np.testing.assert_allclose(H[facing], 1 / (0.04 ** 2 + 0.01 ** 2))


# --------------------------------------------------------------------------- weights


@pytest.fixture(scope="module")
def two_bone_tube():
    rig = line_rig()
    vertices, faces = cylinder(-0.03, 0.43)
    idx, w = heat_weights(vertices, faces, rig, k=2)
    return rig, vertices, faces, idx, w


def dense(idx, w, n_bones):
    W = np.zeros((len(idx), n_bones))
    np.add.at(W, (np.repeat(np.arange(len(idx)), idx.shape[1]), idx.ravel()), w.ravel())
    return W


def test_two_bone_tube_far_ends_belong_to_their_bone(two_bone_tube):
    _, v, _, idx, w = two_bone_tube
    W = dense(idx, w, 2)
    assert np.all(W[v[:, 2] < 0.08, 0] > 0.97)
    assert np.all(W[v[:, 2] > 0.32, 1] > 0.97)


def test_two_bone_tube_is_smooth_monotone_and_symmetric_across_the_joint(two_bone_tube):
    _, v, _, idx, w = two_bone_tube
    W = dense(idx, w, 2)
    ring = np.abs(np.hypot(v[:, 0], v[:, 1]) - 0.03) < 1e-9
    z = np.round(v[ring, 2], 9)
    levels = np.unique(z)
    profile = np.array([W[ring][z == lv, 1].mean() for lv in levels])
    spread = np.array([np.ptp(W[ring][z == lv, 1]) for lv in levels])
    assert spread.max() < 1e-9  # the same around each ring
    assert np.all(np.diff(profile) >= -1e-12)  # b1's share only grows along the tube
    np.testing.assert_allclose(profile, 1 - profile[::-1], atol=1e-9)  # mirror image about z = 0.2
    np.testing.assert_allclose(profile[np.isclose(levels, 0.2)], 0.5, atol=1e-9)
    assert np.max(np.diff(profile)) < 0.2  # a blend over several rings, not a step


def test_partition_of_unity_and_positivity(two_bone_tube):
    *_, w = two_bone_tube
    assert np.all(w >= 0)
    np.testing.assert_allclose(w.sum(axis=1), 1, atol=1e-12)
    assert np.all(np.diff(w, axis=1) <= 0)  # heaviest first


def test_sparse_solve_matches_a_dense_solve_with_angle_cotangents():
    """(L + M H) W = M H P built densely, cot from arccos angles, solved with numpy."""
    rig = line_rig()
    v, f = cylinder(-0.03, 0.43, segments=8, rings=12)
    H, P = heat_sources(v, f, rig)
    L = np.zeros((len(v), len(v)))
    for tri in f:
        for k in range(3):
            o, i, j = tri[k], tri[(k + 1) % 3], tri[(k + 2) % 3]
            a, b = v[i] - v[o], v[j] - v[o]
            cot = 1 / np.tan(np.arccos(a @ b / np.linalg.norm(a) / np.linalg.norm(b)))
            L[i, j] -= cot / 2
            L[j, i] -= cot / 2
            L[i, i] += cot / 2
            L[j, j] += cot / 2
    M = lumped_areas(v, f)
    want = np.linalg.solve(L + np.diag(M * H), (M * H)[:, None] * P)
    assert want.min() > -1e-12
    idx, w = heat_weights(v, f, rig, k=2)
    np.testing.assert_allclose(dense(idx, w, 2), want / want.sum(axis=1, keepdims=True), atol=1e-9)


def test_disconnected_parts_take_no_heat_from_each_other():
    rig = line_rig()
    va, fa = cylinder(-0.03, 0.17)
    vb, fb = cylinder(0.23, 0.43)
    loose = np.array([[0.0, 0.05, 0.39]])  # in no triangle: its nearest bone
    v = np.concatenate([va, vb, loose])
    f = np.concatenate([fa, fb + len(va)])
    idx, w = heat_weights(v, f, rig)
    W = dense(idx, w, 2)
    np.testing.assert_allclose(W[:len(va), 0], 1, atol=1e-12)
    np.testing.assert_allclose(W[len(va):, 1], 1, atol=1e-12)


def test_bad_faces_and_k_are_refused():
    rig = line_rig()
    v, f = cylinder(0, 0.4, segments=6, rings=3)
    with pytest.raises(ValueError, match="faces"):
        heat_weights(v, f + len(v), rig)
    with pytest.raises(ValueError, match="k"):
        heat_weights(v, f, rig, k=0)


def test_a_part_hidden_inside_another_takes_its_nearest_bone():
    """A small box inside a hollow box beside the bones: every line from it to a bone crosses the outer box."""
    rig = line_rig()
    outer = trimesh.creation.box(bounds=[[0.1, -0.1, 0.0], [0.3, 0.1, 0.15]])
    inner = trimesh.creation.box(bounds=[[0.18, -0.02, 0.03], [0.22, 0.02, 0.07]])
    v = np.concatenate([outer.vertices, inner.vertices])
    f = np.concatenate([outer.faces, inner.faces + len(outer.vertices)])
    hidden = np.arange(len(outer.vertices), len(v))
    H, P = heat_sources(v, f, rig)
    assert np.all(H[hidden] > 0) and np.all(P[hidden, 0] == 1)  # b0 (z 0 .. 0.2) is nearest
    assert np.any(H[:len(outer.vertices)] == 0)  # the outer box's far side sees no bone: no heat of its own
    idx, w = heat_weights(v, f, rig)
    np.testing.assert_allclose(dense(idx, w, 2)[hidden, 0], 1, atol=1e-12)
