"""`puppetrig import` of animation clips: glTF samplers, swing-twist projection, show keys (issue #8).

The models are the two-bone skinned cylinder of test_gltf_import (nodes 0 root, 1 arm, 2 body = the
mesh, 3 armature), animated here; the arm's joint turns about its local z (mapping axis z; the bone
frame's binormal, as both bones point along their local x).
References are computed independently: scipy rotations and a scalar Hermite loop written out below.
The rig's world is glTF's turned by R_UP (+Y up -> +Z up), so FK is compared with ``R_UP @`` the
hierarchy's world matrices; the angles are the same with the turn and without it (``--up z``).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

pytest.importorskip("pygltflib")
from scipy.spatial.transform import Rotation, Slerp  # noqa: E402

from controller.gltf.anim import Channel, sample_channel, twist_swing  # noqa: E402
from controller.gltf.document import read_model_clips  # noqa: E402
from controller.gltf.importer import import_gltf  # noqa: E402
from controller.show import load_show  # noqa: E402
from controller.thinning import thin  # noqa: E402
from kinematics import load_rig  # noqa: E402

from .test_gltf_import import (  # noqa: E402
    CHAIN,
    CHAIN_AXES,
    CHAIN_NAMES,
    CHAIN_TIPS,
    MAPPING,
    POSES,
    R_UP,
    _chain_import,
    _chain_world,
    _import,
    _model,
    _one_line_error,
    _trs,
)

ROOT, ARM, BODY = 0, 1, 2
REST_ARM = Rotation.from_quat(POSES["exact"]["child_q"])  # scipy: (x, y, z, w), as glTF
TIMES = np.array([0.0, 0.5, 1.0, 1.5])
THETA = np.array([0.0, 0.7, -0.3, 0.2])  # rad about the arm's z
RATES = np.array([0.0, 1.0, -2.0, 0.5])  # rad/s: CUBICSPLINE tangents


def _about_z(theta) -> np.ndarray:
    """The arm's local rotation turned by theta about its z: (K, 4) (x, y, z, w)."""
    return (REST_ARM * Rotation.from_rotvec(np.outer(np.atleast_1d(theta), [0, 0, 1.0]))).as_quat()


def _hamilton(p, q):
    """Hamilton product of (..., 4) (x, y, z, w) quaternions, not necessarily unit."""
    px, py, pz, pw = np.moveaxis(p, -1, 0)
    qx, qy, qz, qw = np.moveaxis(q, -1, 0)
    return np.stack([pw * qx + px * qw + py * qz - pz * qy, pw * qy - px * qz + py * qw + pz * qx,
                     pw * qz + px * qy - py * qx + pz * qw, pw * qw - px * qx - py * qy - pz * qz], axis=-1)


def _cubic_rotation_values():
    """[in, value, out] per key: values about z, tangents d/dt of rest * Rot(z, theta) at RATES."""
    half = THETA / 2
    d_theta = np.stack([0 * half, 0 * half, np.cos(half) / 2, -np.sin(half) / 2], axis=1)  # d Rot(z)/d theta
    tangent = _hamilton(np.broadcast_to(REST_ARM.as_quat(), (4, 4)), d_theta) * RATES[:, None]
    return np.stack([tangent, _about_z(THETA), tangent], axis=1).reshape(-1, 4)


def _clip(interp, extra=()):
    values = _cubic_rotation_values() if interp == "CUBICSPLINE" else _about_z(THETA)
    return {"name": f"swing_{interp.lower()}", "channels": [(ARM, "rotation", interp, TIMES, values), *extra]}


#: translation and scale on the mesh node: read and sampled, and without effect (glTF ignores the
#: skinned mesh node's transform), so the FK comparison still holds
BODY_CHANNELS = ((BODY, "translation", "LINEAR", [0.0, 1.5], [[5, 5, 5], [6, 5, 4]]),
                 (BODY, "scale", "STEP", [0.0, 0.75], [[1, 1, 1], [2, 2, 2]]))


