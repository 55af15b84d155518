"""Where the preview camera stands: a puppeteer's view that frames the whole show.

Data form
---------
``points (N, 3)`` float64, world metres: what the camera must keep in the picture (the deformed shell
over the show, :func:`framing_points`). ``forward (3,)``: the puppet's front (the root bone's normal at
rest). A :class:`CameraPose` is MuJoCo's fixed camera: ``pos (3,)``, ``xyaxes (6,)`` (the image's right
and up in world), ``fovy_deg``, and ``target (3,)``, the point it looks at.

The view is named by a preset (:data:`PRESETS`: azimuth round from the puppet's front toward its right,
elevation up from the horizontal). The camera looks at the centre of the points' projected box and
stands back until that box fills :data:`FILL_HEIGHT` of the image's height (or :data:`FILL_WIDTH` of
its width, whichever binds first), so a puppet is as large in a 3/4 view as in a profile. ``--distance``
fixes the distance instead (the puppet is then as large as that distance makes it, still centred).
One camera serves a whole run: PNG, GIF, MP4 and contact sheet frames all share it. What it frames is the
caller's choice (``controller.cli.preview_frames.camera_points``): a still its own pose, an animation or
sheet the whole show, and :func:`focus_vertices` narrows either to the skin some bones carry (a face).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kinematics import Rig

from skin_preview.shell import ShellMesh
from skin_preview.skinning import skin

__all__ = ["CAMERA_PRESETS", "FILL_HEIGHT", "FILL_WIDTH", "FOVY_DEG", "CameraPose", "View", "focus_bones",
           "focus_vertices", "framing_points", "look_at_points"]

#: (azimuth deg round from the front toward the puppet's right, elevation deg up from the horizontal).
#: Three-quarter front, slightly above, is where a puppeteer stands to judge a figure.
CAMERA_PRESETS = {
    "three-quarter": (-35.0, 15.0),
    "front": (0.0, 5.0),
    "side": (-90.0, 5.0),
    "top": (0.0, 89.0),  # not 90: "up" in the image stays the puppet's back-to-front direction
}
DEFAULT_PRESET = "three-quarter"
FOVY_DEG = 35.0
#: The show's projected box fills this fraction of the image's height, or of its width where that binds.
FILL_HEIGHT = 0.70
FILL_WIDTH = 0.90
#: Frames of a show sampled for its bounds: every frame of a short show, else this many evenly plus each
#: joint's extremes (where a limb reaches farthest).
FRAMING_SAMPLES = 48
#: Vertices of a big shell skinned for its bounds, evenly through its vertex list: a sculpted shell's neighbours
#: lie millimetres apart, so its extent is the same to well under a pixel, at a fraction of the skinning.
FRAMING_VERTICES = 4000
#: Re-centring passes: perspective makes the box's projected centre move as the camera backs off; bisection
#: steps of the distance (2^-24 of the bracket: far below a pixel).
FIT_PASSES = 6
BISECTIONS = 24
#: A vertex belongs to a --focus when at least this much of its weight is on the focused bones.
FOCUS_WEIGHT = 0.5
#: The camera keeps at least this fraction of the points' size between itself and the nearest of them.
NEAR_FRACTION = 0.05

WORLD_UP = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class View:
    """The camera a run asks for: a preset name, and optional field of view (deg) and distance (m)."""

    preset: str = DEFAULT_PRESET
    fovy_deg: float | None = None
    distance_m: float | None = None

    def __post_init__(self):
        if self.preset not in CAMERA_PRESETS:
            raise ValueError(f"camera: {self.preset!r} is not one of {', '.join(CAMERA_PRESETS)}")
        if self.fovy_deg is not None and not (math.isfinite(self.fovy_deg) and 5.0 <= self.fovy_deg <= 120.0):
            raise ValueError(f"fov: expected degrees in 5 .. 120, got {self.fovy_deg!r}")
        if self.distance_m is not None and not (math.isfinite(self.distance_m) and self.distance_m > 0.0):
            raise ValueError(f"distance: expected a positive number of metres, got {self.distance_m!r}")

    @property
    def fovy(self) -> float:
        return FOVY_DEG if self.fovy_deg is None else float(self.fovy_deg)


@dataclass(frozen=True)
class CameraPose:
    pos: np.ndarray
    xyaxes: np.ndarray
    fovy_deg: float
    target: np.ndarray

    @property
    def distance(self) -> float:
        return float(np.linalg.norm(self.pos - self.target))


def _basis(forward: np.ndarray, preset: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Image right ``x``, image up ``y`` and ``z`` from the target toward the camera, world unit vectors."""
    fwd = np.asarray(forward, dtype=np.float64) - (np.asarray(forward) @ WORLD_UP) * WORLD_UP
    fwd = fwd / np.linalg.norm(fwd) if np.linalg.norm(fwd) > 1e-6 else np.array([1.0, 0.0, 0.0])
    az, el = (math.radians(a) for a in CAMERA_PRESETS[preset])
    horizontal = math.cos(az) * fwd + math.sin(az) * np.cross(WORLD_UP, fwd)
    z = math.cos(el) * horizontal + math.sin(el) * WORLD_UP
    x = np.cross(WORLD_UP, z)
    x /= np.linalg.norm(x)
    return x, np.cross(z, x), z


