"""A rig's cages on its shell: which shell vertices each cage carries, their coordinates, and the posed result.

Data form
---------
:class:`CagePart` (one per ``cages:`` entry, built once per shell by :func:`cage_parts`): the rest cage
``rest (C, 3)`` float64 metres and ``faces (G, 3)`` int64; the shell vertices it carries ``carried (n,)`` int64;
their mean-value coordinates ``phi (n, C)`` (:func:`skin_preview.cage.mean_value_coordinates`, at rest) and
``mask (n,)`` in (0, 1]; and the cage vertices' own skinning, ``bone_indices (C, K)`` / ``bone_weights (C, K)``.

Per frame (:func:`apply_cages`): each cage vertex is posed by linear blending of its bones' rest-to-posed
transforms, the carried vertices go to ``phi @ posed_cage``, and each is mixed with its skinned position by
its mask: ``skinned + mask (caged - skinned)``. Outside every cage the shell is the skinned one, unchanged.

The mask: 0 outside the cage (generalised winding number below 1/2), and inside a smoothstep of the
distance to the cage's surface over ``falloff_m``: 0 on the surface, 1 from ``falloff_m`` deep on. So the
cage takes over smoothly, and a carried vertex near the cage's surface is mostly skinned.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinematics import ConfigError, Rig
from skin_preview.cage import mean_value_coordinates, negative_coordinates

__all__ = ["CagePart", "apply_cages", "cage_mask", "cage_parts", "inside_cage", "posed_cage", "read_cage_obj",
           "surface_distance"]


@dataclass(frozen=True, eq=False)
class CagePart:
    """One cage's hold on the shell (shapes in the module docstring)."""

    name: str
    rest: np.ndarray
    faces: np.ndarray
    carried: np.ndarray
    phi: np.ndarray
    mask: np.ndarray
    bone_indices: np.ndarray
    bone_weights: np.ndarray


