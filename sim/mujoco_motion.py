"""Emulated Dynamixels moved by the rig's MuJoCo physics: the `Motion` behind the ``mock`` backend.

Data form: `MujocoMotion(rig)` is a picklable factory (a `sim.servo_emulator.MotionFactory`) for
``VirtualBus(..., motion=MujocoMotion(rig))``. The rig crosses to the emulator process by pickle (a `Rig`
is a frozen dataclass of numbers, strings, paths and numpy arrays, so it pickles; a rig file path works
too). In that process ``factory(bank)`` builds `MujocoServos`: the rig's `sim.model.build_model` (without
the visual shell) with its own ``MjModel`` / ``MjData``, the rig's joints bound to the bank's servos by the
rig's servo ids. Arrays are (J,) in rig joint order; positions in ticks (Present Position's frame),
velocities in ticks/s, currents raw register counts.

Each ``motion(bank, dt_s)`` (the emulator's real-time step, about 1 ms):

1. time: ``dt_s`` is added to a carry; the physics takes the whole `sim.model.TIMESTEP_S` steps in it
   (a 1 ms emulator step is a physics step every other call) and carries the remainder. At most
   `MAX_CATCH_UP_S` is made up after a stall; the rest is dropped (``dropped_s``), so a stalled
   emulator slows the puppet rather than jolting it.
2. commands: each servo's Torque Enable, Operating Mode, Goal Position and profile limits
   (`EmulatedServo.limits`: Profile Velocity / Acceleration, Velocity Limit, the no-load speed, time-based
   profiles), read once a call: what `Command` carries, without building one per servo and step.
3. profile: as a Dynamixel, the motor chases a profile of the goal, not the goal: per servo a trapezoid
   (`sim.servo_profile.trapezoid_step`) from where the profile is toward Goal Position, replanned from
   its present speed when the goal changes. Its ticks become joint radians (`ServoMap.to_angles`) and the
   position actuator's ``ctrl`` (clipped to the joint range). Velocity mode ramps the profile's speed to
   Goal Velocity instead.
4. torque off (and an unplugged servo, and current / PWM modes, which are not modelled): the actuator
   gives no force (its kp is zeroed) and the joint loses its motor damping, as `SimBackend.relax` does;
   gear friction and rotor inertia stay, so a raised joint falls. Torque on again: the profile starts at
   the present position, standing still (the servo sets Goal Position to Present Position then).
5. state: present position (ticks, rounded as the encoder reports), velocity (ticks/s, in whole units of
   Present Velocity) and current go back with `EmulatedServo.set_state`, only for servos whose readings
   changed (a held servo costs little). The servo objects are addressed directly, not by id through
   `ServoBank.set_state`, whose id search is a scan of the bank per servo. A servo whose position was set
   from outside since the last step (``bus.move_by_hand``) moves the joint there, at rest. A Homing
   Offset written since the start shifts the reported position as on a servo; the shaft stays.

Current, an assumption: a DC motor's torque is proportional to its current, so
``current = servo torque / stall torque × stall current`` (`STALL_CURRENT_A`, the e-manual's at the model's
nominal voltage), ignoring the no-load current (about 0.1 A) and the current limit (whose defaults are
above stall current). Servo torque is the actuator force at the joint over the gear ratio, signed in
ticks' direction. Present Current counts `CURRENT_UNIT_MA` per model (1 mA on XL330, 2.69 mA on XM430 /
XM540); the XL430-W250 measures no current and reports Present Load (same address) in
`LOAD_UNIT_PERCENT` (0.1 %) of stall torque, ±1000 at stall. At the stall force limit the reading is the
stall current: a payload beyond it reads there.

Servos on the bus that are not the rig's follow `ProfileMotion`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.dynamixel.tables import (
    CURRENT_UNIT_MA,
    LOAD_UNIT_PERCENT,
    VELOCITY_UNIT_RPM,
    Item,
    OperatingMode,
)
from controller.dynamixel.servo_map import ServoMap
from kinematics import Rig

from sim.emulated_servo import EmulatedServo
from sim.servo_emulator import ServoBank
from sim.servo_profile import POSITION_MODES, trapezoid_step

__all__ = ["MAX_CATCH_UP_S", "STALL_CURRENT_A", "MujocoMotion", "MujocoServos", "current_per_nm"]

#: Stall current, A, at the nominal voltage of `kinematics.servos.SERVO_MODELS` (ROBOTIS e-manual,
#: Specifications, "Stall Torque ... (at V, A)": https://emanual.robotis.com/docs/en/dxl/x/<model>/).
#: The XL430-W250 (1.4 A) is absent: it reports load, not current.
STALL_CURRENT_A: dict[str, float] = {
    "XL330-M077": 1.47,  # 0.215 N·m at 5.0 V
    "XL330-M288": 1.47,  # 0.52 N·m at 5.0 V
    "XM430-W210": 2.3,   # 3.0 N·m at 12.0 V
    "XM430-W350": 2.3,   # 4.1 N·m at 12.0 V
    "XM540-W150": 4.4,   # 7.3 N·m at 12.0 V
    "XM540-W270": 4.4,   # 10.6 N·m at 12.0 V
}

#: Present Load at stall torque, raw (100 % in 0.1 % counts), and its register range.
LOAD_AT_STALL = round(100.0 / LOAD_UNIT_PERCENT)

#: The most physics time one call makes up after the emulator stalled (a swapped-out or busy process).
MAX_CATCH_UP_S = 0.05

#: A carry within this fraction of a step of a whole step counts as one (float sums of 1 ms steps).
STEP_TOLERANCE = 1e-6


def current_per_nm(rig: Rig) -> np.ndarray:
    """Raw Present Current (or Present Load) counts per N·m of joint torque, (J,), signed by direction.

    ``raw = force / (stall · gear) · direction · full``, with ``full`` the stall current in register
    counts (``STALL_CURRENT_A · 1000 / CURRENT_UNIT_MA``) or, on a load-reporting model, `LOAD_AT_STALL`.
    0 for a model with neither (no such reading).
    """
    out = np.zeros(rig.n_joints)
    for j, joint in enumerate(rig.joints):
        servo = joint.servo
        name = servo.model.name
        if name in CURRENT_UNIT_MA and name in STALL_CURRENT_A:
            full = STALL_CURRENT_A[name] * 1000.0 / CURRENT_UNIT_MA[name]
        elif name not in CURRENT_UNIT_MA:
            full = float(LOAD_AT_STALL)
        else:
            continue
        out[j] = servo.direction * full / (servo.model.stall_torque_nm * servo.gear_ratio)
    return out


@dataclass(frozen=True, eq=False)
class MujocoMotion:
    """The picklable factory: ``VirtualBus.from_rig(rig, motion=MujocoMotion(rig))``.

    rig : the rig, or the path of its file (loaded here, in the parent, so a bad file fails early).
    """

    rig: Rig

    def __init__(self, rig: Rig | str | Path):
        if not isinstance(rig, Rig):
            from kinematics import load_rig

            rig = load_rig(rig)
        object.__setattr__(self, "rig", rig)

    def __call__(self, bank: ServoBank) -> MujocoServos:
        return MujocoServos(self.rig, bank)


class MujocoServos:
    """The `Motion` itself, made in the emulator process (see the module docstring).

    rig : the rig whose model moves the servos. bank : the bus's servos; the rig's joints are bound
    to them by id now, so a servo renumbered later stays on its joint, as a motor would.
    """

    def __init__(self, rig: Rig, bank: ServoBank):
        from sim.model import build_model, ensure_headless_gl

        ensure_headless_gl()
        import mujoco

        self._mujoco = mujoco
        self.rig = rig
        self.model = model = build_model(rig)
        self.data = data = mujoco.MjData(model)
        self.timestep_s = float(model.opt.timestep)
        joint_ids = np.array([model.joint(j.name).id for j in rig.joints], dtype=int)
        self._qpos_adr = model.jnt_qposadr[joint_ids].copy()
        self._dof_adr = model.jnt_dofadr[joint_ids].copy()
        self._act = np.array([model.actuator(j.name).id for j in rig.joints], dtype=int)
        self._lower, self._upper = rig.lower.copy(), rig.upper.copy()
        self._kp = model.actuator_gainprm[self._act, 0].copy()
        self._motor_damping = model.dof_damping[self._dof_adr].copy()
        self.map = ServoMap.from_rig(rig)
        ends = self.map.zero_ticks + np.stack([self._lower, self._upper]) * self.map.ticks_per_rad
        self._range_ticks = (ends.min(axis=0), ends.max(axis=0))  # the joint range in ticks, (J,) each
        self._velocity_unit = np.array([VELOCITY_UNIT_RPM * j.servo.model.resolution_ticks / 60.0
                                        for j in rig.joints])  # ticks/s of one Present Velocity count
        self._current_per_nm = current_per_nm(rig)
        self._current_max = np.where(np.isin([j.servo.model.name for j in rig.joints], list(CURRENT_UNIT_MA)),
                                     32767, LOAD_AT_STALL)  # Present Current: int16; Present Load: ±100 %

        by_id = {s.id: s for s in bank.servos}
        self.servos: list[EmulatedServo | None] = [by_id.get(j.servo.id) for j in rig.joints]
        bound = {id(s) for s in self.servos if s is not None}
        self.others = [s for s in bank.servos if id(s) not in bound]
        J = rig.n_joints
        self._offset0 = np.array([s.read(Item.HOMING_OFFSET) if s is not None else 0 for s in self.servos], float)
        ticks = np.array([s.position_ticks if s is not None else self.map.zero_ticks[j]
                          for j, s in enumerate(self.servos)], dtype=float)
        q0 = np.clip(self.map.to_angles(ticks), self._lower, self._upper)
        data.qpos[self._qpos_adr] = q0
        data.ctrl[self._act] = q0
        self.profile_ticks = self.map.zero_ticks + q0 * self.map.ticks_per_rad  # (J,) float
        self.profile_velocity = np.zeros(J)  # ticks/s
        self.torque_on = np.ones(J, dtype=bool)  # actuators as compiled; `_set_torque` turns them off
        self._set_torque(np.zeros(J, dtype=bool))
        self._written = [(s.position_ticks, s.velocity_ticks_s, s.current) if s is not None else None
                         for s in self.servos]
        self._carry_s = 0.0
        self.dropped_s = 0.0  # physics time not made up after stalls
        self.steps = 0
        mujoco.mj_forward(model, data)

    # --- the Motion ------------------------------------------------------------------------------
    def __call__(self, bank: ServoBank, dt_s: float) -> None:
        for servo in self.others:
            if servo.connected:
                servo.step_profile(dt_s)
        self._carry_s += dt_s
        n = math.floor(self._carry_s / self.timestep_s + STEP_TOLERANCE)
        if n <= 0:
            return
        self._carry_s = max(self._carry_s - n * self.timestep_s, 0.0)
        most = max(1, math.ceil(MAX_CATCH_UP_S / self.timestep_s - STEP_TOLERANCE))
        if n > most:
            self.dropped_s += (n - most) * self.timestep_s
            n = most
        self._adopt_outside_moves()
        modes, goals, limits = self._read_commands()
        mujoco, model, data = self._mujoco, self.model, self.data
        for _ in range(n):
            self._profile_step(modes, goals, limits)
            data.ctrl[self._act] = np.clip(self.map.to_angles(self.profile_ticks), self._lower, self._upper)
            mujoco.mj_step(model, data)
        self.steps += n
        self._write_state()

    # --- commands ----------------------------------------------------------------------------------
    def _read_commands(self):
        """Torque (applied to the model now), modes (J,), goals (J,) and profile limits [(v, a)] per joint."""
        J = self.rig.n_joints
        on = np.zeros(J, dtype=bool)
        modes = np.full(J, -1)
        goals = np.zeros(J)
        limits: list[tuple[float, float] | None] = [None] * J
        for j, servo in enumerate(self.servos):
            if servo is None or not servo.connected or not servo.read(Item.TORQUE_ENABLE):
                continue
            mode = servo.read(Item.OPERATING_MODE)
            if mode in POSITION_MODES:
                goals[j] = servo.read(Item.GOAL_POSITION)
            elif mode == OperatingMode.VELOCITY:
                goals[j] = servo.command().goal_velocity_ticks_s
            else:
                continue  # current / PWM control: no model of it here; the motor gives no torque
            on[j], modes[j] = True, mode
            limits[j] = servo.limits()
        started = on & ~self.torque_on
        if started.any():  # torque on: the profile starts where the joint is, at rest
            q = self.data.qpos[self._qpos_adr[started]]
            self.profile_ticks[started] = self.map.zero_ticks[started] + q * self.map.ticks_per_rad[started]
            self.profile_velocity[started] = 0.0
        self._set_torque(on)
        return modes, goals, limits

    def _set_torque(self, on: np.ndarray) -> None:
        """Per joint: torque on (kp and motor damping as built) or off (no actuator force, no damping)."""
        changed = np.flatnonzero(on != self.torque_on)
        if len(changed) == 0:
            return
        model, act, dof = self.model, self._act[changed], self._dof_adr[changed]
        kp = np.where(on[changed], self._kp[changed], 0.0)
        model.actuator_gainprm[act, 0] = kp
        model.actuator_biasprm[act, 1] = -kp
        model.dof_damping[dof] = np.where(on[changed], self._motor_damping[changed], 0.0)
        self.torque_on = on.copy()

    def _profile_step(self, modes: np.ndarray, goals: np.ndarray, limits) -> None:
        """Advance each torque-on servo's profile one physics step; a torque-off one follows its joint."""
        dt = self.timestep_s
        pos, vel = self.profile_ticks, self.profile_velocity
        for j in range(len(modes)):
            mode = modes[j]
            if mode < 0:
                continue
            v_max, a_max = limits[j]
            if mode == OperatingMode.VELOCITY:
                wanted = min(max(goals[j], -v_max), v_max)
                dv = a_max * dt if math.isfinite(a_max) else math.inf
                vel[j] += min(max(wanted - vel[j], -dv), dv)
                pos[j] += vel[j] * dt
            elif pos[j] != goals[j] or vel[j] != 0.0:
                pos[j], vel[j] = trapezoid_step(pos[j], vel[j], goals[j], v_max, a_max, dt)
        off = modes < 0
        if off.any():
            q = self.data.qpos[self._qpos_adr[off]]
            pos[off] = self.map.zero_ticks[off] + q * self.map.ticks_per_rad[off]
            vel[off] = 0.0
        # A velocity-mode profile stops at the range ends, where the joint does.
        clipped = np.clip(pos, self._range_ticks[0], self._range_ticks[1])
        vel[clipped != pos] = 0.0
        pos[:] = clipped

    # --- state back to the servos ----------------------------------------------------------------------
    def _offsets(self) -> np.ndarray:
        """Homing Offset written since the start, ticks (J,): it shifts the reading, not the shaft."""
        now = [s.read(Item.HOMING_OFFSET) if s is not None else 0 for s in self.servos]
        return np.array(now, dtype=float) - self._offset0

    def _adopt_outside_moves(self) -> None:
        """A servo moved from outside (a hand on the horn) since the last write: the joint goes there, at rest."""
        moved = [j for j, s in enumerate(self.servos)
                 if s is not None and s.position_ticks != self._written[j][0]]
        if not moved:
            return
        offsets = self._offsets()
        for j in moved:
            servo = self.servos[j]
            q = (servo.position_ticks - offsets[j] - self.map.zero_ticks[j]) / self.map.ticks_per_rad[j]
            q = float(np.clip(q, self._lower[j], self._upper[j]))
            self.data.qpos[self._qpos_adr[j]] = q
            self.data.qvel[self._dof_adr[j]] = 0.0
            self.profile_ticks[j] = self.map.zero_ticks[j] + q * self.map.ticks_per_rad[j]
            self.profile_velocity[j] = 0.0
            self._written[j] = (servo.position_ticks, servo.velocity_ticks_s, servo.current)
        self._mujoco.mj_forward(self.model, self.data)

    def _write_state(self) -> None:
        data = self.data
        q, qd = data.qpos[self._qpos_adr], data.qvel[self._dof_adr]
        ticks = np.rint(self.map.zero_ticks + q * self.map.ticks_per_rad + self._offsets())
        velocity = np.rint(qd * self.map.ticks_per_rad / self._velocity_unit) * self._velocity_unit
        raw = np.rint(data.actuator_force[self._act] * self._current_per_nm)
        current = np.clip(raw, -self._current_max, self._current_max).astype(int)
        for j, servo in enumerate(self.servos):
            if servo is None:
                continue
            state = (float(ticks[j]), float(velocity[j]), int(current[j]))
            if state != self._written[j]:
                servo.set_state(*state)
                self._written[j] = state
