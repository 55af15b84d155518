"""`puppetrig import`: glTF models built here with pygltflib -> rig, shell and weights.

glTF is +Y up, rigs are +Z up: the import turns the file's world by R_UP (written out here by hand),
so the rig's FK is compared with ``R_UP @`` the glTF hierarchy's world matrices, and ``--up z`` with
the hierarchy's own."""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pygltflib")
import pygltflib as g  # noqa: E402

from controller.gltf.importer import import_gltf  # noqa: E402
from kinematics import ConfigError, load_rig  # noqa: E402
from kinematics.rig import rotation_about  # noqa: E402
from skin_preview import skin  # noqa: E402
from skin_preview.shell import shell_for  # noqa: E402

#: glTF's world -> the rig's, by hand: x stays, glTF's y (up) is the rig's z, glTF's z (the front, toward
#: the viewer) is the rig's -y; a +90 deg turn about x.
R_UP = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 0.0, 1.0]])


def _turned(points):
    """Points (N, 3) in glTF's world -> the rig's: (x, y, z) -> (x, -z, y)."""
    points = np.asarray(points, dtype=float)
    return np.stack([points[:, 0], -points[:, 2], points[:, 1]], axis=1)


def _q(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    s = math.sin(angle / 2)
    return [float(axis[0] * s), float(axis[1] * s), float(axis[2] * s), math.cos(angle / 2)]


#: General rest rotations (the FK test), and ones whose matrices and inverse bind matrices float32
#: holds exactly (the skinning test: glTF stores inverse bind matrices as float32, so a general
#: rotation's bind pose is off its rest pose by ~1e-8 and no skinning can match glTF to 1e-9).
POSES = {
    "general": dict(root_t=[0.1, 0.2, 0.3], root_q=_q([1, 2, 0.5], 0.4),
                    child_t=[1.0, 0.05, -0.02], child_q=_q([0, 0.3, 1], 0.5)),
    "exact": dict(root_t=[0.125, 0.25, 0.375], root_q=[0.5, 0.5, 0.5, 0.5],
                  child_t=[1.0, 0.0625, -0.03125], child_q=[0.5, -0.5, 0.5, 0.5]),
    # standing up in glTF: the root's local x (the chain, and the tube along it) turned onto glTF's +Y
    "upright": dict(root_t=[0.25, 0.5, 0.125], root_q=_q([0, 0, 1], math.pi / 2),
                    child_t=[1.0, 0.0, 0.0], child_q=[0.0, 0.0, 0.0, 1.0]),
}
#: a rigid transform the mesh is authored in (its inverse sits in the inverse bind matrices)
G = np.array([[0.0, -1.0, 0.0, 0.03125], [1.0, 0.0, 0.0, -0.0625], [0.0, 0.0, 1.0, 0.125], [0, 0, 0, 1.0]])

#: the elbow turns about the arm joint's glTF local z. The arm points along its local x (its parent's
#: choice: it is a leaf and the root's child lies on the root's x), so z is the bone frame's binormal
#: (before the import relabelled bone frames, this mapping said `axis: binormal` for the same axis).
MAPPING = """\
joints:
  arm:
    name: elbow
    axis: z
    range_deg: [-90, 90]
    max_speed_dps: 180
    max_accel_dps2: 900
    servo: {id: 1, model: XM430-W350}
"""


def _trs(t, q, extra=np.eye(3)):
    x, y, z, w = q
    m = np.eye(4)
    m[:3, :3] = np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                          [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                          [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]]) @ extra
    m[:3, 3] = t
    return m


def _world(theta=0.0, pose="exact"):
    """The two joints' world matrices, the child turned by theta about its local z."""
    p = POSES[pose]
    root = _trs(p["root_t"], p["root_q"])
    child = root @ _trs(p["child_t"], p["child_q"], rotation_about(np.array([0.0, 0.0, 1.0]), theta))
    return np.stack([root, child])


def _cylinder(pose):
    """A tube along the chain in world coordinates (rest), its mesh-space vertices, faces and weights."""
    rings, around, r = 7, 10, 0.15
    xs = np.linspace(0.0, 2.0, rings)
    a = np.linspace(0, 2 * np.pi, around, endpoint=False)
    local = np.array([[x, r * math.cos(t), r * math.sin(t)] for x in xs for t in a])
    # the tube follows the root's frame: place it there in world space, then into mesh space (G^-1)
    world = (_world(0.0, pose)[0] @ np.c_[local, np.ones(len(local))].T).T
    mesh = (np.linalg.inv(G) @ world.T).T[:, :3]
    faces = []
    for i in range(rings - 1):
        for j in range(around):
            p, q = i * around + j, i * around + (j + 1) % around
            faces += [[p, q, q + around], [p, q + around, p + around]]
    w1 = np.clip((local[:, 0] - 0.6) / 0.8, 0.0, 1.0)
    weights = np.c_[1.0 - w1, w1, np.zeros((len(local), 2))]
    joints = np.tile([0, 1, 0, 0], (len(local), 1))
    return mesh, np.array(faces), joints, weights


