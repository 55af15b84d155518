"""Sculpted shells: primitives on bones, blended by a smooth union, meshed by marching cubes.

Data form
---------
A sculpt is a tuple of :class:`kinematics.rig.ShellPart` (the rig file's ``shell.parts``): a sphere,
ellipsoid, capsule or rounded cone placed in its bone's rest frame (tangent x, normal y, binormal z),
metres. :func:`sculpt` returns the rest-pose mesh with its skin weights, the arrays of
:class:`skin_preview.shell.ShellMesh`: ``vertices (V, 3)``, ``faces (F, 3)`` counter-clockwise seen
from outside, ``normals (V, 3)``, ``bone_indices (V, K)`` and ``bone_weights (V, K)``, rows summing to 1.

The field
---------
Each part ``i`` has a signed distance ``d_i`` (negative inside). The shell is the zero level of the
exponential smooth union (Quilez, "smooth minimum", 2013)::

    f = -k log sum_i exp(-d_i / k)          k = blend_m

built in file order (``k`` the part's own ``blend_m`` where it has one: an eyeball melts into its socket
over a millimetre, a jaw into the cheeks over a centimetre): each part is added (``f = -k log(exp(-f / k) + exp(-d_i / k))``) or, with ``carve``,
cut from what the parts before it made (``f = k log(exp(f / k) + exp(-d_c / k))``, the matching smooth
maximum), so a part listed after a carve (an eyeball after its socket) is not cut.
``df/dd_i = exp(-d_i / k) / sum_j exp(-d_j / k)`` is part i's share of the surface at a point; a vertex's
weight on a bone is the share of that bone's parts there (taken at ``k / WEIGHT_SHARPNESS``, so each part
moves rigidly on its own side of a blend), the K = 4 largest kept and renormalised. Each part is evaluated
only inside its box grown by :data:`REACH` blend radii, beyond which its share is below ``exp(-REACH)``.

scikit-image's ``measure.marching_cubes`` (Lewiner) meshes the field: closed wherever the field is
positive at the grid's border, which the grown boxes guarantee; three Taubin passes (:func:`_taubin`) then
soften its cell-sized terraces. A process keeps its last few sculpts (:data:`KEPT`), keyed by everything
they are made from (the bones' names and rest frames, the parts, the blend and the cell), so a rig file
edited between calls is meshed afresh and one loaded again in the same process (the desk, a test run) is not;
each call gets its own copies.
"""

from __future__ import annotations

import collections

import numpy as np

__all__ = ["REACH", "WEIGHT_SHARPNESS", "part_distances", "sculpt"]

#: Blend radii beyond a part's surface where its term of the union is dropped: exp(-8) = 3e-4 of a
#: part at the surface, a tenth of a millimetre of surface shift at k = 1 cm, under one cell.
REACH = 8.0

#: The weights' blend is this many times sharper than the surface's: over a blend as wide as the
#: surface's, a jaw's weights would leak into the upper lip and stretch it when the jaw opens.
WEIGHT_SHARPNESS = 4.0

#: Taubin smoothing passes over the marching-cubes mesh: three soften its terraces (well under a cell high)
#: and move the surface by a small fraction of a cell.
SMOOTHING_PASSES = 3

#: Influences per vertex (the shell's K).
INFLUENCES = 4


def _placed(rig, parts):
    """Each part in world coordinates: (kind, centre (3,), rotation (3, 3), sizes) with its bone index."""
    rest = rig.rest()
    placed = []
    for part in parts:
        b = rig.bone_names.index(part.bone)
        R, o = rest[b, :3, :3], rest[b, :3, 3]
        a = o + R @ np.asarray(part.offset_m, float)
        if part.shape == "sphere":
            geo = ("cone", a, a, part.radius_m, part.radius_m)
        elif part.shape == "ellipsoid":
            geo = ("ellipsoid", a, R, np.asarray(part.radii_m, float))
        else:
            end = o + R @ np.asarray(part.to_m, float)
            r1 = part.end_radius_m if part.shape == "cone" else part.radius_m
            geo = ("cone", a, end, part.radius_m, r1)
        placed.append((b, geo))
    return placed


def _box(geo) -> tuple[np.ndarray, np.ndarray]:
    if geo[0] == "ellipsoid":
        _, c, R, radii = geo
        half = np.sqrt((R * radii[None, :]) ** 2 @ np.ones(3))  # the rotated ellipsoid's exact extent
        return c - half, c + half
    _, a, b, r0, r1 = geo
    return np.minimum(a - r0, b - r1), np.maximum(a + r0, b + r1)


