"""A show as a skinned, animated glTF 2.0 file (``.glb``, or ``.gltf`` + ``.bin``), for Blender or any glTF viewer.

`export_gltf(show, shell, out)` writes one file (two for ``.gltf``), atomically:

- nodes ``0 .. B-1``: the rig's bones in file order, named as the bones, children as in the rig; a
  node's translation and rotation are its bone's offset ``T(attach) · R_rest`` (the root's
  ``T(origin) · [tangent | normal | binormal]``), no scale, so the node hierarchy below node
  ``B + 1`` is ``rig.rest()`` at rest. Node ``B``: the shell mesh, skinned (glTF skinning ignores
  its transform). Node ``B + 1``, the only scene root, named as the rig: the turn from the rig's
  world to glTF's (see Coordinates), its children the root bone and the mesh node, as Blender
  exports an armature. A joint's local frame is its bone's frame: local x = tangent (along the bone,
  toward its child), y = normal, z = binormal.
- one skin: joints = every bone (joint i = node i), inverse bind matrices ``rig.rest()^-1``,
  skeleton = the root bone. The mesh's vertices are the rig's, so ``jointWorld · IBM`` is the turn
  at rest and a viewer draws the shell turned as the bones are.
- the mesh: the shell at rest (``POSITION``, ``NORMAL``, triangles), ``JOINTS_0`` / ``WEIGHTS_0``
  its four heaviest influences, renormalized.
- one animation named as the show: per jointed bone a LINEAR ``rotation`` channel,
  ``R_rest · Rot(axis, θ(t))`` as quaternions at ``t = k / fps`` (default the rig's control rate)
  and the show's end. With ``tolerance_deg`` each channel is thinned (Ramer-Douglas-Peucker on
  θ): slerp between two rotations about one axis is linear in the angle, so the thinned channel
  is within the tolerance of the samples; keys are at most MAX_KEY_STEP_DEG apart, because
  slerp takes the shorter way round.

Coordinates
-----------
Metres. Rigs are +Z up, glTF is +Y up with +Z to the front (glTF 2.0, "Coordinate System and
Units"). The scene root node holds the inverse of the import's turn
(:data:`controller.gltf.frames.Y_UP_TO_Z_UP`), -90 deg about x: ``(x, y, z)_rig -> (x, z, -y)_glTF``,
rotation ``(x, y, z, w) = (-sqrt(1/2), 0, 0, sqrt(1/2))``; everything below it (bone offsets,
vertices, normals, inverse bind matrices, the animated rotations) stays in the rig's terms. So the
glTF world of every node is ``R^-1 · rig.forward(θ)``: Blender's importer turns glTF back to +Z up
and shows the puppet upright (the scene root becomes the armature object, with a -90 deg rotation
about x that its bones' rest frames undo), and import -> export -> import gives the same rig and
angles.
``up="z"`` writes no turn (the rig's world as glTF's; ``puppetrig import --up z`` reads it back).

Bone frames
-----------
The joints' frames are the rig's bone frames, not those of the file a rig was imported from: a bone
imported from Blender (along its local +y) is written along its local +x. Re-imported, each bone's
child lies on its +x, the import's tangent choice (:func:`controller.gltf.frames.choose_tangents`) picks
+x (leaves follow their parent), the relabelling is the identity and the rig and angles come back the
same. A mapping for the exported file names axes in these frames: ``tangent``, ``normal``,
``binormal`` mean what they meant for the original import (here the joints' ``x``, ``y``, ``z``), but
``x``, ``y``, ``z`` of the original file are in general other axes now (the imported rig file's header
says which original local axis each bone's tangent, normal and binormal are).
glTF viewers skin with linear blending (the specification's), not puppetrig's dual quaternions.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinematics import ConfigError, Rig
from kinematics.quat import quat_from_axis_angle, quat_mul
from kinematics.rotation_matrix import quat_from_matrix

__all__ = ["INFLUENCES", "MAX_KEY_STEP_DEG", "ExportResult", "export_gltf", "sample_times"]

#: glTF's JOINTS_0 / WEIGHTS_0 hold four influences a vertex (more need JOINTS_1, which few viewers read).
INFLUENCES = 4
#: The scene root's rotation, (x, y, z, w): -90 deg about x, the rig's +Z up -> glTF's +Y up, the
#: inverse of controller.gltf.frames.Y_UP_TO_Z_UP. JSON keeps it as float64.
Z_UP_TO_Y_UP_XYZW = (-float(np.sqrt(0.5)), 0.0, 0.0, float(np.sqrt(0.5)))
#: Largest turn of a joint between two keys: slerp goes the shorter way, so two keys 180 deg or more
#: apart would turn the wrong way; 90 leaves room for the rest rotation's rounding.
MAX_KEY_STEP_DEG = 90.0

_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963
_FLOAT, _UBYTE, _USHORT, _UINT = 5126, 5121, 5123, 5125


@dataclass(frozen=True)
class ExportResult:
    path: Path
    n_bones: int
    n_vertices: int
    n_samples: int  # sample times of the show
    n_keys: int  # rotation keys over all channels (after thinning)
    fps: float


def sample_times(duration: float, fps: float) -> np.ndarray:
    """``k / fps`` for k = 0 .. floor(duration * fps), and the show's end (T,) s."""
    times = np.arange(int(np.floor(duration * fps + 1e-9)) + 1) / fps
    return times if duration - times[-1] <= 1e-9 else np.append(times, duration)


