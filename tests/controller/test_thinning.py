"""Keyframe thinning (`controller.thinning.thin`), the one RDP that teach takes and glTF clips share.

The reference is independent of the batched implementation: a plain recursive Ramer-Douglas-Peucker
written out here (vertical distance, the first sample at the worst error, playback's chord expression),
with forced keys and the largest step; the tolerance is checked with `np.interp` through the kept keys.
"""

from __future__ import annotations

import math
from itertools import pairwise

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.thinning import BALANCE_MIN_SAMPLES, thin

#: Seeded: the same examples every run (numpy's generator takes the drawn seed).
SEEDED = settings(max_examples=80, deadline=None, derandomize=True)
KINDS = ["smooth", "noisy", "steps", "walk", "levels"]


def rdp_segment(t, y, tol, max_step, lo, hi) -> list[int]:
    """Recursive RDP of samples lo..hi (both kept): split at the first worst sample past `tol`, else at
    the middle where the ends differ by more than `max_step`."""
    if hi - lo < 2:
        return [lo, hi] if hi > lo else [lo]
    inside = np.arange(lo + 1, hi)
    chord = y[lo] + (y[hi] - y[lo]) * ((t[inside] - t[lo]) / (t[hi] - t[lo]))
    err = np.abs(y[inside] - chord)
    worst = int(np.argmax(err))
    if err[worst] > tol:
        split = lo + 1 + worst
    elif abs(y[hi] - y[lo]) > max_step:
        split = (lo + hi) // 2
    else:
        return [lo, hi]
    return rdp_segment(t, y, tol, max_step, lo, split)[:-1] + rdp_segment(t, y, tol, max_step, split, hi)


def rdp_reference(t, y, tol, keep=None, max_step=math.inf) -> list[int]:
    n = len(t)
    if n == 0:
        return []
    anchors = sorted({0, n - 1} | set(np.flatnonzero(keep).tolist() if keep is not None else []))
    out = [0]
    for a, b in pairwise(anchors):
        out += rdp_segment(t, y, tol, max_step, a, b)[1:]
    return out


def random_curve(rng, n, kind):
    """Times (n,) strictly increasing (even or jittered) and values (n,): smooth, noisy, steps, walk, or
    levels (a few whole numbers at whole seconds: many errors exactly equal, so the tie rule decides)."""
    if kind == "levels":
        return np.arange(float(n)), rng.integers(0, 3, n).astype(float)
    t = np.arange(n) / 100.0 if rng.random() < 0.5 else np.cumsum(rng.uniform(0.001, 0.02, n))
    y = rng.uniform(1, 60) * np.sin(2 * np.pi * rng.uniform(0.1, 3) * t + rng.uniform(0, 6))
    if kind == "noisy":
        y = y + rng.normal(0, 0.3, n)
    elif kind == "steps":
        y = np.round(y / 10) * 10
    elif kind == "walk":
        y = np.cumsum(rng.normal(0, 1, n))
    return t, y


def lerp_error(t, y, idx) -> float:
    return float(np.max(np.abs(np.interp(t, t[idx], y[idx]) - y), initial=0.0))


@settings(max_examples=30, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, 400))
def test_thin_is_recursive_rdp(seed, n):
    rng = np.random.default_rng(seed)
    for kind in KINDS:  # every kind, tolerance and step on each drawn curve length, forced keys or not
        for tol in (0.0, 0.05, 3.0):
            for max_step in (math.inf, 1.0, 40.0):
                t, y = random_curve(rng, n, kind)
                keep = rng.random(n) < 0.03 if rng.random() < 0.5 else None
                idx = thin(t, y, tol, keep=keep, max_step=max_step)
                assert idx.dtype == np.int64
                assert idx.tolist() == rdp_reference(t, y, tol, keep, max_step), (kind, tol, max_step)


