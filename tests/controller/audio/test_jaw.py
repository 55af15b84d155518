"""The jaw track from a voice (issue 13), held to the syllables a synthetic voice was built from.

The track is judged as it plays: its keys sampled on the control ticks by `controller.interpolate` (as
`puppetrig check` and the player do), its limits by `controller.safety.check_commands`, neither of which the
generator's own verification uses.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from kinematics import load_rig

from controller.audio.jaw import JawOptions, jaw_from_voice, joint_limits, shortest_release_s
from controller.interpolate import Interp, Track, sample
from controller.safety import Limits, check_commands

from tests.controller.audio.synth_voice import syllables

ROOT = Path(__file__).resolve().parents[3]
SR = 16000
LEAD_S = 0.023  # the XL330-M288's lag, as the CLI computes it
#: "Open": this far from closed. Well above the keys' rounding, well below one tick of the fastest opening.
OPEN_DEG = 0.05


def _rig_jaw(name):
    rig = load_rig(ROOT / f"configs/rigs/{name}.yaml")
    return rig, rig.joints[rig.joint_index("jaw")]


@pytest.fixture(scope="module")
def jaw():
    return _rig_jaw("head")


def _played(track, dt, until_s=0.0):
    """The keys on the control ticks from 0 past the last key (and to `until_s`), (T,) ticks and (T,) degrees."""
    t = np.arange(int(math.ceil(max(track.key_t[-1], until_s) / dt)) + 2) * dt
    if track.key_t.size < 2:
        return t, np.full_like(t, track.key_deg[0])
    return t, sample(Track.from_keys(track.key_t, track.key_deg, Interp.CUBIC), t)


def _limit_problems(joint, t, deg, dt):
    limits = Limits(lower=[joint.lower], upper=[joint.upper], max_speed=[joint.max_speed],
                    max_accel=[joint.max_accel])
    rad = np.radians(deg)[:, None]
    return check_commands(rad[1:], limits, dt, start_position=rad[0], names=[joint.name])


# Syllables of 80 .. 300 ms; gaps of 50 ms (shorter than any release: the mouth may stay ajar) up to 400 ms.
ONSETS = np.array([0.40, 0.75, 0.95, 1.50, 1.70, 2.40, 2.62, 3.30])
DURATIONS = np.array([0.25, 0.15, 0.30, 0.15, 0.50, 0.17, 0.30, 0.08])


@pytest.mark.parametrize("rig_name, release_ms", [("head", 60.0), ("head", 120.0), ("head", 200.0),
                                                   ("hero", 120.0)])
def test_jaw_opens_with_every_syllable_and_shuts_in_every_long_gap(rig_name, release_ms):
    rig, joint = _rig_jaw(rig_name)  # head: 0..30 deg, 400 deg/s, 10000 deg/s^2; hero: 0..35, 360, 4000
    dt = rig.dt
    y = syllables(ONSETS, DURATIONS, 4.0, sr=SR)
    limits = joint_limits(joint, dt)
    options = JawOptions(release_ms=release_ms)
    track = jaw_from_voice(y, SR, limits, options, LEAD_S)
    t, deg = _played(track, dt)
    closed = math.degrees(max(joint.lower, 0.0))
    is_open = deg > closed + OPEN_DEG
    for onset in ONSETS:
        # led by the servo's lag: the command is open by one tick after (onset - lead) ...
        k = int(math.floor((onset - LEAD_S) / dt + 1e-9)) + 1
        assert is_open[k], (onset, t[k], deg[k])
        # ... and, where the jaw was shut before, opened no sooner than half a hop (the level's smear) and a
        # tick (the sampling) before it
        before = (t > onset - 0.1) & (t < onset - LEAD_S - 0.005 - dt - 1e-9)
        if not is_open[before].any() and (deg[(t > onset - 0.1) & (t < onset - LEAD_S)] <= closed).any():
            assert not is_open[before].any()
            assert t[is_open & (t > onset - 0.1)][0] >= onset - LEAD_S - 0.005 - dt - 1e-9
    release_s = max(release_ms / 1000.0, track.shortest_release_s)
    ends = ONSETS + DURATIONS
    for end, nxt in zip(ends[:-1], ONSETS[1:]):
        if nxt - end > release_s:
            gap = (t >= end - LEAD_S) & (t < nxt - LEAD_S)
            assert (deg[gap] <= closed + 1e-9).any(), f"jaw still open through the gap {end:.2f} .. {nxt:.2f} s"
    assert deg[-1] == closed and deg[0] == closed
    assert deg.min() >= math.degrees(joint.lower) - 1e-9 and deg.max() <= math.degrees(joint.upper) + 1e-9
    assert _limit_problems(joint, t, deg, dt) == []
    # the loud syllables open it as far as --open asks (0.8 of the range), never farther
    span = math.degrees(joint.upper - max(joint.lower, 0.0))
    assert 0.9 * 0.8 * span <= deg.max() <= 0.8 * span + 1e-6


def test_silence_and_noise_below_the_gate_keep_it_closed(jaw):
    rig, joint = jaw
    limits = joint_limits(joint, rig.dt)
    hiss = np.random.default_rng(3).standard_normal(3 * SR).astype(np.float32) * 10 ** (-60 / 20)
    for y in (np.zeros(3 * SR, dtype=np.float32), hiss):
        track = jaw_from_voice(y, SR, limits, JawOptions(), LEAD_S)
        assert np.all(track.key_deg == 0.0)
        assert track.key_t.size <= 2


def test_a_loud_constant_tone_opens_once_and_holds_still(jaw):
    rig, joint = jaw
    dt = rig.dt
    t_s = np.arange(4 * SR) / SR
    y = np.where((t_s >= 0.5) & (t_s < 3.5), 0.7 * np.sin(2 * np.pi * 440.0 * t_s), 0.0).astype(np.float32)
    track = jaw_from_voice(y, SR, joint_limits(joint, dt), JawOptions(), LEAD_S)
    t, deg = _played(track, dt)
    steps = np.diff(deg)
    moving = np.sign(np.where(np.abs(steps) > 1e-9, steps, 0.0))
    turns = np.count_nonzero(np.diff(moving[moving != 0]))
    assert turns == 1  # up once at the tone's start, down once at its end: no chatter
    hold = (t > 0.8) & (t < 3.4)
    assert np.ptp(deg[hold]) <= JawOptions().tolerance_deg and deg[hold].min() > 20.0
    assert _limit_problems(joint, t, deg, dt) == []


def test_keys_stay_within_the_tolerance_of_the_followed_curve(jaw):
    rig, joint = jaw
    y = syllables(ONSETS, DURATIONS, 4.0, sr=SR, seed=5)
    for tol in (0.2, 1.0, 3.0):
        track = jaw_from_voice(y, SR, joint_limits(joint, rig.dt), JawOptions(tolerance_deg=tol), LEAD_S)
        _, deg = _played(track, rig.dt)
        n = min(deg.size, track.angle_deg.size)
        assert np.abs(deg[:n] - track.angle_deg[:n]).max() <= tol + 1e-9


def test_offset_and_lead_move_the_track_on_the_show_timeline(jaw):
    rig, joint = jaw
    dt = rig.dt
    y = syllables([0.5], [0.3], 1.5, sr=SR)
    limits = joint_limits(joint, dt)
    base = jaw_from_voice(y, SR, limits, JawOptions(lead_ms=0), LEAD_S)
    moved = jaw_from_voice(y, SR, limits, JawOptions(lead_ms=100), LEAD_S, offset_s=1.0)
    first = [float(tr.key_t[np.argmax(tr.key_deg > 0)]) for tr in (base, moved)]
    assert first[1] - first[0] == pytest.approx(1.0 - 0.1, abs=dt + 1e-9)
    assert base.lead_s == 0.0 and moved.lead_s == pytest.approx(0.1)


def test_a_release_shorter_than_the_joint_can_close_is_the_joints_fastest(jaw):
    rig, joint = jaw
    limits = joint_limits(joint, rig.dt)
    span = 0.8 * 30.0
    # the fastest close, rest to rest, at 0.9 of 400 deg/s and 10000 deg/s^2: 24/360 + 360/9000 s, then a hop
    assert shortest_release_s(span, 0.01, limits) == pytest.approx(24 / 360 + 360 / 9000 + 0.01)


def test_a_brow_on_the_sibilant_band_follows_the_hiss_not_the_vowels(jaw):
    rig, _ = jaw
    brow = rig.joints[rig.joint_index("brow_l")]
    dt = rig.dt
    sr = 32000
    vowels, hiss = [0.3, 1.5], [0.9, 2.1]  # low, voiced bursts and high, hissed ones, apart
    y = (syllables(vowels, [0.3, 0.3], 3.0, sr=sr, band_hz=(150.0, 500.0), seed=1)
         + syllables(hiss, [0.2, 0.2], 3.0, sr=sr, band_hz=(4000.0, 7000.0), seed=2))
    for band, follows, ignores in (((3000.0, 9000.0), hiss, vowels), ((80.0, 600.0), vowels, hiss)):
        track = jaw_from_voice(y, sr, joint_limits(brow, dt), JawOptions(band_hz=band), LEAD_S)
        t, deg = _played(track, dt, until_s=3.0)
        for onset in follows:
            assert deg[(t > onset) & (t < onset + 0.15)].max() > 10.0, (band, onset)
        for onset in ignores:
            assert deg[(t > onset - 0.05) & (t < onset + 0.3)].max() == 0.0, (band, onset)
        assert _limit_problems(brow, t, deg, dt) == []


def test_a_band_above_the_recordings_rate_is_named():
    assert JawOptions(band_hz=(9000.0, 12000.0)).rate_problems(16000) == [
        "--band: 9000 Hz is above what a 16000 Hz recording holds (up to 7200 Hz); give a lower band"]
    assert JawOptions(band_hz=(3000.0, 12000.0)).rate_problems(16000) == []


@pytest.mark.parametrize("field, value", [("threshold_db", 3.0), ("attack_ms", -1.0), ("release_ms", math.nan),
                                          ("open_fraction", 0.0), ("open_fraction", 1.5), ("lead_ms", -5.0),
                                          ("tolerance_deg", 0.0), ("full_db", -50.0), ("band_hz", (500.0, 400.0)),
                                          ("band_hz", (10.0, 400.0))])
def test_options_out_of_bounds_are_named(field, value):
    problems = JawOptions(**{field: value}).problems()
    assert len(problems) == 1
    flag = {"open_fraction": "--open", "band_hz": "--band"}.get(field, "--" + field.replace("_", "-"))
    assert problems[0].startswith(f"{flag}: ")
