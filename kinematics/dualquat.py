"""Unit dual quaternions for rigid transforms, in batched ``(..., 8)`` float64 form.

Conventions
-----------
Those of :mod:`kinematics.quat` (right-handed, active, pre-multiplied column vectors,
Hamilton product, radians, metres), plus:

- layout ``(..., 8)`` = (real w, x, y, z, dual w, x, y, z): ``dq = q_r + eps q_d``,
  ``eps**2 = 0``;
- as in the lecture notes (``seed/character-animation-and-skinning.txt``, "Dual
  Quaternions for Rigid Bodies", after Kavan et al., "Geometric Skinning with
  Approximate Dual Quaternion Blending", ACM TOG 27(4), 2008): ``q_r = r`` and
  ``q_d = 1/2 t r``, with ``r`` the unit rotation quaternion and ``t`` the pure
  quaternion ``(0, tx, ty, tz)``. The transform rotates first, then translates:
  ``v' = R v + t``, the same as the 4x4 matrix ``[[R, t], [0, 1]]``;
- composition like matrices: ``matrix_from_dq(dq_mul(a, b)) == matrix_from_dq(a) @ matrix_from_dq(b)``;
- a unit dual quaternion has ``|q_r| = 1`` and ``q_r . q_d = 0``. ``dq`` and ``-dq``
  (all eight numbers negated) are the same transform; :func:`dq_from_matrix` returns
  the one with ``q_r.w >= 0``.

Every function broadcasts over leading dimensions. The point and normal transforms
are what dual-quaternion skinning calls per vertex, over millions of vertices: they
work component-wise, in place, BLOCK_ROWS rows at a time (a Python loop over blocks,
never over elements), so their temporaries stay cache-sized.
Public functions validate (shape, finite, unit where needed) and raise ValueError
naming the expected and actual value; ``*_impl`` twins skip the checks.
"""

from __future__ import annotations

import numpy as np

from kinematics.quat import MIN_NORM, UNIT_NORM_ATOL, _as_float_array, check_quat, quat_mul_impl
from kinematics.rotation_matrix import (
    ORTHONORMAL_ATOL,
    check_rotation_matrix,
    matrix_from_quat_impl,
    quat_from_matrix_impl,
)

__all__ = [
    "DUAL_ORTHOGONAL_ATOL",
    "BLOCK_ROWS",
    "check_dq",
    "dq_from_rt",
    "dq_from_rt_impl",
    "dq_to_rt",
    "dq_to_rt_impl",
    "dq_from_matrix",
    "matrix_from_dq",
    "matrix_from_dq_impl",
    "dq_mul",
    "dq_mul_impl",
    "dq_conj",
    "dq_conj_impl",
    "dq_normalize",
    "dq_normalize_impl",
    "dq_transform_point",
    "dq_transform_point_impl",
    "dq_transform_normal",
    "dq_transform_normal_impl",
]

#: How far ``q_r . q_d`` may be from 0, relative to ``1 + |q_d|`` (``|q_d|`` is half the
#: translation in metres), for a dual quaternion to count as unit. The same budget as
#: UNIT_NORM_ATOL, for the same sources (rounded files, float32 buffers, long products).
DUAL_ORTHOGONAL_ATOL = UNIT_NORM_ATOL

#: Rows per block in the point and normal transforms: each of their ~20 float64
#: temporaries (128 KiB) then stays in L2 cache. At 2M vertices this measured ~3.5x
#: faster than one whole-array pass, and peak extra memory no longer grows with n.
BLOCK_ROWS = 16384


