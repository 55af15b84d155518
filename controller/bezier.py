"""Bezier segments, as Blender's F-curves draw them, and the CSS ease presets made of them.

Data form: a segment's corrected controls are a row ``[a, b, y1, y2]``: ``a`` the out handle's time
fraction of the segment, ``b`` minus the in handle's, ``y1`` and ``y2`` the handles' values, so the curve is
``(x(s), y(s))`` with Bernstein coefficients ``x: (0, a, 1 - b, 1)`` and ``y: (y0, y1, y2, y3)``. Arrays of
segments are ``(n, 4)``; sample times are normalized to the segment, ``s (n,)`` in [0, 1). The
conventions (Blender's handle corrections, automatic handles equal to the cubic's) are in
`controller.interpolate`'s module docstring, which samples tracks made of these and other segments.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "BEZIER_FLAT_X_TOL",
    "BEZIER_MAX_ITER",
    "BEZIER_PARAM_TOL",
    "BEZIER_STRAIGHT_TOL",
    "BEZIER_TIME_TOL",
    "EASE_HANDLES",
    "bernstein",
    "bezier_controls",
    "bezier_segment",
    "ease_handles",
    "solve_bezier_time",
]

#: Ease presets as the inner control points of a CSS ``cubic-bezier(x1, y1, x2, y2)``:
#: ``kind -> ((x1, y1), (x2, y2))``, where ``(x1, y1)`` is P1, the segment start key's out handle
#: end, and ``(x2, y2)`` is P2, the segment end key's in handle end, both as fractions of the
#: segment (P0 = (0, 0) is the start key, P3 = (1, 1) the end key). "in" starts slowly, "out"
#: ends slowly, "in_out" does both (CSS Easing Functions Level 1, ``ease-in``, ``ease-out``,
#: ``ease-in-out``). :func:`ease_handles` scales them to a segment.
EASE_HANDLES: dict[str, tuple[tuple[float, float], tuple[float, float]]] = {
    "in": ((0.42, 0.0), (1.0, 1.0)),
    "out": ((0.0, 0.0), (0.58, 1.0)),
    "in_out": ((0.42, 0.0), (0.58, 1.0)),
}

#: Bezier time solve: stop once a Newton or bisection step moves the curve parameter s in [0, 1]
#: by at most this...
BEZIER_PARAM_TOL = 1e-14
#: ...or once the normalized time x(s) is within this of the sample's: a few rounding errors of
#: x(s) in [0, 1], below which Newton steps only chase rounding noise.
BEZIER_TIME_TOL = 4 * np.finfo(np.float64).eps
#: Bezier time solve: iteration cap. Bisection alone reaches BEZIER_PARAM_TOL in 47 steps;
#: safeguarded Newton takes 1 (automatic handles) to about 30 (zero-time handles, where x(s)
#: is quadratic in s and Newton from far off only halves the error).
BEZIER_MAX_ITER = 64
#: dx/ds of a bezier (segment-normalized, so O(1) when it is not degenerate) at or below this
#: counts as 0: the curve's tangent is vertical or the handle has zero time length there, and
#: derivatives use the limits described in :func:`sample_derivative`.
BEZIER_FLAT_X_TOL = 1e-12
#: Relative size under which the bezier limit numerator y'''x'' - y''x''' counts as 0 (the curve
#: is straight at that end and its second derivative is finite).
BEZIER_STRAIGHT_TOL = 1e-9


def ease_handles(kind: str, t0, v0, t1, v1) -> tuple[np.ndarray, np.ndarray]:
    """Bezier handles of an ease preset scaled to the segment from ``(t0, v0)`` to ``(t1, v1)``.

    Parameters
    ----------
    kind : {"in", "out", "in_out"}
        Key of :data:`EASE_HANDLES`.
    t0, v0, t1, v1 : float or arrays broadcasting together
        The segment's start and end keys.

    Returns
    -------
    out_handle : (..., 2) float64
        ``[dt, dvalue]`` for the start key's ``handle_out``: ``(x1 (t1-t0), y1 (v1-v0))``.
    in_handle : (..., 2) float64
        ``[dt, dvalue]`` for the end key's ``handle_in``: ``((x2-1)(t1-t0), (y2-1)(v1-v0))``.
    """
    try:
        (x1, y1), (x2, y2) = EASE_HANDLES[kind]
    except KeyError:
        raise ValueError(
            f"ease {kind!r} is not a preset; use one of {', '.join(map(repr, EASE_HANDLES))}"
        ) from None
    dt = np.asarray(t1, dtype=np.float64) - np.asarray(t0, dtype=np.float64)
    dv = np.asarray(v1, dtype=np.float64) - np.asarray(v0, dtype=np.float64)
    dt, dv = np.broadcast_arrays(dt, dv)
    out_handle = np.stack([x1 * dt, y1 * dv], axis=-1)
    in_handle = np.stack([(x2 - 1.0) * dt, (y2 - 1.0) * dv], axis=-1)
    return out_handle, in_handle


def bezier_controls(times, values, slopes, handle_in, handle_out) -> np.ndarray:
    """Per-segment corrected bezier controls ``[a, b, y1, y2]`` (K-1, 4); see ``Track``."""
    dt = np.diff(times)
    out = handle_out[:-1].copy()
    inn = handle_in[1:].copy()
    auto_out = np.isnan(out[:, 0])
    auto_in = np.isnan(inn[:, 0])
    out[auto_out] = np.stack([dt / 3.0, slopes[:-1] * dt / 3.0], axis=-1)[auto_out]
    inn[auto_in] = np.stack([-dt / 3.0, -slopes[1:] * dt / 3.0], axis=-1)[auto_in]
    # Blender sort_time_fcurve: a handle on the wrong side of its key keeps its value offset
    # and has its time clamped to the key.
    out[:, 0] = np.maximum(out[:, 0], 0.0)
    inn[:, 0] = np.minimum(inn[:, 0], 0.0)
    # Blender BKE_fcurve_correct_bezpart: a handle longer (in time) than the segment is shrunk
    # along itself to the segment's length.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # only the unused branch
        fac_out = np.where(out[:, 0] > dt, dt / out[:, 0], 1.0)
        fac_in = np.where(-inn[:, 0] > dt, dt / -inn[:, 0], 1.0)
    out *= fac_out[:, None]
    inn *= fac_in[:, None]
    a = np.clip(out[:, 0] / dt, 0.0, 1.0)
    b = np.clip(-inn[:, 0] / dt, 0.0, 1.0)
    y1 = values[:-1] + out[:, 1]
    y2 = values[1:] + inn[:, 1]
    return np.stack([a, b, y1, y2], axis=-1)


def bernstein(p0, p1, p2, p3, s, order):
    """Order-th s-derivative (0..3) of the cubic with Bernstein coefficients p0..p3."""
    r = 1.0 - s
    if order == 0:
        return r * r * r * p0 + 3 * r * s * (r * p1 + s * p2) + s * s * s * p3
    if order == 1:
        return 3 * (r * r * (p1 - p0) + 2 * r * s * (p2 - p1) + s * s * (p3 - p2))
    if order == 2:
        return 6 * (r * (p2 - 2 * p1 + p0) + s * (p3 - 2 * p2 + p1))
    return 6 * (p3 - 3 * p2 + 3 * p1 - p0)


def solve_bezier_time(a, b, u) -> np.ndarray:
    """Curve parameter s in [0, 1] with x(s) = u for the normalized time cubic.

    ``x(s)`` has Bernstein coefficients ``(0, a, 1 - b, 1)`` with ``a, b`` in ``[0, 1]``, so it is
    nondecreasing on ``[0, 1]`` (its derivative may vanish at isolated points). Newton's method
    safeguarded by bisection on a bracket that always contains the root.

    Parameters
    ----------
    a, b : (n,) float64
        Out handle time fraction and minus the in handle time fraction.
    u : (n,) float64
        Normalized times in [0, 1].

    Returns
    -------
    s : (n,) float64
    """
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    u = np.asarray(u, dtype=np.float64)
    a, b, u = np.broadcast_arrays(a, b, u)
    q2 = 1.0 - b
    lo = np.zeros(u.shape)
    hi = np.ones(u.shape)
    s = np.clip(u, 0.0, 1.0)  # x(s) = s for the cubic's automatic handles (a = b = 1/3)
    active = np.ones(u.shape, dtype=bool)
    for _ in range(BEZIER_MAX_ITER):
        idx = np.flatnonzero(active)
        if idx.size == 0:
            break
        si, ai, q2i, ui = s[idx], a[idx], q2[idx], u[idx]
        f = bernstein(0.0, ai, q2i, 1.0, si, 0) - ui
        lo_i = np.where(f < 0, si, lo[idx])
        hi_i = np.where(f > 0, si, hi[idx])
        slope = bernstein(0.0, ai, q2i, 1.0, si, 1)
        with np.errstate(divide="ignore", invalid="ignore"):
            s_new = si - f / slope
        outside = ~((s_new > lo_i) & (s_new < hi_i))
        s_new = np.where(outside, 0.5 * (lo_i + hi_i), s_new)
        exact = np.abs(f) <= BEZIER_TIME_TOL
        s_new = np.where(exact, si, s_new)
        done = exact | (np.abs(s_new - si) <= BEZIER_PARAM_TOL)
        s[idx], lo[idx], hi[idx] = s_new, lo_i, hi_i
        active[idx[done]] = False
    return s


def bezier_segment(controls, y0, y3, s, order: int) -> np.ndarray:
    """Order-th time derivative (0..2, segment-normalized time) of bezier segments at normalized times `s`.

    controls : (n, 4) float64 rows ``[a, b, y1, y2]`` (`bezier_controls`). y0, y3 : (n,) the segments'
    start and end values. s : (n,) normalized times in [0, 1). Returns (n,) float64.
    """
    a, b, y1, y2 = controls.T
    x2 = 1.0 - b
    p = solve_bezier_time(a, b, s)
    if order == 0:
        return bernstein(y0, y1, y2, y3, p, 0)
    xd = [bernstein(0.0, a, x2, 1.0, p, n) for n in (1, 2, 3)]
    yd = [bernstein(y0, y1, y2, y3, p, n) for n in (1, 2, 3)]
    flat = xd[0] <= BEZIER_FLAT_X_TOL
    vertical = flat & (yd[0] != 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        if order == 1:
            regular = yd[0] / xd[0]
            # L'Hopital: x'' = 0 too happens only for x(s) = s^3 at s = 0 (a = 0, b = 1).
            limit = np.where(
                xd[1] != 0,
                yd[1] / xd[1],
                np.where(yd[1] != 0, np.sign(yd[1]) * np.inf, yd[2] / xd[2]),
            )
            value = np.where(flat, limit, regular)
            return np.where(vertical, np.sign(yd[0]) * np.inf, value)
        regular = (yd[1] * xd[0] - yd[0] * xd[1]) / xd[0] ** 3
        # y'(s*) = 0 = x'(s*): the numerator y''x' - y'x'' and its s-derivative vanish too; the
        # curve is straight there iff y'''x'' - y''x''' does as well, else the limit is infinite.
        bend = yd[2] * xd[1] - yd[1] * xd[2]
        scale = np.abs(yd[2] * xd[1]) + np.abs(yd[1] * xd[2])
        straight = np.abs(bend) <= BEZIER_STRAIGHT_TOL * scale
        limit = np.where(straight, 0.0, np.sign(bend) * np.inf)
        value = np.where(flat, limit, regular)
        return np.where(vertical, np.sign(-yd[0] * xd[1]) * np.inf, value)
