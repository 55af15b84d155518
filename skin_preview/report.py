"""Skinning artifacts of a show, per joint: volume change, collapse and bulge of the shell.

Data form
---------
In: a rig, its :class:`~skin_preview.shell.ShellMesh`, show ``times (T,)`` seconds and
``angles (T, J)`` radians (``Show.sample(times)``). Out: a list of :class:`ArtifactRow`, one per
moving joint and method (the chosen one, then LBS as the reference), plus an ``(all joints)``
row per method for the show as written; and a rich ``Table`` of them.

Each joint's rows come from its own motion alone: the joint follows the show while every other
joint stays at rest (0), so an artifact is charged to the joint that causes it. Joints that do
not move in the show get no row. The ``(all joints)`` rows pose every joint as the show does and
take the worst over all joints' bands.

Measures, worst over the frames (the frame's show time is kept):

``volume_change``
    ``V(t) / V(rest) - 1`` of the whole shell, the worst by magnitude. ``V`` by the divergence
    theorem, ``sum over faces of a . (b x c) / 6``; on a shell of several closed components
    (the tube's capsules) that sums their volumes. None when the shell is not closed (an edge not
    shared by exactly two faces) or has no volume: the sum then depends on the origin.
``collapse``
    The thinnest cross-section near the joint relative to rest (1 = as at rest, 0 = pinched to
    the bones, the LBS "candy wrapper" of a 180 degree twist). The joint's *band* is the rest
    vertices within ``BAND_HALF_WIDTH`` rest radii of the joint centre along the joint bone's
    axis (its rest tangent) and within ``BAND_RADIUS`` rest radii of that axis, where the rest
    radius ``r0`` is the distance from the joint centre to the nearest shell vertex. The band is
    cut into ``BAND_SLICES`` slices along the axis; a slice's radius is the mean distance of its
    vertices from the posed skeleton (the nearest bone segment); ``collapse`` is the smallest
    ratio of a slice's posed radius to its rest radius.
``bulge``
    The largest distance of a band vertex from the posed skeleton relative to its own rest
    distance (1 = as at rest). Above 1 on the outside of a bend: DQS swells it (on a tube at a
    150 degree bend, about 1.3 to 1.4). Band vertices closer to the bones than half the band's
    median rest distance (the inside of overlapping capsules) are left out of this ratio.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from kinematics import Rig

from skin_preview.shell import ShellMesh
from skin_preview.skinning import skin

__all__ = ["BAND_HALF_WIDTH", "BAND_RADIUS", "BAND_SLICES", "ArtifactRow", "artifact_report", "artifact_rows",
           "artifact_table", "closed", "enclosed_volume"]

#: Half the band's length along the joint axis, in rest radii: blend weights (falloff 4) give the
#: far bone 1/5 of the weight one radius from the joint, so the blend, and its artifacts, lie within it.
BAND_HALF_WIDTH = 2.0
#: Band vertices lie within this many rest radii of the joint axis: the shell around the joint,
#: not a neighbouring limb that passes by.
BAND_RADIUS = 2.0
BAND_SLICES = 5
#: A joint that turns less than this (radians) over the show gets no row.
STILL_RAD = 1e-6
#: Volumes below this (m^3, a 0.1 mm cube) are no volume.
MIN_VOLUME_M3 = 1e-12
#: Bulge ratios only for band vertices at least this fraction of the band's median rest distance.
BULGE_MIN_REST_FRACTION = 0.5

ALL_JOINTS = "(all joints)"


@dataclass(frozen=True)
class ArtifactRow:
    """One joint (or ``(all joints)``) under one skinning method; ratios as in the module docstring."""

    joint: str
    method: str
    motion_deg: tuple[float, float]  # the joint's range over the show, degrees
    volume_change: float | None      # V/V0 - 1, worst by magnitude; None for an open shell
    volume_t: float | None
    collapse: float                  # min slice radius / rest (NaN: no shell near the joint)
    collapse_t: float
    bulge: float                     # max vertex distance / rest
    bulge_t: float


# --------------------------------------------------------------------------- geometry


def closed(faces: np.ndarray) -> bool:
    """True when every undirected edge of ``faces (F, 3)`` is shared by exactly two faces."""
    f = np.asarray(faces)
    if len(f) == 0:
        return False
    edges = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return bool(np.all(counts == 2))


def enclosed_volume(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Signed volume, m^3, of closed triangle meshes: vertices (..., V, 3), faces (F, 3) -> (...)."""
    v = np.asarray(vertices, dtype=np.float64)
    a, b, c = v[..., faces[:, 0], :], v[..., faces[:, 1], :], v[..., faces[:, 2], :]
    return np.einsum("...fi,...fi->...", a, np.cross(b, c)) / 6.0


