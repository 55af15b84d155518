"""Import a skinned, animated glTF model (Blender's .glb / .gltf + .bin) as a puppetrig rig, shell, weights and shows.

`import_gltf(model, mapping, out_dir)` writes into ``out_dir`` (atomically):

- ``<name>.yaml``: the rig, one bone per glTF skin joint, ``shell: {mesh: <name>.ply, weights: from-file}``;
- ``<name>.ply``: the skinned mesh in the rig's rest pose (binary PLY, float64 positions);
- ``<name>.weights.npz``: its skin weights (:func:`skin_preview.save_weights`, keyed by bone name);
- ``<name>.<clip>.show.yaml``: one show per animation clip (glTF animation) that moves a mapped joint.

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
- The mapping's ``axis:`` (:data:`MAPPING_AXES`): ``x``, ``y``, ``z``, ``-x``, ``-y``, ``-z`` name the glTF
  joint's own local axes (what Blender shows as the bone's local X, Y, Z: Blender's +y runs along the
  bone), ``[x, y, z]`` is a vector in that local frame; ``tangent``, ``normal``, ``binormal`` name the
  imported bone's frame (tangent = along the bone, a twist; normal and binormal as above). The rig file
  gets the same physical axis in the bone frame, ``A^T`` times it (exact): a name where it is one of
  the bone frame's axes, else the vector. A negative axis turns the angles' sign.
- ``rest_deg``: the child's rotation relative to its parent, as three intrinsic rotations about
  the local axes, in whichever of the six axis orders keeps the middle angle farthest from 90 deg
  (away from gimbal lock).
- Mesh rest placement: each vertex v (mesh space) is placed where glTF draws it at the rest pose,
  turned by R, ``R · sum_i w_i · W_i · IBM_i · v`` (W_i the joint's world rest matrix in the file,
  IBM_i its inverse bind matrix, identity when absent). When the bind pose is the rest pose
  (``W_i · IBM_i`` equal for all joints, as Blender exports) LBS of the imported shell reproduces
  glTF's skinning exactly (turned by R); otherwise a warning is added. The file's NORMALs are not
  read: the shell's normals come from its faces, which turn with the vertices.
- Weights (JOINTS_0/WEIGHTS_0, and _1) are renormalized to sum 1; the vertices that were off by
  more than 1e-3 are counted in a warning. A vertex with no weight at all follows the root bone.

Animation (the maths is in :mod:`controller.gltf.anim`)
-------------------------------------------------------
- Every clip is sampled on its grid (:func:`controller.gltf.anim.clip_grid`: the rig's control ticks,
  the key times and the key intervals' middles), STEP / LINEAR / CUBICSPLINE as the glTF
  specification says, and the node hierarchy is walked at every sample (R at its roots).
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
  linear keys thinned from the samples (Ramer-Douglas-Peucker) to within ``tolerance_deg`` at
  every sample. Each show lasts as long as its clip; it is measured against the clip at the
  control ticks (``JointReport.error_deg``).
- Ranges: a ``range_deg`` written in the mapping is the puppeteer's limit for the mechanism and is
  kept; a clip that goes beyond it is clamped to it in the show, with a warning that says where
  and by how much (widening it silently could drive a mechanism into its stop). A mapped joint
  without ``range_deg`` gets one proposed from all the clips' angles (and rest), rounded out to
  whole degrees and cut to the servo's travel; a clip beyond the travel is clamped, with a warning.
"""

from __future__ import annotations

import base64
import dataclasses
import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from kinematics.config import ConfigError, load_yaml, pydantic_problems
from kinematics.files import write_atomic
from kinematics.rig_file import BusSpec, JointSpec

if TYPE_CHECKING:
    from controller.gltf.anim import Clip

#: Rig FK must reproduce the glTF joints' world matrices this closely (metres / unit axes).
FK_TOLERANCE = 1e-9
#: A joint whose frame scale differs from 1 by more than this is reported as scaled.
SCALE_TOLERANCE = 1e-6
#: Weight rows whose sum is off 1 by more than this are counted in the renormalization warning.
WEIGHT_SUM_TOLERANCE = 1e-3
#: glTF's world (+Y up, +Z to the front) -> the rig's (+Z up, -Y to the front), (4, 4): +90 deg about x,
#: ``(x, y, z) -> (x, -z, y)``. Its entries are 0 and ±1, so turning a matrix by it is exact.
Y_UP_TO_Z_UP = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])
Y_UP_TO_Z_UP.flags.writeable = False
#: ``--up``: which axis of the file is up (y: the glTF standard; z: a file exported Z-up).
UP_AXES = ("y", "z")

_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NORMALIZE = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}
_AXES = ("tangent", "normal", "binormal")

#: The mapping's ``axis:`` names for the glTF joint's own local axes (Blender's bone-local X, Y, Z),
#: as unit vectors in that frame. ``tangent``, ``normal`` and ``binormal`` (kinematics.rig.AXIS_NAMES)
#: name the imported bone's frame, and ``[x, y, z]`` is a vector in the glTF joint's local frame.
GLTF_AXES: dict[str, tuple[float, float, float]] = {
    "x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0),
    "-x": (-1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0),
}
#: Every name a mapping's ``axis:`` takes (besides a vector), for messages and the CLI help.
MAPPING_AXES = (*GLTF_AXES, *_AXES)
#: A child joint within this of its parent's origin gives the parent no direction, metres.
DIRECTION_EPS = 1e-9
#: A child whose direction is within this of one of its parent joint's local axes lies "on" it
#: (Blender's connected child, at the bone's tail; float32 positions put it ~1e-5 deg off), degrees.
ON_AXIS_DEG = 1.0
#: A bone with one child whose tangent is farther than this from the direction to it gets a warning:
#: its segment (capsule, skeleton preview) misses the child by length · sin(angle), degrees.
OFF_AXIS_WARN_DEG = 10.0