def _gltf_world(q_arm):
    """World matrices (K, 2, 4, 4) of root and arm for arm rotations (K, 4) (x, y, z, w), from the TRS,
    in glTF's world, and turned into the rig's (R_UP @)."""
    p = POSES["exact"]
    root = R_UP @ _trs(p["root_t"], p["root_q"])
    arms = [root @ _trs(p["child_t"], q / np.linalg.norm(q)) for q in q_arm]
    return np.stack([np.broadcast_to(root, (len(arms), 4, 4)), np.array(arms)], axis=1)


def _hermite_reference(times, values_3k, t):
    """glTF Appendix C cubic spline, one sample at a time (an independent route to sample_channel)."""
    v = np.asarray(values_3k, float).reshape(len(times), 3, -1)
    t = min(max(t, times[0]), times[-1])
    k = min(int(np.searchsorted(times, t, side="right")) - 1, len(times) - 2)
    td = times[k + 1] - times[k]
    s = (t - times[k]) / td
    return ((2 * s**3 - 3 * s**2 + 1) * v[k, 1] + td * (s**3 - 2 * s**2 + s) * v[k, 2]
            + (-2 * s**3 + 3 * s**2) * v[k + 1, 1] + td * (s**3 - s**2) * v[k + 1, 0])


# --------------------------------------------------------------------------- samplers


def test_cubicspline_against_hand_hermite(tmp_path):
    translation = np.random.default_rng(8).normal(size=(12, 3))  # 4 keys x [in, value, out]
    path, *_ = _model(tmp_path, animations=[_clip("CUBICSPLINE", [(BODY, "translation", "CUBICSPLINE", TIMES,
                                                                      translation)])])
    clip, = read_model_clips(path)
    rot, move = clip.channel(ARM, "rotation"), clip.channel(BODY, "translation")
    t = np.array([-0.2, 0.0, 0.1, 0.25, 0.5, 0.9, 1.2, 1.5, 2.0])
    stored = np.asarray(_cubic_rotation_values(), np.float32)
    expected = np.array([_hermite_reference(TIMES, stored, x) for x in t])
    np.testing.assert_allclose(sample_channel(rot, t), expected / np.linalg.norm(expected, axis=1)[:, None],
                               atol=1e-12)
    np.testing.assert_allclose(sample_channel(move, t),
                               [_hermite_reference(TIMES, np.float32(translation), x) for x in t], atol=1e-12)


def test_step_and_linear_sampling():
    times = np.array([0.0, 1.0, 3.0])
    values = np.array([[0.0, 0, 0], [1, 2, 3], [3, 2, 1]])
    step = Channel(0, "translation", "STEP", times, values)
    linear = Channel(0, "scale", "LINEAR", times, values)
    t = np.array([-1.0, 0.0, 0.5, 1.0, 2.0, 3.0, 4.0])
    np.testing.assert_array_equal(sample_channel(step, t), values[[0, 0, 0, 1, 1, 2, 2]])  # jumps at the key
    np.testing.assert_allclose(sample_channel(linear, t),
                               [[0, 0, 0], [0, 0, 0], [0.5, 1, 1.5], [1, 2, 3], [2, 2, 2], [3, 2, 1], [3, 2, 1]])
    q = Rotation.from_rotvec([[0, 0, 0], [0, 2.5, 0]]).as_quat()
    slerp = Channel(0, "rotation", "LINEAR", np.array([0.0, 1.0]), q)
    s = np.linspace(0, 1, 7)
    np.testing.assert_allclose(sample_channel(slerp, s), Slerp([0, 1], Rotation.from_quat(q))(s).as_quat(),
                               atol=1e-12)


