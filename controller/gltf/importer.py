"""Import a skinned, animated glTF model (Blender's .glb / .gltf + .bin) as a puppetrig rig, shell, weights and shows.

`import_gltf(model, mapping, out_dir)` writes into ``out_dir`` (atomically):

- ``<name>.yaml``: the rig, one bone per glTF skin joint, ``shell: {mesh: <name>.ply, weights: from-file}``;
- ``<name>.ply``: the skinned mesh in the rig's rest pose (binary PLY, float64 positions); several meshes
  bound to one armature (Blender writes a skin per mesh: body, eyes, clothes) are one shell;
- ``<name>.weights.npz``: its skin weights (:func:`skin_preview.save_weights`, keyed by bone name);
- ``<name>.<clip>.show.yaml``: one show per animation clip (glTF animation) that moves a mapped joint.

The work is shared out by concept: :mod:`controller.gltf.document` reads the file into arrays,
:mod:`controller.gltf.mapping` the servo mapping, :mod:`controller.gltf.frames` turns the world +Y up
-> +Z up and makes the bones (frames, tangents, rest rotations), :mod:`controller.gltf.clips` turns the
animation clips into shows (with :mod:`controller.gltf.anim`'s maths); this module places the shell,
checks the rig, and writes the files, nothing before everything has been checked.

The shell
---------
R is the turn of the file's world to the rig's (:data:`controller.gltf.frames.Y_UP_TO_Z_UP`, or the
identity for ``--up z``).

- Mesh rest placement: each vertex v (mesh space) is placed where glTF draws it at the rest pose,
  turned by R, ``R · sum_i w_i · W_i · IBM_i · v`` (W_i the joint's world rest matrix in the file,
  IBM_i its inverse bind matrix, identity when absent). When the bind pose is the rest pose
  (``W_i · IBM_i`` equal for all joints, as Blender exports) LBS of the imported shell reproduces
  glTF's skinning exactly (turned by R); otherwise a warning is added. The file's NORMALs are not
  read: the shell's normals come from its faces, which turn with the vertices.
- Several skins: every skin a mesh uses must list the same joints (the first skin's order is the
  rig's; the others' joint indices are remapped to it) and bind them in one pose: inverse bind
  matrices may differ by each mesh's own authoring transform G_s (IBM_s,i = inv(B_i) · G_s), so
  inv(IBM_0,i) · IBM_s,i must be one matrix for all joints i. Each mesh is placed with its own
  IBMs; the meshes' vertices, faces and weights are concatenated. Skins over different joints, or
  binding them in other poses, are refused, naming a mesh and skin of each.
- Weights (JOINTS_0/WEIGHTS_0, and _1) are renormalized to sum 1; the vertices that were off by
  more than 1e-3 are counted in a warning. A vertex with no weight at all follows the root bone.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from kinematics.config import ConfigError
from kinematics.files import write_atomic

from controller.gltf.clips import (
    TOLERANCE_DEG,
    JointReport,
    clip_curves,
    clip_tracks,
    joint_ranges,
    joint_targets,
    motion_warnings,
    show_file_names,
    show_text,
    track_degrees,
)
from controller.gltf.document import (
    armature_name,
    fail,
    joint_names,
    load_document,
    read_accessor,
    read_buffers,
    read_clips,
    read_mesh,
    the_skins,
    world_matrices,
)
from controller.gltf.frames import frames_comment, rig_bones, to_rig_world
from controller.gltf.mapping import MappingSpec, in_mapping_terms, load_mapping

#: Rig FK must reproduce the glTF joints' world matrices this closely (metres / unit axes).
FK_TOLERANCE = 1e-9
#: Weight rows whose sum is off 1 by more than this are counted in the renormalization warning.
WEIGHT_SUM_TOLERANCE = 1e-3
#: Two skins over one skeleton must agree on its bind pose this closely (float32 inverse bind matrices).
BIND_TOLERANCE = 1e-5


@dataclass
class ImportResult:
    """What `import_gltf` wrote and what it made of the model (the CLI's summary)."""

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
    map_name = Path(mapping).name if mapping is not None else "--map"  # only mapped joints are named by it
    if out_dir.exists() and not out_dir.is_dir():
        raise ConfigError([f"--out: {out_dir} is a file, not a folder; name a folder for the rig, shell and shows"])
    if not out_dir.exists() and not out_dir.parent.is_dir():
        raise ConfigError([f"--out: {out_dir.parent} does not exist; create it, or name a folder inside one"])
    gltf = load_document(path)
    buffers = read_buffers(gltf, path)
    skins = the_skins(gltf, path)
    joints = list(gltf.skins[skins[0]].joints)
    for s in skins:
        if any(j < 0 or j >= len(gltf.nodes or []) for j in gltf.skins[s].joints):
            fail(path, f"skins[{s}].joints", "a joint index is not a node")
        if len(set(gltf.skins[s].joints)) != len(gltf.skins[s].joints):
            fail(path, f"skins[{s}].joints", "a node is listed twice")
    warnings: list[str] = []
    world = world_matrices(gltf, root=root)
    names = joint_names(gltf, joints)
    name = name or spec.name or armature_name(gltf, joints, skins[0]) or path.stem
    bones, bone_names, frames, where, relabel, tangents = rig_bones(gltf, joints, names, spec, world, path,
                                                                    map_name, warnings)
    vertices, faces, idx, w, renorm = _shell_arrays(gltf, buffers, skins, joints, world, where, bone_names,
                                                    path, warnings)

    # animation: the clips' angles decide the proposed ranges, so they come before the rig
    node_of = {i: joints[b] for b, i in where.items() if b < len(joints)}
    targets, mapped = joint_targets(bones, bone_names, frames, relabel, node_of, spec)
    curves = clip_curves(gltf, read_clips(gltf, buffers, path), targets, spec.control_rate_hz, root)
    warnings += motion_warnings(gltf, curves, targets, path, map_name if mapping is not None else None)
    ranges, proposed = joint_ranges(spec, mapped, curves, path, map_name, warnings)
    for m, _, bone in mapped:
        bone["joint"]["range_deg"] = list(ranges[m])

    rig_path = out_dir / f"{name}.yaml"
    mesh_path = out_dir / f"{name}.ply"
    weights_path = out_dir / f"{name}.weights.npz"
    bones = [_tidy_bone(b) for b in bones]
    data = {"name": name, "control_rate_hz": spec.control_rate_hz, "on_stop": spec.on_stop,
            "bus": spec.bus.model_dump(mode="json"), "bones": bones,
            "shell": {"mesh": mesh_path.name, "weights": "from-file"}}
    try:
        rig = rig_from_dict(data, rig_path)
    except ConfigError as exc:  # a joint's fields came from the mapping: say so in its words
        raise ConfigError(in_mapping_terms(exc.problems, bones, rig_path.name, map_name)) from None
    if len(frames) and np.max(np.abs(rig.rest() - frames)) > FK_TOLERANCE:
        raise ConfigError([f"{path.name}: internal: the imported rig's rest pose differs from the glTF joints by "
                           f"{np.max(np.abs(rig.rest() - frames)):.3g}; please report this model"])
    tracks_per_clip = [clip_tracks(cc, targets, mapped, ranges, tolerance_deg, spec, map_name, path, warnings)
                       for cc in curves]
    import yaml

    turn = ("turned from glTF's +Y up to +Z up, (x, y, z) -> (x, -z, y)" if up == "y"
            else "in the file's coordinates (--up z)")
    text = (f"# imported from {path.name} by `puppetrig import`, {turn}\n"
            + frames_comment(bones, bone_names, tangents, where, len(joints), spec, map_name)
            + "".join(f"# {j}: range_deg proposed from the clips' angles; narrow it to what the mechanism allows\n"
                      for j in proposed)
            + yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120))
    out_dir.mkdir(exist_ok=True)  # only now that nothing can fail before the files are written
    _write_ply(mesh_path, vertices, faces)
    save_weights(weights_path, idx, w, bone_names)
    write_atomic(rig_path, text)
    show_paths, reports = _write_shows(curves, tracks_per_clip, rig_path, out_dir, name, path,
                                       spec.control_rate_hz, tolerance_deg, warnings)
    joint_tangents = {n: t.label for i, (n, t) in enumerate(zip(bone_names, tangents))
                     if i in node_of}
    return ImportResult(rig_path, mesh_path, weights_path, bone_names, len(vertices), renorm, warnings,
                        show_paths, reports, proposed, up, joint_tangents)


