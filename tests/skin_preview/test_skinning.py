"""Tests for skin_preview.skinning: nearest, LBS and DQS against the lecture notes' formulas.

Independent routes: 4x4 matrix products with numpy's inverse for ``M~ M^-1 q``; SciPy's
Rotation and a per-vertex Python blend written here from the seed's equations for DQS
(Kavan et al., "Geometric Skinning with Approximate Dual Quaternion Blending", ACM TOG 2008).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kinematics import rig_from_dict
from skin_preview import blend, blend_weights, skin, tube

from ..kinematics.rigs import servo

METHODS = ("nearest", "lbs", "dqs")


# --------------------------------------------------------------------------- helpers


def random_rigid(rng: np.random.Generator, n: int, scale_m: float = 0.5) -> np.ndarray:
    """(n, 4, 4) rigid transforms with SciPy rotations (independent of our quaternion code)."""
    M = np.zeros((n, 4, 4))
    M[:, :3, :3] = Rotation.from_quat(rng.normal(size=(n, 4))).as_matrix()
    M[:, :3, 3] = rng.uniform(-scale_m, scale_m, size=(n, 3))
    M[:, 3, 3] = 1.0
    return M


def apply(M: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``(M q)[:3]`` for homogeneous points: M (..., 4, 4), q (..., 3)."""
    return np.einsum("...ij,...j->...i", M[..., :3, :3], q) + M[..., :3, 3]


def random_influences(rng, V, K, B):
    idx = rng.integers(0, B, size=(V, K))
    w = rng.random((V, K)) + 0.05
    return idx, w / w.sum(axis=1, keepdims=True)


def unit(rng, V):
    n = rng.normal(size=(V, 3))
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def rot_x(angle: float) -> np.ndarray:
    M = np.eye(4)
    M[:3, :3] = Rotation.from_rotvec([angle, 0.0, 0.0]).as_matrix()
    return M


# --- an independent DQS, per vertex, from the seed's equations ------------------------


def hamilton(p, q):
    """<w, v><w', v'> = <w w' - v . v', w v' + w' v + v x v'> (the seed's reminder)."""
    w, v = p[0], p[1:]
    w2, v2 = q[0], q[1:]
    return np.concatenate([[w * w2 - v @ v2], w * v2 + w2 * v + np.cross(v, v2)])


def reference_dq(S: np.ndarray) -> np.ndarray:
    """q_r = r, q_d = 1/2 t r for the rigid transform S (4, 4)."""
    x, y, z, w = Rotation.from_matrix(S[:3, :3]).as_quat()
    r = np.array([w, x, y, z])
    t = np.concatenate([[0.0], S[:3, 3]])
    return np.concatenate([r, 0.5 * hamilton(t, r)])


def reference_dqs(vertices, normals, idx, w, rest, posed, flip=None):
    """Kavan's blend: align to the heaviest bone's hemisphere, sum, normalise, seed formulas."""
    B = len(rest)
    dqs = np.array([reference_dq(posed[j] @ np.linalg.inv(rest[j])) for j in range(B)])
    if flip is not None:  # the same transforms, opposite signs: the result must not change
        dqs = dqs * np.where(flip, -1.0, 1.0)[:, None]
    out_v, out_n = [], []
    for v, n, bones, weights in zip(vertices, normals, idx, w):
        pivot = dqs[bones[np.argmax(weights)]][:4]
        b = np.zeros(8)
        for j, wj in zip(bones, weights):
            q = dqs[j] if dqs[j][:4] @ pivot >= 0 else -dqs[j]
            b += wj * q
        c = b / np.linalg.norm(b[:4])
        qw, r, dw, d = c[0], c[1:4], c[4], c[5:]
        out_v.append(v + 2 * np.cross(r, np.cross(r, v) + qw * v) + 2 * (qw * d - dw * r + np.cross(r, d)))
        out_n.append(n + 2 * np.cross(r, np.cross(r, n) + qw * n))
    return np.array(out_v), np.array(out_n)


# --------------------------------------------------------------------------- the formulas


def test_nearest_single_bone_is_M_tilde_M_inverse_q():
    rng = np.random.default_rng(1)
    rest, posed = random_rigid(rng, 1), random_rigid(rng, 1)
    q = rng.normal(scale=0.3, size=(40, 3))
    idx, w = np.zeros((40, 1), dtype=int), np.ones((40, 1))
    expected = apply(posed[0] @ np.linalg.inv(rest[0]), q)
    np.testing.assert_allclose(skin(q, idx, w, rest, posed, "nearest"), expected, atol=1e-12)


