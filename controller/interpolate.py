"""In-betweening of one keyframed track: key arrays in, values at sample times out.

Data form
---------
A :class:`Track` is one joint's keys as parallel arrays of length ``K >= 1``:

- ``times (K,) float64``: key times, strictly increasing;
- ``values (K,) float64``: key values;
- ``interp (K,) int``: :class:`Interp` code of the segment from key ``k`` to key ``k + 1``
  (the last entry is unused);
- ``handle_in (K, 2) float64`` and ``handle_out (K, 2) float64``: ``[dt, dvalue]`` offsets of
  each key's left and right bezier handle from the key; a row of NaN means "automatic".

Sample times are a float array of any shape (usually ``t (T,)``); every function returns an
array of the same shape. Units are the caller's: the show passes radians and seconds, so a
first derivative is rad/s and a second rad/s^2. Everything is vectorized over sample times
(``searchsorted`` finds each sample's segment; the only Python loops run over the five
segment kinds and over the iterations of the bezier time solve).

Conventions
-----------
- Before the first key a track holds its first value, at and after the last key its last
  value (the caller wraps ``t`` for looping shows). Derivatives there are 0.
- Sample ``t`` with ``times[k] <= t < times[k + 1]`` belongs to segment ``k``: a STEP segment
  jumps to the next key's value exactly at that key's time, and derivatives at a key time
  are the right-hand ones (from the segment that starts there).
- Segment kinds, with ``s = (t - t0) / (t1 - t0)`` in ``[0, 1)``:

  STEP      ``v0``;
  LINEAR    ``v0 + (v1 - v0) s``;
  CUBIC     cubic Hermite with the Fritsch-Carlson slopes :func:`pchip_slopes` taken over
            all keys of the track, so an all-CUBIC track is scipy's ``PchipInterpolator``
            through its keys and never overshoots them (Fritsch & Carlson, "Monotone
            piecewise cubic interpolation", SIAM J. Numer. Anal. 17(2), 1980);
  BEZIER    Blender F-curve bezier: a 2-D cubic through ``P0 = (t0, v0)``,
            ``P1 = P0 + handle_out[k]``, ``P2 = P3 + handle_in[k + 1]``, ``P3 = (t1, v1)``,
            solved for the curve parameter at each sample time;
  MIN_JERK  ``v0 + (v1 - v0)(10 s^3 - 15 s^4 + 6 s^5)`` (Flash & Hogan, "The coordination
            of arm movements", J. Neurosci. 5(7), 1985).

- Bezier handles are corrected as Blender does before evaluating (``sort_time_fcurve`` and
  ``BKE_fcurve_correct_bezpart`` in ``blenkernel/intern/fcurve.cc``): a handle on the wrong
  side of its key has its time offset clamped to 0, and a handle whose time offset is longer
  than the segment is shrunk, both components by the same factor, to the segment's length.
  So the out handle's dt lies in ``[0, t1 - t0]``, the in handle's in ``[-(t1 - t0), 0]``,
  and time along the curve never runs backwards. An automatic (NaN) handle is the cubic's:
  out ``(dt/3, m_k dt/3)``, in ``(-dt/3, -m_{k+1} dt/3)`` with ``m = pchip_slopes``, so a
  BEZIER segment with automatic handles equals a CUBIC one.
- Ease presets (:data:`controller.bezier.EASE_HANDLES`) are bezier handles, given as the CSS ``cubic-bezier``
  inner control points P1 and P2 in segment-normalized (time, value) fractions.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np

from controller.bezier import bezier_controls, bezier_segment

__all__ = [
    "Interp",
    "Track",
    "pchip_slopes",
    "sample",
    "sample_derivative",
]


class Interp(enum.IntEnum):
    """How a segment in-betweens from its key to the next (stored per key in ``Track.interp``)."""

    STEP = 0
    LINEAR = 1
    CUBIC = 2
    BEZIER = 3
    MIN_JERK = 4


@dataclass(frozen=True, eq=False)
class Track:
    """One joint's keys (see the module docstring for the data form).

    Parameters
    ----------
    times : (K,) float64
        Key times, strictly increasing, ``K >= 1``.
    values : (K,) float64
        Key values.
    interp : (K,) int
        :class:`Interp` code of the segment from key ``k`` to ``k + 1``; the last entry is unused.
    handle_in, handle_out : (K, 2) float64
        ``[dt, dvalue]`` offsets of each key's left / right bezier handle; a NaN row is automatic.

    The arrays are copied and made read-only; the Fritsch-Carlson slopes and the corrected
    bezier control points are derived once here. :meth:`from_keys` fills defaults.
    """

    times: np.ndarray
    values: np.ndarray
    interp: np.ndarray
    handle_in: np.ndarray
    handle_out: np.ndarray
    slopes: np.ndarray = field(init=False, repr=False)
    """(K,) float64: :func:`pchip_slopes` of the keys."""
    bezier_controls: np.ndarray = field(init=False, repr=False)
    """(K-1, 4) float64 per segment: ``[a, b, y1, y2]``, the corrected out handle's time as a
    fraction ``a`` of the segment, the in handle's as ``-b``, and the values of P1 and P2."""

    def __post_init__(self) -> None:
        times = _as_float_array(self.times, "times", ndim=1)
        n_keys = times.shape[0]
        if n_keys < 1:
            raise ValueError("Track.times is empty: a track needs at least one key")
        values = _as_float_array(self.values, "values", shape=(n_keys,))
        interp = np.array(self.interp, dtype=np.int64, copy=True)
        if interp.shape != (n_keys,):
            raise ValueError(f"Track.interp: expected shape ({n_keys},), got {interp.shape}")
        handle_in = _as_float_array(self.handle_in, "handle_in", shape=(n_keys, 2), allow_nan=True)
        handle_out = _as_float_array(
            self.handle_out, "handle_out", shape=(n_keys, 2), allow_nan=True
        )
        steps = np.diff(times)
        if np.any(steps <= 0.0):
            k = int(np.argmax(steps <= 0.0))
            raise ValueError(
                f"Track.times must be strictly increasing: key {k} is at {times[k]!r} and key "
                f"{k + 1} at {times[k + 1]!r}; give every key a later time than the one before"
            )
        valid = np.isin(interp[:-1], [int(code) for code in Interp])
        if not np.all(valid):
            k = int(np.argmin(valid))
            raise ValueError(
                f"Track.interp[{k}] = {interp[k]} is not an Interp code; use one of "
                + ", ".join(f"{code.value} ({code.name})" for code in Interp)
            )
        for name, handles in (("handle_in", handle_in), ("handle_out", handle_out)):
            nan = np.isnan(handles)
            partial = nan.any(axis=1) & ~nan.all(axis=1)
            if np.any(partial):
                k = int(np.argmax(partial))
                raise ValueError(
                    f"Track.{name}[{k}] = {handles[k].tolist()} is half NaN; give both [dt, dvalue]"
                    " or NaN for both (automatic)"
                )
        slopes = pchip_slopes(times, values)
        controls = bezier_controls(times, values, slopes, handle_in, handle_out)
        for name, array in (
            ("times", times),
            ("values", values),
            ("interp", interp),
            ("handle_in", handle_in),
            ("handle_out", handle_out),
            ("slopes", slopes),
            ("bezier_controls", controls),
        ):
            array.flags.writeable = False
            object.__setattr__(self, name, array)

    @classmethod
    def from_keys(
        cls,
        times,
        values,
        interp=Interp.CUBIC,
        handle_in=None,
        handle_out=None,
    ) -> Track:
        """Build a track with defaults.

        Parameters
        ----------
        times, values : (K,) float
            Keys.
        interp : Interp or (K,) int
            One code for every segment, or one per key.
        handle_in, handle_out : (K, 2) float or None
            Bezier handles; None makes them all automatic.
        """
        times = np.asarray(times, dtype=np.float64)
        n_keys = times.shape[0] if times.ndim == 1 else 0
        auto = np.full((n_keys, 2), np.nan)
        if np.ndim(interp) == 0:
            interp = np.full(n_keys, int(interp), dtype=np.int64)
        return cls(
            times=times,
            values=values,
            interp=interp,
            handle_in=auto if handle_in is None else handle_in,
            handle_out=auto if handle_out is None else handle_out,
        )

    @property
    def n_keys(self) -> int:
        """Number of keys K."""
        return int(self.times.shape[0])


