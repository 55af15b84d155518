"""sim/mujoco_motion.py: emulated servos moved by MuJoCo; the mock backend with physics against the sim backend.

Also the shell skin that sim/model.py adds (``shell=``), kept here with the rest of this change.
"""

import copy
import math
import pickle

import numpy as np
import pytest

from controller.dynamixel.tables import CURRENT_UNIT_MA, PROFILE_ACCELERATION_UNIT_RPM2, Item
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
from tests.sim.held_motion import HeldUntilPowered, poll, settled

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


def mock_at(rig, angles):
    """The mock backend with its puppet at `angles` (rad), held there until open turns the torque on."""
    ticks = ServoMap.from_rig(rig).to_ticks(angles)
    return MockBackend(rig, motion=HeldUntilPowered(rig),
                       positions_ticks={j.servo.id: float(t) for j, t in zip(rig.joints, ticks)})


def settled_deg(mock):
    """The mock's present angles (J,) degrees once they have stopped moving (2 encoder ticks: 0.18°)."""
    return settled(lambda: np.degrees(mock.read_state().position), tol=0.2)


def sim_held_deg(rig, start, seconds=3.0):
    """The sim backend's angles (J,) degrees after `seconds` of holding `start` (rad), on the simulated clock."""
    with SimBackend(rig, start=start) as sim:
        sim.advance(seconds)
        return np.degrees(sim.read_state().position)


def test_torque_off_drops_a_raised_arm_on_the_mock_backend(arm3):
    start = [math.radians(60), 0.0, 0.0]
    sim_deg = sim_held_deg(arm3, start)
    assert sim_deg[SHOULDER] == pytest.approx(64.5, abs=1.0)  # a P servo's gravity droop, in the sim: 65.1
    with mock_at(arm3, start) as mock:
        held = settled_deg(mock)
        # torque on at the start pose: the same droop through the bus (a wrong gain or torque unit moves it)
        assert held[SHOULDER] == pytest.approx(sim_deg[SHOULDER], abs=1.0)
        mock.relax()
        # The forearm swings on, undamped, for seconds after the fall: wait for the fall, not for rest.
        fallen = poll(lambda: np.degrees(mock.read_state().position),
                      lambda deg: deg[SHOULDER] > math.degrees(arm3.upper[SHOULDER]) - 2  # fell to the 90° stop
                      and deg[ELBOW] > 30)  # the forearm folded down too
        assert mock.bus.servo(1).read(Item.PRESENT_LOAD) == 0  # no torque, no load
        mock.hold()
        # Held where it lay: torque on sets each goal to the present angle (not back to the start pose,
        # 30° and 90° away), and the joints stay within a droop of it.
        goal_ticks = [mock.bus.servo(j.servo.id).read(Item.GOAL_POSITION) for j in arm3.joints]
        goal_deg = np.degrees(ServoMap.from_rig(arm3).to_angles(np.array(goal_ticks, dtype=float)))
        np.testing.assert_allclose(goal_deg, fallen, atol=6)  # the last reading, give or take the swing since
        np.testing.assert_allclose(settled_deg(mock), goal_deg, atol=6)


def test_a_payload_beyond_stall_saturates_on_the_mock_backend_as_in_the_sim():
    """A 1.2 kg upper arm held horizontal on the XL430 (1.5 N·m): it sags until gravity is down to stall
    torque, Present Load at -100 %; the same angle as the sim backend's."""
    rig = arm3_variant(upper_arm_kg=1.2)
    start = [math.radians(90), 0.0, 0.0]
    sim_deg = sim_held_deg(rig, start)[SHOULDER]
    with mock_at(rig, start) as mock:
        mock_deg = settled_deg(mock)[SHOULDER]
        load = mock.bus.servo(1).read(Item.PRESENT_LOAD)
    assert sim_deg - 90 > 20  # 34°
    assert mock_deg == pytest.approx(sim_deg, abs=1.5)
    assert load <= -0.97 * LOAD_AT_STALL  # saturated: -1000 at stall


# --- a show through the real dynamixel backend against the sim backend ------------------------------

END_S = 4.5
DT_S = 0.01
LIFT = (0.0, 1.5)   # show seconds: shoulder 0 -> 35°, elbow 0 -> 95°
HOLD = (2.5, 4.5)   # shoulder and elbow held up, the wrist waving


