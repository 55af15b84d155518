"""Shell meshes: the puppet's skin as triangle meshes in ``(V, 3)`` / ``(F, 3)`` array form.

Data form
---------
``(vertices, faces, normals)``: ``vertices (V, 3)`` float64 world coordinates in the rig's
rest pose, metres; ``faces (F, 3)`` int64 vertex indices, counter-clockwise seen from
outside (right-hand normals point out); ``normals (V, 3)`` float64 unit vertex normals.

Two sources:

- :func:`tube` generates a foam sleeve around the bones for rigs that have no shell mesh yet
  (the rig file's ``shell: {generate: tube}``);
- :func:`load_mesh` reads a scanned or modelled shell from any file trimesh reads (OBJ, STL,
  PLY, GLB/glTF, OFF, ...). trimesh is imported there only, so importing this module stays light.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np

__all__ = ["ZERO_LENGTH_M", "JOIN_ATOL_M", "STRAIGHT_ANGLE_RAD", "UNIT_MISMATCH_RATIO", "bone_radii", "tube",
           "load_mesh"]

log = logging.getLogger(__name__)

#: Bones shorter than this are points (the rig's zero-length pivot bones, written ``length: 0``):
#: a nanometre is far below any printed part, far above float64 rounding of FK at puppet sizes.
ZERO_LENGTH_M = 1e-9

#: A bone continues its parent's tube when it starts within this distance of the parent's tip:
#: FK rounding at the rig's sizes is ~1e-15 m; a puppeteer's explicit ``attach`` offset is millimetres.
JOIN_ATOL_M = 1e-6

#: ... and turns by less than this from the parent's direction (1 mm over a metre): the tube's
#: rings then stay perpendicular to both bones to well under a shell's modelling precision.
STRAIGHT_ANGLE_RAD = 1e-3

#: A loaded mesh whose size differs from the rig's by this factor or more is in other units (a
#: shell in millimetres on a rig in metres is 1000x); a real shell is within ~10x of its bones.
UNIT_MISMATCH_RATIO = 100.0


# --------------------------------------------------------------------------- tube


def _chains(rig, rest: np.ndarray) -> tuple[list[list[int]], list[int]]:
    """Group bones into straight chains (one capsule each) and isolated points (one sphere each).

    A positive-length bone continues the chain of its nearest positive-length ancestor (through
    any zero-length bones between) when it starts at that ancestor's tip and runs in the same
    direction, and the ancestor has not been continued by an earlier sibling (file order). A
    zero-length bone gets a sphere only where no positive-length bone starts or ends (a rig of
    pivots only, or a pivot attached off its parent with no child of length).
    """
    lengths = np.array([b.length for b in rig.bones])
    origins, dirs = rest[:, :3, 3], rest[:, :3, 0]
    tips = origins + dirs * lengths[:, None]
    positive = lengths > ZERO_LENGTH_M
    parents = [b.parent for b in rig.bones]

    def depth(i):
        d = 0
        while parents[i] >= 0:
            i, d = parents[i], d + 1
        return d

    order = sorted(range(rig.n_bones), key=lambda i: (depth(i), i))
    chain_of: dict[int, int] = {}
    chains: list[list[int]] = []
    continued: set[int] = set()
    cos_straight = np.cos(STRAIGHT_ANGLE_RAD)
    for b in order:
        if not positive[b]:
            continue
        p = parents[b]
        while p >= 0 and not positive[p]:
            p = parents[p]
        if (
            p >= 0
            and p not in continued
            and np.linalg.norm(origins[b] - tips[p]) <= JOIN_ATOL_M
            and float(dirs[p] @ dirs[b]) >= cos_straight
        ):
            continued.add(p)
            chain_of[b] = chain_of[p]
            chains[chain_of[b]].append(b)
        else:
            chain_of[b] = len(chains)
            chains.append([b])
    ends = [origins[b] for b in order if positive[b]] + [tips[b] for b in order if positive[b]]
    points: list[int] = []
    for b in order:
        if positive[b]:
            continue
        covered = any(np.linalg.norm(origins[b] - e) <= JOIN_ATOL_M for e in ends)
        if not covered:
            points.append(b)
            ends.append(origins[b])  # one sphere per point, however many pivots share it
    return chains, points


def _capsule(centers: np.ndarray, t: np.ndarray, u: np.ndarray, radii: np.ndarray,
             ring_segments: int, cap_rings: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A closed surface of revolution: a tube through ``centers`` capped by hemispheres (a rounded cone).

    centers : (n_rings, 3) ring centres along the axis ``t`` (unit (3,)), first to last; ``u`` (3,)
        a unit vector perpendicular to ``t`` where each ring's vertex 0 lies. One centre gives a sphere.
    radii : (n_rings,) ring radii, metres; the caps are hemispheres of the first and the last.
    Returns vertices (V, 3), faces (F, 3) (outward, counter-clockwise), normals (V, 3), with
    V = 2 + ring_segments * (n_rings + 2 cap_rings) and F = 2 ring_segments (n_rings + 2 cap_rings).
    """
    v = np.cross(t, u)
    a = 2.0 * np.pi * np.arange(ring_segments) / ring_segments
    radial = np.cos(a)[:, None] * u + np.sin(a)[:, None] * v  # (S, 3)
    phi = 0.5 * np.pi * np.arange(1, cap_rings + 1) / (cap_rings + 1)  # latitudes from the equator
    r0, r1 = float(radii[0]), float(radii[-1])
    # The side's outward normal leans back along the axis by the profile's slope (a cone's normal).
    x = (centers - centers[0]) @ t
    slope = np.gradient(radii, x) if len(centers) > 1 else np.zeros(1)
    side_nrm = 1.0 / np.sqrt(1.0 + slope**2)
    # Profile of the rings, pole to pole: centre, ring radius, axial and radial parts of the normal.
    start, end = centers[0], centers[-1]
    ring_c = np.concatenate([
        start - r0 * np.sin(phi[::-1])[:, None] * t,
        centers,
        end + r1 * np.sin(phi)[:, None] * t,
    ])
    ring_rho = np.concatenate([r0 * np.cos(phi[::-1]), radii, r1 * np.cos(phi)])
    ring_nt = np.concatenate([-np.sin(phi[::-1]), -slope * side_nrm, np.sin(phi)])
    ring_nr = np.concatenate([np.cos(phi[::-1]), side_nrm, np.cos(phi)])
    n_rings = len(ring_c)
    ring_pos = ring_c[:, None, :] + ring_rho[:, None, None] * radial[None]
    ring_nrm = ring_nt[:, None, None] * t + ring_nr[:, None, None] * radial[None]
    vertices = np.concatenate([(start - r0 * t)[None], ring_pos.reshape(-1, 3), (end + r1 * t)[None]])
    normals = np.concatenate([-t[None], ring_nrm.reshape(-1, 3), t[None]])

    S = ring_segments
    j = np.arange(S)
    jn = (j + 1) % S
    i = np.arange(n_rings - 1)[:, None]
    a0 = 1 + i * S + j  # ring i, segment j
    a1 = 1 + i * S + jn
    b0 = a0 + S  # ring i + 1
    b1 = a1 + S
    quads = np.concatenate([np.stack([a0, a1, b1], -1), np.stack([a0, b1, b0], -1)], axis=1).reshape(-1, 3)
    last = len(vertices) - 1
    first_ring, last_ring = 1 + j, 1 + (n_rings - 1) * S + j
    start_fan = np.stack([np.zeros(S, dtype=int), 1 + jn, first_ring], -1)
    end_fan = np.stack([last_ring, 1 + (n_rings - 1) * S + jn, np.full(S, last)], -1)
    faces = np.concatenate([start_fan, quads, end_fan]).astype(np.int64)
    return vertices, faces, normals


