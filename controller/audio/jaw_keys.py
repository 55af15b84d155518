"""A generated angle curve made playable: followed within a joint's limits, then thinned to keys that keep them.

Data form: one joint, degrees and seconds. ``target (T,)`` and the followed ``angle (T,)`` are one value per
control tick ``t_k = k * dt`` from show time 0, the grid `puppetrig check` samples a show on; keys are indices
``(K,)`` into it, played back as ``cubic`` keys (monotone: never past a key, so never out of the range).

Why the keys are verified, not trusted: RDP (:mod:`controller.thinning`) bounds the error of straight chords,
but `check` measures speed and acceleration as differences of the ticks, and a corner between two chords, or
a cubic's bend between keys far apart, may ask more of the servo than the curve it came from. So the keys are
played back tick by tick as the show will be, and wherever they leave the tolerance or a limit, the ticks
there become keys too, until none does. Every tick a key is the followed curve itself, which keeps the limits
by construction: the loop always ends with a track that `check` passes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.interpolate import Interp, Track, sample
from controller.thinning import thin

__all__ = ["FOLLOW_MARGIN", "JointLimits", "follow", "key_indices", "round_keys"]

#: The follower keeps this fraction of the joint's speed and acceleration limits: the keys' cubic may bend a
#: little more than the curve it passes through, and the check must still find the track inside them.
FOLLOW_MARGIN = 0.9
#: Rounds of adding keys where playback leaves a limit, before every tick is made a key.
MAX_ROUNDS = 40
#: Times in the file: nine decimals (a 120 Hz tick is not a round number of milliseconds).
TIME_DECIMALS = 9


@dataclass(frozen=True)
class JointLimits:
    """One joint in degrees: its range, speed and acceleration limits, the control tick `dt` (s), and the
    angles of the jaw's closed and far (fully open) ends."""

    lower_deg: float
    upper_deg: float
    max_speed_dps: float
    max_accel_dps2: float
    dt: float
    closed_deg: float
    far_deg: float

    def travel_time_s(self) -> float:
        """Time to cross the whole range from rest to rest at the limits (speed, then the ramps of acceleration)."""
        span = self.upper_deg - self.lower_deg
        v, a = FOLLOW_MARGIN * self.max_speed_dps, FOLLOW_MARGIN * self.max_accel_dps2
        return span / v + v / a if span > v * v / a else 2.0 * math.sqrt(span / a)

    def decimals(self) -> int:
        """Decimals of a degree in the file: rounding a key by half the last place moves a tick's second
        difference by at most 2 * 10**-d / dt**2, kept under 1 % of the acceleration limit."""
        need = 200.0 / (self.dt * self.dt * self.max_accel_dps2)
        return max(2, int(math.ceil(math.log10(need))))


def _stoppable(distance: float, h: float, dt: float) -> float:
    """Largest speed for the coming tick from which the joint still stops within `distance` (deg >= 0), changing
    speed by at most `h` a tick: the exact discrete inverse of `controller.safety.max_stoppable_speed`."""
    x = max(distance, 0.0) / (h * dt)
    m = math.floor((math.sqrt(8.0 * x + 1.0) + 1.0) * 0.5)
    return h * (x / m + (m - 1.0) * 0.5)


def _follow_ticks(target, out, vmax: float, h: float, dt: float, lo: float, hi: float) -> None:
    """`follow`'s recurrence (plain Python that numba compiles): speed carries from tick to tick."""
    z = target[0]
    v = 0.0
    out[0] = z
    for k in range(1, target.shape[0]):
        d = target[k] - z
        want = min(vmax, _stop(abs(d), h, dt))
        if d < 0:
            want = -want
        v = min(max(want, v - h), v + h)
        v = min(max(v, -_stop(z - lo, h, dt)), _stop(hi - z, h, dt))
        z = min(max(z + v * dt, lo), hi)
        out[k] = z


def follow(target, limits: JointLimits) -> np.ndarray:
    """``target (T,)`` degrees followed tick by tick within :data:`FOLLOW_MARGIN` of the speed and acceleration
    limits and inside the range: each tick heads for the target as fast as it can while still able to stop on it
    (and before either range end), so a still target is reached without overshoot. Starts at ``target[0]``, at rest.
    Returns (T,) degrees."""
    target = np.ascontiguousarray(target, dtype=np.float64)
    out = np.empty_like(target)
    if target.size:
        compiled("follow")(target, out, FOLLOW_MARGIN * limits.max_speed_dps,
                           FOLLOW_MARGIN * limits.max_accel_dps2 * limits.dt, limits.dt,
                           limits.lower_deg, limits.upper_deg)
    return out