def test_nearest_follows_the_heaviest_influence():
    rng = np.random.default_rng(2)
    B, V, K = 5, 60, 3
    rest, posed = random_rigid(rng, B), random_rigid(rng, B)
    q = rng.normal(scale=0.3, size=(V, 3))
    idx, w = random_influences(rng, V, K, B)
    heavy = idx[np.arange(V), np.argmax(w, axis=1)]
    S = posed @ np.linalg.inv(rest)
    n = unit(rng, V)
    got_v, got_n = skin(q, idx, w, rest, posed, "nearest", normals=n)
    np.testing.assert_allclose(got_v, apply(S[heavy], q), atol=1e-12)
    np.testing.assert_allclose(got_n, np.einsum("vij,vj->vi", S[heavy, :3, :3], n), atol=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_all_weight_on_one_bone_is_that_bones_rigid_motion(method):
    rng = np.random.default_rng(3)
    B, V, K = 6, 80, 4
    rest, posed = random_rigid(rng, B), random_rigid(rng, B)
    q = rng.normal(scale=0.3, size=(V, 3))
    n = unit(rng, V)
    idx = rng.integers(0, B, size=(V, K))
    w = np.zeros((V, K))
    hot = rng.integers(0, K, size=V)
    w[np.arange(V), hot] = 1.0
    S = (posed @ np.linalg.inv(rest))[idx[np.arange(V), hot]]
    got_v, got_n = skin(q, idx, w, rest, posed, method, normals=n)
    np.testing.assert_allclose(got_v, apply(S, q), atol=1e-12)
    np.testing.assert_allclose(got_n, np.einsum("vij,vj->vi", S[:, :3, :3], n), atol=1e-12)


@pytest.mark.parametrize("method", METHODS)
def test_bones_moved_by_one_rigid_motion_move_the_mesh_rigidly(method):
    rng = np.random.default_rng(4)
    B, V, K = 2, 100, 2
    rest = random_rigid(rng, B)
    G = random_rigid(rng, 1)[0]
    posed = G @ rest
    q = rng.normal(scale=0.3, size=(V, 3))
    n = unit(rng, V)
    idx, w = random_influences(rng, V, K, B)
    got_v, got_n = skin(q, idx, w, rest, posed, method, normals=n)
    np.testing.assert_allclose(got_v, apply(G, q), atol=1e-12)
    np.testing.assert_allclose(got_n, n @ G[:3, :3].T, atol=1e-12)


def test_dqs_matches_an_independent_kavan_blend():
    rng = np.random.default_rng(5)
    B, V, K = 7, 200, 4
    rest, posed = random_rigid(rng, B), random_rigid(rng, B)  # large rotations: many sign flips
    q = rng.normal(scale=0.3, size=(V, 3))
    n = unit(rng, V)
    idx, w = random_influences(rng, V, K, B)
    got_v, got_n = skin(q, idx, w, rest, posed, "dqs", normals=n)
    ref_v, ref_n = reference_dqs(q, n, idx, w, rest, posed)
    np.testing.assert_allclose(got_v, ref_v, atol=1e-9)
    np.testing.assert_allclose(got_n, ref_n, atol=1e-9)
    # Each bone's dual quaternion may come with either sign: the hemisphere alignment
    # makes the blend independent of that choice.
    flipped_v, _ = reference_dqs(q, n, idx, w, rest, posed, flip=rng.random(B) < 0.5)
    np.testing.assert_allclose(got_v, flipped_v, atol=1e-9)


def test_dqs_against_libigl_when_available():
    igl = pytest.importorskip("igl")
    if not hasattr(igl, "dqs"):
        pytest.skip("this libigl's Python bindings have no dqs")
    rng = np.random.default_rng(6)
    B, V = 3, 50
    rest = np.tile(np.eye(4), (B, 1, 1))
    posed = rest.copy()
    # Moderate rotations: all quaternions in one hemisphere, where libigl's pivot choice agrees.
    posed[:, :3, :3] = Rotation.from_rotvec(rng.normal(scale=0.5, size=(B, 3))).as_matrix()
    posed[:, :3, 3] = rng.normal(scale=0.2, size=(B, 3))
    q = rng.normal(scale=0.3, size=(V, 3))
    W = rng.random((V, B))
    W /= W.sum(axis=1, keepdims=True)
    idx = np.tile(np.arange(B), (V, 1))
    xyzw = Rotation.from_matrix(posed[:, :3, :3]).as_quat()
    try:
        out = igl.dqs(q, W, xyzw, posed[:, :3, 3])
    except TypeError:
        pytest.skip("unrecognised igl.dqs signature")
    np.testing.assert_allclose(skin(q, idx, W, rest, posed, "dqs"), out, atol=1e-9)


# --------------------------------------------------------------------------- the candy wrapper


def twist_rig(length=0.2):
    joint = {"name": "twist", "axis": "tangent", "range_deg": [-170, 170], "max_speed_dps": 90,
             "max_accel_dps2": 500, "servo": servo(1)}
    return rig_from_dict({"name": "twist2", "bones": [
        {"name": "upper", "length": length, "origin": [0, 0, 0], "tangent": [1, 0, 0], "normal": [0, 1, 0]},
        {"name": "lower", "parent": "upper", "length": length, "joint": joint},
    ]})


def enclosed_volume(vertices, faces):
    """Divergence theorem over a closed, outward-oriented triangle mesh: sum a . (b x c) / 6."""
    a, b, c = (vertices[..., faces[:, i], :] for i in range(3))
    return np.einsum("...i,...i->...", a, np.cross(b, c)).sum(axis=-1) / 6.0


def test_candy_wrapper_lbs_collapses_dqs_keeps_radius_and_volume():
    r, L = 0.02, 0.2
    rig = twist_rig(L)
    # Rings 5 mm apart: DQS turns each ring rigidly, but straight edges between rings turned
    # by different angles cut inside the cylinder; at 2 cm spacing that alone costs 2% volume.
    v, f, n = tube(rig, radius=r, ring_segments=32, rings_per_bone=40)
    idx, w = blend_weights(v, rig, k=2)
    middle = np.isclose(v[:, 0], L, atol=1e-12)  # the ring at the joint
    assert middle.sum() == 32
    np.testing.assert_allclose(w[middle], 0.5)  # equally far from both bones
    angles = np.radians([0, 30, 60, 90, 120, 150, 180])
    posed = rig.forward(angles[:, None])  # (F, B, 4, 4): every twist in one call
    lbs = skin(v, idx, w, rig.rest(), posed, "lbs")
    dqs = skin(v, idx, w, rig.rest(), posed, "dqs")
    v0 = enclosed_volume(v, f)
    for i, angle in enumerate(angles):
        lbs_radius = np.linalg.norm(lbs[i][middle][:, 1:], axis=1)
        dqs_radius = np.linalg.norm(dqs[i][middle][:, 1:], axis=1)
        np.testing.assert_allclose(lbs_radius, r * np.cos(angle / 2), atol=1e-9 * r)
        np.testing.assert_allclose(dqs_radius, r, rtol=0.01)
        assert abs(enclosed_volume(dqs[i], f) / v0 - 1) < 0.01
    assert np.max(np.linalg.norm(lbs[-1][middle][:, 1:], axis=1)) < 1e-9  # pinched to the axis
    assert enclosed_volume(lbs[-1], f) < 0.97 * v0


# --------------------------------------------------------------------------- antipodality


def off_axis_angle(points):
    """Angle about +x of points that started on +y."""
    return np.degrees(np.arctan2(points[..., 2], points[..., 1]))


def test_dqs_follows_the_heaviest_bones_hemisphere():
    rest = np.tile(np.eye(4), (3, 1, 1))
    posed = np.stack([np.eye(4), rot_x(np.radians(100)), rot_x(np.radians(200))])
    q = np.array([[1.0, 0.02, 0.0]])  # on +y at radius 2 cm, between the bones' origins
    # Untwisted and 200-degree bone: 200 is -160 the short way. Whichever bone is heavier,
    # the vertex turns toward the twisted bone along the short way, never through +180.
    for w_twisted in (0.3, 0.5, 0.7, 0.9):
        w = np.array([[1 - w_twisted, w_twisted]])
        angle = off_axis_angle(skin(q, np.array([[0, 2]]), w, rest, posed, "dqs"))[0]
        ref, _ = reference_dqs(q, q, np.array([[0, 2]]), w, rest, posed)
        assert -160 < angle < 0
        assert angle == pytest.approx(off_axis_angle(ref)[0], abs=1e-9)
        if w_twisted > 0.5:
            assert angle < -80  # nearer the heavier, twisted bone
    # Three bones where the pivot matters: the 100-degree bone is in the identity's hemisphere
    # but opposite the heaviest (200-degree) bone's. Aligned to the heaviest, the vertex stays
    # near it (about -153 degrees); aligned to the first influence it would swing to -90.
    w = np.array([[0.2, 0.2, 0.6]])
    idx = np.array([[0, 1, 2]])
    angle = off_axis_angle(skin(q, idx, w, rest, posed, "dqs"))[0]
    ref, _ = reference_dqs(q, q, idx, w, rest, posed)
    assert angle == pytest.approx(off_axis_angle(ref)[0], abs=1e-9)
    assert -160 < angle < -140


def test_dqs_blend_is_independent_of_each_bones_sign():
    rng = np.random.default_rng(7)
    B, V, K = 5, 300, 4
    bone_dq = np.concatenate([Rotation.random(B, random_state=8).as_quat()[:, [3, 0, 1, 2]], rng.normal(size=(B, 4))], 1)
    idx, w = random_influences(rng, V, K, B)
    flipped = bone_dq * np.where(rng.random(B) < 0.5, -1.0, 1.0)[:, None]
    a, b = blend.dqs_blend(bone_dq, idx, w), blend.dqs_blend(flipped, idx, w)
    same_sign = np.where(np.einsum("vi,vi->v", a[:, :4], b[:, :4]) < 0, -1.0, 1.0)[:, None]
    np.testing.assert_allclose(a, b * same_sign, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(a[:, :4], axis=1), 1.0, atol=1e-12)


# --------------------------------------------------------------------------- normals, frames, weights


@pytest.mark.parametrize("method", METHODS)
def test_normals_stay_unit(method):
    rng = np.random.default_rng(9)
    B, V, K = 4, 500, 4
    rest, posed = random_rigid(rng, B), random_rigid(rng, B)
    idx, w = random_influences(rng, V, K, B)
    _, normals = skin(rng.normal(size=(V, 3)), idx, w, rest, posed, method, normals=unit(rng, V))
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-12)