def _skeleton_distance(points: np.ndarray, world: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Distance of points (T, n, 3) to the nearest bone segment of world (T, B, 4, 4) -> (T, n)."""
    origins, dirs = world[..., :3, 3], world[..., :3, 0]                    # (T, B, 3)
    rel = points[:, :, None, :] - origins[:, None, :, :]                    # (T, n, B, 3)
    s = np.clip(np.einsum("tnbi,tbi->tnb", rel, dirs), 0.0, lengths)        # (T, n, B)
    d = np.linalg.norm(rel - s[..., None] * dirs[:, None, :, :], axis=-1)
    return d.min(axis=-1)


@dataclass(frozen=True)
class _Band:
    vertices: np.ndarray   # (n,) indices into the shell
    slices: list[np.ndarray]  # indices into `vertices`, one array per non-empty slice
    rest: np.ndarray       # (n,) rest distances from the skeleton
    bulge_mask: np.ndarray  # (n,) bool


def _band(rig: Rig, shell: ShellMesh, joint: int, rest: np.ndarray, lengths: np.ndarray) -> _Band | None:
    bone = rig.joints[joint].bone
    centre, axis = rest[bone, :3, 3], rest[bone, :3, 0]
    rel = shell.vertices - centre
    r0 = float(np.min(np.linalg.norm(rel, axis=1)))
    if r0 <= 0.0:
        return None
    s = rel @ axis
    radial = np.linalg.norm(rel - s[:, None] * axis, axis=1)
    half = BAND_HALF_WIDTH * r0
    inside = np.flatnonzero((np.abs(s) <= half) & (radial <= BAND_RADIUS * r0))
    if len(inside) == 0:
        return None
    bins = np.minimum(((s[inside] + half) / (2 * half) * BAND_SLICES).astype(int), BAND_SLICES - 1)
    slices = [np.flatnonzero(bins == k) for k in range(BAND_SLICES)]
    rho0 = _skeleton_distance(shell.vertices[inside][None], rest[None], lengths)[0]
    return _Band(inside, [sl for sl in slices if len(sl)], rho0,
                 rho0 >= BULGE_MIN_REST_FRACTION * float(np.median(rho0)))


def _band_measures(band: _Band, deformed: np.ndarray, world: np.ndarray, lengths: np.ndarray):
    """(collapse (T,), bulge (T,)) of one band over frames deformed (T, V, 3), world (T, B, 4, 4)."""
    rho = _skeleton_distance(deformed[:, band.vertices], world, lengths)   # (T, n)
    ratios = [rho[:, sl].mean(axis=1) / max(band.rest[sl].mean(), 1e-300) for sl in band.slices]
    collapse = np.min(np.stack(ratios), axis=0)
    if np.any(band.bulge_mask):
        bulge = np.max(rho[:, band.bulge_mask] / band.rest[band.bulge_mask], axis=1)
    else:
        bulge = np.full(len(rho), np.nan)
    return collapse, bulge


# --------------------------------------------------------------------------- report


def artifact_rows(rig: Rig, shell: ShellMesh, times, angles, method: str = "dqs",
                  reference: str = "lbs") -> list[ArtifactRow]:
    """Artifact rows for ``method`` and ``reference`` (skipped when equal) over a show's frames.

    times : (T,) float seconds; angles : (T, J) float radians. See the module docstring.
    """
    times = np.asarray(times, dtype=np.float64).reshape(-1)
    angles = np.asarray(angles, dtype=np.float64).reshape(len(times), rig.n_joints)
    if len(times) == 0:
        raise ValueError("times: expected at least one frame")
    methods = [method] if reference in (None, method) else [method, reference]
    rest = rig.rest()
    lengths = np.array([b.length for b in rig.bones], dtype=np.float64)
    faces = shell.faces
    v0 = float(enclosed_volume(shell.vertices, faces)) if closed(faces) else 0.0
    has_volume = abs(v0) > MIN_VOLUME_M3
    moving = [j for j in range(rig.n_joints) if np.max(np.abs(angles[:, j])) > STILL_RAD]
    bands = {j: _band(rig, shell, j, rest, lengths) for j in moving}

    def measure(name, motion, poses, band_joints):
        world = rig.forward(poses)
        for m in methods:
            deformed = skin(shell.vertices, shell.bone_indices, shell.bone_weights, rest, world, m)
            if has_volume:
                change = enclosed_volume(deformed, faces) / v0 - 1.0
                k = int(np.argmax(np.abs(change)))
                volume, volume_t = float(change[k]), float(times[k])
            else:
                volume = volume_t = None
            collapse = np.full(len(times), np.nan)
            bulge = np.full(len(times), np.nan)
            for j in band_joints:
                if bands[j] is None:
                    continue
                c, b = _band_measures(bands[j], deformed, world, lengths)
                collapse, bulge = np.fmin(collapse, c), np.fmax(bulge, b)
            kc = int(np.nanargmin(collapse)) if np.any(np.isfinite(collapse)) else 0
            kb = int(np.nanargmax(bulge)) if np.any(np.isfinite(bulge)) else 0
            rows.append(ArtifactRow(name, m, motion, volume, volume_t, float(collapse[kc]), float(times[kc]),
                                    float(bulge[kb]), float(times[kb])))

    rows: list[ArtifactRow] = []
    for j in moving:
        poses = np.zeros_like(angles)
        poses[:, j] = angles[:, j]
        motion = (math.degrees(angles[:, j].min()), math.degrees(angles[:, j].max()))
        measure(rig.joints[j].name, motion, poses, [j])
    if moving:
        measure(ALL_JOINTS, (math.nan, math.nan), angles, moving)
    return rows


def _ratio(value: float, bad_below: float | None = None, bad_above: float | None = None) -> str:
    if not math.isfinite(value):
        return "-"
    text = f"{value:.2f}"
    if (bad_below is not None and value < bad_below) or (bad_above is not None and value > bad_above):
        return f"[bold red]{text}[/]"
    return text


#: Table highlights: a cross-section under 70 % of rest, a swelling over 20 %, a volume change over 10 %.
COLLAPSE_WARN, BULGE_WARN, VOLUME_WARN = 0.7, 1.2, 0.10


def artifact_table(rows: Sequence[ArtifactRow], title: str = "skinning artifacts"):
    """A rich Table of rows: one line per joint and method, worst values in red."""
    from rich.table import Table

    table = Table(title=title, title_justify="left")
    for col, justify in (("joint", "left"), ("motion deg", "right"), ("method", "left"), ("volume", "right"),
                         ("min radius", "right"), ("max bulge", "right"), ("worst at s", "right")):
        table.add_column(col, justify=justify)
    previous = None
    for row in rows:
        first = row.joint != previous
        previous = row.joint
        if row.volume_change is None:
            volume = "n/a (open)"
        else:
            volume = f"{100 * row.volume_change:+.1f} %"
            if abs(row.volume_change) > VOLUME_WARN:
                volume = f"[bold red]{volume}[/]"
        motion = "" if not first or not math.isfinite(row.motion_deg[0]) else \
            f"{row.motion_deg[0]:.0f} .. {row.motion_deg[1]:.0f}"
        table.add_row(row.joint if first else "", motion, row.method, volume,
                      _ratio(row.collapse, bad_below=COLLAPSE_WARN), _ratio(row.bulge, bad_above=BULGE_WARN),
                      f"{row.collapse_t:.2f} / {row.bulge_t:.2f}", end_section=False)
    return table


def artifact_report(rig: Rig, shell: ShellMesh, times, angles, method: str = "dqs", reference: str = "lbs",
                    title: str | None = None):
    """``(rows, table)``: :func:`artifact_rows` and their :func:`artifact_table`."""
    rows = artifact_rows(rig, shell, times, angles, method, reference)
    n = len(np.asarray(times).reshape(-1))
    title = title or (f"skinning artifacts of {rig.name}'s shell over {n} frames "
                      f"(each joint alone; radius and bulge relative to rest; worst at: min radius / max bulge)")
    return rows, artifact_table(rows, title)