#: Decimals of the rig file's bone geometry (metres, unit vectors) and rest angles (degrees): float
#: noise far below FK_TOLERANCE goes (a rest angle of -1e-15 deg is 0), the file's float32 data stays.
GEOMETRY_DECIMALS = 12
REST_DEG_DECIMALS = 12


def _tidy_bone(bone: dict) -> dict:
    """A bone's rig-file dict with its vectors and rest angles rounded (GEOMETRY_DECIMALS, REST_DEG_DECIMALS)."""
    out = dict(bone)
    for key in ("origin", "attach", "tangent", "normal"):
        if isinstance(out.get(key), list):
            out[key] = [round(float(x), GEOMETRY_DECIMALS) + 0.0 for x in out[key]]
    if isinstance(out.get("rest_deg"), dict):
        out["rest_deg"] = {a: round(float(d), REST_DEG_DECIMALS) + 0.0 for a, d in out["rest_deg"].items()}
    return out


# --------------------------------------------------------------------------- the shell

def _shell_arrays(gltf, buffers, skins: list[int], joints, world, where, bone_names, path: Path,
                  warnings: list[str]):
    """The skinned meshes of `skins` (one skeleton, :func:`the_skins`) placed at rest as one shell, and
    their weights over the bones: vertices, faces, idx, w, renormalized."""
    parts, first_ibm, bind_differs = [], None, False
    for s in skins:
        ibm, jidx, *mesh = _skin_mesh(gltf, buffers, s, joints, path)
        if first_ibm is None:
            first_ibm = ibm
        else:
            _check_same_bind(first_ibm, ibm, gltf, skins[0], s, path)
        rest, idx, w, renorm, differs = _placed(mesh[0], jidx, mesh[1], ibm, world[joints], where, len(joints))
        parts.append((rest, mesh[2], idx, w, renorm))
        bind_differs |= differs
    offsets = np.cumsum([0] + [len(p[0]) for p in parts])[:-1]
    rest = np.concatenate([p[0] for p in parts])
    faces = np.concatenate([p[1] + o for p, o in zip(parts, offsets)])
    kmax = max(p[2].shape[1] for p in parts)
    idx = np.concatenate([np.pad(p[2], ((0, 0), (0, kmax - p[2].shape[1]))) for p in parts])
    w = np.concatenate([np.pad(p[3], ((0, 0), (0, kmax - p[3].shape[1]))) for p in parts])
    renorm = sum(p[4] for p in parts)
    empty = int(np.count_nonzero(w.sum(axis=1) <= 0.0))
    if empty:
        idx[w.sum(axis=1) <= 0.0, 0], w[w.sum(axis=1) <= 0.0, 0] = 0, 1.0
        warnings.append(f"{path.name}: {empty} vertices have no skin weight; they follow bone {bone_names[0]!r}")
    if bind_differs:
        warnings.append(f"{path.name}: the skin's bind pose is not its rest pose; the shell is placed as "
                        "glTF draws it at rest, but posed previews will differ from glTF's skinning "
                        "(apply the pose as rest pose in Blender before exporting)")
    return (*_canonical(rest, faces, idx, w, warnings, path), renorm)


