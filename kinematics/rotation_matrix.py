"""Rotation matrices in batched ``(..., 3, 3)`` float64 form, to and from unit quaternions (w, x, y, z).

Conventions
-----------
Those of :mod:`kinematics.quat`, stated there once: right-handed frames, active rotations,
pre-multiplied column vectors (``v' = R @ v``, so ``R`` turns a vector and products compose
right to left), Hamilton product, quaternion order (w, x, y, z) scalar first, radians, metres.
MuJoCo's ``xmat`` is the same row-major matrix; SciPy's ``Rotation.as_matrix()`` too (only its
quaternions are (x, y, z, w)).

Every function broadcasts over leading dimensions: a matrix array has shape ``(..., 3, 3)``, a
quaternion array ``(..., 4)``. Public functions coerce to float64 and validate (shape, finite
values, orthonormal within ORTHONORMAL_ATOL, unit quaternions) and raise a ValueError that names
the expected and the actual value; their ``*_impl`` twins skip the checks for hot loops whose
inputs are already known good. No function mutates its inputs.
"""

from __future__ import annotations

import numpy as np

from kinematics.quat import _as_float_array, check_quat

__all__ = [
    "ORTHONORMAL_ATOL",
    "check_rotation_matrix",
    "matrix_from_quat",
    "matrix_from_quat_impl",
    "quat_from_matrix",
    "quat_from_matrix_impl",
]

#: How far ``R.T @ R`` may be from the identity (max abs entry) for ``R`` to count
#: as a rotation matrix: the same budget as kinematics.quat.UNIT_NORM_ATOL, for the same sources.
ORTHONORMAL_ATOL = 1e-6


# --------------------------------------------------------------------------- checks


def check_rotation_matrix(R, *, name: str = "R") -> np.ndarray:
    """Validate rotation matrices and return them as a float64 array.

    Parameters
    ----------
    R : array_like, (..., 3, 3) float
        Rotation matrices (active, acting on column vectors).
    name : str
        Name used in error messages.

    Returns
    -------
    R : (..., 3, 3) float64

    Raises
    ------
    ValueError
        If the shape is not ``(..., 3, 3)``, a value is not finite,
        ``max |R.T @ R - I| > ORTHONORMAL_ATOL``, or ``det(R) < 0`` (a reflection).
    """
    arr = _as_float_array(R, name, (3, 3))
    if arr.size:
        gram = np.einsum("...ki,...kj->...ij", arr, arr) - np.eye(3)
        err = np.max(np.abs(gram), axis=(-2, -1))
        if np.max(err) > ORTHONORMAL_ATOL:
            worst = tuple(int(i) for i in np.unravel_index(np.argmax(err), err.shape))
            raise ValueError(
                f"{name}: expected an orthonormal matrix (max |R.T R - I| <= {ORTHONORMAL_ATOL:g}),"
                f" got {float(err[worst]):.3g} at index {worst}"
            )
        det = np.linalg.det(arr)
        if np.min(det) < 0:
            worst = tuple(int(i) for i in np.unravel_index(np.argmin(det), det.shape))
            raise ValueError(
                f"{name}: expected a rotation (det = +1), got a reflection (det = {float(det[worst]):.6g})"
                f" at index {worst}"
            )
    return arr


# --------------------------------------------------------------------------- matrices


def matrix_from_quat_impl(q: np.ndarray) -> np.ndarray:
    """Rotation matrices without checks; see :func:`matrix_from_quat`."""
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    s = 2.0 / np.einsum("...i,...i->...", q, q)
    xs, ys, zs = x * s, y * s, z * s
    wx, wy, wz = w * xs, w * ys, w * zs
    xx, xy, xz = x * xs, x * ys, x * zs
    yy, yz, zz = y * ys, y * zs, z * zs
    R = np.empty(q.shape[:-1] + (3, 3))
    R[..., 0, 0] = 1.0 - (yy + zz)
    R[..., 0, 1] = xy - wz
    R[..., 0, 2] = xz + wy
    R[..., 1, 0] = xy + wz
    R[..., 1, 1] = 1.0 - (xx + zz)
    R[..., 1, 2] = yz - wx
    R[..., 2, 0] = xz - wy
    R[..., 2, 1] = yz + wx
    R[..., 2, 2] = 1.0 - (xx + yy)
    return R


