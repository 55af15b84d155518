"""Show keys as the import writes them: rounded to what they mean, and fitted as linear or cubic keys.

Data form: one joint's angle curve ``curve (G,)`` degrees on the clip's sample grid ``grid (G,)`` s
(:func:`controller.gltf.anim.clip_grid`); keys ``(times (K,), degrees (K,))`` as the show file holds them.

Rounding
--------
glTF stores times and quaternions as float32, so a clip's key at 1/24 s reads 0.04166661947965622 and a
joint at rest -1e-15 deg. The show gets what they mean:

- times to :data:`TIME_DECIMALS` (0.1 ms, a hundredth of a 100 Hz control tick), so the clip's end
  (7.1999998 s in float32) is the show's last key exactly (7.2); grid samples that round to one time
  are one candidate key (a control tick and a float32 key time a few ns apart);
- degrees to :func:`degree_decimals` of the tolerance (0.01 deg for the default 0.25: a ninth of a
  servo tick); the clip's own exact keys keep what exactness needs (:func:`exact_keys_rounded`:
  degrees to :data:`EXACT_DECIMALS`, times to as many decimals as their slope asks, 4 to 7).

The error the rounding adds is inside the tolerance: linear keys are thinned with room for it (half a
unit of the last decimal, and the steepest slope times half a time unit, which bounds how far a chord
moves when its ends do); cubic keys are played back as rounded (:func:`controller.thinning.thin_cubic`).

Fitting
-------
:func:`fitted_keys`: the fewer of linear keys (:func:`controller.thinning.thin`, RDP) and cubic keys
(``thin_cubic``) within the tolerance at every sample. A clip exported from a show (``puppetrig preview
SHOW --out x.glb``) holds a LINEAR key every sample; re-fitted, a 7-key cubic track comes back as about
7 cubic keys, not hundreds of linear ones.
"""

from __future__ import annotations

import math

import numpy as np

#: Decimals of the show's key times: 0.1 ms.
TIME_DECIMALS = 4
#: Decimals of the degrees of the clip's own keys (kept where exact within EXACT_TOLERANCE_DEG = 1e-4).
EXACT_DECIMALS = 5
#: The most time decimals the clip's own keys get (float32 holds a time of seconds to ~1e-7 s).
EXACT_TIME_DECIMALS = 7


def degree_decimals(tolerance_deg: float) -> int:
    """Decimals for thinned keys' degrees: 0.01, or finer so that a unit stays a tenth of the tolerance."""
    return max(2, math.ceil(-math.log10(tolerance_deg / 10.0)))


def round_keys(times, degrees, decimals: int, time_decimals: int = TIME_DECIMALS) -> tuple[np.ndarray, np.ndarray]:
    """Key times to `time_decimals` and degrees to `decimals` (no -0.0)."""
    return (np.round(np.asarray(times, dtype=np.float64), time_decimals) + 0.0,
            np.round(np.asarray(degrees, dtype=np.float64), decimals) + 0.0)


def exact_keys_rounded(times, degrees, budget_deg: float) -> tuple[np.ndarray, np.ndarray]:
    """The clip's own keys rounded within `budget_deg` (a quarter of EXACT_TOLERANCE_DEG, say): degrees to
    EXACT_DECIMALS, times to TIME_DECIMALS or as many more as the steepest key-to-key slope needs for
    the time rounding to move the curve less than the budget, at most EXACT_TIME_DECIMALS."""
    times, degrees = np.asarray(times, dtype=np.float64), np.asarray(degrees, dtype=np.float64)
    slope = float(np.max(np.abs(np.diff(degrees) / np.diff(times)), initial=0.0)) if len(times) > 1 else 0.0
    need = math.ceil(math.log10(0.5 * slope / budget_deg)) if slope > 0 else TIME_DECIMALS
    rounded = round_keys(times, degrees, EXACT_DECIMALS, min(max(need, TIME_DECIMALS), EXACT_TIME_DECIMALS))
    if np.any(np.diff(rounded[0]) <= 0):  # keys closer than the decimals: keep the file's times
        return times, rounded[1]
    return rounded


def fitted_keys(grid: np.ndarray, curve: np.ndarray, tolerance_deg: float) -> tuple[np.ndarray, np.ndarray, str]:
    """Rounded keys (times, degrees) and their interp ("linear" | "cubic") within `tolerance_deg` of the
    curve at every sample (module docstring)."""
    from controller.thinning import thin, thin_cubic

    decimals = degree_decimals(tolerance_deg)
    key_t, key_y = round_keys(grid, curve, decimals)
    first = np.r_[True, np.diff(key_t) > 0]  # samples that round to one time: one candidate
    t, y, key_t, key_y = grid[first], curve[first], key_t[first], key_y[first]
    slope = float(np.max(np.abs(np.diff(y) / np.diff(t)), initial=0.0))
    room = 0.5 * 10.0 ** -decimals + slope * 0.5 * 10.0 ** -TIME_DECIMALS
    linear = thin(t, y, max(tolerance_deg - room, 0.0))
    cubic = thin_cubic(t, y, tolerance_deg, key_t=key_t, key_y=key_y)
    if len(cubic) < len(linear):
        return key_t[cubic], key_y[cubic], "cubic"
    return key_t[linear], key_y[linear], "linear"


def played(times: np.ndarray, degrees: np.ndarray, interp: str, t: np.ndarray) -> np.ndarray:
    """Keys played back at times t (T,) as the show in-betweens them (step holds, linear, cubic; held at the ends)."""
    if interp == "step":
        return degrees[np.clip(np.searchsorted(times, t, side="right") - 1, 0, None)]
    if interp == "cubic" and len(times) > 1:
        from controller.interpolate import Interp, Track, sample

        return sample(Track.from_keys(times, degrees, Interp.CUBIC), t)
    return np.interp(t, times, degrees)