def _model(tmp_path, fmt="glb", skins=1, ushort=False, stride=False, name="puppet", pose="exact", animations=()):
    """The two-bone cylinder: nodes 0 root and 1 arm (the skin's joints), 2 body (the mesh), 3 armature.

    animations: clips ``{"name": str, "channels": [(node, path, interpolation, times (K,), values)]}``,
    values (K, W), or (3K, W) [in-tangent, value, out-tangent] per key for CUBICSPLINE; stored as float32.
    """
    mesh, faces, joints, weights = _cylinder(pose)
    if ushort:
        q = np.round(weights * 65535).astype(np.uint16)
        q[:, 0] = 65535 - q[:, 1]
        weights_bytes, wtype = q.tobytes(), g.UNSIGNED_SHORT
        weights = q / 65535.0
    else:
        weights_bytes, wtype = weights.astype(np.float32).tobytes(), g.FLOAT
    normals = np.zeros_like(mesh, dtype=np.float32)
    normals[:, 0] = 1.0
    ibm = np.stack([np.linalg.inv(w) @ G for w in _world(0.0, pose)])
    pos32 = mesh.astype(np.float32)
    blobs, views = [], []

    def view(data, stride_=None, target=None):
        off = sum(len(b) for b in blobs)
        blobs.append(data + b"\0" * (-len(data) % 4))
        views.append(g.BufferView(buffer=0, byteOffset=off, byteLength=len(data), byteStride=stride_, target=target))
        return len(views) - 1

    accessors = []

    def acc(v, ctype, type_, count, offset=0, normalized=False, **kw):
        accessors.append(g.Accessor(bufferView=v, byteOffset=offset, componentType=ctype, count=count,
                                    type=type_, normalized=normalized, **kw))
        return len(accessors) - 1

    if stride:  # POSITION and NORMAL interleaved, 24-byte stride
        inter = np.concatenate([pos32, normals], axis=1).tobytes()
        v = view(inter, 24, g.ARRAY_BUFFER)
        a_pos = acc(v, g.FLOAT, g.VEC3, len(mesh), 0, max=pos32.max(0).tolist(), min=pos32.min(0).tolist())
        a_nrm = acc(v, g.FLOAT, g.VEC3, len(mesh), 12)
    else:
        a_pos = acc(view(pos32.tobytes()), g.FLOAT, g.VEC3, len(mesh),
                    max=pos32.max(0).tolist(), min=pos32.min(0).tolist())
        a_nrm = acc(view(normals.tobytes()), g.FLOAT, g.VEC3, len(mesh))
    a_idx = acc(view(faces.astype(np.uint16).tobytes()), g.UNSIGNED_SHORT, g.SCALAR, faces.size)
    a_j = acc(view(joints.astype(np.uint8).tobytes()), g.UNSIGNED_BYTE, g.VEC4, len(mesh))
    a_w = acc(view(weights_bytes), wtype, g.VEC4, len(mesh), normalized=ushort)
    ibm_f = ibm.transpose(0, 2, 1).astype(np.float32)  # column-major
    a_ibm = acc(view(ibm_f.tobytes()), g.FLOAT, g.MAT4, 2)
    anims = []
    for clip in animations:
        samplers, channels = [], []
        for node, path_, interp, times, values in clip["channels"]:
            t32, v32 = np.asarray(times, np.float32), np.asarray(values, np.float32)
            a_in = acc(view(t32.tobytes()), g.FLOAT, g.SCALAR, len(t32), min=[float(t32.min())], max=[float(t32.max())])
            a_out = acc(view(v32.tobytes()), g.FLOAT, {3: g.VEC3, 4: g.VEC4}[v32.shape[1]], len(v32))
            samplers.append(g.AnimationSampler(input=a_in, output=a_out, interpolation=interp))
            channels.append(g.AnimationChannel(sampler=len(samplers) - 1,
                                               target=g.AnimationChannelTarget(node=node, path=path_)))
        anims.append(g.Animation(name=clip["name"], samplers=samplers, channels=channels))
    blob = b"".join(blobs)
    prim = g.Primitive(attributes=g.Attributes(POSITION=a_pos, NORMAL=a_nrm, JOINTS_0=a_j, WEIGHTS_0=a_w),
                       indices=a_idx, mode=4)
    nodes = [
        g.Node(name="root", translation=POSES[pose]["root_t"], rotation=POSES[pose]["root_q"], children=[1]),
        g.Node(name="arm", translation=POSES[pose]["child_t"], rotation=POSES[pose]["child_q"]),
        g.Node(name="body", mesh=0, skin=0 if skins else None, translation=[5.0, 5.0, 5.0]),  # ignored
        g.Node(name=name, children=[0, 2]),  # the armature: it names the rig
    ]
    skin_list = [g.Skin(joints=[0, 1], inverseBindMatrices=a_ibm) for _ in range(skins)]
    model = g.GLTF2(asset=g.Asset(version="2.0"), scene=0, scenes=[g.Scene(nodes=[3])], nodes=nodes,
                    meshes=[g.Mesh(primitives=[prim])], skins=skin_list, accessors=accessors, animations=anims,
                    bufferViews=views, buffers=[g.Buffer(byteLength=len(blob))])
    path = tmp_path / f"{name}.{fmt}"
    if fmt == "glb":
        model.set_binary_blob(blob)
        model.save_binary(str(path))
    else:
        model.buffers[0].uri = f"{name}.bin"
        (tmp_path / f"{name}.bin").write_bytes(blob)
        model.save_json(str(path))
    # exact model values, as the float32 file holds them
    return path, pos32.astype(np.float64), joints, weights, ibm_f.transpose(0, 2, 1).astype(np.float64)


