"""sim/mujoco_motion.py: emulated servos moved by MuJoCo; the mock backend with physics against the sim backend.

Also the shell skin that sim/model.py adds (``shell=``), kept here with the rest of this change.
"""

import copy
import math
import pickle
import time

import numpy as np
import pytest

from controller.dynamixel.tables import CURRENT_UNIT_MA, Item
from controller.clock import MonotonicClock, SimulatedClock
from controller.player import Player, PlayOptions
from controller.dynamixel.servo_map import ServoMap
from controller.show import load_show
from kinematics import load_rig, rig_from_dict
from kinematics.config import load_yaml
from sim.backend import SimBackend
from sim.mock_backend import MockBackend
from sim.model import SHELL_SKIN, TIMESTEP_S, build_model, to_mjcf
from sim.mujoco_motion import (LOAD_AT_STALL, MAX_CATCH_UP_S, STALL_CURRENT_A, MujocoMotion, MujocoServos,
                               current_per_nm)
from sim.servo_emulator import bank_from_models
from tests.kinematics.rigs import CONFIGS, random_rig_dict

mujoco = pytest.importorskip("mujoco")

ARM3 = CONFIGS / "rigs" / "arm3.yaml"
HERO = CONFIGS / "rigs" / "hero.yaml"
WAVE = CONFIGS / "shows" / "wave.yaml"
SHOULDER, ELBOW, WRIST = 0, 1, 2
STEP_S = 1e-3  # the virtual bus's motion step


@pytest.fixture(scope="module")
def arm3():
    return load_rig(ARM3)


def arm3_variant(shoulder_model=None, upper_arm_kg=None, direction=1):
    """arm3 with the shoulder's range widened to ±135° (horizontal is not a limit), optionally another
    shoulder servo, a heavier upper arm, or a reversed shoulder servo."""
    data = copy.deepcopy(load_yaml(ARM3))
    shoulder = data["bones"][1]
    shoulder["joint"]["range_deg"] = [-135, 135]
    shoulder["joint"]["servo"]["direction"] = direction
    if shoulder_model is not None:
        shoulder["joint"]["servo"]["model"] = shoulder_model
    if upper_arm_kg is not None:
        shoulder["mass_kg"] = upper_arm_kg
    return rig_from_dict(data, "arm3_variant.yaml")


def bank_for(rig, angles=None):
    """The rig's servos in this process, moved by MujocoServos, torque off, at `angles` (default rest)."""
    servo_map = ServoMap.from_rig(rig)
    ticks = servo_map.zero_ticks + servo_map.ticks_per_rad * (0.0 if angles is None else np.asarray(angles))
    bank = bank_from_models({j.servo.id: j.servo.model.name for j in rig.joints},
                            {j.servo.id: float(t) for j, t in zip(rig.joints, ticks)})
    bank.motion = MujocoMotion(rig)(bank)
    return bank


def run_bank(bank, seconds):
    for _ in range(round(seconds / STEP_S)):
        bank.step(STEP_S)


def present_deg(rig, bank, j):
    servo = bank.servo(rig.joints[j].servo.id)
    ticks = np.full(rig.n_joints, float(servo.read(Item.PRESENT_POSITION)))
    return math.degrees(ServoMap.from_rig(rig).to_angles(ticks)[j])


# --- the factory and the step ------------------------------------------------------------------

def test_the_factory_pickles_with_a_rig_or_its_path(arm3):
    for source in (arm3, ARM3, str(ARM3)):
        factory = pickle.loads(pickle.dumps(MujocoMotion(source)))
        assert factory.rig.joint_names == arm3.joint_names
    bank = bank_for(arm3)
    motion = bank.motion
    assert isinstance(motion, MujocoServos)
    assert motion.model.nu == arm3.n_joints and motion.model.nskin == 0  # no visual shell in the emulator
    assert [s.id for s in motion.servos] == [j.servo.id for j in arm3.joints]


