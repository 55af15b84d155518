"""controller/limiter.py: the compiled per-joint kernel gives the vectorized numpy route's commands, bit for bit.

The reference (tests/controller/limiter_reference.py) is the Limiter as it was before its tick was compiled;
the limits themselves are tested in test_safety.py. Inputs vary: ranges, speeds, accelerations, rates,
starts inside and outside the range and moving, targets smooth, jumping, out of range and non-finite.
"""

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller import limiter as limiter_module
from controller.limiter import Limiter, _step_joints
from controller.safety import Limits

from .limiter_reference import NumpyLimiter

SETTINGS = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def _case(seed: int, n_joints: int, dt: float, n_ticks: int, kind: str):
    rng = np.random.default_rng(seed)
    lower = rng.uniform(-3.0, 0.5, n_joints)
    upper = lower + rng.uniform(1e-3, 4.0, n_joints)
    limits = Limits(lower=lower, upper=upper, max_speed=rng.uniform(0.1, 20.0, n_joints),
                    max_accel=rng.uniform(0.5, 500.0, n_joints))
    start = rng.uniform(lower - 0.3, upper + 0.3)  # some joints start a little outside
    velocity = rng.normal(0.0, 1.0, n_joints) * (rng.random(n_joints) < 0.5)
    t = np.arange(n_ticks)[:, None] * dt
    if kind == "smooth":
        targets = 0.5 * (lower + upper) + 0.6 * (upper - lower) * np.sin(rng.uniform(0.1, 8.0, n_joints) * t)
    elif kind == "jumps":
        targets = np.repeat(rng.uniform(lower - 1, upper + 1, (n_ticks // 10 + 1, n_joints)), 10, axis=0)[:n_ticks]
    else:  # noise with holes
        targets = rng.uniform(lower - 1, upper + 1, (n_ticks, n_joints))
        holes = rng.random(targets.shape) < 0.05
        targets[holes] = rng.choice([np.nan, np.inf, -np.inf], size=int(holes.sum()))
    return limits, start, velocity, targets


@SETTINGS
@given(seed=st.integers(0, 2**32 - 1), n_joints=st.integers(1, 32),
       dt=st.sampled_from([0.001, 0.005, 0.01, 1 / 60, 0.02]), kind=st.sampled_from(["smooth", "jumps", "noise"]))
def test_the_compiled_tick_equals_the_numpy_route(seed, n_joints, dt, kind):
    limits, start, velocity, targets = _case(seed, n_joints, dt, 300, kind)
    fast = Limiter(limits, dt, position=start, velocity=velocity)
    reference = NumpyLimiter(limits, dt, position=start, velocity=velocity)
    for k, target in enumerate(targets):
        a, b = fast.step(target), reference.step(target)
        assert np.array_equal(a, b), f"tick {k}: {a - b}"
        if k == 150:  # a restart mid-stream, as torque-on does for some joints
            mask = np.arange(n_joints) % 2 == 0
            fast.reset_joints(mask, start)
            reference.reset_joints(mask, start)
    assert np.array_equal(fast.position, reference.position)
    assert np.array_equal(fast.velocity, reference.velocity)


def test_the_plain_python_kernel_is_the_same_code(monkeypatch):
    """Without numba the limiter runs `_step_joints` itself, uncompiled, and gives the same commands."""
    limits, start, velocity, targets = _case(7, 5, 0.01, 200, "noise")
    compiled = Limiter(limits, 0.01, position=start, velocity=velocity)
    monkeypatch.setattr(limiter_module, "_KERNEL", _step_joints)
    plain = Limiter(limits, 0.01, position=start, velocity=velocity)
    assert plain._kernel is _step_joints and compiled._kernel is not _step_joints
    for target in targets:
        assert np.array_equal(compiled.step(target), plain.step(target))


def test_a_position_handed_out_stays_what_it_was():
    limits, start, velocity, targets = _case(3, 4, 0.01, 5, "smooth")
    lim = Limiter(limits, 0.01, position=start)
    before = lim.position
    snapshot = before.copy()
    lim.step(targets[1])
    assert np.array_equal(before, snapshot)
