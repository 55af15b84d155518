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
leading F axis. Vectorised over vertices (never a Python loop over them): the numpy route's
arithmetic is :mod:`skin_preview.blend` (a loop over the K influences and over blocks of
``blend.SKIN_BLOCK_ROWS`` vertices, so temporaries stay cache-sized); this module checks the
inputs and picks the route.

Backends: where numba imports, ``"lbs"`` and ``"dqs"`` run on the compiled kernels of
:mod:`skin_preview.kernels`: one pass per vertex that blends, transforms and checks, the same
arithmetic as this numpy route (equal to it within 1e-12), ~5-12x faster on one thread, and
up to ~2x more on two. Whatever fails a check there is looked at again by the numpy route,
whose ValueError names it. ``backend="numpy"`` forces the numpy route, which is also what runs
without numba and for ``"nearest"``.
"""

from __future__ import annotations

import numpy as np

from kinematics.rotation_matrix import ORTHONORMAL_ATOL, check_rotation_matrix

from skin_preview import kernels
from skin_preview.blend import DEGENERATE_NORMAL, heaviest, skin_frame, skinning_transforms

__all__ = [
    "BACKENDS",
    "METHODS",
    "WEIGHT_SUM_ATOL",
    "ZERO_WEIGHT_SUM",
    "skin",
]

METHODS = ("nearest", "lbs", "dqs")

#: ``"auto"``: the numba kernels where numba imports (kernels.HAVE_NUMBA), else numpy.
BACKENDS = ("auto", "numpy", "numba")

#: A vertex whose influence weights sum to less than this has no bone to follow: weights are
#: in [0, 1] (painted, or from skin_preview.weights), so such a row is all zeros up to
#: rounding, and dividing by it would blow rounding noise up by 1e12 or more.
ZERO_WEIGHT_SUM = 1e-12

#: Rows whose weights sum to 1 within this are used as given; others are divided by their
#: sum. Summing K <= 100 float64 weights that were normalised in float64 leaves an error
#: ~K * 1.1e-16, far inside it; weights normalised in float32 (a file, a GPU) are off by
#: ~1e-7 and get renormalised, which is what they need.
WEIGHT_SUM_ATOL = 1e-12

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

    heaviest_bone = heaviest(idx, w) if method == "nearest" else None
    frames = posed[None] if posed.ndim == 3 else posed
    R, t = skinning_transforms(rest, frames)
    out_v = np.empty((frames.shape[0], V, 3))
    out_n = np.empty((frames.shape[0], V, 3)) if normals is not None else None
    for f in range(frames.shape[0]):
        skin_frame(method, vertices, normals, idx, w, heaviest_bone, R[f], t[f], out_v[f],
                    None if out_n is None else out_n[f])
    if posed.ndim == 3:
        out_v = out_v[0]
        out_n = None if out_n is None else out_n[0]
    return out_v if normals is None else (out_v, out_n)