def test_whole_physics_steps_with_the_remainder_carried_and_stalls_capped(arm3):
    bank = bank_for(arm3)
    motion = bank.motion
    for _ in range(7):
        bank.step(0.0007)  # 4.9 ms: two 2 ms steps, 0.9 ms carried
    assert motion.steps == 2 and motion.data.time == pytest.approx(2 * TIMESTEP_S)
    bank.step(0.0011)  # 0.9 + 1.1 = one more step, nothing left over
    assert motion.steps == 3
    bank.step(1.0)  # a 1 s stall: at most MAX_CATCH_UP_S is made up
    assert motion.steps == 3 + round(MAX_CATCH_UP_S / TIMESTEP_S)
    assert motion.dropped_s == pytest.approx(1.0 - MAX_CATCH_UP_S, abs=TIMESTEP_S)


def test_current_counts_per_nm_follow_each_models_unit():
    xl430 = arm3_variant()
    np.testing.assert_allclose(current_per_nm(xl430)[SHOULDER], LOAD_AT_STALL / 1.5)  # 0.1 % of 1.5 N·m
    assert LOAD_AT_STALL == 1000
    xm = arm3_variant("XM430-W350", direction=-1)
    stall_counts = STALL_CURRENT_A["XM430-W350"] * 1000 / CURRENT_UNIT_MA["XM430-W350"]  # 2.3 A / 2.69 mA = 855
    np.testing.assert_allclose(current_per_nm(xm)[SHOULDER], -stall_counts / 4.1)  # reversed servo, reversed sign


def test_the_profile_velocity_limits_the_joint_as_on_a_dynamixel(arm3):
    bank = bank_for(arm3)
    wrist = bank.servo(arm3.joints[WRIST].servo.id)
    wrist.write(Item.PROFILE_VELOCITY, 20)  # 20 × 0.229 rev/min = 27.5 °/s
    wrist.write(Item.PROFILE_ACCELERATION, 0)
    wrist.write(Item.TORQUE_ENABLE, 1)
    goal = ServoMap.from_rig(arm3).to_ticks([0.0, 0.0, math.radians(60)])[WRIST]
    wrist.write(Item.GOAL_POSITION, int(goal))
    run_bank(bank, 1.0)
    assert present_deg(arm3, bank, WRIST) == pytest.approx(27.5, abs=2.5)  # the profile, plus a short lag
    assert wrist.read(Item.PRESENT_VELOCITY) == pytest.approx(20, abs=2)
    run_bank(bank, 1.6)
    assert present_deg(arm3, bank, WRIST) == pytest.approx(60, abs=0.5)
    assert wrist.read(Item.PRESENT_VELOCITY) == 0 and wrist.read(Item.MOVING) == 0


def test_a_hand_on_the_horn_moves_the_joint_and_a_homing_offset_only_the_reading(arm3):
    bank = bank_for(arm3)
    wrist = bank.servo(arm3.joints[WRIST].servo.id)
    run_bank(bank, 0.01)
    bank.set_present_position_ticks(wrist.id, 2548)  # turned by hand, torque off
    run_bank(bank, 0.2)
    assert wrist.read(Item.PRESENT_POSITION) == 2548  # the twist has no gravity load: it stays
    q = bank.motion.data.qpos[bank.motion.model.jnt_qposadr[bank.motion.model.joint("wrist").id]]
    assert q == pytest.approx(500 * 2 * math.pi / 4096, abs=1e-3)
    wrist.write(Item.HOMING_OFFSET, 100)
    run_bank(bank, 0.2)
    assert wrist.read(Item.PRESENT_POSITION) == 2648
    assert bank.motion.data.qpos[bank.motion._qpos_adr[WRIST]] == pytest.approx(q, abs=1e-3)


def test_stall_current_of_a_current_sensing_servo_in_process():
    """A 5 kg upper arm held horizontal on an XM430-W350 (4.1 N·m): beyond stall, it reads 2.3 A."""
    rig = arm3_variant("XM430-W350", upper_arm_kg=5.0)
    bank = bank_for(rig, [math.radians(90), 0.0, 0.0])
    for s in bank.servos:
        s.write(Item.TORQUE_ENABLE, 1)
    run_bank(bank, 1.5)
    shoulder = bank.servo(rig.joints[SHOULDER].servo.id)
    stall_counts = 2.3 * 1000 / 2.69
    assert shoulder.read(Item.PRESENT_CURRENT) == pytest.approx(-stall_counts, rel=0.01)
    assert present_deg(rig, bank, SHOULDER) > 110  # sagged well past the goal


