"""A glTF 2.0 file (Blender's .glb, or .gltf + .bin) read into arrays: buffers, accessors, nodes, the skin's mesh, clips.

Data form
---------
- :func:`load_document`: the file as a pygltflib ``GLTF2`` (pygltflib is imported there only: it is
  heavy); :func:`read_buffers`: its buffers as ``bytes``, in order (the .glb's binary chunk, ``data:``
  URIs, or files beside a .gltf).
- :func:`read_accessor`: one accessor as float64 ``(count, width)``, normalized integers scaled to
  [0, 1] / [-1, 1], sparse values applied.
- Nodes: :func:`node_local_matrix` ``(4, 4)`` (the node's ``matrix``, column-major in the file, or
  ``T · R · S``), :func:`node_trs` (translation ``(3,)``, rotation ``(4,)`` in glTF's order
  (x, y, z, w), scale ``(3,)``), :func:`node_parents` ``(N,)`` (-1 for a scene root) and
  :func:`world_matrices` ``(N, 4, 4)``, the hierarchy's products with an optional ``(4, 4)`` at the
  scene roots (the import's +Y up -> +Z up turn, :mod:`controller.gltf.frames`).
- :func:`the_skins`: the skins bound to meshes, all over one skeleton (else refused);
  :func:`read_mesh`: one skin's primitives concatenated: positions ``(V, 3)``, normals ``(V, 3)`` or
  None, faces ``(F, 3)``, skin-joint indices ``(V, K)`` and weights ``(V, K)`` (JOINTS_0/WEIGHTS_0, and _1).
- :func:`read_clips`: every animation as a :class:`controller.gltf.anim.Clip` (morph-target
  ``weights`` left out).

Errors: whatever the file gets wrong raises ``ConfigError`` with one line, ``FILE: FIELD: what is wrong``
and what to do in Blender (:func:`fail`).
"""

from __future__ import annotations

import base64
import math
from pathlib import Path

import numpy as np

from kinematics.config import ConfigError

_COMPONENTS = {5120: np.int8, 5121: np.uint8, 5122: np.int16, 5123: np.uint16, 5125: np.uint32, 5126: np.float32}
_NORMALIZE = {5120: 127.0, 5121: 255.0, 5122: 32767.0, 5123: 65535.0}
_WIDTH = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


# --------------------------------------------------------------------------- the file and its accessors

def fail(path: Path, where: str, what: str):
    raise ConfigError([f"{path.name}: {where}: {what}"])


def load_document(path: Path):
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


def read_buffers(gltf, path: Path) -> list[bytes]:
    out = []
    for i, buf in enumerate(gltf.buffers or []):
        uri = buf.uri
        if uri is None:
            blob = gltf.binary_blob()
            if blob is None:
                fail(path, f"buffers[{i}]", "no uri and no binary chunk; re-export the model")
            out.append(bytes(blob))
        elif uri.startswith("data:"):
            try:
                out.append(base64.b64decode(uri.split(",", 1)[1]))
            except Exception:
                fail(path, f"buffers[{i}].uri", "a data: URI that is not valid base64")
        else:
            from urllib.parse import unquote

            file = path.parent / unquote(uri)
            try:
                out.append(file.read_bytes())
            except OSError:
                fail(path, f"buffers[{i}].uri", f"{uri!r} not found beside the model ({file}); "
                     "copy the .bin next to the .gltf or export a .glb")
        if buf.byteLength is not None and len(out[-1]) < buf.byteLength:
            fail(path, f"buffers[{i}]", f"holds {len(out[-1])} bytes, byteLength says {buf.byteLength}")
    return out


def _view_bytes(gltf, buffers, index: int, path: Path):
    view = gltf.bufferViews[index]
    start = view.byteOffset or 0
    data = buffers[view.buffer]
    if start + view.byteLength > len(data):
        fail(path, f"bufferViews[{index}]", "runs past the end of its buffer")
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
        fail(path, where, f"unsupported componentType {acc.componentType} / type {acc.type}")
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
                fail(path, f"{where}.sparse.indices", "index out of range of the accessor")
            out[idx] = vals
    except IndexError:
        fail(path, where, "runs past the end of its buffer view; re-export the model")
    result = out.astype(np.float64)
    if acc.normalized and acc.componentType in _NORMALIZE:
        result = np.maximum(result / _NORMALIZE[acc.componentType], -1.0)
    return result


# --------------------------------------------------------------------------- nodes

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


def world_matrices(gltf, local=None, root=None) -> np.ndarray:
    """World (N, 4, 4) of every node from the hierarchy; `local` (N, 4, 4) overrides the nodes' own;
    `root` (4, 4) is applied at the scene roots (the parentless nodes), so every world is ``root · W``."""
    nodes = gltf.nodes or []
    n = len(nodes)
    if local is None:
        local = np.array([node_local_matrix(nd) for nd in nodes]).reshape(n, 4, 4)
    parent = node_parents(gltf)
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


