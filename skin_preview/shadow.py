"""The key light's soft shadow on the preview's floor, drawn in numpy into a floor texture each frame.

Why not MuJoCo's own shadow: its shadow-casting light costs a depth pass and a second lit pass of the
whole scene, about twice the frame time on llvmpipe (a CPU), and self-shadows the skin with speckles
where a tube's capsules overlap. A puppeteer needs the shadow to read the puppet's height over the floor
and its pose in depth; a soft, contact-style shadow does that.

How: the deformed shell's vertices ``(V, 3)`` are projected along the key light onto the floor plane
(``z = floor_z``), splatted into a texel grid over :attr:`FloorShadow.rect` (where the shadow can fall over
the whole show), the holes between vertices closed (a 3x3 dilation; a texel is about a vertex spacing),
and the mask blurred (three box passes, about a Gaussian of ``softness_m``). The texture is the floor's
colour darkened by ``STRENGTH`` times that mask, and lies on a plane just above the floor with the same
matte material, so outside the shadow it is the floor. Data form: ``image()`` returns ``(rows, cols, 3)``
uint8, row 0 at the +y edge of the rectangle and column 0 at its -x edge (MuJoCo's plane texture mapping).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["FloorShadow", "STRENGTH"]

#: How much of the key and fill light the shadow's core takes away from the floor.
STRENGTH = 0.45
#: Texels along the rectangle's longer side, at most / at least.
MAX_TEXELS, MIN_TEXELS = 256, 32
#: Box-blur passes (three approximate a Gaussian).
BLUR_PASSES = 3
#: Vertices of a big shell that cast the shadow, evenly through its vertex list (texels grow to match): the
#: blur is wider than their spacing, so the shadow looks the same at a fraction of the cost.
MAX_CASTERS = 6000


class FloorShadow:
    """The soft shadow of a shell on the floor under ``toward`` (3,), the unit vector from the puppet to the key
    light (it must point up), for shells anywhere in ``points (N, 3)`` (the show's framing points).

    floor_rgb : the floor's colour in [0, 1]; texel_m : about the shell's vertex spacing, m; softness_m : the
    blur's width, m; n_vertices : the shell's vertex count (past MAX_CASTERS, a subset casts the shadow).
    """

    def __init__(self, points: np.ndarray, toward: np.ndarray, floor_z: float, floor_rgb, texel_m: float,
                 softness_m: float, n_vertices: int = 0):
        self._casters = None
        if n_vertices > MAX_CASTERS:  # spacing grows as the square root of the stride over a surface
            self._casters = np.unique(np.linspace(0, n_vertices - 1, MAX_CASTERS).round().astype(int))
            texel_m *= math.sqrt(n_vertices / MAX_CASTERS)
        toward = np.asarray(toward, dtype=np.float64)
        if toward[2] <= 0.05:
            raise ValueError(f"toward: the key light must be above the floor, got {toward}")
        self.toward, self.floor_z = toward / np.linalg.norm(toward), float(floor_z)
        self.floor_rgb = np.asarray(floor_rgb, dtype=np.float64)
        footprint = self._project(np.asarray(points, dtype=np.float64))
        margin = 4.5 * softness_m + 3.0 * texel_m  # the blur's reach (3 boxes of ~1.7 sigma) and the dilation
        lo, hi = footprint.min(axis=0) - margin, footprint.max(axis=0) + margin
        side = float(max(hi - lo))
        n = int(np.clip(math.ceil(side / max(texel_m, 1e-6)), MIN_TEXELS, MAX_TEXELS))
        self.cols = max(MIN_TEXELS // 2, int(math.ceil(n * (hi[0] - lo[0]) / side)))
        self.rows = max(MIN_TEXELS // 2, int(math.ceil(n * (hi[1] - lo[1]) / side)))
        self.centre, self.half = 0.5 * (lo + hi), 0.5 * (hi - lo)  # (2,) each: the rectangle on the floor, m
        texel = 2.0 * self.half / np.array([self.cols, self.rows])
        # Box half-width (texels) per pass: three passes of width w have variance 3 (w^2 - 1) / 12.
        self._box = np.maximum(1, np.round(np.sqrt(4.0 * (softness_m / texel) ** 2 + 1.0) / 2.0).astype(int))

    def _project(self, vertices: np.ndarray) -> np.ndarray:
        """Floor points (N, 2) under vertices (N, 3) along the key light."""
        t = (vertices[:, 2] - self.floor_z) / self.toward[2]
        return vertices[:, :2] - t[:, None] * self.toward[:2]

    def mask(self, vertices) -> np.ndarray:
        """The shadow's darkness (rows, cols) in [0, 1] under the shell's vertices (V, 3)."""
        vertices = np.asarray(vertices, dtype=np.float64)
        xy = self._project(vertices if self._casters is None else vertices[self._casters])
        col = np.floor((xy[:, 0] - (self.centre[0] - self.half[0])) / (2 * self.half[0]) * self.cols).astype(int)
        row = np.floor(((self.centre[1] + self.half[1]) - xy[:, 1]) / (2 * self.half[1]) * self.rows).astype(int)
        inside = (col >= 0) & (col < self.cols) & (row >= 0) & (row < self.rows)
        hit = np.zeros((self.rows + 2, self.cols + 2), dtype=bool)
        hit[row[inside] + 1, col[inside] + 1] = True
        closed = np.zeros((self.rows, self.cols), dtype=bool)
        for dr in range(3):
            for dc in range(3):
                closed |= hit[dr:dr + self.rows, dc:dc + self.cols]
        soft = closed.astype(np.float64)
        for axis, k in ((0, int(self._box[1])), (1, int(self._box[0]))):
            for _ in range(BLUR_PASSES):
                soft = _box_blur(soft, k, axis)
        soft[[0, -1], :] = soft[:, [0, -1]] = 0.0  # the rim is the floor: no seam where the plane ends
        return np.clip(soft, 0.0, 1.0)

    def image(self, vertices) -> np.ndarray:
        """The floor texture (rows, cols, 3) uint8: the floor's colour, darkened under the shell."""
        shade = 1.0 - STRENGTH * self.mask(vertices)
        return np.round(255.0 * shade[..., None] * self.floor_rgb).astype(np.uint8)


def _box_blur(a: np.ndarray, k: int, axis: int) -> np.ndarray:
    """Mean over a window of 2k + 1 along ``axis``, zero beyond the edges (the floor is unshadowed there)."""
    pad = [(0, 0), (0, 0)]
    pad[axis] = (k + 1, k)
    c = np.cumsum(np.pad(a, pad), axis=axis)
    n = a.shape[axis]
    upper = np.take(c, np.arange(2 * k + 1, 2 * k + 1 + n), axis=axis)
    lower = np.take(c, np.arange(0, n), axis=axis)
    return (upper - lower) / (2 * k + 1)
