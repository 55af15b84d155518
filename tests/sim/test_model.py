"""sim/model.py: the MuJoCo model's frames are the rig's FK, its masses and servos are as documented."""

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from kinematics import ConfigError, load_rig, rig_from_dict
from kinematics.servos import SERVO_MODELS
from controller.cli import main as puppetrig
from skin_preview.shell import shell_for
from sim.model import (DEFAULT_DENSITY_KG_M3, MIN_RADIUS_M, TIMESTEP_S, bone_mass, bone_radius, build_model,
                       build_spec, ensure_headless_gl, servo_params, to_mjcf)
from tests.kinematics.rigs import CONFIGS, random_rig_dict

mujoco = pytest.importorskip("mujoco")

EXAMPLE_RIGS = sorted(p.stem for p in (CONFIGS / "rigs").glob("*.yaml"))
ROOT = Path(__file__).resolve().parents[2]

#: FK through MuJoCo and through `Rig.forward` agree to rounding (a few 1e-16 on these rigs).
FK_TOLERANCE = 1e-9


def mujoco_frames(rig, model, angles):
    """Body positions (B, 3), rotation matrices (B, 3, 3), quaternions (B, 4) wxyz in rig bone order."""
    data = mujoco.MjData(model)
    for joint in rig.joints:
        data.qpos[model.jnt_qposadr[model.joint(joint.name).id]] = angles[joint.index]
    mujoco.mj_kinematics(model, data)
    ids = [model.body(name).id for name in rig.bone_names]
    return data.xpos[ids].copy(), data.xmat[ids].reshape(-1, 3, 3).copy(), data.xquat[ids].copy()


def assert_fk_matches(rig, model, angles):
    world = rig.forward(angles)
    xpos, xmat, xquat = mujoco_frames(rig, model, angles)
    np.testing.assert_allclose(xpos, world[:, :3, 3], rtol=0, atol=FK_TOLERANCE)
    np.testing.assert_allclose(xmat, world[:, :3, :3], rtol=0, atol=FK_TOLERANCE)
    # An independent route to the quaternion: SciPy (x, y, z, w) -> (w, x, y, z), equal up to sign.
    fk_quat = np.roll(Rotation.from_matrix(world[:, :3, :3]).as_quat(), 1, axis=-1)
    sign = np.sign(np.sum(fk_quat * xquat, axis=-1, keepdims=True))
    np.testing.assert_allclose(xquat, sign * fk_quat, rtol=0, atol=FK_TOLERANCE)


@pytest.mark.parametrize("name", EXAMPLE_RIGS)
def test_body_frames_are_rig_fk_for_random_angles(name):
    rig = load_rig(CONFIGS / "rigs" / f"{name}.yaml")
    model = build_model(rig)
    assert (model.nbody - 1, model.njnt, model.nu) == (rig.n_bones, rig.n_joints, rig.n_joints)
    rng = np.random.default_rng(1)
    assert_fk_matches(rig, model, np.zeros(rig.n_joints))
    for _ in range(20):
        assert_fk_matches(rig, model, rng.uniform(rig.lower, rig.upper))


def test_random_rigs_build_and_match_fk():
    rng = np.random.default_rng(7)
    for _ in range(40):
        rig = rig_from_dict(random_rig_dict(rng), "random.yaml")
        model = build_model(rig)
        assert sorted(model.body(i + 1).name for i in range(rig.n_bones)) == sorted(rig.bone_names)
        for bone in rig.bones:  # bodies are added parents first, whatever the file order
            parent = model.body_parentid[model.body(bone.name).id]
            assert model.body(parent).name == (rig.bones[bone.parent].name if bone.parent >= 0 else "world")
        assert [model.actuator(i).name for i in range(model.nu)] == list(rig.joint_names)
        assert model.nu == model.njnt == rig.n_joints
        assert_fk_matches(rig, model, rng.uniform(rig.lower, rig.upper))


