"""Skinning: deform a shell mesh by its bones' motion, in plain ``(n_vertices, 3)`` float64 arrays.

Data form
---------
- ``vertices (V, 3)`` float64, world coordinates of the shell in the rest pose, metres.
- ``bone_indices (V, K)`` int and ``bone_weights (V, K)`` float: each vertex's K influences
  (bones and weights, zero-weight padding allowed); rows are renormalised to sum to one.
- ``rest (B, 4, 4)`` and ``posed (B, 4, 4)`` or ``(F, B, 4, 4)``: rigid bone-local -> world
  matrices from :meth:`kinematics.Rig.forward` (``Rig.rest()`` for ``rest``).

Every method starts from the lecture notes' (``seed/character-animation-and-skinning.txt``)
per-bone skinning transform ``S_j = M~_j M_j^-1``: ``M_j`` maps bone j's undeformed local frame
to the world (it does not move a point); ``S_j`` carries a rest-pose world point along with the
bone. Methods:

``"nearest"``
    Nearest-bone skinning ``q~ = M~_j M_j^-1 q`` with ``j`` the vertex's heaviest influence
    (the first of equal ones). Normals are rotated by ``S_j``.
``"lbs"``
    Linear-blend skinning ``q~ = sum_j w_j M~_j M_j^-1 q``. Normals by the inverse transpose of
    the blended 3x3 ``A = sum_j w_j R_j``, renormalised (to the input normal's length). Shows the
    arm-twist ("candy wrapper") collapse: a blend of rigid motions is not rigid.
``"dqs"``
    Dual-quaternion skinning, after L. Kavan, S. Collins, J. Zara, C. O'Sullivan, "Geometric
    Skinning with Approximate Dual Quaternion Blending", ACM Transactions on Graphics 27(4),
    2008 (and their I3D 2007 paper "Skinning with Dual Quaternions"): each ``S_j`` as a unit
    dual quaternion ``q_j``; antipodality handled by flipping every ``q_j`` into the hemisphere
    of the vertex's heaviest bone (``q_j -> -q_j`` where the real parts' dot is negative); the
    weighted sum ``b = sum_j w_j q_j`` is normalised, ``c = b / |b_r|`` (Kavan's Algorithm 1);
    then the lecture notes' vertex and normal formulas, with ``r = vec(c_r)``, ``w = c_r.w``,
    ``d = c_d``::

        v' = v + 2 r x (r x v + w v) + 2 (w d_vec - d_w r + r x d_vec)
        n' = n + 2 r x (r x n + w n)

    A blend of unit dual quaternions is again a rigid motion, so the shell keeps its volume
    where LBS collapses.

Frames: ``posed (F, B, 4, 4)`` skins F poses of the same shell in one call; results gain a
leading F axis. Vectorised over vertices (never a Python loop over them): a loop over the K
influences and over blocks of SKIN_BLOCK_ROWS vertices, so temporaries stay cache-sized.

The DQS inner part is two functions that a compiled kernel may replace one for one:
:func:`_dqs_blend` ``(bone_dq (B, 8), idx (n, K), w (n, K)) -> (n, 8)`` and the transform
:func:`kinematics.dualquat.dq_transform_point_impl` (and ``dq_transform_normal_impl``).

Backends: where numba imports, ``"lbs"`` and ``"dqs"`` run on the compiled kernels of
:mod:`skin_preview.kernels`: one pass per vertex that blends, transforms and checks, the same
arithmetic as this numpy route (equal to it within 1e-12), ~5-12x faster on one thread, and
up to ~2x more on two. Whatever fails a check there is looked at again by the numpy route,
whose ValueError names it. ``backend="numpy"`` forces the numpy route, which is also what runs
without numba and for ``"nearest"``.
"""

from __future__ import annotations

import numpy as np

from kinematics.dualquat import (
    BLOCK_ROWS,
    dq_from_rt_impl,
    dq_transform_normal_impl,
    dq_transform_point_impl,
)
from kinematics.quat import MIN_NORM, ORTHONORMAL_ATOL, check_rotation_matrix, quat_from_matrix_impl

from skin_preview import kernels

__all__ = [
    "BACKENDS",
    "DEGENERATE_NORMAL",
    "METHODS",
    "SKIN_BLOCK_ROWS",
    "WEIGHT_SUM_ATOL",
    "ZERO_WEIGHT_SUM",
    "skin",
    "skinning_transforms",
]

