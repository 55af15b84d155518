"""`puppetrig preview SHOW --out clip.glb`: a show as a skinned, animated glTF, and the round trip
import -> export -> import (issue #8). The exported files are read back with pygltflib and checked
against the rig with the test's own TRS, slerp (scipy) and glTF-skinning code. The file is +Y up: its
scene root turns the rig's +Z up world by R_UP^-1, so ``R_UP @`` its world matrices is the rig's FK."""

from __future__ import annotations

import argparse

import numpy as np
import pytest

pytest.importorskip("pygltflib")
import pygltflib as g  # noqa: E402
from scipy.spatial.transform import Rotation, Slerp  # noqa: E402

from controller.gltf.clips import TOLERANCE_DEG  # noqa: E402
from controller.gltf.importer import import_gltf  # noqa: E402
from controller.cli.preview import add_preview_parser  # noqa: E402
from controller.show import load_show  # noqa: E402
from kinematics import ConfigError, load_rig  # noqa: E402
from skin_preview import skin  # noqa: E402
from skin_preview.shell import shell_for  # noqa: E402

from ..kinematics.rigs import CONFIGS  # noqa: E402
from .test_gltf_anim import CHAIN_CLIP, THETA, _chain_channel, _clip  # noqa: E402
from .test_gltf_import import (  # noqa: E402
    CHAIN_NAMES,
    CHAIN_TIPS,
    MAPPING,
    R_UP,
    _chain_import,
    _gltf_skin,
    _model,
    _world,
)

WAVE = CONFIGS / "shows" / "wave.yaml"


def preview(*argv) -> int:
    parser = argparse.ArgumentParser(prog="puppetrig")
    add_preview_parser(parser.add_subparsers(dest="command", required=True))
    args = parser.parse_args(["preview", *map(str, argv)])
    return args.func(args)


def _read(path):
    """The document and its accessors as float64 arrays (count, width), read here without the importer."""
    doc = g.GLTF2().load(str(path))
    blob = doc.binary_blob() if doc.buffers[0].uri is None else (path.parent / doc.buffers[0].uri).read_bytes()
    dtypes = {g.FLOAT: "<f4", g.UNSIGNED_BYTE: "u1", g.UNSIGNED_SHORT: "<u2", g.UNSIGNED_INT: "<u4"}
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4, "MAT4": 16}

    def accessor(i):
        a = doc.accessors[i]
        v = doc.bufferViews[a.bufferView]
        n = a.count * width[a.type]
        return np.frombuffer(blob, dtypes[a.componentType], n, v.byteOffset + (a.byteOffset or 0)).reshape(
            a.count, width[a.type]).astype(float)
    return doc, accessor


def _node_worlds(doc, accessor, t):
    """World matrices (T, N, 4, 4) of the document's nodes at times t (T,): TRS with the animated rotations
    slerped (scipy), down the children lists."""
    n = len(doc.nodes)
    rot = {i: np.tile(doc.nodes[i].rotation or [0, 0, 0, 1], (len(t), 1)) for i in range(n)}
    for ch in doc.animations[0].channels:
        s = doc.animations[0].samplers[ch.sampler]
        times, q = accessor(s.input)[:, 0], accessor(s.output)
        rot[ch.target.node] = (Slerp(times, Rotation.from_quat(q))(np.clip(t, times[0], times[-1])).as_quat()
                               if len(times) > 1 else np.tile(q[0], (len(t), 1)))
    local = np.tile(np.eye(4), (len(t), n, 1, 1))
    for i, node in enumerate(doc.nodes):
        local[:, i, :3, :3] = Rotation.from_quat(rot[i]).as_matrix()
        local[:, i, :3, 3] = node.translation or [0, 0, 0]
    world = local.copy()
    stack = list(doc.scenes[0].nodes)
    while stack:
        i = stack.pop()
        for c in doc.nodes[i].children or []:
            world[:, c] = world[:, i] @ local[:, c]
            stack.append(c)
    return world


