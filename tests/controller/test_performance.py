"""The README's twenty-second performance (configs/shows/performance.yaml): what it says it does, at the times
worked out by hand from the cues (a cue's key at t_k lands at cue.t + t_k / speed, its angle times scale), and
the key counts the README and the file's header quote."""

import math

import pytest
import yaml

from controller.show import load_show

from ..kinematics.rigs import CONFIGS

PERFORMANCE = CONFIGS / "shows" / "performance.yaml"


@pytest.fixture(scope="module")
def show():
    return load_show(PERFORMANCE)


def deg(show, joint, t):
    return math.degrees(show.sample([t])[0, show.rig.joint_index(joint)])


def test_it_loads_clean_and_lasts_twenty_seconds(show):
    assert show.warnings == ()
    assert show.duration == pytest.approx(20.0)


@pytest.mark.parametrize("t", [4.2 + 0.14, 9.6 + 0.14 / 0.8, 18.0 + 0.14 / 0.5])
def test_three_blinks_shut_the_lids(show, t):
    assert deg(show, "lids", t) == pytest.approx(60.0, abs=1e-9)
    assert deg(show, "lids", t + 0.4) < 1.0  # open again


def test_it_wakes_with_heavy_lids_and_a_lowered_head(show):
    assert (deg(show, "lids", 0), deg(show, "neck_tilt", 0)) == pytest.approx((55.0, 25.0))
    assert (deg(show, "lids", 1.6), deg(show, "neck_tilt", 2.2)) == pytest.approx((0.0, 0.0), abs=1e-9)


def test_the_eyes_lead_the_neck_left_then_right(show):
    # look_left at 3.0: the eyes reach 25 deg at +0.1 s while the neck has barely started (its 30 deg is at +0.6 s)
    assert deg(show, "eyes_pan", 3.1) == pytest.approx(25.0, abs=1e-9)
    assert deg(show, "neck_pan", 3.1) < 5.0
    assert deg(show, "neck_pan", 3.6) == pytest.approx(30.0, abs=1e-9)
    # the mirrored cue at 5.5 with {neck_pan: -neck_pan, eyes_pan: -eyes_pan}: the same move to the right
    assert deg(show, "eyes_pan", 5.6) == pytest.approx(-25.0, abs=1e-9)
    assert deg(show, "neck_pan", 6.1) == pytest.approx(-30.0, abs=1e-9)


def test_both_brows_lift_in_surprise_then_one_a_little(show):
    assert deg(show, "brow_l", 8.4) == pytest.approx(22.0, abs=1e-9)
    assert deg(show, "brow_r", 8.4) == pytest.approx(22.0, abs=1e-9)  # mirror: true puts brow_l's keys on brow_r
    assert deg(show, "brow_l", 16.7) == pytest.approx(0.3 * 22.0, abs=1e-9)
    assert deg(show, "brow_r", 16.7) == pytest.approx(0.0, abs=1e-9)


def test_five_seconds_of_talking(show):
    spec = yaml.safe_load(PERFORMANCE.read_text())
    syllables = [c for c in spec["cues"] if c["move"] == "syllable"]
    assert len(syllables) == 16
    assert syllables[0]["t"] == 10.0 and syllables[-1]["t"] + 0.28 / syllables[-1].get("speed", 1) > 15.0
    for cue in syllables:  # each syllable's peak: 12 deg at +0.14 s, scaled
        peak = cue["t"] + 0.14 / cue.get("speed", 1.0)
        assert deg(show, "jaw", peak) == pytest.approx(12.0 * cue.get("scale", 1.0), abs=1e-9)
    assert deg(show, "jaw", 9.0) == pytest.approx(0.0, abs=1e-9)
    assert deg(show, "jaw", 17.0) == pytest.approx(0.0, abs=1e-9)


def test_it_takes_under_a_third_of_the_keys_written_flat(show):
    spec = yaml.safe_load(PERFORMANCE.read_text())
    written = (sum(len(keys) for move in spec["moves"].values() for keys in move.values())
               + sum(len(track["keys"]) for track in spec["tracks"].values()))
    flat = sum(track.n_keys for track in show.tracks if track is not None)
    assert (written, len(spec["cues"]), flat) == (35, 27, 109)