def _distance(p: np.ndarray, geo) -> np.ndarray:
    """Signed distance (...,) of points p (..., 3) to a placed part, metres (negative inside)."""
    if geo[0] == "ellipsoid":
        _, c, R, radii = geo
        q = (p - c) @ R  # into the bone frame
        k0 = np.linalg.norm(q / radii, axis=-1)
        k1 = np.linalg.norm(q / radii**2, axis=-1)
        # Quilez's bound k0 (k0 - 1) / k1: exact on the surface and the axes, close near it.
        with np.errstate(invalid="ignore", divide="ignore"):
            d = k0 * (k0 - 1.0) / k1
        return np.where(k1 > 0, d, -radii.min())
    _, a, b, r0, r1 = geo
    return _round_cone(p, a, b, r0, r1)


def _round_cone(p, a, b, r0, r1):
    """Exact distance to the hull of spheres (a, r0) and (b, r1) (Quilez's sdRoundCone)."""
    ba = b - a
    l2 = float(ba @ ba)
    if l2 <= 0.0 or abs(r0 - r1) ** 2 >= l2:  # a sphere, or one sphere inside the other
        big = (a, r0) if r0 >= r1 else (b, r1)
        return np.linalg.norm(p - big[0], axis=-1) - big[1]
    rr = r0 - r1
    a2 = l2 - rr * rr
    pa = p - a
    y = pa @ ba
    z = y - l2
    x2 = np.sum((pa * l2 - y[..., None] * ba) ** 2, axis=-1)
    y2, z2 = y * y * l2, z * z * l2
    k = np.sign(rr) * rr * rr * x2
    side = (np.sqrt(np.maximum(x2 * a2 / l2, 0.0)) + y * rr) / l2 - r0
    d = np.where(np.sign(y) * a2 * y2 < k, np.sqrt(x2 + y2) / l2 - r0, side)
    return np.where(np.sign(z) * a2 * z2 > k, np.sqrt(x2 + z2) / l2 - r1, d)


def part_distances(points: np.ndarray, rig, parts) -> np.ndarray:
    """(N, P) signed distances of points (N, 3) to each part, rest pose, metres."""
    points = np.asarray(points, float)
    return np.stack([_distance(points, geo) for _, geo in _placed(rig, parts)], axis=-1)


def _field(placed, k: float, cell: float):
    """The parts combined in file order on a grid: (field (nx, ny, nz), grid origin (3,)).

    placed : [(carve, geometry, k)]: each part is smoothly added to, or carved from, what the parts before
    it made, over its blend radius k (at most the shell's ``k``), so an eyeball listed after its socket's carve
    sits in the socket.
    """
    reach = REACH * k
    boxes = [_box(geo) for _, geo, _ in placed]
    lo = np.min([b[0] for b in boxes], axis=0) - reach - 2 * cell
    hi = np.max([b[1] for b in boxes], axis=0) + reach + 2 * cell
    shape = np.ceil((hi - lo) / cell).astype(int) + 1
    axes = [lo[i] + cell * np.arange(shape[i]) for i in range(3)]
    field = np.full(shape, reach)  # empty space: outside every part by its reach

    for (carve, geo, kp), (blo, bhi) in zip(placed, boxes):
        # Beyond its box grown by its reach, a part changes the field by under exp(-REACH) of its k.
        i0 = np.maximum(np.floor((blo - REACH * kp - lo) / cell).astype(int), 0)
        i1 = np.minimum(np.ceil((bhi + REACH * kp - lo) / cell).astype(int) + 1, shape)
        sl = tuple(slice(i0[i], i1[i]) for i in range(3))
        grid = np.stack(np.meshgrid(*(axes[i][sl[i]] for i in range(3)), indexing="ij"), axis=-1)
        d = _distance(grid, geo)
        if carve:
            field[sl] = kp * np.logaddexp(field[sl] / kp, -d / kp)
        else:
            field[sl] = -kp * np.logaddexp(-field[sl] / kp, -d / kp)
    return field, lo


def _weights(vertices, placed, n_bones: int, width):
    """(V, K) bone indices and weights: each bone's parts' share of the union at each vertex; ``width`` (P,) the
    parts' weight blend, metres (each part's blend radius / WEIGHT_SHARPNESS)."""
    d = np.stack([_distance(vertices, geo) for _, geo in placed], axis=-1)  # (V, P)
    logits = -d / np.asarray(width, float)
    share = np.exp(logits - logits.max(axis=1, keepdims=True))
    bones = np.array([b for b, _ in placed])
    per_bone = np.zeros((len(vertices), n_bones))
    np.add.at(per_bone.T, bones, share.T)
    kb = min(INFLUENCES, n_bones)
    top = np.argsort(-per_bone, axis=1, kind="stable")[:, :kb]
    w = np.take_along_axis(per_bone, top, axis=1)
    w /= w.sum(axis=1, keepdims=True)
    idx = np.concatenate([top, np.repeat(top[:, :1], INFLUENCES - kb, axis=1)], axis=1)
    weights = np.concatenate([w, np.zeros((len(vertices), INFLUENCES - kb))], axis=1)
    return idx.astype(np.int64), weights


