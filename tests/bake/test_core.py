"""The baked player's C core against its references: packets byte for byte against the Python Protocol 2.0 codec
(controller/dynamixel/protocol.py, which the virtual bus and the host bus use), the decoder against
controller/bake/codec.py, and the limiter, braking target, soft start and goal rounding against
controller/bake/fixed.py, integer for integer, on thousands of random streams (hypothesis)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from controller.bake import codec, fixed
from controller.dynamixel import protocol
from controller.limiter import Limiter
from controller.safety import Limits

pytestmark = pytest.mark.slow

Q = fixed.ONE_Q16
HOST_TICKS = 0.01  # the C limiter against the float one: their limits differ by the Q16 rounding only


def test_crc_and_instruction_packets_match_the_python_codec(harness):
    rng = np.random.default_rng(14)
    cases = [bytes(rng.integers(0, 256, size=int(n))) for n in rng.integers(0, 40, size=200)]
    # the byte stuffing's cases: FF FF FD in the params, at the start (after the instruction) and at the end
    cases += [b"\xff\xff\xfd", b"\xfd\xff\xff\xfd\xfd", b"\x00\xff\xff\xfd", b"\xff\xff\xfd\xff\xff\xfd"]
    lines = [f"C {c.hex()}" for c in cases] + [f"I 7 131 {c.hex()}" for c in cases] + ["I 1 255 ffff"]
    answers = harness.ask(lines)
    n = len(cases)
    assert [int(a) for a in answers[:n]] == [protocol.crc16(c) for c in cases]
    assert answers[n:2 * n] == [protocol.encode_instruction(7, 131, c).hex() for c in cases]
    assert answers[-1] == protocol.encode_instruction(1, 255, b"\xff\xff").hex()
    # a packet known from ROBOTIS' e-manual (Protocol 2.0, Ping to id 1): FF FF FD 00 01 03 00 01 19 4E
    assert harness.ask(["I 1 1 "])[0] == "fffffd0001030001194e"


def test_sync_write_of_goals_matches_the_python_codec(harness):
    rng = np.random.default_rng(15)
    lines, expected = [], []
    for _ in range(300):
        n = int(rng.integers(1, 25))
        ids = rng.choice(np.arange(0, 253), size=n, replace=False).tolist()
        values = rng.integers(-(2**31), 2**31, size=n).tolist()
        values[0] = 0xFDFFFF if rng.random() < 0.3 else values[0]  # FF FF FD inside a value: stuffed
        size = int(rng.choice([1, 2, 4]))
        values = [v % (1 << (8 * size)) for v in values]
        lines.append(f"W 116 {size} {n} " + " ".join(f"{i} {v - (1 << 32) if v >= 1 << 31 else v}"
                                                      for i, v in zip(ids, values)))
        expected.append(protocol.sync_write(116, size, {i: v.to_bytes(size, "little") for i, v in
                                                        zip(ids, values)}).hex())
    assert harness.ask(lines) == expected


# --- the limiter: C and Python integers, on random joints and target streams -----------------------------------
BATCH = 40  # streams a hypothesis example sends through one harness launch


def limiter_cases(seed: int, n: int = BATCH):
    """n random (joint, start, targets): holds, jumps and ramps, beyond the range too, from a start that may
    lie outside it; hs even (the joint's limits as the bake writes them)."""
    rng = np.random.default_rng(seed)
    cases = []
    for _ in range(n):
        lo = int(rng.integers(0, 3000 * Q))
        hi = lo + int(rng.integers(Q, 1000 * Q))
        hs = 2 * int(rng.integers(1, 4 * Q))
        joint = fixed.JointTicks(1, lo, hi, int(rng.integers(1, 60 * Q)), hs, hs + hs // 2, 0, 4095, 1)
        p0 = int(rng.integers(lo - 50 * Q, hi + 50 * Q))
        targets, at = [], p0
        for _ in range(int(rng.integers(1, 5))):
            kind, to, n_ticks = rng.integers(0, 3), int(rng.integers(lo - 20 * Q, hi + 20 * Q)), int(rng.integers(1, 31))
            targets += [at + (to - at) * (k + 1) // n_ticks for k in range(n_ticks)] if kind == 2 else [to] * n_ticks
            at = to
        cases.append((joint, p0, targets))
    return cases


def limiter_line(joint, p0, targets, follow=None) -> str:
    follow = joint.follow_q16 if follow is None else follow
    return (f"L {joint.lo_q16} {joint.hi_q16} {joint.smax_q16} {joint.hs_q16} {follow} {p0} {len(targets)} "
            + " ".join(map(str, targets)))


@settings(max_examples=50, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1))
def test_c_limiter_gives_the_python_limiters_ticks(harness, seed):
    lines, expected = [], []
    for joint, p0, targets in limiter_cases(seed):
        lines.append(limiter_line(joint, p0, targets))
        limiter = fixed.TickLimiter(joint, p0)
        expected.append(" ".join(str(limiter.step(t)) for t in targets))
        lines.append(f"B {joint.lo_q16} {joint.hi_q16} {joint.smax_q16} {joint.hs_q16} {joint.follow_q16} "
                     f"{limiter.p} {limiter.s}")
        expected.append(str(limiter.brake_target()))
    assert harness.ask(lines) == expected


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1))
def test_c_limiter_follows_the_hosts_float_limiter(harness, seed):
    """With the host's rule for a jump (a target step that changes by more than hs), the C limiter's commands
    are the host limiter's (controller/limiter.py, in ticks with dt = 1 tick) to well within a tick."""
    lines, hosts = [], []
    for joint, p0, targets in limiter_cases(seed):
        lines.append(limiter_line(joint, p0, targets, follow=joint.hs_q16))
        limits = Limits(lower=[joint.lo_q16 / Q], upper=[joint.hi_q16 / Q], max_speed=[joint.smax_q16 / Q],
                        max_accel=[joint.hs_q16 / Q])
        host = Limiter(limits, 1.0, position=[p0 / Q])
        hosts.append([host.step([t / Q])[0] for t in targets])
    for answer, host in zip(harness.ask(lines), hosts):
        assert np.abs(np.array(answer.split(), dtype=float) / Q - host).max() < HOST_TICKS