def test_swing_twist_hand_worked():
    """Rot(x, 30) · Rot(z, 40) about z: the twist is 40 deg and the swing (the lost angle) 30 deg, in
    either order, since x is perpendicular to z (worked out in gltf_anim.twist_swing's docstring)."""
    for order in ("xz", "zx"):
        q_xyzw = Rotation.from_euler(order, [30, 40] if order == "xz" else [40, 30], degrees=True).as_quat()
        twist, swing = twist_swing(np.roll(q_xyzw, 1), np.array([0.0, 0.0, 1.0]))
        assert math.degrees(twist) == pytest.approx(40.0, abs=1e-9)
        assert math.degrees(swing) == pytest.approx(30.0, abs=1e-9)


def test_thin_stays_within_tolerance_at_every_sample():
    rng = np.random.default_rng(3)
    t = np.arange(500) / 100.0
    y = np.cumsum(rng.normal(size=500)) + 20 * np.sin(t)
    keep = np.zeros(500, bool)
    keep[[123, 321]] = True
    for tol in (0.05, 0.25, 2.0):
        idx = thin(t, y, tol, keep=keep, max_step=5.0)
        assert {0, 123, 321, 499} <= set(idx) and len(idx) < 500
        assert np.max(np.abs(np.interp(t, t[idx], y[idx]) - y)) <= tol
        big = np.abs(np.diff(y[idx])) > 5.0
        assert np.all(np.diff(idx)[big] == 1)  # a larger step only between neighbouring samples


# --------------------------------------------------------------------------- clips -> shows


@pytest.mark.parametrize("interp, kind, from_clip", [("STEP", "step", True), ("LINEAR", "linear", True),
                                                     ("CUBICSPLINE", "cubic", False)])
def test_fk_equals_gltf_hierarchy_at_key_times(tmp_path, interp, kind, from_clip):
    result, _ = _import(tmp_path, animations=[_clip(interp, BODY_CHANNELS)])
    rig = load_rig(result.rig_path)
    show = load_show(result.show_paths[0], rig=rig)
    report, = result.joints
    assert (report.interp, report.from_clip) == (kind, from_clip) and report.lost_deg < 1e-4
    assert not result.warnings, result.warnings  # the mesh node's motion is no warning
    stored = np.asarray(_about_z(THETA), np.float32).astype(float)
    fk, world = rig.forward(show.sample(TIMES)), _gltf_world(stored)
    if from_clip:  # float32 quaternions in the file: their axis is off the rig's by ~1e-7
        np.testing.assert_allclose(fk, world, atol=1e-6)
    else:  # thinned: the arm's frame within the tolerance of the clip's, its origin where the clip's is
        np.testing.assert_allclose(fk[:, :, :3, 3], world[:, :, :3, 3], atol=1e-6)
        turn = Rotation.from_matrix(np.swapaxes(fk[:, 1, :3, :3], 1, 2) @ world[:, 1, :3, :3]).magnitude()
        assert np.degrees(turn).max() <= 0.25 + 1e-4
    assert show.duration == pytest.approx(TIMES[-1])
    if interp == "LINEAR":  # in between too: slerp about one axis is linear in the angle
        mid = TIMES[:-1] + 0.2
        q = Slerp(TIMES, Rotation.from_quat(stored))(mid).as_quat()
        np.testing.assert_allclose(rig.forward(show.sample(mid)), _gltf_world(q), atol=1e-6)
    if interp == "CUBICSPLINE":  # sampled and thinned: within the tolerance at every control tick
        ticks = np.arange(151) / 100.0
        ref = np.array([_hermite_reference(TIMES, np.float32(_cubic_rotation_values()), x) for x in ticks])
        angle = (REST_ARM.inv() * Rotation.from_quat(ref)).as_rotvec()[:, 2]
        assert np.max(np.abs(np.degrees(show.sample(ticks)[:, 0] - angle))) <= 0.25 + 1e-6
        assert report.keys < 100 and report.error_deg <= 0.25


#: both joints mapped: the root's angle is relative to the world, so it is where a turn of the world
#: that the clip's world matrices did not share (or the rest frames did not) would show
BOTH = MAPPING + """\
  root:
    name: base
    axis: y
    range_deg: [-90, 90]
    max_speed_dps: 180
    max_accel_dps2: 900
    servo: {id: 2, model: XM430-W350}
"""


