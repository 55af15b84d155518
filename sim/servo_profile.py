"""An emulated servo's motion profile: what its controller asks of its motor, and the default motion.

Data form: positions in ticks (Present Position's frame), velocities in ticks/s, accelerations in
ticks/s^2, ``math.inf`` where unlimited; a `Command` carries them to a `Motion` (a MuJoCo model, say).
`trapezoid_step` is one step of a trapezoidal move, a pure function. `MotorProfile` is mixed into
`sim.emulated_servo.EmulatedServo` and reads its control table: Profile Velocity (0.229 rev/min) and
Profile Acceleration (214.577 rev/min^2) as limits, 0 meaning unlimited (the model's no-load speed and
an instant change of speed); Drive Mode bit 2 (time-based profile) reads them as milliseconds instead;
velocity mode follows Goal Velocity. `MotorProfile.step_profile` is `ProfileMotion`'s step.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from controller.dynamixel.tables import (
    PROFILE_ACCELERATION_UNIT_RPM2,
    VELOCITY_UNIT_RPM,
    DriveMode,
    Item,
    OperatingMode,
)
from kinematics.servos import ServoModel

__all__ = ["ARRIVED_TICKS", "POSITION_MODES", "REALTIME_TICK_WRAP", "Command", "MotorProfile", "trapezoid_step",
           "velocity_unit_ticks_s"]

REALTIME_TICK_WRAP = 32768  # Realtime Tick counts milliseconds 0..32767
# A profile that is this close to its goal (ticks) has arrived: snap, stop, In-Position.
ARRIVED_TICKS = 1e-6
POSITION_MODES = frozenset({OperatingMode.POSITION, OperatingMode.EXTENDED_POSITION,
                            OperatingMode.CURRENT_BASED_POSITION})
_DRIVE_MODE = Item.DRIVE_MODE  # looked up once: the per-servo paths read it often
_TIME_BASED = int(DriveMode.TIME_BASED_PROFILE)


@dataclass(frozen=True)
class Command:
    """What a servo's controller asks of its motor, for a `Motion` to carry out.

    Positions in ticks (Present Position's frame), velocities in ticks/s, accelerations in
    ticks/s^2 (math.inf: unlimited). goal_current, goal_pwm : raw register values.
    """

    torque_on: bool
    mode: int
    goal_position_ticks: int
    goal_velocity_ticks_s: float
    goal_current: int
    goal_pwm: int
    max_velocity_ticks_s: float
    max_acceleration_ticks_s2: float


def velocity_unit_ticks_s(model: ServoModel) -> float:
    """One unit of the velocity items (0.229 rev/min) in ticks/s."""
    return VELOCITY_UNIT_RPM * model.resolution_ticks / 60.0


def acceleration_unit_ticks_s2(model: ServoModel) -> float:
    """One unit of Profile Acceleration (214.577 rev/min^2) in ticks/s^2."""
    return PROFILE_ACCELERATION_UNIT_RPM2 * model.resolution_ticks / 3600.0


def trapezoid_step(position: float, velocity: float, goal: float, max_velocity: float,
                   max_acceleration: float, dt_s: float) -> tuple[float, float]:
    """One step of a trapezoidal move toward ``goal``: (position, velocity) after ``dt_s``.

    Units are the caller's (ticks, ticks/s, ticks/s^2). max_acceleration may be math.inf
    (speed changes at once). The speed is the largest that still lets the move stop at the
    goal, capped at max_velocity; a step that would pass the goal ends on it, stopped.
    """
    error = goal - position
    if abs(error) <= ARRIVED_TICKS and abs(velocity) * dt_s <= ARRIVED_TICKS:
        return goal, 0.0
    stop_speed = math.sqrt(2.0 * max_acceleration * abs(error)) if math.isfinite(max_acceleration) else math.inf
    wanted = math.copysign(min(max_velocity, stop_speed), error)
    if math.isfinite(max_acceleration):
        dv = max_acceleration * dt_s
        velocity = velocity + min(max(wanted - velocity, -dv), dv)
    else:
        velocity = wanted
    new_position = position + velocity * dt_s
    if (goal - new_position) * error <= 0.0:
        return goal, 0.0
    return new_position, velocity


def velocity_step(velocity: float, wanted: float, max_acceleration: float, dt_s: float) -> float:
    """The velocity after ``dt_s`` of changing toward ``wanted`` at ``max_acceleration`` at most."""
    if not math.isfinite(max_acceleration):
        return wanted
    dv = max_acceleration * dt_s
    return velocity + min(max(wanted - velocity, -dv), dv)


class MotorProfile:
    """What an `EmulatedServo`'s controller asks of its motor, from its control table: the profile's
    limits, the `Command` for a `Motion`, Realtime Tick and `ProfileMotion`'s step. A mixin: it reads
    the table and shaft state `EmulatedServo.__init__` sets up (``read``, ``_table``, ``_plan``,
    ``position_ticks``, ``velocity_ticks_s``, the gathered item layouts) and marks the present values
    stale (``_publish``) when the shaft moves."""

    def _plan_time_based(self) -> None:
        # Drive Mode bit 2: Profile Velocity is the move's time and Profile Acceleration its
        # acceleration time, both in ms; turn them into a speed and an acceleration for this goal.
        self._plan = None
        if not self.read(_DRIVE_MODE) & _TIME_BASED:
            return
        total_s = self.read(Item.PROFILE_VELOCITY) / 1000.0
        accel_s = min(self.read(Item.PROFILE_ACCELERATION) / 1000.0, total_s / 2.0)
        if total_s <= 0.0:
            return
        distance = abs(self.read(Item.GOAL_POSITION) - self.position_ticks)
        v = distance / (total_s - accel_s) if distance else 0.0
        self._plan = (v, v / accel_s if accel_s > 0 else math.inf)

    # --- what the motor is asked to do -------------------------------------------------------------
    def limits(self) -> tuple[float, float]:
        """(max velocity ticks/s, max acceleration ticks/s^2) of the present profile (math.inf: none)."""
        key = (self._limit_inputs.unpack_from(self._table, self._limit_inputs_at), self._plan)
        memo = self._limits_memo
        if memo is not None and memo[0] == key:
            return memo[1]  # nothing they depend on changed
        limits = self._limits()
        self._limits_memo = (key, limits)
        return limits

    def _limits(self) -> tuple[float, float]:
        no_load = self.model.no_load_speed_rpm * self.model.resolution_ticks / 60.0
        cap = no_load
        if self.read(Item.VELOCITY_LIMIT) > 0:
            cap = min(cap, self.read(Item.VELOCITY_LIMIT) * velocity_unit_ticks_s(self.model))
        if self._plan is not None:
            v, a = self._plan
            return min(v, cap), a
        if self.read(Item.DRIVE_MODE) & _TIME_BASED:
            return cap, math.inf
        pv, pa = self.read(Item.PROFILE_VELOCITY), self.read(Item.PROFILE_ACCELERATION)
        v = min(cap, pv * velocity_unit_ticks_s(self.model)) if pv else cap
        a = pa * acceleration_unit_ticks_s2(self.model) if pa else math.inf
        return v, a

    def command(self) -> Command:
        v, a = self.limits()
        get = self.read
        return Command(
            torque_on=self.torque_on,
            mode=get(Item.OPERATING_MODE),
            goal_position_ticks=get(Item.GOAL_POSITION),
            goal_velocity_ticks_s=get(Item.GOAL_VELOCITY) * velocity_unit_ticks_s(self.model),
            goal_current=get(Item.GOAL_CURRENT) if Item.GOAL_CURRENT in self.registers else 0,
            goal_pwm=get(Item.GOAL_PWM),
            max_velocity_ticks_s=v,
            max_acceleration_ticks_s2=a,
        )

    # --- time ---------------------------------------------------------------------------------------------
    def advance_clock(self, dt_s: float) -> None:
        """Advance Realtime Tick; the motion is a `Motion`'s job."""
        self._tick_ms = (self._tick_ms + dt_s * 1000.0) % REALTIME_TICK_WRAP

    def step_profile(self, dt_s: float) -> None:
        """`ProfileMotion` for this servo: follow the goal (position modes) or Goal Velocity."""
        on, goal, mode = self._motion_inputs()
        if not on:
            if self.velocity_ticks_s:
                self.velocity_ticks_s = 0.0
                self._publish()
            return  # an idle servo costs next to nothing: a bank may hold dozens
        if mode in POSITION_MODES:
            if self.velocity_ticks_s == 0.0 and self.position_ticks == goal:
                return  # holding its goal
            v_max, a_max = self.limits()
            self.position_ticks, self.velocity_ticks_s = trapezoid_step(
                self.position_ticks, self.velocity_ticks_s, float(goal), v_max, a_max, dt_s)
        elif mode == OperatingMode.VELOCITY:
            v_max, a_max = self.limits()
            wanted = self.read(Item.GOAL_VELOCITY) * self._velocity_unit
            wanted = min(max(wanted, -v_max), v_max)
            self.velocity_ticks_s = velocity_step(self.velocity_ticks_s, wanted, a_max, dt_s)
            self.position_ticks += self.velocity_ticks_s * dt_s
        else:  # current / PWM control: no load model here, the horn stays
            self.velocity_ticks_s = 0.0
        self._publish()

    def _motion_inputs(self) -> tuple[int, int, int]:
        """(Torque Enable, Goal Position, Operating Mode), read at once."""
        address, codec, order = self._motion_items
        return order(codec.unpack_from(self._table, address))