METHODS = ("nearest", "lbs", "dqs")

#: ``"auto"``: the numba kernels where numba imports (kernels.HAVE_NUMBA), else numpy.
BACKENDS = ("auto", "numpy", "numba")

#: Vertices per block. The same size as the dual-quaternion transforms' own blocks
#: (kinematics.dualquat.BLOCK_ROWS), so each block goes through them in one pass and its
#: ~20 float64 temporaries (128 KiB each) stay in L2 cache.
SKIN_BLOCK_ROWS = BLOCK_ROWS

#: A vertex whose influence weights sum to less than this has no bone to follow: weights are
#: in [0, 1] (painted, or from skin_preview.weights), so such a row is all zeros up to
#: rounding, and dividing by it would blow rounding noise up by 1e12 or more.
ZERO_WEIGHT_SUM = 1e-12

#: Rows whose weights sum to 1 within this are used as given; others are divided by their
#: sum. Summing K <= 100 float64 weights that were normalised in float64 leaves an error
#: ~K * 1.1e-16, far inside it; weights normalised in float32 (a file, a GPU) are off by
#: ~1e-7 and get renormalised, which is what they need.
WEIGHT_SUM_ATOL = 1e-12

#: An LBS normal whose inverse-transpose image is shorter than this, relative to its input
#: length, has no direction left: the blended 3x3 is singular there (LBS at a 180 degree
#: twist, where the shell pinches to its axis). It comes back as a zero vector rather than
#: rounding noise (~1e-16) blown up to unit length; any blend short of that collapse is
#: many orders of magnitude above it.
DEGENERATE_NORMAL = MIN_NORM


# --------------------------------------------------------------------------- checks


def _float_array(a, name: str, shape_text: str, ndim: int) -> np.ndarray:
    arr = np.asarray(a, dtype=np.float64)
    if arr.ndim != ndim:
        raise ValueError(f"{name}: expected shape {shape_text}, got {arr.shape}")
    # One summing pass: NaN and inf propagate into the sum. Only a non-finite sum needs the
    # element-wise look (which also tells a mere overflow of huge finite values apart).
    with np.errstate(over="ignore", invalid="ignore"):
        total = np.sum(arr)
    if not np.isfinite(total) and not np.all(np.isfinite(arr)):
        bad = tuple(int(i) for i in np.argwhere(~np.isfinite(arr))[0])
        raise ValueError(f"{name}: expected finite values, got {arr[bad]} at index {bad}")
    return arr


def _check_rigid(M: np.ndarray, name: str) -> None:
    if M.size == 0:
        return
    bottom = np.max(np.abs(M[..., 3, :] - np.array([0.0, 0.0, 0.0, 1.0])), axis=-1)
    if np.max(bottom) > ORTHONORMAL_ATOL:
        worst = tuple(int(i) for i in np.unravel_index(np.argmax(bottom), bottom.shape))
        raise ValueError(
            f"{name}: expected rigid transforms with bottom row [0, 0, 0, 1], got {M[worst][3].tolist()}"
            f" at index {worst}; pass world matrices from Rig.forward()"
        )
    check_rotation_matrix(M[..., :3, :3], name=f"{name}[..., :3, :3]")


def _check_indices(bone_indices, n_vertices: int, n_bones: int) -> np.ndarray:
    idx = np.asarray(bone_indices)
    if idx.ndim != 2 or idx.shape[0] != n_vertices or idx.shape[1] < 1:
        raise ValueError(f"bone_indices: expected shape (V, K) = ({n_vertices}, K >= 1), got {idx.shape}")
    if idx.dtype.kind not in "iu":
        if idx.dtype.kind != "f" or not np.all(np.isfinite(idx)) or np.any(idx != np.round(idx)):
            raise ValueError(f"bone_indices: expected integer bone indices, got dtype {idx.dtype}")
    idx = idx.astype(np.intp, copy=False)
    if idx.size and (int(idx.min()) < 0 or int(idx.max()) >= n_bones):
        bad = (idx < 0) | (idx >= n_bones)
        v, k = (int(i) for i in np.argwhere(bad)[0])
        raise ValueError(
            f"bone_indices: expected indices in [0, {n_bones}) for B = {n_bones} bones, got"
            f" {int(idx[v, k])} at vertex {v} (influence {k}); {int(np.count_nonzero(np.any(bad, axis=1)))}"
            " vertices have an index out of range"
        )
    return idx