# --- the mock backend ---------------------------------------------------------------------------

def test_mock_backend_picks_physics_unless_told(arm3):
    assert isinstance(MockBackend(arm3).motion, MujocoMotion)
    assert MockBackend(arm3, physics=False).motion is None  # the emulator's ProfileMotion
    assert MockBackend(arm3, motion=MujocoMotion(ARM3)).motion.rig.path == ARM3.resolve()


def test_torque_off_drops_a_raised_arm_on_the_mock_backend(arm3):
    start = [math.radians(60), 0.0, 0.0]
    ticks = ServoMap.from_rig(arm3).to_ticks(start)
    with MockBackend(arm3, positions_ticks={j.servo.id: float(t) for j, t in zip(arm3.joints, ticks)}) as mock:
        time.sleep(0.5)
        held = mock.read_state().position
        # torque on at the start pose: a P servo's gravity droop, as the sim backend's 64.5°
        assert math.degrees(held[SHOULDER]) == pytest.approx(64.5, abs=2.0)
        mock.relax()
        time.sleep(1.0)
        fallen = mock.read_state().position
        assert fallen[SHOULDER] > arm3.upper[SHOULDER] - math.radians(2)  # fell to the 90° stop
        assert fallen[ELBOW] > math.radians(30)  # the forearm folded down too
        assert mock.bus.servo(1).read(Item.PRESENT_LOAD) == 0  # no torque, no load
        mock.hold()
        time.sleep(0.5)
        np.testing.assert_allclose(mock.read_state().position, fallen, atol=math.radians(6))  # held where it lay


def test_a_payload_beyond_stall_saturates_on_the_mock_backend_as_in_the_sim():
    """A 1.2 kg upper arm held horizontal on the XL430 (1.5 N·m): it sags until gravity is down to stall
    torque, Present Load at -100 %; the same angle as the sim backend's."""
    rig = arm3_variant(upper_arm_kg=1.2)
    start = [math.radians(90), 0.0, 0.0]
    with SimBackend(rig, start=start) as sim:
        sim.advance(1.5)
        sim_deg = math.degrees(sim.read_state().position[SHOULDER])
    ticks = ServoMap.from_rig(rig).to_ticks(start)
    with MockBackend(rig, positions_ticks={j.servo.id: float(t) for j, t in zip(rig.joints, ticks)}) as mock:
        time.sleep(1.5)
        mock_deg = math.degrees(mock.read_state().position[SHOULDER])
        load = mock.bus.servo(1).read(Item.PRESENT_LOAD)
    assert sim_deg - 90 > 20  # 34°
    assert mock_deg == pytest.approx(sim_deg, abs=1.5)
    assert load <= -0.97 * LOAD_AT_STALL  # saturated: -1000 at stall


# --- a show through the real dynamixel backend against the sim backend ------------------------------

END_S = 4.5
LIFT = slice(1, 151)     # show 0..1.5 s: shoulder 0 -> 35°, elbow 0 -> 95° (after the one soft-start tick)
HOLD = slice(251, 451)   # show 2.5..4.5 s: shoulder and elbow held up, the wrist waving


def recording(base):
    class Recording(base):
        """Goals sent (T, J) and present angles read (T, J), tick by tick, degrees."""

        def open(self):
            self.goals, self.present = [], []
            super().open()

        def read_state(self):
            state = super().read_state()
            self.present.append(np.degrees(state.position))
            return state

        def write_goals(self, angles):
            self.goals.append(np.degrees(angles))
            super().write_goals(angles)
    return Recording


def tracking(backend, clock):
    """Play the wave to END_S; the tracking error (T - 1, J) degrees: goal of tick i - present at tick i + 1."""
    show = load_show(WAVE)
    report = Player(show, backend, clock=clock, options=PlayOptions(end_s=END_S)).run()
    assert report.exit_code == 0 and report.soft_start_ticks == 1 and report.skipped_ticks == 0
    goals, present = np.array(backend.goals), np.array(backend.present)[1:]  # [0]: the read before the start
    return goals[:-1] - present[1:], present


def rms(e):
    return np.sqrt(np.mean(e ** 2, axis=0))


