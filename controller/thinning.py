"""Keyframe thinning: Ramer-Douglas-Peucker on a sampled curve, for linear playback.

Data form
---------
A curve is ``y (N,)`` float64 sampled at times ``t (N,)`` float64 seconds, strictly increasing
(any unit for ``y``: the tolerance is in the same one). :func:`thin` returns the indices ``(K,)``
int64 of the samples kept as linear keys, sorted, holding ``0`` and ``N - 1`` (empty for ``N = 0``).

Guarantee
---------
Between two kept samples every sample lies within ``tolerance`` of the straight line through them,
measured along ``y`` (the show's error at that sample's time, not a distance in the (t, y) plane),
with the chord computed as playback's LINEAR segment computes it (``v0 + (v1 - v0) s``,
``s = (t - t0) / (t1 - t0)``, :mod:`controller.interpolate`). So the keys hold the tolerance at every
sample given: a teach take's recorded samples, a glTF clip's grid of control ticks, key times and key
midpoints. A segment whose worst sample lies more than the tolerance off its chord is split at that
sample, the first one at the worst error, as the recursive algorithm picks; without the options below
the keys are exactly recursive RDP's.

Options, per caller:

- ``keep`` (bool (N,)) forces samples in (their segments are thinned apart).
- ``max_step`` caps the change of ``y`` between two keys: a segment that changes more (and has samples
  inside) is split at its middle. glTF export needs it: slerp takes the shorter way round, so a
  rotation key more than 180 deg from the last would turn the wrong way.
- ``balance_min_samples``: RDP peels a periodic curve (a wave, a nod) a few samples per level, which
  on a ten-minute take costs a numpy pass per few samples; with it, a segment longer than this many
  samples whose split leaves more than three quarters on one side also has that side cut at its middle
  (a key RDP might not have kept). Curves that short are thinned exactly as RDP does. Teach uses
  :data:`BALANCE_MIN_SAMPLES`; the glTF code none (its clips are seconds long, and their keys stay RDP's).

Cubic keys
----------
:func:`thin_cubic` keeps samples as ``cubic`` keys (:mod:`controller.interpolate`'s CUBIC: monotone
Hermite with Fritsch-Carlson slopes over all keys, so a key moves its neighbours' segments too, and no
chord bound holds). So the keys are verified, not trusted, as :mod:`controller.audio.jaw_keys` does:
start from the ends and the curve's turning points (a monotone cubic never passes a key, so a peak
needs one; those where RDP's linear keys turn, so noise under the tolerance seeds none), play the keys back at every sample, and add, in every segment that leaves the tolerance,
its worst sample; until none does. It ends: keys are only added, and with every sample a key the
error at the samples is the keys' own rounding. ``key_t`` / ``key_y`` are the keys as they will be
written (rounded); the error is always measured against the unrounded curve.

How: all segments are split together, level by level, so there is no recursion and each level is a
few numpy passes over the samples still in doubt (no Python loop over samples or segments).
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["BALANCE_MIN_SAMPLES", "thin", "thin_cubic"]

#: Teach's balance rule: a segment longer than this (2.56 s at 100 Hz) must shrink by a quarter each
#: level, so a periodic take does not cost a numpy pass per few samples; shorter ones are split exactly
#: as RDP does.
BALANCE_MIN_SAMPLES = 256


def thin(t, y, tolerance: float, *, keep=None, max_step: float = math.inf,
         balance_min_samples: int | None = None) -> np.ndarray:
    """Ramer-Douglas-Peucker on a curve: the indices (K,) int64 of the samples kept as linear keys.

    t : (N,) float64, seconds, strictly increasing. y : (N,) float64. tolerance : float >= 0, in y's unit.
    keep : (N,) bool or None, samples forced in. max_step : the largest change of y between two keys
    (where samples lie between them). balance_min_samples : None (exact RDP) or the length past which a
    lopsided split also cuts its long side at the middle (module docstring).
    Returns the kept indices, sorted, with 0 and N - 1 (empty for N = 0).
    """
    t = np.asarray(t, dtype=np.float64)
    v = np.ascontiguousarray(y, dtype=np.float64)
    if t.ndim != 1 or v.shape != t.shape:
        raise ValueError(f"t, y: expected two (N,) arrays, got shapes {t.shape} and {v.shape}")
    if not tolerance >= 0:
        raise ValueError(f"tolerance: {tolerance!r} must be a number >= 0")
    n = t.size
    kept = np.zeros(n, dtype=bool) if keep is None else np.array(keep, dtype=bool)
    if kept.shape != (n,):
        raise ValueError(f"keep: expected ({n},) bool, got shape {kept.shape}")
    if n == 0:
        return np.zeros(0, dtype=np.int64)
    kept[[0, -1]] = True
    anchors = np.flatnonzero(kept)
    starts, ends = anchors[:-1], anchors[1:]
    starts, ends = starts[ends - starts > 1], ends[ends - starts > 1]
    # The samples in doubt are a batch held segment by segment in time order (`idx`, `ts`, `vs`); the
    # children of a split follow each other in the same order, so dropping the new keys and the samples
    # of settled segments keeps the batch in order without sorting.
    idx = np.flatnonzero(~kept)
    ts, vs = t[idx], v[idx]
    while idx.size:
        inner = ends - starts - 1
        offsets = np.cumsum(inner) - inner  # where each segment's samples begin in the batch
        err = np.abs(vs - _chords(t, v, starts, ends, inner, ts))
        worst = np.maximum.reduceat(err, offsets)
        over = worst > tolerance
        split = over | (np.abs(v[ends] - v[starts]) > max_step)
        at = (starts + ends) // 2  # a segment that only changes too much: its middle
        at[over] = idx[_first_worst(err, worst, over, offsets, inner)]
        s, a, e, o = starts[split], at[split], ends[split], offsets[split]
        bounds = _cuts(s, a, e, balance_min_samples)
        cut, has = bounds[:, 1:4], bounds[:, 1:4] >= 0
        kept[cut[has]] = True
        still = np.repeat(split, inner)
        still[(o[:, None] + cut - s[:, None] - 1)[has]] = False
        idx, ts, vs = idx[still], ts[still], vs[still]
        starts, ends = _children(bounds)
        starts, ends = starts[ends - starts > 1], ends[ends - starts > 1]
    return np.flatnonzero(kept)


def _chords(t, v, starts, ends, inner, ts) -> np.ndarray:
    """Each batch sample's value on its segment's chord: interpolate's LINEAR expression, as playback computes it."""
    t0, v0 = t[starts], v[starts]
    s = (ts - np.repeat(t0, inner)) / np.repeat(t[ends] - t0, inner)
    return np.repeat(v0, inner) + np.repeat(v[ends] - v0, inner) * s