@SEEDED
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(1, 3000),
       kind=st.sampled_from(KINDS), tol=st.floats(0, 3),
       balance=st.sampled_from([None, 16, BALANCE_MIN_SAMPLES]), max_step=st.sampled_from([math.inf, 5.0]))
def test_thin_holds_the_tolerance_at_every_sample(seed, n, kind, tol, balance, max_step):
    rng = np.random.default_rng(seed)
    t, y = random_curve(rng, n, kind)
    keep = rng.random(n) < 0.01
    idx = thin(t, y, tol, keep=keep, max_step=max_step, balance_min_samples=balance)
    assert idx[0] == 0 and idx[-1] == n - 1 and np.all(np.diff(idx) > 0)
    assert set(np.flatnonzero(keep)) <= set(idx.tolist())
    assert lerp_error(t, y, idx) <= tol + 1e-9
    big = np.abs(np.diff(y[idx])) > max_step
    assert np.all(np.diff(idx)[big] == 1)  # a larger step only between neighbouring samples


@settings(max_examples=30, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(2, BALANCE_MIN_SAMPLES + 1))
def test_balance_changes_nothing_up_to_its_length(seed, n):
    rng = np.random.default_rng(seed)
    for kind in KINDS:
        for tol in (0.0, 0.05, 0.5):
            t, y = random_curve(rng, n, kind)
            assert thin(t, y, tol, balance_min_samples=BALANCE_MIN_SAMPLES).tolist() == rdp_reference(t, y, tol)


def test_balance_cuts_a_long_periodic_curve_in_few_levels():
    """A wave: RDP peels it a few samples per split; the middle cuts keep the key count near RDP's."""
    t = np.arange(6000) / 100.0
    y = 60 * np.sin(2 * np.pi * 0.2 * t + 1.0)
    exact = thin(t, y, 0.5)
    balanced = thin(t, y, 0.5, balance_min_samples=BALANCE_MIN_SAMPLES)
    assert exact.tolist() == rdp_reference(t, y, 0.5)
    assert balanced.size <= 1.05 * exact.size
    assert lerp_error(t, y, balanced) <= 0.5 + 1e-9


def test_thin_by_hand_and_edges():
    t = np.arange(5.0)
    assert thin(t, [0, 1, 2, 1, 0], 0.2).tolist() == [0, 2, 4]
    assert thin(t, [0, 0, 0.3, 0, 0], 0.3).tolist() == [0, 4]  # exactly at the tolerance is inside it
    assert thin(t, [0, 0, 0.3, 0, 0], 0.1).tolist() == [0, 1, 2, 3, 4]
    assert thin(t, [0, 1, 2, 3, 4], 0.0, max_step=1.5).tolist() == [0, 1, 2, 3, 4]
    assert thin(t[:4], [0, 1, 2, 3], 0.0, max_step=2.5).tolist() == [0, 1, 3]  # the middle rounds down
    assert thin(t, [0, 1, 2, 3, 4], 0.0, keep=[False, False, False, True, False]).tolist() == [0, 3, 4]
    assert thin([0.0, 0.1, 1.0], [0.0, 1.0, 10.0], 1e-9).tolist() == [0, 2]  # times, not indices
    assert thin([], [], 0.1).tolist() == [] and thin([0.5], [1.0], 0.1).tolist() == [0]


def test_thin_refuses_bad_arguments():
    with pytest.raises(ValueError, match="tolerance"):
        thin([0.0, 1.0], [0.0, 1.0], -1.0)
    with pytest.raises(ValueError, match="tolerance"):
        thin([0.0, 1.0], [0.0, 1.0], math.nan)
    with pytest.raises(ValueError, match=r"shapes \(2,\) and \(3,\)"):
        thin([0.0, 1.0], [0.0, 1.0, 2.0], 0.1)
    with pytest.raises(ValueError, match="keep"):
        thin([0.0, 1.0], [0.0, 1.0], 0.1, keep=[True])
