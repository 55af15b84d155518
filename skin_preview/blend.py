"""The numpy route of skinning: per-bone skinning transforms, blended per block of vertices.

Data form
---------
- ``rest (B, 4, 4)``, ``posed (..., B, 4, 4)`` float64: rigid bone-local -> world matrices.
- per bone, the skinning transform ``S_j = M~_j M_j^-1`` as ``R (B, 3, 3)`` and ``t (B, 3)``
  (:func:`skinning_transforms`), then as ``bone_dq (B, 8)`` unit dual quaternions (real w, x, y, z,
  dual w, x, y, z) for DQS or ``(B, 12)`` row-major ``[R | t]`` entries for nearest and LBS.
- ``vertices (V, 3)``, ``normals (V, 3)`` float64 and ``idx (V, K)`` intp, ``w (V, K)`` float64
  influences, already checked (by :func:`skin_preview.skinning.skin`); results are written into
  caller-owned ``(V, 3)`` arrays.

The arithmetic that :func:`skin_preview.skinning.skin` runs without numba (or for ``"nearest"``) and
that :mod:`skin_preview.kernels` falls back to; the compiled kernels do the same operations in the
same order, per vertex. The methods and their formulas are in :mod:`skin_preview.skinning`.
Vectorised over vertices: a loop over the K influences and over blocks of SKIN_BLOCK_ROWS vertices,
so temporaries stay cache-sized.

The DQS inner part is two functions that a compiled kernel may replace one for one:
:func:`dqs_blend` ``(bone_dq (B, 8), idx (n, K), w (n, K)) -> (n, 8)`` and the transform
:func:`kinematics.dualquat.dq_transform_point_impl` (and ``dq_transform_normal_impl``).
"""

from __future__ import annotations

import numpy as np

from kinematics.dualquat import (
    BLOCK_ROWS,
    dq_from_rt_impl,
    dq_transform_normal_impl,
    dq_transform_point_impl,
)
from kinematics.quat import MIN_NORM
from kinematics.rotation_matrix import quat_from_matrix_impl

__all__ = [
    "DEGENERATE_NORMAL",
    "SKIN_BLOCK_ROWS",
    "dqs_blend",
    "heaviest",
    "lbs_blend",
    "skin_frame",
    "skin_frame_blended",
    "skinning_transforms",
]

#: Vertices per block. The same size as the dual-quaternion transforms' own blocks
#: (kinematics.dualquat.BLOCK_ROWS), so each block goes through them in one pass and its
#: ~20 float64 temporaries (128 KiB each) stay in L2 cache.
SKIN_BLOCK_ROWS = BLOCK_ROWS

#: An LBS normal whose inverse-transpose image is shorter than this, relative to its input
#: length, has no direction left: the blended 3x3 is singular there (LBS at a 180 degree
#: twist, where the shell pinches to its axis). It comes back as a zero vector rather than
#: rounding noise (~1e-16) blown up to unit length; any blend short of that collapse is
#: many orders of magnitude above it.
DEGENERATE_NORMAL = MIN_NORM


# --------------------------------------------------------------------------- transforms


def skinning_transforms(rest, posed) -> tuple[np.ndarray, np.ndarray]:
    """Per-bone skinning transforms ``S_j = M~_j M_j^-1``, split into rotation and translation.

    Parameters
    ----------
    rest : (B, 4, 4) float64
        Rigid rest-pose world matrices ``M_j`` (bone-local -> world).
    posed : (..., B, 4, 4) float64
        Rigid posed world matrices ``M~_j``.

    Returns
    -------
    R : (..., B, 3, 3) float64
        ``R~_j R_j^T``.
    t : (..., B, 3) float64
        ``t~_j - R~_j R_j^T t_j``, metres. ``S_j q = R q + t``.
    """
    Rr, tr = rest[:, :3, :3], rest[:, :3, 3]
    R = posed[..., :3, :3] @ np.swapaxes(Rr, -1, -2)
    t = posed[..., :3, 3] - np.einsum("...ij,...j->...i", R, tr)
    return R, t


