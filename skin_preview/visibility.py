"""Which line segments cross a triangle mesh: the visibility test of bone heat (:mod:`skin_preview.heat`).

Data form
---------
In: ``starts (S, 3)``, ``ends (S, 3)`` float64 segment end points, metres; a mesh ``vertices (V, 3)``
float64 and ``faces (F, 3)`` int64. Out: ``blocked (S,)`` bool, True where the open segment from a start
to its end (parameters ``t`` in ``(T_START, T_END)``, 0 at the start) crosses a triangle.

How
---
A uniform grid of cells of side ``h``: each triangle is listed in every cell its bounding box, grown
by ``h / 4``, overlaps (a CSR table, built with numpy). A segment is sampled at steps of at most
``h / 2``: every point of the segment then lies within ``h / 4`` of a sample, so a triangle that the
segment crosses is listed in that sample's cell. Each listed triangle is tested with the Moller-Trumbore
ray-triangle test (numba, serial, ``nogil``). Segments of bone heat are short (a vertex to its nearest
bone, a few cell sides), so a segment meets a few dozen triangles, not all F.

``T_START`` leaves out the triangles around a segment that starts on a mesh vertex (they meet it at
``t = 0``); a segment that ends on the mesh (``t = 1``) counts as not crossing it there.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_CELLS", "T_END", "T_START", "TriangleGrid", "segments_blocked"]

#: Crossings this close to a segment's start (a fraction of its length) are its own vertex's triangles.
T_START = 1e-6
#: ... and this close to its end are the bone's point on the surface.
T_END = 1.0 - 1e-9
#: The grid never has more cells than this (the cell side grows instead): 8 bytes each for the CSR starts.
MAX_CELLS = 4_000_000


class TriangleGrid:
    """A mesh's triangles binned in a uniform grid, built once for many :func:`segments_blocked` calls."""

    def __init__(self, vertices, faces):
        vertices = np.asarray(vertices, dtype=np.float64)
        faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        self.n_faces = len(faces)
        if self.n_faces:
            self.origin, self.h, self.dims, self.cell_start, self.cell_tris = _grid(vertices, faces)
            tri = vertices[faces]
            self.v0 = np.ascontiguousarray(tri[:, 0])
            self.e1 = np.ascontiguousarray(tri[:, 1] - tri[:, 0])
            self.e2 = np.ascontiguousarray(tri[:, 2] - tri[:, 0])


def _grid(vertices: np.ndarray, faces: np.ndarray):
    """The CSR cell table: (origin (3,), side h, dims (3,), cell_start (C+1,), cell_tris (N,))."""
    tri = vertices[faces]  # (F, 3, 3)
    lo, hi = tri.min(axis=1), tri.max(axis=1)
    extent = float(np.median((hi - lo).max(axis=1))) if len(faces) else 1.0
    origin = vertices.min(axis=0)
    span = np.maximum(vertices.max(axis=0) - origin, 1e-9)
    h = max(1.5 * extent, 1e-6)
    while np.prod(np.ceil(span / h) + 1) > MAX_CELLS:
        h *= 1.5
    dims = (np.ceil(span / h) + 1).astype(np.int64)
    pad = h / 4 + 1e-12
    c_lo = np.clip(np.floor((lo - pad - origin) / h), 0, dims - 1).astype(np.int64)
    c_hi = np.clip(np.floor((hi + pad - origin) / h), 0, dims - 1).astype(np.int64)
    n = c_hi - c_lo + 1  # (F, 3) cells per axis
    counts = n.prod(axis=1)
    owner = np.repeat(np.arange(len(faces)), counts)
    # Each (triangle, k) pair -> the k-th cell of its box, k in row-major (x, y, z) order.
    k = np.arange(counts.sum()) - np.repeat(np.cumsum(counts) - counts, counts)
    nz, ny = n[owner, 2], n[owner, 1]
    cz = c_lo[owner, 2] + k % nz
    cy = c_lo[owner, 1] + (k // nz) % ny
    cx = c_lo[owner, 0] + k // (nz * ny)
    cell = (cx * dims[1] + cy) * dims[2] + cz
    order = np.argsort(cell, kind="stable")
    cell_start = np.searchsorted(cell[order], np.arange(int(dims.prod()) + 1))
    return origin, h, dims, cell_start.astype(np.int64), owner[order].astype(np.int64)


def segments_blocked(starts, ends, grid: TriangleGrid) -> np.ndarray:
    """``(S,)`` bool: which segments ``starts[s] -> ends[s]`` cross a triangle of the grid's mesh (module docstring).

    The first call in a process compiles the numba loop (a few seconds, then cached on disk).
    """
    starts = np.ascontiguousarray(starts, dtype=np.float64).reshape(-1, 3)
    ends = np.ascontiguousarray(ends, dtype=np.float64).reshape(-1, 3)
    if len(starts) == 0 or grid.n_faces == 0:
        return np.zeros(len(starts), dtype=bool)
    from skin_preview.raycast import blocked  # numba, on first use

    return blocked(starts, ends, grid.v0, grid.e1, grid.e2, grid.origin, float(grid.h), grid.dims,
                   grid.cell_start, grid.cell_tris, T_START, T_END)