def test_a_show_through_the_bus_lags_and_sags_like_the_sim(arm3):
    """Measured (MuJoCo 4.0.1, this machine), degrees, shoulder / elbow:
    sim: lift RMS error 2.10 / 1.75, held sag 3.6 / 1.1 (the goal above the present angle);
    mock (the dynamixel backend's configuration: Profile Acceleration 0, so each goal is a step, as the
    sim's ctrl): 2.07 / 1.95, the same sag, present angles within 0.2 / 0.5 of the sim's (the wrist,
    waving at 220 deg/s, within 1.5: a tick of bus delay).
    Regression (this change): with Profile Acceleration 1.25 x the rig's, as the backend first wrote it,
    the elbow lagged RMS 4.6, peak 7.6 and the wrist 12.8: a velocity-based profile plans to stop at
    each streamed goal, so a goal ramp at v lags by v^2 / 2a."""
    e_sim, p_sim = tracking(recording(SimBackend)(arm3), SimulatedClock())
    e_mock, p_mock = tracking(recording(MockBackend)(arm3), MonotonicClock())

    # The sim itself: plausible lag and gravity sag of P-only position servos.
    assert 1.0 < rms(e_sim[LIFT])[SHOULDER] < 4.0 and 1.0 < rms(e_sim[LIFT])[ELBOW] < 4.0
    sag_sim = np.median(e_sim[HOLD], axis=0)
    assert -6.0 < sag_sim[SHOULDER] < -2.0 and -2.0 < sag_sim[ELBOW] < -0.5  # the arm sags forward, past the goal

    # The same physics through the bus: the same lag and sag, the same present angles within a tick.
    np.testing.assert_allclose(rms(e_mock[LIFT])[:WRIST], rms(e_sim[LIFT])[:WRIST], atol=0.5)
    np.testing.assert_allclose(np.median(e_mock[HOLD], axis=0)[:WRIST], sag_sim[:WRIST], atol=0.3)
    n = min(len(p_sim), len(p_mock))
    diff = np.abs(p_mock[:n] - p_sim[:n]).max(axis=0)
    assert diff[SHOULDER] < 1.0 and diff[ELBOW] < 1.5 and diff[WRIST] < 4.0


# --- sim/model.py: the shell as a visual skin -------------------------------------------------------

def test_the_shell_skin_is_the_previews_linear_blend_skinning():
    from skin_preview import skin
    from skin_preview.shell import shell_for

    rig = load_rig(HERO)
    shell = shell_for(rig)
    model, plain = build_model(rig, shell), build_model(rig)
    assert (model.nbody, model.njnt, model.nu, model.nq) == (plain.nbody, plain.njnt, plain.nu, plain.nq)
    np.testing.assert_array_equal(model.body_mass, plain.body_mass)  # a skin has no mass
    assert plain.nskin == 0 and model.nskin == 1 and model.skin(SHELL_SKIN).id == 0
    assert model.nskinvert == shell.n_vertices and model.nskinface == len(shell.faces)

    data = mujoco.MjData(model)
    angles = np.random.default_rng(5).uniform(rig.lower, rig.upper)
    for joint in rig.joints:
        data.qpos[model.jnt_qposadr[model.joint(joint.name).id]] = angles[joint.index]
    mujoco.mj_forward(model, data)
    scene = mujoco.MjvScene(model, maxgeom=1000)
    mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), mujoco.MjvPerturb(), mujoco.MjvCamera(),
                           mujoco.mjtCatBit.mjCAT_ALL, scene)
    skinned = np.array(scene.skinvert).reshape(-1, 3)
    expected = skin(shell.vertices, shell.bone_indices, shell.bone_weights, rig.rest(), rig.forward(angles), "lbs")
    np.testing.assert_allclose(skinned, expected, atol=1e-5)  # float32 in MuJoCo


def test_no_shell_no_skin_and_the_export_carries_it(arm3):
    rng = np.random.default_rng(2)
    bare = rig_from_dict(random_rig_dict(rng), "random.yaml")
    assert bare.shell is None and build_model(bare).nskin == 0
    from skin_preview.shell import shell_for

    xml = to_mjcf(arm3, shell_for(arm3))
    assert f'<skin name="{SHELL_SKIN}"' in xml
    assert mujoco.MjModel.from_xml_string(xml).nskin == 1
    assert "<skin" not in to_mjcf(arm3)