def test_glb_hierarchy_skin_and_animation_follow_the_show(tmp_path, capsys):
    out = tmp_path / "wave.glb"
    assert preview(WAVE, "--out", out) == 0
    assert "wrote" in capsys.readouterr().out
    show = load_show(WAVE)
    rig = show.rig
    doc, accessor = _read(out)
    assert [nd.name for nd in doc.nodes[:rig.n_bones]] == list(rig.bone_names)
    assert len(doc.animations[0].channels) == rig.n_joints and doc.animations[0].name == "wave"
    times = np.arange(int(show.duration * rig.control_rate_hz) + 1) / rig.control_rate_hz
    world = _node_worlds(doc, accessor, times[::7])
    # float32 key times and quaternions: ~1e-7
    np.testing.assert_allclose(R_UP @ world[:, :rig.n_bones], rig.forward(show.sample(times[::7])), atol=2e-6)
    top, = doc.scenes[0].nodes  # one scene root above the root bone and the mesh, as Blender writes an armature
    assert top == rig.n_bones + 1 and doc.nodes[top].name == rig.name
    assert doc.nodes[top].children == [0, rig.n_bones] and doc.nodes[rig.n_bones].mesh == 0
    np.testing.assert_allclose(Rotation.from_quat(doc.nodes[top].rotation).as_matrix(), R_UP[:3, :3].T, atol=1e-15)

    skin_ = doc.skins[0]
    ibm = accessor(skin_.inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    np.testing.assert_allclose(ibm @ rig.rest(), np.broadcast_to(np.eye(4), ibm.shape), atol=1e-6)
    attrs = doc.meshes[0].primitives[0].attributes
    pos, joints, weights = accessor(attrs.POSITION), accessor(attrs.JOINTS_0).astype(int), accessor(attrs.WEIGHTS_0)
    np.testing.assert_allclose(weights.sum(axis=1), 1.0, atol=1e-6)
    assert joints.max() < rig.n_bones
    # the glTF specification's skinning, sum_i w_i · jointWorld_i · inverseBind_i · v, equals puppetrig's LBS
    shell = shell_for(rig)
    t = np.array([2.3])
    mats = _node_worlds(doc, accessor, t)[0][joints] @ ibm[joints]
    expected = np.einsum("vk,vkij,vj->vi", weights, mats, np.c_[pos, np.ones(len(pos))])[:, :3]
    posed = rig.forward(show.sample(t))[0]
    lbs = skin(shell.vertices, shell.bone_indices, shell.bone_weights, rig.rest(), posed, "lbs")
    np.testing.assert_allclose(expected @ R_UP[:3, :3].T, lbs, atol=2e-6)


def test_export_is_in_gltf_coordinates(tmp_path):
    """The upright model (its chain along glTF +Y), imported (so standing up along +Z in the rig) and
    exported: the file's world matrices, computed here from its node hierarchy, are the original
    model's glTF-frame ones, at rest and along the show, and glTF's skinning draws the shell where the
    original model had it. So the file stands up in Blender, which turns glTF's +Y up to its +Z."""
    theta = np.array([0.0, 0.7, -0.3, 0.2])
    times = np.array([0.0, 0.5, 1.0, 1.5])
    arm = Rotation.from_rotvec(np.outer(theta, [0, 0, 1.0])).as_quat()  # upright: the arm's rest is identity
    path, pos, joints, weights, ibm = _model(tmp_path, pose="upright",
                                             animations=[{"name": "nod", "channels": [(1, "rotation", "LINEAR",
                                                                                       times, arm)]}])
    (tmp_path / "servos.yaml").write_text(MAPPING)
    result = import_gltf(path, tmp_path / "servos.yaml", tmp_path)
    assert load_rig(result.rig_path).rest()[1, :3, 3] == pytest.approx([0.25, -0.125, 1.5])  # standing up
    out = tmp_path / "nod.glb"
    assert preview(result.show_paths[0], "--out", out) == 0
    doc, accessor = _read(out)
    world = _node_worlds(doc, accessor, times)
    original = np.array([_world(th, "upright") for th in np.float32(theta)])  # the file held float32 keys
    np.testing.assert_allclose(world[:, :2], original, atol=1e-6)
    np.testing.assert_allclose(world[0, 1, :3, 3] - world[0, 0, :3, 3], [0, 1, 0], atol=1e-12)  # along glTF +Y

    attrs = doc.meshes[0].primitives[0].attributes
    ibm2 = accessor(doc.skins[0].inverseBindMatrices).reshape(-1, 4, 4).transpose(0, 2, 1)
    drawn = _gltf_skin(accessor(attrs.POSITION), accessor(attrs.JOINTS_0).astype(int), accessor(attrs.WEIGHTS_0),
                       ibm2, world[0])
    before = _gltf_skin(pos, joints, weights, ibm, _world(0.0, "upright"))
    d = np.linalg.norm(drawn[:, None] - before[None], axis=2)
    assert d.min(axis=1).max() < 1e-6 and d.min(axis=0).max() < 1e-6


def test_up_z_writes_no_turn(tmp_path):
    from controller.gltf.export import export_gltf

    show = load_show(WAVE)
    export_gltf(show, shell_for(show.rig), tmp_path / "wave.glb", up="z")
    doc, accessor = _read(tmp_path / "wave.glb")
    assert doc.nodes[doc.scenes[0].nodes[0]].rotation == [0.0, 0.0, 0.0, 1.0]
    t = np.array([0.0, 2.3])
    np.testing.assert_allclose(_node_worlds(doc, accessor, t)[:, :show.rig.n_bones], show.rig.forward(show.sample(t)),
                               atol=2e-6)
    with pytest.raises(ConfigError):
        export_gltf(show, shell_for(show.rig), tmp_path / "x.glb", up="x")


def test_gltf_writes_bin_beside_and_thins_within_tolerance(tmp_path, capsys):
    out = tmp_path / "wave.gltf"
    assert preview(WAVE, "--out", out, "--tolerance-deg", "0.5", "--fps", "50") == 0
    assert (tmp_path / "wave.bin").is_file()
    show = load_show(WAVE)
    doc, accessor = _read(out)
    keys = sum(doc.accessors[s.input].count for s in doc.animations[0].samplers)
    assert keys < 0.25 * show.rig.n_joints * (show.duration * 50 + 1)
    samples = np.arange(int(show.duration * 50) + 1) / 50
    world = _node_worlds(doc, accessor, samples)
    rest = show.rig.rest()
    for joint in show.rig.joints:  # the angle about the axis, from the parent-relative rotation
        b = joint.bone
        parent = show.rig.bones[b].parent
        rel = np.linalg.inv(world[:, parent]) @ world[:, b]
        rest_rel = np.linalg.inv(rest[parent]) @ rest[b]
        angle = Rotation.from_matrix(rest_rel[:3, :3].T @ rel[:, :3, :3]).as_rotvec() @ joint.axis
        assert np.max(np.abs(np.degrees(angle - show.sample(samples)[:, joint.index]))) <= 0.5 + 1e-4


@pytest.mark.parametrize("argv, needle", [(["--at", "1", "--out", "x.glb"], "--at: not with .glb"),
                                          (["--compare", "lbs", "--out", "x.gltf"], "--compare: not with .gltf"),
                                          (["--tolerance-deg", "0.5", "--out", "x.npz"], "--tolerance-deg: thins"),
                                          (["--fps", "0", "--out", "x.glb"], "--fps: 0 must be")])
def test_preview_gltf_option_errors(tmp_path, argv, needle):
    argv = [a if a[:2] != "x." else str(tmp_path / a) for a in argv]
    with pytest.raises(ConfigError) as err:
        preview(WAVE, *argv)
    assert len(err.value.problems) == 1 and needle in err.value.problems[0]


@pytest.mark.parametrize("thin", [None, "0.25"])
def test_round_trip_import_export_import(tmp_path, thin):
    """The two-bone cylinder with a LINEAR and a CUBICSPLINE clip: import, export each show, import that:
    the same rig (hierarchy, attach frames, axes, ranges) and the same angles at the control ticks."""
    path, *_ = _model(tmp_path, animations=[_clip("LINEAR"), _clip("CUBICSPLINE")])
    (tmp_path / "servos.yaml").write_text(MAPPING)
    first, second = tmp_path / "first", tmp_path / "second"
    first.mkdir()
    second.mkdir()
    result = import_gltf(path, tmp_path / "servos.yaml", first)
    rig = load_rig(result.rig_path)
    for show_path in result.show_paths:
        glb = tmp_path / (show_path.name.removesuffix(".show.yaml") + ".glb")
        assert preview(show_path, "--out", glb, *(["--tolerance-deg", thin] if thin else [])) == 0
        again = import_gltf(glb, tmp_path / "servos.yaml", second, name="puppet")
        rig2 = load_rig(again.rig_path)
        assert rig2.bone_names == rig.bone_names and rig2.joint_names == rig.joint_names
        assert [b.parent for b in rig2.bones] == [b.parent for b in rig.bones]
        assert [b.length for b in rig2.bones] == pytest.approx([b.length for b in rig.bones], abs=1e-12)
        np.testing.assert_allclose([b.offset for b in rig2.bones], [b.offset for b in rig.bones], atol=1e-12)
        np.testing.assert_allclose([j.axis for j in rig2.joints], [j.axis for j in rig.joints], atol=1e-12)
        np.testing.assert_array_equal(rig2.lower, rig.lower)
        np.testing.assert_array_equal(rig2.upper, rig.upper)

        show, show2 = load_show(show_path, rig=rig), load_show(again.show_paths[0], rig=rig2)
        assert show2.name == show.name and show2.duration == pytest.approx(show.duration, abs=1e-6)
        ticks = np.arange(int(show.duration * 100) + 1) / 100
        diff = np.degrees(np.abs(show2.sample(ticks) - show.sample(ticks)))
        # the export's thinning, then the import's re-fit within its default tolerance (+ float32 storage)
        assert diff.max() <= (float(thin) if thin else 0.0) + TOLERANCE_DEG + 1e-4
        if thin is None:  # a linear key every exported sample: re-fitted, not kept as hundreds of keys
            before, = (r for r in result.joints if r.clip == show.name)
            assert again.joints[0].keys <= 2 * before.keys < again.joints[0].clip_keys

        shell, shell2 = shell_for(rig), shell_for(rig2)
        assert shell2.n_vertices == shell.n_vertices
        d = np.linalg.norm(shell.vertices[:, None] - shell2.vertices[None], axis=2)
        assert d.min(axis=1).max() < 1e-6  # float32 positions


def test_round_trip_of_a_blender_chain(tmp_path):
    """The Blender-like armature (bones along their local +y, the tail along -z), imported with a mapping
    in glTF-local words, exported, and imported again. The export writes the rig's bone frames as the
    joints' frames, so every child now lies on its parent's local +x and the re-import picks +x for every
    bone (the identity relabelling): the same rig and the same angles. The mapping for the exported file
    takes the rig file's own axes (tangent / normal / binormal or a bone-frame vector), which name the
    exported joints' local axes."""
    import yaml

    clip = {"name": "dance", "channels": [_chain_channel(n, a, s * THETA) for n, _, a, s, _ in CHAIN_CLIP]}
    result = _chain_import(tmp_path, [clip], out="first")
    rig = load_rig(result.rig_path)
    glb = tmp_path / "dance.glb"
    assert preview(result.show_paths[0], "--out", glb) == 0
    doc, _ = _read(glb)
    index = {n: i for i, n in enumerate(CHAIN_NAMES)}
    for bone, child in CHAIN_TIPS.items():  # along the exported joint's local +x
        np.testing.assert_allclose(doc.nodes[index[child]].translation, [rig.bones[index[bone]].length, 0, 0],
                                   atol=1e-12)

    bones = yaml.safe_load(result.rig_path.read_text())["bones"]
    joints = {b["name"]: b["joint"] for b in bones if "joint" in b}
    (tmp_path / "again.yaml").write_text(yaml.safe_dump({"joints": joints}))
    (tmp_path / "second").mkdir()
    again = import_gltf(glb, tmp_path / "again.yaml", tmp_path / "second", name="blender")
    assert again.tangents == {n: "+x" for n in CHAIN_NAMES}
    assert not again.warnings, again.warnings
    rig2 = load_rig(again.rig_path)
    assert rig2.bone_names == rig.bone_names and rig2.joint_names == rig.joint_names
    assert [b.parent for b in rig2.bones] == [b.parent for b in rig.bones]
    assert [b.length for b in rig2.bones] == pytest.approx([b.length for b in rig.bones], abs=1e-12)
    np.testing.assert_allclose([b.offset for b in rig2.bones], [b.offset for b in rig.bones], atol=1e-12)
    np.testing.assert_array_equal([j.axis for j in rig2.joints], [j.axis for j in rig.joints])
    show, show2 = load_show(result.show_paths[0], rig=rig), load_show(again.show_paths[0], rig=rig2)
    ticks = np.arange(int(show.duration * 100) + 1) / 100
    assert np.degrees(np.abs(show2.sample(ticks) - show.sample(ticks))).max() <= 1e-4  # float32 keys
    assert all(r.from_clip for r in again.joints)
