"""Tests for kinematics.dualquat: every dual-quaternion route against the 4x4 matrix route."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from kinematics.dualquat import (
    BLOCK_ROWS,
    check_dq,
    dq_conj,
    dq_from_matrix,
    dq_from_rt,
    dq_mul,
    dq_normalize,
    dq_to_rt,
    dq_transform_normal,
    dq_transform_point,
    matrix_from_dq,
)
from kinematics.quat import quat_from_axis_angle
from kinematics.rotation_matrix import matrix_from_quat

IDENTITY = np.array([1.0, 0, 0, 0, 0, 0, 0, 0])
FAST = settings(max_examples=40, deadline=None)


def random_rigid(rng: np.random.Generator, n: int, scale_m: float = 2.0) -> np.ndarray:
    """(n, 4, 4) rigid transforms: SciPy rotations (independent of our quat code), translations in metres."""
    M = np.zeros((n, 4, 4))
    M[:, :3, :3] = Rotation.from_quat(rng.normal(size=(n, 4))).as_matrix()  # SciPy normalises
    M[:, :3, 3] = rng.uniform(-scale_m, scale_m, size=(n, 3))
    M[:, 3, 3] = 1.0
    return M


def apply(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    """R v + t for matching leading dimensions."""
    return np.einsum("...ij,...j->...i", M[..., :3, :3], v) + M[..., :3, 3]


rigid = st.tuples(
    st.tuples(*[st.floats(-1, 1, allow_nan=False) for _ in range(3)]).filter(lambda a: np.linalg.norm(a) > 1e-3),
    st.floats(-4 * np.pi, 4 * np.pi, allow_nan=False),
    st.tuples(*[st.floats(-10, 10, allow_nan=False) for _ in range(3)]),
).map(lambda a: dq_from_rt(quat_from_axis_angle(a[0], a[1]), a[2]))


# --------------------------------------------------------------------------- construction


def test_layout_is_real_then_dual_with_half_t_r():
    r = quat_from_axis_angle([0, 0, 1], np.pi / 2)
    dq = dq_from_rt(r, [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(dq[:4], r)
    # q_d = 1/2 (0, t) r, by hand: (0,1,2,3)(c,0,0,s) = (-3s, c+2s, 2c-s, 3c), c = s = sqrt(1/2)
    c = s = np.sqrt(0.5)
    np.testing.assert_allclose(dq[4:], 0.5 * np.array([-3 * s, c + 2 * s, 2 * c - s, 3 * c]), atol=1e-15)
    np.testing.assert_allclose(dq_from_rt([1.0, 0, 0, 0], [0, 0, 0]), IDENTITY, atol=0)


def test_matrix_dq_matrix_round_trip():
    rng = np.random.default_rng(0)
    M = random_rigid(rng, 500)
    dq = dq_from_matrix(M)
    assert dq.shape == (500, 8)
    assert np.all(dq[:, 0] >= 0)
    np.testing.assert_allclose(matrix_from_dq(dq), M, atol=1e-12, rtol=0)
    np.testing.assert_allclose(matrix_from_dq(dq_from_matrix(np.eye(4))), np.eye(4), atol=0)


def test_matrix_dq_round_trip_near_half_turn_and_batched():
    M = np.tile(np.eye(4), (2, 3, 1, 1))
    angles = np.pi - np.array([[0, 1e-12, 1e-6], [1e-3, 0.5, 3.0]])
    M[..., :3, :3] = matrix_from_quat(quat_from_axis_angle([1.0, -2.0, 0.5], angles))
    M[..., :3, 3] = [0.3, -0.1, 2.0]
    dq = dq_from_matrix(M)
    assert dq.shape == (2, 3, 8)
    np.testing.assert_allclose(matrix_from_dq(dq), M, atol=1e-12, rtol=0)


def test_rt_round_trip():
    rng = np.random.default_rng(1)
    M = random_rigid(rng, 100)
    r = dq_from_matrix(M)[:, :4]
    t = M[:, :3, 3]
    r2, t2 = dq_to_rt(dq_from_rt(r, t))
    np.testing.assert_array_equal(r2, r)
    np.testing.assert_allclose(t2, t, atol=1e-14)


# --------------------------------------------------------------------------- transforms


def test_transform_point_and_normal_equal_matrix():
    rng = np.random.default_rng(2)
    M = random_rigid(rng, 1000)
    dq = dq_from_matrix(M)
    v = rng.normal(size=(1000, 3))
    n = rng.normal(size=(1000, 3))
    np.testing.assert_allclose(dq_transform_point(dq, v), apply(M, v), atol=1e-12, rtol=0)
    np.testing.assert_allclose(
        dq_transform_normal(dq, n), np.einsum("nij,nj->ni", M[:, :3, :3], n), atol=1e-12, rtol=0
    )


def test_transform_point_is_the_seed_formula():
    """The lecture notes' formula, typed out with numpy.cross, agrees with the blocked kernel."""
    rng = np.random.default_rng(3)
    dq = dq_from_matrix(random_rigid(rng, 50))
    v = rng.normal(size=(50, 3))
    w, r, dw, d = dq[:, :1], dq[:, 1:4], dq[:, 4:5], dq[:, 5:]
    seed = v + 2 * np.cross(r, np.cross(r, v) + w * v) + 2 * (w * d - dw * r + np.cross(r, d))
    np.testing.assert_allclose(dq_transform_point(dq, v), seed, atol=1e-14, rtol=0)
    np.testing.assert_allclose(dq_transform_normal(dq, v), v + 2 * np.cross(r, np.cross(r, v) + w * v), atol=1e-14)


