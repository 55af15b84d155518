"""Bone heat: automatic skin weights by heat diffusion from the bones over the shell (Baran & Popovic 2007).

Data form
---------
In: the rest-pose shell ``vertices (V, 3)`` float64, metres, ``faces (F, 3)`` int64, and the rig (its
rest bone segments, :func:`skin_preview.weights.bone_segments`). Out: ``bone_indices (V, K)`` int64 and
``bone_weights (V, K)`` float64 in :mod:`skin_preview.weights`' form (>= 0, rows summing to 1,
heaviest first, unused columns weight 0 repeating the row's first bone).

The equation
------------
For every bone j, on the surface: ``(-Laplacian + H) w_j = H p_j``, discretised with the cotangent
Laplacian ``L`` (positive semi-definite, ``L_ij = -(cot a_ij + cot b_ij) / 2``) and the lumped
(barycentric) vertex areas ``M``: ``(L + M H) w_j = M H p_j``, symmetric positive definite where every
connected part of the shell has a heat source. ``H_ii = c k / d_i**2`` with ``d_i`` the distance from
vertex i to its nearest *visible* bone segment (no shell triangle crosses the straight segment from the
vertex to the bone's closest point, :mod:`skin_preview.visibility`), k the number of bones that tie for
that distance and ``p_j(i) = 1 / k`` for each of them, 0 otherwise; ``c = 1`` (Baran & Popovic's and
Blender's choice). A vertex that sees no bone gets no heat (``H_ii = 0``) and takes its weights from its
neighbours. A connected part that sees no bone at all (say a part hidden inside another) uses its
nearest bones regardless of visibility, so it is never left without weights. ``M H`` is dimensionless
(area over distance squared), so the weights do not depend on the shell's units.

One sparse LU factorisation (``scipy.sparse.linalg.splu``, symmetric mode) serves every bone's right-hand side. Then each
vertex keeps its K heaviest positive weights, renormalised to sum to 1; a vertex left with none (a
rounding corner case) follows its nearest bone.
"""

from __future__ import annotations

import numpy as np

from skin_preview.visibility import TriangleGrid, segments_blocked
from skin_preview.weights import bone_distances, bone_segments

__all__ = ["HEAT_C", "TIE_RTOL", "cotangent_laplacian", "heat_sources", "heat_weights", "lumped_areas"]

#: Baran & Popovic's heat constant c (Blender uses 1 too).
HEAT_C = 1.0
#: Bones whose distances agree within this fraction tie (a vertex on the joint between two bones).
TIE_RTOL = 1e-6
#: A distance floor, metres: a vertex on a bone would get infinite heat.
MIN_DISTANCE_M = 1e-6


def _sparse():
    import scipy.sparse as sp  # imported on use: `import skin_preview` stays light

    return sp


def cotangent_laplacian(vertices, faces):
    """The cotangent Laplacian, ``(V, V)`` scipy CSR, positive semi-definite (rows sum to 0).

    ``L_ij = -(cot a + cot b) / 2`` over the two angles opposite edge ij, ``L_ii = -sum_j L_ij``.
    A degenerate (zero-area) triangle contributes nothing.
    """
    sp = _sparse()
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    V = len(v)
    rows, cols, vals = [], [], []
    for k in range(3):  # the angle at corner k is opposite the edge (i, j)
        i, j, o = f[:, (k + 1) % 3], f[:, (k + 2) % 3], f[:, k]
        a, b = v[i] - v[o], v[j] - v[o]
        cross = np.linalg.norm(np.cross(a, b), axis=1)
        dot = np.einsum("ij,ij->i", a, b)
        ok = cross > 1e-14 * np.maximum(np.einsum("ij,ij->i", a, a) + np.einsum("ij,ij->i", b, b), 1e-300)
        cot = np.where(ok, dot / np.where(ok, cross, 1.0), 0.0) / 2.0
        rows += [i, j]
        cols += [j, i]
        vals += [-cot, -cot]
    rows, cols, vals = np.concatenate(rows), np.concatenate(cols), np.concatenate(vals)
    off = sp.coo_matrix((vals, (rows, cols)), shape=(V, V)).tocsr()
    return (off - sp.diags(np.asarray(off.sum(axis=1)).ravel())).tocsr()


def lumped_areas(vertices, faces) -> np.ndarray:
    """``(V,)`` float64: a third of the area of every triangle around each vertex, m^2."""
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    return np.bincount(f.ravel(), weights=np.repeat(area / 3.0, 3), minlength=len(v))


def _closest_points(v: np.ndarray, bones: np.ndarray, rig) -> np.ndarray:
    """(n, 3): the closest point of bone ``bones[n]``'s rest segment to vertex ``v[n]``."""
    origins, dirs, lengths = bone_segments(rig)
    o, t = origins[bones], dirs[bones]
    s = np.clip(np.einsum("ij,ij->i", v - o, t), 0.0, lengths[bones])
    return o + s[:, None] * t


