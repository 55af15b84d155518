"""glTF animation clips to shows: every clip sampled, each mapped joint's angle curve, its range, its show keys and file.

Data form
---------
- :func:`joint_targets`: a :class:`controller.gltf.anim.JointTarget` per bone that is a glTF joint,
  and the mapped ones ``(target index, glTF joint name, the bone's rig-file dict)``.
- :class:`ClipCurves`: one clip sampled on its grid ``(G,)`` s, angles and lost angles ``(G, M)`` radians.
- :func:`joint_ranges`: ``range_deg`` per mapped target, and the ones proposed.
- :func:`clip_tracks`: a clip's :class:`controller.gltf.anim.ShowTrack` per moving joint, the clamped
  curves ``(G, M')`` degrees they follow and a :class:`JointReport` per mapped joint.
- :func:`show_text`: a show file's text (YAML, times s, angles deg).

Animation (the maths is in :mod:`controller.gltf.anim`)
-------------------------------------------------------
- Every clip is sampled on its grid (:func:`controller.gltf.anim.clip_grid`: the rig's control ticks,
  the key times and the key intervals' middles), STEP / LINEAR / CUBICSPLINE as the glTF
  specification says, and the node hierarchy is walked at every sample (R at its roots, the
  turn of :data:`controller.gltf.frames.Y_UP_TO_Z_UP`).
- A mapped joint's angle is the twist, about its mapped axis, of its rotation relative to its parent
  bone and its rest; the swing (what a hinge cannot do) is reported as the angle lost, its largest
  value per clip and joint, and where it is large the axis the clip turns the joint about most, in
  the mapping's words (``x``, ``y``, ``z``, or a vector in the glTF joint's local frame). The angles are
  computed in the glTF joints' own frames (the relabelling ``A`` cancels: the twist of ``A^T Q A``
  about ``A^T a`` is the twist of ``Q`` about ``a``). Unmapped bones that rotate, and translation or
  scale of the joints and their ancestors (a rig's bones have fixed lengths and a fixed root), are
  reported as warnings.
- Show keys: the clip's own keys (``step`` or ``linear``) where they reproduce the angle within
  ``EXACT_TOLERANCE_DEG`` at every sample (a STEP channel, or a LINEAR one about the mapped axis
  alone: slerp about one axis is linear in angle), less those that change nothing; otherwise
  linear or cubic keys, whichever are fewer, thinned from the samples and rounded
  (:mod:`controller.gltf.tidy`; the clip's own LINEAR keys give way where that halves them) to
  within ``tolerance_deg`` at every sample. Each show lasts as long as its clip; it is measured against the clip at the
  control ticks (``JointReport.error_deg``).
- Ranges: a ``range_deg`` written in the mapping is the puppeteer's limit for the mechanism and is
  kept; a clip that goes beyond it is clamped to it in the show, with a warning that says where
  and by how much (widening it silently could drive a mechanism into its stop). A mapped joint
  without ``range_deg`` gets one proposed from all the clips' angles (and rest), rounded out to
  whole degrees and cut to the servo's travel; a clip beyond the travel is clamped, with a warning.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from kinematics.config import ConfigError

from controller.gltf.document import node_local_matrix, node_parents, node_trs
from controller.gltf.mapping import MappingSpec, axis_label

if TYPE_CHECKING:
    from controller.gltf.anim import Clip

#: Default of ``--tolerance-deg``: how far a sampled show may be from the clip's angle at any control tick.
#: Three servo ticks (0.088 deg each): invisible on a puppet, and it thins a baked 24 fps clip to a
#: few keys a second.
TOLERANCE_DEG = 0.25
#: A clip that moves a joint or its ancestors by more than this (metres, or scale factor) gets a
#: warning that the rig cannot follow; Blender's baked float32 channels jitter far below it.
MOTION_TOLERANCE = 1e-5
#: Unmapped bones that turn by more than this in a clip are reported, degrees.
UNMAPPED_TURN_DEG = 0.01
#: A joint that loses more than this to the projection gets the axis its clip turns about named, degrees.
SUGGEST_AXIS_DEG = 1.0


# --------------------------------------------------------------------------- joint angles over the clips

@dataclass(frozen=True)
class JointReport:
    """What the import made of one mapped joint in one clip."""

    clip: str
    joint: str
    keys: int  # 0: no track, the joint holds rest
    clip_keys: int  # keys of the joint's own rotation channel in the clip (0: none)
    interp: str | None  # "step" | "linear" | "cubic" | None
    from_clip: bool  # the clip's own keys, exact
    lost_deg: float  # largest angle the projection onto the axis lost (the swing)
    lost_at_s: float
    error_deg: float = 0.0  # measured: largest |show - clip's angle| at the control ticks, after clamping
    clamped_deg: float = 0.0  # how far the clip went beyond the joint's range
    # where the projection loses much: the axis the clip turns it about most, as a mapping's `axis:`
    # (x, y, z or [x, y, z] in the glTF joint's local frame)
    turns_about: str | None = None

    def describe(self, rate_hz: float, tolerance_deg: float) -> str:
        if not self.keys:
            what = "not animated, holds rest"
        elif self.from_clip:
            what = f"{self.keys} {self.interp} keys, the clip's own" + (
                f" (of {self.clip_keys}; the others changed nothing)" if self.keys < self.clip_keys else "")
        else:
            what = (f"{self.keys} {self.interp} keys sampled at {rate_hz:g} Hz within {tolerance_deg:g} deg "
                    f"(largest error {self.error_deg:.3f} deg)")
        lost = f"lost up to {self.lost_deg:.2f} deg off-axis" + (
            f" (at {self.lost_at_s:.2f} s)" if self.lost_deg >= 0.005 else "")
        if self.turns_about:
            lost += f"; the clip turns it mostly about {self.turns_about}"
        clamp = f"; clamped to its range by up to {self.clamped_deg:.2f} deg" if self.clamped_deg else ""
        return f"{what}; {lost}{clamp}"


@dataclass(frozen=True, eq=False)
class ClipCurves:
    """One clip sampled: grid (G,) s, ticks (G,) bool, angles and lost (G, M) radians per target, and
    the axis (M, 3) each target turns about most (in its glTF joint's local frame)."""

    clip: Clip
    grid: np.ndarray
    ticks: np.ndarray
    angles: np.ndarray
    lost: np.ndarray
    main_axes: np.ndarray
    channels: list  # (index, Channel) of the nodes the rig depends on


def _axis_vector(axis) -> np.ndarray:
    from kinematics.rig import AXIS_NAMES

    v = np.array(AXIS_NAMES.get(axis, (0.0, 0.0, 0.0)) if isinstance(axis, str) else axis, dtype=float)
    return v / (np.linalg.norm(v) or 1.0)  # a bad axis is the rig check's to report


def joint_targets(bones: list[dict], bone_names: list[str], frames: np.ndarray, relabel: np.ndarray,
                  node_of: dict[int, int], spec: MappingSpec):
    """JointTargets of every bone that is a glTF joint (bone order), and of the mapped ones
    (target index, glTF joint name = mapping key, the bone's rig-file dict).

    The targets work in the glTF joints' own frames, as the clips' world matrices come: the rest
    rotation between the joints' frames (``frames · relabel^T``, (B, 3, 3)) and the rig's axis turned
    back into the joint's local frame (``relabel · axis``, exact). The angles are the rig's."""
    from controller.gltf.anim import JointTarget

    own = frames[:, :3, :3] @ np.swapaxes(relabel, 1, 2)  # the glTF joints' frames (the world's: synthetic root)
    targets, mapped = [], []
    for i, bone in enumerate(bones):
        if i not in node_of:
            continue  # the synthetic root: never animated
        p = bone_names.index(bone["parent"]) if "parent" in bone else -1
        parent_frame = own[p] if p >= 0 else np.eye(3)
        joint = spec.joints.get(bone_names[i])
        axis = relabel[i] @ _axis_vector(bone["joint"]["axis"]) if joint else None
        targets.append(JointTarget(name=joint.name if joint else bone_names[i], node=node_of[i],
                                   parent_node=node_of.get(p, -1), rest=parent_frame.T @ own[i], axis=axis))
        if joint:
            mapped.append((len(targets) - 1, bone_names[i], bone))
    return targets, mapped


def _with_ancestors(nodes, parents) -> list[int]:
    out = set()
    for n in nodes:
        while n >= 0 and n not in out:
            out.add(n)
            n = parents[n]
    return sorted(out)


def clip_curves(gltf, clips, targets, rate_hz: float, root: np.ndarray) -> list[ClipCurves]:
    """Every clip sampled on its grid: the joints' angles and lost angles, walking the node hierarchy
    with `root` (4, 4) at its roots, as the bones' rest frames were."""
    from controller.gltf.anim import (
        clip_grid,
        joint_curves,
        joint_rotations,
        local_matrices,
        main_axis,
        world_over_time,
    )

    parents = node_parents(gltf)
    nodes = _with_ancestors([g.node for g in targets], parents)  # only what the bones depend on
    index = {n: i for i, n in enumerate(nodes)}
    static = np.array([node_local_matrix(gltf.nodes[n]) for n in nodes]).reshape(-1, 4, 4)
    local_parents = [index.get(parents[n], -1) for n in nodes]
    out = []
    for clip in clips:
        grid, ticks = clip_grid(clip, rate_hz)
        channels = [(index[c.node], c) for c in clip.channels if c.node in index]
        trs = {i: node_trs(gltf.nodes[c.node]) for i, c in channels}
        world = world_over_time(local_matrices(static, trs, channels, grid), local_parents, root)
        q = joint_rotations(world, index, targets)
        angles, lost = joint_curves(q, targets)
        axes = np.array([main_axis(q[:, m]) for m in range(len(targets))]).reshape(-1, 3)
        out.append(ClipCurves(clip, grid, ticks, angles, lost, axes, channels))
    return out


def motion_warnings(gltf, curves: list[ClipCurves], targets, path: Path, map_name: str | None) -> list[str]:
    """Warnings for what a clip does that the rig cannot: turn unmapped bones, translate or scale
    (`map_name` None: no mapping was given)."""
    from controller.gltf.anim import sample_channel

    out = []
    for cc in curves:
        clip = f"{path.name}: clip {cc.clip.name!r}"
        turned = [(g.name, float(np.degrees(cc.lost[:, m].max(initial=0.0)))) for m, g in enumerate(targets)
                  if g.axis is None]
        turned = [(n, d) for n, d in turned if d > UNMAPPED_TURN_DEG]
        if turned:
            listed = ", ".join(f"{n} ({d:.1f} deg)" for n, d in turned)
            if map_name is None:  # no mapping at all: every bone is fixed, and no show is written
                out.append(f"{clip}: bones {listed} turn, but without --map every bone is fixed and the clip "
                           "plays nothing; write a servo mapping (joints: {<glTF joint>: {name, axis, servo}}, "
                           "see `puppetrig import --help`) and import again with --map MAP")
            else:
                out.append(f"{clip}: bones {listed} turn but are not in {map_name}; the show leaves them at rest "
                           "(map them to servos to play them)")
        for _, ch in cc.channels:
            if ch.path == "rotation":
                continue
            own = node_trs(gltf.nodes[ch.node])[0 if ch.path == "translation" else 2]
            by = float(np.max(np.abs(sample_channel(ch, cc.grid) - own), initial=0.0))
            if by > MOTION_TOLERANCE:
                node = gltf.nodes[ch.node].name or f"nodes[{ch.node}]"
                unit = " m" if ch.path == "translation" else " (scale factor)"
                out.append(f"{clip}: {ch.where}: the {ch.path} of {node} changes by up to {by:.3g}{unit}; a rig's "
                           "bones have fixed lengths and a fixed root, so the show leaves it out")
    return out


# --------------------------------------------------------------------------- ranges

def _servo_travel_deg(joint) -> tuple[float, float] | None:
    """Whole degrees (lo, hi) the joint's servo reaches in position mode; None for an unknown model."""
    from kinematics.servos import SERVO_MODELS

    model = SERVO_MODELS.get(joint.servo.model)
    if model is None:
        return None
    s, low, high = joint.servo, model.position_min_ticks, model.position_max_ticks
    per_deg = model.resolution_ticks / 360.0 * s.gear_ratio * s.direction  # as the rig check computes it
    ends = sorted(((low - s.zero_ticks) / per_deg, (high - s.zero_ticks) / per_deg))
    lo, hi = math.ceil(ends[0]), math.floor(ends[1])
    lo += 0 if low <= s.zero_ticks + lo * per_deg <= high else 1  # rounding at a travel end: step inside
    hi -= 0 if low <= s.zero_ticks + hi * per_deg <= high else 1
    return float(lo), float(hi)


def joint_ranges(spec: MappingSpec, mapped, curves: list[ClipCurves], path: Path, map_name: str,
                 warnings: list[str]) -> tuple[dict[int, tuple[float, float]], dict[str, tuple[float, float]]]:
    """range_deg of every mapped target (by target index), and the ones the import proposed (by joint name)."""
    ranges, proposed = {}, {}
    for m, gname, _ in mapped:
        joint = spec.joints[gname]
        if joint.range_deg is not None:
            ranges[m] = tuple(float(x) for x in joint.range_deg)
            continue
        if not curves:
            raise ConfigError([f"{map_name}: joints.{gname}.range_deg: missing; give [min, max] degrees "
                               f"(the import proposes it from the animation clips, but {path.name} has none)"])
        degs = np.concatenate([np.degrees(cc.angles[:, m]) for cc in curves] + [[0.0]])
        lo, hi = math.floor(degs.min()), math.ceil(degs.max())
        lo, hi = (lo - 1, hi + 1) if lo == hi else (lo, hi)
        travel = _servo_travel_deg(joint)
        if travel is not None:
            lo, hi = max(lo, travel[0]), min(hi, travel[1])
            if degs.min() < lo or degs.max() > hi:
                warnings.append(f"{map_name}: joints.{gname}: the clips turn {joint.name} over {degs.min():.1f}.."
                                f"{degs.max():.1f} deg, beyond servo {joint.servo.id}'s travel {travel[0]:g}.."
                                f"{travel[1]:g} deg ({joint.servo.model}, zero_ticks {joint.servo.zero_ticks}); "
                                "the range is cut to the travel and the shows clamped (move zero_ticks so the "
                                "clips fit)")
        ranges[m] = proposed[joint.name] = (float(lo), float(hi))
    return ranges, proposed


# --------------------------------------------------------------------------- show keys and files

def clip_tracks(cc: ClipCurves, targets, mapped, ranges, tolerance_deg: float, spec: MappingSpec,
                map_name: str, path: Path, warnings: list[str]):
    """Show tracks of one clip, the clamped curves (G, M') they follow (degrees), and the reports."""
    from controller.gltf.anim import track_keys

    tracks, curves, reports = [], [], []
    for m, gname, _ in mapped:
        g = targets[m]
        curve, clamped = _clamp(cc, m, g.name, ranges[m], spec.joints[gname].range_deg is not None,
                                f"{map_name} joints.{gname}", path, warnings)
        channel = cc.clip.channel(g.node, "rotation")
        track = track_keys(g.name, cc.grid, curve, (channel.times, channel.interpolation) if channel else None,
                           tolerance_deg)
        if track is not None:
            tracks.append(track)
        curves.append(curve)
        lost = np.degrees(cc.lost[:, m])
        worst = int(np.argmax(lost))
        reports.append(JointReport(
            cc.clip.name, g.name, keys=len(track.times) if track else 0,
            clip_keys=len(channel.times) if channel else 0, interp=track.interp if track else None,
            from_clip=bool(track and track.from_clip), lost_deg=float(lost[worst]), lost_at_s=float(cc.grid[worst]),
            clamped_deg=clamped, turns_about=axis_label(cc.main_axes[m]) if lost[worst] > SUGGEST_AXIS_DEG else None))
    return tracks, np.stack(curves, axis=1) if curves else np.zeros((len(cc.grid), 0)), reports


def _clamp(cc: ClipCurves, m: int, joint: str, limits, given: bool, field_name: str, path: Path,
           warnings: list[str]):
    """Target m's angle curve (G,) degrees clamped to its range, and how far beyond it the clip went;
    a range the mapping gives gets a warning (a proposed one was warned about when it was cut)."""
    from controller.gltf.anim import EXACT_TOLERANCE_DEG

    lo, hi = limits
    deg = np.degrees(cc.angles[:, m])
    beyond = np.maximum(deg - hi, lo - deg)
    k = int(np.argmax(beyond))
    clamped = float(beyond[k]) if beyond[k] > EXACT_TOLERANCE_DEG else 0.0
    if clamped and given:
        warnings.append(f"{path.name}: clip {cc.clip.name!r}: {joint} reaches {deg[k]:.2f} deg at "
                        f"{cc.grid[k]:.2f} s, {clamped:.2f} deg beyond its range_deg {lo:g}..{hi:g} ({field_name}); "
                        "the show is clamped to the range (widen range_deg if the mechanism allows it)")
    return np.clip(deg, lo, hi), clamped


def show_file_names(clips, name: str) -> list[str]:
    import re

    out, seen = [], set()
    for clip in clips:
        stem = re.sub(r"[^A-Za-z0-9_-]+", "_", clip.name).strip("_") or f"clip{clip.index}"
        base, k = stem, 2
        while stem in seen:
            stem, k = f"{base}_{k}", k + 1
        seen.add(stem)
        out.append(f"{name}.{stem}.show.yaml")
    return out


def _yaml_float(x: float) -> str:
    """A float as PyYAML writes it (its repr, with a ``.0`` where YAML 1.1 needs one to read a float)."""
    text = repr(float(x))
    return text.replace("e", ".0e") if "e" in text and "." not in text else text


def _yaml_key(name: str) -> str:
    import json
    import re

    return name if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.-]*", name) else json.dumps(name)  # JSON is YAML