def _affine_rows(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """(B, 3, 3), (B, 3) -> (12, B): row-major [R | t] entries as contiguous rows over bones."""
    A = np.concatenate([R, t[:, :, None]], axis=2)  # (B, 3, 4)
    return np.ascontiguousarray(A.reshape(-1, 12).T)


# --------------------------------------------------------------------------- blends


def dqs_blend(bone_dq: np.ndarray, idx: np.ndarray, w: np.ndarray) -> np.ndarray:
    """Blend the influences' dual quaternions per vertex and normalise (Kavan et al. 2008, Alg. 1).

    Parameters
    ----------
    bone_dq : (B, 8) float64
        Unit dual quaternions (real w, x, y, z, dual w, x, y, z) of the skinning transforms.
    idx : (n, K) intp
        Bone indices, in [0, B).
    w : (n, K) float64
        Weights >= 0, rows summing to 1.

    Returns
    -------
    dq : (n, 8) float64
        ``c = b / |b_r|`` with ``b = sum_k s_k w_k q_idx_k`` and ``s_k = +-1`` the sign that puts
        ``q_idx_k`` in the hemisphere of the heaviest influence's ``q`` (``q_r . q_r,heaviest >= 0``).
        Then ``|c_r| = 1``; ``c_r . c_d`` need not be 0, which the transform's translation term
        ``vec(2 c_d c_r*)`` ignores. ``|b_r| >= max_k w_k >= 1/K`` (the heaviest term is aligned
        with itself and every other term has a non-negative dot with it), so the division is safe.
    """
    n, K = idx.shape
    real = bone_dq[:, :4]
    # sign[a, b] = -1 where bone b's q lies in the other hemisphere from bone a's: (B, B), cheap.
    sign = np.where(real @ real.T < 0.0, -1.0, 1.0).ravel()
    idx_k, w_k = idx.T, w.T  # (K, n) views: one row per influence
    pivot = heaviest(idx, w) * bone_dq.shape[0]
    dq_rows = np.ascontiguousarray(bone_dq.T)  # (8, B); take() along axis 1 gives contiguous (8, n) rows
    acc = np.zeros((8, n))
    term = np.empty((8, n))
    for k in range(K):
        coef = w_k[k] * np.take(sign, pivot + idx_k[k])
        np.take(dq_rows, idx_k[k], axis=1, out=term)
        term *= coef
        acc += term
    inv = acc[0] * acc[0]
    inv += acc[1] * acc[1]
    inv += acc[2] * acc[2]
    inv += acc[3] * acc[3]
    np.sqrt(inv, out=inv)
    np.divide(1.0, inv, out=inv)
    acc *= inv
    return acc.T


def lbs_blend(affine_rows: np.ndarray, idx: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``sum_k w_k [R | t]_idx_k`` as (12, n) rows (row-major 3x4 entries), from (12, B) rows."""
    idx_k, w_k = idx.T, w.T
    acc = np.zeros((12, idx.shape[0]))
    term = np.empty_like(acc)
    for k in range(idx.shape[1]):
        np.take(affine_rows, idx_k[k], axis=1, out=term)
        term *= w_k[k]
        acc += term
    return acc


def heaviest(idx: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The bone of each vertex's heaviest influence (the first of equal ones): (n, K), (n, K) -> (n,)."""
    return np.take_along_axis(idx, np.argmax(w, axis=1)[:, None], axis=1)[:, 0]


# --------------------------------------------------------------------------- applying [R | t] rows


def _apply_affine(A: np.ndarray, v: np.ndarray, out: np.ndarray) -> None:
    """out (n, 3) = A v + t for A (12, n) rows [R | t] and v (n, 3)."""
    x, y, z = np.ascontiguousarray(v.T)
    for i in range(3):
        o = A[4 * i] * x
        o += A[4 * i + 1] * y
        o += A[4 * i + 2] * z
        o += A[4 * i + 3]
        out[:, i] = o


def _rotate_rows(A: np.ndarray, n: np.ndarray, out: np.ndarray) -> None:
    """out (n, 3) = R n for A (12, n) rows [R | t] of rigid transforms (inverse transpose = R)."""
    x, y, z = np.ascontiguousarray(n.T)
    for i in range(3):
        o = A[4 * i] * x
        o += A[4 * i + 1] * y
        o += A[4 * i + 2] * z
        out[:, i] = o


def _lbs_normals(A: np.ndarray, n: np.ndarray, out: np.ndarray) -> None:
    """out (n, 3) = A^-T n rescaled to |n|, for the blended 3x3 of A (12, n) rows.

    ``A^-T = cof(A) / det(A)``, whose rows are ``a1 x a2, a2 x a0, a0 x a1`` over ``det = a0 . (a1 x a2)``
    (``a_i`` the rows of A). Only the direction and the sign of ``det`` matter after renormalising.
    Where the image is shorter than DEGENERATE_NORMAL * |n| (singular blend) the normal is zero.
    """
    a = [(A[4 * i], A[4 * i + 1], A[4 * i + 2]) for i in range(3)]

    def cross(p, q):
        return (p[1] * q[2] - p[2] * q[1], p[2] * q[0] - p[0] * q[2], p[0] * q[1] - p[1] * q[0])

    x, y, z = np.ascontiguousarray(n.T)
    c0 = cross(a[1], a[2])
    rows = (c0, cross(a[2], a[0]), cross(a[0], a[1]))
    det = a[0][0] * c0[0] + a[0][1] * c0[1] + a[0][2] * c0[2]
    m = [r[0] * x + r[1] * y + r[2] * z for r in rows]
    length = np.sqrt(m[0] * m[0] + m[1] * m[1] + m[2] * m[2])
    n_len = np.sqrt(x * x + y * y + z * z)
    ok = length > DEGENERATE_NORMAL * n_len
    scale = np.where(ok, n_len / np.where(ok, length, 1.0), 0.0)
    scale *= np.where(det < 0.0, -1.0, 1.0)
    for i in range(3):
        out[:, i] = m[i] * scale


# --------------------------------------------------------------------------- one pose


def skin_frame(method, vertices, normals, idx, w, heaviest_bone, R, t, out_v, out_n) -> None:
    """Skin one pose: R (B, 3, 3), t (B, 3) skinning transforms; writes out_v (V, 3), out_n (V, 3).

    ``heaviest_bone (V,)`` (:func:`heaviest`) is needed for "nearest" only.
    """
    if method == "dqs":
        per_bone = dq_from_rt_impl(quat_from_matrix_impl(R), t)
    else:
        per_bone = _affine_rows(R, t).T
    skin_frame_blended(method, per_bone, vertices, normals, idx, w, out_v, out_n, heaviest_bone)


def skin_frame_blended(method, per_bone, vertices, normals, idx, w, out_v, out_n, heaviest_bone=None) -> None:
    """Skin one pose from per-bone data: bone_dq (B, 8) for "dqs", else [R | t] rows (B, 12).

    The numpy route of :func:`skin_frame`, and the fallback of skin_preview.kernels without
    numba. Writes out_v (V, 3) and out_n (V, 3) (None without normals).
    """
    V = vertices.shape[0]
    if method == "dqs":
        bone_dq = per_bone
    else:
        rows = np.ascontiguousarray(per_bone.T)  # (12, B)
    for start in range(0, V, SKIN_BLOCK_ROWS):
        blk = slice(start, min(start + SKIN_BLOCK_ROWS, V))
        if method == "dqs":
            dq = dqs_blend(bone_dq, idx[blk], w[blk])
            out_v[blk] = dq_transform_point_impl(dq, vertices[blk])
            if normals is not None:
                out_n[blk] = dq_transform_normal_impl(dq, normals[blk])
        elif method == "lbs":
            A = lbs_blend(rows, idx[blk], w[blk])
            _apply_affine(A, vertices[blk], out_v[blk])
            if normals is not None:
                _lbs_normals(A, normals[blk], out_n[blk])
        else:  # nearest
            A = np.take(rows, heaviest_bone[blk], axis=1)
            _apply_affine(A, vertices[blk], out_v[blk])
            if normals is not None:
                _rotate_rows(A, normals[blk], out_n[blk])