def _check_weights(bone_weights, shape: tuple[int, int]) -> np.ndarray:
    w = np.asarray(bone_weights, dtype=np.float64)
    if w.shape != shape:
        raise ValueError(f"bone_weights: expected shape (V, K) = {shape} like bone_indices, got {w.shape}")
    if w.size == 0:
        return w.copy()
    # Row sums as a matrix-vector product: several times faster than sum(axis=1) over a
    # short axis. A NaN or inf in a row makes its sum non-finite: also the finiteness check.
    total = w @ np.ones(shape[1])
    if not np.all(np.isfinite(total)):
        v, k = (int(i) for i in np.argwhere(~np.isfinite(w))[0])
        raise ValueError(f"bone_weights: expected finite values, got {w[v, k]} at vertex {v} (influence {k})")
    if np.min(w) < 0.0:
        v, k = (int(i) for i in np.argwhere(w < 0.0)[0])
        raise ValueError(f"bone_weights: expected weights >= 0, got {w[v, k]} at vertex {v} (influence {k})")
    empty = total < ZERO_WEIGHT_SUM
    if np.any(empty):
        raise ValueError(
            f"bone_weights: {int(np.count_nonzero(empty))} of {shape[0]} vertices have weights summing to 0"
            f" (first: vertex {int(np.argmax(empty))}); give every vertex at least one bone"
        )
    if np.max(np.abs(total - 1.0)) <= WEIGHT_SUM_ATOL:
        return w  # read only from here on: the input is never written to
    np.divide(1.0, total, out=total)
    return w * total[:, None]  # a new array: renormalised rows, the input untouched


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


def _dqs_blend(bone_dq: np.ndarray, idx: np.ndarray, w: np.ndarray) -> np.ndarray:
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
    heaviest = _heaviest(idx, w)
    pivot = heaviest * bone_dq.shape[0]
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


def _lbs_blend(affine_rows: np.ndarray, idx: np.ndarray, w: np.ndarray) -> np.ndarray:
    """``sum_k w_k [R | t]_idx_k`` as (12, n) rows (row-major 3x4 entries), from (12, B) rows."""
    idx_k, w_k = idx.T, w.T
    acc = np.zeros((12, idx.shape[0]))
    term = np.empty_like(acc)
    for k in range(idx.shape[1]):
        np.take(affine_rows, idx_k[k], axis=1, out=term)
        term *= w_k[k]
        acc += term
    return acc


def _heaviest(idx: np.ndarray, w: np.ndarray) -> np.ndarray:
    """The bone of each vertex's heaviest influence (the first of equal ones): (n, K), (n, K) -> (n,)."""
    return np.take_along_axis(idx, np.argmax(w, axis=1)[:, None], axis=1)[:, 0]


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


# --------------------------------------------------------------------------- skinning


def _skin_compiled(vertices, bone_indices, bone_weights, rest, posed, method, normals, threads):
    """``skin()`` on the numba kernels for "lbs" and "dqs"; None where the numpy route must look.

    That is: an input of another shape or kind than the kernels take (the numpy route then
    raises the ValueError that names it), an empty shell, or a value that fails the kernels'
    checks (kernels.InvalidInput: the numpy route finds it again and names it). No BLAS call
    on this route (kernels, "OpenBLAS pitfall").
    """
    try:
        vertices = np.asarray(vertices, dtype=np.float64)
        rest = np.asarray(rest, dtype=np.float64)
        posed = np.asarray(posed, dtype=np.float64)
        idx = np.asarray(bone_indices)
        w = np.asarray(bone_weights, dtype=np.float64)
        if normals is not None:
            normals = np.asarray(normals, dtype=np.float64)
    except (TypeError, ValueError):
        return None
    V = vertices.shape[0] if vertices.ndim == 2 else 0
    if (V == 0 or vertices.shape[1] != 3 or rest.ndim != 3 or rest.shape[0] < 1 or rest.shape[1:] != (4, 4)
            or posed.ndim not in (3, 4) or posed.shape[-3:] != rest.shape
            or idx.ndim != 2 or idx.shape[0] != V or idx.shape[1] < 1 or idx.dtype.kind not in "iu"
            or w.shape != idx.shape or (normals is not None and normals.shape != (V, 3))):
        return None
    frames = posed[None] if posed.ndim == 3 else posed
    try:
        if method == "dqs":
            bone_dq, sign = kernels.bone_dualquats(rest, frames, ORTHONORMAL_ATOL)
            out_v, out_n = kernels.dqs(bone_dq, sign, idx, w, vertices, normals, zero_sum=ZERO_WEIGHT_SUM,
                                       threads=threads)
        else:
            affine = kernels.bone_affines(rest, frames, ORTHONORMAL_ATOL)
            out_v, out_n = kernels.lbs(affine, idx, w, vertices, normals, zero_sum=ZERO_WEIGHT_SUM,
                                       sum_atol=WEIGHT_SUM_ATOL, degenerate=DEGENERATE_NORMAL, threads=threads)
    except kernels.InvalidInput:
        return None
    if posed.ndim == 3:
        out_v = out_v[0]
        out_n = None if out_n is None else out_n[0]
    return out_v if normals is None else (out_v, out_n)