def test_angles_are_the_same_with_and_without_the_turn(tmp_path):
    """Importing with the turn (--up y) and without it (--up z, the import's former behaviour) gives the
    same show angles, the same lost angles and the same joint-local rig; only the world differs, by R_UP:
    ``R_UP^-1 @`` the turned rig's FK is the unturned rig's, and both follow the glTF hierarchy."""
    root_q = Rotation.from_quat(POSES["exact"]["root_q"])
    turned = (root_q * Rotation.from_euler("yx", [35, 10], degrees=True)).as_quat()  # mostly about its y
    reach = (REST_ARM * Rotation.from_euler("xz", [20, 50], degrees=True)).as_quat()
    clips = [_clip("CUBICSPLINE", [(ROOT, "rotation", "LINEAR", [0.0, 1.5], [root_q.as_quat(), turned])]),
             {"name": "reach", "channels": [(ARM, "rotation", "LINEAR", [0.0, 1.0], [REST_ARM.as_quat(), reach])]}]
    path, *_ = _model(tmp_path, animations=clips)
    (tmp_path / "servos.yaml").write_text(BOTH)
    runs = {}
    for up in ("y", "z"):
        (tmp_path / up).mkdir()
        result = import_gltf(path, tmp_path / "servos.yaml", tmp_path / up, up=up)
        rig = load_rig(result.rig_path)
        runs[up] = result, rig, [load_show(s, rig=rig) for s in result.show_paths]
    (ry, rig_y, shows_y), (rz, rig_z, shows_z) = runs["y"], runs["z"]
    assert rig_y.joint_names == rig_z.joint_names == ("base", "elbow")
    np.testing.assert_allclose([j.axis for j in rig_y.joints], [j.axis for j in rig_z.joints], atol=1e-15)
    np.testing.assert_allclose(rig_y.bones[1].offset, rig_z.bones[1].offset, atol=1e-12)  # parent-relative
    np.testing.assert_allclose(rig_y.bones[0].offset, R_UP @ rig_z.bones[0].offset, atol=1e-12)  # the root turns
    assert [(r.clip, r.joint, r.keys, r.interp) for r in ry.joints] == [(r.clip, r.joint, r.keys, r.interp)
                                                                       for r in rz.joints]
    np.testing.assert_allclose([r.lost_deg for r in ry.joints], [r.lost_deg for r in rz.joints], atol=1e-9)
    assert max(r.lost_deg for r in ry.joints) > 5  # off-axis: the swing is measured in the bone's frame
    moving = []
    for show_y, show_z in zip(shows_y, shows_z, strict=True):
        ticks = np.arange(int(show_y.duration * 100) + 1) / 100
        a_y, a_z = show_y.sample(ticks), show_z.sample(ticks)
        np.testing.assert_allclose(np.degrees(a_y), np.degrees(a_z), atol=1e-9)
        moving.append((np.degrees(np.abs(a_y)).max(axis=0) > 5).tolist())
        np.testing.assert_allclose(np.linalg.inv(R_UP) @ rig_y.forward(a_y), rig_z.forward(a_z), atol=1e-9)
    assert moving == [[True, True], [False, True]]  # base and elbow, then the elbow alone
    base = rig_y.forward(shows_y[0].sample(TIMES))  # the root follows the turned hierarchy: about 35 deg about y
    q = Slerp([0.0, 1.5], Rotation.from_quat([root_q.as_quat(), turned]))(TIMES)
    swing = Rotation.from_matrix((R_UP[:3, :3] @ q.as_matrix()).transpose(0, 2, 1) @ base[:, 0, :3, :3]).magnitude()
    assert np.degrees(swing).max() < 10.5  # only the 10 deg about x, which the base's hinge cannot do, is lost


