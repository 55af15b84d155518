"""The fit of a joint's stream (controller/bake/fit.py): the whole-stream limiter against the step-by-step one
(controller/bake/fixed.py) and the C core (tests/bake/harness.c), and a show that rides the rig's limits baked
into streams that never exceed them by one Q16 unit, which the C limiter at the rig's limits passes unchanged."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.bake import bake, codec, fit, fixed
from controller.show import load_show
from tests.bake.stress import STRESS

ROOT = Path(__file__).resolve().parents[2]
Q = fixed.ONE_Q16


def test_brake_rooms_are_the_integer_ones():
    rng = np.random.default_rng(5)
    for hs in (2, 67108, 2 * int(rng.integers(1, 4 * Q))):
        q = np.concatenate([np.arange(200), rng.integers(0, 4000 * Q, size=2000)]).astype(np.int64)
        assert fit.brake_rooms(q, hs).tolist() == [fixed.brake_room(int(v), hs) for v in q]


def step_by_step(targets, joint) -> list[int]:
    limiter = fixed.TickLimiter(joint, int(np.clip(targets[0], joint.lo_q16, joint.hi_q16)))
    return [limiter.step(int(t)) for t in targets]


def test_track_is_the_limiter_tick_by_tick():
    """Random streams that hold, move within the limits, exceed them and leave the range: the whole-stream
    limiter gives the step-by-step limiter's every command."""
    rng = np.random.default_rng(6)
    for _ in range(30):
        hs = 2 * int(rng.integers(Q // 8, 2 * Q))
        joint = fixed.JointTicks(1, 1000 * Q, 3000 * Q, int(rng.integers(5 * Q, 30 * Q)), hs, hs + hs // 2, 0, 4095, 1)
        n = int(rng.integers(50, 600))
        accel = rng.normal(0, hs / Q * float(rng.choice([0.3, 1.0, 2.0])), size=n)
        accel[rng.random(n) < 0.7] = 0  # stretches at constant speed, some at rest
        y = np.clip(2000 + np.cumsum(np.cumsum(accel)), 900, 3100)
        targets = codec.decode(codec.encode(y, float(rng.choice([0.9, 0.25]))), n)
        assert fit.track(targets, joint).tolist() == step_by_step(targets, joint)


@pytest.fixture(scope="module")
def stress(tmp_path_factory):
    path = tmp_path_factory.mktemp("stress") / "stress.yaml"
    path.write_text(STRESS.format(rig=ROOT / "configs" / "rigs" / "arm3.yaml"))
    return bake(load_show(path))


def test_a_show_riding_its_limits_decodes_within_them_exactly(stress):
    for j, (stream, joint) in enumerate(zip(stress.streams, stress.joints)):
        decoded = codec.decode(stream, stress.n_ticks)
        step = np.diff(decoded, prepend=decoded[:1])  # from rest before tick 0, where the limiter starts
        assert np.abs(step).max() <= joint.smax_q16
        assert np.abs(np.diff(step, prepend=0)).max() <= joint.hs_q16
        assert joint.lo_q16 <= decoded.min() and decoded.max() <= joint.hi_q16
        assert fit.track(decoded, joint).tolist() == decoded.tolist()
        assert np.abs(decoded / Q - stress.raw_ticks[:, j]).max() < fit.VERIFY_TICKS


@pytest.mark.slow
def test_the_c_limiter_at_the_rigs_limits_passes_the_stream_unchanged(stress, harness):
    lines, expected = [], []
    for stream, joint in zip(stress.streams, stress.joints):
        decoded = codec.decode(stream, stress.n_ticks).tolist()
        lines.append(f"L {joint.lo_q16} {joint.hi_q16} {joint.smax_q16} {joint.hs_q16} {joint.follow_q16} "
                     f"{decoded[0]} {len(decoded)} " + " ".join(map(str, decoded)))
        expected.append(" ".join(map(str, decoded)))
    assert harness.ask(lines) == expected