def test_lbs_normals_are_the_inverse_transpose_of_the_blend():
    rng = np.random.default_rng(10)
    B, V, K = 3, 50, 3
    rest, posed = random_rigid(rng, B), random_rigid(rng, B)
    idx, w = random_influences(rng, V, K, B)
    n = unit(rng, V)
    S = posed @ np.linalg.inv(rest)
    A = np.einsum("vk,vkij->vij", w, S[idx][:, :, :3, :3])
    expected = np.einsum("vji,vj->vi", np.linalg.inv(A), n)  # inv(A).T @ n
    expected /= np.linalg.norm(expected, axis=1, keepdims=True)
    _, got = skin(rng.normal(size=(V, 3)), idx, w, rest, posed, "lbs", normals=n)
    np.testing.assert_allclose(got, expected, atol=1e-10)


@pytest.mark.parametrize("method", METHODS)
def test_frame_batch_equals_one_call_per_frame(method, monkeypatch):
    monkeypatch.setattr(blend, "SKIN_BLOCK_ROWS", 64)  # several blocks, a ragged last one
    rng = np.random.default_rng(11)
    F, B, V, K = 4, 5, 301, 3
    rest, posed = random_rigid(rng, B), random_rigid(rng, F * B).reshape(F, B, 4, 4)
    q, n = rng.normal(size=(V, 3)), unit(rng, V)
    idx, w = random_influences(rng, V, K, B)
    got_v, got_n = skin(q, idx, w, rest, posed, method, normals=n)
    assert got_v.shape == got_n.shape == (F, V, 3)
    for i in range(F):
        one_v, one_n = skin(q, idx, w, rest, posed[i], method, normals=n)
        np.testing.assert_array_equal(got_v[i], one_v)
        np.testing.assert_array_equal(got_n[i], one_n)
    monkeypatch.setattr(blend, "SKIN_BLOCK_ROWS", 100_000)  # one block: same numbers
    np.testing.assert_allclose(skin(q, idx, w, rest, posed, method), got_v, atol=1e-14)