def check_dq(dq, *, unit: bool = True, name: str = "dq") -> np.ndarray:
    """Validate dual quaternions and return them as a float64 array.

    Parameters
    ----------
    dq : array_like, (..., 8) float
        Dual quaternions (real w, x, y, z, dual w, x, y, z).
    unit : bool
        Also require ``| |q_r| - 1 | <= UNIT_NORM_ATOL`` and
        ``|q_r . q_d| <= DUAL_ORTHOGONAL_ATOL * (1 + |q_d|)``.
    name : str
        Name used in error messages.

    Returns
    -------
    dq : (..., 8) float64
        The same values (the input itself when already float64); not normalised.

    Raises
    ------
    ValueError
        On a shape other than ``(..., 8)``, a non-finite value, or (with ``unit``) a
        real part off unit norm or a dual part not orthogonal to it. The message
        gives the expected and the actual value and points at :func:`dq_normalize`.
    """
    arr = _as_float_array(dq, name, (8,))
    if unit and arr.size:
        check_quat(arr[..., :4], name=f"{name} real part")
        qd = arr[..., 4:]
        dot = np.abs(np.einsum("...i,...i->...", arr[..., :4], qd))
        limit = DUAL_ORTHOGONAL_ATOL * (1.0 + np.sqrt(np.einsum("...i,...i->...", qd, qd)))
        excess = dot - limit
        if np.max(excess) > 0:
            worst = tuple(int(i) for i in np.unravel_index(np.argmax(excess), excess.shape))
            raise ValueError(
                f"{name}: expected a unit dual quaternion (|q_r . q_d| <= {DUAL_ORTHOGONAL_ATOL:g} * (1 + |q_d|)),"
                f" got q_r . q_d = {float(dot[worst]):.3g} at index {worst}; normalise it with dq_normalize()"
            )
    return arr


def _check_vectors(v, name: str) -> np.ndarray:
    return _as_float_array(v, name, (3,))


# --------------------------------------------------------------------------- rotation + translation


def dq_from_rt_impl(r: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Dual quaternions from rotation and translation without checks; see :func:`dq_from_rt`."""
    w, rx, ry, rz = r[..., 0], r[..., 1], r[..., 2], r[..., 3]
    tx, ty, tz = t[..., 0], t[..., 1], t[..., 2]
    out = np.empty(np.broadcast_shapes(r.shape[:-1], t.shape[:-1]) + (8,))
    out[..., :4] = r
    # q_d = 1/2 (0, t) r = 1/2 (-t . r_vec, w t + t x r_vec)
    out[..., 4] = -0.5 * (tx * rx + ty * ry + tz * rz)
    out[..., 5] = 0.5 * (w * tx + ty * rz - tz * ry)
    out[..., 6] = 0.5 * (w * ty + tz * rx - tx * rz)
    out[..., 7] = 0.5 * (w * tz + tx * ry - ty * rx)
    return out


def dq_from_rt(r, t) -> np.ndarray:
    """Unit dual quaternions of "rotate by ``r``, then translate by ``t``".

    ``q_r = r``, ``q_d = 1/2 t r`` with ``t`` the pure quaternion ``(0, tx, ty, tz)``.

    Parameters
    ----------
    r : array_like, (..., 4) float
        Unit rotation quaternions (w, x, y, z).
    t : array_like, (..., 3) float
        Translations in metres. Leading dimensions broadcast against ``r``'s.

    Returns
    -------
    dq : (..., 8) float64
        Unit dual quaternions (real w, x, y, z, dual w, x, y, z); the sign of ``r`` is kept.
    """
    return dq_from_rt_impl(check_quat(r, name="r"), _check_vectors(t, "t"))


def _translation(dq: np.ndarray) -> np.ndarray:
    """``t = vec(2 q_d q_r*) = 2 (w d_vec - d_w r_vec + r_vec x d_vec)`` over (..., 8) -> (..., 3)."""
    w, rx, ry, rz = dq[..., 0], dq[..., 1], dq[..., 2], dq[..., 3]
    dw, dx, dy, dz = dq[..., 4], dq[..., 5], dq[..., 6], dq[..., 7]
    t = np.empty(dq.shape[:-1] + (3,))
    t[..., 0] = w * dx - dw * rx + ry * dz - rz * dy
    t[..., 1] = w * dy - dw * ry + rz * dx - rx * dz
    t[..., 2] = w * dz - dw * rz + rx * dy - ry * dx
    t *= 2.0
    return t


def dq_to_rt_impl(dq: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rotation and translation without checks; see :func:`dq_to_rt`."""
    return dq[..., :4].copy(), _translation(dq)


def dq_to_rt(dq) -> tuple[np.ndarray, np.ndarray]:
    """Split unit dual quaternions into rotation and translation.

    Parameters
    ----------
    dq : array_like, (..., 8) float
        Unit dual quaternions (real w, x, y, z, dual w, x, y, z).

    Returns
    -------
    r : (..., 4) float64
        Unit rotation quaternions (w, x, y, z), ``q_r`` (a copy, sign as given).
    t : (..., 3) float64
        Translations in metres, the vector part of ``2 q_d q_r*``.
    """
    return dq_to_rt_impl(check_dq(dq))


# --------------------------------------------------------------------------- matrices


def _check_rigid(M) -> np.ndarray:
    M = _as_float_array(M, "M", (4, 4))
    if M.size:
        bottom = M[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])
        err = np.max(np.abs(bottom), axis=-1)
        if np.max(err) > ORTHONORMAL_ATOL:
            worst = tuple(int(i) for i in np.unravel_index(np.argmax(err), err.shape))
            raise ValueError(
                "M: expected a rigid transform with bottom row [0, 0, 0, 1],"
                f" got {M[worst][3].tolist()} at index {worst}"
            )
        check_rotation_matrix(M[..., :3, :3], name="M[..., :3, :3]")
    return M


