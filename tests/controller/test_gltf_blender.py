"""`puppetrig import` on what Blender writes: several skinned meshes on one armature, tidy shows, names.

The models are built here with pygltflib (the two-bone chain of test_gltf_import); the references are
the glTF specification's skinning written out by hand (test_gltf_import._gltf_skin)."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("pygltflib")
import pygltflib as g

from controller.gltf.importer import import_gltf
from kinematics import ConfigError, load_rig
from skin_preview import skin
from skin_preview.shell import shell_for
from tests.controller.test_gltf_import import (
    MAPPING,
    POSES,
    G,
    _cylinder,
    _gltf_skin,
    _turned,
    _world,
)

#: the second mesh's own authoring transform (float32-exact, like G): its inverse bind matrices differ
#: from the first mesh's by inv(G) · G2 at every joint, the same bind pose
G2 = np.array([[1.0, 0.0, 0.0, -0.25], [0.0, 0.0, -1.0, 0.5], [0.0, 1.0, 0.0, 0.0], [0, 0, 0, 1.0]])


def _eyes():
    """A second mesh on the same joints: the tube shifted off the first (no shared vertex), authored in G2's
    space, its skin listing the joints in the other order (arm, root)."""
    mesh, faces, joints, weights = _cylinder("exact")
    world = (G @ np.c_[mesh, np.ones(len(mesh))].T).T[:, :3] + [0.0, 3.0, 0.0]
    local = (np.linalg.inv(G2) @ np.c_[world, np.ones(len(world))].T).T[:, :3]
    return local, faces[:, ::-1].copy(), 1 - joints, weights  # joints: 0 <-> 1 (1-0 = 1 on the unused columns)


def _two_mesh_model(tmp_path, second_joints=(1, 0), bind_off=0.0, names=True):
    """nodes 0 root, 1 arm, 2 body (mesh 0, skin 0 = [root, arm]), 3 eyes (mesh 1, skin 1), 4 armature.
    Returns the path and per mesh (positions, skin-joint indices, weights, ibm) as the file holds them,
    skin-joint indices turned into node indices (the rig's joint order here is the nodes')."""
    body = _cylinder("exact")
    eyes = _eyes()
    blobs, views, accessors = [], [], []

    def acc(data: np.ndarray, ctype, type_):
        raw = data.tobytes()
        off = sum(len(b) for b in blobs)
        blobs.append(raw + b"\0" * (-len(raw) % 4))
        views.append(g.BufferView(buffer=0, byteOffset=off, byteLength=len(raw)))
        extra = {"max": data.max(0).tolist(), "min": data.min(0).tolist()} if type_ == g.VEC3 else {}
        accessors.append(g.Accessor(bufferView=len(views) - 1, componentType=ctype, count=len(data),
                                    type=type_, **extra))
        return len(accessors) - 1

    worlds = _world(0.0)
    prims, ibms, out = [], [], []
    for (pos, faces, joints, weights), skin_joints, mesh_g in ((body, (0, 1), G), (eyes, second_joints, G2)):
        pos32 = pos.astype(np.float32)
        ibm = np.stack([np.linalg.inv(worlds[j]) @ mesh_g for j in skin_joints]).astype(np.float32)
        if bind_off and skin_joints == second_joints:
            ibm[0, 0, 3] += bind_off  # the second skin binds its first joint elsewhere
        skin_j = joints if len(skin_joints) == 2 else joints * 0  # one joint: every index is 0
        prims.append(g.Primitive(attributes=g.Attributes(
            POSITION=acc(pos32, g.FLOAT, g.VEC3), JOINTS_0=acc(skin_j.astype(np.uint8), g.UNSIGNED_BYTE, g.VEC4),
            WEIGHTS_0=acc(weights.astype(np.float32), g.FLOAT, g.VEC4)),
            indices=acc(faces.reshape(-1).astype(np.uint16), g.UNSIGNED_SHORT, g.SCALAR), mode=4))
        ibms.append(acc(ibm.transpose(0, 2, 1).copy(), g.FLOAT, g.MAT4))
        nodes_of = np.array(skin_joints)[skin_j]  # skin-joint index -> node (= rig joint) index
        w32 = weights.astype(np.float32).astype(float)  # as the file holds them, summing to 1 (glTF's rule)
        out.append((pos32.astype(float), nodes_of, w32 / w32.sum(axis=1, keepdims=True), ibm.astype(float)[np.argsort(skin_joints)]))
    nodes = [g.Node(name="root", translation=POSES["exact"]["root_t"], rotation=POSES["exact"]["root_q"],
                    children=[1]),
             g.Node(name="arm", translation=POSES["exact"]["child_t"], rotation=POSES["exact"]["child_q"]),
             g.Node(name="body", mesh=0, skin=0), g.Node(name="eyes", mesh=1, skin=1),
             g.Node(name="Armature", children=[0, 2, 3])]
    blob = b"".join(blobs)
    model = g.GLTF2(asset=g.Asset(version="2.0"), scene=0, scenes=[g.Scene(nodes=[4])], nodes=nodes,
                    meshes=[g.Mesh(name="Body", primitives=[prims[0]]), g.Mesh(name="Eyes", primitives=[prims[1]])],
                    skins=[g.Skin(name="Armature", joints=[0, 1], inverseBindMatrices=ibms[0], skeleton=0),
                           g.Skin(name="Armature.001", joints=list(second_joints), inverseBindMatrices=ibms[1])],
                    accessors=accessors, bufferViews=views, buffers=[g.Buffer(byteLength=len(blob))])
    model.set_binary_blob(blob)
    path = tmp_path / "character.glb"
    model.save_binary(str(path))
    return path, out


def _import(tmp_path, **kw):
    path, meshes = _two_mesh_model(tmp_path, **kw)
    (tmp_path / "servos.yaml").write_text(MAPPING)
    out = tmp_path / "out"
    return import_gltf(path, tmp_path / "servos.yaml", out), meshes, out


# --------------------------------------------------------------------------- several meshes, one armature

def test_meshes_on_one_armature_merge_into_one_shell(tmp_path):
    result, meshes, _ = _import(tmp_path)
    rig = load_rig(result.rig_path)
    shell = shell_for(rig)
    assert len(shell.vertices) == result.n_vertices == sum(len(m[0]) for m in meshes) == 140
    theta = 0.7
    posed = skin(shell.vertices, shell.bone_indices, shell.bone_weights, rig.rest(), rig.forward([theta]), "lbs")
    for pos, joints, weights, ibm in meshes:  # each mesh skinned alone, by the glTF specification
        rest = _turned(_gltf_skin(pos, joints, weights, ibm, _world()))
        d = np.linalg.norm(shell.vertices[:, None] - rest[None], axis=2)
        mine = d.argmin(axis=0)  # the shell's vertex for each of this mesh's
        assert d.min(axis=0).max() < 1e-9 and len(set(mine)) == len(pos)
        expected = _turned(_gltf_skin(pos, joints, weights, ibm, _world(theta)))
        np.testing.assert_allclose(posed[mine], expected, rtol=0, atol=1e-9)
    assert not any("bind pose" in w for w in result.warnings)


def test_skins_over_different_skeletons_are_refused_by_name(tmp_path):
    path, _ = _two_mesh_model(tmp_path, second_joints=(0,))
    with pytest.raises(ConfigError) as info:
        import_gltf(path, None, tmp_path / "out")
    text = str(info.value)
    assert len(info.value.problems) == 1 and "\n" not in text
    for needle in ("character.glb", "'Body'", "'Armature'", "'Eyes'", "'Armature.001'", "different skeletons"):
        assert needle in text
    assert not (tmp_path / "out").exists()


def test_skins_binding_the_skeleton_in_other_poses_are_refused(tmp_path):
    path, _ = _two_mesh_model(tmp_path, bind_off=0.01)
    with pytest.raises(ConfigError) as info:
        import_gltf(path, None, tmp_path / "out")
    text = str(info.value)
    assert len(info.value.problems) == 1 and "skins[1].inverseBindMatrices" in text and "'Eyes'" in text
    assert not (tmp_path / "out").exists()


# --------------------------------------------------------------------------- tidy shows, re-fitted round trips

#: a 7-key cubic show, 7.2 s long (its end a float32 can't hold: 7.1999998 in the file)
CUBIC_KEYS = [[0.0, 0.0], [1.0, 30.0], [2.5, -20.0], [3.0, 10.0], [4.5, 45.0], [6.0, 0.0], [7.2, 5.0]]


def _key_lines(path):
    import re

    return [re.fullmatch(r"    - \[(\S+), (\S+)\]", line).groups() for line in path.read_text().splitlines()
            if line.startswith("    - [")]


def test_export_import_round_trip_refits_a_cubic_track(tmp_path):
    """A 7-key cubic show exported (a LINEAR key every control tick, 721 of them) and imported again: a few
    cubic keys, within the tolerance of the original show at every control tick, ending when it ends; the
    keys written as what they mean (times to 0.1 ms, degrees to 0.01)."""
    import yaml

    from controller.gltf.clips import TOLERANCE_DEG
    from controller.gltf.export import export_gltf
    from controller.show import load_show

    first, _, _ = _import(tmp_path)
    rig = load_rig(first.rig_path)
    show_path = first.rig_path.parent / "wave.show.yaml"
    show_path.write_text(yaml.safe_dump({"name": "wave", "rig": first.rig_path.name,
                                         "tracks": {"elbow": {"interp": "cubic", "keys": CUBIC_KEYS}}}))
    show = load_show(show_path, rig=rig)
    glb = tmp_path / "wave.glb"
    exported = export_gltf(show, shell_for(rig), glb)
    assert exported.n_keys == 721  # every control tick a key
    again = import_gltf(glb, tmp_path / "servos.yaml", tmp_path / "again", name="character")
    report, = again.joints
    assert report.interp == "cubic" and report.keys <= 2 * len(CUBIC_KEYS) and report.clip_keys == 721
    show2 = load_show(again.show_paths[0], rig=load_rig(again.rig_path))
    assert show2.duration == show.duration == 7.2
    ticks = np.arange(721) / 100.0
    diff = np.degrees(np.abs(show2.sample(ticks) - show.sample(ticks)))
    assert diff.max() <= TOLERANCE_DEG + 1e-4  # + the float32 angles of the exported file
    for t, deg in _key_lines(again.show_paths[0]):
        assert float(t) == round(float(t), 4) and float(deg) == round(float(deg), 2), (t, deg)


def test_thin_cubic_keeps_the_sampled_curve_within_tolerance():
    """controller.thinning.thin_cubic against scipy's PCHIP (the show's cubic): the keys played back at
    every sample stay within the tolerance, and a curve that is 7 cubic keys comes back as them."""
    from scipy.interpolate import PchipInterpolator

    from controller.thinning import thin, thin_cubic

    kt, kv = np.array(CUBIC_KEYS).T
    t = np.arange(721) / 100.0
    y = PchipInterpolator(kt, kv)(t)
    idx = thin_cubic(t, y, 0.25)
    np.testing.assert_allclose(t[idx], kt, atol=1e-12)
    rng = np.random.default_rng(7)
    y = np.cumsum(rng.normal(0, 0.5, 2000)) + 20 * np.sin(np.arange(2000) / 90)
    t = np.arange(2000) / 100.0
    for tol in (0.05, 0.25, 1.0):
        idx = thin_cubic(t, y, tol, key_y=np.round(y, 2))
        assert idx[0] == 0 and idx[-1] == len(t) - 1
        assert np.max(np.abs(PchipInterpolator(t[idx], np.round(y[idx], 2))(t) - y)) <= tol
        assert len(idx) < len(thin(t, y, tol)) * 1.5  # not many more than RDP's linear keys


# --------------------------------------------------------------------------- names, axes, messages

def test_the_rig_is_named_after_the_armature(tmp_path):
    result, _, out = _import(tmp_path)  # character.glb, its armature node "Armature"
    assert result.rig_path == out / "Armature.yaml" and load_rig(result.rig_path).name == "Armature"


@pytest.mark.parametrize("axis", ["tangent", "normal", "binormal"])
def test_negated_bone_axes_are_axes(tmp_path, axis):
    """`-binormal` is `binormal` turned round, as `-z` is `z`: the same hinge, the angle's sign turned."""
    path, _ = _two_mesh_model(tmp_path)
    rigs = []
    for sign in ("", "-"):
        (tmp_path / "servos.yaml").write_text(MAPPING.replace("axis: z", f"axis: {sign}{axis}"))
        rigs.append(load_rig(import_gltf(path, tmp_path / "servos.yaml", tmp_path / f"out{sign}").rig_path))
    plus, minus = rigs
    np.testing.assert_allclose(minus.joints[0].axis, -plus.joints[0].axis, atol=0)
    for theta in (-0.6, 0.4):
        np.testing.assert_allclose(minus.forward([-theta]), plus.forward([theta]), rtol=0, atol=1e-12)


