"""The numba loop of :mod:`skin_preview.visibility`: Moller-Trumbore tests of segments against a grid's triangles.

Importing this module imports numba; only :func:`skin_preview.visibility.segments_blocked` imports it, on
first use. ``@njit(cache=True)``: the first call compiles (a few seconds) and stores the code in
``__pycache__``; later processes load it.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["blocked"]


@njit(cache=True, nogil=True)
def blocked(starts, ends, v0, e1, e2, origin, h, dims, cell_start, cell_tris, t_start, t_end):
    out = np.zeros(len(starts), dtype=np.bool_)
    for s in range(len(starts)):
        ox, oy, oz = starts[s, 0], starts[s, 1], starts[s, 2]
        dx, dy, dz = ends[s, 0] - ox, ends[s, 1] - oy, ends[s, 2] - oz
        length = np.sqrt(dx * dx + dy * dy + dz * dz)
        steps = int(length / (0.5 * h)) + 1
        last = -1
        for k in range(steps + 1):
            f = k / steps
            ix = min(max(int((ox + f * dx - origin[0]) / h), 0), dims[0] - 1)
            iy = min(max(int((oy + f * dy - origin[1]) / h), 0), dims[1] - 1)
            iz = min(max(int((oz + f * dz - origin[2]) / h), 0), dims[2] - 1)
            c = (ix * dims[1] + iy) * dims[2] + iz
            if c == last:
                continue
            last = c
            for m in range(cell_start[c], cell_start[c + 1]):
                t = cell_tris[m]
                # Moller-Trumbore: p = d x e2, det = e1 . p
                px = dy * e2[t, 2] - dz * e2[t, 1]
                py = dz * e2[t, 0] - dx * e2[t, 2]
                pz = dx * e2[t, 1] - dy * e2[t, 0]
                det = e1[t, 0] * px + e1[t, 1] * py + e1[t, 2] * pz
                if abs(det) < 1e-30:
                    continue
                inv = 1.0 / det
                sx, sy, sz = ox - v0[t, 0], oy - v0[t, 1], oz - v0[t, 2]
                u = (sx * px + sy * py + sz * pz) * inv
                if u < 0.0 or u > 1.0:
                    continue
                qx = sy * e1[t, 2] - sz * e1[t, 1]
                qy = sz * e1[t, 0] - sx * e1[t, 2]
                qz = sx * e1[t, 1] - sy * e1[t, 0]
                v = (dx * qx + dy * qy + dz * qz) * inv
                if v < 0.0 or u + v > 1.0:
                    continue
                tt = (e2[t, 0] * qx + e2[t, 1] * qy + e2[t, 2] * qz) * inv
                if t_start < tt < t_end:
                    out[s] = True
                    break
            if out[s]:
                break
    return out
