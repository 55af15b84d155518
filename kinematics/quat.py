"""Unit quaternions in batched ``(..., 4)`` float64 form, order (w, x, y, z).

Conventions
-----------
Stated once here and repeated in every docstring (pytransform3d,
``doc/source/user_guide/transformation_ambiguities.rst``):

- right-handed coordinate frames;
- active rotations: a quaternion turns a vector, it does not re-express it in
  another frame;
- pre-multiplied column vectors: ``v' = R @ v``; rotations compose right to left,
  ``matrix_from_quat(quat_mul(p, q)) == matrix_from_quat(p) @ matrix_from_quat(q)``
  (apply ``q`` first, then ``p``);
- Hamilton product: ``i*j = k``, ``i*j*k = -1`` (not the JPL / Shuster product);
- order (w, x, y, z), scalar first;
- angles in radians, lengths in metres.

Neighbours' orders: MuJoCo stores (w, x, y, z) like us; SciPy's
``scipy.spatial.transform.Rotation.from_quat`` / ``as_quat`` use (x, y, z, w) by
default. Convert with :func:`quat_wxyz_from_xyzw` and :func:`quat_xyzw_from_wxyz`.

Every function broadcasts over leading dimensions: a quaternion array has shape
``(..., 4)``, a vector array ``(..., 3)``, a rotation matrix array ``(..., 3, 3)``.
Public functions coerce to float64 and validate (shape, finite values, unit norm
where the maths needs it) and raise a ValueError that names the expected and the
actual value. Their ``*_impl`` twins skip all checks for hot loops whose inputs
are already known good. No function mutates its inputs.

Rotation matrices and the conversions between them and quaternions
(``matrix_from_quat``, ``quat_from_matrix``, ``check_rotation_matrix``) live in
:mod:`kinematics.rotation_matrix`, under these same conventions.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "UNIT_NORM_ATOL",
    "MIN_NORM",
    "SLERP_NLERP_ANGLE",
    "check_quat",
    "quat_mul",
    "quat_mul_impl",
    "quat_conj",
    "quat_conj_impl",
    "quat_normalize",
    "quat_rotate",
    "quat_rotate_impl",
    "quat_from_axis_angle",
    "quat_slerp",
    "quat_slerp_impl",
    "quat_wxyz_from_xyzw",
    "quat_xyzw_from_wxyz",
]

# Tolerances, each with its reason (trimesh ``constants.py`` style).

#: How far ``|q|`` may be from 1 for ``q`` to count as a unit quaternion. Quaternions
#: typed into a rig file with six decimals, read from a float32 MuJoCo buffer
#: (eps 1.2e-7) or chained over thousands of float64 products stay well inside it;
#: a quaternion further off is a mistake, refused rather than silently renormalised.
UNIT_NORM_ATOL = 1e-6

#: Norms below this are treated as zero (no direction to normalise to). Far below
#: any physical axis or quaternion a puppeteer writes, far above float64 underflow.
MIN_NORM = 1e-12

#: Below this angle (rad) between two quaternions on the 4-sphere, slerp falls back
#: to normalised lerp. There the two differ by O(angle**3) ~ 1e-18, under float64
#: resolution, while sin(angle) in slerp's denominator heads to zero.
SLERP_NLERP_ANGLE = 1e-6


# --------------------------------------------------------------------------- checks


def _as_float_array(a, name: str, tail: tuple[int, ...]) -> np.ndarray:
    """Coerce ``a`` to float64 and check that its trailing shape is ``tail`` and values finite."""
    arr = np.asarray(a, dtype=np.float64)
    n = len(tail)
    if arr.ndim < n or arr.shape[arr.ndim - n :] != tail:
        expected = "(..., " + ", ".join(str(s) for s in tail) + ")"
        raise ValueError(f"{name}: expected shape {expected}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ValueError(f"{name}: expected finite values, got {arr[bad]} at index {bad}")
    return arr


def _check_unit(q: np.ndarray, name: str, atol: float) -> None:
    """Raise ValueError unless every ``(..., 4)`` row of ``q`` has norm 1 within ``atol``."""
    err = np.abs(np.sqrt(np.einsum("...i,...i->...", q, q)) - 1.0)
    if err.size and np.max(err) > atol:
        worst = np.unravel_index(np.argmax(err), err.shape)
        norm = float(np.linalg.norm(q[worst]))
        raise ValueError(
            f"{name}: expected unit norm (|1 - |q|| <= {atol:g}), got |q| = {norm:.9g}"
            f" at index {tuple(int(i) for i in worst)}; normalise it with quat_normalize()"
        )


def check_quat(q, *, unit: bool = True, name: str = "q") -> np.ndarray:
    """Validate quaternions and return them as a float64 array.

    Parameters
    ----------
    q : array_like, (..., 4) float
        Quaternions (w, x, y, z).
    unit : bool
        Also require ``| |q| - 1 | <= UNIT_NORM_ATOL`` for every quaternion.
    name : str
        Name used in error messages.

    Returns
    -------
    q : (..., 4) float64
        The same values; the input itself when it already is a float64 array.
        Not normalised: a near-unit input comes back as given.

    Raises
    ------
    ValueError
        If the shape is not ``(..., 4)``, a value is not finite, or (with ``unit``)
        a norm is off by more than UNIT_NORM_ATOL. The message gives the expected
        and the actual shape or norm.
    """
    arr = _as_float_array(q, name, (4,))
    if unit:
        _check_unit(arr, name, UNIT_NORM_ATOL)
    return arr


def _check_vectors(v, name: str = "v") -> np.ndarray:
    return _as_float_array(v, name, (3,))


# --------------------------------------------------------------------------- algebra


def quat_mul_impl(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product ``p * q`` without checks; see :func:`quat_mul`."""
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(np.broadcast_shapes(p.shape, q.shape))
    out[..., 0] = pw * qw - px * qx - py * qy - pz * qz
    out[..., 1] = pw * qx + px * qw + py * qz - pz * qy
    out[..., 2] = pw * qy - px * qz + py * qw + pz * qx
    out[..., 3] = pw * qz + px * qy - py * qx + pz * qw
    return out