def read_cage_obj(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (C, 3), faces (G, 3))`` of an OBJ in file order (``v`` and ``f`` lines; polygons fanned), so the
    rig file's cage vertex numbers are the file's (0 = the first ``v``). Raises ValueError naming the line."""
    vertices, faces = [], []
    for number, line in enumerate(Path(path).read_text().splitlines(), start=1):
        words = line.split("#", 1)[0].split()
        if not words:
            continue
        try:
            if words[0] == "v":
                vertices.append([float(w) for w in words[1:4]])
            elif words[0] == "f":
                corners = [int(w.split("/")[0]) for w in words[1:]]
                corners = [c - 1 if c > 0 else len(vertices) + c for c in corners]
                faces += [[corners[0], corners[k], corners[k + 1]] for k in range(1, len(corners) - 1)]
        except ValueError:
            raise ValueError(f"line {number}: {line.strip()!r} is not a vertex `v x y z` or a face `f a b c`") from None
    v, f = np.array(vertices, dtype=np.float64).reshape(-1, 3), np.array(faces, dtype=np.int64).reshape(-1, 3)
    if len(f) and (f.min() < 0 or f.max() >= len(v)):
        raise ValueError(f"a face names vertex {int(f.max()) + 1} of {len(v)}")
    return v, f


def inside_cage(points, cage_vertices, cage_faces) -> np.ndarray:
    """``(N,)`` bool: the generalised winding number of each point is above 1/2 (solid angles, Van Oosterom &
    Strackee 1983), whichever way the cage is wound."""
    x = np.asarray(points, dtype=np.float64)
    tri = np.asarray(cage_vertices, dtype=np.float64)[np.asarray(cage_faces)]  # (G, 3, 3)
    a, b, c = (tri[None, :, k, :] - x[:, None, :] for k in range(3))  # (N, G, 3)
    la, lb, lc = (np.linalg.norm(e, axis=-1) for e in (a, b, c))
    det = np.einsum("...i,...i->...", a, np.cross(b, c))
    dots = (la * lb * lc + np.einsum("...i,...i->...", a, b) * lc + np.einsum("...i,...i->...", a, c) * lb
            + np.einsum("...i,...i->...", b, c) * la)
    winding = 2.0 * np.arctan2(det, dots).sum(axis=1) / (4.0 * np.pi)
    return np.abs(winding) > 0.5


def surface_distance(points, cage_vertices, cage_faces) -> np.ndarray:
    """``(N,)`` distance of each point to the nearest cage triangle, m (closest point on a triangle, Ericson 2005:
    the plane's foot when it falls inside, else the nearest of the three edges)."""
    x = np.asarray(points, dtype=np.float64)[:, None, :]
    tri = np.asarray(cage_vertices, dtype=np.float64)[np.asarray(cage_faces)]
    p0, e1, e2 = tri[:, 0], tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    n = np.cross(e1, e2)
    n = n / np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    rel = x - p0
    foot = rel - np.einsum("ngi,gi->ng", rel, n)[..., None] * n  # in the plane, relative to p0
    # barycentric (u along e1, v along e2) of the foot
    d11, d12, d22 = (np.einsum("gi,gi->g", a, b) for a, b in ((e1, e1), (e1, e2), (e2, e2)))
    f1, f2 = np.einsum("ngi,gi->ng", foot, e1), np.einsum("ngi,gi->ng", foot, e2)
    den = np.maximum(d11 * d22 - d12 * d12, 1e-300)
    u, v = (d22 * f1 - d12 * f2) / den, (d11 * f2 - d12 * f1) / den
    inside = (u >= 0) & (v >= 0) & (u + v <= 1)
    best = np.where(inside, np.abs(np.einsum("ngi,gi->ng", rel, n)), np.inf)
    for a, b in ((tri[:, 0], tri[:, 1]), (tri[:, 1], tri[:, 2]), (tri[:, 2], tri[:, 0])):
        ab = b - a
        t = np.clip(np.einsum("ngi,gi->ng", x - a, ab) / np.maximum(np.einsum("gi,gi->g", ab, ab), 1e-300), 0, 1)
        best = np.minimum(best, np.linalg.norm(x - (a + t[..., None] * ab), axis=-1))
    return best.min(axis=1)


def cage_mask(points, cage_vertices, cage_faces, falloff_m: float) -> np.ndarray:
    """``(N,)`` in [0, 1]: 0 outside the cage, inside a smoothstep of the depth below its surface over ``falloff_m``."""
    inside = inside_cage(points, cage_vertices, cage_faces)
    mask = np.zeros(len(inside))
    if inside.any():
        depth = surface_distance(np.asarray(points)[inside], cage_vertices, cage_faces)
        t = np.clip(depth / falloff_m, 0.0, 1.0) if falloff_m > 0 else np.ones_like(depth)
        mask[inside] = t * t * (3.0 - 2.0 * t)
    return mask


def _drivers(cage, n_cage: int, rig: Rig, where: str) -> tuple[np.ndarray, np.ndarray]:
    """``(C, K)`` bone indices and weights of the cage vertices (its default, then the listed ones)."""
    K = max(len(d.bones) for d in [cage.default, *(d for _, d in cage.vertices)])
    idx, w = np.zeros((n_cage, K), dtype=np.int64), np.zeros((n_cage, K))

    def put(rows, driver):
        for k, (bone, weight) in enumerate(driver.bones):
            idx[rows, k], w[rows, k] = rig.bone_index(bone), weight

    put(slice(None), cage.default)
    for rows, driver in cage.vertices:
        bad = [i for i in rows if i >= n_cage]
        if bad:
            raise ConfigError([f"{where}.vertices: cage vertex {bad[0]}: {cage.mesh.name} has {n_cage} vertices, "
                               f"0 .. {n_cage - 1}"])
        idx[list(rows)], w[list(rows)] = 0, 0.0
        put(list(rows), driver)
    return idx, w


def cage_parts(rig: Rig, vertices, bone_indices, bone_weights) -> tuple[CagePart, ...]:
    """The rig's cages on a rest shell ``vertices (V, 3)`` skinned by ``bone_indices / bone_weights (V, K)``."""
    parts = []
    for cage in rig.cages:
        where = f"{Path(rig.path).name}: cages.{cage.name}"
        try:
            rest, faces = read_cage_obj(cage.mesh)
            mask = cage_mask(vertices, rest, faces, cage.falloff_m)
        except FileNotFoundError:
            raise ConfigError([f"{where}.mesh: {cage.mesh} does not exist"]) from None
        except ValueError as exc:
            raise ConfigError([f"{where}.mesh: {cage.mesh.name}: {exc}"]) from None
        if cage.part_bones is not None:
            heaviest = bone_indices[np.arange(len(vertices)), np.argmax(bone_weights, axis=1)]
            mask[~np.isin(heaviest, [rig.bone_index(b) for b in cage.part_bones])] = 0.0
        carried = np.flatnonzero(mask > 0)
        try:
            phi = mean_value_coordinates(vertices[carried], rest, faces)
        except ValueError as exc:  # a cage that is not closed
            raise ConfigError([f"{where}.mesh: {cage.mesh.name}: {exc}"]) from None
        rows, worst = negative_coordinates(phi, tol=1e-6)
        if len(rows):  # told, not refused: the cage still works, with a cage vertex pulling those points backwards
            print(f"note: {where}: {len(rows)} carried vertices have negative mean-value coordinates (down to "
                  f"{worst[0]:.2f}): the cage is not convex there; split it or make it convex")
        idx, w = _drivers(cage, len(rest), rig, where)
        parts.append(CagePart(cage.name, rest, faces, carried, phi, mask[carried], idx, w))
    return tuple(parts)


def posed_cage(part: CagePart, rest_world, posed_world) -> np.ndarray:
    """``(..., C, 3)``: the cage's vertices moved by their bones (linear blending of rest-to-posed transforms)."""
    rest_world = np.asarray(rest_world, dtype=np.float64)
    posed_world = np.asarray(posed_world, dtype=np.float64)
    inverse = np.linalg.inv(rest_world)[part.bone_indices]
    moves = posed_world[..., part.bone_indices, :, :] @ inverse  # (..., C, K, 4, 4)
    blended = np.einsum("ck,...ckij->...cij", part.bone_weights, moves)
    return np.einsum("...cij,cj->...ci", blended[..., :3, :3], part.rest) + blended[..., :3, 3]


def apply_cages(parts, skinned, rest_world, posed_world) -> np.ndarray:
    """The skinned shell ``(V, 3)`` or ``(T, V, 3)`` with each cage's carried vertices mixed toward the cage."""
    if not parts:
        return skinned
    out = np.array(skinned, dtype=np.float64)
    for part in parts:
        caged = part.phi @ posed_cage(part, rest_world, posed_world)  # (..., n, 3)
        held = out[..., part.carried, :]
        out[..., part.carried, :] = held + part.mask[:, None] * (caged - held)
    return out