def _first_worst(err, worst, split, offsets, inner) -> np.ndarray:
    """Batch position of the first sample at its segment's worst error, for each segment in `split`."""
    hits = np.flatnonzero(err == np.repeat(np.where(split, worst, np.inf), inner))
    seg = np.searchsorted(offsets, hits, side="right") - 1
    return hits[np.r_[True, seg[1:] != seg[:-1]]] if hits.size else hits


def _cuts(s, at, e, balance_min_samples: int | None) -> np.ndarray:
    """Boundaries (S, 5) ``[start, middle of a long left side or -1, split sample, same on the right, end]``."""
    length = e - s
    long = length > (balance_min_samples if balance_min_samples is not None else np.iinfo(np.int64).max)
    mid_left = np.where(long & (4 * (at - s) > 3 * length), (s + at) // 2, -1)
    mid_right = np.where(long & (4 * (e - at) > 3 * length), (at + e) // 2, -1)
    return np.column_stack([s, mid_left, at, mid_right, e])


def _children(bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Start and end sample of each child segment, in batch order, from `_cuts` rows."""
    valid = bounds >= 0
    flat, row = bounds[valid], np.nonzero(valid)[0]
    same = row[1:] == row[:-1]
    return flat[:-1][same], flat[1:][same]


def thin_cubic(t, y, tolerance: float, *, key_t=None, key_y=None, keep=None) -> np.ndarray:
    """Indices (K,) int64 of the samples kept as cubic keys: played back as ``cubic`` keys
    ``(key_t[idx], key_y[idx])`` (default ``t``, ``y``: the values the file will hold, e.g. rounded;
    ``key_t`` strictly increasing) they stay within `tolerance` of ``y`` at every ``t`` (module
    docstring), or every sample is a key. Sorted, with 0 and N - 1 (empty for N = 0)."""
    from controller.interpolate import Interp, Track, sample

    t = np.asarray(t, dtype=np.float64)
    v = np.asarray(y, dtype=np.float64)
    kt = t if key_t is None else np.asarray(key_t, dtype=np.float64)
    kv = v if key_y is None else np.asarray(key_y, dtype=np.float64)
    if t.ndim != 1 or v.shape != t.shape or kt.shape != t.shape or kv.shape != t.shape:
        raise ValueError(f"t, y, key_t, key_y: expected (N,) arrays, got {t.shape}, {v.shape}, {kt.shape}, {kv.shape}")
    n = t.size
    if n < 3:
        return np.arange(n, dtype=np.int64)
    kept = np.zeros(n, dtype=bool) if keep is None else np.array(keep, dtype=bool)
    kept[[0, -1]] = True
    # a monotone cubic never passes its keys: seed the curve's peaks and troughs, as RDP's linear keys within
    # the tolerance see them (so noise below the tolerance seeds none)
    kept[_peaks(v, thin(t, v, tolerance))] = True
    while True:
        idx = np.flatnonzero(kept)
        err = np.abs(sample(Track.from_keys(kt[idx], kv[idx], Interp.CUBIC), t) - v)
        seg = np.clip(np.searchsorted(idx, np.arange(n), side="right") - 1, 0, len(idx) - 2)
        bad = (err > tolerance) & ~kept
        if not bad.any():
            return idx
        # each segment's worst sample that is not a key yet
        order = np.lexsort((-err, seg))
        order = order[bad[order]]
        first = order[np.r_[True, seg[order][1:] != seg[order][:-1]]]
        kept[first] = True


def _peaks(v: np.ndarray, rdp: np.ndarray) -> np.ndarray:
    """Samples at the curve's peaks and troughs that RDP's linear keys `rdp` turn at: each turning key's
    most extreme sample between its neighbour keys (RDP keeps a sample near a flat peak, not always on it)."""
    d = np.sign(np.diff(v[rdp]))
    turn = np.flatnonzero(d[1:] != d[:-1]) + 1  # positions in rdp
    out = np.empty(turn.size, dtype=np.int64)
    for n, k in enumerate(turn):  # one slice per peak, not per sample
        window = v[rdp[k - 1]:rdp[k + 1] + 1]
        out[n] = rdp[k - 1] + int(np.argmax(window) if d[k - 1] > 0 else np.argmin(window))
    return out