def _as_float_array(array, name: str, *, ndim=None, shape=None, allow_nan=False) -> np.ndarray:
    """Copy to float64, check shape and finiteness; a ValueError names the field."""
    out = np.array(array, dtype=np.float64, copy=True)
    if ndim is not None and out.ndim != ndim:
        raise ValueError(f"Track.{name}: expected a {ndim}-D array, got shape {out.shape}")
    if shape is not None and out.shape != shape:
        raise ValueError(f"Track.{name}: expected shape {shape}, got {out.shape}")
    bad = np.isinf(out) if allow_nan else ~np.isfinite(out)
    if np.any(bad):
        raise ValueError(
            f"Track.{name} holds {'infinite' if allow_nan else 'non-finite'} entries; "
            "use finite numbers" + (" (NaN rows mean automatic)" if allow_nan else "")
        )
    return out


# --------------------------------------------------------------------------------------------
# Slopes and handles
# --------------------------------------------------------------------------------------------


def pchip_slopes(times, values) -> np.ndarray:
    """Fritsch-Carlson key slopes, exactly as ``scipy.interpolate.PchipInterpolator`` sets them.

    Interior keys get the weighted harmonic mean of the neighbouring chord slopes, or 0 where
    those differ in sign or either is 0. The end keys get the one-sided three-point estimate
    ``((2 h0 + h1) m0 - h0 m1) / (h0 + h1)``, set to 0 if its sign differs from the end chord's
    and to ``3 m0`` if the two end chords differ in sign and it exceeds ``3 |m0|`` (Moler,
    *Numerical Computing with MATLAB*, 3.6, ``pchiptx``).

    Parameters
    ----------
    times : (K,) float
        Strictly increasing key times.
    values : (K,) float
        Key values.

    Returns
    -------
    slopes : (K,) float64
        dvalue/dtime at each key; the chord slope at both keys when K == 2, 0 when K == 1.
    """
    x = np.asarray(times, dtype=np.float64)
    y = np.asarray(values, dtype=np.float64)
    if x.ndim != 1 or y.shape != x.shape:
        raise ValueError(
            f"pchip_slopes: times and values must be (K,) arrays of one length, got {x.shape} "
            f"and {y.shape}"
        )
    n_keys = x.shape[0]
    if n_keys < 2:
        return np.zeros(n_keys)
    hk = x[1:] - x[:-1]
    mk = (y[1:] - y[:-1]) / hk
    if n_keys == 2:
        return np.array([mk[0], mk[0]])

    smk = np.sign(mk)
    condition = (smk[1:] != smk[:-1]) | (mk[1:] == 0) | (mk[:-1] == 0)
    w1 = 2 * hk[1:] + hk[:-1]
    w2 = hk[1:] + 2 * hk[:-1]
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        whmean = (w1 / mk[:-1] + w2 / mk[1:]) / (w1 + w2)
    dk = np.zeros(n_keys)
    inner = dk[1:-1]
    inner[~condition] = 1.0 / whmean[~condition]
    dk[0] = _pchip_end_slope(hk[0], hk[1], mk[0], mk[1])
    dk[-1] = _pchip_end_slope(hk[-1], hk[-2], mk[-1], mk[-2])
    return dk