@pytest.mark.parametrize("method", METHODS)
def test_weights_are_renormalised(method):
    rng = np.random.default_rng(12)
    B, V, K = 4, 100, 4
    rest, posed = random_rigid(rng, B), random_rigid(rng, B)
    q = rng.normal(size=(V, 3))
    idx, w = random_influences(rng, V, K, B)
    scaled = w * rng.uniform(0.1, 10.0, size=(V, 1))
    np.testing.assert_allclose(skin(q, idx, scaled, rest, posed, method), skin(q, idx, w, rest, posed, method),
                               atol=1e-12)


def test_inputs_are_not_modified_and_may_be_read_only():
    rng = np.random.default_rng(13)
    B, V, K = 3, 40, 2
    args = [rng.normal(size=(V, 3)), rng.integers(0, B, (V, K)), rng.random((V, K)) * 3,
            random_rigid(rng, B), random_rigid(rng, B)]
    n = unit(rng, V)
    copies = [a.copy() for a in args] + [n.copy()]
    for a in [*args, n]:
        a.flags.writeable = False
    for method in METHODS:
        skin(*args, method, normals=n)
    for a, c in zip([*args, n], copies):
        np.testing.assert_array_equal(a, c)


def test_empty_shell():
    rest = np.tile(np.eye(4), (2, 1, 1))
    for method in METHODS:
        v, n = skin(np.zeros((0, 3)), np.zeros((0, 4), int), np.zeros((0, 4)), rest, rest, method,
                    normals=np.zeros((0, 3)))
        assert v.shape == n.shape == (0, 3)