def test_off_axis_reports_the_lost_angle(tmp_path, capsys):
    """Rest -> Rot(x, 30) · Rot(z, 40), slerped: the hinge keeps the 40 deg twist about z and loses 30 deg
    at the end (the swing of a slerp from rest grows along the way, so its end is the largest)."""
    off_axis = (REST_ARM * Rotation.from_euler("xz", [30, 40], degrees=True)).as_quat()
    clip = {"name": "reach", "channels": [(ARM, "rotation", "LINEAR", [0.0, 1.0], [REST_ARM.as_quat(), off_axis])]}
    result, _ = _import(tmp_path, animations=[clip])
    report, = result.joints
    assert report.lost_deg == pytest.approx(30.0, abs=1e-4) and report.lost_at_s == pytest.approx(1.0)
    assert not report.from_clip  # the twist of that slerp is not linear in time
    assert report.turns_about is not None
    show = load_show(result.show_paths[0], rig=load_rig(result.rig_path))
    assert math.degrees(show.sample([1.0])[0, 0]) == pytest.approx(40.0, abs=1e-4)
    line = report.describe(100, 0.25)
    assert "lost up to 30.00 deg off-axis (at 1.00 s)" in line


def test_range_given_is_kept_and_the_show_clamped(tmp_path):
    result, _ = _import(tmp_path, mapping=MAPPING.replace("[-90, 90]", "[-20, 20]"),
                        animations=[_clip("LINEAR")])
    rig = load_rig(result.rig_path)
    assert np.degrees([rig.lower[0], rig.upper[0]]).tolist() == pytest.approx([-20, 20])
    warning, = [w for w in result.warnings if "beyond its range_deg" in w]
    assert "servos.yaml joints.arm" in warning and "40.11 deg at 0.50 s" in warning
    show = load_show(result.show_paths[0], rig=rig)  # loads: every key inside the range
    ticks = np.arange(151) / 100.0
    expected = np.clip(np.interp(ticks, TIMES, np.degrees(THETA)), -20, 20)
    assert np.max(np.abs(np.degrees(show.sample(ticks)[:, 0]) - expected)) <= 0.25
    assert result.joints[0].clamped_deg == pytest.approx(math.degrees(0.7) - 20, abs=1e-3)


def test_range_proposed_from_the_clips_when_the_mapping_has_none(tmp_path):
    mapping = MAPPING.replace("    range_deg: [-90, 90]\n", "")
    result, _ = _import(tmp_path, mapping=mapping, animations=[_clip("LINEAR")])
    assert result.proposed_ranges == {"elbow": (-18.0, 41.0)}  # -17.19 .. 40.11 deg, rounded out
    rig = load_rig(result.rig_path)
    assert np.degrees([rig.lower[0], rig.upper[0]]).tolist() == pytest.approx([-18, 41])
    assert "range_deg proposed" in result.rig_path.read_text()


def test_range_proposed_is_cut_to_the_servo_travel(tmp_path):
    """zero_ticks 3800 of 4095 leaves (4095 - 3800) / (4096 / 360) = 25.9 deg above zero: the clip's 40.1 is cut."""
    mapping = MAPPING.replace("    range_deg: [-90, 90]\n", "").replace("model: XM430-W350}", "model: XM430-W350, "
                                                                          "zero_ticks: 3800}")
    result, _ = _import(tmp_path, mapping=mapping, animations=[_clip("LINEAR")])
    assert result.proposed_ranges == {"elbow": (-18.0, 25.0)}
    assert any("beyond servo 1's travel" in w and "joints.arm" in w for w in result.warnings)
    show = load_show(result.show_paths[0], rig=load_rig(result.rig_path))
    assert np.degrees(show.sample(np.arange(151) / 100.0)).max() == pytest.approx(25.0)


def test_range_needed_without_clips(tmp_path):
    path, *_ = _model(tmp_path)
    (tmp_path / "servos.yaml").write_text(MAPPING.replace("    range_deg: [-90, 90]\n", ""))
    _one_line_error(lambda: import_gltf(path, tmp_path / "servos.yaml", tmp_path),
                    "servos.yaml", "joints.arm.range_deg", "no")