def _skin_mesh(gltf, buffers, s: int, joints, path: Path):
    """Skin `s`'s inverse bind matrices (J, 4, 4) and joint indices (V, K) in the rig's joint order
    (`joints`, the first skin's), positions (V, 3), weights (V, K) and faces (F, 3)."""
    skin = gltf.skins[s]
    order = np.array([joints.index(j) for j in skin.joints], dtype=np.int64)  # skin's k-th joint -> rig's
    if skin.inverseBindMatrices is not None:
        ibm = read_accessor(gltf, buffers, skin.inverseBindMatrices, path)
        if ibm.shape != (len(joints), 16):
            fail(path, f"skins[{s}].inverseBindMatrices", f"expected {len(joints)} MAT4, got {ibm.shape}")
        ibm = ibm.reshape(-1, 4, 4).transpose(0, 2, 1)
    else:
        ibm = np.broadcast_to(np.eye(4), (len(joints), 4, 4))
    pos, _normals, faces, jidx, w = read_mesh(gltf, buffers, s, path)
    if jidx.size and (jidx.min() < 0 or jidx.max() >= len(joints)):
        fail(path, "JOINTS_0", f"joint index out of range of the skin's {len(joints)} joints")
    rig_ibm = np.empty_like(ibm)
    rig_ibm[order] = ibm
    return rig_ibm, order[jidx], pos, w, faces