def test_without_a_mapping_the_warning_says_what_to_do(tmp_path):
    from tests.controller.test_gltf_anim import _clip
    from tests.controller.test_gltf_import import _model

    path, *_ = _model(tmp_path, animations=[_clip("LINEAR")])
    result = import_gltf(path, None, tmp_path / "out")
    turned = [w for w in result.warnings if "turn" in w]
    assert turned and all("<no mapping>" not in w for w in result.warnings)
    assert "--map" in turned[0] and "puppetrig import --help" in turned[0]


def test_rest_angle_noise_is_written_as_zero():
    """float32 noise in a bone's rest (-1e-15 deg) is 0 in the rig file; a real rest angle keeps its value."""
    from controller.gltf.importer import _tidy_bone

    bone = _tidy_bone({"name": "b", "attach": [4.187077045440674, 5.9e-15, -0.0],
                       "rest_deg": {"tangent": -1.1950512903970226e-15, "binormal": -0.033222674832451025}})
    assert bone["rest_deg"] == {"tangent": 0.0, "binormal": pytest.approx(-0.033222674832451025, abs=1e-12)}
    assert bone["attach"] == [pytest.approx(4.187077045440674, abs=1e-12), 0.0, 0.0]
    assert str(bone["attach"][2]) == "0.0"  # not -0.0
