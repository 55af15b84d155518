"""Paint the preview's shell by its strain: one texel per triangle, redrawn each frame.

Why this way: a MuJoCo skin has one ``rgba``, and its texture coordinates go to the GPU once, when the
render context is made (``mjr_makeContext``: ``GL_STATIC_DRAW``); only its vertices and normals are
re-uploaded by every ``mjr_render``. A texture, though, can be re-uploaded any time
(``mjr_uploadTexture``, as the floor shadow is). So the painted skin has its own three corners per
triangle (``3 F`` vertices, the triangle's corner ``k`` is vertex ``3 f + k``), all three at the centre of the
triangle's own texel, and each frame that texel gets the triangle's strain colour. The colour is constant
over a triangle and exact: the texture coordinate does not vary across it, so the GPU samples level 0 at
the texel's centre. Strain is a per-triangle quantity (:func:`skin_preview.strain.principal_stretches`),
so a triangle's flat colour is the measure itself, not an average; the shading stays smooth (each
corner keeps its vertex's normal).

Data form: :meth:`StrainPaint.corners` ``(3 F, 3)`` from the shell's ``(V, 3)``; :meth:`StrainPaint.texels`
``(rows, cols, 3)`` uint8 from the deformed ``(V, 3)``, row-major: triangle f is texel ``f // cols, f % cols``.
"""

from __future__ import annotations

import math

import numpy as np

from skin_preview.strain import RestTriangles, principal_stretches, strain_colors

__all__ = ["STRAIN_RGB", "StrainPaint", "legend_text"]

#: The painted skin's material: white, so the texel's colour is what shows (lit like the plain shell).
STRAIN_RGB = (1.0, 1.0, 1.0)


def legend_text(limit: float) -> str:
    """The one line on a strain picture that says what its colours mean."""
    return f"strain: blue {1 / limit:.2f}x  white 1x  red {limit:g}x"


class StrainPaint:
    """The per-triangle texture of a shell's strain; ``limit`` saturates the colours (red at it, blue at 1 / it)."""

    def __init__(self, vertices, faces, limit: float):
        if not (math.isfinite(limit) and limit > 1.0):
            raise ValueError(f"limit: expected a stretch ratio > 1, got {limit!r}")
        self.limit = float(limit)
        self.faces = np.asarray(faces, dtype=np.int64)
        self.rest = RestTriangles.of(vertices, self.faces)
        F = len(self.faces)
        self.cols = max(1, math.ceil(math.sqrt(F)))
        self.rows = max(1, math.ceil(F / self.cols))

    @property
    def n_corners(self) -> int:
        return 3 * len(self.faces)

    def corner_faces(self) -> np.ndarray:
        """``(F, 3)`` int: the painted skin's faces, triangle f on its own corners 3f, 3f+1, 3f+2."""
        return np.arange(self.n_corners, dtype=np.int64).reshape(-1, 3)

    def corners(self, per_vertex) -> np.ndarray:
        """``(3 F, ...)``: a per-vertex array (positions, normals) at each triangle's corners."""
        return np.asarray(per_vertex)[self.faces.ravel()]

    def texcoords(self) -> np.ndarray:
        """``(3 F, 2)`` float: every corner of triangle f at the centre of texel f (u along columns, v along rows)."""
        f = np.arange(len(self.faces))
        uv = np.stack([(f % self.cols + 0.5) / self.cols, (f // self.cols + 0.5) / self.rows], axis=1)
        return np.repeat(uv, 3, axis=0)

    def colors(self, deformed) -> np.ndarray:
        """``(F, 3)`` float RGB in [0, 1] of the deformed shell ``(V, 3)``'s triangles."""
        return strain_colors(principal_stretches(self.rest, deformed), self.limit)

    def texels(self, deformed) -> np.ndarray:
        """``(rows, cols, 3)`` uint8: the texture for the deformed shell (unused texels white)."""
        rgb = np.full((self.rows * self.cols, 3), 255, dtype=np.uint8)
        rgb[:len(self.faces)] = np.round(255.0 * self.colors(deformed)).astype(np.uint8)
        return rgb.reshape(self.rows, self.cols, 3)
