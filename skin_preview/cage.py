"""Cage deformation: 3-D mean-value coordinates of points in a closed triangle cage (Ju, Schaefer & Warren 2005).

Data form
---------
- ``cage_vertices (C, 3)`` float64 and ``cage_faces (G, 3)`` int64: a closed, consistently wound
  triangle cage, metres (either winding: the coordinates do not depend on it).
- ``points (N, 3)`` float64: what the cage carries, inside it (outside works too, with less nice weights).
- ``phi (N, C)`` float64: the coordinates, rows summing to 1, computed once at rest by
  :func:`mean_value_coordinates`. A posed cage moves the points to ``phi @ posed_cage`` (:func:`cage_deform`).

The coordinates
---------------
For a point x, each cage triangle, projected onto the unit sphere around x, adds to its three vertices'
weights ``w_i = (theta_i - c_(i+1) theta_(i-1) - c_(i-1) theta_(i+1)) / (d_i sin theta_(i+1) s_(i-1))``
(the paper's robust form, its Figure 4): ``d_i = |p_i - x|``, ``theta_i`` the arc of the spherical
triangle's edge opposite vertex i, ``h = (sum theta) / 2``, ``c_i = 2 sin h sin(h - theta_i) /
(sin theta_(i+1) sin theta_(i-1)) - 1`` and ``s_i = sign(det[u1 u2 u3]) sqrt(1 - c_i**2)``. Then
``phi = w / sum(w)``. Special cases, as the paper treats them: a point on a cage vertex takes that vertex
alone; a point on a cage face (``pi - h`` below ``ON_FACE_EPS``) takes that face's barycentric
coordinates; a triangle whose plane holds the point but not the point itself (some ``|s_i|`` below
``ON_PLANE_EPS``) adds nothing.

What they promise: partition of unity; reproduction (a point on the cage moves with it exactly); linear
precision (``phi @ cage == points``, so an affine motion of the cage moves every point by the same map);
smooth inside; positive inside a convex cage. Inside a non-convex cage some coordinates go negative
(:func:`negative_coordinates` finds them): a cage vertex then pulls those points the other way.

Work is ``N x G`` per point block (``CAGE_BLOCK_POINTS`` points at a time), all numpy.
"""

from __future__ import annotations

import numpy as np

__all__ = ["CAGE_BLOCK_POINTS", "ON_FACE_EPS", "ON_PLANE_EPS", "blend_with_skin", "cage_deform",
           "mean_value_coordinates", "negative_coordinates"]

#: Points per block: a block's temporaries are ~30 arrays of (block, G, 3) float64, ~60 MiB at 2048 x 128.
CAGE_BLOCK_POINTS = 2048
#: ``pi - h`` below this: the point lies on that cage face.
ON_FACE_EPS = 1e-8
#: ``|s_i|`` below this: the point lies in the face's plane, outside the face.
ON_PLANE_EPS = 1e-8
#: Distances below this (metres) put the point on a cage vertex.
ON_VERTEX_M = 1e-12


def _check(points, cage_vertices, cage_faces):
    x = np.asarray(points, dtype=np.float64)
    p = np.asarray(cage_vertices, dtype=np.float64)
    f = np.asarray(cage_faces, dtype=np.int64)
    if x.ndim != 2 or x.shape[1] != 3 or p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"points and cage_vertices: expected shape (N, 3) and (C, 3), got {x.shape} and {p.shape}")
    if f.ndim != 2 or f.shape[1] != 3 or len(f) < 4:
        raise ValueError(f"cage_faces: expected a closed triangle cage, shape (G >= 4, 3), got {f.shape}")
    if f.min() < 0 or f.max() >= len(p):
        raise ValueError(f"cage_faces: expected indices in [0, {len(p)}), got [{f.min()}, {f.max()}]")
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    if np.any(counts != 2):
        raise ValueError("cage_faces: the cage is not closed (an edge not shared by exactly two triangles)")
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(p))):
        raise ValueError("points and cage_vertices: expected finite values")
    return x, p, f