def _check_same_bind(ibm0: np.ndarray, ibm: np.ndarray, gltf, s0: int, s: int, path: Path) -> None:
    """Two skins over one skeleton must bind it in one pose: IBM_s,i = inv(B_i) · G_s for every joint i
    (B_i the joint's bind matrix, G_s the mesh's), so inv(IBM_0,i) · IBM_s,i = inv(G_0) · G_s is the
    same matrix for every joint. A joint where it is not was bound in another pose."""
    from controller.gltf.document import skin_label

    d = np.linalg.inv(ibm0) @ ibm  # (J, 4, 4)
    scale = max(1.0, float(np.max(np.abs(d))))
    off = np.max(np.abs(d - d[0]), axis=(1, 2))
    if off.max() > BIND_TOLERANCE * scale:
        raise ConfigError([f"{path.name}: skins[{s}].inverseBindMatrices: {skin_label(gltf, s)} binds the "
                           f"skeleton in another pose than {skin_label(gltf, s0)} (joint {int(off.argmax())} off "
                           f"by {off.max():.3g}); apply the armature's rest pose to every mesh in Blender "
                           "before exporting"])


def _placed(pos, jidx, w, ibm, joint_world, where, n_joints: int):
    """One skin's vertices at rest (V, 3), bone indices and weights (V, K) renormalized (all-zero rows
    left zero), the count renormalized, and whether its bind pose differs from the rest pose."""
    w = np.where(w > 0.0, w, 0.0)
    sums = w.sum(axis=1)
    renorm = int(np.count_nonzero(np.abs(sums - 1.0) > WEIGHT_SUM_TOLERANCE))
    empty = sums <= 0.0
    skin_mats = joint_world @ ibm  # (J, 4, 4): W_i · IBM_i
    bone_of_joint = np.array([where[b] for b in range(n_joints)], dtype=np.int64)
    w = np.where(empty[:, None], 0.0, w / np.where(empty, 1.0, sums)[:, None])
    blend = np.einsum("vk,vkij->vij", np.where(empty[:, None], np.eye(1, w.shape[1])[0], w),
                      skin_mats[np.where(empty[:, None], 0, jidx)])
    hom = np.concatenate([pos, np.ones((len(pos), 1))], axis=1)
    rest = np.einsum("vij,vj->vi", blend, hom)[:, :3]
    used = np.unique(jidx[w > 0])
    differs = bool(used.size and np.max(np.abs(skin_mats[used] - skin_mats[used[0]])) > 1e-6)
    return rest, bone_of_joint[jidx], w, renorm, differs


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


def _write_ply(path: Path, vertices: np.ndarray, faces: np.ndarray) -> None:
    """Binary little-endian PLY with float64 positions (trimesh's own export writes float32)."""
    header = (f"ply\nformat binary_little_endian 1.0\ncomment puppetrig import\nelement vertex {len(vertices)}\n"
              "property double x\nproperty double y\nproperty double z\n"
              f"element face {len(faces)}\nproperty list uchar int vertex_indices\nend_header\n").encode()
    fdata = np.zeros(len(faces), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    fdata["n"], fdata["v"] = 3, faces
    write_atomic(path, header + np.ascontiguousarray(vertices, dtype="<f8").tobytes() + fdata.tobytes())


# --------------------------------------------------------------------------- the shows

def _write_shows(curves, tracks_per_clip, rig_path: Path, out_dir: Path, name: str, path: Path,
                 rate_hz: float, tolerance_deg: float, warnings: list[str]):
    """Write one show per clip that moves a mapped joint, each measured against the clip at the control ticks."""
    show_paths, reports = [], []
    for cc, file, (tracks, target_curves, clip_reports) in zip(curves, show_file_names([c.clip for c in curves], name),
                                                               tracks_per_clip):
        if not tracks:
            warnings.append(f"{path.name}: clip {cc.clip.name!r} moves no mapped joint; no show written for it")
            reports += clip_reports
            continue
        by_joint = {t.joint: t for t in tracks}
        ticks = cc.grid[cc.ticks]
        measured = []
        for r, curve in zip(clip_reports, target_curves.T):
            track = by_joint.get(r.joint)
            show = track_degrees(track, ticks) if track is not None else np.zeros(len(ticks))
            error = float(np.max(np.abs(show - curve[cc.ticks]), initial=0.0))
            measured.append(dataclasses.replace(r, error_deg=error))
        show_path = out_dir / file
        write_atomic(show_path, show_text(cc.clip, path, rig_path.name, tracks, measured, rate_hz, tolerance_deg))
        show_paths.append(show_path)
        reports += measured
    return show_paths, reports
