"""The baked player's integers in Python: each joint's limits in Q16 ticks, and the reference of every integer
step of controller/bake/c/player.c (limiter, braking target, soft start, goal rounding).

Data form: Python ints. Positions are Q16 ticks (ticks * 65536) in the servo's raw tick frame
(``ServoMap.raw_ticks``: direction and gearing folded in); steps are Q16 ticks a control tick and accelerations
Q16 ticks a tick^2, so the limiter needs no dt. The C core does the same operations in the same order; where C
division truncates, every operand here is non-negative, so Python's floor division gives the same integer.

Why integers: the boards (ESP32, OpenCR's Cortex-M7 has a single-precision FPU only) must not depend on float
rounding, and an exact integer limiter keeps controller/safety.py's braking proof exact: hs is even so hs/2 is
exact, and floor(q/m) + (m-1)*hs/2 is the largest integer step that can still stop within q.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.dynamixel import tables
from controller.dynamixel.servo_map import ServoMap
from kinematics import Rig

ONE_Q16 = 1 << 16
FOLLOW_FRACTION = 1.5     # the bake's follow_q16 = 1.5 hs (player.h, pr_joint): a fitted stream's rounding
SOFT_ACCEL_NUM, SOFT_ACCEL_DEN = 11547005, 1000000  # 20/sqrt(3): min-jerk peak accel at half the limit
WATCHDOG_MS = 100         # as controller/dynamixel/bus.py WATCHDOG_MS
PROFILE_MARGIN = 1.25     # as controller/dynamixel/bus.py PROFILE_MARGIN (that module imports dynamixel_sdk)
CREDIBLE_SLACK = 1e-6     # as controller/limiter.py _CREDIBLE_SLACK: a step changing by <= hs (1 + this) is followed


@dataclass(frozen=True)
class JointTicks:
    """One joint as the player sees it (player.h pr_joint); every field an int."""

    id: int
    lo_q16: int
    hi_q16: int
    smax_q16: int
    hs_q16: int
    follow_q16: int
    limit_lo: int
    limit_hi: int
    profile_velocity: int


def joint_ticks(rig: Rig) -> list[JointTicks]:
    """Each joint's range, max speed and acceleration through the servo map, rounded to stay inside them."""
    smap = ServoMap.from_rig(rig)
    a, b = smap.raw_ticks(rig.lower), smap.raw_ticks(rig.upper)
    limit_lo, limit_hi = smap.position_limits(rig)
    tpr = abs(smap.ticks_per_rad)
    joints = []
    for j, joint in enumerate(rig.joints):
        hs = math.floor(rig.max_accel[j] * rig.dt**2 * tpr[j] * ONE_Q16)
        hs = max(2, hs - hs % 2)  # even: hs/2 exact
        speed_rpm = joint.max_speed * joint.servo.gear_ratio * PROFILE_MARGIN * 60 / (2 * math.pi)
        joints.append(JointTicks(
            id=joint.servo.id,
            lo_q16=math.ceil(min(a[j], b[j]) * ONE_Q16), hi_q16=math.floor(max(a[j], b[j]) * ONE_Q16),
            smax_q16=max(1, math.floor(rig.max_speed[j] * rig.dt * tpr[j] * ONE_Q16)), hs_q16=hs,
            follow_q16=int(hs * FOLLOW_FRACTION), limit_lo=int(limit_lo[j]), limit_hi=int(limit_hi[j]),
            profile_velocity=max(1, math.ceil(speed_rpm / tables.VELOCITY_UNIT_RPM))))
    return joints


def host_follow_q16(rig: Rig) -> list[int]:
    """Each joint's largest change of the target's step the host's limiter follows as a motion, in Q16 ticks a
    tick^2: its unrounded acceleration bound with the host's slack (controller/limiter.py), where the board's
    hs is rounded down (the bake's reference run takes the host's decisions, controller/bake/fit.py)."""
    tpr = np.abs(ServoMap.from_rig(rig).ticks_per_rad)
    return [math.floor(rig.max_accel[j] * rig.dt**2 * tpr[j] * ONE_Q16 * (1 + CREDIBLE_SLACK))
            for j in range(rig.n_joints)]