def export_gltf(show, shell, out, fps: float | None = None, tolerance_deg: float | None = None,
                up: str = "y") -> ExportResult:
    """Write `show` on its rig with the `shell` (skin_preview.shell.ShellMesh) to `out` (.glb or .gltf).

    fps : samples a second (default: the rig's control rate). tolerance_deg : thin each channel
    to within this of the samples (default: keep every sample). up : "y" (glTF's standard: the
    scene root turns the rig's +Z up to +Y up) or "z" (no turn). Raises ConfigError (one line).
    """
    import pygltflib as g  # heavy: only here

    from controller.gltf.frames import UP_AXES

    if up not in UP_AXES:
        raise ConfigError([f"up: {up!r} is not one of {', '.join(UP_AXES)}"])

    out = Path(out)
    rig = show.rig
    fps = rig.control_rate_hz if fps is None else float(fps)
    times = sample_times(show.duration, fps)
    doc, blob = _Builder(g), None
    nodes = _bone_nodes(g, rig)
    mesh_node = g.Node(name=f"{rig.name}_shell", mesh=0, skin=0)
    root = next(b.index for b in rig.bones if b.parent < 0)
    turn = Z_UP_TO_Y_UP_XYZW if up == "y" else (0.0, 0.0, 0.0, 1.0)
    scene_root = g.Node(name=rig.name, rotation=list(turn), children=[root, len(nodes)])
    doc.gltf.nodes = nodes + [mesh_node, scene_root]
    doc.gltf.scenes = [g.Scene(name=rig.name, nodes=[len(nodes) + 1])]
    doc.gltf.scene = 0
    doc.gltf.meshes = [g.Mesh(name=f"{rig.name}_shell", primitives=[_primitive(g, doc, shell, rig)])]
    ibm = np.linalg.inv(rig.rest()).transpose(0, 2, 1)  # column-major, as glTF stores a MAT4
    doc.gltf.skins = [g.Skin(name=rig.name, joints=list(range(rig.n_bones)), skeleton=root,
                             inverseBindMatrices=doc.accessor(ibm.reshape(-1, 16), _FLOAT, "MAT4"))]
    n_keys = _animation(g, doc, show, times, tolerance_deg)
    blob = doc.blob()
    _save(g, doc.gltf, blob, out)
    return ExportResult(out, rig.n_bones, shell.n_vertices, len(times), n_keys, fps)


# --------------------------------------------------------------------------- document parts


class _Builder:
    """A glTF document and the one binary buffer its accessors point into."""

    def __init__(self, g):
        self.g = g
        self.gltf = g.GLTF2(asset=g.Asset(version="2.0", generator="puppetrig preview"),
                            accessors=[], bufferViews=[], buffers=[])
        self._chunks: list[bytes] = []
        self._length = 0

    def accessor(self, array: np.ndarray, ctype: int, type_: str, target: int | None = None,
                 bounds: bool = False) -> int:
        """A tightly packed accessor of ``array (count, width)`` in its own 4-byte aligned view."""
        dtype = {_FLOAT: "<f4", _UBYTE: "u1", _USHORT: "<u2", _UINT: "<u4"}[ctype]
        data = np.ascontiguousarray(array, dtype=dtype)
        raw = data.tobytes()
        self.gltf.bufferViews.append(self.g.BufferView(buffer=0, byteOffset=self._length, byteLength=len(raw),
                                                       target=target))
        self._chunks.append(raw + b"\0" * (-len(raw) % 4))
        self._length += len(self._chunks[-1])
        extra = {}
        if bounds:  # required for POSITION and animation inputs
            extra = dict(min=[float(x) for x in data.min(axis=0)], max=[float(x) for x in data.max(axis=0)])
        self.gltf.accessors.append(self.g.Accessor(bufferView=len(self.gltf.bufferViews) - 1, componentType=ctype,
                                                   count=len(data), type=type_, **extra))
        return len(self.gltf.accessors) - 1

    def blob(self) -> bytes:
        data = b"".join(self._chunks)
        self.gltf.buffers = [self.g.Buffer(byteLength=len(data))]
        return data


def _bone_nodes(g, rig: Rig) -> list:
    """One node per bone: its offset as translation + rotation (x, y, z, w), children as in the rig."""
    offsets = np.array([b.offset for b in rig.bones]).reshape(-1, 4, 4)
    q = _xyzw(quat_from_matrix(offsets[:, :3, :3]))
    nodes = []
    for b in rig.bones:
        kids = [c.index for c in rig.bones if c.parent == b.index]
        nodes.append(g.Node(name=b.name, translation=[float(x) for x in offsets[b.index, :3, 3]],
                            rotation=[float(x) for x in q[b.index]], children=kids or None))
    return nodes


