"""Tests for kinematics.quat: conventions pinned, then checked against SciPy as an independent route."""

from __future__ import annotations

import re

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from kinematics.quat import (
    UNIT_NORM_ATOL,
    check_quat,
    quat_conj,
    quat_from_axis_angle,
    quat_mul,
    quat_normalize,
    quat_rotate,
    quat_slerp,
    quat_wxyz_from_xyzw,
    quat_xyzw_from_wxyz,
)
from kinematics.rotation_matrix import check_rotation_matrix, matrix_from_quat, quat_from_matrix

ONE = np.array([1.0, 0.0, 0.0, 0.0])
I = np.array([0.0, 1.0, 0.0, 0.0])
J = np.array([0.0, 0.0, 1.0, 0.0])
K = np.array([0.0, 0.0, 0.0, 1.0])

FAST = settings(max_examples=40, deadline=None)


def random_quats(rng: np.random.Generator, n: int) -> np.ndarray:
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=-1, keepdims=True)


def scipy_quat(R: np.ndarray) -> np.ndarray:
    """SciPy's quaternion of R, reordered to (w, x, y, z) by hand (not via our helper)."""
    x, y, z, w = np.moveaxis(Rotation.from_matrix(R).as_quat(), -1, 0)
    return np.stack([w, x, y, z], axis=-1)


def assert_same_rotation(p: np.ndarray, q: np.ndarray, atol: float = 1e-12) -> None:
    """p and q are equal up to the sign of the whole quaternion."""
    sign = np.where(np.sum(p * q, axis=-1, keepdims=True) < 0, -1.0, 1.0)
    np.testing.assert_allclose(p, sign * q, atol=atol, rtol=0)


unit_quat = (
    st.tuples(*[st.floats(-1, 1, allow_nan=False) for _ in range(4)])
    .map(np.array)
    .filter(lambda q: np.linalg.norm(q) > 0.1)
    .map(lambda q: q / np.linalg.norm(q))
)


# --------------------------------------------------------------------------- conventions


def test_quaternion_hamilton():
    np.testing.assert_array_equal(quat_mul(I, J), K)
    np.testing.assert_array_equal(quat_mul(J, K), I)
    np.testing.assert_array_equal(quat_mul(K, I), J)
    np.testing.assert_array_equal(quat_mul(J, I), -K)
    np.testing.assert_array_equal(quat_mul(quat_mul(I, J), K), -ONE)
    for u in (I, J, K):
        np.testing.assert_array_equal(quat_mul(u, u), -ONE)