def look_at_points(points: np.ndarray, forward: np.ndarray, aspect: float, view: View = View()) -> CameraPose:
    """The camera of ``view`` that centres ``points (N, 3)`` and fills FILL_HEIGHT of the image's height (or
    FILL_WIDTH of its width) with their projected box; ``aspect`` is the image's width / height.

    The box's spans shrink as the camera backs off, so the distance is found by bisection; the look-at point
    then moves (in the image plane) to centre the box, which perspective shifts a little, a few times over.
    """
    points = np.asarray(points, dtype=np.float64)
    x, y, z = _basis(forward, view.preset)
    tan_v = math.tan(math.radians(view.fovy) / 2.0)
    tan_h = tan_v * aspect
    target = 0.5 * (points.min(axis=0) + points.max(axis=0))
    size = float(np.linalg.norm(np.ptp(points, axis=0))) or 1e-3
    px, py, pz = points @ x, points @ y, points @ z
    edge = _edge_candidates(px, py, pz)
    px, py, pz = px[edge], py[edge], pz[edge]
    nearest = float(np.max(pz)) - target @ z + NEAR_FRACTION * size  # the camera stays outside the points

    def project(distance: float):
        depth = target @ z + distance - pz
        return (px - target @ x) / (depth * tan_h), (py - target @ y) / (depth * tan_v), depth

    def fill(distance: float) -> float:
        u, v, _ = project(distance)
        return max((v.max() - v.min()) / (2.0 * FILL_HEIGHT), (u.max() - u.min()) / (2.0 * FILL_WIDTH))

    distance = view.distance_m or _solve(fill, nearest, size)
    for _ in range(FIT_PASSES):
        u, v, depth = project(distance)
        target = target + _centring(u, depth, tan_h) * x + _centring(v, depth, tan_v) * y
        if view.distance_m is None:
            distance = _solve(fill, nearest, size)
    return CameraPose(target + distance * z, np.concatenate([x, y]), view.fovy, target)


def _edge_candidates(px: np.ndarray, py: np.ndarray, pz: np.ndarray) -> np.ndarray:
    """Indices of the points that can be the rightmost, leftmost, top or bottom one in the picture from any
    distance along z (the camera's axis), the look-at point inside their box: for the rightmost, a point
    farther right (``px``) and nearer the camera (``pz``) than another always projects farther right, so only
    the Pareto front of (px, pz) can be; likewise the other three sides. Typically a few hundred of 10^5."""
    keep = []
    for across in (px, py):
        ascending = np.argsort(across)
        for order in (ascending[::-1], ascending):  # the far right (top) first, then the far left (bottom)
            nearest_before = np.maximum.accumulate(np.concatenate([[-np.inf], pz[order][:-1]]))
            keep.append(order[pz[order] >= nearest_before])  # >=: of points tied in both, keep every one
    return np.unique(np.concatenate(keep))


def _centring(w: np.ndarray, depth: np.ndarray, tan: float) -> float:
    """The shift (m, along the image axis) of the look-at point that brings the extremes of ``w`` (one image
    coordinate of each point, at ``depth``) to either side of the centre: a Newton step on w_max + w_min."""
    hi, lo = int(np.argmax(w)), int(np.argmin(w))
    return float(w[hi] + w[lo]) * tan / (1.0 / depth[hi] + 1.0 / depth[lo])