def dq_from_matrix(M) -> np.ndarray:
    """Unit dual quaternions of rigid 4x4 transforms.

    Parameters
    ----------
    M : array_like, (..., 4, 4) float
        Rigid transforms ``[[R, t], [0, 0, 0, 1]]`` acting on homogeneous column
        vectors; ``R`` a rotation within ORTHONORMAL_ATOL, ``t`` in metres.

    Returns
    -------
    dq : (..., 8) float64
        Unit dual quaternions (real w, x, y, z, dual w, x, y, z) with ``q_r.w >= 0``.

    Raises
    ------
    ValueError
        If ``M`` is not ``(..., 4, 4)``, its bottom row is not ``[0, 0, 0, 1]``, or its
        upper-left block is not a rotation (scaled, sheared, reflected).
    """
    M = _check_rigid(M)
    return dq_from_rt_impl(quat_from_matrix_impl(M[..., :3, :3]), M[..., :3, 3])


def matrix_from_dq_impl(dq: np.ndarray) -> np.ndarray:
    """Rigid 4x4 transforms without checks; see :func:`matrix_from_dq`."""
    M = np.zeros(dq.shape[:-1] + (4, 4))
    M[..., :3, :3] = matrix_from_quat_impl(dq[..., :4])
    M[..., :3, 3] = _translation(dq)
    M[..., 3, 3] = 1.0
    return M


def matrix_from_dq(dq) -> np.ndarray:
    """Rigid 4x4 transforms of unit dual quaternions.

    Parameters
    ----------
    dq : array_like, (..., 8) float
        Unit dual quaternions (real w, x, y, z, dual w, x, y, z).

    Returns
    -------
    M : (..., 4, 4) float64
        ``[[R, t], [0, 0, 0, 1]]`` with ``R = matrix_from_quat(q_r)`` and
        ``t = vec(2 q_d q_r*)`` in metres. ``dq`` and ``-dq`` give the same matrix.
    """
    return matrix_from_dq_impl(check_dq(dq))


# --------------------------------------------------------------------------- algebra


