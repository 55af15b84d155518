"""The baked goal streams (controller/bake/codec.py): hand-worked varints, Hermite segments and runs, and the
fit's promises (every tick decodes within the tolerance; the ticks marked exact decode to their goals exactly)
on random smooth streams."""

from __future__ import annotations

import numpy as np
import pytest

from controller.bake import codec

Q16 = 65536


@pytest.mark.parametrize("n, encoded", [(0, b"\x00"), (1, b"\x01"), (127, b"\x7f"), (128, b"\x80\x01"),
                                        (300, b"\xac\x02")])
def test_varints_are_leb128(n, encoded):
    assert codec.varint(n) == encoded


@pytest.mark.parametrize("n, z", [(0, 0), (-1, 1), (1, 2), (-2, 3), (2, 4)])
def test_zigzag(n, z):
    assert codec.zigzag(n) == z


def test_a_segment_is_the_cubic_hermite_through_its_knots():
    # from rest at 0 to rest at 1 tick (16 in Q4) over 2 ticks: smoothstep, 0.5 tick halfway, then exactly 1
    assert codec.segment_q16(2, 0, 0, 16, 0).tolist() == [Q16 // 2, Q16]
    # a straight line at 3 ticks a tick (768 in Q8) from 100 ticks: exact at every tick
    line = codec.segment_q16(8, 100 * Q16, 768, 1600 + 8 * 48, 768)
    assert line.tolist() == [(100 + 3 * i) * Q16 for i in range(1, 9)]
    # the cubic t^3 over 0..4 (p1 = 64 ticks, slope 0 at 0 and 48 ticks a tick at 4): i^3 at each tick
    assert codec.segment_q16(4, 0, 0, 64 * 16, 48 * 256).tolist() == [i**3 * Q16 for i in range(1, 5)]
    # from a start off the knot grid (a tenth of a tick above 0) to rest at 1 tick over 2 ticks
    assert codec.segment_q16(2, Q16 // 10, 0, 16, 0).tolist() == [round((0.1 + 1) / 2 * Q16), Q16]


def test_a_run_is_the_exact_constant_second_difference():
    # from 10 ticks at 2 ticks a tick, 1/4 tick a tick^2: 12.25, 14.75, 17.5
    assert (codec.run_q16(3, 10 * Q16, 2 * Q16, Q16 // 4) / Q16).tolist() == [12.25, 14.75, 17.5]


def test_decode_of_a_hand_built_stream_then_holds():
    data = (codec.varint(codec.zigzag(2048 * 16)) + codec.varint(0)             # first knot: 2048, at rest
            + codec.varint(2 << 1) + codec.varint(codec.zigzag(16)) + codec.varint(0))  # to 2049 at rest, 2 ticks
    assert (codec.decode(data, 5) / Q16).tolist() == [2048, 2048.5, 2049, 2049, 2049]


def test_decode_of_a_hand_built_stream_with_a_run():
    # at rest at 100 ticks; a run of 3 ticks at +1 tick a tick^2 (steps 1, 2, 3); a run of 2 ticks at -1 (steps
    # 2, 1); then a cubic of 2 ticks to 110 ticks at rest from the knot the runs left: 109 ticks, slope
    # (2 * 1 + -1) / 2 = 0.5 tick a tick (128 in Q8)
    data = (codec.varint(codec.zigzag(100 * 16)) + codec.varint(0)
            + codec.varint(3 << 1 | codec.RUN) + codec.varint(codec.zigzag(Q16))
            + codec.varint(2 << 1 | codec.RUN) + codec.varint(codec.zigzag(-2 * Q16))
            + codec.varint(2 << 1 | codec.CUBIC) + codec.varint(codec.zigzag(16)) + codec.varint(codec.zigzag(-128)))
    decoded = codec.decode(data, 9) / Q16
    assert decoded[:6].tolist() == [100, 101, 103, 106, 108, 109]
    # the cubic at t = 1/2: h00 = h01 = 1/2, h10 = 1/8 times L m0 = 1, h11 times m1 = 0: 54.5 + 0.125 + 55
    assert decoded[6:].tolist() == [109.625, 110, 110]


@pytest.mark.parametrize("tol", [0.9, 0.5, 0.25])
def test_every_tick_decodes_within_the_tolerance(tol):
    rng = np.random.default_rng(int(tol * 100))
    for _ in range(5):
        n = int(rng.integers(50, 1500))
        y = np.clip(2048 + np.cumsum(np.cumsum(rng.normal(0, 0.08, size=n))), 0, 4095)
        decoded = codec.decode(codec.encode(y, tol), n) / Q16
        assert np.abs(decoded - y).max() <= tol + 1e-9


def test_ticks_marked_exact_decode_to_their_goals_exactly():
    rng = np.random.default_rng(3)
    n = 800
    goals = (2048 * Q16 + np.cumsum(np.cumsum(rng.integers(-3000, 3000, size=n)))).astype(np.int64)
    mask = np.zeros(n, dtype=bool)
    mask[200:400] = mask[600:650] = True
    decoded = codec.decode(codec.encode(goals / Q16, 0.5, (mask, goals)), n)
    assert (decoded[mask] == goals[mask]).all()
    assert np.abs(decoded[~mask] - goals[~mask]).max() <= 0.5 * Q16


def test_a_hold_costs_a_few_bytes_however_long():
    # one segment of 4 bytes (a 2-byte length, no change of knot or slope) per 511 ticks
    assert len(codec.encode(np.full(6000, 1234.0))) == 4 + 12 * 4
