"""Property tests of controller/safety.py.

The independent route is `check_commands` (plain finite differences of the commands) and
brute-force sums for the stopping distance; the limiter is never asked about itself.
"""

from __future__ import annotations

import logging
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.limiter import Limiter
from controller.safety import (
    Limits,
    check_commands,
    max_stoppable_speed,
    soft_start,
    stopping_distance,
)

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
# Tests that run a whole return or chase: fewer examples, and ticks no finer than 5 ms.
LONG = settings(SETTINGS, max_examples=30)
COARSE = (0.005, 0.01, 1 / 60, 0.02, 0.04)

# Equality of commands and targets where nothing needs limiting: float rounding only.
EXACT = 1e-12


# ---------------------------------------------------------------------------- helpers


@st.composite
def limits_and_dt(draw, max_joints=4, dts=(0.002, 0.005, 0.01, 1 / 60, 0.02, 0.04)):
    """Random Limits for 1..max_joints joints and a tick dt in seconds."""
    n = draw(st.integers(1, max_joints))
    floats = lambda lo, hi: st.lists(st.floats(lo, hi), min_size=n, max_size=n)  # noqa: E731
    lower = np.array(draw(floats(-3.0, 1.0)))
    span = np.array(draw(floats(0.01, 4.0)))
    speed = np.array(draw(floats(0.2, 8.0)))
    accel = np.array(draw(floats(1.0, 200.0)))
    dt = draw(st.sampled_from(dts))
    return Limits(lower, lower + span, speed, accel), dt


def feasible_state(rng, limits):
    """A start state the limiter could have reached: in range, able to stop in range."""
    p = rng.uniform(limits.lower, limits.upper)
    direction = rng.choice([-1.0, 1.0], size=p.shape)
    room = np.where(direction > 0, limits.upper - p, p - limits.lower)
    # v^2 / (2 a) bounds the discrete stopping distance from above.
    v_max = np.minimum(limits.max_speed, np.sqrt(2.0 * limits.max_accel * room))
    v = direction * rng.uniform(0.0, 1.0, size=p.shape) * v_max * rng.choice([0.0, 1.0], size=p.shape, p=[0.3, 0.7])
    return p, v