def dq_mul_impl(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dual-quaternion product without checks; see :func:`dq_mul`."""
    ar, ad = a[..., :4], a[..., 4:]
    br, bd = b[..., :4], b[..., 4:]
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[..., :4] = quat_mul_impl(ar, br)
    out[..., 4:] = quat_mul_impl(ar, bd)
    out[..., 4:] += quat_mul_impl(ad, br)
    return out


def dq_mul(a, b) -> np.ndarray:
    """Dual-quaternion product ``a b = a_r b_r + eps (a_r b_d + a_d b_r)``: ``b`` first, then ``a``.

    ``matrix_from_dq(dq_mul(a, b)) == matrix_from_dq(a) @ matrix_from_dq(b)``, so
    ``bone2world = dq_mul(parent2world, bone2parent)``.

    Parameters
    ----------
    a, b : array_like, (..., 8) float
        Dual quaternions (real w, x, y, z, dual w, x, y, z); any norm. Leading
        dimensions broadcast.

    Returns
    -------
    ab : (..., 8) float64
        Dual quaternions; unit when both inputs are.
    """
    return dq_mul_impl(check_dq(a, unit=False, name="a"), check_dq(b, unit=False, name="b"))


def dq_conj_impl(dq: np.ndarray) -> np.ndarray:
    """Quaternion conjugate of both parts without checks; see :func:`dq_conj`."""
    out = -dq
    out[..., 0] = dq[..., 0]
    out[..., 4] = dq[..., 4]
    return out


def dq_conj(dq) -> np.ndarray:
    """Quaternion conjugate of both parts, ``q_r* + eps q_d*``.

    For a unit dual quaternion this is the inverse transform:
    ``dq_mul(dq, dq_conj(dq))`` is the identity ``(1, 0, 0, 0, 0, 0, 0, 0)`` and
    ``matrix_from_dq(dq_conj(dq)) == inv(matrix_from_dq(dq))``.

    Parameters
    ----------
    dq : array_like, (..., 8) float
        Dual quaternions (real w, x, y, z, dual w, x, y, z); any norm.

    Returns
    -------
    dq_conj : (..., 8) float64
        ``(w, -x, -y, -z, d_w, -d_x, -d_y, -d_z)``.
    """
    return dq_conj_impl(check_dq(dq, unit=False))


def dq_normalize_impl(dq: np.ndarray) -> np.ndarray:
    """Unit dual quaternions without checks; see :func:`dq_normalize`."""
    out = dq / np.sqrt(np.einsum("...i,...i->...", dq[..., :4], dq[..., :4]))[..., None]
    qr, qd = out[..., :4], out[..., 4:]
    qd -= np.einsum("...i,...i->...", qr, qd)[..., None] * qr
    return out


def dq_normalize(dq) -> np.ndarray:
    """Make dual quaternions unit: ``|q_r| = 1`` and ``q_r . q_d = 0``.

    Divides both parts by ``|q_r|``, then removes from ``q_d`` its component along
    ``q_r``. That component only feeds the scalar part of ``q_d q_r*``, so the
    translation ``vec(2 q_d q_r* / |q_r|**2)`` and the rotation are unchanged. This is
    the renormalisation after blending in dual-quaternion skinning.

    Parameters
    ----------
    dq : array_like, (..., 8) float
        Dual quaternions (real w, x, y, z, dual w, x, y, z), ``|q_r| >= MIN_NORM``.

    Returns
    -------
    dq_unit : (..., 8) float64
        Unit dual quaternions, same sign as the input.

    Raises
    ------
    ValueError
        If a real part has (near) zero norm: e.g. blending two opposite-sign
        quaternions with equal weights, which callers avoid by aligning signs first.
    """
    dq = check_dq(dq, unit=False)
    norm = np.sqrt(np.einsum("...i,...i->...", dq[..., :4], dq[..., :4]))
    if norm.size and np.min(norm) < MIN_NORM:
        worst = tuple(int(i) for i in np.unravel_index(np.argmin(norm), norm.shape))
        raise ValueError(
            f"dq: expected a nonzero real part (|q_r| >= {MIN_NORM:g}),"
            f" got |q_r| = {float(norm[worst]):g} at index {worst};"
            " align the signs of blended dual quaternions (q_r . q_r0 >= 0) before summing"
        )
    return dq_normalize_impl(dq)


# --------------------------------------------------------------------------- transforms


def _rotate_block(q: np.ndarray, v: np.ndarray, out: np.ndarray, translate: bool) -> None:
    """Write ``v + 2 r x (r x v + w v)`` (+ the translation when ``translate``) into ``out``.

    ``q`` is ``(..., 8)`` (or ``(..., 4)`` without ``translate``), ``v`` ``(..., 3)``,
    ``out`` ``(broadcast, 3)``. Components are copied out to contiguous rows first:
    strided reads of an interleaved ``(n, 8)`` array are what the arithmetic waits on.
    """
    Q = np.moveaxis(q[..., : 8 if translate else 4], -1, 0).copy()
    V = np.moveaxis(v, -1, 0).copy()
    w, rx, ry, rz = Q[0], Q[1], Q[2], Q[3]
    vx, vy, vz = V
    # c = r x v + w v. Each first product has the full broadcast shape, so the
    # in-place updates that follow are safe.
    cx = ry * vz
    cx -= rz * vy
    cx += w * vx
    cy = rz * vx
    cy -= rx * vz
    cy += w * vy
    cz = rx * vy
    cz -= ry * vx
    cz += w * vz
    if translate:
        # t/2 = w d_vec - d_w r_vec + r_vec x d_vec, at the dual quaternions' own shape
        # (once per bone when dq is one rigid transform, not once per vertex).
        dw, dx, dy, dz = Q[4], Q[5], Q[6], Q[7]
        half_t = (
            w * dx - dw * rx + (ry * dz - rz * dy),
            w * dy - dw * ry + (rz * dx - rx * dz),
            w * dz - dw * rz + (rx * dy - ry * dx),
        )
    rows = ((ry, rz, cz, cy, vx), (rz, rx, cx, cz, vy), (rx, ry, cy, cx, vz))
    for i, (ra, rb, ca, cb, v_i) in enumerate(rows):
        o = ra * ca  # (r x c)_i
        o -= rb * cb
        if translate:
            o += half_t[i]
        o *= 2.0
        o += v_i
        out[..., i] = o


def _transform_blocked(q: np.ndarray, v: np.ndarray, translate: bool) -> np.ndarray:
    """Apply :func:`_rotate_block` over the broadcast of ``q`` and ``v``, BLOCK_ROWS at a time.

    Blocks when each operand is either full-size or a single transform / vector (the
    skinning cases: per-vertex blended dq, or one bone's dq for many vertices); any
    other broadcast runs in one pass.
    """
    q_batch, v_batch = q.shape[:-1], v.shape[:-1]
    shape = np.broadcast_shapes(q_batch, v_batch)
    out = np.empty(shape + (3,))
    n = out.size // 3
    # Same size as the broadcast means only leading 1s were added: the flat row order agrees.
    q_full, v_full = q.size // q.shape[-1] == n, v.size // 3 == n
    if n > BLOCK_ROWS and (q_full or q.size == q.shape[-1]) and (v_full or v.size == 3):
        q2 = q.reshape(-1, q.shape[-1])
        v2 = v.reshape(-1, 3)
        out2 = out.reshape(n, 3)
        for start in range(0, n, BLOCK_ROWS):
            rows = slice(start, start + BLOCK_ROWS)
            _rotate_block(q2[rows] if q_full else q2, v2[rows] if v_full else v2, out2[rows], translate)
    else:
        _rotate_block(q, v, out, translate)
    return out


def dq_transform_point_impl(dq: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Transform points without checks; see :func:`dq_transform_point`."""
    return _transform_blocked(dq, v, translate=True)


def dq_transform_point(dq, v) -> np.ndarray:
    """Transform points by unit dual quaternions: rotate, then translate.

    Exactly the lecture notes' vertex formula, with ``r = vec(q_r)``, ``w = q_r.w``,
    ``d = q_d``::

        v' = v + 2 r x (r x v + w v) + 2 (w d_vec - d_w r + r x d_vec)

    Parameters
    ----------
    dq : array_like, (..., 8) float
        Unit dual quaternions (real w, x, y, z, dual w, x, y, z); e.g. ``(n_vertices, 8)``
        blended per vertex, or ``(8,)`` for one rigid transform.
    v : array_like, (..., 3) float
        Points in metres, e.g. ``(n_vertices, 3)``. Leading dimensions broadcast
        against ``dq``'s.

    Returns
    -------
    v_new : (..., 3) float64
        ``R @ v + t`` of ``matrix_from_dq(dq)``, shape ``broadcast(dq.shape[:-1], v.shape[:-1]) + (3,)``.
    """
    return dq_transform_point_impl(check_dq(dq), _check_vectors(v, "v"))


def dq_transform_normal_impl(dq: np.ndarray, n: np.ndarray) -> np.ndarray:
    """Transform normals without checks; see :func:`dq_transform_normal`."""
    return _transform_blocked(dq[..., :4], n, translate=False)


def dq_transform_normal(dq, n) -> np.ndarray:
    """Rotate normals (or any direction) by unit dual quaternions; translation ignored.

    The lecture notes' normal formula: ``n' = n + 2 r x (r x n + w n)``. Rigid
    transforms keep lengths and angles, so no inverse transpose is needed here.

    Parameters
    ----------
    dq : array_like, (..., 8) float
        Unit dual quaternions (real w, x, y, z, dual w, x, y, z).
    n : array_like, (..., 3) float
        Normals or directions. Leading dimensions broadcast against ``dq``'s.

    Returns
    -------
    n_new : (..., 3) float64
        ``R @ n`` of ``matrix_from_dq(dq)``; unit when ``n`` is.
    """
    return dq_transform_normal_impl(check_dq(dq), _check_vectors(n, "n"))