# --------------------------------------------------------------------------- the mapping file

class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class MapJointSpec(JointSpec):
    """A mapped joint: the rig's joint fields; without ``range_deg`` the import proposes one from the clips.
    ``axis`` is in the glTF joint's terms (``x`` .. ``-z``, or ``[x, y, z]`` in its local frame) or the
    imported bone frame's (``tangent``, ``normal``, ``binormal``): :data:`MAPPING_AXES`, :func:`mapped_axis`."""

    range_deg: tuple[float, float] | None = None


class MappingSpec(_Spec):
    """``servos.yaml``: which glTF joints are driven by which servo (the rest become fixed bones)."""

    name: str | None = Field(default=None, min_length=1)
    control_rate_hz: float = Field(default=100.0, gt=0, le=1000)
    on_stop: Literal["hold", "relax"] = "hold"
    bus: BusSpec = BusSpec()
    joints: dict[str, MapJointSpec] = Field(default_factory=dict)


def load_mapping(path) -> MappingSpec:
    path = Path(path)
    data = load_yaml(path)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError([f"{path.name}: (top level): a mapping file is a mapping with `joints:`"])
    try:
        return MappingSpec.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(pydantic_problems(path.name, exc, MappingSpec)) from None


# --------------------------------------------------------------------------- reading glTF

def _fail(path: Path, where: str, what: str):
    raise ConfigError([f"{path.name}: {where}: {what}"])


def _load_document(path: Path):
    from pygltflib import GLTF2  # heavy: only here

    if not path.is_file():
        raise ConfigError([f"{path}: no such file"])
    try:
        gltf = GLTF2().load(str(path))
    except Exception as exc:  # pygltflib raises many kinds on a damaged file
        raise ConfigError([f"{path.name}: not a readable glTF file ({type(exc).__name__}: {exc}); "
                           "export it from Blender as glTF 2.0 (.glb or .gltf + .bin)"]) from None
    if gltf is None:
        raise ConfigError([f"{path.name}: not a readable glTF file; export it as glTF 2.0 (.glb or .gltf + .bin)"])
    return gltf


def _buffers(gltf, path: Path) -> list[bytes]:
    out = []
    for i, buf in enumerate(gltf.buffers or []):
        uri = buf.uri
        if uri is None:
            blob = gltf.binary_blob()
            if blob is None:
                _fail(path, f"buffers[{i}]", "no uri and no binary chunk; re-export the model")
            out.append(bytes(blob))
        elif uri.startswith("data:"):
            try:
                out.append(base64.b64decode(uri.split(",", 1)[1]))
            except Exception:
                _fail(path, f"buffers[{i}].uri", "a data: URI that is not valid base64")
        else:
            from urllib.parse import unquote

            file = path.parent / unquote(uri)
            try:
                out.append(file.read_bytes())
            except OSError:
                _fail(path, f"buffers[{i}].uri", f"{uri!r} not found beside the model ({file}); "
                      "copy the .bin next to the .gltf or export a .glb")
        if buf.byteLength is not None and len(out[-1]) < buf.byteLength:
            _fail(path, f"buffers[{i}]", f"holds {len(out[-1])} bytes, byteLength says {buf.byteLength}")
    return out


def _view_bytes(gltf, buffers, index: int, path: Path):
    view = gltf.bufferViews[index]
    start = view.byteOffset or 0
    data = buffers[view.buffer]
    if start + view.byteLength > len(data):
        _fail(path, f"bufferViews[{index}]", "runs past the end of its buffer")
    return data[start:start + view.byteLength], view.byteStride


def _read_packed(data: bytes, offset: int, stride, count: int, ctype: int, width: int) -> np.ndarray:
    dtype = np.dtype(_COMPONENTS[ctype]).newbyteorder("<")
    item = dtype.itemsize * width
    stride = stride or item
    if count == 0:
        return np.zeros((0, width), dtype)
    need = offset + stride * (count - 1) + item
    if need > len(data):
        raise IndexError
    raw = np.frombuffer(data, dtype=np.uint8, count=need - offset, offset=offset)
    rows = np.lib.stride_tricks.as_strided(raw, shape=(count, item), strides=(stride, 1))
    return np.ascontiguousarray(rows).view(dtype).reshape(count, width)