def test_motion_the_rig_cannot_follow_is_reported(tmp_path):
    root_q = Rotation.from_quat(POSES["exact"]["root_q"])
    turned = (root_q * Rotation.from_rotvec([0.2, 0, 0])).as_quat()
    clip = _clip("LINEAR", [(ARM, "translation", "LINEAR", [0.0, 1.0], [POSES["exact"]["child_t"],
                                                                          [1.1, 0.0625, -0.03125]]),
                            (ROOT, "scale", "STEP", [0.0, 1.0], [[1, 1, 1], [1, 1, 1.5]]),
                            (ROOT, "rotation", "LINEAR", [0.0, 1.0], [root_q.as_quat(), turned])])
    result, _ = _import(tmp_path, animations=[clip])
    text = "\n".join(result.warnings)
    assert "the translation of arm changes by up to 0.1 m" in text
    assert "the scale of root changes by up to 0.5" in text
    assert "bones root (11.5 deg) turn but are not in servos.yaml" in text


def test_clips_become_one_show_each_and_play(tmp_path, capsys):
    import argparse

    from controller.cli import main
    from controller.cli.import_gltf import add_import_parser

    path, *_ = _model(tmp_path, animations=[_clip("STEP"), _clip("CUBICSPLINE"), {"name": "still", "channels": [
        (BODY, "translation", "LINEAR", [0.0, 1.0], [[0, 0, 0], [1, 0, 0]])]}])
    (tmp_path / "servos.yaml").write_text(MAPPING)
    parser = argparse.ArgumentParser()
    add_import_parser(parser.add_subparsers())
    args = parser.parse_args(["import", str(path), "--map", str(tmp_path / "servos.yaml"), "--out", str(tmp_path),
                              "--tolerance-deg", "0.5"])
    assert args.func(args) == 0
    out, err = capsys.readouterr()
    assert "clip 'swing_step': elbow: 4 step keys, the clip's own" in out
    assert "clip 'swing_cubicspline': elbow:" in out and "within 0.5 deg" in out
    assert "clip 'still' moves no mapped joint" in err
    shows = sorted(tmp_path.glob("*.show.yaml"))
    assert [s.name for s in shows] == ["puppet.swing_cubicspline.show.yaml", "puppet.swing_step.show.yaml"]
    assert main(["play", str(shows[1]), "--backend", "dry", "--fast", "--quiet"]) == 0


@pytest.mark.parametrize("break_it, needles", [
    (lambda c: c["channels"][0].__setitem__(3, [0.0, 1.0, 1.0, 2.0]), ("samplers[0].input", "increase strictly")),
    (lambda c: c["channels"][0].__setitem__(4, _about_z(THETA)[:3]), ("samplers[0].output", "3 values for 4")),
    (lambda c: c["channels"][0].__setitem__(0, 9), ("channels[0].target.node", "9 is not a node")),
    (lambda c: c["channels"][0].__setitem__(2, "SMOOTH"), ("samplers[0].interpolation", "'SMOOTH'")),
])
def test_bad_animations_are_one_line_errors(tmp_path, break_it, needles):
    clip = _clip("LINEAR")
    clip["channels"] = [list(clip["channels"][0])]
    break_it(clip)
    path, *_ = _model(tmp_path, animations=[clip])
    _one_line_error(lambda: import_gltf(path, None, tmp_path), "puppet.glb", "animations[0]", *needles)


def test_bad_tolerance(tmp_path):
    path, *_ = _model(tmp_path)
    _one_line_error(lambda: import_gltf(path, None, tmp_path, tolerance_deg=0.0), "--tolerance-deg")


# --------------------------------------------------------------------------- bone frames along the bones