def node_parents(gltf) -> list[int]:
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


# --------------------------------------------------------------------------- the skin and its mesh

def the_skins(gltf, path: Path) -> list[int]:
    """The skins the import merges into one shell: those a mesh node uses (Blender writes one per mesh
    bound to the armature: body, eyes, clothes), all over the same joints (the first one's order is
    the rig's). Skins over different skeletons are refused, naming a mesh and skin of each."""
    skins = gltf.skins or []
    if not skins:
        raise ConfigError([f"{path.name}: skins: the model has no skin (an unrigged mesh); parent the mesh to "
                           "an armature in Blender and export with skinning on"])
    used = sorted({nd.skin for nd in gltf.nodes or [] if nd.skin is not None and nd.mesh is not None})
    if any(not 0 <= s < len(skins) for s in used):
        fail(path, "nodes", "a node's skin is not in skins")
    used = used or [0]  # no mesh uses a skin: read_mesh says so
    for s in used:
        if not skins[s].joints:
            raise ConfigError([f"{path.name}: skins[{s}].joints: the skin has no joints"])
    first = set(skins[used[0]].joints)
    other = next((s for s in used if set(skins[s].joints) != first), None)
    if other is not None:
        raise ConfigError([f"{path.name}: skins: {skin_label(gltf, used[0])} and {skin_label(gltf, other)} "
                           "are bound to different skeletons (their joints differ); puppetrig imports one "
                           "armature: bind every mesh to the same armature in Blender (or export one)"])
    return used


def skin_label(gltf, s: int) -> str:
    """``mesh 'Body' (skin 'Armature', skins[0])``: how a message names a skin and a mesh bound to it."""
    meshes = [nd for nd in gltf.nodes or [] if nd.skin == s and nd.mesh is not None]
    mesh = (gltf.meshes[meshes[0].mesh].name or meshes[0].name or f"meshes[{meshes[0].mesh}]") if meshes else "-"
    return f"mesh {mesh!r} (skin {gltf.skins[s].name or '(unnamed)'!r}, skins[{s}])"


def armature_name(gltf, joints: list[int], skin: int) -> str | None:
    """The rig's default name: the armature's, where the file names one. Blender writes the armature
    object as the root joint's parent node (no mesh, not a joint); else the skin's ``skeleton`` node,
    else the one root joint. As a file name (runs of other characters than letters, digits, ``_`` and
    ``-`` become ``_``); None where none is named."""
    import re

    nodes, parents = gltf.nodes or [], node_parents(gltf)
    roots = {j for j in joints if parents[j] not in joints}
    candidates = []
    if len(roots) == 1:
        root = next(iter(roots))
        up = parents[root]
        if up >= 0 and nodes[up].mesh is None and nodes[up].skin is None:
            candidates.append(up)
    skeleton = gltf.skins[skin].skeleton
    if skeleton is not None and 0 <= skeleton < len(nodes):
        candidates.append(skeleton)
    candidates += sorted(roots) if len(roots) == 1 else []
    for n in candidates:
        name = re.sub(r"[^A-Za-z0-9_-]+", "_", nodes[n].name or "").strip("_")
        if name:
            return name
    return None


def joint_names(gltf, joints: list[int]) -> list[str]:
    names, seen = [], set()
    for j in joints:
        base = (gltf.nodes[j].name or f"joint_{j}").strip() or f"joint_{j}"
        name, k = base, 2
        while name in seen:
            name, k = f"{base}_{k}", k + 1
        seen.add(name)
        names.append(name)
    return names


def _skinned_primitives(gltf, skin: int, path: Path):
    prims = []
    for i, nd in enumerate(gltf.nodes or []):
        if nd.skin == skin and nd.mesh is not None:
            for k, prim in enumerate(gltf.meshes[nd.mesh].primitives):
                mode = 4 if prim.mode is None else prim.mode
                if mode != 4:
                    fail(path, f"meshes[{nd.mesh}].primitives[{k}].mode", f"{mode} is not triangles (4); "
                         "triangulate the mesh before exporting")
                prims.append((nd.mesh, k, prim))
    if not prims:
        fail(path, "nodes", "no node uses the skin with a mesh; parent the mesh to the armature")
    return prims