def read_accessor(gltf, buffers, index: int, path: Path) -> np.ndarray:
    """Accessor `index` as float64 ``(count, width)`` (normalized integers scaled to [0, 1] / [-1, 1])."""
    acc = gltf.accessors[index]
    where = f"accessors[{index}]"
    if acc.componentType not in _COMPONENTS or acc.type not in _WIDTH:
        _fail(path, where, f"unsupported componentType {acc.componentType} / type {acc.type}")
    width = _WIDTH[acc.type]
    try:
        if acc.bufferView is None:
            out = np.zeros((acc.count, width), _COMPONENTS[acc.componentType])
        else:
            data, stride = _view_bytes(gltf, buffers, acc.bufferView, path)
            out = _read_packed(data, acc.byteOffset or 0, stride, acc.count, acc.componentType, width).copy()
        sparse = acc.sparse
        if sparse is not None and sparse.count:
            idata, _ = _view_bytes(gltf, buffers, sparse.indices.bufferView, path)
            idx = _read_packed(idata, sparse.indices.byteOffset or 0, None, sparse.count,
                               sparse.indices.componentType, 1)[:, 0].astype(np.int64)
            vdata, _ = _view_bytes(gltf, buffers, sparse.values.bufferView, path)
            vals = _read_packed(vdata, sparse.values.byteOffset or 0, None, sparse.count, acc.componentType, width)
            if idx.size and (idx.min() < 0 or idx.max() >= acc.count):
                _fail(path, f"{where}.sparse.indices", "index out of range of the accessor")
            out[idx] = vals
    except IndexError:
        _fail(path, where, "runs past the end of its buffer view; re-export the model")
    result = out.astype(np.float64)
    if acc.normalized and acc.componentType in _NORMALIZE:
        result = np.maximum(result / _NORMALIZE[acc.componentType], -1.0)
    return result


def _quat_matrix(q) -> np.ndarray:
    x, y, z, w = (float(c) for c in q)
    n = math.sqrt(x * x + y * y + z * z + w * w) or 1.0
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def node_local_matrix(node) -> np.ndarray:
    """A node's local (4, 4): its ``matrix`` (column-major) or ``T · R · S``."""
    if node.matrix is not None and list(node.matrix) != [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]:
        return np.array(node.matrix, dtype=float).reshape(4, 4).T
    m = np.eye(4)
    m[:3, :3] = _quat_matrix(node.rotation or (0, 0, 0, 1)) @ np.diag(node.scale or (1.0, 1.0, 1.0))
    m[:3, 3] = node.translation or (0.0, 0.0, 0.0)
    return m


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


def world_matrices(gltf, local=None, root=None) -> np.ndarray:
    """World (N, 4, 4) of every node from the hierarchy; `local` (N, 4, 4) overrides the nodes' own;
    `root` (4, 4) is applied at the scene roots (the parentless nodes), so every world is ``root · W``."""
    nodes = gltf.nodes or []
    n = len(nodes)
    if local is None:
        local = np.array([node_local_matrix(nd) for nd in nodes]).reshape(n, 4, 4)
    parent = _parents(gltf)
    world = np.full((n, 4, 4), np.nan)
    root = np.eye(4) if root is None else np.asarray(root, dtype=float)

    def solve(i, depth=0):
        if depth > n:
            raise ConfigError([f"nodes[{i}]: the node hierarchy has a cycle"])
        if np.isnan(world[i, 0, 0]):
            p = parent[i]
            world[i] = root @ local[i] if p < 0 else solve(p, depth + 1) @ local[i]
        return world[i]

    for i in range(n):
        solve(i)
    return world


def _parents(gltf) -> list[int]:
    parent = [-1] * len(gltf.nodes or [])
    for i, nd in enumerate(gltf.nodes or []):
        for c in nd.children or []:
            parent[c] = i
    return parent


def _has_matrix(node) -> bool:
    return node.matrix is not None and list(node.matrix) != [1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1, 0, 0, 0, 0, 1]


def node_trs(node) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A node's own translation (3,), rotation (4,) (x, y, z, w, normalized) and scale (3,)."""
    r = np.array(node.rotation or (0.0, 0.0, 0.0, 1.0), dtype=float)
    return (np.array(node.translation or (0.0, 0.0, 0.0), dtype=float), r / (np.linalg.norm(r) or 1.0),
            np.array(node.scale or (1.0, 1.0, 1.0), dtype=float))


def read_clips(gltf, buffers, path: Path):
    """Every glTF animation as a :class:`controller.gltf.anim.Clip` (morph-target ``weights`` left out)."""
    from controller.gltf.anim import Clip

    clips = []
    for a, anim in enumerate(gltf.animations or []):
        channels, seen = [], {}
        for c, ch in enumerate(anim.channels or []):
            where = f"animations[{a}].channels[{c}]"
            target = ch.target
            if target is None or target.node is None or target.path == "weights":
                continue  # an extension's target, or morph weights: nothing a rig has
            channel = _read_channel(gltf, buffers, path, anim, a, ch, where)
            key = (channel.node, channel.path)
            if key in seen:
                _fail(path, f"{where}.target", f"nodes[{key[0]}].{key[1]} is animated twice in one clip "
                      f"(also by {seen[key]})")
            seen[key] = where
            channels.append(channel)
        clips.append(Clip(name=(anim.name or "").strip() or f"clip{a}", index=a, channels=tuple(channels)))
    return clips