def test_joints_actuators_and_options():
    rig = load_rig(CONFIGS / "rigs" / "hero.yaml")
    model = build_model(rig)
    assert model.opt.timestep == TIMESTEP_S <= 0.002
    np.testing.assert_array_equal(model.opt.gravity, [0.0, 0.0, -9.81])
    assert model.nq == model.nv == rig.n_joints  # hinges only: the root is fixed, no free joint
    for joint in rig.joints:
        jid = model.joint(joint.name).id
        assert model.jnt_type[jid] == mujoco.mjtJoint.mjJNT_HINGE and model.jnt_limited[jid]
        np.testing.assert_allclose(model.jnt_range[jid], [joint.lower, joint.upper])
        np.testing.assert_allclose(model.jnt_pos[jid], 0.0)
        np.testing.assert_allclose(model.jnt_axis[jid], joint.axis, atol=1e-12)
        assert model.body(model.jnt_bodyid[jid]).name == rig.bones[joint.bone].name
        act = model.actuator(joint.name)
        params = servo_params(joint.servo.model, joint.servo.gear_ratio)
        assert act.trnid[0] == jid
        np.testing.assert_allclose(act.ctrlrange, [joint.lower, joint.upper])
        np.testing.assert_allclose(act.forcerange, [-joint.servo.model.stall_torque_nm,
                                                    joint.servo.model.stall_torque_nm])
        np.testing.assert_allclose([act.gainprm[0], act.biasprm[1]], [params.kp, -params.kp])
        dof = model.jnt_dofadr[jid]
        np.testing.assert_allclose([model.dof_damping[dof], model.dof_armature[dof], model.dof_frictionloss[dof]],
                                   [params.damping, params.armature, params.frictionloss])


def test_servo_params_scale_from_menagerie_op3():
    ref = servo_params(SERVO_MODELS["XM430-W350"])
    assert (ref.kp, ref.damping, ref.armature, ref.frictionloss) == pytest.approx((21.1, 1.084, 0.045, 0.03))
    assert ref.force_limit == 4.1
    for model in SERVO_MODELS.values():
        p = servo_params(model)
        s = model.stall_torque_nm / 4.1
        assert p.kp == pytest.approx(21.1 * s) and p.frictionloss == pytest.approx(0.03 * s)
        # damping is the torque-speed slope: at stall torque every model tops out at the same fraction
        # (4.1 / 1.084 / 4.82 rad/s = 0.785) of its datasheet no-load speed.
        assert p.force_limit / p.damping == pytest.approx(0.785 * model.no_load_speed_rad_s, rel=1e-3)
        assert p.armature / p.damping == pytest.approx(0.045 / 1.084)
    geared = servo_params(SERVO_MODELS["XL430-W250"], gear_ratio=2.0)
    base = servo_params(SERVO_MODELS["XL430-W250"])
    assert (geared.kp, geared.damping, geared.armature) == pytest.approx((4 * base.kp, 4 * base.damping,
                                                                         4 * base.armature))
    assert (geared.force_limit, geared.frictionloss) == pytest.approx((2 * base.force_limit, 2 * base.frictionloss))


def test_masses_bone_plus_servo():
    rig = load_rig(CONFIGS / "rigs" / "hero.yaml")
    model = build_model(rig)
    for bone in rig.bones:
        servo = rig.joints[bone.joint].servo.model.mass_kg if bone.joint >= 0 else 0.0
        expected = (bone.mass_kg if bone.mass_kg is not None else bone_mass(bone.length)) + servo
        assert model.body(bone.name).mass[0] == pytest.approx(expected)
    # Defaults: a solid capsule of printed PLA / foam; a zero-length bone is a small sphere.
    r = bone_radius(0.2)
    assert r == pytest.approx(0.024)
    assert bone_mass(0.2) == pytest.approx((math.pi * r * r * 0.2 + 4 / 3 * math.pi * r ** 3) * DEFAULT_DENSITY_KG_M3)
    assert bone_mass(0.0) == pytest.approx(4 / 3 * math.pi * MIN_RADIUS_M ** 3 * DEFAULT_DENSITY_KG_M3)
    assert bone_mass(0.2, 1.5) == 1.5