def read_mesh(gltf, buffers, skin: int, path: Path):
    """Concatenated skinned primitives: positions (V,3), normals (V,3) or None, faces (F,3),
    skin-joint indices (V,K), weights (V,K)."""
    pos, nrm, faces, jnt, wts = [], [], [], [], []
    base = 0
    for m, k, prim in _skinned_primitives(gltf, skin, path):
        where = f"meshes[{m}].primitives[{k}]"
        attrs = prim.attributes
        if attrs.POSITION is None:
            fail(path, f"{where}.attributes.POSITION", "missing")
        p = read_accessor(gltf, buffers, attrs.POSITION, path)
        v = len(p)
        nr = read_accessor(gltf, buffers, attrs.NORMAL, path) if attrs.NORMAL is not None else None
        if prim.indices is not None:
            f = read_accessor(gltf, buffers, prim.indices, path)[:, 0].astype(np.int64)
        else:
            f = np.arange(v, dtype=np.int64)
        if len(f) % 3 or (f.size and (f.min() < 0 or f.max() >= v)):
            fail(path, f"{where}.indices", "not a list of triangles into the primitive's vertices")
        js, ws = [], []
        for set_ in (0, 1):
            ja, wa = getattr(attrs, f"JOINTS_{set_}", None), getattr(attrs, f"WEIGHTS_{set_}", None)
            if ja is None and wa is None:
                continue
            if ja is None or wa is None:
                fail(path, f"{where}.attributes", f"JOINTS_{set_} and WEIGHTS_{set_} must come together")
            js.append(read_accessor(gltf, buffers, ja, path).astype(np.int64))
            ws.append(read_accessor(gltf, buffers, wa, path))
        if not js:
            fail(path, f"{where}.attributes.JOINTS_0", "missing: the mesh has no skin weights; "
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


# --------------------------------------------------------------------------- animation clips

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
                fail(path, f"{where}.target", f"nodes[{key[0]}].{key[1]} is animated twice in one clip "
                     f"(also by {seen[key]})")
            seen[key] = where
            channels.append(channel)
        clips.append(Clip(name=(anim.name or "").strip() or f"clip{a}", index=a, channels=tuple(channels)))
    return clips


def _read_channel(gltf, buffers, path: Path, anim, a: int, ch, where: str):
    from controller.gltf.anim import INTERPOLATIONS, PATH_WIDTH, Channel

    target, nodes = ch.target, gltf.nodes or []
    if target.path not in PATH_WIDTH:
        fail(path, f"{where}.target.path", f"{target.path!r} is not translation, rotation, scale or weights")
    if not 0 <= target.node < len(nodes):
        fail(path, f"{where}.target.node", f"{target.node} is not a node")
    if _has_matrix(nodes[target.node]):
        fail(path, f"{where}.target.node", f"nodes[{target.node}] has a `matrix`; an animated node must use "
             "translation / rotation / scale (glTF 2.0, \"Transformations\")")
    samplers = anim.samplers or []
    if ch.sampler is None or not 0 <= ch.sampler < len(samplers):
        fail(path, f"{where}.sampler", f"{ch.sampler} is not a sampler of animations[{a}]")
    swhere = f"animations[{a}].samplers[{ch.sampler}]"
    sampler = samplers[ch.sampler]
    kind = sampler.interpolation or "LINEAR"
    if kind not in INTERPOLATIONS:
        fail(path, f"{swhere}.interpolation", f"{kind!r} is not one of {', '.join(INTERPOLATIONS)}")
    times = read_accessor(gltf, buffers, sampler.input, path)
    values = read_accessor(gltf, buffers, sampler.output, path)
    width = PATH_WIDTH[target.path]
    if times.shape[1:] != (1,) or values.shape[1:] != (width,):
        fail(path, swhere, f"input must be SCALAR times and output {width}-vectors for {target.path}, "
             f"got {times.shape[1]} and {values.shape[1]} values a key")
    times = times[:, 0]
    per_key = 3 if kind == "CUBICSPLINE" else 1
    if len(times) == 0 or len(values) != per_key * len(times):
        fail(path, f"{swhere}.output", f"{len(values)} values for {len(times)} key times "
             f"({kind} needs {per_key} a key, and a sampler at least one key)")
    if not np.all(np.isfinite(times)) or times[0] < 0 or np.any(np.diff(times) <= 0):
        fail(path, f"{swhere}.input", "key times must be finite, start at 0 s or later and increase strictly")
    if not np.all(np.isfinite(values)):
        fail(path, f"{swhere}.output", "a value is not a finite number")
    tangents = {}
    if per_key == 3:  # [in-tangent, value, out-tangent] per key
        values = values.reshape(len(times), 3, width)
        tangents = dict(in_tangents=values[:, 0].copy(), out_tangents=values[:, 2].copy())
        values = values[:, 1].copy()
    if target.path == "rotation":
        norm = np.linalg.norm(values, axis=1)
        if np.any(norm < 1e-6):
            fail(path, f"{swhere}.output", "a rotation key is a zero quaternion")
        if kind != "CUBICSPLINE":  # a spline's keys are its control values, normalized after blending
            values = values / norm[:, None]
    return Channel(node=int(target.node), path=target.path, interpolation=kind, times=times, values=values,
                   where=where, **tangents)


def read_model_clips(model):
    """The animation clips of a glTF file (:class:`controller.gltf.anim.Clip`), as the import reads them."""
    path = Path(model)
    gltf = load_document(path)
    return read_clips(gltf, read_buffers(gltf, path), path)
