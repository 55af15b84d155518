"""The baked goal streams (controller/bake/codec.py): hand-worked varints and Hermite segments, and the fit's
promise (every tick decodes within the tolerance) on random smooth streams."""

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
    line = codec.segment_q16(8, 1600, 768, 1600 + 8 * 48, 768)
    assert line.tolist() == [(100 + 3 * i) * Q16 for i in range(1, 9)]
    # the cubic t^3 over 0..4 (p1 = 64 ticks, slope 0 at 0 and 48 ticks a tick at 4): i^3 at each tick
    assert codec.segment_q16(4, 0, 0, 64 * 16, 48 * 256).tolist() == [i**3 * Q16 for i in range(1, 5)]


def test_decode_of_a_hand_built_stream_then_holds():
    data = (codec.varint(codec.zigzag(2048 * 16)) + codec.varint(0)             # first knot: 2048, at rest
            + codec.varint(2) + codec.varint(codec.zigzag(16)) + codec.varint(0))  # to 2049 at rest, 2 ticks
    assert (codec.decode(data, 5) / Q16).tolist() == [2048, 2048.5, 2049, 2049, 2049]


@pytest.mark.parametrize("tol", [0.9, 0.5, 0.25])
def test_every_tick_decodes_within_the_tolerance(tol):
    rng = np.random.default_rng(int(tol * 100))
    for _ in range(5):
        n = int(rng.integers(50, 1500))
        y = np.clip(2048 + np.cumsum(np.cumsum(rng.normal(0, 0.08, size=n))), 0, 4095)
        decoded = codec.decode(codec.encode(y, tol), n) / Q16
        assert np.abs(decoded - y).max() <= tol + 1e-9


def test_a_hold_costs_a_few_bytes_however_long():
    # one segment of 4 bytes (a 2-byte length, no change of knot or slope) per 511 ticks
    assert len(codec.encode(np.full(6000, 1234.0))) == 4 + 12 * 4