def _xyzw(q_wxyz: np.ndarray) -> np.ndarray:
    return np.concatenate([q_wxyz[..., 1:], q_wxyz[..., :1]], axis=-1)


def top_influences(indices: np.ndarray, weights: np.ndarray, k: int = INFLUENCES) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` heaviest influences (V, k) of (V, K) skin weights, renormalized; zero-padded when K < k."""
    order = np.argsort(-weights, axis=1, kind="stable")[:, :k]
    idx = np.take_along_axis(indices, order, axis=1)
    w = np.take_along_axis(weights, order, axis=1)
    pad = k - idx.shape[1]
    if pad > 0:
        idx = np.pad(idx, ((0, 0), (0, pad)))
        w = np.pad(w, ((0, 0), (0, pad)))
    w = np.where(w > 0, w, 0.0)
    w /= np.where(w.sum(axis=1, keepdims=True) > 0, w.sum(axis=1, keepdims=True), 1.0)
    return idx, w


def _primitive(g, doc: _Builder, shell, rig: Rig):
    idx, w = top_influences(shell.bone_indices, shell.bone_weights)
    normals = np.asarray(shell.normals, dtype=np.float64)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.where(length > 1e-12, normals / np.where(length > 1e-12, length, 1.0), [0.0, 0.0, 1.0])
    joint_type = _UBYTE if rig.n_bones <= 256 else _USHORT
    index_type = _USHORT if shell.n_vertices < 65535 else _UINT  # 65535 is a restart index in some APIs
    attributes = g.Attributes(
        POSITION=doc.accessor(shell.vertices, _FLOAT, "VEC3", _ARRAY_BUFFER, bounds=True),
        NORMAL=doc.accessor(normals, _FLOAT, "VEC3", _ARRAY_BUFFER),
        JOINTS_0=doc.accessor(idx, joint_type, "VEC4", _ARRAY_BUFFER),
        WEIGHTS_0=doc.accessor(w, _FLOAT, "VEC4", _ARRAY_BUFFER))
    faces = doc.accessor(np.asarray(shell.faces).reshape(-1, 1), index_type, "SCALAR", _ELEMENT_ARRAY_BUFFER)
    return g.Primitive(attributes=attributes, indices=faces, mode=4)


def _animation(g, doc: _Builder, show, times: np.ndarray, tolerance_deg: float | None) -> int:
    """One LINEAR rotation channel per jointed bone; returns the number of keys written."""
    from controller.thinning import thin

    rig = show.rig
    angles = show.sample(times)  # (T, J) rad
    channels, samplers, n_keys = [], [], 0
    rest = quat_from_matrix(np.array([b.offset[:3, :3] for b in rig.bones]).reshape(-1, 3, 3))
    shared_input = None
    for joint in rig.joints:
        theta = angles[:, joint.index]
        if tolerance_deg is None:
            keep = np.arange(len(times))
            shared_input = doc.accessor(times[:, None], _FLOAT, "SCALAR", bounds=True) if shared_input is None \
                else shared_input
            input_ = shared_input
        else:
            keep = thin(times, np.degrees(theta), tolerance_deg, max_step=MAX_KEY_STEP_DEG)
            input_ = doc.accessor(times[keep, None], _FLOAT, "SCALAR", bounds=True)
        _check_steps(theta[keep], times[keep], joint.name, show)
        q = quat_mul(rest[joint.bone], quat_from_axis_angle(joint.axis, theta[keep]))
        output = doc.accessor(_xyzw(q), _FLOAT, "VEC4")
        samplers.append(g.AnimationSampler(input=input_, output=output, interpolation="LINEAR"))
        channels.append(g.AnimationChannel(sampler=len(samplers) - 1,
                                           target=g.AnimationChannelTarget(node=joint.bone, path="rotation")))
        n_keys += len(keep)
    if channels:
        doc.gltf.animations = [g.Animation(name=show.name, samplers=samplers, channels=channels)]
    return n_keys


def _check_steps(theta: np.ndarray, times: np.ndarray, joint: str, show) -> None:
    step = np.degrees(np.abs(np.diff(theta)))
    if step.size and step.max() > MAX_KEY_STEP_DEG:
        k = int(np.argmax(step))
        raise ConfigError([f"--fps: {joint} turns {step[k]:.0f} deg between samples at {times[k]:.3f} and "
                           f"{times[k + 1]:.3f} s of {show.path.name}; glTF would turn it the short way round: "
                           f"raise --fps (at most {MAX_KEY_STEP_DEG:g} deg a sample)"])


# --------------------------------------------------------------------------- files


def _save(g, gltf, blob: bytes, out: Path) -> None:
    from kinematics.files import write_atomic


    if out.suffix.lower() == ".glb":
        gltf.set_binary_blob(blob)
        write_atomic(out, b"".join(gltf.save_to_bytes()))
        return
    bin_path = out.with_suffix(".bin")
    gltf.buffers[0].uri = bin_path.name
    write_atomic(bin_path, blob)  # the .bin first: a .gltf never points at a missing buffer
    write_atomic(out, gltf.gltf_to_json())