def test_transform_broadcasts_and_blocks():
    rng = np.random.default_rng(4)
    M = random_rigid(rng, 3)
    dq = dq_from_matrix(M)
    n_vertices = 2 * BLOCK_ROWS + 7  # crosses block boundaries, with a ragged last block
    v = rng.normal(size=(n_vertices, 3))
    # one bone, many vertices
    np.testing.assert_allclose(dq_transform_point(dq[0], v), apply(M[0], v), atol=1e-12, rtol=0)
    np.testing.assert_allclose(dq_transform_normal(dq[1], v), v @ M[1, :3, :3].T, atol=1e-12, rtol=0)
    # per-vertex dq, one point
    dq_per_vertex = dq[rng.integers(0, 3, size=n_vertices)]
    np.testing.assert_allclose(
        dq_transform_point(dq_per_vertex, v[0]), apply(matrix_from_dq(dq_per_vertex), v[0]), atol=1e-12, rtol=0
    )
    # general broadcast: (bones, 1, 8) x (vertices, 3) -> (bones, vertices, 3)
    out = dq_transform_point(dq[:, None], v[:100])
    assert out.shape == (3, 100, 3)
    np.testing.assert_allclose(out, apply(M[:, None], v[None, :100]), atol=1e-12, rtol=0)
    assert dq_transform_point(dq[0], v[0]).shape == (3,)
    assert dq_transform_point(np.zeros((0, 8)), np.zeros((0, 3))).shape == (0, 3)


def test_transform_does_not_mutate():
    rng = np.random.default_rng(5)
    dq = dq_from_matrix(random_rigid(rng, 10))
    v = rng.normal(size=(10, 3))
    dq0, v0 = dq.copy(), v.copy()
    dq_transform_point(dq, v)
    dq_transform_normal(dq, v)
    dq_normalize(dq)
    np.testing.assert_array_equal(dq, dq0)
    np.testing.assert_array_equal(v, v0)


@FAST
@given(rigid)
def test_negated_dq_is_the_same_transform(dq):
    rng = np.random.default_rng(6)
    v = rng.normal(size=(8, 3))
    np.testing.assert_allclose(matrix_from_dq(-dq), matrix_from_dq(dq), atol=1e-12, rtol=0)
    np.testing.assert_allclose(dq_transform_point(-dq, v), dq_transform_point(dq, v), atol=1e-12, rtol=0)
    np.testing.assert_allclose(dq_transform_normal(-dq, v), dq_transform_normal(dq, v), atol=1e-12, rtol=0)
    np.testing.assert_allclose(dq_transform_point(dq, v), apply(matrix_from_dq(dq), v), atol=1e-12, rtol=0)


# --------------------------------------------------------------------------- algebra


def test_dq_mul_composes_like_matrices():
    rng = np.random.default_rng(7)
    A, B = random_rigid(rng, 200), random_rigid(rng, 200)
    ab = dq_mul(dq_from_matrix(A), dq_from_matrix(B))
    np.testing.assert_allclose(matrix_from_dq(ab), A @ B, atol=1e-12, rtol=0)
    check_dq(ab)  # unit in, unit out
    # broadcasting: one parent, many children
    ab0 = dq_mul(dq_from_matrix(A[0]), dq_from_matrix(B))
    np.testing.assert_allclose(matrix_from_dq(ab0), A[0] @ B, atol=1e-12, rtol=0)


@FAST
@given(rigid, rigid, rigid)
def test_dq_mul_associative_identity_inverse(a, b, c):
    np.testing.assert_allclose(dq_mul(dq_mul(a, b), c), dq_mul(a, dq_mul(b, c)), atol=1e-12, rtol=0)
    np.testing.assert_allclose(dq_mul(IDENTITY, a), a, atol=0)
    np.testing.assert_allclose(dq_mul(a, dq_conj(a)), IDENTITY, atol=1e-12)
    np.testing.assert_allclose(matrix_from_dq(dq_conj(a)), np.linalg.inv(matrix_from_dq(a)), atol=1e-12, rtol=0)