def wild_targets(rng, limits, n_ticks):
    """(n_ticks, J) targets: steps, noise, NaN, inf, far outside the range, square waves."""
    lo, hi = limits.lower, limits.upper
    span = hi - lo
    n = lo.shape[0]
    out = np.empty((n_ticks, n))
    t = 0
    while t < n_ticks:
        length = int(rng.integers(1, 60))
        seg = slice(t, min(n_ticks, t + length))
        rows = seg.stop - seg.start
        kind = rng.integers(8)
        if kind == 0:  # step inside the range
            out[seg] = rng.uniform(lo, hi)
        elif kind == 1:  # uniform noise, well past both ends
            out[seg] = rng.uniform(lo - span, hi + span, size=(rows, n))
        elif kind == 2:  # NaN on some joints
            out[seg] = rng.uniform(lo, hi)
            out[seg, rng.random(n) < 0.5] = np.nan
        elif kind == 3:  # +-inf
            out[seg] = rng.choice([-np.inf, np.inf], size=(rows, n))
        elif kind == 4:  # far outside
            out[seg] = rng.choice([-1e6, 1e6], size=n) * rng.uniform(1, 10, size=n)
        elif kind == 5:  # square wave between the range ends
            period = int(rng.integers(1, 30))
            phase = (np.arange(rows) // period) % 2
            out[seg] = np.where(phase[:, None] == 0, lo, hi)
        elif kind == 6:  # exactly at an end
            out[seg] = np.where(rng.random(n) < 0.5, lo, hi)
        else:  # one-tick spikes on top of a hold
            base = rng.uniform(lo, hi)
            out[seg] = base
            spikes = rng.random((rows, n)) < 0.3
            out[seg] = np.where(spikes, rng.uniform(lo - span, hi + span, size=(rows, n)), base)
        t = seg.stop
    return out


def run(limiter, targets):
    return np.array([limiter.step(row) for row in targets])


def feasible_trajectory(rng, limits, dt, n_ticks, fraction=0.95, margin=1e-9):
    """(n_ticks + 2, J) sum of sines within ``fraction`` of speed and accel, inside the range.

    Row 0 is the tick before the start, row 1 the start; the rest are the targets.
    Continuous-time bounds hold for the difference quotients too (they are averages).
    """
    n = limits.n_joints
    k = 3
    omega = rng.uniform(0.3, 25.0, size=(k, n))
    amp = rng.uniform(0.0, 1.0, size=(k, n))
    phase = rng.uniform(0, 2 * np.pi, size=(k, n))
    half = 0.5 * (limits.upper - limits.lower) - margin
    scale = np.minimum.reduce([
        fraction * limits.max_speed / (amp * omega).sum(0),
        fraction * limits.max_accel / (amp * omega**2).sum(0),
        half / amp.sum(0),
    ])
    amp = amp * scale
    t = (np.arange(n_ticks + 2) - 1)[:, None, None] * dt
    centre = 0.5 * (limits.upper + limits.lower)
    return centre + (amp * np.sin(omega * t + phase)).sum(1)


def trapezoid_time(distance, speed, accel):
    """Continuous time-optimal rest-to-rest time (bang-bang, with a speed cap)."""
    if distance >= speed**2 / accel:
        return distance / speed + speed / accel
    return 2.0 * math.sqrt(distance / accel)


# ------------------------------------------------------------------- stopping distance


def test_stopping_distance_matches_brute_force():
    rng = np.random.default_rng(1)
    for _ in range(200):
        dt = rng.uniform(0.001, 0.05)
        accel = rng.uniform(0.5, 100.0)
        v = rng.uniform(-20.0, 20.0)
        h = accel * dt
        speeds = abs(v) - h * np.arange(1, int(abs(v) / h) + 2)
        brute = dt * np.clip(speeds, 0.0, None).sum()
        assert stopping_distance(v, accel, dt) == pytest.approx(brute, rel=1e-12, abs=1e-15)


def test_max_stoppable_speed_is_the_exact_inverse():
    rng = np.random.default_rng(2)
    dt = rng.uniform(0.001, 0.05, size=5000)
    accel = rng.uniform(0.5, 100.0, size=5000)
    h = accel * dt
    # Distances spread over many pieces, and exactly on the piece boundaries h*dt*n(n+1)/2.
    n = rng.integers(0, 300, size=5000)
    dist = np.where(rng.random(5000) < 0.5, rng.uniform(0, 5.0, size=5000), h * dt * n * (n + 1) / 2)
    v = max_stoppable_speed(dist, accel, dt)
    cost = v * dt + stopping_distance(v, accel, dt)
    np.testing.assert_allclose(cost, dist, rtol=1e-10, atol=1e-15)
    # Slightly faster no longer stops in time: the bound is tight, not conservative.
    faster = v * (1 + 1e-7) + 1e-12
    assert (faster * dt + stopping_distance(faster, accel, dt) > dist).all()


# ---------------------------------------------------------------- the limiter contract


@settings(SETTINGS, max_examples=150)
@given(limits_and_dt(), st.integers(0, 2**32 - 1), st.integers(20, 400))
def test_wild_targets_never_break_a_limit(ld, seed, n_ticks):
    limits, dt = ld
    rng = np.random.default_rng(seed)
    p0, v0 = feasible_state(rng, limits)
    targets = wild_targets(rng, limits, n_ticks)
    cmds = run(Limiter(limits, dt, p0, v0), targets)
    assert np.isfinite(cmds).all()
    assert check_commands(cmds, limits, dt, p0, v0) == []
    # Inside the range without any tolerance at all.
    assert (cmds >= limits.lower).all() and (cmds <= limits.upper).all()


@SETTINGS
@given(limits_and_dt(), st.integers(0, 2**32 - 1), st.sampled_from([0.5, 0.9, 0.95]), st.sampled_from([1e-9, 1e-6, 1e-3]))
def test_feasible_targets_pass_through_unchanged(ld, seed, fraction, margin):
    limits, dt = ld
    rng = np.random.default_rng(seed)
    traj = feasible_trajectory(rng, limits, dt, 300, fraction, margin)
    p0, v0 = traj[1], (traj[1] - traj[0]) / dt
    targets = traj[2:]
    assert check_commands(targets, limits, dt, p0, v0) == []  # the premise
    cmds = run(Limiter(limits, dt, p0, v0), targets)
    np.testing.assert_allclose(cmds, targets, rtol=0, atol=EXACT)


@SETTINGS
@given(limits_and_dt(), st.integers(0, 2**32 - 1))
def test_step_is_reached_in_time_optimal_time_without_overshoot(ld, seed):
    limits, dt = ld
    rng = np.random.default_rng(seed)
    p0 = rng.uniform(limits.lower, limits.upper)
    goal = rng.uniform(limits.lower, limits.upper)
    # Long enough for the slowest joint, plus slack.
    t_opt = np.array([trapezoid_time(abs(g - p), s, a) for g, p, s, a in
                      zip(goal, p0, limits.max_speed, limits.max_accel)])
    n_ticks = int(t_opt.max() / dt) + 20
    cmds = run(Limiter(limits, dt, p0), np.tile(goal, (n_ticks, 1)))
    assert check_commands(cmds, limits, dt, p0) == []
    for j in range(limits.n_joints):
        c = cmds[:, j]
        direction = np.sign(goal[j] - p0[j])
        # Monotone toward the goal, never past it.
        assert (np.diff(np.concatenate([[p0[j]], c])) * direction >= -EXACT).all()
        assert ((goal[j] - c) * direction >= -EXACT).all()
        at_goal = np.abs(c - goal[j]) <= EXACT
        assert at_goal[-1]
        first = int(np.flatnonzero(~at_goal)[-1]) + 1 if not at_goal.all() else 0
        if goal[j] != p0[j]:
            t_reach = (first + 1) * dt  # command k is sent at (k + 1) * dt
            assert abs(t_reach - t_opt[j]) <= dt * (1 + 1e-9) + 1e-12, (t_reach, t_opt[j], dt)


@LONG
@given(limits_and_dt(dts=COARSE), st.integers(0, 2**32 - 1))
def test_start_outside_the_range_comes_back_monotonically(ld, seed):
    limits, dt = ld
    rng = np.random.default_rng(seed)
    span = limits.upper - limits.lower
    side = rng.choice([-1.0, 1.0], size=span.shape)
    p0 = np.where(side > 0, limits.upper, limits.lower) + side * span * rng.uniform(0.001, 0.5, size=span.shape)
    goal = rng.uniform(limits.lower, limits.upper)
    t_opt = max(trapezoid_time(abs(g - p), s, a) for g, p, s, a in
                zip(goal, p0, limits.max_speed, limits.max_accel))
    n_ticks = int(t_opt / dt) + 20
    targets = np.tile(goal, (n_ticks, 1))
    targets[rng.random(n_ticks) < 0.2] = np.nan  # holding the last target changes nothing
    cmds = run(Limiter(limits, dt, p0), targets)
    assert check_commands(cmds, limits, dt, p0) == []
    steps = np.diff(np.vstack([p0, cmds]), axis=0)
    for j in range(limits.n_joints):
        toward = np.sign(goal[j] - p0[j])
        assert (steps[:, j] * toward >= -EXACT).all()  # never further out, never back
        assert ((goal[j] - cmds[:, j]) * toward >= -EXACT).all()  # no overshoot
    np.testing.assert_allclose(cmds[-1], goal, rtol=0, atol=EXACT)


@LONG
@given(limits_and_dt(dts=COARSE), st.integers(0, 2**32 - 1))
def test_too_fast_start_decelerates_at_max_accel(ld, seed):
    limits, dt = ld
    rng = np.random.default_rng(seed)
    p0 = rng.uniform(limits.lower, limits.upper)
    direction = rng.choice([-1.0, 1.0], size=p0.shape)
    room = np.where(direction > 0, limits.upper - p0, p0 - limits.lower)
    too_fast = np.sqrt(2 * limits.max_accel * room) + limits.max_accel * dt * rng.uniform(3, 20, size=p0.shape)
    v0 = direction * np.maximum(too_fast, limits.max_speed * rng.uniform(1.0, 3.0, size=p0.shape))
    # Brake, then come back from the overshoot.
    t_brake = np.abs(v0) / limits.max_accel
    t_back = [trapezoid_time(d, s, a) for d, s, a in zip(
        v0**2 / limits.max_accel + limits.upper - limits.lower, limits.max_speed, limits.max_accel)]
    n_ticks = int((t_brake + t_back).max() / dt) + 20
    cmds = run(Limiter(limits, dt, p0, v0), np.tile(p0, (n_ticks, 1)))
    assert np.isfinite(cmds).all()
    v = np.diff(np.vstack([p0, cmds]), axis=0) / dt
    a = np.diff(np.vstack([v0, v]), axis=0) / dt
    tol = 1e-9 * limits.max_accel + 1e-6
    assert (np.abs(a) <= limits.max_accel + tol).all()
    # Full deceleration until the velocity has turned round.
    for j in range(limits.n_joints):
        moving = v[:, j] * direction[j] > 0
        n_brake = int(np.argmin(moving)) if not moving.all() else len(moving)
        assert n_brake < len(moving)
        np.testing.assert_allclose(a[: n_brake, j], -direction[j] * limits.max_accel[j], rtol=1e-9, atol=tol[j])
    # Once every joint has turned round, all limits hold again, and it settles at the target.
    k = 1 + max(int(np.argmin(v[:, j] * direction[j] > 0)) for j in range(limits.n_joints))
    assert check_commands(cmds[k:], limits, dt, cmds[k - 1], v[k - 1]) == []
    np.testing.assert_allclose(cmds[-1], p0, rtol=0, atol=EXACT)


def test_rig_sized_stream_with_a_fixed_joint():
    # 24 joints as on a full puppet, one of them with lower == upper; seeded, long.
    rng = np.random.default_rng(24)
    n = 24
    lower = rng.uniform(-2.0, 0.0, n)
    upper = lower + rng.uniform(0.1, 3.0, n)
    upper[5] = lower[5]
    limits = Limits(lower, upper, rng.uniform(1.0, 6.0, n), rng.uniform(5.0, 60.0, n))
    dt = 0.01
    p0, v0 = feasible_state(rng, limits)
    targets = wild_targets(rng, limits, 3000)
    cmds = run(Limiter(limits, dt, p0, v0), targets)
    assert check_commands(cmds, limits, dt, p0, v0) == []
    assert (cmds[:, 5] == lower[5]).all()


@LONG
@given(limits_and_dt(dts=COARSE), st.integers(0, 2**32 - 1))
def test_lagging_limiter_rejoins_a_moving_target(ld, seed):
    limits, dt = ld
    rng = np.random.default_rng(seed)
    # Using half the limits leaves the other half to catch up with: bound the chase by a
    # rest-to-rest move across the range at that half, twice over, then check the last 2 s.
    t_chase = max(trapezoid_time(d, 0.5 * s, 0.5 * a) for d, s, a in zip(
        limits.upper - limits.lower, limits.max_speed, limits.max_accel))
    traj = feasible_trajectory(rng, limits, dt, int((2 * t_chase + 3.0) / dt), fraction=0.5, margin=1e-3)
    p0 = rng.uniform(limits.lower, limits.upper)  # not on the trajectory
    cmds = run(Limiter(limits, dt, p0), traj[2:])
    assert check_commands(cmds, limits, dt, p0) == []
    tail = slice(-int(2.0 / dt), None)
    np.testing.assert_allclose(cmds[tail], traj[2:][tail], rtol=0, atol=1e-9)


def test_target_outside_the_range_aims_at_the_clamped_target():
    limits = Limits([-1.0, -1.0], [1.0, 1.0], [2.0, 2.0], [10.0, 10.0])
    limiter = Limiter(limits, 0.01, [0.0, 0.0])
    cmds = run(limiter, np.tile([5.0, -np.inf], (300, 1)))
    assert check_commands(cmds, limits, 0.01, [0.0, 0.0]) == []
    np.testing.assert_array_equal(cmds[-1], [1.0, 0.0])  # -inf is held, not clamped


def test_non_finite_targets_hold_the_last_finite_target_and_warn_once(caplog):
    limits = Limits([-1.0] * 3, [1.0] * 3, [2.0] * 3, [10.0] * 3)
    limiter = Limiter(limits, 0.01, [0.0, 0.5, 0.0], [0.0, 0.0, 1.0])
    with caplog.at_level(logging.WARNING, logger="controller.safety"):
        first = run(limiter, np.tile([np.nan, np.nan, np.inf], (200, 1)))
        # No finite target yet: hold the present command (joint 2 brakes to a stop).
        np.testing.assert_array_equal(first[-1, :2], [0.0, 0.5])
        assert first[-1, 2] == first[-2, 2]
        second = run(limiter, np.tile([0.3, 0.2, -0.1], (200, 1)))
        np.testing.assert_array_equal(second[-1], [0.3, 0.2, -0.1])
        third = run(limiter, np.tile([np.nan, -0.4, np.inf], (200, 1)))
        np.testing.assert_array_equal(third[-1], [0.3, -0.4, -0.1])
    assert len([r for r in caplog.records if r.name == "controller.safety"]) == 1
    allcmds = np.vstack([first, second, third])
    assert np.isfinite(allcmds).all()
    assert check_commands(allcmds, limits, 0.01, [0.0, 0.5, 0.0], [0.0, 0.0, 1.0]) == []


def test_state_is_read_only_and_reset_restarts():
    limits = Limits([-1.0], [1.0], [2.0], [10.0])
    limiter = Limiter(limits, 0.01, [0.2])
    cmd = limiter.step([1.0])
    cmd[0] = 99.0  # the caller's copy; the limiter's state is untouched
    assert limiter.position[0] == pytest.approx(0.2 + 10.0 * 0.01**2)
    assert limiter.velocity[0] == pytest.approx(10.0 * 0.01)
    with pytest.raises(ValueError):
        limiter.position[0] = 0.0
    limiter.reset([-0.5], [0.1])
    np.testing.assert_array_equal(limiter.position, [-0.5])
    np.testing.assert_allclose(limiter.velocity, [0.1])
    with pytest.raises(ValueError, match="shape"):
        limiter.step([0.0, 0.0])
    with pytest.raises(ValueError, match="non-finite"):
        limiter.reset([np.nan])


# ------------------------------------------------------------------------ soft start


@SETTINGS
@given(limits_and_dt(max_joints=6), st.integers(0, 2**32 - 1), st.sampled_from([0.1, 0.5, 1.0]))
def test_soft_start_is_safe_synchronized_and_minimal(ld, seed, fraction):
    limits, dt = ld
    rng = np.random.default_rng(seed)
    span = limits.upper - limits.lower
    present = rng.uniform(limits.lower - 0.05 * span, limits.upper + 0.05 * span)  # mis-read servos too
    target = rng.uniform(limits.lower, limits.upper)
    same = rng.random(target.shape) < 0.2  # some joints already there
    present[same] = target[same]
    path = soft_start(present, target, limits, dt, fraction)
    n = path.shape[0]
    assert path.ndim == 2 and path.shape[1] == limits.n_joints and n >= 1
    assert check_commands(path, limits, dt, present, 0.0) == []
    np.testing.assert_array_equal(path[-1], target)  # exactly
    delta = target - present
    # Starts at rest: the first tick moves no more than a minimum-jerk first tick can.
    assert (np.abs(path[0] - present) <= 10.0 * np.abs(delta) / n**3 + 1e-15).all() or n == 1
    # Within the fraction of the limits (discrete differences of a smooth profile).
    v = np.diff(np.vstack([present, path]), axis=0) / dt
    assert (np.abs(v) <= fraction * limits.max_speed * (1 + 1e-9)).all()
    # Synchronized: one profile s(k) for every moving joint, reaching 1 on the last tick only.
    moving = np.abs(delta) > 1e-12
    if moving.any():
        s = (path[:, moving] - present[moving]) / delta[moving]
        np.testing.assert_allclose(s, s[:, :1] * np.ones_like(s), rtol=0, atol=1e-9)
        assert (np.diff(s[:, 0]) >= 0).all() and (s <= 1.0).all()
        assert (s[: n // 2] < 1.0).all()  # not there early (rows near the end may round to 1)
    # Minimal: one tick fewer breaks a peak bound for some joint.
    if n > 1:
        shorter = (n - 1) * dt
        dist = np.abs(delta)
        too_fast = (1.875 * dist / shorter > fraction * limits.max_speed) | (
            10 / math.sqrt(3) * dist / shorter**2 > fraction * limits.max_accel
        )
        assert too_fast.any()


def test_soft_start_already_there_is_one_tick():
    limits = Limits([-1.0, 0.0], [1.0, 2.0], [2.0, 2.0], [10.0, 10.0])
    path = soft_start([0.1, 1.0], [0.1, 1.0], limits, 0.01)
    assert path.shape == (1, 2)
    np.testing.assert_array_equal(path[0], [0.1, 1.0])


def test_soft_start_then_limiter_plays_the_show_unchanged():
    rng = np.random.default_rng(7)
    limits = Limits(-np.ones(5), np.ones(5), np.full(5, 3.0), np.full(5, 20.0))
    dt = 0.01
    show = feasible_trajectory(rng, limits, dt, 200, fraction=0.9)[1:]
    present = rng.uniform(-1, 1, 5)
    lead_in = soft_start(present, show[0], limits, dt)
    # The show starts at rest in this test, so the lead-in ends where the show begins.
    limiter = Limiter(limits, dt, present)
    cmds = run(limiter, lead_in)
    np.testing.assert_allclose(cmds, lead_in, rtol=0, atol=EXACT)


# ------------------------------------------------------------------- the checker itself


def test_check_commands_reports_each_kind_of_violation():
    limits = Limits([-1.0, -1.0], [1.0, 1.0], [1.0, 1.0], [10.0, 10.0])
    dt = 0.1
    ok = np.array([[0.0, 0.05], [0.0, 0.1], [0.0, 0.15]])
    assert check_commands(ok, limits, dt, [0.0, 0.0]) == []
    problems = check_commands(ok, limits, dt, [0.0, 0.0], start_velocity=[0.0, 0.0])
    assert problems == []
    too_fast = np.array([[0.2, 0.0]])  # 2 rad/s, and 20 rad/s^2 from rest
    msgs = check_commands(too_fast, limits, dt, [0.0, 0.0], names=["jaw", "lid"])
    assert any("jaw" in m and "speed" in m for m in msgs)
    assert any("jaw" in m and "accel" in m for m in msgs)
    assert not any("lid" in m for m in msgs)
    out = np.array([[0.0, 1.0 + 1e-6]])
    msgs = check_commands(out, limits, 1.0, [0.0, 1.0])
    assert len(msgs) == 1 and "range" in msgs[0] and "joint 1" in msgs[0]
    assert any("non-finite" in m for m in check_commands([[np.nan, 0.0]], limits, dt, [0.0, 0.0]))


def test_check_commands_lets_an_out_of_range_start_come_back_but_not_go_further():
    limits = Limits([-1.0], [1.0], [10.0], [1000.0])
    dt = 0.01
    assert check_commands([[1.2], [1.15], [1.1]], limits, dt, [1.2]) == []
    msgs = check_commands([[1.2], [1.21]], limits, dt, [1.2])
    assert len(msgs) == 1 and "range" in msgs[0]


def test_limits_validate_their_fields():
    with pytest.raises(ValueError, match="upper"):
        Limits([0.0, 0.0], [1.0], [1.0, 1.0], [1.0, 1.0])
    with pytest.raises(ValueError, match="lower > upper"):
        Limits([1.0], [0.0], [1.0], [1.0])
    with pytest.raises(ValueError, match="max_speed"):
        Limits([0.0], [1.0], [0.0], [1.0])
    with pytest.raises(ValueError, match="max_accel"):
        Limits([0.0], [1.0], [1.0], [-1.0])
    with pytest.raises(ValueError, match="non-finite"):
        Limits([0.0], [np.inf], [1.0], [1.0])
    limits = Limits([0.0], [1.0], [1.0], [1.0])
    with pytest.raises(ValueError):
        limits.lower[0] = 5.0
    with pytest.raises(ValueError, match="dt"):
        Limiter(limits, 0.0, [0.5])


def test_a_command_never_rounds_past_a_range_end():
    # Found by hypothesis: the acceleration window's bounds are sums that round, and put a command
    # 2e-16 past an upper limit of 0.99999 (tick 16 of this run).
    limits = Limits(lower=np.zeros(4), upper=np.array([0.99999, 1.0, 1.0, 1.0]),
                    max_speed=np.array([5.0, 1, 1, 1]), max_accel=np.array([179.875, 1, 1, 1]))
    rng = np.random.default_rng(41877)
    p0, v0 = feasible_state(rng, limits)
    targets = wild_targets(rng, limits, 20)
    cmds = run(Limiter(limits, 0.02, p0, v0), targets)
    assert (cmds >= limits.lower).all() and (cmds <= limits.upper).all()
    assert check_commands(cmds, limits, 0.02, p0, v0) == []