def _read_channel(gltf, buffers, path: Path, anim, a: int, ch, where: str):
    from controller.gltf.anim import INTERPOLATIONS, PATH_WIDTH, Channel

    target, nodes = ch.target, gltf.nodes or []
    if target.path not in PATH_WIDTH:
        _fail(path, f"{where}.target.path", f"{target.path!r} is not translation, rotation, scale or weights")
    if not 0 <= target.node < len(nodes):
        _fail(path, f"{where}.target.node", f"{target.node} is not a node")
    if _has_matrix(nodes[target.node]):
        _fail(path, f"{where}.target.node", f"nodes[{target.node}] has a `matrix`; an animated node must use "
              "translation / rotation / scale (glTF 2.0, \"Transformations\")")
    samplers = anim.samplers or []
    if ch.sampler is None or not 0 <= ch.sampler < len(samplers):
        _fail(path, f"{where}.sampler", f"{ch.sampler} is not a sampler of animations[{a}]")
    swhere = f"animations[{a}].samplers[{ch.sampler}]"
    sampler = samplers[ch.sampler]
    kind = sampler.interpolation or "LINEAR"
    if kind not in INTERPOLATIONS:
        _fail(path, f"{swhere}.interpolation", f"{kind!r} is not one of {', '.join(INTERPOLATIONS)}")
    times = read_accessor(gltf, buffers, sampler.input, path)
    values = read_accessor(gltf, buffers, sampler.output, path)
    width = PATH_WIDTH[target.path]
    if times.shape[1:] != (1,) or values.shape[1:] != (width,):
        _fail(path, swhere, f"input must be SCALAR times and output {width}-vectors for {target.path}, "
              f"got {times.shape[1]} and {values.shape[1]} values a key")
    times = times[:, 0]
    per_key = 3 if kind == "CUBICSPLINE" else 1
    if len(times) == 0 or len(values) != per_key * len(times):
        _fail(path, f"{swhere}.output", f"{len(values)} values for {len(times)} key times "
              f"({kind} needs {per_key} a key, and a sampler at least one key)")
    if not np.all(np.isfinite(times)) or times[0] < 0 or np.any(np.diff(times) <= 0):
        _fail(path, f"{swhere}.input", "key times must be finite, start at 0 s or later and increase strictly")
    if not np.all(np.isfinite(values)):
        _fail(path, f"{swhere}.output", "a value is not a finite number")
    tangents = {}
    if per_key == 3:  # [in-tangent, value, out-tangent] per key
        values = values.reshape(len(times), 3, width)
        tangents = dict(in_tangents=values[:, 0].copy(), out_tangents=values[:, 2].copy())
        values = values[:, 1].copy()
    if target.path == "rotation":
        norm = np.linalg.norm(values, axis=1)
        if np.any(norm < 1e-6):
            _fail(path, f"{swhere}.output", "a rotation key is a zero quaternion")
        if kind != "CUBICSPLINE":  # a spline's keys are its control values, normalized after blending
            values = values / norm[:, None]
    return Channel(node=int(target.node), path=target.path, interpolation=kind, times=times, values=values,
                   where=where, **tangents)


# --------------------------------------------------------------------------- rotations