def test_dq_conj_conjugates_both_parts():
    dq = np.arange(1.0, 9.0)
    np.testing.assert_array_equal(dq_conj(dq), [1, -2, -3, -4, 5, -6, -7, -8])


def test_dq_normalize_scaled_and_perturbed():
    rng = np.random.default_rng(8)
    M = random_rigid(rng, 300)
    dq = dq_from_matrix(M)
    scale = rng.uniform(0.1, 10.0, size=(300, 1))
    perturbed = scale * dq + 0.05 * rng.normal(size=dq.shape)
    for raw in (scale * dq, perturbed):
        unit = dq_normalize(raw)
        np.testing.assert_allclose(np.linalg.norm(unit[:, :4], axis=-1), 1, atol=1e-15)
        np.testing.assert_allclose(np.sum(unit[:, :4] * unit[:, 4:], axis=-1), 0, atol=1e-14)
        check_dq(unit)
    # scaling alone changes nothing about the transform
    np.testing.assert_allclose(matrix_from_dq(dq_normalize(scale * dq)), M, atol=1e-12, rtol=0)
    # a dual part along q_r carries no translation, so removing it keeps t
    along = dq.copy()
    along[:, 4:] += 0.3 * dq[:, :4]
    np.testing.assert_allclose(matrix_from_dq(dq_normalize(along)), M, atol=1e-12, rtol=0)
    np.testing.assert_allclose(dq_normalize(dq), dq, atol=1e-15)


def test_blended_dq_is_rigid_after_normalize():
    """The skinning use: a weighted sum of sign-aligned unit dqs, renormalised, is rigid."""
    rng = np.random.default_rng(9)
    dq = dq_from_matrix(random_rigid(rng, 2))
    blend = dq_normalize(0.3 * dq[0] + 0.7 * dq[1])
    R = matrix_from_dq(blend)[:3, :3]
    np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-14)


# --------------------------------------------------------------------------- checks


@pytest.mark.parametrize(
    "call",
    [
        lambda: check_dq(np.ones(7)),
        lambda: matrix_from_dq(np.ones((2, 4))),
        lambda: dq_mul(np.ones(8), np.ones(4)),
        lambda: dq_conj(np.ones((8, 2))),
        lambda: dq_normalize(np.ones(9)),
    ],
)
def test_bad_dq_shape(call):
    with pytest.raises(ValueError, match=r"expected shape \(\.\.\., 8\), got \("):
        call()


def test_bad_inputs_raise_value_error():
    with pytest.raises(ValueError, match=r"v: expected shape \(\.\.\., 3\), got \(4,\)"):
        dq_transform_point(IDENTITY, np.ones(4))
    with pytest.raises(ValueError, match=r"n: expected shape \(\.\.\., 3\), got \(2, 2\)"):
        dq_transform_normal(IDENTITY, np.ones((2, 2)))
    with pytest.raises(ValueError, match=r"M: expected shape \(\.\.\., 4, 4\), got \(3, 3\)"):
        dq_from_matrix(np.eye(3))
    with pytest.raises(ValueError, match="bottom row"):
        dq_from_matrix(np.ones((4, 4)))
    with pytest.raises(ValueError, match="orthonormal"):
        dq_from_matrix(np.diag([2.0, 2.0, 2.0, 1.0]))
    with pytest.raises(ValueError, match="reflection"):
        dq_from_matrix(np.diag([1.0, 1.0, -1.0, 1.0]))
    with pytest.raises(ValueError, match=r"t: expected shape \(\.\.\., 3\)"):
        dq_from_rt([1.0, 0, 0, 0], [1.0, 2.0])
    with pytest.raises(ValueError, match="unit norm"):
        dq_from_rt([2.0, 0, 0, 0], [0, 0, 0])


def test_non_unit_dq_rejected_where_the_formula_needs_unit():
    with pytest.raises(ValueError, match="real part: expected unit norm"):
        dq_transform_point(2 * IDENTITY, [1.0, 0, 0])
    not_orthogonal = IDENTITY.copy()
    not_orthogonal[4] = 0.1
    with pytest.raises(ValueError, match=r"q_r \. q_d = 0\.1 .*dq_normalize"):
        matrix_from_dq(not_orthogonal)
    with pytest.raises(ValueError, match="finite"):
        check_dq([np.inf, 0, 0, 0, 0, 0, 0, 0])
    with pytest.raises(ValueError, match="nonzero real part"):
        dq_normalize(np.zeros(8))
    check_dq(2 * IDENTITY, unit=False)
