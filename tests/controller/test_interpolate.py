"""Tests for controller.interpolate: hand-worked segments, scipy's PCHIP as the independent
reference for CUBIC, forward bezier evaluation as the reference for the bezier time solve,
and finite differences for the derivatives."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.interpolate import PchipInterpolator

from controller.bezier import EASE_HANDLES, ease_handles, solve_bezier_time
from controller.interpolate import Interp, Track, pchip_slopes, sample, sample_derivative

# Reproducible and writes no example database into the tree.
SETTINGS = settings(max_examples=60, deadline=None, derandomize=True, database=None)
NAN2 = [np.nan, np.nan]


@st.composite
def keys(draw, min_keys=1, max_keys=10):
    """Strictly increasing times and values; values from a small grid give flat spots and
    alternating extrema often, free floats give generic shapes."""
    n = draw(st.integers(min_keys, max_keys))
    steps = draw(st.lists(st.floats(0.01, 5.0), min_size=n, max_size=n))
    start = draw(st.floats(-10.0, 10.0))
    times = start + np.cumsum(steps)
    grid = st.sampled_from([-1.0, 0.0, 0.0, 1.0, 2.0])
    value = st.one_of(grid, st.floats(-10.0, 10.0, allow_subnormal=False))
    values = np.array(draw(st.lists(value, min_size=n, max_size=n)))
    return times, values


def sample_times(times, n=101):
    """Sample times spanning the keys and beyond, plus every key time exactly."""
    span = times[-1] - times[0] + 1.0
    t = np.linspace(times[0] - 0.1 * span, times[-1] + 0.1 * span, n)
    return np.concatenate([t, times])


def bezier_track(times, values, handle_out, handle_in):
    """Two-or-more key all-BEZIER track with the given per-key handles."""
    return Track(
        times=np.asarray(times, float),
        values=np.asarray(values, float),
        interp=np.full(len(times), Interp.BEZIER),
        handle_in=np.asarray(handle_in, float),
        handle_out=np.asarray(handle_out, float),
    )


def one_segment(t0, v0, t1, v1, out, inn):
    return bezier_track([t0, t1], [v0, v1], [out, NAN2], [NAN2, inn])


def ease_track(kind, t0=0.0, v0=0.0, t1=1.0, v1=1.0):
    out, inn = ease_handles(kind, t0, v0, t1, v1)
    return one_segment(t0, v0, t1, v1, out, inn)


# --------------------------------------------------------------------------------------------
# CUBIC against scipy's PchipInterpolator
# --------------------------------------------------------------------------------------------


@SETTINGS
@given(keys(min_keys=2))
def test_pchip_slopes_match_scipy(key_set):
    times, values = key_set
    reference = PchipInterpolator(times, values)(times, nu=1)
    np.testing.assert_allclose(pchip_slopes(times, values), reference, rtol=1e-9, atol=1e-9)


@SETTINGS
@given(keys(min_keys=2))
def test_cubic_matches_scipy_pchip(key_set):
    times, values = key_set
    track = Track.from_keys(times, values, Interp.CUBIC)
    t = sample_times(times)
    reference = PchipInterpolator(times, values)(np.clip(t, times[0], times[-1]))
    np.testing.assert_allclose(sample(track, t), reference, rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize(
    "times, values",
    [
        ([0.0, 2.0], [1.0, 3.0]),  # K = 2: the chord
        ([0.0, 1.0, 3.0], [0.0, 2.0, 1.0]),  # K = 3, an interior maximum
        ([0.0, 1.0, 2.0, 3.0, 4.0], [0.0, 1.0, 1.0, 1.0, 0.0]),  # flat spot
        ([0.0, 0.5, 1.7, 2.0, 3.1, 4.0], [0.0, 1.0, -1.0, 1.0, -1.0, 1.0]),  # alternating
        ([0.0, 0.1, 5.0], [0.0, 1.0, -3.0]),  # end-slope clamp to 3 m0 (sign change, uneven h)
        ([0.0, 1.0, 1.1], [0.0, 1.0, 0.0]),  # end-slope set to 0 (sign flip)
    ],
)
def test_cubic_matches_scipy_on_hand_picked_keys(times, values):
    times, values = np.array(times), np.array(values)
    track = Track.from_keys(times, values)
    t = sample_times(times, 301)
    reference = PchipInterpolator(times, values)
    np.testing.assert_allclose(
        sample(track, t), reference(np.clip(t, times[0], times[-1])), rtol=1e-9, atol=1e-9
    )
    np.testing.assert_allclose(pchip_slopes(times, values), reference(times, 1), atol=1e-12)


def test_pchip_slopes_small_k():
    np.testing.assert_array_equal(pchip_slopes([3.0], [7.0]), [0.0])
    np.testing.assert_allclose(pchip_slopes([1.0, 3.0], [0.0, 5.0]), [2.5, 2.5])


@SETTINGS
@given(keys(min_keys=2))
def test_cubic_never_overshoots_its_keys(key_set):
    times, values = key_set
    track = Track.from_keys(times, values)
    s = np.linspace(0.0, 1.0, 41)
    t = times[:-1, None] + s * np.diff(times)[:, None]  # (K-1, 41), each row one segment
    got = sample(track, t)
    low = np.minimum(values[:-1], values[1:])[:, None]
    high = np.maximum(values[:-1], values[1:])[:, None]
    tol = 1e-12 * (1.0 + np.abs(values).max())
    assert np.all(got >= low - tol) and np.all(got <= high + tol)


# --------------------------------------------------------------------------------------------
# STEP, LINEAR, MIN_JERK and holds, worked by hand
# --------------------------------------------------------------------------------------------


def test_step_holds_until_the_next_key_time():
    track = Track.from_keys([0.0, 1.0, 2.0], [1.0, 3.0, -1.0], Interp.STEP)
    t = [-1.0, 0.0, 0.5, 0.999999, 1.0, 1.5, 2.0, 3.0]
    np.testing.assert_array_equal(sample(track, t), [1, 1, 1, 1, 3, 3, -1, -1])
    np.testing.assert_array_equal(sample_derivative(track, t), 0.0)


def test_linear_by_hand():
    track = Track.from_keys([1.0, 3.0, 4.0], [0.0, 4.0, 1.0], Interp.LINEAR)
    np.testing.assert_allclose(
        sample(track, [1.0, 1.5, 2.0, 3.0, 3.25, 4.0]), [0, 1, 2, 4, 3.25, 1]
    )
    np.testing.assert_allclose(sample_derivative(track, [1.5, 3.5]), [2.0, -3.0])
    np.testing.assert_array_equal(sample_derivative(track, [1.5, 3.5], order=2), 0.0)


def test_min_jerk_by_hand():
    track = Track.from_keys([2.0, 4.0], [1.0, 3.0], Interp.MIN_JERK)
    # s = 0.25: 10/64 - 15/256 + 6/1024 = 0.103515625
    np.testing.assert_allclose(
        sample(track, [2.0, 2.5, 3.0, 3.5, 4.0]),
        [1.0, 1.0 + 2 * 0.103515625, 2.0, 3.0 - 2 * 0.103515625, 3.0],
        atol=1e-15,
    )
    near_end = 4.0 - 1e-9
    np.testing.assert_allclose(sample_derivative(track, [2.0, near_end]), 0.0, atol=1e-12)
    np.testing.assert_allclose(sample_derivative(track, [2.0, near_end], 2), 0.0, atol=1e-7)
    # Peak speed at the midpoint: (v1 - v0) / dt * 30/16.
    np.testing.assert_allclose(sample_derivative(track, 3.0), 1.875)


def test_holds_before_the_first_and_after_the_last_key():
    for kind in Interp:
        track = Track.from_keys([0.0, 1.0, 2.0], [5.0, -2.0, 7.0], kind)
        np.testing.assert_array_equal(sample(track, [-100.0, -1e-9, 0.0]), 5.0)
        np.testing.assert_array_equal(sample(track, [2.0, 2.0 + 1e-9, 100.0]), 7.0)
        for order in (1, 2):
            np.testing.assert_array_equal(
                sample_derivative(track, [-5.0, 2.0, 5.0], order), 0.0
            )


def test_single_key_is_constant():
    track = Track.from_keys([1.0], [0.3])
    np.testing.assert_array_equal(sample(track, [-1.0, 1.0, 9.0]), 0.3)
    np.testing.assert_array_equal(sample_derivative(track, [-1.0, 1.0, 9.0]), 0.0)


def test_sample_keeps_the_shape_of_t_and_propagates_nan():
    track = Track.from_keys([0.0, 1.0, 2.0], [0.0, 1.0, 0.0])
    assert sample(track, 0.5).shape == ()
    grid = np.linspace(0, 2, 12).reshape(3, 4)
    np.testing.assert_array_equal(sample(track, grid), sample(track, grid.ravel()).reshape(3, 4))
    assert np.isnan(sample(track, [np.nan])).all()


# --------------------------------------------------------------------------------------------
# BEZIER
# --------------------------------------------------------------------------------------------


def test_bezier_segment_by_hand():
    # Time controls 0, 1/4, 3/4, 1 on [0, 1] are symmetric, so x(1/2) = 1/2; value controls
    # 0, 1, 1, 1 give y(1/2) = (0 + 3*1 + 3*1 + 1) / 8 = 7/8. At s = 1/4 (1 - s = 3/4):
    # x = 3(9/16)(1/4)(1/4) + 3(3/4)(1/16)(3/4) + 1/64 = (27 + 27 + 4)/256 = 29/128,
    # y = 3(9/16)(1/4) + 3(3/4)(1/16) + 1/64 = (27 + 9 + 1)/64 = 37/64.
    track = one_segment(0.0, 0.0, 1.0, 1.0, [0.25, 1.0], [-0.25, 0.0])
    np.testing.assert_allclose(sample(track, [0.5, 29 / 128]), [7 / 8, 37 / 64], atol=1e-14)
    # The same curve scaled to t in [2, 4], v in [1, 3].
    scaled = one_segment(2.0, 1.0, 4.0, 3.0, [0.5, 2.0], [-0.5, 0.0])
    np.testing.assert_allclose(sample(scaled, 3.0), 1.0 + 2 * 7 / 8, atol=1e-14)
    # Slope at the start: P1 - P0 = (1/4, 1) -> 4; at the end: P3 - P2 = (1/4, 0) -> 0.
    np.testing.assert_allclose(sample_derivative(track, [0.0, 1 - 1e-9]), [4.0, 0.0], atol=1e-7)


def test_bezier_handles_are_corrected_as_blender_does():
    # An out handle longer than the segment shrinks along itself: (5, 10) -> (1, 2).
    long = one_segment(0.0, 0.0, 1.0, 1.0, [5.0, 10.0], [-0.3, 0.0])
    short = one_segment(0.0, 0.0, 1.0, 1.0, [1.0, 2.0], [-0.3, 0.0])
    t = np.linspace(0, 1, 33)
    np.testing.assert_allclose(sample(long, t), sample(short, t), atol=1e-13)
    # A handle on the wrong side of its key keeps its value and has its time clamped to 0.
    wrong = one_segment(0.0, 0.0, 1.0, 1.0, [-0.3, 0.5], [0.2, -0.1])
    clamped = one_segment(0.0, 0.0, 1.0, 1.0, [0.0, 0.5], [0.0, -0.1])
    np.testing.assert_allclose(sample(wrong, t), sample(clamped, t), atol=1e-13)
    a, b, _, _ = long.bezier_controls[0]
    assert (a, b) == (1.0, 0.3)


@SETTINGS
@given(keys(min_keys=2))
def test_bezier_with_automatic_handles_equals_cubic(key_set):
    times, values = key_set
    cubic = Track.from_keys(times, values, Interp.CUBIC)
    bezier = Track.from_keys(times, values, Interp.BEZIER)
    t = sample_times(times)
    np.testing.assert_allclose(sample(bezier, t), sample(cubic, t), rtol=1e-12, atol=1e-12)
    inner = np.linspace(times[0], times[-1], 57)[1:-1]
    for order in (1, 2):
        np.testing.assert_allclose(
            sample_derivative(bezier, inner, order),
            sample_derivative(cubic, inner, order),
            rtol=1e-9,
            atol=1e-9,
        )


@SETTINGS
@given(
    a=st.floats(0.0, 1.0),
    b=st.floats(0.0, 1.0),
    y1=st.floats(-3.0, 3.0),
    y2=st.floats(-3.0, 3.0),
    t0=st.floats(-5.0, 5.0),
    dt=st.floats(0.05, 10.0),
)
def test_bezier_time_solve_inverts_forward_evaluation(a, b, y1, y2, t0, dt):
    """Independent route: evaluate the curve forward at parameters s, then sample at x(s)."""
    track = one_segment(t0, 0.0, t0 + dt, 1.0, [a * dt, y1], [-b * dt, y2 - 1.0])
    s = np.linspace(0.0, 1.0, 201)[:-1]
    r = 1 - s
    x = t0 + dt * (3 * r * r * s * a + 3 * r * s * s * (1 - b) + s**3)
    y = 3 * r * r * s * y1 + 3 * r * s * s * y2 + s**3
    # Where dx/ds = 0 (zero-time handles at the ends, or a = b = 1 at the middle) the inverse
    # is ill-conditioned: s is only known to about sqrt(eps), so allow 1e-6 in value.
    np.testing.assert_allclose(sample(track, x), y, atol=1e-6)
    assert np.all(np.isfinite(sample(track, x)))


def test_bezier_time_solve_is_accurate_on_regular_curves():
    rng = np.random.default_rng(7)
    a, b = rng.uniform(0.05, 0.95, (2, 1000))
    u = rng.uniform(0.0, 1.0, 1000)
    s = solve_bezier_time(a, b, u)
    r = 1 - s
    np.testing.assert_allclose(3 * r * r * s * a + 3 * r * s * s * (1 - b) + s**3, u, atol=1e-14)
    # Degenerate time cubics: x = s^3 (a = 0, b = 1) and x = 3s^2 - 2s^3 (a = b = 0), x'(1/2) = 0
    # (a = b = 1).
    u = np.array([0.0, 1e-12, 0.125, 0.5, 0.9, 1.0])
    np.testing.assert_allclose(solve_bezier_time(0.0, 1.0, u) ** 3, u, atol=1e-14)
    s = solve_bezier_time(1.0, 1.0, u)
    np.testing.assert_allclose(3 * s * (1 - s) ** 2 + s**3, u, atol=1e-14)


# --------------------------------------------------------------------------------------------
# Ease presets
# --------------------------------------------------------------------------------------------


def test_ease_handles_scale_the_css_control_points():
    out, inn = ease_handles("in_out", 1.0, 10.0, 3.0, 20.0)
    np.testing.assert_allclose(out, [0.84, 0.0])
    np.testing.assert_allclose(inn, [-0.84, 0.0])
    out, inn = ease_handles("in", 0.0, 0.0, 2.0, 4.0)
    np.testing.assert_allclose(out, [0.84, 0.0])
    np.testing.assert_allclose(inn, [0.0, 0.0])
    assert set(EASE_HANDLES) == {"in", "out", "in_out"}
    with pytest.raises(ValueError, match="in_out"):
        ease_handles("bounce", 0, 0, 1, 1)


def test_ease_in_out_is_symmetric_with_zero_slope_at_the_ends():
    track = ease_track("in_out", 1.0, 10.0, 3.0, 20.0)
    np.testing.assert_allclose(sample(track, 2.0), 15.0, atol=1e-12)
    tau = np.linspace(0.0, 1.0, 21)
    np.testing.assert_allclose(
        sample(track, 1.0 + tau) + sample(track, 3.0 - tau), 30.0, atol=1e-11
    )
    np.testing.assert_allclose(sample_derivative(track, [1.0, 3.0 - 1e-9]), 0.0, atol=1e-7)
    values = sample(track, np.linspace(1.0, 3.0, 200))
    assert np.all(np.diff(values) >= 0)


def test_ease_in_and_out_start_and_end_slowly():
    ease_in, ease_out = ease_track("in"), ease_track("out")
    u = np.linspace(0.0, 1.0, 101)
    # CSS ease-out is ease-in turned by 180 degrees about the segment's centre.
    np.testing.assert_allclose(sample(ease_out, u), 1.0 - sample(ease_in, 1.0 - u), atol=1e-7)
    np.testing.assert_allclose(sample_derivative(ease_in, 0.0), 0.0, atol=1e-15)
    np.testing.assert_allclose(sample_derivative(ease_out, 1 - 1e-9), 0.0, atol=1e-7)
    # The zero-length handles: the end slope follows the other handle, P3 - P1 = (0.58, 1)...
    np.testing.assert_allclose(sample_derivative(ease_in, 1 - 1e-9), 1 / 0.58, rtol=1e-4)
    # ... and at "out"'s start, exactly on the degenerate point, the L'Hopital limit P2 - P0.
    np.testing.assert_allclose(sample_derivative(ease_out, 0.0), 1 / 0.58, rtol=1e-12)
    # There the curvature is unbounded (see sample_derivative's docstring).
    assert sample_derivative(ease_out, 0.0, order=2) == -np.inf


def test_straight_bezier_with_zero_length_handles_has_finite_limits():
    # Zero-length handles: x = y = 3s^2 - 2s^3, the chord traversed with x'(0) = 0.
    track = one_segment(0.0, 0.0, 2.0, 3.0, [0.0, 0.0], [0.0, 0.0])
    t = np.linspace(0.0, 2.0, 9)
    np.testing.assert_allclose(sample(track, t), 1.5 * t, atol=1e-12)
    np.testing.assert_allclose(sample_derivative(track, t[:-1]), 1.5, atol=1e-9)
    np.testing.assert_allclose(sample_derivative(track, t[:-1], 2), 0.0, atol=1e-6)


# --------------------------------------------------------------------------------------------
# Mixed segments and derivatives
# --------------------------------------------------------------------------------------------


def test_mixed_segment_kinds():
    times = np.array([0.0, 1.0, 2.0, 3.0, 4.0, 5.0])
    values = np.array([0.0, 2.0, 1.0, 3.0, 0.0, 1.0])
    kinds = [Interp.STEP, Interp.LINEAR, Interp.CUBIC, Interp.BEZIER, Interp.MIN_JERK, 0]
    handle_out = np.full((6, 2), np.nan)
    handle_in = np.full((6, 2), np.nan)
    track = Track(times, values, np.array(kinds), handle_in, handle_out)
    pchip = PchipInterpolator(times, values)  # slopes over ALL keys
    s = np.linspace(0.0, 1.0, 11)[:-1]
    seg = {k: sample(track, k + s) for k in range(5)}
    np.testing.assert_array_equal(seg[0], 0.0)
    np.testing.assert_allclose(seg[1], 2.0 - s)
    np.testing.assert_allclose(seg[2], pchip(2.0 + s), atol=1e-12)
    np.testing.assert_allclose(seg[3], pchip(3.0 + s), atol=1e-12)  # automatic handles
    np.testing.assert_allclose(seg[4], 10 * s**3 - 15 * s**4 + 6 * s**5, atol=1e-15)
    assert sample(track, 1.0) == 2.0 and sample(track, 5.0) == 1.0


@st.composite
def mixed_tracks(draw):
    """Random tracks mixing every kind; bezier handles keep dx/ds away from 0 (smooth)."""
    times, values = draw(keys(min_keys=2, max_keys=7))
    n = len(times)
    kinds = draw(st.lists(st.sampled_from(list(Interp)), min_size=n, max_size=n))
    dt = np.diff(times)
    fractions = st.floats(0.05, 0.95)
    slopes = st.floats(-5.0, 5.0)
    handle_out = np.full((n, 2), np.nan)
    handle_in = np.full((n, 2), np.nan)
    for k in range(n - 1):
        if draw(st.booleans()):
            handle_out[k] = draw(fractions) * dt[k], draw(slopes)
            handle_in[k + 1] = -draw(fractions) * dt[k], draw(slopes)
    return Track(times, values, np.array(kinds), handle_in, handle_out)


@SETTINGS
@given(mixed_tracks())
def test_derivatives_match_finite_differences(track):
    times = track.times
    s = np.array([0.07, 0.3, 0.5, 0.71, 0.93])
    t = (times[:-1, None] + s * np.diff(times)[:, None]).ravel()  # segment interiors
    # The step follows each segment's length: a fixed step on a 10 ms segment (keys at 7.0 and 7.01 s)
    # gave central differences a truncation error of 2e-5 relative, above the tolerance.
    h = 1e-4 * np.repeat(np.diff(times), len(s))
    speed = sample_derivative(track, t)
    fd_speed = (sample(track, t + h) - sample(track, t - h)) / (2 * h)
    np.testing.assert_allclose(speed, fd_speed, rtol=1e-5, atol=1e-5 * (1 + np.abs(speed).max()))
    accel = sample_derivative(track, t, order=2)
    fd_accel = (sample_derivative(track, t + h) - sample_derivative(track, t - h)) / (2 * h)
    np.testing.assert_allclose(accel, fd_accel, rtol=1e-4, atol=1e-4 * (1 + np.abs(accel).max()))


def test_cubic_derivatives_match_scipy():
    rng = np.random.default_rng(3)
    times = np.cumsum(rng.uniform(0.1, 2.0, 9))
    values = rng.normal(size=9)
    track = Track.from_keys(times, values)
    t = rng.uniform(times[0], times[-1], 500)
    reference = PchipInterpolator(times, values)
    for order in (1, 2):
        np.testing.assert_allclose(
            sample_derivative(track, t, order), reference(t, order), rtol=1e-9, atol=1e-9
        )


def test_derivative_order_is_checked():
    with pytest.raises(ValueError, match="order"):
        sample_derivative(Track.from_keys([0.0, 1.0], [0.0, 1.0]), [0.5], order=3)


# --------------------------------------------------------------------------------------------
# Track validation
# --------------------------------------------------------------------------------------------


def test_track_copies_inputs_and_is_read_only():
    times = np.array([0.0, 1.0, 2.0])
    track = Track.from_keys(times, [0.0, 1.0, 0.0])
    times[0] = -5.0
    assert track.times[0] == 0.0
    with pytest.raises(ValueError):
        track.values[0] = 1.0
    assert track.n_keys == 3


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"times": [0.0, 1.0, 1.0]}, "strictly increasing"),
        ({"times": []}, "at least one key"),
        ({"values": [0.0, 1.0]}, "values"),
        ({"values": [0.0, np.nan, 1.0]}, "non-finite"),
        ({"interp": [7, 0, 0]}, "Interp code"),
        ({"handle_out": [[np.nan, 1.0], NAN2, NAN2]}, "half NaN"),
        ({"handle_in": [[1.0, 1.0], [1.0, 1.0]]}, "shape"),
    ],
)
def test_track_rejects_bad_keys(kwargs, message):
    args = {
        "times": [0.0, 1.0, 2.0],
        "values": [0.0, 1.0, 0.0],
        "interp": [Interp.CUBIC] * 3,
        "handle_in": [NAN2] * 3,
        "handle_out": [NAN2] * 3,
    }
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        Track(**args)


def test_last_interp_entry_is_unused():
    a = Track.from_keys([0.0, 1.0], [0.0, 1.0], [Interp.LINEAR, 99])
    np.testing.assert_allclose(sample(a, [0.25, 1.0]), [0.25, 1.0])