def _import(tmp_path, mapping=MAPPING, up="y", out="out", **kw):
    path, *rest = _model(tmp_path, **kw)
    (tmp_path / "servos.yaml").write_text(mapping)
    out = tmp_path / out
    out.mkdir(exist_ok=True)
    result = import_gltf(path, tmp_path / "servos.yaml", out, up=up)
    return result, rest


def _gltf_skin(pos, joints, weights, ibm, world):
    """The glTF spec's skinning: sum_i w_i · jointWorld_i · inverseBind_i · v."""
    mats = world[joints] @ ibm[joints]  # (V, K, 4, 4)
    blend = np.einsum("vk,vkij->vij", weights, mats)
    return np.einsum("vij,vj->vi", blend, np.c_[pos, np.ones(len(pos))])[:, :3]


@pytest.mark.parametrize("variant", [dict(fmt="glb"), dict(fmt="gltf"), dict(fmt="glb", ushort=True, stride=True)])
def test_import_matches_gltf_fk_and_skinning(tmp_path, variant):
    result, (pos, joints, weights, ibm) = _import(tmp_path, **variant)
    rig = load_rig(result.rig_path)
    assert rig.bone_names == ("root", "arm") and rig.joint_names == ("elbow",)
    np.testing.assert_allclose(rig.rest(), R_UP @ _world(), rtol=0, atol=1e-9)
    shell = shell_for(rig)  # weights: from-file
    theta = 0.7
    posed = skin(shell.vertices, shell.bone_indices, shell.bone_weights, rig.rest(), rig.forward([theta]), "lbs")
    rest_expected = _turned(_gltf_skin(pos, joints, weights, ibm, _world()))
    # match the shell's vertices (trimesh may reorder) to the model's by their rest position
    d = np.linalg.norm(shell.vertices[:, None] - rest_expected[None], axis=2)
    order = d.argmin(axis=1)
    assert d.min(axis=1).max() < 1e-9 and len(set(order)) == len(pos)
    expected = _turned(_gltf_skin(pos, joints, weights, ibm, _world(theta)))[order]
    np.testing.assert_allclose(posed, expected, rtol=0, atol=1e-9)
    assert result.renormalized == 0


def test_general_rotations_fk(tmp_path):
    result, _ = _import(tmp_path, pose="general")
    rig = load_rig(result.rig_path)
    np.testing.assert_allclose(rig.rest(), R_UP @ _world(0.0, "general"), rtol=0, atol=1e-9)
    for theta in (-0.9, 0.3):
        np.testing.assert_allclose(rig.forward([theta]), R_UP @ _world(theta, "general"), rtol=0, atol=1e-9)


# --------------------------------------------------------------------------- glTF +Y up -> the rig's +Z up


def test_the_turn_is_plus_90_deg_about_x():
    from scipy.spatial.transform import Rotation

    from controller.gltf.frames import Y_UP_TO_Z_UP

    np.testing.assert_array_equal(Y_UP_TO_Z_UP, R_UP)
    np.testing.assert_allclose(R_UP[:3, :3], Rotation.from_rotvec([math.pi / 2, 0, 0]).as_matrix(), atol=1e-15)
    np.testing.assert_array_equal(R_UP[:3, :3] @ [0, 1, 0], [0, 0, 1])  # glTF up is our up
    np.testing.assert_array_equal(R_UP[:3, :3] @ [0, 0, 1], [0, -1, 0])  # glTF's front (toward the viewer) is -y