#: The Blender-like armature's clip: each mapped joint turned about a positive local axis of its own by
#: theta(t) (K,) rad; the sign its show angle must have: +1 where that is the mapped axis, -1 where the
#: mapping names its opposite (nod: [0, 0, -1]; wag: -y). (joint node, rig joint, local axis, scale, sign)
CHAIN_CLIP = (("hips", "turn", (0, 1, 0), 1.0, 1.0), ("spine", "waist", (1, 0, 0), 0.8, 1.0),
              ("neck", "nod", (0, 0, 1), -0.6, -1.0), ("forearm_L", "elbow", (0, 0, 1), 1.2, 1.0),
              ("tail", "wag", (0, 1, 0), 0.5, -1.0))


def _chain_channel(name, axis, theta):
    """A LINEAR rotation channel turning CHAIN joint `name` about its local `axis` by `theta` (K,) at TIMES."""
    node = CHAIN_NAMES.index(name)
    rest = Rotation.from_quat(CHAIN[node][3])
    values = (rest * Rotation.from_rotvec(np.outer(theta, axis))).as_quat()
    return (node, "rotation", "LINEAR", TIMES, values)


def test_blender_chain_angles_origins_and_tips_follow_the_hierarchy(tmp_path):
    """The Blender-like armature (bones along their local +y, the tail along -z), animated: the shows'
    angles are the clip's turns about the mapped glTF-local axes, sign included (a mapped -z turns the
    sign of a turn about +z); the rig's bone origins and tips (Rig.tips) land on the joints' and their
    children's world positions, and its frames are the joints' relabelled, at rest and at the key times,
    against the node hierarchy walked here (test_gltf_import._chain_world)."""
    thetas = {j: s * THETA for _, j, _, s, _ in CHAIN_CLIP}
    clip = {"name": "dance", "channels": [_chain_channel(n, a, thetas[j]) for n, j, a, _, _ in CHAIN_CLIP]}
    result = _chain_import(tmp_path, [clip])
    assert not result.warnings, result.warnings
    assert all(r.from_clip and r.lost_deg < 1e-4 for r in result.joints)  # LINEAR about the axis: exact
    rig = load_rig(result.rig_path)
    show = load_show(result.show_paths[0], rig=rig)
    angles = show.sample(TIMES)
    for _, joint, _, _, sign in CHAIN_CLIP:
        np.testing.assert_allclose(angles[:, rig.joint_names.index(joint)], sign * thetas[joint], atol=1e-6)
    index = {n: i for i, n in enumerate(CHAIN_NAMES)}
    fk = rig.forward(angles)
    tips = rig.tips(fk)
    for k in range(len(TIMES)):  # the rest pose is TIMES[0] (theta 0)
        world = _chain_world({n: (a, thetas[j][k]) for n, j, a, _, _ in CHAIN_CLIP})
        np.testing.assert_allclose(fk[k, :, :3, 3], world[:, :3, 3], atol=1e-6)  # float32 keys
        np.testing.assert_allclose(fk[k, :, :3, :3], world[:, :3, :3] @ np.array([CHAIN_AXES[n] for n in CHAIN_NAMES]),
                                   atol=1e-6)
        for bone, child in CHAIN_TIPS.items():
            np.testing.assert_allclose(tips[k, index[bone]], world[index[child], :3, 3], atol=1e-6)


def test_blender_chain_off_axis_hint_names_the_gltf_axis(tmp_path):
    """The waist (spine, mapped `x`) twisted 40 deg about the bone, its local +y: all of it is lost, and
    the hint names the axis in the mapping's words, `y` (not the bone frame's `tangent`)."""
    twist = np.radians([0.0, 40.0, 40.0, 40.0])
    result = _chain_import(tmp_path, [{"name": "twist", "channels": [_chain_channel("spine", (0, 1, 0), twist)]}])
    report, = [r for r in result.joints if r.joint == "waist"]
    assert report.lost_deg == pytest.approx(40.0, abs=1e-4) and report.turns_about == "y"
    assert "the clip turns it mostly about y" in report.describe(100, 0.25)
    assert report.keys == 0 and not result.show_paths  # no angle about x: the waist holds rest