def _skin_frame(method, vertices, normals, idx, w, heaviest, R, t, out_v, out_n) -> None:
    """Skin one pose: R (B, 3, 3), t (B, 3) skinning transforms; writes out_v (V, 3), out_n (V, 3)."""
    if method == "dqs":
        per_bone = dq_from_rt_impl(quat_from_matrix_impl(R), t)
    else:
        per_bone = _affine_rows(R, t).T
    _skin_frame_blended(method, per_bone, vertices, normals, idx, w, out_v, out_n, heaviest)


def _skin_frame_blended(method, per_bone, vertices, normals, idx, w, out_v, out_n, heaviest=None) -> None:
    """Skin one pose from per-bone data: bone_dq (B, 8) for "dqs", else [R | t] rows (B, 12).

    The numpy route of :func:`_skin_frame`, and the fallback of skin_preview.kernels without
    numba. Writes out_v (V, 3) and out_n (V, 3).
    """
    V = vertices.shape[0]
    if method == "dqs":
        bone_dq = per_bone
    else:
        rows = np.ascontiguousarray(per_bone.T)  # (12, B)
    for start in range(0, V, SKIN_BLOCK_ROWS):
        blk = slice(start, min(start + SKIN_BLOCK_ROWS, V))
        if method == "dqs":
            dq = _dqs_blend(bone_dq, idx[blk], w[blk])
            out_v[blk] = dq_transform_point_impl(dq, vertices[blk])
            if normals is not None:
                out_n[blk] = dq_transform_normal_impl(dq, normals[blk])
        elif method == "lbs":
            A = _lbs_blend(rows, idx[blk], w[blk])
            _apply_affine(A, vertices[blk], out_v[blk])
            if normals is not None:
                _lbs_normals(A, normals[blk], out_n[blk])
        else:  # nearest
            A = np.take(rows, heaviest[blk], axis=1)
            _apply_affine(A, vertices[blk], out_v[blk])
            if normals is not None:
                _rotate_rows(A, normals[blk], out_n[blk])