def test_soft_start_min_jerk_and_goal_rounding_match_fixed(harness):
    rng = np.random.default_rng(16)
    lines, expected = [], []
    for _ in range(300):
        n = int(rng.integers(1, 8))
        joints = [fixed.JointTicks(1, 0, 4095 * Q, int(rng.integers(1, 40 * Q)), 2 * int(rng.integers(1, 3 * Q)),
                                   0, 0, 4095, 1) for _ in range(n)]
        a, b = rng.integers(0, 4095 * Q, size=n).tolist(), rng.integers(0, 4095 * Q, size=n).tolist()
        lines.append(f"S {n} " + " ".join(f"{j.lo_q16} {j.hi_q16} {j.smax_q16} {j.hs_q16} 0 {x} {y}"
                                          for j, x, y in zip(joints, a, b)))
        expected.append(str(fixed.soft_start_ticks(joints, a, b)))
        ticks = int(rng.integers(1, 500))
        k = int(rng.integers(0, ticks + 1))
        lines.append(f"M {a[0]} {b[0]} {k} {ticks}")
        expected.append(str(fixed.min_jerk_q16(a[0], b[0], k, ticks)))
        pos = int(rng.integers(-10 * Q, 4200 * Q))
        lines.append(f"G {pos} 100 4000")
        expected.append(str(fixed.goal_ticks(pos, 100, 4000)))
    assert harness.ask(lines) == expected


def test_decoder_matches_the_python_decoder(harness):
    rng = np.random.default_rng(17)
    lines, expected = [], []
    for _ in range(40):
        n = int(rng.integers(2, 900))
        y = 2048 + np.cumsum(np.cumsum(rng.normal(0, 0.05, size=n))) + rng.integers(-1000, 1000)
        y = np.clip(y, 0, 4095)
        mask = np.zeros(n, dtype=bool)  # exact stretches: runs, landing on them from the cubic before
        for start in rng.integers(1, n, size=int(rng.integers(0, 4))):
            mask[start:start + int(rng.integers(1, 200))] = True
        goals = np.round(y * Q).astype(np.int64)
        data = codec.encode(y, float(rng.choice([0.9, 0.5])), (mask, goals))
        lines.append(f"D {n + 20} {data.hex()}")
        expected.append(" ".join(map(str, codec.decode(data, n + 20).tolist())))
    assert harness.ask(lines) == expected
