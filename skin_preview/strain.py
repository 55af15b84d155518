"""Where the skin stretches: principal stretches of the shell's triangles, per vertex, per bone over a show.

Data form
---------
In: the rest shell ``vertices (V, 3)`` float64, metres, ``faces (F, 3)`` int64; deformed vertices
``(V, 3)`` or ``(T, V, 3)``. Out: ``stretches (..., F, 2)`` float64, per triangle its largest and its
smallest principal stretch (``s1 >= s2 >= 0``; 1 = as at rest, 1.5 = half as long again, 0.7 =
compressed to 70 %), and per vertex ``(..., V, 2)`` the same, averaged over its triangles.

The measure
-----------
Each triangle gets a 2-D frame in its own plane at rest (x along its first edge): its rest edge matrix
``E (2, 2)``. The deformed edges ``D (3, 2)`` give the deformation gradient ``G = D E^-1`` (3 x 2), which
maps the rest triangle onto the deformed one; its singular values are the principal stretches, the
square roots of the eigenvalues of ``G^T G`` (closed form, 2 x 2). They do not change under a rotation
or translation of the deformed triangle: only a change of shape or size shows. A degenerate rest
triangle (no area) reports (1, 1).

Per vertex: the area-weighted mean (rest areas) of its triangles' stretches, so a sliver triangle does
not paint a vertex alone. Per bone: a vertex belongs to the bone of its largest weight; a bone's region
reports over the show the largest ``s1`` and the smallest ``s2`` of its vertices, and when they happen.

Colours (:func:`strain_colors`): ``log(s) / log(limit)`` clipped to [-1, 1]: white at 1, red at
``limit`` and beyond (stretch), blue at ``1 / limit`` and below (compression); per vertex the stretch
that departs further from 1 in ratio.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "FRAME_BLOCK",
    "BoneStrain",
    "RestTriangles",
    "principal_stretches",
    "strain_by_bone",
    "strain_colors",
    "vertex_strain",
]

#: Frames skinned at once in :func:`strain_by_bone`: T x V x 3 doubles, 24 MiB per 32 frames of 100k vertices.
FRAME_BLOCK = 32


@dataclass(frozen=True, eq=False)
class RestTriangles:
    """The rest shell's per-triangle inverse edge matrices ``inv (F, 2, 2)`` and areas ``area (F,)`` m^2."""

    faces: np.ndarray
    inv: np.ndarray
    area: np.ndarray
    n_vertices: int

    @classmethod
    def of(cls, vertices, faces) -> RestTriangles:
        v = np.asarray(vertices, dtype=np.float64)
        f = np.asarray(faces, dtype=np.int64)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"vertices, faces: expected (V, 3) and (F, 3), got {v.shape} and {f.shape}")
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError(f"faces: expected indices in [0, {len(v)}), got [{f.min()}, {f.max()}]")
        e1, e2 = v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]
        len1 = np.linalg.norm(e1, axis=1)
        cross = np.linalg.norm(np.cross(e1, e2), axis=1)
        ok = (len1 > 0) & (cross > 1e-14 * np.maximum(len1 ** 2, 1e-300))
        a = np.where(ok, len1, 1.0)  # E = [[|e1|, e2.x], [0, e2.y]] in the frame x = e1 / |e1|
        b = np.where(ok, np.einsum("ij,ij->i", e2, e1) / a, 0.0)
        c = np.where(ok, cross / a, 1.0)
        inv = np.zeros((len(f), 2, 2))
        inv[:, 0, 0], inv[:, 0, 1], inv[:, 1, 1] = 1.0 / a, -b / (a * c), 1.0 / c
        inv[~ok] = np.nan  # reported as (1, 1)
        return cls(f, inv, 0.5 * cross, len(v))


def principal_stretches(rest: RestTriangles, deformed) -> np.ndarray:
    """``(..., F, 2)``: each triangle's largest and smallest principal stretch (module docstring).

    deformed : (V, 3) or (T, V, 3) float64, the shell's vertices, metres.
    """
    x = np.asarray(deformed, dtype=np.float64)
    if x.shape[-2:] != (rest.n_vertices, 3):
        raise ValueError(f"deformed: expected shape (..., {rest.n_vertices}, 3), got {x.shape}")
    f = rest.faces
    D = np.stack([x[..., f[:, 1], :] - x[..., f[:, 0], :], x[..., f[:, 2], :] - x[..., f[:, 0], :]], axis=-1)
    G = D @ rest.inv  # (..., F, 3, 2)
    c11 = np.einsum("...i,...i->...", G[..., 0], G[..., 0])
    c22 = np.einsum("...i,...i->...", G[..., 1], G[..., 1])
    c12 = np.einsum("...i,...i->...", G[..., 0], G[..., 1])
    mean = (c11 + c22) / 2.0
    r = np.hypot((c11 - c22) / 2.0, c12)
    s = np.sqrt(np.maximum(np.stack([mean + r, mean - r], axis=-1), 0.0))
    return np.where(np.isnan(s), 1.0, s)