def test_a_chain_up_in_gltf_stands_up_in_the_rig(tmp_path):
    """The upright model: root at glTF (0.25, 0.5, 0.125), its x (the chain) along glTF +Y, the arm 1 m
    along it. Worked by hand: glTF (x, y, z) is the rig's (x, -z, y), so the root is at (0.25, -0.125, 0.5)
    and the arm 1 m above it. The root's frame in glTF, Rot(z, 90 deg), has the columns x = (0, 1, 0),
    y = (-1, 0, 0), z = (0, 0, 1); turned: tangent (0, 0, 1), normal (-1, 0, 0), binormal (0, -1, 0).
    The elbow (axis z, the arm's binormal: the arm, a leaf, points along its local x as the root does)
    then swings the arm in the rig's x-z plane, its tangent cos θ·up + sin θ·normal."""
    result, _ = _import(tmp_path, pose="upright")
    rig = load_rig(result.rig_path)
    rest = rig.rest()
    np.testing.assert_allclose(rest[:, :3, 3], [[0.25, -0.125, 0.5], [0.25, -0.125, 1.5]], atol=1e-12)
    np.testing.assert_allclose(rest[0, :3, :3], [[0, -1, 0], [0, 0, -1], [1, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(rest[1, :3, :3], rest[0, :3, :3], atol=1e-12)
    assert rig.bones[0].length == pytest.approx(1.0)
    np.testing.assert_allclose(rig.joints[0].axis, [0, 0, 1])  # z mapped: the bone frame's binormal
    assert result.tangents == {"root": "+x", "arm": "+x"}
    for theta, tangent in ((math.pi / 2, [-1, 0, 0]), (-math.pi / 2, [1, 0, 0]), (math.pi / 6, [-0.5, 0, 0.75 ** 0.5])):
        np.testing.assert_allclose(rig.forward([theta])[1, :3, 0], tangent, atol=1e-12)
    text = result.rig_path.read_text()
    assert "turned from glTF's +Y up to +Z up" in text.splitlines()[0]

    # the shell turns with the bones. Tube vertex (x, r cos a, r sin a) in the root's frame, r = 0.15:
    # x = 0, a = 0: root + Rot(z, 90)(0, 0.15, 0) = glTF (0.1, 0.5, 0.125) = rig (0.1, -0.125, 0.5);
    # x = 2, a = 180: root + Rot(z, 90)(2, -0.15, 0) = glTF (0.4, 2.5, 0.125) = rig (0.4, -0.125, 2.5).
    vertices = shell_for(rig).vertices
    for by_hand in ([0.1, -0.125, 0.5], [0.4, -0.125, 2.5]):
        assert np.linalg.norm(vertices - by_hand, axis=1).min() < 1e-6  # float32 positions in the file
    assert vertices[:, 2].min() == pytest.approx(0.5, abs=1e-6) and vertices[:, 2].max() == pytest.approx(2.5, abs=1e-6)


def test_gravity_acts_along_an_upright_chain(tmp_path):
    """In the MuJoCo model the root bone's capsule stands up and its tip (the arm) is 1 m above its
    origin: gravity pulls along the bone, not across it as when the Y-up file was read unturned."""
    mujoco = pytest.importorskip("mujoco")
    from sim.model import build_model

    for up, out, tip in (("y", "y", [0.0, 0.0, 1.0]), ("z", "z", [0.0, 1.0, 0.0])):
        result, _ = _import(tmp_path, pose="upright", up=up, out=out)
        model = build_model(load_rig(result.rig_path))
        data = mujoco.MjData(model)
        mujoco.mj_forward(model, data)
        root, arm = (mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, n) for n in ("root", "arm"))
        np.testing.assert_allclose(data.xpos[arm] - data.xpos[root], tip, atol=1e-9)
        tangent = data.xmat[root].reshape(3, 3)[:, 0]
        gravity = model.opt.gravity / np.linalg.norm(model.opt.gravity)
        assert float(tangent @ gravity) == pytest.approx(-1.0 if up == "y" else 0.0, abs=1e-9)


def test_up_z_keeps_the_coordinates(tmp_path):
    result, (pos, joints, weights, ibm) = _import(tmp_path, pose="general", up="z")
    assert result.up == "z"
    rig = load_rig(result.rig_path)
    np.testing.assert_allclose(rig.rest(), _world(0.0, "general"), rtol=0, atol=1e-9)
    np.testing.assert_allclose(rig.forward([0.4]), _world(0.4, "general"), rtol=0, atol=1e-9)
    rest_expected = _gltf_skin(pos, joints, weights, ibm, _world(0.0, "general"))
    d = np.linalg.norm(shell_for(rig).vertices[:, None] - rest_expected[None], axis=2)
    assert d.min(axis=1).max() < 1e-6
    assert "--up z" in result.rig_path.read_text().splitlines()[0]


def test_up_must_be_y_or_z(tmp_path):
    path, *_ = _model(tmp_path)
    _one_line_error(lambda: import_gltf(path, None, tmp_path, up="x"), "--up", "'x'")


def test_check_accepts_the_imported_rig(tmp_path, capsys):
    from controller.cli import main

    result, _ = _import(tmp_path)
    assert main(["check", str(result.rig_path)]) == 0


def _one_line_error(fn, *needles):
    with pytest.raises(ConfigError) as info:
        fn()
    assert len(info.value.problems) == 1 and "\n" not in str(info.value)
    for n in needles:
        assert n in str(info.value)


def test_no_skin_is_an_error(tmp_path):
    path, *_ = _model(tmp_path, skins=0)
    out = tmp_path / "out"
    out.mkdir()
    _one_line_error(lambda: import_gltf(path, None, out), "puppet.glb", "no skin")


def test_a_skin_no_mesh_uses_is_ignored(tmp_path):
    """Several meshes on one armature are test_gltf_blender's; a second skin bound to nothing changes nothing."""
    path, *_ = _model(tmp_path, skins=2)
    out = tmp_path / "out"
    out.mkdir()
    assert import_gltf(path, None, out).n_vertices == 70


def test_out_folder_is_made_only_for_a_good_import(tmp_path):
    path, *_ = _model(tmp_path)
    (tmp_path / "servos.yaml").write_text(MAPPING)
    import_gltf(path, tmp_path / "servos.yaml", tmp_path / "new")
    assert (tmp_path / "new" / "puppet.yaml").exists()
    (tmp_path / "bad.yaml").write_text(MAPPING.replace("  arm:", "  ar:"))
    _one_line_error(lambda: import_gltf(path, tmp_path / "bad.yaml", tmp_path / "never"), "joints.ar")
    assert not (tmp_path / "never").exists()  # nothing half-made
    (tmp_path / "afile").write_text("")
    _one_line_error(lambda: import_gltf(path, None, tmp_path / "afile"), "--out", "is a file")
    _one_line_error(lambda: import_gltf(path, None, tmp_path / "no" / "such"), "--out", "does not exist")


def test_missing_buffer(tmp_path):
    path, *_ = _model(tmp_path, fmt="gltf")
    (tmp_path / "puppet.bin").unlink()
    _one_line_error(lambda: import_gltf(path, None, tmp_path), "puppet.gltf", "buffers[0].uri", "puppet.bin")


def test_mapping_naming_an_absent_joint(tmp_path):
    path, *_ = _model(tmp_path)
    (tmp_path / "servos.yaml").write_text(MAPPING.replace("  arm:", "  ar:"))
    _one_line_error(lambda: import_gltf(path, tmp_path / "servos.yaml", tmp_path),
                    "servos.yaml", "joints.ar", "did you mean 'arm'")


def test_cli_import(tmp_path, capsys):
    import argparse

    from controller.cli.import_gltf import add_import_parser

    path, *_ = _model(tmp_path)
    (tmp_path / "servos.yaml").write_text(MAPPING)
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    add_import_parser(sub)
    args = parser.parse_args(["import", str(path), "--map", str(tmp_path / "servos.yaml"), "--out", str(tmp_path)])
    assert args.func(args) == 0
    assert (tmp_path / "puppet.yaml").is_file() and (tmp_path / "puppet.weights.npz").is_file()
    out = capsys.readouterr().out
    assert "wrote" in out
    assert "import: coordinates: glTF +Y up turned to the rig's +Z up, +90 deg about x: (x, y, z) -> (x, -z, y)" in out
    assert ("import: bone frames: tangent along each bone, the glTF joint's local +x for 2 bones "
            "(per bone in puppet.yaml's header)") in out
    args = parser.parse_args(["import", str(path), "--out", str(tmp_path), "--up", "z"])
    assert args.func(args) == 0
    assert "import: coordinates: the file taken as +Z up (--up z): coordinates unchanged" in capsys.readouterr().out
    assert "--up {y,z}" in sub.choices["import"].format_help()
    with pytest.raises(SystemExit):
        parser.parse_args(["import", str(path), "--out", str(tmp_path), "--up", "x"])


@pytest.mark.parametrize("edit, needles", [
    (("axis: z", "axis: sideways"), ("servos.yaml: joints.arm.axis", "'sideways' is not an axis",
                                     "x, y, z, -x, -y, -z: the glTF joint's local axes", "tangent, normal, binormal")),
    (("axis: z", "axis: Z"), ("servos.yaml: joints.arm.axis", "'Z' is not an axis", "did you mean 'z'?")),
    (("axis: z", "axis: [0, 0, 0]"), ("servos.yaml: joints.arm.axis", "zero vector")),
    (("model: XM430-W350", "model: XM430"), ("servos.yaml: joints.arm.servo.model", "unknown servo model")),
    (("range_deg: [-90, 90]", "range_deg: [90, -90]"), ("servos.yaml: joints.arm.range_deg", "min 90")),
])
def test_bad_joint_fields_are_named_in_the_mapping(tmp_path, edit, needles):
    """The rig check's lines about a mapped joint name the mapping's field, where the puppeteer wrote it (#8)."""
    path, *_ = _model(tmp_path)
    (tmp_path / "servos.yaml").write_text(MAPPING.replace(*edit))
    _one_line_error(lambda: import_gltf(path, tmp_path / "servos.yaml", tmp_path), *needles)


# --------------------------------------------------------------------------- bone frames along the bones


#: A Blender-like armature, as Blender's exporter writes one: each bone's glTF local frame is its Blender
#: bone frame, +y along the bone, so a connected child sits at (0, length, 0). arm_L and tail are not
#: connected (their heads are off their parents' axes); the tail runs along its local -z, as another
#: tool might write it. (name, parent joint or -1, translation, rotation (x, y, z, w)); skin joints in
#: this order. The armature node above the hips is turned and moved, as an object in Blender may be.
CHAIN = (
    ("hips", -1, (0.0, 0.9, 0.05), _q([1, 0, 0], 0.1)),
    ("spine", 0, (0.0, 0.3, 0.0), _q([1, 0, 0], -0.2)),
    ("neck", 1, (0.0, 0.25, 0.0), _q([0, 0, 1], 0.3)),
    ("head", 2, (0.0, 0.125, 0.0), _q([1, 0, 0], 0.35)),
    ("arm_L", 1, (0.125, 0.22, 0.01), _q([0, 0, 1], -1.4)),
    ("forearm_L", 4, (0.0, 0.28, 0.0), _q([1, 0, 0], 0.5)),
    ("hand_L", 5, (0.0, 0.25, 0.0), _q([0, 1, 0], 0.2)),
    ("tail", 0, (0.0, -0.05, -0.1), (0.0, 0.0, 0.0, 1.0)),
    ("tail_tip", 7, (0.0, 0.0, -0.3), _q([1, 0, 0], 0.25)),
)
CHAIN_NAMES = tuple(c[0] for c in CHAIN)
ARMATURE = ((0.5, 0.0, -0.25), _q([0, 1, 0], 0.5))
#: the child each bone's tangent points at (its tip), by hand: the on-axis child where there are two
CHAIN_TIPS = {"hips": "spine", "spine": "neck", "neck": "head", "arm_L": "forearm_L", "forearm_L": "hand_L",
              "tail": "tail_tip"}
#: the bone frame (tangent, normal, binormal columns) in the glTF joint's local frame, by hand:
#: tangent +y: normal +z, binormal +x; tangent -z: normal +x (next after z), binormal -z × x = -y
ALONG_Y = np.array([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
ALONG_MINUS_Z = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, -1.0], [-1.0, 0.0, 0.0]])
CHAIN_AXES = {n: ALONG_MINUS_Z if n.startswith("tail") else ALONG_Y for n in CHAIN_NAMES}

#: the mapping, in glTF-local words where a Blender user knows them: (joint, axis as written, the same
#: axis as a vector in the glTF joint's local frame, the rig's axis it becomes, by hand)
CHAIN_JOINTS = (
    ("hips", "turn", "tangent", (0, 1, 0), "tangent"),  # a twist: about the bone, the joint's +y
    ("spine", "waist", "x", (1, 0, 0), "binormal"),
    ("neck", "nod", "[0, 0, -1]", (0, 0, -1), [0.0, -1.0, 0.0]),  # -z = -normal
    ("forearm_L", "elbow", "z", (0, 0, 1), "normal"),
    ("tail", "wag", "-y", (0, -1, 0), "binormal"),  # the tail's binormal is -y
)
CHAIN_MAPPING = "joints:\n" + "".join(
    f"  {j}: {{name: {n}, axis: {a}, range_deg: [-90, 90], max_speed_dps: 180, max_accel_dps2: 900, "
    f"servo: {{id: {i + 1}, model: XM430-W350}}}}\n" for i, (j, n, a, _, _) in enumerate(CHAIN_JOINTS))


def _chain_world(turns=None):
    """World matrices (J, 4, 4) of CHAIN's joints in the rig's world (R_UP @ glTF's), walked here down
    the hierarchy; ``turns[name] = (axis (3,) in the joint's local frame, angle)`` follows a joint's
    own rotation."""
    turns = turns or {}
    armature = R_UP @ _trs(*ARMATURE)
    out = []
    for name, parent, t, q in CHAIN:
        axis, angle = turns.get(name, ((0.0, 0.0, 1.0), 0.0))
        local = _trs(t, q, rotation_about(np.array(axis, float) / np.linalg.norm(axis), angle))
        out.append((armature if parent < 0 else out[parent]) @ local)
    return np.array(out)


def _chain_model(tmp_path, animations=(), name="blender"):
    """CHAIN as a .glb: nodes 0..8 the joints, 9 the armature, 10 the mesh (a small tetrahedron at each
    joint, weighted to it alone). animations: as for `_model`, node = the joint's index in CHAIN."""
    world = np.linalg.inv(R_UP) @ _chain_world()  # glTF's own world
    tet = 0.02 * np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0], [-0.6, -0.6, -0.6]])
    pos = (world[:, None, :3, 3] + tet[None]).reshape(-1, 3).astype(np.float32)
    faces = (np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]])[None] + 4 * np.arange(len(CHAIN))[:, None, None])
    joints = np.zeros((len(pos), 4), np.uint8)
    joints[:, 0] = np.repeat(np.arange(len(CHAIN)), 4)
    weights = np.zeros((len(pos), 4), np.float32)
    weights[:, 0] = 1.0
    ibm = np.linalg.inv(world).transpose(0, 2, 1).astype(np.float32)
    blobs, views, accessors = [], [], []

    def acc(array, ctype, type_, count, **kw):
        data = np.ascontiguousarray(array).tobytes()
        views.append(g.BufferView(buffer=0, byteOffset=sum(len(b) for b in blobs), byteLength=len(data)))
        blobs.append(data + b"\0" * (-len(data) % 4))
        accessors.append(g.Accessor(bufferView=len(views) - 1, componentType=ctype, count=count, type=type_, **kw))
        return len(accessors) - 1

    prim = g.Primitive(attributes=g.Attributes(
        POSITION=acc(pos, g.FLOAT, g.VEC3, len(pos), max=pos.max(0).tolist(), min=pos.min(0).tolist()),
        JOINTS_0=acc(joints, g.UNSIGNED_BYTE, g.VEC4, len(pos)), WEIGHTS_0=acc(weights, g.FLOAT, g.VEC4, len(pos))),
        indices=acc(faces.astype(np.uint16), g.UNSIGNED_SHORT, g.SCALAR, faces.size), mode=4)
    anims = []
    for clip in animations:
        samplers, channels = [], []
        for node, path_, interp, times, values in clip["channels"]:
            t32, v32 = np.asarray(times, np.float32), np.asarray(values, np.float32)
            a_in = acc(t32, g.FLOAT, g.SCALAR, len(t32), min=[float(t32.min())], max=[float(t32.max())])
            samplers.append(g.AnimationSampler(input=a_in, output=acc(v32, g.FLOAT, g.VEC4, len(v32)),
                                               interpolation=interp))
            channels.append(g.AnimationChannel(sampler=len(samplers) - 1,
                                               target=g.AnimationChannelTarget(node=node, path=path_)))
        anims.append(g.Animation(name=clip["name"], samplers=samplers, channels=channels))
    nodes = [g.Node(name=n, translation=list(t), rotation=list(q),
                    children=[c for c, (_, p, _, _) in enumerate(CHAIN) if p == i] or None)
             for i, (n, _, t, q) in enumerate(CHAIN)]
    nodes += [g.Node(name="Armature", translation=list(ARMATURE[0]), rotation=list(ARMATURE[1]), children=[0, 10]),
              g.Node(name="Body", mesh=0, skin=0)]
    skin = g.Skin(joints=list(range(len(CHAIN))), inverseBindMatrices=acc(ibm, g.FLOAT, g.MAT4, len(CHAIN)))
    blob = b"".join(blobs)
    model = g.GLTF2(asset=g.Asset(version="2.0"), scene=0, scenes=[g.Scene(nodes=[9])], nodes=nodes,
                    meshes=[g.Mesh(primitives=[prim])], accessors=accessors, animations=anims, bufferViews=views,
                    skins=[skin], buffers=[g.Buffer(byteLength=len(blob))])
    model.set_binary_blob(blob)
    path = tmp_path / f"{name}.glb"
    model.save_binary(str(path))
    return path