def test_active_right_handed_rotation():
    # +90 degrees about z turns x onto y (counter-clockwise looking down z).
    q = quat_from_axis_angle([0, 0, 1], np.pi / 2)
    np.testing.assert_allclose(quat_rotate(q, [1, 0, 0]), [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(matrix_from_quat(q) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    np.testing.assert_allclose(q, [np.sqrt(0.5), 0, 0, np.sqrt(0.5)], atol=1e-15)


def test_order_conversions_match_scipy():
    rng = np.random.default_rng(0)
    q = random_quats(rng, 10)
    xyzw = quat_xyzw_from_wxyz(q)
    np.testing.assert_allclose(Rotation.from_quat(xyzw).as_matrix(), matrix_from_quat(q), atol=1e-14)
    np.testing.assert_array_equal(quat_wxyz_from_xyzw(xyzw), q)
    np.testing.assert_array_equal(quat_xyzw_from_wxyz(ONE), [0, 0, 0, 1])


# --------------------------------------------------------------------------- algebra


def test_quat_mul_is_matrix_product():
    rng = np.random.default_rng(1)
    p, q = random_quats(rng, 200), random_quats(rng, 200)
    np.testing.assert_allclose(
        matrix_from_quat(quat_mul(p, q)), matrix_from_quat(p) @ matrix_from_quat(q), atol=1e-14
    )


@FAST
@given(unit_quat, unit_quat, unit_quat)
def test_quat_mul_associative_and_conj(p, q, r):
    np.testing.assert_allclose(quat_mul(quat_mul(p, q), r), quat_mul(p, quat_mul(q, r)), atol=1e-14)
    np.testing.assert_allclose(quat_mul(p, quat_conj(p)), ONE, atol=1e-15)
    np.testing.assert_allclose(quat_conj(quat_mul(p, q)), quat_mul(quat_conj(q), quat_conj(p)), atol=1e-15)


def test_quat_mul_broadcasts():
    rng = np.random.default_rng(2)
    p = random_quats(rng, 3)[:, None]
    q = random_quats(rng, 5)[None]
    pq = quat_mul(p, q)
    assert pq.shape == (3, 5, 4)
    np.testing.assert_allclose(pq[2, 4], quat_mul(p[2, 0], q[0, 4]), atol=0)


def test_quat_rotate_matches_scipy_and_matrix():
    rng = np.random.default_rng(3)
    q = random_quats(rng, 100)
    v = rng.normal(size=(100, 3))
    expected = Rotation.from_quat(q[:, [1, 2, 3, 0]]).apply(v)
    np.testing.assert_allclose(quat_rotate(q, v), expected, atol=1e-14)
    np.testing.assert_allclose(quat_rotate(q, v), np.einsum("nij,nj->ni", matrix_from_quat(q), v), atol=1e-14)
    np.testing.assert_allclose(quat_rotate(-q, v), quat_rotate(q, v), atol=1e-14)
    # one quaternion, many vectors
    np.testing.assert_allclose(quat_rotate(q[0], v), v @ matrix_from_quat(q[0]).T, atol=1e-14)


def test_quat_normalize():
    q = quat_normalize([[2.0, 0, 0, 0], [0, 3, 4, 0]])
    np.testing.assert_allclose(q, [[1, 0, 0, 0], [0, 0.6, 0.8, 0]], atol=1e-16)
    with pytest.raises(ValueError, match="nonzero"):
        quat_normalize([0.0, 0, 0, 0])


def test_axis_angle_matches_scipy_and_broadcasts():
    rng = np.random.default_rng(4)
    axis = rng.normal(size=(50, 3))
    angle = rng.uniform(-2 * np.pi, 2 * np.pi, size=50)
    q = quat_from_axis_angle(axis, angle)
    rotvec = axis / np.linalg.norm(axis, axis=-1, keepdims=True) * angle[:, None]
    np.testing.assert_allclose(matrix_from_quat(q), Rotation.from_rotvec(rotvec).as_matrix(), atol=1e-14)
    # one axis, many angles
    qs = quat_from_axis_angle([0, 2.0, 0], np.linspace(0, np.pi, 7))
    assert qs.shape == (7, 4)
    np.testing.assert_allclose(qs[-1], [0, 0, 1, 0], atol=1e-15)
    with pytest.raises(ValueError, match="nonzero axis"):
        quat_from_axis_angle([0, 0, 0], 1.0)


# --------------------------------------------------------------------------- matrices


def test_quat_from_matrix_matches_scipy_random():
    rng = np.random.default_rng(5)
    R = matrix_from_quat(random_quats(rng, 500))
    q = quat_from_matrix(R)
    assert np.all(q[:, 0] >= 0)
    assert_same_rotation(q, scipy_quat(R))
    np.testing.assert_allclose(matrix_from_quat(q), R, atol=1e-12, rtol=0)


def near_half_turns() -> tuple[np.ndarray, np.ndarray]:
    """Axes (coordinate, diagonal, random) crossed with angles at and just below 180 degrees."""
    rng = np.random.default_rng(6)
    axes = np.concatenate(
        [np.eye(3), -np.eye(3), [[1, 1, 0], [1, -1, 1], [0, 1, -1]], rng.normal(size=(20, 3))]
    )
    axes /= np.linalg.norm(axes, axis=-1, keepdims=True)
    angles = np.pi - np.array([0.0, 1e-15, 1e-12, 1e-8, 1e-4, 1e-2])
    axis = np.repeat(axes, len(angles), axis=0)
    angle = np.tile(angles, len(axes))
    return axis, angle


def test_quat_from_matrix_near_180_degrees():
    axis, angle = near_half_turns()
    R = Rotation.from_rotvec(axis * angle[:, None]).as_matrix()
    q = quat_from_matrix(R)
    np.testing.assert_allclose(np.linalg.norm(q, axis=-1), 1, atol=1e-15)
    assert np.all(q[:, 0] >= 0)
    assert_same_rotation(q, scipy_quat(R))
    assert_same_rotation(q, quat_from_axis_angle(axis, angle))
    np.testing.assert_allclose(matrix_from_quat(q), R, atol=1e-12, rtol=0)


def test_quat_from_matrix_identity_and_half_turns_exact():
    np.testing.assert_array_equal(quat_from_matrix(np.eye(3)), ONE)
    np.testing.assert_array_equal(quat_from_matrix(np.diag([1.0, -1, -1])), I)
    np.testing.assert_array_equal(quat_from_matrix(np.diag([-1.0, 1, -1])), J)
    np.testing.assert_array_equal(quat_from_matrix(np.diag([-1.0, -1, 1])), K)
    # tiny rotations stay accurate (no sqrt(1 + tr) cancellation)
    q = quat_from_matrix(matrix_from_quat(quat_from_axis_angle([1, 2, 3], 1e-9)))
    assert_same_rotation(q, quat_from_axis_angle([1, 2, 3], 1e-9), atol=1e-16)


@FAST
@given(unit_quat)
def test_matrix_quat_matrix_round_trip(q):
    R = matrix_from_quat(q)
    np.testing.assert_allclose(matrix_from_quat(quat_from_matrix(R)), R, atol=1e-12, rtol=0)
    assert_same_rotation(quat_from_matrix(R), q)


def test_quat_from_matrix_batched_shapes():
    rng = np.random.default_rng(7)
    q = random_quats(rng, 24).reshape(2, 3, 4, 4)
    out = quat_from_matrix(matrix_from_quat(q))
    assert out.shape == (2, 3, 4, 4)
    assert_same_rotation(out, q)
    assert quat_from_matrix(np.eye(3)).shape == (4,)


def test_quat_from_matrix_tolerates_rounding():
    R = np.round(matrix_from_quat(quat_from_axis_angle([1, 1, 1], 2.0)), 8)
    q = quat_from_matrix(R)
    np.testing.assert_allclose(np.linalg.norm(q), 1, atol=1e-15)
    assert_same_rotation(q, quat_from_axis_angle([1, 1, 1], 2.0), atol=1e-7)


def test_quat_from_matrix_does_not_mutate():
    R = matrix_from_quat(quat_from_axis_angle([0, 0, 1], -3.0))
    before = R.copy()
    quat_from_matrix(R)
    np.testing.assert_array_equal(R, before)


# --------------------------------------------------------------------------- slerp


def angle_between(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Rotation angle (rad, in [0, pi]) taking p to q."""
    return 2 * np.arccos(np.clip(np.abs(np.sum(p * q, axis=-1)), 0, 1))


def test_slerp_endpoints_and_midpoint():
    rng = np.random.default_rng(8)
    p, q = random_quats(rng, 100), random_quats(rng, 100)
    q = np.where(np.sum(p * q, axis=-1, keepdims=True) < 0, -q, q)
    np.testing.assert_allclose(quat_slerp(p, q, 0.0), p, atol=1e-14)
    np.testing.assert_allclose(quat_slerp(p, q, 1.0), q, atol=1e-14)
    mid = quat_slerp(p, q, 0.5)
    total = angle_between(p, q)
    np.testing.assert_allclose(angle_between(p, mid), total / 2, atol=1e-7)
    np.testing.assert_allclose(angle_between(mid, q), total / 2, atol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(mid, axis=-1), 1, atol=1e-15)


def test_slerp_about_one_axis_is_linear_in_angle():
    q0 = quat_from_axis_angle([0, 0, 1], 0.2)
    q1 = quat_from_axis_angle([0, 0, 1], 1.4)
    t = np.linspace(0, 1, 11)
    out = quat_slerp(q0, q1, t)
    assert out.shape == (11, 4)
    np.testing.assert_allclose(out, quat_from_axis_angle([0, 0, 1], 0.2 + 1.2 * t), atol=1e-15)


def test_slerp_takes_shortest_path():
    # 350 degrees about z written as a quaternion is the same as -10 degrees.
    p = ONE
    q = quat_from_axis_angle([0, 0, 1], np.deg2rad(350))
    assert np.dot(p, q) < 0
    mid = quat_slerp(p, q, 0.5)
    assert_same_rotation(mid, quat_from_axis_angle([0, 0, 1], np.deg2rad(-5)), atol=1e-15)
    assert_same_rotation(quat_slerp(p, q, 0.5), quat_slerp(p, -q, 0.5), atol=1e-15)
    t = np.linspace(0, 1, 21)
    assert np.all(angle_between(p, quat_slerp(p, q, t)) <= np.deg2rad(10) + 1e-12)


def test_slerp_nearly_parallel_falls_back_smoothly():
    p = quat_from_axis_angle([1, 0, 0], 0.3)
    for eps in (0.0, 1e-12, 1e-8, 1e-5):
        q = quat_from_axis_angle([1, 0, 0], 0.3 + eps)
        out = quat_slerp(p, q, np.array([0.0, 0.25, 1.0]))
        assert np.all(np.isfinite(out))
        np.testing.assert_allclose(out, quat_from_axis_angle([1, 0, 0], 0.3 + eps * np.array([0, 0.25, 1])), atol=1e-15)


def test_slerp_broadcasts_t():
    rng = np.random.default_rng(9)
    p, q = random_quats(rng, 3), random_quats(rng, 3)
    out = quat_slerp(p, q, np.linspace(0, 1, 5)[:, None])
    assert out.shape == (5, 3, 4)
    np.testing.assert_allclose(out[2, 1], quat_slerp(p[1], q[1], 0.5), atol=1e-15)


# --------------------------------------------------------------------------- checks


def test_check_quat_returns_float64_without_copying_or_mutating():
    q = np.array([1.0, 0, 0, 0])
    assert check_quat(q) is q
    assert check_quat([1, 0, 0, 0]).dtype == np.float64
    near = np.array([1 + UNIT_NORM_ATOL / 2, 0, 0, 0])
    np.testing.assert_array_equal(check_quat(near), near)


@pytest.mark.parametrize("bad_shape", [(3,), (4, 3), (), (2, 5)])
def test_check_quat_bad_shape_names_expected_and_actual(bad_shape):
    with pytest.raises(ValueError, match=r"expected shape \(\.\.\., 4\), got " + re.escape(str(bad_shape))):
        check_quat(np.ones(bad_shape))


def test_check_quat_bad_norm_and_nan():
    with pytest.raises(ValueError, match=r"expected unit norm.*got \|q\| = 2 at index \(1,\)"):
        check_quat([[1.0, 0, 0, 0], [0, 2.0, 0, 0]])
    with pytest.raises(ValueError, match="finite"):
        check_quat([np.nan, 0, 0, 1])
    check_quat([0.0, 2.0, 0, 0], unit=False)


def test_functions_reject_bad_input():
    with pytest.raises(ValueError, match=r"v: expected shape \(\.\.\., 3\), got \(4,\)"):
        quat_rotate(ONE, np.ones(4))
    with pytest.raises(ValueError, match="unit norm"):
        matrix_from_quat([1.0, 1.0, 0, 0])
    with pytest.raises(ValueError, match=r"p: expected shape"):
        quat_mul(np.ones(3), ONE)
    with pytest.raises(ValueError, match=r"expected shape \(\.\.\., 3, 3\), got \(4, 4\)"):
        quat_from_matrix(np.eye(4))
    with pytest.raises(ValueError, match="orthonormal"):
        quat_from_matrix(2 * np.eye(3))
    with pytest.raises(ValueError, match="reflection"):
        check_rotation_matrix(np.diag([1.0, 1, -1]))
    with pytest.raises(ValueError, match="finite"):
        quat_slerp(ONE, I, np.nan)
