"""The baked player's integer limiter (controller/bake/fixed.py, the reference of player.c) against the host's
float safety layer: the braking bound against controller.safety's closed form, the limits kept on random
streams, and the joints' limits in ticks against the servo map."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from controller.bake import fixed
from controller.bake.offline import raw_goal_ticks
from controller.dynamixel.servo_map import ServoMap
from controller.safety import max_stoppable_speed, stopping_distance
from controller.show import load_show

ROOT = Path(__file__).resolve().parents[2]
Q = fixed.ONE_Q16


def test_brake_room_is_the_exact_inverse_braking_bound():
    rng = np.random.default_rng(1)
    for q, hs in zip(rng.integers(0, 400 * Q, size=2000), 2 * rng.integers(1, 4 * Q, size=2000)):
        q, hs = int(q), int(hs)
        room = fixed.brake_room(q, hs)
        # safety.py's closed form in steps (dt = 1 tick, h = hs): the same up to the floor of q / m
        assert abs(room - float(max_stoppable_speed(q, hs, 1.0))) < 1.0
        # and it stops in time: a tick at `room`, then the fastest stop, stays within q
        assert room + float(stopping_distance(room, hs, 1.0)) <= q + 1e-6 * q


def test_the_tick_limiter_keeps_range_speed_and_acceleration():
    rng = np.random.default_rng(2)
    for _ in range(50):
        lo = int(rng.integers(0, 2000 * Q))
        joint = fixed.JointTicks(1, lo, lo + int(rng.integers(Q, 2000 * Q)), int(rng.integers(1, 40 * Q)),
                                 2 * int(rng.integers(1, 3 * Q)), 0, 0, 4095, 1)
        joint = fixed.JointTicks(**{**joint.__dict__, "follow_q16": joint.hs_q16 * 3 // 2})
        start = int(rng.integers(joint.lo_q16, joint.hi_q16 + 1))
        limiter = fixed.TickLimiter(joint, start)
        targets = np.repeat(rng.integers(joint.lo_q16 - 100 * Q, joint.hi_q16 + 100 * Q, size=8),
                            rng.integers(1, 60, size=8))
        path = np.array([start] + [limiter.step(int(t)) for t in targets])
        assert ((path >= joint.lo_q16) & (path <= joint.hi_q16)).all()
        steps = np.diff(np.concatenate([[start], path]))
        assert np.abs(steps).max() <= joint.smax_q16
        assert np.abs(np.diff(steps)).max() <= joint.hs_q16


def test_a_limited_show_passes_the_tick_limiter_unchanged():
    """The offline run is already limited, so the player's integer limiter (its limits rounded inward by under
    a Q16 unit) gives it back to well within a tick."""
    show = load_show(ROOT / "configs" / "shows" / "wave.yaml")
    raw = raw_goal_ticks(show)
    for j, joint in enumerate(fixed.joint_ticks(show.rig)):
        limiter = fixed.TickLimiter(joint, round(raw[0, j] * Q))
        out = np.array([limiter.step(round(v * Q)) for v in raw[:, j]]) / Q
        assert np.abs(out - raw[:, j]).max() < 0.01


def test_joint_limits_in_ticks_follow_the_servo_map():
    rig = load_show(ROOT / "configs" / "shows" / "wave.yaml").rig
    smap = ServoMap.from_rig(rig)
    lo, hi = smap.position_limits(rig)
    for j, joint in enumerate(fixed.joint_ticks(rig)):
        tpr = abs(smap.ticks_per_rad[j])
        assert joint.limit_lo == lo[j] and joint.limit_hi == hi[j]
        assert joint.lo_q16 / Q >= min(smap.raw_ticks(rig.lower)[j], smap.raw_ticks(rig.upper)[j])
        assert 0 <= rig.max_speed[j] * rig.dt * tpr - joint.smax_q16 / Q < 1 / Q
        assert 0 <= rig.max_accel[j] * rig.dt**2 * tpr - joint.hs_q16 / Q < 2 / Q and joint.hs_q16 % 2 == 0
        assert joint.id == rig.joints[j].servo.id
    assert fixed.watchdog_units() == 5  # 100 ms in the Bus Watchdog's 20 ms units
    assert math.isclose(fixed.SOFT_ACCEL_NUM / fixed.SOFT_ACCEL_DEN, 20 / math.sqrt(3), rel_tol=1e-7)