# --------------------------------------------------------------------------- bad inputs


def _good():
    rng = np.random.default_rng(14)
    return dict(vertices=rng.normal(size=(10, 3)), bone_indices=rng.integers(0, 3, (10, 2)),
                bone_weights=np.full((10, 2), 0.5), rest=np.tile(np.eye(4), (3, 1, 1)),
                posed=np.tile(np.eye(4), (3, 1, 1)), method="dqs", normals=None)


def _with(**changes):
    args = _good()
    for key, fn in changes.items():
        args[key] = fn(args[key])
    return args


def _set(index, value):
    def change(a):
        a = np.array(a, dtype=float if isinstance(value, float) else a.dtype)
        a[index] = value
        return a
    return change


BAD = {
    "vertices (V, 2)": (_with(vertices=lambda a: a[:, :2]), r"vertices: expected shape \(V, 3\), got \(10, 2\)"),
    "vertices NaN": (_with(vertices=_set((3, 1), np.nan)), r"vertices: expected finite"),
    "indices V mismatch": (_with(bone_indices=lambda a: a[:9]), r"bone_indices: expected shape \(V, K\) = \(10, K"),
    "mismatched K": (_with(bone_weights=lambda a: np.full((10, 3), 1 / 3)),
                     r"bone_weights: expected shape \(V, K\) = \(10, 2\) like bone_indices, got \(10, 3\)"),
    "index >= B": (_with(bone_indices=_set((4, 1), 3)), r"indices in \[0, 3\) for B = 3 bones, got 3 at vertex 4"),
    "negative index": (_with(bone_indices=_set((0, 0), -1)), r"got -1 at vertex 0"),
    "fractional index": (_with(bone_indices=lambda a: a + 0.5), r"expected integer bone indices"),
    "weights NaN": (_with(bone_weights=_set((2, 0), np.nan)), r"bone_weights: expected finite"),
    "negative weight": (_with(bone_weights=_set((2, 0), -0.1)), r"expected weights >= 0"),
    "zero rows": (_with(bone_weights=_set(slice(5, 7), 0.0)), r"2 of 10 vertices have weights summing to 0"),
    "rest (B, 3, 4)": (_with(rest=lambda a: a[:, :3]), r"rest: expected shape \(B, 4, 4\)"),
    "posed other B": (_with(posed=lambda a: a[:2]), r"posed: expected shape .* B = 3 like rest, got \(2, 4, 4\)"),
    "posed NaN": (_with(posed=_set((1, 0, 3), np.nan)), r"posed: expected finite"),
    "posed scaled": (_with(posed=_set((1, 0, 0), 2.0)), r"posed\[\.\.\., :3, :3\]: expected an orthonormal"),
    "posed bottom row": (_with(posed=_set((0, 3, 0), 1.0)), r"posed: expected rigid transforms"),
    "normals shape": (_with(normals=lambda a: np.zeros((9, 3))), r"normals: expected shape \(V, 3\) = \(10, 3\)"),
    "method": (_with(method=lambda a: "slerp"), r"method: expected one of 'nearest', 'lbs', 'dqs', got 'slerp'"),
}


@pytest.mark.parametrize("case", BAD)
def test_bad_inputs_raise_value_errors_naming_what_was_expected(case):
    args, message = BAD[case]
    with pytest.raises(ValueError, match=message):
        skin(**args)