def _rot(axis: int, angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    i, j = (axis + 1) % 3, (axis + 2) % 3
    r = np.eye(3)
    r[i, i], r[i, j], r[j, i], r[j, j] = c, -s, s, c
    return r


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


def mapped_axis(axis, frame_axes: np.ndarray, field_name: str):
    """The rig's joint axis for a mapping's ``axis`` (module docstring): a name of
    ``kinematics.rig.AXIS_NAMES`` when it is one of the bone frame's axes, else ``[x, y, z]`` in the
    bone frame. frame_axes (3, 3): the bone frame in the glTF joint's local frame (:func:`tangent_axes`),
    a signed permutation, so the conversion is exact. Raises ConfigError (one line, naming `field_name`)."""
    from kinematics.rig import AXIS_NAMES

    if isinstance(axis, str):
        if axis in AXIS_NAMES:
            return axis
        if axis not in GLTF_AXES:
            plain = axis.strip().lower().removeprefix("+")  # "Z", "+y": a name written another way
            near = [plain] if plain in MAPPING_AXES else difflib.get_close_matches(plain, MAPPING_AXES, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise ConfigError([f"{field_name}: {axis!r} is not an axis (allowed: {', '.join(GLTF_AXES)}: the glTF "
                               f"joint's local axes, as Blender's bone-local X, Y, Z; {', '.join(_AXES)}: the "
                               f"imported bone's frame, tangent along the bone; or [x, y, z] in the glTF joint's "
                               f"local frame){hint}"])
        v = np.array(GLTF_AXES[axis])
    else:
        v = np.array(axis, dtype=float)
        if not np.linalg.norm(v) > 1e-9:
            raise ConfigError([f"{field_name}: zero vector; give a direction in the glTF joint's local frame, "
                               "such as [0, 0, 1], or a name such as `z`"])
    rig = np.asarray(frame_axes).T @ v
    named = next((n for n, e in AXIS_NAMES.items() if np.array_equal(rig, e)), None)
    return named if named is not None else [float(x) + 0.0 for x in rig]


# --------------------------------------------------------------------------- the import

@dataclass
class ImportResult:
    rig_path: Path
    mesh_path: Path
    weights_path: Path
    bone_names: list[str]
    n_vertices: int
    renormalized: int = 0  # vertices whose weights did not sum to 1
    warnings: list[str] = field(default_factory=list)
    show_paths: list[Path] = field(default_factory=list)
    joints: list[JointReport] = field(default_factory=list)  # one per clip and mapped joint
    proposed_ranges: dict[str, tuple[float, float]] = field(default_factory=dict)  # joint -> range_deg
    up: str = "y"  # the file's up axis: "y" turned to the rig's +Z (describe_up), "z" kept
    # bone (a glTF joint) -> the joint's local axis its tangent is ("+y": along Blender's bones), file order
    tangents: dict[str, str] = field(default_factory=dict)


def _unique_names(gltf, joints: list[int]) -> list[str]:
    names, seen = [], set()
    for j in joints:
        base = (gltf.nodes[j].name or f"joint_{j}").strip() or f"joint_{j}"
        name, k = base, 2
        while name in seen:
            name, k = f"{base}_{k}", k + 1
        seen.add(name)
        names.append(name)
    return names


def _the_skin(gltf, path: Path) -> int:
    skins = gltf.skins or []
    if len(skins) != 1:
        what = "no skin (an unrigged mesh)" if not skins else f"{len(skins)} skins"
        raise ConfigError([f"{path.name}: skins: the model has {what}; puppetrig imports exactly one skinned "
                           "mesh: parent the mesh to one armature in Blender and export with skinning on"])
    if not skins[0].joints:
        raise ConfigError([f"{path.name}: skins[0].joints: the skin has no joints"])
    return 0


def _bones(gltf, joints: list[int], names: list[str], mapping: MappingSpec, world: np.ndarray,
           path: Path, map_name: str, warnings: list[str]):
    """Bone dicts of the rig file, the bone names and the bone frames (B, 4, 4) they must reproduce (the
    joints' frames relabelled, tangent along the bone), the bone index of every skin joint, the
    relabellings (B, 3, 3) (:func:`tangent_axes`) and the tangents chosen, all in bone (file) order."""
    joint_set = {n: i for i, n in enumerate(joints)}
    parents = _parents(gltf)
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
            rest = {_AXES[a]: math.degrees(v) for a, v in zip(axes, angles) if v != 0.0}
            if rest:
                bone["rest_deg"] = rest
        if b < len(joints) and names[b] in mapping.joints:
            bone["joint"] = mapping.joints[names[b]].model_dump(mode="json", exclude_defaults=False)
            bone["joint"]["axis"] = mapped_axis(mapping.joints[names[b]].axis, relabel[b],
                                                f"{map_name}: joints.{names[b]}.axis")
        out.append(bone)
    return (out, [bone_names[b] for b in order], rig_frames[order], {b: i for i, b in enumerate(order)},
            relabel[order], [tangents[b] for b in order])


def _skinned_primitives(gltf, skin: int, path: Path):
    prims = []
    for i, nd in enumerate(gltf.nodes or []):
        if nd.skin == skin and nd.mesh is not None:
            for k, prim in enumerate(gltf.meshes[nd.mesh].primitives):
                mode = 4 if prim.mode is None else prim.mode
                if mode != 4:
                    _fail(path, f"meshes[{nd.mesh}].primitives[{k}].mode", f"{mode} is not triangles (4); "
                          "triangulate the mesh before exporting")
                prims.append((nd.mesh, k, prim))
    if not prims:
        _fail(path, "nodes", "no node uses the skin with a mesh; parent the mesh to the armature")
    return prims


def _read_mesh(gltf, buffers, skin: int, path: Path):
    """Concatenated skinned primitives: positions (V,3), normals (V,3) or None, faces (F,3),
    skin-joint indices (V,K), weights (V,K)."""
    pos, nrm, faces, jnt, wts = [], [], [], [], []
    base = 0
    for m, k, prim in _skinned_primitives(gltf, skin, path):
        where = f"meshes[{m}].primitives[{k}]"
        attrs = prim.attributes
        if attrs.POSITION is None:
            _fail(path, f"{where}.attributes.POSITION", "missing")
        p = read_accessor(gltf, buffers, attrs.POSITION, path)
        v = len(p)
        nr = read_accessor(gltf, buffers, attrs.NORMAL, path) if attrs.NORMAL is not None else None
        if prim.indices is not None:
            f = read_accessor(gltf, buffers, prim.indices, path)[:, 0].astype(np.int64)
        else:
            f = np.arange(v, dtype=np.int64)
        if len(f) % 3 or (f.size and (f.min() < 0 or f.max() >= v)):
            _fail(path, f"{where}.indices", "not a list of triangles into the primitive's vertices")
        js, ws = [], []
        for set_ in (0, 1):
            ja, wa = getattr(attrs, f"JOINTS_{set_}", None), getattr(attrs, f"WEIGHTS_{set_}", None)
            if ja is None and wa is None:
                continue
            if ja is None or wa is None:
                _fail(path, f"{where}.attributes", f"JOINTS_{set_} and WEIGHTS_{set_} must come together")
            js.append(read_accessor(gltf, buffers, ja, path).astype(np.int64))
            ws.append(read_accessor(gltf, buffers, wa, path))
        if not js:
            _fail(path, f"{where}.attributes.JOINTS_0", "missing: the mesh has no skin weights; "
                  "weight-paint it in Blender (or parent with automatic weights)")
        pos.append(p)
        nrm.append(nr)
        faces.append(f.reshape(-1, 3) + base)
        jnt.append(np.concatenate(js, axis=1))
        wts.append(np.concatenate(ws, axis=1))
        base += v
    kmax = max(j.shape[1] for j in jnt)
    pad = lambda a: np.pad(a, ((0, 0), (0, kmax - a.shape[1])))  # noqa: E731
    normals = None if any(n is None for n in nrm) else np.concatenate(nrm)
    return (np.concatenate(pos), normals, np.concatenate(faces),
            np.concatenate([pad(j) for j in jnt]), np.concatenate([pad(w) for w in wts]))


def _write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Binary little-endian PLY with float64 positions (trimesh's own export writes float32)."""
    header = (f"ply\nformat binary_little_endian 1.0\ncomment puppetrig import\nelement vertex {len(vertices)}\n"
              "property double x\nproperty double y\nproperty double z\n"
              f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n").encode()
    fdata = np.zeros(len(faces), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    fdata["n"], fdata["v"] = 3, faces
    write_atomic(path, header + np.ascontiguousarray(vertices, dtype="<f8").tobytes() + fdata.tobytes())


def _canonical(vertices, faces, idx, w, warnings, path):
    """Reorder / merge vertices as trimesh will on reading the mesh back, so the weights still line up."""
    import trimesh

    mesh = trimesh.Trimesh(vertices, faces, process=True)
    lookup = {row.tobytes(): i for i, row in reversed(list(enumerate(np.ascontiguousarray(vertices))))}
    keep = np.array([lookup[row.tobytes()] for row in np.ascontiguousarray(mesh.vertices)], dtype=np.int64)
    if len(keep) < len(vertices):
        warnings.append(f"{path.name}: {len(vertices) - len(keep)} duplicate or unused vertices merged "
                        "(seams); each merged vertex keeps the weights of its first copy")
    return np.array(mesh.vertices), np.array(mesh.faces, dtype=np.int64), idx[keep], w[keep]


# --------------------------------------------------------------------------- animation -> shows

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


def _axis_label(v: np.ndarray) -> str:
    """A mapping's ``axis:`` for a unit vector in the glTF joint's local frame: ``x``, ``y`` or ``z``
    within 1 deg (either sign: the sign only flips the angles), else ``[x, y, z]``."""
    for name in ("x", "y", "z"):
        if abs(float(np.dot(v, GLTF_AXES[name]))) > math.cos(math.radians(1.0)):
            return name
    return "[" + ", ".join(f"{x:.3f}" for x in v) + "]"


@dataclass(frozen=True)
class JointReport:
    """What the import made of one mapped joint in one clip."""

    clip: str
    joint: str
    keys: int  # 0: no track, the joint holds rest
    clip_keys: int  # keys of the joint's own rotation channel in the clip (0: none)
    interp: str | None  # "step" | "linear" | None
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
            what = (f"{self.keys} linear keys sampled at {rate_hz:g} Hz within {tolerance_deg:g} deg "
                    f"(largest error {self.error_deg:.3f} deg)")
        lost = f"lost up to {self.lost_deg:.2f} deg off-axis" + (
            f" (at {self.lost_at_s:.2f} s)" if self.lost_deg >= 0.005 else "")
        if self.turns_about:
            lost += f"; the clip turns it mostly about {self.turns_about}"
        clamp = f"; clamped to its range by up to {self.clamped_deg:.2f} deg" if self.clamped_deg else ""
        return f"{what}; {lost}{clamp}"


@dataclass(frozen=True, eq=False)
class _Curves:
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


def _targets(bones: list[dict], bone_names: list[str], frames: np.ndarray, relabel: np.ndarray,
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


def _clip_curves(gltf, clips, targets, rate_hz: float, root: np.ndarray) -> list[_Curves]:
    """Every clip sampled on its grid: the joints' angles and lost angles, walking the node hierarchy
    with `root` (4, 4) at its roots, as the bones' rest frames were."""
    from controller.gltf.anim import clip_grid, joint_curves, joint_rotations, local_matrices, main_axis, world_over_time

    parents = _parents(gltf)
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
        out.append(_Curves(clip, grid, ticks, angles, lost, axes, channels))
    return out


def _motion_warnings(gltf, curves: list[_Curves], targets, path: Path, map_name: str) -> list[str]:
    """Warnings for what a clip does that the rig cannot: turn unmapped bones, translate or scale."""
    from controller.gltf.anim import sample_channel

    out = []
    for cc in curves:
        clip = f"{path.name}: clip {cc.clip.name!r}"
        turned = [(g.name, float(np.degrees(cc.lost[:, m].max(initial=0.0)))) for m, g in enumerate(targets)
                  if g.axis is None]
        turned = [(n, d) for n, d in turned if d > UNMAPPED_TURN_DEG]
        if turned:
            listed = ", ".join(f"{n} ({d:.1f} deg)" for n, d in turned)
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


def _ranges(spec: MappingSpec, mapped, curves: list[_Curves], path: Path, map_name: str,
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


def _clip_tracks(cc: _Curves, targets, mapped, ranges, tolerance_deg: float, spec: MappingSpec,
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
            clamped_deg=clamped, turns_about=_axis_label(cc.main_axes[m]) if lost[worst] > SUGGEST_AXIS_DEG else None))
    return tracks, np.stack(curves, axis=1) if curves else np.zeros((len(cc.grid), 0)), reports


def _clamp(cc: _Curves, m: int, joint: str, limits, given: bool, field_name: str, path: Path,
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


def _show_file_names(clips, name: str) -> list[str]:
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


def _show_text(clip, path: Path, rig_file: str, tracks, reports, rate_hz: float, tolerance_deg: float) -> str:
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


def _track_degrees(track, t: np.ndarray) -> np.ndarray:
    """A ShowTrack's value at times t (T,), as the show in-betweens it (step holds, linear, held at the ends)."""
    if track.interp == "step":
        return track.degrees[np.clip(np.searchsorted(track.times, t, side="right") - 1, 0, None)]
    return np.interp(t, track.times, track.degrees)


def _write_shows(curves, clip_tracks, rig_path: Path, out_dir: Path, name: str, path: Path,
                 rate_hz: float, tolerance_deg: float, warnings: list[str]):
    """Write one show per clip that moves a mapped joint, each measured against the clip at the control ticks."""
    show_paths, reports = [], []
    for cc, file, (tracks, target_curves, clip_reports) in zip(curves, _show_file_names([c.clip for c in curves], name),
                                                               clip_tracks):
        if not tracks:
            warnings.append(f"{path.name}: clip {cc.clip.name!r} moves no mapped joint; no show written for it")
            reports += clip_reports
            continue
        by_joint = {t.joint: t for t in tracks}
        ticks = cc.grid[cc.ticks]
        measured = []
        for r, curve in zip(clip_reports, target_curves.T):
            track = by_joint.get(r.joint)
            show = _track_degrees(track, ticks) if track is not None else np.zeros(len(ticks))
            error = float(np.max(np.abs(show - curve[cc.ticks]), initial=0.0))
            measured.append(dataclasses.replace(r, error_deg=error))
        show_path = out_dir / file
        write_atomic(show_path, _show_text(cc.clip, path, rig_path.name, tracks, measured, rate_hz, tolerance_deg))
        show_paths.append(show_path)
        reports += measured
    return show_paths, reports


def _in_mapping_terms(problems: list[str], bones: list[dict], rig_file: str, map_name: str) -> list[str]:
    """Rig-check lines about ``bones[i].joint...`` reworded as ``<map>: joints.<glTF joint>...``."""
    import re

    def field(m):
        return f"joints.{bones[int(m.group(1))]['name']}"

    out = []
    for line in problems:
        if re.match(rf"{re.escape(rig_file)}: bones\[\d+\]\.joint\b", line):
            line = map_name + re.sub(r"bones\[(\d+)\]\.joint", field, line[len(rig_file):])
        out.append(line)
    return out


def read_model_clips(model):
    """The animation clips of a glTF file (:class:`controller.gltf.anim.Clip`), as the import reads them."""
    path = Path(model)
    gltf = _load_document(path)
    return read_clips(gltf, _buffers(gltf, path), path)


def _shell_arrays(gltf, buffers, skin, skin_i: int, joints, world, where, bone_names, path: Path,
                  warnings: list[str]):
    """The skinned mesh placed at rest and its weights over the bones: vertices, faces, idx, w, renormalized."""
    if skin.inverseBindMatrices is not None:
        ibm = read_accessor(gltf, buffers, skin.inverseBindMatrices, path)
        if ibm.shape != (len(joints), 16):
            _fail(path, "skins[0].inverseBindMatrices", f"expected {len(joints)} MAT4, got {ibm.shape}")
        ibm = ibm.reshape(-1, 4, 4).transpose(0, 2, 1)
    else:
        ibm = np.broadcast_to(np.eye(4), (len(joints), 4, 4))
    pos, _normals, faces, jidx, w = _read_mesh(gltf, buffers, skin_i, path)
    if jidx.size and (jidx.min() < 0 or jidx.max() >= len(joints)):
        _fail(path, "JOINTS_0", f"joint index out of range of the skin's {len(joints)} joints")
    w = np.where(w > 0.0, w, 0.0)
    sums = w.sum(axis=1)
    renorm = int(np.count_nonzero(np.abs(sums - 1.0) > WEIGHT_SUM_TOLERANCE))
    empty = sums <= 0.0
    skin_mats = world[joints] @ ibm  # (J, 4, 4): W_i · IBM_i
    bone_of_joint = np.array([where[b] for b in range(len(joints))], dtype=np.int64)
    idx = bone_of_joint[jidx]
    root_bone = 0
    w = np.where(empty[:, None], 0.0, w / np.where(empty, 1.0, sums)[:, None])
    if empty.any():
        idx[empty, 0], w[empty, 0] = root_bone, 1.0
        warnings.append(f"{path.name}: {int(empty.sum())} vertices have no skin weight; they follow bone "
                        f"{bone_names[root_bone]!r}")
    blend = np.einsum("vk,vkij->vij", w, skin_mats[np.where(empty[:, None], 0, jidx)])
    hom = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
    rest = np.einsum("vij,vj->vi", blend, hom)[:, :3]
    used = np.unique(jidx[w > 0])
    if used.size and np.max(np.abs(skin_mats[used] - skin_mats[used[0]])) > 1e-6:
        warnings.append(f"{path.name}: the skin's bind pose is not its rest pose; the shell is placed as "
                        "glTF draws it at rest, but posed previews will differ from glTF's skinning "
                        "(apply the pose as rest pose in Blender before exporting)")
    return (*_canonical(rest, faces, idx, w, warnings, path), renorm)


def import_gltf(model, mapping, out_dir, name: str | None = None,
                tolerance_deg: float = TOLERANCE_DEG, up: str = "y") -> ImportResult:
    """Read `model` (.glb / .gltf), the servo `mapping` YAML (or None) and write rig, mesh, weights and
    one show per animation clip into `out_dir`. `tolerance_deg`: how far a sampled show may be from the
    clip's angle at a control tick. `up`: the file's up axis, "y" (glTF's; turned to the rig's +Z by
    ``Y_UP_TO_Z_UP``) or "z" (kept). Raises `ConfigError` (one line) on a file that cannot be imported."""
    from kinematics import rig_from_dict
    from skin_preview.weights import save_weights

    path = Path(model)
    out_dir = Path(out_dir)
    if not (math.isfinite(tolerance_deg) and tolerance_deg > 0):
        raise ConfigError([f"--tolerance-deg: {tolerance_deg:g} must be a positive number of degrees"])
    root = to_rig_world(up)
    spec = load_mapping(mapping) if mapping is not None else MappingSpec()
    map_name = Path(mapping).name if mapping is not None else "<no mapping>"
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError([f"--out: {out_dir} is a file, not a folder; name a folder for the rig, shell and shows"])
    if not out_dir.exists() and not out_dir.parent.is_dir():
        raise ConfigError([f"--out: {out_dir.parent} does not exist; create it, or name a folder inside one"])
    gltf = _load_document(path)
    buffers = _buffers(gltf, path)
    skin_i = _the_skin(gltf, path)
    skin = gltf.skins[skin_i]
    joints = list(skin.joints)
    if any(j < 0 or j >= len(gltf.nodes or []) for j in joints):
        _fail(path, "skins[0].joints", "a joint index is not a node")
    if len(set(joints)) != len(joints):
        _fail(path, "skins[0].joints", "a node is listed twice")
    warnings: list[str] = []
    world = world_matrices(gltf, root=root)
    names = _unique_names(gltf, joints)
    name = name or spec.name or path.stem
    bones, bone_names, frames, where, relabel, tangents = _bones(gltf, joints, names, spec, world, path,
                                                                 map_name, warnings)
    vertices, faces, idx, w, renorm = _shell_arrays(gltf, buffers, skin, skin_i, joints, world, where,
                                                    bone_names, path, warnings)

    # animation: the clips' angles decide the proposed ranges, so they come before the rig
    node_of = {i: joints[b] for b, i in where.items() if b < len(joints)}
    targets, mapped = _targets(bones, bone_names, frames, relabel, node_of, spec)
    curves = _clip_curves(gltf, read_clips(gltf, buffers, path), targets, spec.control_rate_hz, root)
    warnings += _motion_warnings(gltf, curves, targets, path, map_name)
    ranges, proposed = _ranges(spec, mapped, curves, path, map_name, warnings)
    for m, _, bone in mapped:
        bone["joint"]["range_deg"] = list(ranges[m])

    rig_path = out_dir / f"{name}.yaml"
    mesh_path = out_dir / f"{name}.ply"
    weights_path = out_dir / f"{name}.weights.npz"
    data = {"name": name, "control_rate_hz": spec.control_rate_hz, "on_stop": spec.on_stop,
            "bus": spec.bus.model_dump(mode="json"), "bones": bones,
            "shell": {"mesh": mesh_path.name, "weights": "from-file"}}
    try:
        rig = rig_from_dict(data, rig_path)
    except ConfigError as exc:  # a joint's fields came from the mapping: say so in its words
        raise ConfigError(_in_mapping_terms(exc.problems, bones, rig_path.name, map_name)) from None
    if len(frames) and np.max(np.abs(rig.rest() - frames)) > FK_TOLERANCE:
        raise ConfigError([f"{path.name}: internal: the imported rig's rest pose differs from the glTF joints by "
                           f"{np.max(np.abs(rig.rest() - frames)):.3g}; please report this model"])
    clip_tracks = [_clip_tracks(cc, targets, mapped, ranges, tolerance_deg, spec, map_name, path, warnings)
                   for cc in curves]
    import yaml

    turn = ("turned from glTF's +Y up to +Z up, (x, y, z) -> (x, -z, y)" if up == "y"
            else "in the file's coordinates (--up z)")
    text = (f"# imported from {path.name} by `puppetrig import`, {turn}\n"
            + _frames_comment(bones, bone_names, tangents, where, len(joints), spec, map_name)
            + "".join(f"# {j}: range_deg proposed from the clips' angles; narrow it to what the mechanism allows\n"
                      for j in proposed)
            + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120))
    out_dir.mkdir(exist_ok=True)  # only now that nothing can fail before the files are written
    _write_ply(mesh_path, vertices, faces)
    save_weights(weights_path, idx, w, bone_names)
    write_atomic(rig_path, text)
    show_paths, reports = _write_shows(curves, clip_tracks, rig_path, out_dir, name, path,
                                       spec.control_rate_hz, tolerance_deg, warnings)
    joint_tangents = {n: t.label for i, (n, t) in enumerate(zip(bone_names, tangents))
                     if i in node_of}
    return ImportResult(rig_path, mesh_path, weights_path, bone_names, len(vertices), renorm, warnings,
                        show_paths, reports, proposed, up, joint_tangents)


def _frames_comment(bones: list[dict], bone_names: list[str], tangents, where: dict[int, int], n_joints: int,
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