def watchdog_units() -> int:
    """Bus Watchdog in its 20 ms units."""
    return max(1, round(WATCHDOG_MS / tables.BUS_WATCHDOG_UNIT_MS))


# --- the limiter (player.c pr_limiter_step) -------------------------------------------------------------------
def brake_room(q: int, hs: int) -> int:
    """Largest step that can still stop within q >= 0: q // m + (m - 1) * hs/2, m the ticks of that stop."""
    m = (math.isqrt(4 * ((2 * q) // hs) + 1) + 1) // 2
    return q // m + (m - 1) * (hs // 2)


class TickLimiter:
    """The limiter of one joint in Q16 ticks: ``step(target_q16) -> command_q16``; p, s, tgt, st its state."""

    def __init__(self, joint: JointTicks, pos_q16: int):
        self.joint = joint
        self.p = self.tgt = int(pos_q16)
        self.s = self.st = 0

    def step(self, target_q16: int) -> int:
        j, p = self.joint, self.p
        lo, hi, hs, smax = j.lo_q16, j.hi_q16, j.hs_q16, j.smax_q16
        x = min(max(int(target_q16), lo), hi)
        st = x - self.tgt
        vt = st if abs(st - self.st) <= j.follow_q16 else 0
        rel = (x - p) - vt
        end_hi, end_lo = max(hi, p), max(-lo, -p)
        sb0, sb1, sb2 = brake_room(end_hi - p, hs), brake_room(end_lo + p, hs), brake_room(abs(rel), hs)
        v = (-sb2 if rel < 0 else sb2) + vt
        up, down = min(sb0, smax), -min(sb1, smax)
        v = max(v, down)
        v = min(v, up)
        c = min(max(p + v, -end_lo), end_hi)
        coast = p + self.s
        c = min(max(c, coast - hs), coast + hs)
        self.s, self.p, self.tgt, self.st = c - p, c, x, st
        return c

    def brake_target(self) -> int:
        """Where the joint comes to rest braking at its limit from now, inside the range (pr_brake_target)."""
        speed, hs = abs(self.s), self.joint.hs_q16
        n = speed // hs
        distance = n * speed - hs * n * (n + 1) // 2
        return min(max(self.p + (-distance if self.s < 0 else distance), self.joint.lo_q16), self.joint.hi_q16)


# --- the soft start (pr_soft_start_ticks, pr_min_jerk_q16) ----------------------------------------------------
def round_div(n: int, d: int) -> int:
    """n / d rounded half away from zero (d > 0), as player.c round_div."""
    return (n + d // 2) // d if n >= 0 else -((-n + d // 2) // d)


def soft_start_ticks(joints: list[JointTicks], from_q16, to_q16) -> int:
    """Ticks of the synchronized minimum-jerk move at half the limits (controller.safety.soft_start's rule)."""
    n_max = 1
    for joint, a, b in zip(joints, from_q16, to_q16):
        d = abs(int(b) - int(a))
        n_speed = (15 * d + 4 * joint.smax_q16 - 1) // (4 * joint.smax_q16)
        need, per = SOFT_ACCEL_NUM * d, joint.hs_q16 * SOFT_ACCEL_DEN
        n_accel = math.isqrt(need // per)
        while n_accel * n_accel * per < need:
            n_accel += 1
        n_max = max(n_max, n_speed, n_accel)
    return n_max


def min_jerk_q16(from_q16: int, to_q16: int, k: int, n: int) -> int:
    """The minimum-jerk path at tick k of n, s(t) = t^3 (10 - 15 t + 6 t^2) in Q30."""
    if k >= n:
        return to_q16
    one = 1 << 30
    tau = (k * one) // n
    t2 = (tau * tau) >> 30
    t3 = (t2 * tau) >> 30
    s = (t3 * (10 * one - 15 * tau + 6 * t2)) >> 30
    return from_q16 + round_div((to_q16 - from_q16) * s, one)


def goal_ticks(pos_q16: int, lo: int, hi: int) -> int:
    """A goal in whole ticks: rounded half up, then clipped to the Min/Max Position Limits (pr_goal_ticks)."""
    return min(max((pos_q16 + ONE_Q16 // 2) >> 16, lo), hi)