def recording(base):
    class Recording(base):
        """Goals sent and present angles read, degrees, as they go (the last of each is the tick's); on
        the mock, each servo's (Profile Velocity, Profile Acceleration) as open left them."""

        def open(self):
            self.goals, self.present = [], []
            super().open()
            if hasattr(self, "bus"):
                self.profiles = {id: (self.bus.servo(id).read(Item.PROFILE_VELOCITY),
                                      self.bus.servo(id).read(Item.PROFILE_ACCELERATION)) for id in self.bus.ids}

        def read_state(self):
            state = super().read_state()
            self.present.append(np.degrees(state.position))
            return state

        def write_goals(self, angles):
            self.goals.append(np.degrees(angles))
            super().write_goals(angles)
    return Recording


def play_wave(backend, clock):
    """Play the wave to END_S: per tick played, show time (T,) s, the goal it sent (T, J) and the present
    angle it read just before (T, J), degrees; a tick skipped on a late clock is simply absent."""
    rows = []

    def on_tick(report, show_t):
        rows.append((show_t, backend.goals[-1], backend.present[-1]))

    report = Player(load_show(WAVE), backend, clock=clock, options=PlayOptions(end_s=END_S), on_tick=on_tick).run()
    assert report.exit_code == 0 and report.soft_start_ticks == 1
    t, goals, present = (np.array(x) for x in zip(*rows))
    return report, t, goals, present


def during(t, span):
    return (t > span[0] + 1e-9) & (t <= span[1] + 1e-9)


def rms(e):
    return np.sqrt(np.mean(e ** 2, axis=0))


@pytest.fixture(scope="module")
def wave_in_the_sim(arm3):
    """The sim backend's run of the wave on the simulated clock: show times, goals, present angles."""
    report, t, goals, present = play_wave(recording(SimBackend)(arm3), SimulatedClock())
    assert report.skipped_ticks == 0 and len(t) == 2 + round(END_S / DT_S)  # the soft start, 0 .. END_S
    return t, goals, present


def stream_in_process(rig, goals_deg, profile_acceleration=0):
    """The emulator's physics (`MujocoMotion`, in this process) fed `goals_deg` (T, J) one per 10 ms tick
    as the dynamixel backend streams them (position mode, Profile Acceleration 0 unless given, no speed
    cap), reading Present Position before each write: the present angles (T, J) degrees. No wall clock."""
    bank = bank_for(rig)
    servo_map = ServoMap.from_rig(rig)
    servos = [bank.servo(j.servo.id) for j in rig.joints]
    for s in servos:
        s.write(Item.PROFILE_VELOCITY, 0)
        s.write(Item.PROFILE_ACCELERATION, profile_acceleration)
        s.write(Item.TORQUE_ENABLE, 1)
    present = []
    for goal in np.radians(goals_deg):
        ticks = np.array([s.read(Item.PRESENT_POSITION) for s in servos], dtype=float)
        present.append(np.degrees(servo_map.to_angles(ticks)))
        for s, g in zip(servos, np.rint(servo_map.to_ticks(goal))):
            s.write(Item.GOAL_POSITION, int(g))
        bank.step(DT_S)  # the physics' whole steps in it, the goal held as between two bus writes
    return np.array(present)