def _solve(fill, nearest: float, size: float) -> float:
    """The distance in [nearest, ...) at which ``fill(distance)`` (decreasing) is 1, by bisection."""
    lo, hi = nearest, nearest + size
    while fill(hi) > 1.0 and hi < 1e4 * size:
        lo, hi = hi, 2.0 * hi
    if fill(lo) <= 1.0:
        return lo
    for _ in range(BISECTIONS):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fill(mid) > 1.0 else (lo, mid)
    return hi


def _sample_frames(angles: np.ndarray) -> np.ndarray:
    """Indices of the frames whose poses bound the show: all of a short one, else an even sample plus each
    joint's first minimum and maximum."""
    T = len(angles)
    if T <= FRAMING_SAMPLES:
        return np.arange(T)
    even = np.linspace(0, T - 1, FRAMING_SAMPLES).round().astype(int)
    return np.unique(np.concatenate([even, angles.argmin(axis=0), angles.argmax(axis=0)]))


def framing_points(rig: Rig, shell: ShellMesh, angles=None, method: str = "dqs", vertices=None) -> np.ndarray:
    """Points ``(N, 3)`` (metres) a camera frames and the floor sits under: the rest shell and bones or, given
    ``angles (T, J)`` (radians), the shell deformed by ``method`` at the show's bounding frames
    (:func:`_sample_frames`; at most FRAMING_VERTICES of its vertices), so an arm raised anywhere in the show
    stays in every picture. ``vertices``: indices of the shell's vertices to frame (:func:`focus_vertices`),
    default all; the bones are then left out."""
    rest = rig.rest()
    chosen = np.arange(shell.n_vertices) if vertices is None else np.asarray(vertices, dtype=np.int64)
    if angles is None or not rig.n_bones or not len(chosen):
        if vertices is not None and len(chosen):
            return shell.vertices[chosen]
        return np.concatenate([shell.vertices, rest[:, :3, 3], rig.tips(rest)])
    angles = np.atleast_2d(np.asarray(angles, dtype=np.float64))
    posed = rig.forward(angles[_sample_frames(angles)])
    some = chosen[np.unique(np.linspace(0, len(chosen) - 1, FRAMING_VERTICES).round().astype(int))]
    return skin(shell.vertices[some], shell.bone_indices[some], shell.bone_weights[some], rest, posed,
                method).reshape(-1, 3)


def focus_bones(rig: Rig, names) -> np.ndarray:
    """Indices of the bones ``names`` and all their descendants; ValueError naming an unknown one."""
    unknown = [n for n in names if n not in rig.bone_names]
    if unknown or not names:
        raise ValueError(f"{', '.join(map(repr, unknown)) or 'nothing'} is not a bone of rig {rig.name!r} "
                         f"({rig.path}; allowed: {', '.join(rig.bone_names)})")
    chosen = {rig.bone_names.index(n) for n in names}
    for b in rig.parents_first:  # a parent is decided before its children
        if rig.bones[b].parent in chosen:
            chosen.add(b)
    return np.array(sorted(chosen), dtype=np.int64)


def focus_vertices(rig: Rig, shell: ShellMesh, names) -> np.ndarray:
    """Indices of the shell's vertices whose weight on the bones ``names`` (and their descendants) is at least
    FOCUS_WEIGHT: the part of the puppet those bones move. ValueError naming an unknown bone, or a bone set
    that moves no vertex."""
    bones = focus_bones(rig, names)
    share = (np.isin(shell.bone_indices, bones) * shell.bone_weights).sum(axis=1)
    chosen = np.flatnonzero(share >= FOCUS_WEIGHT)
    if not len(chosen):
        heaviest = np.bincount(shell.bone_indices[:, 0], minlength=rig.n_bones)
        raise ValueError(f"{', '.join(map(repr, names))} moves no vertex of the {rig.name!r} shell; give a bone "
                         f"that carries skin (e.g. {rig.bone_names[int(np.argmax(heaviest))]!r})")
    return chosen