def _chain_import(tmp_path, animations=(), mapping=CHAIN_MAPPING, out="out"):
    path = _chain_model(tmp_path, animations)
    (tmp_path / "servos.yaml").write_text(mapping)
    (tmp_path / out).mkdir(exist_ok=True)
    return import_gltf(path, tmp_path / "servos.yaml", tmp_path / out)


def test_tangent_axes_are_right_handed_relabellings():
    from controller.gltf.frames import tangent_axes

    for axis in range(3):
        for sign in (1.0, -1.0):
            a = tangent_axes(axis, sign)
            np.testing.assert_array_equal(a[:, 0], sign * np.eye(3)[axis])  # the tangent
            np.testing.assert_array_equal(a[:, 1], np.eye(3)[(axis + 1) % 3])  # the next axis, cyclic
            np.testing.assert_array_equal(np.cross(a[:, 0], a[:, 1]), a[:, 2])
            np.testing.assert_array_equal(a.T @ a, np.eye(3))
            assert np.linalg.det(a) == pytest.approx(1.0)
    np.testing.assert_array_equal(tangent_axes(1, 1.0), ALONG_Y)
    np.testing.assert_array_equal(tangent_axes(2, -1.0), ALONG_MINUS_Z)


def test_choose_tangents_rules():
    """One bone with children placed in its own (identity) frame: a child on an axis decides; none on an
    axis: their mean direction; directions that cancel: the first child's; a leaf: its parent's axis."""
    from controller.gltf.frames import choose_tangents

    def frames(*points):
        out = np.tile(np.eye(4), (len(points) + 1, 1, 1))
        out[1:, :3, 3] = np.reshape(points, (-1, 3))
        return out

    def choose(*points):
        f = frames(*points)
        parents = [-1] + [0] * len(points)
        return choose_tangents(f, parents, list(range(len(f))), ["b"] + [f"c{i}" for i in range(len(points))])

    on_axis = choose([0.0, 0.0, -0.2], [0.3, 0.3, 0.05], [-0.3, 0.25, 0.05])  # two children up, off-axis
    assert (on_axis[0].label, on_axis[0].tip, on_axis[0].off_deg) == ("-z", 1, 0.0)
    assert on_axis[0].why == "toward c0; 1 of its 3 children on a local axis"
    assert on_axis[1].label == "-z" and on_axis[1].why == "a leaf: as its parent b" and on_axis[1].tip is None
    mean = choose([0.1, 0.5, 0.3], [-0.1, 0.5, 0.3])  # neither on an axis; the mean (0, 0.5, 0.3) is +y
    assert (mean[0].label, mean[0].tip) == ("+y", 1)  # equal scores: the first child
    assert mean[0].off_deg == pytest.approx(math.degrees(math.acos(0.5 / math.sqrt(0.35))))
    cancel = choose([0.3, 0.1, 0.0], [-0.3, -0.1, 0.0])
    assert (cancel[0].label, cancel[0].tip) == ("+x", 1)
    alone = choose_tangents(frames(), [-1], [0], ["b"])[0]
    assert (alone.label, alone.tip, alone.why) == ("+x", None, "nothing to point at: the joint's own x")
    at_origin = choose([0.0, 0.0, 0.0])  # a zero-length bone (two hinges at one point): nothing to point at
    assert at_origin[0].label == "+x" and at_origin[0].tip is None