def show_text(clip, path: Path, rig_file: str, tracks, reports, rate_hz: float, tolerance_deg: float) -> str:
    """The show file. Its keys are written here, not by yaml.safe_dump: a baked clip has thousands of
    keys a joint, and PyYAML's pure-Python emitter takes seconds a thousand."""
    import yaml

    header = [f"# clip {clip.name!r} of {path.name}, imported by `puppetrig import` (times s, angles deg).",
              "# Per joint: where its keys come from and what the hinge cannot do (the swing off its axis)."]
    header += [f"#   {r.joint}: {r.describe(rate_hz, tolerance_deg)}" for r in reports]
    head = yaml.safe_dump({"name": clip.name, "rig": rig_file, "loop": False}, sort_keys=False, width=120)
    lines = ["tracks:"]
    for t in tracks:
        lines += [f"  {_yaml_key(t.joint)}:", f"    interp: {t.interp}", "    keys:"]
        lines += [f"    - [{_yaml_float(a)}, {_yaml_float(d)}]" for a, d in zip(t.times, t.degrees)]
    return "\n".join(header) + "\n" + head + "\n".join(lines) + "\n"


def track_degrees(track, t: np.ndarray) -> np.ndarray:
    """A ShowTrack's value at times t (T,), as the show in-betweens it (step holds, linear, cubic, held at the ends)."""
    from controller.gltf.tidy import played

    return played(track.times, track.degrees, track.interp, t)