def quat_mul(p, q) -> np.ndarray:
    """Hamilton product ``p * q``: the rotation ``q`` followed by ``p``.

    ``<pw, pv><qw, qv> = <pw qw - pv.qv, pw qv + qw pv + pv x qv>``, so that
    ``matrix_from_quat(quat_mul(p, q)) == matrix_from_quat(p) @ matrix_from_quat(q)``.

    Parameters
    ----------
    p, q : array_like, (..., 4) float
        Quaternions (w, x, y, z); any norm. Leading dimensions broadcast.

    Returns
    -------
    pq : (..., 4) float64
        Quaternion (w, x, y, z); unit when both inputs are.
    """
    return quat_mul_impl(check_quat(p, unit=False, name="p"), check_quat(q, unit=False, name="q"))


def quat_conj_impl(q: np.ndarray) -> np.ndarray:
    """Conjugate without checks; see :func:`quat_conj`."""
    out = -q
    out[..., 0] = q[..., 0]
    return out


def quat_conj(q) -> np.ndarray:
    """Quaternion conjugate ``(w, -x, -y, -z)``; the inverse rotation of a unit quaternion.

    Parameters
    ----------
    q : array_like, (..., 4) float
        Quaternions (w, x, y, z); any norm.

    Returns
    -------
    q_conj : (..., 4) float64
        Quaternions (w, x, y, z).
    """
    return quat_conj_impl(check_quat(q, unit=False))


def quat_normalize(q) -> np.ndarray:
    """Scale quaternions to unit norm.

    Parameters
    ----------
    q : array_like, (..., 4) float
        Quaternions (w, x, y, z), each of norm at least MIN_NORM.

    Returns
    -------
    q_unit : (..., 4) float64
        Unit quaternions (w, x, y, z), same sign as the input.

    Raises
    ------
    ValueError
        If a quaternion has (near) zero norm, so no direction to keep.
    """
    q = check_quat(q, unit=False)
    norm = np.sqrt(np.einsum("...i,...i->...", q, q))
    if norm.size and np.min(norm) < MIN_NORM:
        worst = tuple(int(i) for i in np.unravel_index(np.argmin(norm), norm.shape))
        raise ValueError(
            f"q: expected a nonzero quaternion (|q| >= {MIN_NORM:g}), got |q| = {norm[worst]:g} at index {worst}"
        )
    return q / norm[..., None]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Cross product over the last axis of two broadcastable (..., 3) arrays."""
    ax, ay, az = a[..., 0], a[..., 1], a[..., 2]
    bx, by, bz = b[..., 0], b[..., 1], b[..., 2]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., 0] = ay * bz - az * by
    out[..., 1] = az * bx - ax * bz
    out[..., 2] = ax * by - ay * bx
    return out


def quat_rotate_impl(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Rotate vectors without checks; see :func:`quat_rotate`."""
    w = q[..., :1]
    r = q[..., 1:]
    c = _cross(r, v)
    c += w * v  # r x v + w v
    out = _cross(r, c)
    out *= 2.0
    out += v
    return out


def quat_rotate(q, v) -> np.ndarray:
    """Rotate vectors by unit quaternions: ``v' = q v q*``.

    Computed as ``v' = v + 2 r x (r x v + w v)`` with ``r = (x, y, z)``, the normal
    formula of the lecture notes' dual-quaternion section.

    Parameters
    ----------
    q : array_like, (..., 4) float
        Unit quaternions (w, x, y, z).
    v : array_like, (..., 3) float
        Vectors, e.g. metres. Leading dimensions broadcast against ``q``'s.

    Returns
    -------
    v_rot : (..., 3) float64
        ``matrix_from_quat(q) @ v`` for each broadcast pair.
    """
    return quat_rotate_impl(check_quat(q), _check_vectors(v))