def heat_sources(vertices, faces, rig, visibility: bool = True):
    """Baran & Popovic's heat sources: ``(H (V,), P (V, B))``, the diagonal of H and the p_j as columns.

    Parameters
    ----------
    vertices : (V, 3) float64
    faces : (F, 3) int64
    rig : kinematics.Rig
    visibility : bool
        False: every vertex's nearest bone counts, seen or not (Baran & Popovic's simplification).

    Returns
    -------
    H : (V,) float64
        ``c k / d**2``, 1/m^2; 0 where the vertex sees no bone.
    P : (V, B) float64
        ``1 / k`` on the tied nearest visible bones.
    """
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64)
    d = np.maximum(bone_distances(v, rig), MIN_DISTANCE_M)  # (V, B)
    V, B = d.shape
    order = np.argsort(d, axis=1, kind="stable")
    seen = np.zeros((V, B), dtype=bool)
    grid = TriangleGrid(v, f) if visibility else None
    best = np.full(V, np.inf)  # distance of the nearest visible bone found so far
    for rank in range(B):
        bone = order[:, rank]
        dist = d[np.arange(V), bone]
        ask = np.flatnonzero(dist <= best * (1.0 + TIE_RTOL))  # still looking, or a possible tie
        if len(ask) == 0:
            break
        if visibility:
            ends = _closest_points(v[ask], bone[ask], rig)
            clear = ~segments_blocked(v[ask], ends, grid)
        else:
            clear = np.ones(len(ask), dtype=bool)
        hit = ask[clear]
        seen[hit, bone[hit]] = True
        best[hit] = np.minimum(best[hit], dist[hit])
    _fill_hidden_parts(seen, best, d, f)
    tied = seen & (d <= best[:, None] * (1.0 + TIE_RTOL))
    k = tied.sum(axis=1)
    H = np.where(k > 0, HEAT_C * k / np.where(np.isfinite(best), best, 1.0) ** 2, 0.0)
    P = tied / np.maximum(k, 1)[:, None]
    return H, P


def _fill_hidden_parts(seen: np.ndarray, best: np.ndarray, d: np.ndarray, faces: np.ndarray) -> None:
    """A connected part (or a loose vertex) where no vertex sees a bone takes its nearest bones, in place."""
    from scipy.sparse.csgraph import connected_components

    sp = _sparse()
    V = len(seen)
    e = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    graph = sp.coo_matrix((np.ones(len(e)), (e[:, 0], e[:, 1])), shape=(V, V))
    _, label = connected_components(graph, directed=False)
    lit = np.bincount(label, weights=seen.any(axis=1), minlength=label.max() + 1) > 0
    dark = np.flatnonzero(~lit[label])
    if len(dark):
        nearest = d[dark].min(axis=1)
        seen[dark] = d[dark] <= nearest[:, None] * (1.0 + TIE_RTOL)
        best[dark] = nearest


def _solve(vertices, faces, H: np.ndarray, P: np.ndarray) -> np.ndarray:
    """(V, B) heat weights before clipping: ``(L + M H) W = M H P``, one LU for all columns."""
    from scipy.sparse.linalg import splu

    sp = _sparse()
    M = lumped_areas(vertices, faces)
    MH = M * H
    loose = M == 0.0  # a vertex in no triangle: its own heat, nothing to diffuse into
    diag = np.where(loose, 1.0, MH)
    rhs = np.where(loose[:, None], P, MH[:, None] * P)
    A = (cotangent_laplacian(vertices, faces) + sp.diags(diag)).tocsc()
    W = np.zeros_like(P)
    used = np.flatnonzero(P.any(axis=0))  # a bone with no source has w_j = 0
    if len(used):
        # A is symmetric positive definite: SuperLU's symmetric mode (a minimum-degree ordering of A + A^T,
        # pivots on the diagonal) fills in half what COLAMD does; with pivoting the ordering is lost (~100x slower).
        lu = splu(A, permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options={"SymmetricMode": True})
        W[:, used] = lu.solve(np.ascontiguousarray(rhs[:, used]))
    return W


def _top_k(W: np.ndarray, d: np.ndarray, k: int) -> tuple[np.ndarray, np.ndarray]:
    """The K heaviest positive weights per row, renormalised, in :mod:`skin_preview.weights`' form."""
    V, B = W.shape
    W = np.clip(W, 0.0, None)
    kb = min(k, B)
    top = np.argsort(-W, axis=1, kind="stable")[:, :kb]
    w = np.take_along_axis(W, top, axis=1)
    total = w.sum(axis=1)
    empty = ~(total > 0.0)
    if empty.any():  # no heat reached the vertex at all: its nearest bone
        top[empty, 0] = np.argmin(d[empty], axis=1)
        w[empty] = 0.0
        w[empty, 0] = 1.0
        total[empty] = 1.0
    w /= total[:, None]
    indices = np.empty((V, k), dtype=np.int64)
    weights = np.zeros((V, k))
    zero = w == 0.0
    top = np.where(zero, top[:, :1], top)
    indices[:, :kb] = top
    indices[:, kb:] = top[:, :1]
    weights[:, :kb] = w
    return indices, weights


def heat_weights(vertices, faces, rig, k: int = 4, visibility: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Bone-heat skin weights of a shell (module docstring).

    Parameters
    ----------
    vertices : (V, 3) float64
        Rest-pose shell vertices, world coordinates, metres.
    faces : (F, 3) int64
        Triangles, indices into vertices.
    rig : kinematics.Rig
    k : int
        Influences kept per vertex, >= 1.
    visibility : bool
        Test that a vertex sees its bone through no shell triangle (default); False uses the nearest bone.

    Returns
    -------
    bone_indices : (V, k) int64
    bone_weights : (V, k) float64
        Heaviest first, rows summing to 1, >= 0.

    Raises
    ------
    ValueError
        On a bad ``k``, or faces that index past the vertices.
    """
    if int(k) != k or k < 1:
        raise ValueError(f"k: expected an integer >= 1 influences per vertex, got {k!r}")
    v = np.asarray(vertices, dtype=np.float64)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if f.size and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"faces: expected indices in [0, {len(v)}), got [{f.min()}, {f.max()}]")
    H, P = heat_sources(v, f, rig, visibility=visibility)
    W = _solve(v, f, H, P)
    return _top_k(W, bone_distances(v, rig), int(k))