def _block(x: np.ndarray, p: np.ndarray, f: np.ndarray, corner_of: np.ndarray) -> np.ndarray:
    """(n, C) coordinates of a block of points; ``corner_of (3G, C)`` one-hot: face corner -> cage vertex."""
    n = len(x)
    rel = p[None, f, :] - x[:, None, None, :]  # (n, G, 3 corners, 3)
    d = np.linalg.norm(rel, axis=-1)  # (n, G, 3)
    at_vertex = d < ON_VERTEX_M
    u = rel / np.where(at_vertex, 1.0, d)[..., None]
    i1, i2 = [1, 2, 0], [2, 0, 1]  # the next and previous corner
    chord = np.linalg.norm(u[:, :, i1] - u[:, :, i2], axis=-1)
    theta = 2.0 * np.arcsin(np.clip(chord / 2.0, 0.0, 1.0))  # (n, G, 3): the arc opposite corner i
    h = theta.sum(axis=-1) / 2.0
    on_face = np.pi - h < ON_FACE_EPS
    sin_t = np.sin(theta)
    with np.errstate(divide="ignore", invalid="ignore"):
        c = 2.0 * np.sin(h)[..., None] * np.sin(h[..., None] - theta) / (sin_t[:, :, i1] * sin_t[:, :, i2]) - 1.0
        c = np.clip(c, -1.0, 1.0)
        sign = np.sign(np.einsum("...i,...i->...", u[..., 0, :], np.cross(u[..., 1, :], u[..., 2, :])))[..., None]
        s = sign * np.sqrt(1.0 - c * c)
        skip = np.any(np.abs(s) <= ON_PLANE_EPS, axis=-1) | on_face
        w = (theta - c[:, :, i1] * theta[:, :, i2] - c[:, :, i2] * theta[:, :, i1]) / (
            d * sin_t[:, :, i1] * s[:, :, i2])
    w = np.where(skip[..., None] | ~np.isfinite(w), 0.0, w)
    phi = w.reshape(n, -1) @ corner_of  # each face corner's weight onto its cage vertex: one matrix product
    total = phi.sum(axis=1, keepdims=True)
    with np.errstate(divide="ignore", invalid="ignore"):
        phi = phi / total
    # On a face: its barycentric coordinates, sin(theta_i) d_(i-1) d_(i+1) is twice the sub-triangle area.
    face_rows, face_of = np.nonzero(on_face)
    if len(face_rows):
        g, r = face_of, face_rows
        b = sin_t[r, g] * d[r, g][:, i1] * d[r, g][:, i2]
        phi[r] = 0.0
        np.add.at(phi, (np.repeat(r, 3), f[g].ravel()), (b / b.sum(axis=1, keepdims=True)).ravel())
        phi[r] /= phi[r].sum(axis=1, keepdims=True)  # on an edge: both faces said the same
    vertex_rows, vg, corner = np.nonzero(at_vertex)
    if len(vertex_rows):
        phi[vertex_rows] = 0.0
        phi[vertex_rows, f[vg, corner]] = 1.0
    return phi


def mean_value_coordinates(points, cage_vertices, cage_faces) -> np.ndarray:
    """``(N, C)`` mean-value coordinates of points in a closed triangle cage (module docstring).

    Raises
    ------
    ValueError
        On wrong shapes, non-finite values, or a cage that is not closed.
    """
    x, p, f = _check(points, cage_vertices, cage_faces)
    out = np.empty((len(x), len(p)))
    corner_of = np.zeros((f.size, len(p)))
    corner_of[np.arange(f.size), f.ravel()] = 1.0
    for start in range(0, len(x), CAGE_BLOCK_POINTS):
        rows = slice(start, start + CAGE_BLOCK_POINTS)
        out[rows] = _block(x[rows], p, f, corner_of)
    return out


def negative_coordinates(phi, tol: float = 1e-12) -> tuple[np.ndarray, np.ndarray]:
    """Where MVC went negative: ``(point indices, their most negative coordinate)``, worst first."""
    phi = np.asarray(phi, dtype=np.float64)
    worst = phi.min(axis=1) if phi.size else np.zeros(len(phi))
    rows = np.flatnonzero(worst < -tol)
    rows = rows[np.argsort(worst[rows], kind="stable")]
    return rows, worst[rows]


def cage_deform(rest_cage, posed_cage, phi) -> np.ndarray:
    """Points carried by a posed cage: ``phi @ posed_cage``.

    rest_cage : (C, 3) float64, the cage ``phi`` was computed in (only checked against).
    posed_cage : (C, 3) or (T, C, 3) float64, metres.
    phi : (N, C) float64, from :func:`mean_value_coordinates`.
    returns : (N, 3) or (T, N, 3) float64.
    """
    rest = np.asarray(rest_cage, dtype=np.float64)
    posed = np.asarray(posed_cage, dtype=np.float64)
    phi = np.asarray(phi, dtype=np.float64)
    if posed.shape[-2:] != rest.shape or phi.ndim != 2 or phi.shape[1] != len(rest):
        raise ValueError(f"posed_cage {posed.shape}, phi {phi.shape}: expected (..., C, 3) and (N, C) "
                         f"for a cage of C = {len(rest)} vertices")
    return np.matmul(phi, posed)


def blend_with_skin(skinned, caged, mask) -> np.ndarray:
    """Per-vertex mix of skinned and cage positions: ``(1 - mask) * skinned + mask * caged``.

    skinned, caged : (V, 3) or (T, V, 3) float64.
    mask : (V,) float64 in [0, 1]: 1 follows the cage alone, 0 the skin alone.
    """
    skinned = np.asarray(skinned, dtype=np.float64)
    caged = np.asarray(caged, dtype=np.float64)
    m = np.asarray(mask, dtype=np.float64)
    if skinned.shape != caged.shape or m.shape != skinned.shape[-2:-1]:
        raise ValueError(f"skinned {skinned.shape}, caged {caged.shape}, mask {m.shape}: expected the same "
                         "(..., V, 3) twice and (V,)")
    if np.any((m < 0) | (m > 1)) or not np.all(np.isfinite(m)):
        raise ValueError("mask: expected values in [0, 1]")
    return skinned + m[:, None] * (caged - skinned)
