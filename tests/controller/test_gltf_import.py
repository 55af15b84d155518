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

from controller.gltf_import import import_gltf  # noqa: E402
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

MAPPING = """\
joints:
  arm:
    name: elbow
    axis: binormal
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
        g.Node(name="armature", children=[0, 2]),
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

    from controller.gltf_import import Y_UP_TO_Z_UP

    np.testing.assert_array_equal(Y_UP_TO_Z_UP, R_UP)
    np.testing.assert_allclose(R_UP[:3, :3], Rotation.from_rotvec([math.pi / 2, 0, 0]).as_matrix(), atol=1e-15)
    np.testing.assert_array_equal(R_UP[:3, :3] @ [0, 1, 0], [0, 0, 1])  # glTF up is our up
    np.testing.assert_array_equal(R_UP[:3, :3] @ [0, 0, 1], [0, -1, 0])  # glTF's front (toward the viewer) is -y


def test_a_chain_up_in_gltf_stands_up_in_the_rig(tmp_path):
    """The upright model: root at glTF (0.25, 0.5, 0.125), its x (the chain) along glTF +Y, the arm 1 m
    along it. Worked by hand: glTF (x, y, z) is the rig's (x, -z, y), so the root is at (0.25, -0.125, 0.5)
    and the arm 1 m above it. The root's frame in glTF, Rot(z, 90 deg), has the columns x = (0, 1, 0),
    y = (-1, 0, 0), z = (0, 0, 1); turned: tangent (0, 0, 1), normal (-1, 0, 0), binormal (0, -1, 0).
    The elbow (binormal) then swings the arm in the rig's x-z plane, its tangent cos θ·up + sin θ·normal."""
    result, _ = _import(tmp_path, pose="upright")
    rig = load_rig(result.rig_path)
    rest = rig.rest()
    np.testing.assert_allclose(rest[:, :3, 3], [[0.25, -0.125, 0.5], [0.25, -0.125, 1.5]], atol=1e-12)
    np.testing.assert_allclose(rest[0, :3, :3], [[0, -1, 0], [0, 0, -1], [1, 0, 0]], atol=1e-12)
    np.testing.assert_allclose(rest[1, :3, :3], rest[0, :3, :3], atol=1e-12)
    assert rig.bones[0].length == pytest.approx(1.0)
    np.testing.assert_allclose(rig.joints[0].axis, [0, 0, 1])  # binormal, in the bone's frame, as mapped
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


@pytest.mark.parametrize("skins, needle", [(0, "no skin"), (2, "2 skins")])
def test_skin_count_errors(tmp_path, skins, needle):
    path, *_ = _model(tmp_path, skins=skins)
    out = tmp_path / "out"
    out.mkdir()
    _one_line_error(lambda: import_gltf(path, None, out), "puppet.glb", needle)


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

    from controller.import_cli import add_import_parser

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
    args = parser.parse_args(["import", str(path), "--out", str(tmp_path), "--up", "z"])
    assert args.func(args) == 0
    assert "import: coordinates: the file taken as +Z up (--up z): coordinates unchanged" in capsys.readouterr().out
    assert "--up {y,z}" in sub.choices["import"].format_help()
    with pytest.raises(SystemExit):
        parser.parse_args(["import", str(path), "--out", str(tmp_path), "--up", "x"])


@pytest.mark.parametrize("edit, needles", [
    (("axis: binormal", "axis: sideways"), ("servos.yaml: joints.arm.axis", "'sideways' is not an axis")),
    (("model: XM430-W350", "model: XM430"), ("servos.yaml: joints.arm.servo.model", "unknown servo model")),
    (("range_deg: [-90, 90]", "range_deg: [90, -90]"), ("servos.yaml: joints.arm.range_deg", "min 90")),
])
def test_bad_joint_fields_are_named_in_the_mapping(tmp_path, edit, needles):
    """The rig check's lines about a mapped joint name the mapping's field, where the puppeteer wrote it (#8)."""
    path, *_ = _model(tmp_path)
    (tmp_path / "servos.yaml").write_text(MAPPING.replace(*edit))
    _one_line_error(lambda: import_gltf(path, tmp_path / "servos.yaml", tmp_path), *needles)