def bone_radii(rig, radius: float = 0.02, bone_radius=None) -> np.ndarray:
    """(B,) float64 each bone's tube radius at its joint: ``bone_radius[name]`` where named, else ``radius``.

    Raises ValueError on a name that is no bone of the rig, or a radius that is not a positive number.
    """
    radii = np.full(rig.n_bones, float(radius))
    for name, r in dict(bone_radius or {}).items():
        if name not in rig.bone_names:
            raise ValueError(f"bone_radius: no bone named {name!r} (allowed: {', '.join(rig.bone_names)})")
        radii[rig.bone_names.index(name)] = float(r)
    if not np.all(np.isfinite(radii)) or np.any(radii <= 0.0):
        raise ValueError(f"radius: expected positive numbers of metres, got {radius!r} and {bone_radius!r}")
    return radii


def tube(rig, radius: float = 0.02, ring_segments: int = 16, rings_per_bone: int = 8,
         cap_rings: int | None = None, *, taper: float = 0.0,
         bone_radius=None, joint_grading: float = 0.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A smooth, closed foam sleeve around the bones in the rest pose, thick at the joints.

    Bones are grouped into straight chains: a bone that starts at its parent's tip (through
    zero-length pivot bones) and runs on in the same direction continues the parent's chain.
    Each chain is one rounded cone: rings of ``ring_segments`` vertices at ``rings_per_bone`` even
    steps along every bone of the chain (so a ring lies exactly at each joint), closed by
    hemispheres at both ends. Along bone ``b`` the ring at fraction ``s`` of its length (0 at its
    joint, 1 at its tip) has radius ``r_b (1 - taper s)``: thickest at the joint, tapering toward the
    tip, where the next bone's joint ring (``r_child``) swells again; the chain's last ring, at its
    last bone's tip, is ``r_b (1 - taper)``. ``r_b`` is ``bone_radius[name]``, else ``radius``.
    Where a chain bends, branches, or a bone is attached off its parent's tip (the face parts of
    ``head.yaml``), the next bone starts a new rounded cone: they overlap at the joint, and their
    union is a rounded joint. Each is a separate closed component; the components are not merged
    into one surface. A zero-length bone at no end of a bone of length gets a sphere of its radius.

    Parameters
    ----------
    rig : kinematics.Rig
        The rig; its rest pose ``rig.rest()`` places the tube.
    radius : float
        Radius in metres, > 0, of bones not in ``bone_radius``. With ``taper=0`` every rest-pose
        vertex lies at this distance from the nearest bone segment of its capsule.
    ring_segments : int
        Vertices per ring, >= 3.
    rings_per_bone : int
        Ring intervals along each bone, >= 1.
    cap_rings : int, optional
        Rings on each hemisphere between its equator and its pole, >= 1; default
        ``max(2, ring_segments // 4)``.
    taper : float
        In [0, 1): how much of its radius a bone loses from its joint to its tip (0: a capsule).
    bone_radius : mapping of str to float, optional
        Radius at the joint, metres, per bone name.
    joint_grading : float
        In [0, 1]: how much the rings crowd toward each bone's ends (its joint and its tip, the next
        joint). Ring k of n sits at ``s = (1 - g) k/n + g (1 - cos(pi k/n)) / 2``: 0 is even steps; at
        0.6 the rings at the joints are ~2.5x closer than at mid-bone, where a twisted joint's skin turns
        (DQS turns each ring by its share of the twist: few rings there shear the quads into ridges).

    Returns
    -------
    vertices : (V, 3) float64
        Rest-pose positions, world coordinates, metres.
    faces : (F, 3) int64
        Triangles, counter-clockwise seen from outside; every edge is shared by exactly two
        faces (each component is closed and manifold).
    normals : (V, 3) float64
        Unit outward normals of the ideal surface of revolution at each vertex.

    Raises
    ------
    ValueError
        On a non-positive or non-finite radius, an unknown bone name, a taper outside [0, 1),
        or too few segments or rings.
    """
    radii = bone_radii(rig, radius, bone_radius)
    taper = float(taper)
    if not 0.0 <= taper < 1.0:
        raise ValueError(f"taper: expected a fraction in [0, 1), got {taper}")
    if not 0.0 <= joint_grading <= 1.0:
        raise ValueError(f"joint_grading: expected a fraction in [0, 1], got {joint_grading}")
    cap_rings = max(2, ring_segments // 4) if cap_rings is None else cap_rings
    for name, value, least in (("ring_segments", ring_segments, 3), ("rings_per_bone", rings_per_bone, 1),
                               ("cap_rings", cap_rings, 1)):
        if int(value) != value or value < least:
            raise ValueError(f"{name}: expected an integer >= {least}, got {value!r}")
    ring_segments, rings_per_bone, cap_rings = int(ring_segments), int(rings_per_bone), int(cap_rings)
    rest = rig.rest()
    lengths = np.array([b.length for b in rig.bones])
    origins, dirs, normal_axes = rest[:, :3, 3], rest[:, :3, 0], rest[:, :3, 1]
    chains, points = _chains(rig, rest)
    even = np.arange(rings_per_bone) / rings_per_bone
    steps = (1.0 - joint_grading) * even + joint_grading * 0.5 * (1.0 - np.cos(np.pi * even))
    parts = []
    for chain in chains:
        last = chain[-1]
        centers = np.concatenate(
            [origins[b] + np.outer(steps * lengths[b], dirs[b]) for b in chain]
            + [(origins[last] + lengths[last] * dirs[last])[None]]
        )
        rho = np.concatenate([radii[b] * (1.0 - taper * steps) for b in chain] + [[radii[last] * (1.0 - taper)]])
        parts.append(_capsule(centers, dirs[chain[0]], normal_axes[chain[0]], rho, ring_segments, cap_rings))
    for b in points:
        parts.append(_capsule(origins[b][None], dirs[b], normal_axes[b], radii[b:b + 1], ring_segments, cap_rings))
    vertices, faces, normals, offset = [], [], [], 0
    for v, f, n in parts:
        vertices.append(v)
        faces.append(f + offset)
        normals.append(n)
        offset += len(v)
    if not parts:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64), np.zeros((0, 3))
    return np.concatenate(vertices), np.concatenate(faces), np.concatenate(normals)


# --------------------------------------------------------------------------- files


def load_mesh(path, rig=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Read a shell mesh from any format trimesh reads (OBJ, STL, PLY, GLB/glTF, OFF, ...).

    A file holding a scene of several meshes is flattened into one mesh, with each node's
    transform applied. trimesh merges duplicate vertices (STL stores every triangle's own three).

    Parameters
    ----------
    path : str or Path
        The mesh file; coordinates in metres, in the rig's world frame at the rest pose.
    rig : kinematics.Rig, optional
        When given, the mesh's size is checked against the rig's rest pose: a mesh
        UNIT_MISMATCH_RATIO times larger or smaller than the bones is refused as being in
        other units (e.g. millimetres).

    Returns
    -------
    vertices : (V, 3) float64
        Positions, metres.
    faces : (F, 3) int64
        Triangles (polygons are triangulated by trimesh).
    normals : (V, 3) float64
        Unit vertex normals (area-weighted face normals as trimesh computes them).

    Raises
    ------
    FileNotFoundError
        If the file does not exist.
    ValueError
        If trimesh cannot read it, it holds no triangles, or its size does not fit the rig.
        The message names the file and the fix.
    """
    import trimesh  # heavy: only here

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such mesh file; check the rig's `shell.mesh` path "
                                "(relative paths are from the rig file's folder)")
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many kinds for unreadable files
        raise ValueError(f"{path}: trimesh could not read it as a mesh ({type(exc).__name__}: {exc});"
                         " export it as OBJ, STL, PLY or GLB") from exc
    faces = np.asarray(getattr(mesh, "faces", np.zeros((0, 3))), dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise ValueError(f"{path}: holds no triangles (a point cloud or an empty scene);"
                         " export the shell as a surface mesh")
    vertices = np.array(mesh.vertices, dtype=np.float64)
    normals = np.array(mesh.vertex_normals, dtype=np.float64)
    if rig is not None:
        _check_scale(path, vertices, rig)
    return vertices, faces.copy(), normals


def _check_scale(path: Path, vertices: np.ndarray, rig) -> None:
    rest = rig.rest()
    points = np.concatenate([rest[:, :3, 3], rig.tips(rest)])
    rig_size = float(np.linalg.norm(np.ptp(points, axis=0)))
    mesh_size = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    if rig_size <= ZERO_LENGTH_M or mesh_size <= ZERO_LENGTH_M:
        return
    ratio = mesh_size / rig_size
    if ratio >= UNIT_MISMATCH_RATIO or ratio <= 1.0 / UNIT_MISMATCH_RATIO:
        raise ValueError(
            f"{path}: the mesh spans {mesh_size:.4g} but the rig {rig.name!r} spans {rig_size:.4g} m"
            f" ({ratio:.3g}x): it looks like other units; export the shell in metres"
            f" (scale by {1.0 / ratio:.3g}) in the rig's rest pose"
        )
    if ratio >= 10.0 or ratio <= 0.1:
        log.warning("%s: the mesh is %.3gx the size of rig %r's bones; check its units", path, ratio, rig.name)