def _slew_hops(x, out, up: float, down: float) -> None:
    """`slew`'s recurrence (plain Python that numba compiles): each hop starts where the last one ended."""
    y = 0.0
    for i in range(x.shape[0]):
        v = x[i]
        y = min(v, y + up) if v > y else max(v, y - down)
        out[i] = y


def slew(x, up: float, down: float) -> np.ndarray:
    """``x (F,)`` with its rise per step capped at `up` and its fall at `down` (inf: no cap), from 0. (F,) float64."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    out = np.empty_like(x)
    compiled("slew")(x, out, float(up), float(down))
    return out


#: What `_follow_ticks` calls: `_stoppable`, or its numba build once `compiled` has made one.
_stop = _stoppable
_COMPILED: dict = {}


def compiled(name: str):
    """The recurrence `name` ("follow" or "slew") compiled by numba (imported on first use, cached on disk), or
    the plain function where numba cannot be imported: ten minutes of ticks is 60,000 steps, 0.3 s in Python."""
    global _stop
    plain = {"follow": _follow_ticks, "slew": _slew_hops}[name]
    if name not in _COMPILED:
        try:
            import numba
        except ImportError:  # a dependency, but a platform without its wheels still makes a jaw, slower
            _COMPILED[name] = plain
        else:
            jit = numba.njit(cache=True, nogil=True, error_model="numpy")
            if name == "follow" and _stop is _stoppable:
                _stop = jit(_stoppable)
            _COMPILED[name] = jit(plain)
    return _COMPILED[name]


def round_keys(t, deg, decimals: int = 4) -> tuple[np.ndarray, np.ndarray]:
    """Key times and angles as the show file writes them (times to :data:`TIME_DECIMALS`, degrees to `decimals`)."""
    return (np.round(np.asarray(t, dtype=np.float64), TIME_DECIMALS) + 0.0,
            np.round(np.asarray(deg, dtype=np.float64), decimals) + 0.0)


def key_indices(t, angle, tolerance_deg: float, limits: JointLimits) -> np.ndarray:
    """Indices (K,) of the ticks kept as cubic keys of ``angle (T,)`` (followed, so inside the limits): within
    `tolerance_deg` of it at every tick, inside the speed and acceleration limits tick by tick, and exactly
    closed wherever the curve is (a key on each end of every closed stretch)."""
    t = np.asarray(t, dtype=np.float64)
    decimals = limits.decimals()
    times, values = round_keys(t, angle, decimals)
    closed = values == round(limits.closed_deg, decimals)
    edges = closed & ~(np.r_[closed[1:], False] & np.r_[False, closed[:-1]])
    keep = edges.copy()
    # RDP on the rounded curve with room for the rounding; its keys are where the search starts.
    keep[thin(t, values, max(tolerance_deg - 10.0 ** -decimals, 0.0), keep=edges)] = True
    for _ in range(MAX_ROUNDS):
        idx = np.flatnonzero(keep)
        bad = _violations(times[idx], values[idx], t, values, tolerance_deg, limits)
        if not bad.any():
            return idx
        keep |= bad
    return np.arange(t.size)


def _violations(key_t, key_deg, t, curve, tolerance_deg: float, limits: JointLimits) -> np.ndarray:
    """(T,) bool: the ticks where cubic keys, played back on the ticks, leave the tolerance of `curve` or ask
    for more than the limits (each sample a bad difference touches)."""
    if key_t.size < 2:
        played = np.full_like(t, key_deg[0] if key_deg.size else 0.0)
    else:
        played = sample(Track.from_keys(key_t, key_deg, Interp.CUBIC), t)
    dt = limits.dt
    bad = np.abs(played - curve) > tolerance_deg
    bad |= (played < limits.lower_deg) | (played > limits.upper_deg)
    speed = np.diff(played) / dt
    fast = np.abs(speed) > limits.max_speed_dps * (1.0 - 1e-6)
    sudden = np.abs(np.diff(speed) / dt) > limits.max_accel_dps2 * (1.0 - 1e-6)
    bad[:-1] |= fast
    bad[1:] |= fast
    for shift in range(3):
        bad[shift:shift + sudden.size] |= sudden
    return bad