def quat_from_axis_angle(axis, angle) -> np.ndarray:
    """Unit quaternions for rotations by ``angle`` about ``axis`` (right-hand rule).

    Parameters
    ----------
    axis : array_like, (..., 3) float
        Rotation axes, any nonzero length (normalised here).
    angle : array_like, (...) float
        Angles in radians; counter-clockwise looking down the axis. Broadcasts
        against ``axis``'s leading dimensions.

    Returns
    -------
    q : (..., 4) float64
        Unit quaternions (w, x, y, z) = (cos(angle/2), sin(angle/2) * axis_unit).

    Raises
    ------
    ValueError
        If an axis is shorter than MIN_NORM or the shapes are wrong.
    """
    axis = _check_vectors(axis, "axis")
    angle = np.asarray(angle, dtype=np.float64)
    if not np.all(np.isfinite(angle)):
        raise ValueError(f"angle: expected finite values, got {angle}")
    norm = np.sqrt(np.einsum("...i,...i->...", axis, axis))
    if norm.size and np.min(norm) < MIN_NORM:
        worst = tuple(int(i) for i in np.unravel_index(np.argmin(norm), norm.shape))
        raise ValueError(f"axis: expected a nonzero axis (|axis| >= {MIN_NORM:g}), got {axis[worst]} at index {worst}")
    half = 0.5 * angle
    shape = np.broadcast_shapes(axis.shape[:-1], half.shape)
    out = np.empty(shape + (4,))
    out[..., 0] = np.cos(half)
    out[..., 1:] = np.sin(half)[..., None] * (axis / norm[..., None])
    return out


# --------------------------------------------------------------------------- interpolation


def quat_slerp_impl(p: np.ndarray, q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Spherical linear interpolation without checks; see :func:`quat_slerp`."""
    t = t[..., None]
    dot = np.einsum("...i,...i->...", p, q)[..., None]
    q = np.where(dot < 0.0, -q, q)  # shortest path: the nearer of q and -q
    # Angle between p and q on the 4-sphere, accurate near 0 (Kahan), unlike arccos(dot).
    theta = 2.0 * np.arctan2(
        np.linalg.norm(p - q, axis=-1, keepdims=True), np.linalg.norm(p + q, axis=-1, keepdims=True)
    )
    small = theta < SLERP_NLERP_ANGLE
    sin_theta = np.where(small, 1.0, np.sin(theta))
    s0 = np.where(small, 1.0 - t, np.sin((1.0 - t) * theta) / sin_theta)
    s1 = np.where(small, t, np.sin(t * theta) / sin_theta)
    out = s0 * p + s1 * q
    out /= np.sqrt(np.einsum("...i,...i->...", out, out))[..., None]
    return out


def quat_slerp(p, q, t) -> np.ndarray:
    """Spherical linear interpolation from ``p`` (t = 0) to ``q`` (t = 1), shortest path.

    When ``p . q < 0`` the path goes to ``-q`` instead (the same rotation), so the
    interpolated rotation turns by at most 180 degrees. Constant angular speed in ``t``.
    When ``p`` and ``q`` are nearly parallel (angle below SLERP_NLERP_ANGLE) it is
    normalised linear interpolation, equal to slerp there to float64 resolution.

    Parameters
    ----------
    p, q : array_like, (..., 4) float
        Unit quaternions (w, x, y, z). Leading dimensions broadcast.
    t : array_like, (...) float
        Interpolation parameters, broadcast against the quaternions' leading
        dimensions (a scalar, or e.g. shape ``(T,)`` with ``p``, ``q`` of shape ``(4,)``).
        Values outside [0, 1] extrapolate along the same great circle.

    Returns
    -------
    r : (..., 4) float64
        Unit quaternions (w, x, y, z), shape ``broadcast(p.shape[:-1], q.shape[:-1], t.shape) + (4,)``.
        At ``t = 0`` it is ``p``; at ``t = 1`` it is ``q`` or ``-q``.
    """
    t = np.asarray(t, dtype=np.float64)
    if not np.all(np.isfinite(t)):
        raise ValueError(f"t: expected finite values, got {t}")
    return quat_slerp_impl(check_quat(p, name="p"), check_quat(q, name="q"), t)


# --------------------------------------------------------------------------- orders


def quat_wxyz_from_xyzw(q_xyzw) -> np.ndarray:
    """Reorder scalar-last quaternions (SciPy) to scalar-first (ours, MuJoCo).

    Parameters
    ----------
    q_xyzw : array_like, (..., 4) float
        Quaternions (x, y, z, w).

    Returns
    -------
    q_wxyz : (..., 4) float64
        The same quaternions (w, x, y, z), a new array.
    """
    q = check_quat(q_xyzw, unit=False, name="q_xyzw")
    return np.concatenate([q[..., 3:], q[..., :3]], axis=-1)


def quat_xyzw_from_wxyz(q_wxyz) -> np.ndarray:
    """Reorder scalar-first quaternions (ours, MuJoCo) to scalar-last (SciPy).

    Parameters
    ----------
    q_wxyz : array_like, (..., 4) float
        Quaternions (w, x, y, z).

    Returns
    -------
    q_xyzw : (..., 4) float64
        The same quaternions (x, y, z, w), a new array.
    """
    q = check_quat(q_wxyz, unit=False, name="q_wxyz")
    return np.concatenate([q[..., 1:], q[..., :1]], axis=-1)