#: Sculpts a process keeps (module docstring): a puppet or two of shells, at most a few MB each.
KEPT = 4
_kept: collections.OrderedDict = collections.OrderedDict()


def sculpt(rig, parts, blend_m: float = 0.01, cell_m: float = 0.004):
    """The shell of ``parts`` on ``rig``'s rest pose, and its skin weights.

    Parameters
    ----------
    rig : kinematics.Rig
    parts : sequence of kinematics.rig.ShellPart
        At least one part that is not carved; every ``bone`` a bone of the rig.
    blend_m : float
        The smooth union's radius k, metres, > 0: two parts closer than ~k melt into one.
    cell_m : float
        Marching-cubes cell, metres, > 0: details under ~2 cells are lost.

    Returns
    -------
    vertices (V, 3), faces (F, 3) int64, normals (V, 3), bone_indices (V, 4) int64, bone_weights (V, 4)
        Shapes and orientation as the module docstring; one closed, outward-facing surface per
        separate lump of parts.

    Raises
    ------
    ValueError
        With no part to add, a non-positive blend or cell, or an unknown bone.
    """
    key = (tuple(rig.bone_names), rig.rest().tobytes(), tuple(parts), float(blend_m), float(cell_m))
    if key not in _kept:
        _kept[key] = _mesh(rig, parts, blend_m, cell_m)
        while len(_kept) > KEPT:
            _kept.popitem(last=False)
    _kept.move_to_end(key)
    return tuple(a.copy() for a in _kept[key])


def _mesh(rig, parts, blend_m: float, cell_m: float):
    from skimage.measure import marching_cubes  # heavy: only when a sculpt is meshed

    k, cell = float(blend_m), float(cell_m)
    if not (k > 0 and cell > 0 and np.isfinite(k) and np.isfinite(cell)):
        raise ValueError(f"blend_m and cell_m: expected positive metres, got {blend_m!r} and {cell_m!r}")
    unknown = sorted({p.bone for p in parts} - set(rig.bone_names))
    if unknown:
        raise ValueError(f"parts: no bone named {', '.join(map(repr, unknown))} (allowed: {', '.join(rig.bone_names)})")
    added = [p for p in parts if not p.carve]
    placed = _placed(rig, added)
    if not placed:
        raise ValueError("parts: every part is carved; a sculpt needs at least one part to add")
    own = [min(k, float(getattr(p, "blend_m", None) or k)) for p in parts]
    ordered = [(p.carve, geo, kp) for p, (_, geo), kp in zip(parts, _placed(rig, parts), own)]
    field, origin = _field(ordered, k, cell)
    verts, faces, normals, _ = marching_cubes(field, level=0.0, spacing=(cell,) * 3, allow_degenerate=False)
    faces = faces.astype(np.int64)
    vertices = _taubin(verts.astype(np.float64) + origin, faces)
    normals = -normals.astype(np.float64)  # skimage's point down the field (inward, f < 0 inside)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    if _signed_volume(vertices, faces) < 0:  # orient counter-clockwise seen from outside
        faces = faces[:, ::-1].copy()
    width = [kp / WEIGHT_SHARPNESS for p, kp in zip(parts, own) if not p.carve]
    idx, w = _weights(vertices, placed, rig.n_bones, width)
    return vertices, faces, normals, idx, w


def _taubin(vertices, faces, passes: int = SMOOTHING_PASSES, lam: float = 0.5, mu: float = -0.53):
    """Taubin's lambda|mu smoothing (1995): each pass moves every vertex ``lam`` of the way to its neighbours'
    mean, then ``mu`` (negative: back out), which damps the cell-sized terraces of marching cubes on gently
    curved forms without shrinking the shape as plain Laplacian smoothing does."""
    edges = np.concatenate([faces[:, [0, 1]], faces[:, [1, 2]], faces[:, [2, 0]]])
    i, j = edges[:, 0], edges[:, 1]  # each edge appears once per direction in a closed mesh
    count = np.maximum(np.bincount(i, minlength=len(vertices)), 1).astype(float)[:, None]
    v = vertices
    for _ in range(passes):
        for step in (lam, mu):
            mean = np.stack([np.bincount(i, weights=v[j, a], minlength=len(v)) for a in range(3)], axis=1) / count
            v = v + step * (mean - v)
    return v


def _signed_volume(vertices, faces) -> float:
    a, b, c = (vertices[faces[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)