def test_bone_named_world_is_one_line_config_error():
    rig = rig_from_dict({"name": "x", "bones": [{"name": "world", "length": 0.1}]}, "puppet.yaml")
    with pytest.raises(ConfigError) as err:
        build_model(rig)
    assert err.value.problems == ["puppet.yaml: bones[0].name: 'world' is MuJoCo's name for the world body; "
                                  "rename the bone"]


def test_compile_errors_name_the_bone_and_rig_file():
    # MuJoCo quotes an element's `info` in its compile errors; break a body to see it.
    rig = load_rig(CONFIGS / "rigs" / "arm3.yaml")
    spec = build_spec(rig)
    for geom in spec.geoms:
        geom.mass = 0.0
    with pytest.raises(ValueError, match=r"bone 'upper_arm' \(bones\[1\]\) of rig .*arm3\.yaml"):
        spec.compile()


def test_ensure_headless_gl(monkeypatch):
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("DISPLAY", raising=False)
    ensure_headless_gl()
    assert sys.modules["os"].environ["MUJOCO_GL"] == "egl"
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    ensure_headless_gl()
    assert sys.modules["os"].environ["MUJOCO_GL"] == "osmesa"
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setenv("DISPLAY", ":0")
    ensure_headless_gl()
    assert "MUJOCO_GL" not in sys.modules["os"].environ


def test_sim_modules_do_not_import_mujoco():
    code = "import sys, sim.model, sim.backend, controller.cli.sim_export; assert 'mujoco' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], cwd=ROOT, check=True)


# --- puppetrig sim export ---------------------------------------------------------------

@pytest.mark.parametrize("name", EXAMPLE_RIGS)
def test_export_round_trips(name, tmp_path):
    rig_path = CONFIGS / "rigs" / f"{name}.yaml"
    out = tmp_path / f"{name}.xml"
    assert puppetrig(["sim", "export", str(rig_path), str(out)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == [out.name]  # no temporary file left
    built = build_model(load_rig(rig_path))
    loaded = mujoco.MjModel.from_xml_string(out.read_text())
    assert (loaded.nbody, loaded.njnt, loaded.nu) == (built.nbody, built.njnt, built.nu)
    assert [loaded.joint(i).name for i in range(loaded.njnt)] == [built.joint(i).name for i in range(built.njnt)]
    np.testing.assert_allclose(loaded.jnt_range, built.jnt_range, atol=1e-5)
    np.testing.assert_allclose(loaded.body_mass, built.body_mass, rtol=1e-5)
    rig = load_rig(rig_path)
    assert out.read_text() == to_mjcf(rig, shell_for(rig) if rig.shell is not None else None)


def test_export_missing_folder_exits_2_with_one_line(tmp_path, capsys):
    out = tmp_path / "no" / "such" / "arm3.xml"
    assert puppetrig(["sim", "export", str(CONFIGS / "rigs" / "arm3.yaml"), str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "does not exist" in err[0] and str(out) in err[0]
    assert not out.parent.exists()


def test_export_bad_rig_exits_2(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text((CONFIGS / "rigs" / "arm3.yaml").read_text().replace("range_deg: [-10, 135]",
                                                                        "range_deg: [30, 10]"))
    assert puppetrig(["sim", "export", str(bad), str(tmp_path / "bad.xml")]) == 2
    assert capsys.readouterr().err.strip().splitlines() == ["bad.yaml: bones[2].joint.range_deg: min 30 is above max 10"]
    assert not (tmp_path / "bad.xml").exists()


def test_export_replaces_an_existing_file(tmp_path):
    out = tmp_path / "arm3.xml"
    out.write_text("old")
    assert puppetrig(["sim", "export", str(CONFIGS / "rigs" / "arm3.yaml"), str(out)]) == 0
    assert out.read_text().startswith("<mujoco model=\"arm3\"")