def _pchip_end_slope(h0: float, h1: float, m0: float, m1: float) -> float:
    """One-sided three-point end slope with scipy's shape-preserving clamps (scalar)."""
    d = ((2 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
    if np.sign(d) != np.sign(m0):
        return 0.0
    if np.sign(m0) != np.sign(m1) and abs(d) > 3.0 * abs(m0):
        return 3.0 * m0
    return float(d)


# --------------------------------------------------------------------------------------------
# Sampling
# --------------------------------------------------------------------------------------------


def sample(track: Track, t) -> np.ndarray:
    """Values of ``track`` at sample times ``t``.

    Parameters
    ----------
    track : Track
    t : float or array of any shape, usually (T,)
        Sample times (NaN gives NaN).

    Returns
    -------
    values : float64, shape of ``t``
    """
    return _evaluate(track, t, 0)


def sample_derivative(track: Track, t, order: int = 1) -> np.ndarray:
    """Analytic first or second time derivative of ``track`` at sample times ``t``.

    Per segment: STEP 0; LINEAR the chord slope (second derivative 0); CUBIC and MIN_JERK the
    derivatives of their polynomials; BEZIER ``dy/dx = y'(s) / x'(s)`` and
    ``d2y/dx2 = (y'' x' - y' x'') / x'^3`` in the curve parameter ``s``. The values are the
    right-hand derivatives at key times and 0 outside the keys; STEP jumps, and the kinks where
    segments meet, are not seen (check them on the keys).

    Where a bezier's ``x'(s)`` vanishes (``<= controller.bezier.BEZIER_FLAT_X_TOL``: a handle of zero time length
    at the segment start, as in the "out" ease preset, or both handles at full length at the
    curve's middle), the limits are returned: if ``y'(s) != 0`` the tangent is vertical and
    order 1 is ``+-inf`` (order 2 ``+-inf``, or NaN where its sign is undefined); otherwise
    order 1 is ``y''/x''`` (L'Hopital; ``y'''/x'''`` if ``x''`` vanishes too) and order 2 is
    0 where the curve is straight there and ``+-inf`` otherwise. The second derivative near
    such a point grows like ``1 / sqrt(distance)``: the CSS ease presets' zero-length handles
    ("in" at its end, "out" at its start) ask for unbounded acceleration there.

    Parameters
    ----------
    track : Track
    t : float or array of any shape, usually (T,)
        Sample times.
    order : {1, 2}
        Derivative order.

    Returns
    -------
    derivative : float64, shape of ``t``
        In value units per time unit to the ``order`` (rad/s, rad/s^2 for a show).
    """
    if order not in (1, 2):
        raise ValueError(f"sample_derivative: order must be 1 or 2, got {order!r}")
    return _evaluate(track, t, order)


def _evaluate(track: Track, t, order: int) -> np.ndarray:
    """Values (order 0) or time derivatives (order 1, 2) of ``track`` at ``t`` (any shape)."""
    t = np.asarray(t, dtype=np.float64)
    flat = t.reshape(-1)
    out = np.zeros(flat.shape)
    times, values = track.times, track.values
    n_keys = times.shape[0]
    k = np.searchsorted(times, flat, side="right") - 1
    if order == 0:
        out[k < 0] = values[0]
        out[k >= n_keys - 1] = values[-1]
    inside = (k >= 0) & (k < n_keys - 1)
    if np.any(inside):
        ki = k[inside]
        dt = times[ki + 1] - times[ki]
        s = (flat[inside] - times[ki]) / dt
        result = np.empty(ki.shape)
        kinds = track.interp[ki]
        for code, segment in _SEGMENTS.items():
            mask = kinds == code
            if np.any(mask):
                result[mask] = segment(track, ki[mask], s[mask], order)
        if order:
            result /= dt**order
        out[inside] = result
    out[np.isnan(flat)] = np.nan
    return out.reshape(t.shape)


# Each segment function takes (track, k (n,), s (n,) in [0, 1), order) and returns the order-th
# derivative with respect to s (time normalized to the segment).


def _step(track: Track, k, s, order):
    return track.values[k] if order == 0 else np.zeros(s.shape)


def _linear(track: Track, k, s, order):
    v0, v1 = track.values[k], track.values[k + 1]
    if order == 0:
        return v0 + (v1 - v0) * s
    if order == 1:
        return v1 - v0
    return np.zeros(s.shape)


def _cubic(track: Track, k, s, order):
    dt = track.times[k + 1] - track.times[k]
    v0, v1 = track.values[k], track.values[k + 1]
    m0, m1 = track.slopes[k] * dt, track.slopes[k + 1] * dt
    if order == 0:
        h00 = (2 * s - 3) * s * s + 1
        h10 = ((s - 2) * s + 1) * s
        h01 = (3 - 2 * s) * s * s
        h11 = (s - 1) * s * s
    elif order == 1:
        h00 = 6 * s * (s - 1)
        h10 = (3 * s - 4) * s + 1
        h01 = -h00
        h11 = (3 * s - 2) * s
    else:
        h00 = 12 * s - 6
        h10 = 6 * s - 4
        h01 = -h00
        h11 = 6 * s - 2
    return h00 * v0 + h10 * m0 + h01 * v1 + h11 * m1


def _min_jerk(track: Track, k, s, order):
    v0, v1 = track.values[k], track.values[k + 1]
    if order == 0:
        return v0 + (v1 - v0) * (s**3 * (10 + s * (-15 + 6 * s)))
    if order == 1:
        return (v1 - v0) * (30 * s * s * (1 - s) ** 2)
    return (v1 - v0) * (60 * s * (1 + s * (-3 + 2 * s)))


def _bezier(track: Track, k, s, order):
    return bezier_segment(track.bezier_controls[k], track.values[k], track.values[k + 1], s, order)


_SEGMENTS = {
    Interp.STEP: _step,
    Interp.LINEAR: _linear,
    Interp.CUBIC: _cubic,
    Interp.BEZIER: _bezier,
    Interp.MIN_JERK: _min_jerk,
}