def matrix_from_quat(q) -> np.ndarray:
    """Active rotation matrices of unit quaternions.

    Parameters
    ----------
    q : array_like, (..., 4) float
        Unit quaternions (w, x, y, z). ``q`` and ``-q`` give the same matrix.

    Returns
    -------
    R : (..., 3, 3) float64
        Rotation matrices acting on column vectors, ``v' = R @ v``. The formula is
        homogeneous (divides by ``|q|**2``), so rounding in ``|q|`` does not leak
        into ``R``'s orthonormality.
    """
    return matrix_from_quat_impl(check_quat(q))


def quat_from_matrix_impl(R: np.ndarray) -> np.ndarray:
    """Quaternions from rotation matrices without checks; see :func:`quat_from_matrix`."""
    r00, r01, r02 = R[..., 0, 0], R[..., 0, 1], R[..., 0, 2]
    r10, r11, r12 = R[..., 1, 0], R[..., 1, 1], R[..., 1, 2]
    r20, r21, r22 = R[..., 2, 0], R[..., 2, 1], R[..., 2, 2]
    # K = 4 q q^T for an exact rotation (Markley 2008, Shepperd 1978); rows w, x, y, z.
    k01 = r21 - r12
    k02 = r02 - r20
    k03 = r10 - r01
    k12 = r01 + r10
    k13 = r02 + r20
    k23 = r12 + r21
    K = np.stack(
        [
            np.stack([1.0 + r00 + r11 + r22, k01, k02, k03], axis=-1),
            np.stack([k01, 1.0 + r00 - r11 - r22, k12, k13], axis=-1),
            np.stack([k02, k12, 1.0 - r00 + r11 - r22, k23], axis=-1),
            np.stack([k03, k13, k23, 1.0 - r00 - r11 + r22], axis=-1),
        ],
        axis=-1,
    )
    # The column with the largest diagonal (4 q_k**2 >= 1/4 of 4) is proportional to q
    # with a factor bounded away from zero: no cancellation, no division by a tiny value.
    k = np.argmax(np.diagonal(K, axis1=-2, axis2=-1), axis=-1)
    q = np.take_along_axis(K, k[..., None, None], axis=-1)[..., 0]
    q /= np.sqrt(np.einsum("...i,...i->...", q, q))[..., None]
    # Canonical sign w >= 0. At exactly w == 0 (180 degrees) the chosen column makes the
    # largest of |x|, |y|, |z| positive.
    np.negative(q, out=q, where=q[..., :1] < 0.0)
    return q


def quat_from_matrix(R) -> np.ndarray:
    """Unit quaternions of rotation matrices, robust at every angle including 180 degrees.

    Shepperd's method in Markley's form ("Unit Quaternion from Rotation Matrix",
    J. Guidance, Control, and Dynamics 31(2), 2008): of the four candidate
    combinations of diagonal entries ``4w**2 = 1 + tr R``, ``4x**2 = 1 + 2 R00 - tr R``,
    ... each element uses the largest, then normalises. Vectorised: all four are
    formed and one is picked per element with ``argmax``; no Python loop over elements.

    Parameters
    ----------
    R : array_like, (..., 3, 3) float
        Rotation matrices (active, acting on column vectors), orthonormal within
        ORTHONORMAL_ATOL.

    Returns
    -------
    q : (..., 4) float64
        Unit quaternions (w, x, y, z) with canonical sign ``w >= 0``.

    Raises
    ------
    ValueError
        If ``R`` is not ``(..., 3, 3)``, not orthonormal within ORTHONORMAL_ATOL, or
        a reflection.
    """
    return quat_from_matrix_impl(check_rotation_matrix(R))