def test_blender_bones_point_along_their_child(tmp_path):
    """The Blender-like armature: every bone's frame is its joint's frame relabelled, tangent along the
    joint's local +y (the tail's: -z); origins and tips (Rig.tips, origin + tangent · length) land on
    the joints' and their children's world positions, computed here from the node hierarchy; leaves
    have length 0. Mapped axes name the same physical axis as the mapping did in glTF local words."""
    result = _chain_import(tmp_path)
    assert not result.warnings, result.warnings
    rig = load_rig(result.rig_path)
    assert rig.bone_names == CHAIN_NAMES
    assert result.tangents == {n: "-z" if n.startswith("tail") else "+y" for n in CHAIN_NAMES}
    world, rest = _chain_world(), rig.rest()
    index = {n: i for i, n in enumerate(CHAIN_NAMES)}
    for b, name in enumerate(CHAIN_NAMES):
        np.testing.assert_allclose(rest[b, :3, 3], world[b, :3, 3], rtol=0, atol=1e-12)
        np.testing.assert_allclose(rest[b, :3, :3], world[b, :3, :3] @ CHAIN_AXES[name], rtol=0, atol=1e-12)
        tip = rig.tips(rest)[b]
        if name in CHAIN_TIPS:
            np.testing.assert_allclose(tip, world[index[CHAIN_TIPS[name]], :3, 3], rtol=0, atol=1e-12)
        else:
            assert rig.bones[b].length == 0.0
    assert [b.length for b in rig.bones[:4]] == pytest.approx([0.3, 0.25, 0.125, 0.0], abs=1e-12)
    for (gname, jname, _, local_axis, rig_axis), joint in zip(CHAIN_JOINTS, rig.joints, strict=True):
        b = index[gname]
        assert joint.name == jname and joint.bone == b
        expected = np.array(rig_axis if isinstance(rig_axis, list) else
                            {"tangent": [1, 0, 0], "normal": [0, 1, 0], "binormal": [0, 0, 1]}[rig_axis], float)
        np.testing.assert_array_equal(joint.axis, expected)  # exact: a relabelling
        np.testing.assert_allclose(rest[b, :3, :3] @ joint.axis, world[b, :3, :3] @ local_axis, atol=1e-12)

    text = result.rig_path.read_text()
    assert ("#   hips: tangent +y, normal +z, binormal +x (toward spine; 1 of its 2 children on a local axis)"
            in text)
    assert "#   tail: tangent -z, normal +x, binormal -y (toward tail_tip)" in text
    assert "#   hand_L: tangent +y, normal +z, binormal +x (a leaf: as its parent forearm_L)" in text
    assert "# waist: axis x of servos.yaml (in spine's glTF frame) is the bone frame's binormal" in text
    assert "# nod: axis [0, 0, -1] of servos.yaml (in neck's glTF frame) is the bone frame's [0.0, -1.0, 0.0]" in text
    assert "# turn: axis" not in text  # tangent, normal, binormal: the bone frame's own words


