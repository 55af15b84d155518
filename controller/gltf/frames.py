"""Bone frames from glTF joints: the file's world turned +Y up -> +Z up, tangents along the bones, the rig's bones.

Data form
---------
- :data:`Y_UP_TO_Z_UP` ``(4, 4)``, :func:`to_rig_world` (the turn for ``--up y`` / ``z``).
- :func:`choose_tangents`: per bone a :class:`BoneTangent` (which signed local axis of its glTF joint
  the tangent is); :func:`tangent_axes` ``(3, 3)`` the relabelling ``A`` it stands for.
- :func:`rig_bones`: the rig file's bone dicts (file order, parents first), the bone names, the bone
  frames ``(B, 4, 4)`` the rig's FK must reproduce, the relabellings ``(B, 3, 3)`` and the tangents.
- :func:`frames_comment`: the rig file's header lines on the bone frames and the mapped axes.

Coordinates
-----------
glTF is +Y up, its +Z the front (toward the viewer) (glTF 2.0, "Coordinate System and Units");
Blender's exporter turns Blender's +Z up into that. Rigs, the MuJoCo simulation (gravity along -Z)
and the preview are +Z up. So the import turns the file's world once, at the scene roots, by
``Y_UP_TO_Z_UP`` = R, +90 deg about x: ``(x, y, z)_glTF -> (x, -z, y)_rig`` (glTF +Y -> +Z,
glTF +Z -> -Y; on a file from Blender, Blender's own coordinates). Every node's world matrix is
``R · W`` (``W`` the glTF hierarchy's): the bones' rest frames, the root's origin and axes, the
placed shell and the clips' world matrices all turn with it. What is relative to a joint does not:
its local axes (a mapped ``axis`` means what it meant in the file), the rest rotations and attach
points between bones, and the angles of the shows, which are the same with and without the turn.
``up="z"`` (``--up z``) is for a file that is +Z up already (some tools export so; Blender with
"+Y Up" unticked): its coordinates are kept.

Conventions
-----------
- Exactly one skin. Its joints (``skin.joints``) become bones, in that order; a bone's parent is
  the nearest ancestor node that is also a joint. Non-joint nodes between joints are folded into
  the child's ``attach`` / ``rest_deg``. Several root joints get a synthetic fixed root bone ``root``
  at the world origin.
- World rest matrices: R times the node hierarchy's TRS or ``matrix`` products (the whole ancestor
  chain, joints or not). The skinned mesh node's own transform is ignored (glTF 2.0 spec, "Skins").
- Bone frame = the joint's world rest frame, its 3x3 orthonormalized by polar decomposition (SVD), with
  its axes relabelled so that the rig's tangent (the frame's x column) runs along the bone, from the
  joint to its child, as rigs, ``Rig.tips``, the simulation's capsules and skin weights take it.
  glTF joints have no such axis: Blender's point along their local +y (its exporter writes each bone's
  own local frame, so a connected child sits at ``(0, length, 0)``), other tools' along any. Per bone
  (:func:`choose_tangents`) the tangent is the signed local axis (+-x, +-y, +-z) best aligned with:

  * one child joint: the direction to it;
  * several: the mean of the unit directions to those that lie on one of the joint's local axes
    (within ``ON_AXIS_DEG``: Blender's connected child, at the bone's tail), or to all of them when
    none does (so a hips bone with the spine on its +y and the thighs off to the sides points up the
    spine; directions that cancel leave the first child's). The bone's length reaches the child
    best aligned with the tangent (the first in skin order on a tie);
  * none (a leaf, or children all at the joint's origin): its parent's choice, the same local axis,
    since a leaf usually continues its chain (a Blender hand or head); a root, or a bone under the
    synthetic root, keeps its x (the frame as the file has it, so export -> import changes nothing).

  Then normal = the next local axis in cyclic order (x -> y -> z -> x) and binormal = tangent x normal,
  so the bone frame is the glTF frame times a signed permutation ``A`` (:func:`tangent_axes`, det +1,
  entries 0 and +-1): a rigid relabelling, exact in floating point. Bone origins, the rest pose of
  the shell, its weights and every angle are the same as with the glTF axes; only the bone's drawn
  segment ``(0,0,0)->(length,0,0)`` turns, onto its child. The rig file's header comments list the
  choice per bone. A bone with one child that lies more than ``OFF_AXIS_WARN_DEG`` off its tangent is
  warned about (its segment, and so its capsule, misses the child; FK stays exact, every child has an
  explicit ``attach``); a branching bone is not (it has no one child to reach: a head with jaw and
  brows). The synthetic root's frame is the world's, relabelled the same way.
- A joint scaled in the file loses its scale in the rig (the rig has no scale) and
  `ImportResult.warnings` says so; with no scale the rig's ``Rig.rest()`` equals the glTF joints'
  world matrices turned by R and relabelled, ``R · W · A`` (checked to 1e-9 before anything is written).
- Bone length = distance from the joint's origin to the child its tangent points at (above); 0 for
  leaves. With Blender's connected bones the tip, origin + tangent · length, is that child's origin.
- ``rest_deg``: the child's rotation relative to its parent, as three intrinsic rotations about
  the local axes, in whichever of the six axis orders keeps the middle angle farthest from 90 deg
  (away from gimbal lock).
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinematics.config import ConfigError

from controller.gltf.document import node_parents
from controller.gltf.mapping import BONE_AXES, MappingSpec, mapped_axis

#: A joint whose frame scale differs from 1 by more than this is reported as scaled.
SCALE_TOLERANCE = 1e-6
#: glTF's world (+Y up, +Z to the front) -> the rig's (+Z up, -Y to the front), (4, 4): +90 deg about x,
#: ``(x, y, z) -> (x, -z, y)``. Its entries are 0 and ±1, so turning a matrix by it is exact.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
Y_UP_TO_Z_UP.flags.writeable = False
#: ``--up``: which axis of the file is up (y: the glTF standard; z: a file exported Z-up).
UP_AXES = ("y", "z")
#: A child joint within this of its parent's origin gives the parent no direction, metres.
DIRECTION_EPS = 1e-9
#: A child whose direction is within this of one of its parent joint's local axes lies "on" it
#: (Blender's connected child, at the bone's tail; float32 positions put it ~1e-5 deg off), degrees.
ON_AXIS_DEG = 1.0
#: A bone with one child whose tangent is farther than this from the direction to it gets a warning:
#: its segment (capsule, skeleton preview) misses the child by length · sin(angle), degrees.
OFF_AXIS_WARN_DEG = 10.0


# --------------------------------------------------------------------------- the +Y up -> +Z up turn

def to_rig_world(up: str) -> np.ndarray:
    """The rig's world from the file's, (4, 4): ``Y_UP_TO_Z_UP`` for ``up="y"`` (glTF), identity for ``"z"``."""
    if up not in UP_AXES:
        raise ConfigError([f"--up: {up!r} is not one of {', '.join(UP_AXES)} (y: glTF's standard +Y up; "
                           "z: a file exported +Z up)"])
    return Y_UP_TO_Z_UP if up == "y" else np.eye(4)


def describe_up(up: str) -> str:
    """One line on what the import did with the file's coordinates (the CLI's summary prints it)."""
    if up == "y":
        return ("glTF +Y up turned to the rig's +Z up, +90 deg about x: (x, y, z) -> (x, -z, y) "
                "(--up z if the file is Z-up already)")
    return "the file taken as +Z up (--up z): coordinates unchanged"


def describe_tangents(tangents: dict[str, str]) -> str:
    """``"the glTF joint's local +y for 5 bones, -z for 1"`` (the CLI's summary): which local axis the
    bones' tangents are, most bones first, from ``ImportResult.tangents``."""
    from collections import Counter

    counts = Counter(tangents.values()).most_common()
    return "the glTF joint's local " + ", ".join(
        f"{axis} for {n}" + (f" bone{'s' if n != 1 else ''}" if i == 0 else "") for i, (axis, n) in enumerate(counts))


# --------------------------------------------------------------------------- rotations

def intrinsic_angles(r: np.ndarray) -> tuple[tuple[int, int, int], tuple[float, float, float]]:
    """``r (3, 3)`` = Rot(e_i, a) · Rot(e_j, b) · Rot(e_k, c): the axis order (i, j, k) whose
    middle angle b is farthest from ±90 deg, and the angles (radians)."""
    best = None
    for i, j, k in ((0, 1, 2), (1, 2, 0), (2, 0, 1), (0, 2, 1), (2, 1, 0), (1, 0, 2)):
        s = 1.0 if (i, j, k) in ((0, 1, 2), (1, 2, 0), (2, 0, 1)) else -1.0
        sb = max(-1.0, min(1.0, s * r[i, k]))
        if best is None or abs(sb) < best[0]:
            b = math.asin(sb)
            a = math.atan2(-s * r[j, k], r[k, k])
            c = math.atan2(-s * r[i, j], r[i, i])
            best = (abs(sb), (i, j, k), (a, b, c))
    return best[1], best[2]


def _orthonormal(m3: np.ndarray) -> tuple[np.ndarray, float]:
    """Nearest rotation to `m3` (polar decomposition) and how far its singular values are from 1."""
    u, sv, vt = np.linalg.svd(m3)
    r = u @ vt
    if np.linalg.det(r) < 0:  # a mirrored joint: keep a right-handed frame
        u[:, -1] *= -1
        r = u @ vt
    return r, float(np.max(np.abs(sv - 1.0)))


# --------------------------------------------------------------------------- bone frames along the bones

def tangent_axes(axis: int, sign: float) -> np.ndarray:
    """A bone frame in its glTF joint's local frame, (3, 3) float64, columns (tangent, normal, binormal),
    for the tangent ``sign · e_axis`` (axis 0, 1, 2: x, y, z; sign ±1): normal ``e_(axis+1)`` (cyclic:
    x -> y -> z -> x), binormal = tangent x normal = ``sign · e_(axis+2)``. A signed permutation, det +1."""
    out = np.zeros((3, 3))
    out[axis, 0] = sign
    out[(axis + 1) % 3, 1] = 1.0
    out[(axis + 2) % 3, 2] = sign
    return out


def _signed(axis: int, sign: float) -> str:
    return ("+" if sign > 0 else "-") + "xyz"[axis]


@dataclass(frozen=True)
class BoneTangent:
    """Which local axis of a bone's glTF joint (of the world, for the synthetic root) the rig's tangent is."""

    axis: int  # 0, 1, 2: the joint's local x, y, z
    sign: float  # +1.0 or -1.0
    tip: int | None  # the child bone the tangent points at, whose origin the length reaches; None: length 0
    off_deg: float  # angle between the tangent and the direction to `tip` (0 without one)
    why: str  # how it was chosen, for the rig file's header
    children: int = 0  # children away from the joint's origin, that gave it a direction

    @property
    def axes(self) -> np.ndarray:
        """The bone frame in the joint's local frame, (3, 3): :func:`tangent_axes`."""
        return tangent_axes(self.axis, self.sign)

    @property
    def label(self) -> str:
        """``"+y"``: the joint's local axis the tangent is."""
        return _signed(self.axis, self.sign)

    def describe(self) -> str:
        """``"tangent +y, normal +z, binormal +x"``: the bone frame's axes as the joint's local ones."""
        return (f"tangent {self.label}, normal {_signed((self.axis + 1) % 3, 1.0)}, "
                f"binormal {_signed((self.axis + 2) % 3, self.sign)}")


def choose_tangents(frames: np.ndarray, parents: list[int], order: list[int], names: list[str],
                    synthetic: int | None = None) -> dict[int, BoneTangent]:
    """The tangent of every bone, by bone index (module docstring, "Bone frame").

    frames : (B, 4, 4) float64, the bones' world rest frames with the glTF joints' own axes, orthonormal.
    parents : (B,) the parent bone of each, -1 for the root; order : the bones, parents first.
    names : (B,) for the reasons given; synthetic : the synthetic root's index (its frame is the world's).
    A bone's children are taken in index order (skin order), which breaks ties.
    """
    cos_on = math.cos(math.radians(ON_AXIS_DEG))
    out: dict[int, BoneTangent] = {}
    for b in order:
        kids = [c for c, p in enumerate(parents) if p == b]
        d = np.array([frames[b, :3, :3].T @ (frames[c, :3, 3] - frames[b, :3, 3]) for c in kids]).reshape(-1, 3)
        dist = np.linalg.norm(d, axis=1)
        use = dist > DIRECTION_EPS
        if not use.any():
            p = parents[b]
            if p >= 0 and p != synthetic:
                why = ("its children sit at its origin" if kids else "a leaf") + f": as its parent {names[p]}"
                out[b] = BoneTangent(out[p].axis, out[p].sign, None, 0.0, why)
            else:
                why = "nothing to point at: " + ("the world's x" if b == synthetic else "the joint's own x")
                out[b] = BoneTangent(0, 1.0, None, 0.0, why)
            continue
        cands = [c for c, ok in zip(kids, use) if ok]
        u = d[use] / dist[use, None]
        on = np.max(np.abs(u), axis=1) > cos_on
        pick = u[on] if on.any() else u
        mean = pick.mean(axis=0)
        if np.linalg.norm(mean) <= DIRECTION_EPS:  # directions that cancel
            mean = pick[0]
        axis = int(np.argmax(np.abs(mean)))
        sign = 1.0 if mean[axis] > 0 else -1.0
        score = u[:, axis] * sign
        t = int(np.argmax(score))
        why = f"toward {names[cands[t]]}"
        if len(cands) > 1:
            why += (f"; {int(on.sum())} of its {len(cands)} children on a local axis" if on.any()
                    else f"; the mean direction of its {len(cands)} children")
        off = math.degrees(math.acos(min(1.0, float(score[t]))))
        out[b] = BoneTangent(axis, sign, cands[t], off, why, len(cands))
    return out


# --------------------------------------------------------------------------- the rig's bones

def rig_bones(gltf, joints: list[int], names: list[str], mapping: MappingSpec, world: np.ndarray,
              path: Path, map_name: str, warnings: list[str]):
    """Bone dicts of the rig file, the bone names and the bone frames (B, 4, 4) they must reproduce (the
    joints' frames relabelled, tangent along the bone), the bone index of every skin joint, the
    relabellings (B, 3, 3) (:func:`tangent_axes`) and the tangents chosen, all in bone (file) order.
    Raises ConfigError for a mapped joint that the skin does not have; scaled and off-axis bones are
    reported in `warnings`."""
    joint_set = {n: i for i, n in enumerate(joints)}
    parents = node_parents(gltf)
    parent_bone = []
    for n in joints:
        p = parents[n]
        while p >= 0 and p not in joint_set:
            p = parents[p]
        parent_bone.append(joint_set[p] if p >= 0 else -1)
    frames = np.zeros((len(joints), 4, 4))
    scaled = []
    for b, n in enumerate(joints):
        r, off = _orthonormal(world[n, :3, :3])
        frames[b] = np.eye(4)
        frames[b, :3, :3], frames[b, :3, 3] = r, world[n, :3, 3]
        if off > SCALE_TOLERANCE:
            scaled.append(names[b])
    if scaled:
        warnings.append(f"{path.name}: joints {', '.join(scaled)} are scaled; the rig keeps their rotation "
                        "and position only (apply scale in Blender: Ctrl+A > Scale, then re-export)")
    roots = [b for b, p in enumerate(parent_bone) if p < 0]
    unknown = [k for k in mapping.joints if k not in names]
    if unknown:
        near = difflib.get_close_matches(unknown[0], names, n=1)
        hint = f"; did you mean {near[0]!r}?" if near else f" (joints: {', '.join(names)})"
        raise ConfigError([f"{map_name}: joints.{unknown[0]}: no glTF joint named {unknown[0]!r} in {path.name}{hint}"])

    order, bone_names, bone_parent = [], list(names), list(parent_bone)
    all_frames, synthetic = frames, None
    if len(roots) > 1:  # a synthetic fixed root at the world origin
        root_name, k = "root", 2
        while root_name in bone_names:
            root_name, k = f"root_{k}", k + 1
        bone_names.append(root_name)
        bone_parent = [len(joints) if p < 0 else p for p in bone_parent] + [-1]
        all_frames = np.concatenate([frames, np.eye(4)[None]])
        roots, synthetic = [len(joints)], len(joints)
    children = {b: [c for c, p in enumerate(bone_parent) if p == b] for b in range(len(bone_names))}
    stack = [roots[0]]
    while stack:  # parents before children, children in skin order
        b = stack.pop()
        order.append(b)
        stack.extend(reversed(children[b]))

    tangents = choose_tangents(all_frames, bone_parent, order, bone_names, synthetic)
    relabel = np.array([tangents[b].axes for b in range(len(bone_names))])
    rig_frames = all_frames.copy()
    rig_frames[:, :3, :3] = all_frames[:, :3, :3] @ relabel  # exact: relabel is a signed permutation
    off_axis = [f"{bone_names[b]} ({t.off_deg:.0f} deg off {bone_names[t.tip]})" for b, t in tangents.items()
                if t.off_deg > OFF_AXIS_WARN_DEG and t.children == 1]  # a branching bone has no one child to reach
    if off_axis:
        warnings.append(f"{path.name}: bones {', '.join(off_axis)}: no local axis of the joint points at its "
                        "child, so the bone's segment (its capsule in the simulation, the skeleton preview) "
                        "misses the child; FK and the shows are exact (roll the bone in Blender so an axis "
                        "points at the child, as its +Y does for a connected child)")
    out = []
    for b in order:
        frame = rig_frames[b]
        tip = tangents[b].tip
        length = float(np.linalg.norm(all_frames[tip, :3, 3] - frame[:3, 3])) if tip is not None else 0.0
        bone = {"name": bone_names[b], "length": length}
        p = bone_parent[b]
        if p < 0:
            bone["origin"] = [float(x) for x in frame[:3, 3]]
            bone["tangent"] = [float(x) for x in frame[:3, 0]]
            bone["normal"] = [float(x) for x in frame[:3, 1]]
        else:
            rel = np.linalg.inv(rig_frames[p]) @ frame
            bone["parent"] = bone_names[p]
            bone["attach"] = [float(x) for x in rel[:3, 3]]
            axes, angles = intrinsic_angles(rel[:3, :3])
            rest = {BONE_AXES[a]: math.degrees(v) for a, v in zip(axes, angles) if v != 0.0}
            if rest:
                bone["rest_deg"] = rest
        if b < len(joints) and names[b] in mapping.joints:
            bone["joint"] = mapping.joints[names[b]].model_dump(mode="json", exclude_defaults=False)
            bone["joint"]["axis"] = mapped_axis(mapping.joints[names[b]].axis, relabel[b],
                                                f"{map_name}: joints.{names[b]}.axis")
        out.append(bone)
    return (out, [bone_names[b] for b in order], rig_frames[order], {b: i for i, b in enumerate(order)},
            relabel[order], [tangents[b] for b in order])


def frames_comment(bones: list[dict], bone_names: list[str], tangents, where: dict[int, int], n_joints: int,
                   spec: MappingSpec, map_name: str) -> str:
    """The rig file's header lines on the bone frames (which glTF local axis each tangent is) and on the
    mapped axes (what the mapping's glTF-local axis became in the bone frame)."""
    synthetic = {i for b, i in where.items() if b >= n_joints}
    lines = ["# bone frames: each glTF joint's frame with its axes relabelled so the tangent runs along the bone "
             "(toward its child);", "# the axes named are the joint's local ones (Blender's bone-local X, Y, Z):"]
    for i, (name, t) in enumerate(zip(bone_names, tangents)):
        whose = " (synthetic, the world's axes)" if i in synthetic else ""
        off = f", {t.off_deg:.1f} deg off it" if t.off_deg >= 0.05 else ""
        lines.append(f"#   {name}{whose}: {t.describe()} ({t.why}{off})")
    for bone in bones:
        joint = bone.get("joint")
        given = spec.joints[bone["name"]].axis if joint else None
        if joint and not (isinstance(given, str) and given == joint["axis"]):
            shown = given if isinstance(given, str) else "[" + ", ".join(f"{x:g}" for x in given) + "]"
            lines.append(f"# {joint['name']}: axis {shown} of {map_name} (in {bone['name']}'s glTF frame) is the "
                         f"bone frame's {joint['axis']}")
    return "".join(line + "\n" for line in lines)
