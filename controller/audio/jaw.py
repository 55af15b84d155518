"""A jaw track from a voice: how far the mouth opens, tick by tick, from the sound's loudness.

Pipeline (each step a function over arrays; :func:`jaw_from_voice` runs them all)
-----------------------------------------------------------------------------
1. :mod:`controller.audio.envelope`: the voice band (a Butterworth band-pass), its RMS level in dBFS on hops
   of one control tick (10 ms at 100 Hz).
2. :func:`openness`: the noise gate and the curve. ``(F,)`` dB to ``(F,)`` in [0, 1]: 0 at or below
   ``threshold_db``, rising linearly in dB (loudness as heard) to 1 at the recording's full level.
3. :func:`attack_release`: the openness may rise by at most a whole range in ``attack_ms``; it falls along a
   ramp (:func:`release_ramp_s`) short enough that the jaw, following it within its limits, is shut
   ``release_ms`` after the sound stops (or as soon as the joint can close, where that is later).
4. Onto the control ticks, led by the servo's lag: the command at tick time ``t`` is the openness of the
   sound at ``t + lead_s``, so the jaw, arriving ``lead_s`` late, opens with the syllable, not after it.
   Angle = ``closed + open_fraction * (far - closed) * openness`` where ``closed`` is the rest angle (0)
   held inside the range and ``far`` the range end farther from it: closed at rest, open toward the other end.
5. :mod:`controller.audio.jaw_keys`: the angles followed within the joint's speed and acceleration limits
   (and never past its range), then thinned to cubic keys within ``tolerance_deg`` that still keep those
   limits tick by tick, as `puppetrig check` measures them.

Units: seconds, degrees (the show file's), dB. Arrays: ``level_db (F,)`` per hop, ``angle_deg (K,)`` per tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.audio.envelope import BAND_TOP_OF_NYQUIST, VOICE_BAND_HZ, band_delay_s, hop_times, rms_db, voice_band
from controller.audio.jaw_keys import FOLLOW_MARGIN, JointLimits, follow, key_indices, round_keys, slew

__all__ = ["JawOptions", "JawTrack", "JointLimits", "attack_release", "jaw_from_voice", "joint_limits",
           "openness", "release_ramp_s", "shortest_release_s"]

#: The full level is this percentile of the hops above the gate: the recording's own loud syllables open
#: the jaw as far as --open says, whatever the recording level; a few louder peaks saturate.
FULL_LEVEL_PERCENTILE = 95.0
#: The full level stays at least this far above the gate, so a recording that barely clears it (or a
#: constant tone, whose every hop is at one level) still maps onto a sensible curve.
MIN_SPAN_DB = 12.0
#: The followed jaw within this of its closed angle is shut (far below the file's last decimal).
CLOSED_EPS_DEG = 1e-9
#: The command's name for each option, for messages (a show's `from_audio` passes its own field names).
FLAGS = {"threshold_db": "--threshold-db", "attack_ms": "--attack-ms", "release_ms": "--release-ms",
         "open_fraction": "--open", "lead_ms": "--lead-ms", "tolerance_deg": "--tolerance-deg",
         "full_db": "--full-db", "band_hz": "--band"}
#: Hops of the envelope: one control tick, within these bounds (a rig at 1 kHz needs no 1 ms envelope).
HOP_BOUNDS_S = (0.005, 0.02)


@dataclass(frozen=True)
class JawOptions:
    """What a puppeteer tunes; the defaults are printed by `puppetrig jaw --help`.

    threshold_db : the noise gate, dBFS of the voice band over one hop: quieter keeps the jaw shut.
    attack_ms : the shortest time to open fully. release_ms : how soon after the sound stops the jaw is shut
        (never sooner than the joint can close: `shortest_release_s`).
    open_fraction : how far the loudest syllables open the jaw, as a fraction of the way from closed to the
        range's far end (0 .. 1].
    lead_ms : how far the motion runs ahead of the sound (the servo's lag); None: the caller's estimate.
    tolerance_deg : the keys stay within this of the followed curve at every tick.
    full_db : the level that opens the jaw by `open_fraction`; None: the recording's own loud level.
    band_hz : (low, high) Hz, the band whose level drives the joint: the voice band for a jaw; a high band
        (sibilants, 3 .. 8 kHz) or a low one (the voice's pitch and body, 80 .. 400 Hz) for lips or brows.
    """

    threshold_db: float = -40.0
    attack_ms: float = 20.0
    release_ms: float = 120.0
    open_fraction: float = 0.8
    lead_ms: float | None = None
    tolerance_deg: float = 0.5
    full_db: float | None = None
    band_hz: tuple[float, float] = VOICE_BAND_HZ

    def problems(self, labels: dict[str, str] | None = None) -> list[str]:
        """What is wrong with these options, one line each naming the option (empty when they are fine).
        labels : field -> the name a message gives it (default :data:`FLAGS`, the command's options)."""
        name = {**FLAGS, **(labels or {})}
        out = []
        for field, value, ok, allowed in (
                ("threshold_db", self.threshold_db, lambda v: -120 < v < 0, "a level in dBFS between -120 and 0"),
                ("attack_ms", self.attack_ms, lambda v: 0 <= v <= 2000, "0 .. 2000 ms"),
                ("release_ms", self.release_ms, lambda v: 0 <= v <= 5000, "0 .. 5000 ms"),
                ("open_fraction", self.open_fraction, lambda v: 0 < v <= 1, "a fraction of the range in (0, 1]"),
                ("lead_ms", self.lead_ms, lambda v: v is None or 0 <= v <= 1000, "0 .. 1000 ms"),
                ("tolerance_deg", self.tolerance_deg, lambda v: 0 < v <= 10, "a number of degrees in (0, 10]"),
                ("full_db", self.full_db, lambda v: v is None or -120 < v <= 0, "a level in dBFS up to 0")):
            if (value is not None and not math.isfinite(value)) or not ok(value):
                out.append(f"{name[field]}: {value!r} is not allowed; give {allowed}")
        lo, hi = (float(f) for f in self.band_hz)
        if not (math.isfinite(lo) and math.isfinite(hi) and 20 <= lo < hi <= 24000):
            out.append(f"{name['band_hz']}: {lo:g} .. {hi:g} Hz is not allowed; give LOW HIGH with "
                       "20 <= LOW < HIGH <= 24000")
        if not out and self.full_db is not None and self.full_db <= self.threshold_db:
            out.append(f"{name['full_db']}: {self.full_db:g} dB must be above {name['threshold_db']} "
                       f"{self.threshold_db:g} dB")
        return out

    def rate_problems(self, sr: int, labels: dict[str, str] | None = None) -> list[str]:
        """What these options cannot do with a recording at `sr` (a band above what it holds)."""
        top = BAND_TOP_OF_NYQUIST * sr
        if self.band_hz[0] >= top:
            return [f"{({**FLAGS, **(labels or {})})['band_hz']}: {self.band_hz[0]:g} Hz is above what a {sr} Hz "
                    f"recording holds (up to {top:g} Hz); give a lower band"]
        return []


@dataclass(frozen=True, eq=False)
class JawTrack:
    """The generated track and what it came from (for the report and the plot).

    key_t (K,) s and key_deg (K,): the keys (cubic); t (T,) s: the control ticks from 0; target_deg (T,): the
    led angle from the sound; angle_deg (T,): it followed within the joint's limits (what the keys hold to
    within the tolerance); hop_t (F,) s and level_db (F,): the voice band's level on the show's timeline;
    full_db: the level that opens fully; lead_s: the lead used; closed_deg, open_deg: the jaw shut and at
    --open; shortest_release_s: the soonest the joint can be shut after a sound (a longer --release-ms is kept).
    """

    key_t: np.ndarray
    key_deg: np.ndarray
    t: np.ndarray
    target_deg: np.ndarray
    angle_deg: np.ndarray
    hop_t: np.ndarray
    level_db: np.ndarray
    full_db: float
    lead_s: float
    closed_deg: float
    open_deg: float
    shortest_release_s: float = 0.0


def joint_limits(joint, dt: float) -> JointLimits:
    """A rig joint's range and limits in degrees, and which end is closed (its rest angle 0, held inside the
    range) and which is open (the end farther from it)."""
    lo, hi = math.degrees(joint.lower), math.degrees(joint.upper)
    closed = min(max(0.0, lo), hi)
    far = hi if hi - closed >= closed - lo else lo
    return JointLimits(lower_deg=lo, upper_deg=hi, max_speed_dps=math.degrees(joint.max_speed),
                       max_accel_dps2=math.degrees(joint.max_accel), dt=dt, closed_deg=closed, far_deg=far)


def openness(level_db, threshold_db: float, full_db: float) -> np.ndarray:
    """The gate and the curve: (F,) in [0, 1], 0 at or below `threshold_db`, linear in dB up to 1 at `full_db`."""
    level = np.asarray(level_db, dtype=np.float64)
    return np.clip((level - threshold_db) / (full_db - threshold_db), 0.0, 1.0)


def full_level_db(level_db, threshold_db: float) -> float:
    """The recording's loud level: :data:`FULL_LEVEL_PERCENTILE` of the hops above the gate, at least
    :data:`MIN_SPAN_DB` above it (and the gate plus that span where no hop clears it)."""
    loud = np.asarray(level_db)[np.asarray(level_db) > threshold_db]
    full = float(np.percentile(loud, FULL_LEVEL_PERCENTILE)) if loud.size else -math.inf
    return max(full, threshold_db + MIN_SPAN_DB)


def attack_release(x, hop_s: float, attack_s: float, release_s: float) -> np.ndarray:
    """``x (F,)`` in [0, 1] with its rise per hop capped at ``hop_s / attack_s`` and its fall at
    ``hop_s / release_s`` (a zero time: no cap). Starts from 0 (a closed jaw before the sound)."""
    up = hop_s / attack_s if attack_s > 0 else math.inf
    down = hop_s / release_s if release_s > 0 else math.inf
    return slew(x, up, down)


def _fastest_close_s(span_deg: float, limits: JointLimits) -> tuple[float, float, float]:
    """The follower's fastest close of `span_deg` from rest to rest, s, and the speed and acceleration it uses."""
    v, a = FOLLOW_MARGIN * limits.max_speed_dps, FOLLOW_MARGIN * limits.max_accel_dps2
    fastest = span_deg / v + v / a if span_deg > v * v / a else 2.0 * math.sqrt(span_deg / a)
    return fastest, v, a


def release_ramp_s(release_s: float, hop_s: float, span_deg: float, limits: JointLimits) -> float:
    """How long the openness takes to fall from 1 to 0 so that the followed jaw is shut `release_s` after the
    sound stops: the release less the hop the level is smeared over and the follower's lag behind a falling
    ramp (it settles about ``speed / accel`` after the ramp ends). A release shorter than the joint allows
    (:func:`shortest_release_s`) gives 0: a step down, which the follower closes as fast as it can."""
    fastest, v, a = _fastest_close_s(span_deg, limits)
    budget = release_s - hop_s
    if budget <= fastest or span_deg <= 0:
        return 0.0
    lo, hi = 0.0, budget  # ramp + lag(ramp) rises with the ramp once past the fastest close: bisect it
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        if max(mid + min(span_deg / max(mid, 1e-12), v) / a, fastest) > budget:
            hi = mid
        else:
            lo = mid
    return lo


def shortest_release_s(span_deg: float, hop_s: float, limits: JointLimits) -> float:
    """The shortest release the joint keeps: its fastest close of `span_deg` after the hop the level smears."""
    return _fastest_close_s(span_deg, limits)[0] + hop_s


def hop_length_for(sr: int, dt: float) -> int:
    """Samples per envelope hop: one control tick, held inside :data:`HOP_BOUNDS_S`."""
    lo, hi = HOP_BOUNDS_S
    return max(1, round(sr * min(max(dt, lo), hi)))


def jaw_from_voice(y, sr: int, limits: JointLimits, options: JawOptions, lead_s: float,
                   offset_s: float = 0.0) -> JawTrack:
    """The jaw track for the mono voice ``y (N,)`` at ``sr`` whose first sample plays at show time `offset_s`
    (negative: the sound starts before the show). `lead_s`: the motion's lead on the sound (``options.lead_ms``
    wins when set). Raises ValueError on options that `JawOptions.problems` refuses."""
    bad = options.problems() or options.rate_problems(sr)
    if bad:
        raise ValueError("; ".join(bad))
    if np.asarray(y).shape[0] == 0:
        raise ValueError("y: no samples; a jaw follows a sound of at least one sample")
    if options.lead_ms is not None:
        lead_s = options.lead_ms / 1000.0
    dt = limits.dt
    hop = hop_length_for(sr, dt)
    level = rms_db(voice_band(y, sr, options.band_hz), hop)
    # the band-pass is causal: its level lags the sound by the filter's delay, which comes off the hop times
    hop_t = hop_times(level.size, hop, sr) + offset_s - band_delay_s(sr, options.band_hz)
    full = options.full_db if options.full_db is not None else full_level_db(level, options.threshold_db)
    span = abs(options.open_fraction * (limits.far_deg - limits.closed_deg))
    ramp_s = release_ramp_s(options.release_ms / 1000.0, hop / sr, span, limits)
    opened = attack_release(openness(level, options.threshold_db, full), hop / sr,
                            options.attack_ms / 1000.0, ramp_s)
    # Ticks from show time 0 until the last sound has been released and the jaw has had time to stop.
    settle = options.release_ms / 1000.0 + limits.travel_time_s() + 2 * dt
    sound_end = max(offset_s + np.asarray(y).shape[0] / sr, 0.0)
    end = max(max(hop_t[-1] + hop / sr - lead_s, 0.0) + settle, sound_end)
    t = np.arange(int(math.ceil(end / dt - 1e-9)) + 1) * dt
    # Outside the sound the jaw is closed: openness 0 before its first hop and after its last.
    led = np.interp(t + lead_s, hop_t, opened, left=0.0, right=0.0)
    target = limits.closed_deg + options.open_fraction * (limits.far_deg - limits.closed_deg) * led
    angle = follow(target, limits)
    # The track ends with the sound, or once the jaw has shut after it (two closed ticks: at rest) where that is
    # later: a show made of it then neither cuts the sound short nor runs on in silence.
    ajar = np.flatnonzero(np.abs(angle - limits.closed_deg) > CLOSED_EPS_DEG)
    n = min(max(int(ajar[-1]) + 3 if ajar.size else 2, int(math.ceil(sound_end / dt - 1e-9)) + 1), t.size)
    t, target, angle = t[:n], target[:n], angle[:n]
    idx = key_indices(t, angle, options.tolerance_deg, limits)
    key_t, key_deg = round_keys(t[idx], angle[idx], limits.decimals())
    return JawTrack(key_t=key_t, key_deg=key_deg, t=t, target_deg=target, angle_deg=angle, hop_t=hop_t,
                    level_db=level, full_db=full, lead_s=lead_s, closed_deg=limits.closed_deg,
                    open_deg=limits.closed_deg + options.open_fraction * (limits.far_deg - limits.closed_deg),
                    shortest_release_s=shortest_release_s(span, hop / sr, limits))