def test_blender_capsules_run_from_joint_to_child(tmp_path):
    """MuJoCo's capsule of each bone runs from the bone's joint to its child joint, at rest and posed:
    its ends geom_xpos ± half-length along the geom's z (geom_xmat) after mj_forward, against the glTF
    hierarchy walked here with the mapped joints turned about their mapped (glTF-local) axes."""
    mujoco = pytest.importorskip("mujoco")
    from sim.model import build_model

    rig = load_rig(_chain_import(tmp_path).rig_path)
    model = build_model(rig)
    data = mujoco.MjData(model)
    index = {n: i for i, n in enumerate(CHAIN_NAMES)}
    for angles in ({}, {"turn": 0.3, "waist": -0.4, "nod": 0.5, "elbow": 0.6, "wag": -0.7}):
        data.qpos[:] = 0.0
        for name, angle in angles.items():
            data.qpos[model.joint(name).qposadr[0]] = angle
        mujoco.mj_forward(model, data)
        world = _chain_world({gname: (axis, angles[jname]) for gname, jname, _, axis, _ in CHAIN_JOINTS
                              if jname in angles})
        for bone, child in CHAIN_TIPS.items():
            geom = model.geom(bone).id
            half = model.geom_size[geom, 1]
            z = data.geom_xmat[geom].reshape(3, 3)[:, 2]
            assert 2 * half == pytest.approx(np.linalg.norm(world[index[child], :3, 3] - world[index[bone], :3, 3]))
            np.testing.assert_allclose(data.geom_xpos[geom] - half * z, world[index[bone], :3, 3], rtol=0, atol=1e-9)
            np.testing.assert_allclose(data.geom_xpos[geom] + half * z, world[index[child], :3, 3], rtol=0, atol=1e-9)


def test_bone_far_off_every_axis_is_warned(tmp_path):
    """A child 31 deg off its parent joint's nearest local axis: the bone's segment misses it; said once."""
    POSES["askew"] = dict(POSES["exact"], child_t=[1.0, 0.6, 0.0])
    try:
        result, _ = _import(tmp_path, pose="askew")
        world = R_UP @ _world(0.0, "askew")
    finally:
        del POSES["askew"]
    warning, = [w for w in result.warnings if "misses the child" in w]
    assert "bones root (31 deg off arm)" in warning
    rig = load_rig(result.rig_path)
    assert rig.bones[0].length == pytest.approx(math.hypot(1.0, 0.6))  # still the distance to the child
    np.testing.assert_allclose(rig.rest(), world, atol=1e-9)  # the root keeps its x: the frames are the file's