def vertex_strain(rest: RestTriangles, stretches) -> np.ndarray:
    """``(..., V, 2)``: the rest-area-weighted mean of each vertex's triangles' stretches; (1, 1) for a vertex in none."""
    import scipy.sparse as sp  # imported on use: `import skin_preview` stays light

    s = np.asarray(stretches, dtype=np.float64)
    f, V = rest.faces, rest.n_vertices
    if s.shape[-2:] != (len(f), 2):
        raise ValueError(f"stretches: expected shape (..., {len(f)}, 2), got {s.shape}")
    total = np.bincount(f.ravel(), weights=np.repeat(rest.area, 3), minlength=V)
    lonely = total == 0
    share = np.repeat(rest.area, 3) / np.where(lonely, 1.0, total)[f.ravel()]
    average = sp.csr_matrix((share, (f.ravel(), np.repeat(np.arange(len(f)), 3))), shape=(V, len(f)))
    lead = s.shape[:-2]
    columns = np.moveaxis(s.reshape((-1, len(f), 2)), 1, 0).reshape(len(f), -1)  # (F, frames * 2)
    out = np.asarray(average @ columns).reshape(V, -1, 2)
    out[lonely] = 1.0
    return np.moveaxis(out, 1, 0).reshape(lead + (V, 2))


def strain_colors(vertex_stretches, limit: float = 1.3) -> np.ndarray:
    """``(..., V, 3)`` float RGB in [0, 1]: blue compression, white none, red stretch, saturated at ``limit``."""
    if not limit > 1.0:
        raise ValueError(f"limit: expected a stretch ratio > 1, got {limit}")
    s = np.clip(np.asarray(vertex_stretches, dtype=np.float64), 1e-9, None)
    logs = np.log(s)
    worst = np.where(np.abs(logs[..., 0]) >= np.abs(logs[..., 1]), logs[..., 0], logs[..., 1])
    t = np.clip(worst / np.log(limit), -1.0, 1.0)[..., None]
    red = np.array([1.0, 0.0, 0.0])
    blue = np.array([0.0, 0.0, 1.0])
    white = np.ones(3)
    return np.where(t >= 0, white + t * (red - white), white - t * (blue - white))


@dataclass(frozen=True)
class BoneStrain:
    """One bone's region over a show: its worst stretch and compression and their show times (s)."""

    bone: str
    vertices: int
    max_stretch: float
    max_stretch_t: float
    min_stretch: float  # the strongest compression: the smallest s2
    min_stretch_t: float


def strain_by_bone(rig, shell, times, angles, method: str = "dqs") -> list[BoneStrain]:
    """Per bone region (vertices by their heaviest bone) the worst stretch and compression over a show.

    Parameters
    ----------
    rig : kinematics.Rig
    shell : skin_preview.shell.ShellMesh
    times : (T,) float, show seconds.
    angles : (T, J) float, radians (``Show.sample(times)``).
    method : {"dqs", "lbs"}

    Returns
    -------
    list of BoneStrain
        Bones that own at least one vertex, in rig order.
    """
    from skin_preview.shell import pose

    times = np.asarray(times, dtype=np.float64)
    angles = np.asarray(angles, dtype=np.float64)
    if angles.shape != (len(times), rig.n_joints):
        raise ValueError(f"angles: expected shape ({len(times)}, {rig.n_joints}), got {angles.shape}")
    rest = RestTriangles.of(shell.vertices, shell.faces)
    V = shell.n_vertices
    owner = shell.bone_indices[np.arange(V), np.argmax(shell.bone_weights, axis=1)]
    hi = np.full(rig.n_bones, -np.inf)
    lo = np.full(rig.n_bones, np.inf)
    hi_t = np.zeros(rig.n_bones)
    lo_t = np.zeros(rig.n_bones)
    for start in range(0, len(times), FRAME_BLOCK):
        block = slice(start, start + FRAME_BLOCK)
        posed = pose(shell, rig.rest(), rig.forward(angles[block]), method)  # skinned, and the rig's cages
        per_vertex = vertex_strain(rest, principal_stretches(rest, posed))  # (t, V, 2)
        for b in np.unique(owner):
            region = per_vertex[:, owner == b]  # (t, n, 2)
            peak, trough = region[..., 0].max(axis=1), region[..., 1].min(axis=1)  # per frame
            if peak.max() > hi[b]:
                hi[b], hi_t[b] = peak.max(), times[block][np.argmax(peak)]
            if trough.min() < lo[b]:
                lo[b], lo_t[b] = trough.min(), times[block][np.argmin(trough)]
    counts = np.bincount(owner, minlength=rig.n_bones)
    return [BoneStrain(name, int(counts[b]), float(hi[b]), float(hi_t[b]), float(lo[b]), float(lo_t[b]))
            for b, name in enumerate(rig.bone_names) if counts[b]]