def skin(vertices, bone_indices, bone_weights, rest, posed, method: str = "dqs", normals=None, *,
         backend: str = "auto", threads: int | None = None):
    """Deform a rest-pose shell by its bones' motion.

    Parameters
    ----------
    vertices : (V, 3) float64
        Rest-pose vertex positions, world coordinates, metres.
    bone_indices : (V, K) int
        Each vertex's influencing bones, indices into the B bones of ``rest``; K >= 1.
        Integral floats are accepted.
    bone_weights : (V, K) float64
        The influences' weights, >= 0. Rows are renormalised to sum to 1 (a row summing
        to 0 is an error). Zero-weight padding columns are ignored.
    rest : (B, 4, 4) float64
        Rigid rest-pose world matrices ``M_j`` (bone-local -> world), e.g. ``Rig.rest()``.
    posed : (B, 4, 4) or (F, B, 4, 4) float64
        Rigid posed world matrices ``M~_j``, e.g. ``Rig.forward(angles)`` for one pose or
        angles ``(F, n_joints)`` for F frames.
    method : {"nearest", "lbs", "dqs"}
        See the module docstring.
    normals : (V, 3) float64, optional
        Rest-pose vertex normals (unit, or zero for none); deformed along with the vertices.
        Their lengths are kept: unit normals come back unit (a degenerate LBS normal, at a
        singular blend, comes back zero).
    backend : {"auto", "numpy", "numba"}
        ``"auto"`` runs ``"lbs"`` and ``"dqs"`` on the numba kernels of
        :mod:`skin_preview.kernels` where numba imports, else on numpy; ``"numpy"`` forces the
        numpy route; ``"numba"`` requires numba. ``"nearest"`` always runs on numpy. The two
        routes agree within 1e-12 (relative to the shell's size).
    threads : int, optional
        Threads for the numba kernels, in ``[1, NUMBA_NUM_THREADS]``; default numba's pool size
        (the core count). 1 runs them on the calling thread; more share the shell out in chunks
        and never wait for a core that another process holds (skin_preview.kernels, "Threads").
        Not used by the numpy route.

    Returns
    -------
    deformed : (V, 3) float64, or (F, V, 3) for batched ``posed``
        Deformed vertex positions, world coordinates, metres.
    (deformed, deformed_normals) : tuple of the above, when ``normals`` is given.

    Raises
    ------
    ValueError
        On a wrong shape (the message gives the expected and the actual one), a non-finite
        value, bone indices out of range of B, negative weights, weights of a vertex summing
        to 0, non-rigid matrices, an unknown method or backend, or a thread count out of
        range. Inputs are never modified.
    ImportError
        For ``backend="numba"`` where numba does not import.

    Notes
    -----
    All three methods give ``S_j q`` for a vertex whose whole weight is on bone j, and a rigid
    motion of the whole shell when every bone moves by the same rigid motion. ``"dqs"`` follows
    Kavan et al., "Geometric Skinning with Approximate Dual Quaternion Blending", ACM TOG 27(4),
    2008.
    """
    if method not in METHODS:
        raise ValueError(f"method: expected one of {', '.join(map(repr, METHODS))}, got {method!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend: expected one of {', '.join(map(repr, BACKENDS))}, got {backend!r}")
    if backend == "numba" and not kernels.HAVE_NUMBA:
        raise ImportError("backend='numba': numba does not import here; pip install 'numba>=0.61',"
                          " or pass backend='auto' to use numpy without it")
    if kernels.HAVE_NUMBA and backend != "numpy" and method != "nearest":
        fast = _skin_compiled(vertices, bone_indices, bone_weights, rest, posed, method, normals,
                              kernels.resolve_threads(threads))
        if fast is not None:
            return fast
        # Something the kernels do not take or did not pass: the numpy route below checks it all,
        # and raises the ValueError that names the problem (or skins what is merely unusual).
    vertices = _float_array(vertices, "vertices", "(V, 3)", 2)
    if vertices.shape[1] != 3:
        raise ValueError(f"vertices: expected shape (V, 3), got {vertices.shape}")
    V = vertices.shape[0]
    rest = _float_array(rest, "rest", "(B, 4, 4)", 3)
    if rest.shape[1:] != (4, 4) or rest.shape[0] < 1:
        raise ValueError(f"rest: expected shape (B, 4, 4) with B >= 1, got {rest.shape}")
    B = rest.shape[0]
    posed = np.asarray(posed, dtype=np.float64)
    if posed.ndim not in (3, 4) or posed.shape[-3:] != (B, 4, 4):
        raise ValueError(f"posed: expected shape (B, 4, 4) or (F, B, 4, 4) with B = {B} like rest, got {posed.shape}")
    posed = _float_array(posed, "posed", "(B, 4, 4) or (F, B, 4, 4)", posed.ndim)
    _check_rigid(rest, "rest")
    _check_rigid(posed, "posed")
    idx = _check_indices(bone_indices, V, B)
    w = _check_weights(bone_weights, idx.shape)
    if normals is not None:
        normals = _float_array(normals, "normals", f"(V, 3) = ({V}, 3) like vertices", 2)
        if normals.shape != (V, 3):
            raise ValueError(f"normals: expected shape (V, 3) = ({V}, 3) like vertices, got {normals.shape}")

    heaviest = _heaviest(idx, w) if method == "nearest" else None
    frames = posed[None] if posed.ndim == 3 else posed
    R, t = skinning_transforms(rest, frames)
    out_v = np.empty((frames.shape[0], V, 3))
    out_n = np.empty((frames.shape[0], V, 3)) if normals is not None else None
    for f in range(frames.shape[0]):
        _skin_frame(method, vertices, normals, idx, w, heaviest, R[f], t[f], out_v[f],
                    None if out_n is None else out_n[f])
    if posed.ndim == 3:
        out_v = out_v[0]
        out_n = None if out_n is None else out_n[0]
    return out_v if normals is None else (out_v, out_n)