def test_streamed_goals_lag_and_sag_like_the_sim(arm3, wave_in_the_sim):
    """Measured (MuJoCo 4.0.1), degrees, shoulder / elbow: sim: lift RMS error 2.10 / 1.75, held sag
    3.6 / 1.1 (the goal above the present angle); the emulator's physics fed the same goals (the dynamixel
    backend's configuration: Profile Acceleration 0, so each goal is a step, as the sim's ctrl): 2.10 /
    1.78, sag 3.58 / 1.06, present angles within 0.06 / 0.11 of the sim's (the wrist, waving at
    220 deg/s, within 0.5). Through the bus on a quiet machine: 2.07 / 1.95, the same sag.
    Regression: with Profile Acceleration 1.25 x the rig's, as the backend first wrote it, the elbow
    lagged RMS 4.6, peak 7.6 and the wrist 12.8: a velocity-based profile plans to stop at each streamed
    goal, so a goal ramp at v lags by v^2 / 2a.
    Tick by tick on simulated time, so exact; the same show through the bus, on the wall clock, is the
    next test."""
    t, goals, p_sim = wave_in_the_sim
    p_emu = stream_in_process(arm3, goals)
    lift, hold = during(t[1:], LIFT), during(t[1:], HOLD)
    e_sim, e_emu = goals[:-1] - p_sim[1:], goals[:-1] - p_emu[1:]  # goal of tick i - present at tick i + 1

    # The sim itself: plausible lag and gravity sag of P-only position servos.
    assert 1.0 < rms(e_sim[lift])[SHOULDER] < 4.0 and 1.0 < rms(e_sim[lift])[ELBOW] < 4.0
    sag_sim = np.median(e_sim[hold], axis=0)
    assert -6.0 < sag_sim[SHOULDER] < -2.0 and -2.0 < sag_sim[ELBOW] < -0.5  # the arm sags forward, past the goal

    # The emulator's servos: the same lag and sag, the same present angles within a tick.
    np.testing.assert_allclose(rms(e_emu[lift])[:WRIST], rms(e_sim[lift])[:WRIST], atol=0.2)
    np.testing.assert_allclose(np.median(e_emu[hold], axis=0)[:WRIST], sag_sim[:WRIST], atol=0.3)
    diff = np.abs(p_emu - p_sim).max(axis=0)
    assert diff[SHOULDER] < 0.5 and diff[ELBOW] < 0.5 and diff[WRIST] < 1.5

    # ... and the regression shows: a profile acceleration lags the streamed ramp by degrees (4.5 RMS).
    rev_min2 = 1.25 * np.degrees(arm3.max_accel[ELBOW]) / 360 * 3600
    n = np.flatnonzero(lift)[-1] + 2  # to the lift's end
    p_slow = stream_in_process(arm3, goals[:n], max(1, round(rev_min2 / PROFILE_ACCELERATION_UNIT_RPM2)))
    assert rms((goals[:n - 1] - p_slow[1:])[lift[:n - 1]])[ELBOW] > rms(e_sim[lift])[ELBOW] + 1.5


def test_a_show_through_the_bus_lags_and_sags_like_the_sim(arm3, wave_in_the_sim):
    """The wave through the real dynamixel backend, on the wall clock, against the sim backend's run.

    The emulator steps MuJoCo on wall time in its own process: on a loaded machine the player skips
    ticks (117 of 450 at load 7; up to 300 with two cores shared five ways), the commands then catch up
    under the limiter, and the physics drops time after a stall (`MAX_CATCH_UP_S`): the lift's lag grows
    by degrees. So this asserts what skipping cannot change, comparing each tick's goal with the present
    angle read just before it was sent, at the show times played; the lag's size tick by tick is the
    test above, on simulated time.
    """
    t_sim, g_sim, p_sim = wave_in_the_sim
    mock = recording(MockBackend)(arm3)
    _, t, goals, present = play_wave(mock, MonotonicClock())
    hold, lift = during(t, HOLD), during(t, LIFT)
    hold_sim, lift_sim = during(t_sim, HOLD), during(t_sim, LIFT)
    assert hold.sum() >= 20 and lift.sum() >= 5  # enough ticks played to judge, however slow

    # The backend's configuration (deterministic): Profile Acceleration 0 on every servo; a non-zero one
    # is the regression of the test above (the elbow's lag doubled, the wrist's 13°).
    assert [a for _, a in mock.profiles.values()] == [0] * arm3.n_joints
    # The held sag: shoulder and elbow hold still goals, so goal - present is the steady state, however
    # the ticks fell (a wrong gain, torque unit or gravity in the emulator's model moves it by degrees; a
    # servo model without load does not sag at all); and the present angles are the sim's there.
    e, e_sim = goals - present, g_sim - p_sim
    np.testing.assert_allclose(np.median(e[hold], axis=0)[:WRIST], np.median(e_sim[hold_sim], axis=0)[:WRIST],
                               atol=0.3)
    p_sim_at = np.stack([np.interp(t[hold], t_sim, p_sim[:, j]) for j in range(WRIST)], axis=1)
    assert np.all(np.median(np.abs(present[hold, :WRIST] - p_sim_at), axis=0) < 0.3)
    # The lift: the elbow is behind the goal it is about to be sent, as in the sim, by less than a few
    # ticks of its travel however late they came (a lost goal write, or a joint that does not follow,
    # leaves it tens of degrees behind the 95° lift; a reversed servo goes the wrong way).
    assert 0.0 < np.median(e_sim[lift_sim, ELBOW]) < 10.0
    assert 0.0 < np.median(e[lift, ELBOW]) < 10.0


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
