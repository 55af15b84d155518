"""The chaser: lock after N agreeing messages, freewheel, stop, jumps, direction, cues, offset, jitter."""

from __future__ import annotations

import numpy as np
import pytest

from controller.timecode.chase import SLEW_FRACTION, Chaser


def feed_run(chaser, clock_from, timecode_from, n, every_s=0.04):
    for k in range(n):
        chaser.heard(clock_from + k * every_s, timecode_from + k * every_s)


def test_it_locks_after_n_agreeing_messages_and_maps_timecode_to_show_time():
    chaser = Chaser(lock_frames=4, offset_s=3600.0)
    feed_run(chaser, 10.0, 3605.0, 3)
    assert chaser.at(10.09) == (None, None, "waiting")
    chaser.heard(10.12, 3605.12)
    show_t, stopped, state = chaser.at(10.13)
    assert stopped is None and state == "locked"
    assert show_t == pytest.approx(5.13)   # timecode 01:00:05.13 less the offset of an hour


def test_it_freewheels_up_to_the_limit_then_the_master_counts_as_stopped():
    chaser = Chaser(lock_frames=2, freewheel_s=1.0)
    feed_run(chaser, 0.0, 20.0, 5)                      # last heard at clock 0.16
    assert chaser.at(0.5).show_t == pytest.approx(20.5)
    freewheel = chaser.at(1.15)
    assert freewheel.show_t == pytest.approx(21.15) and freewheel.state == "freewheel"
    stopped = chaser.at(1.17)
    assert stopped.show_t is None and "freewheel" in stopped.stopped
    chaser.heard(1.2, 21.2)                              # once stopped, it stays stopped
    assert chaser.at(1.21).stopped


def test_a_master_that_never_locked_is_waited_for_without_a_limit():
    chaser = Chaser(lock_frames=4, freewheel_s=1.0)
    chaser.heard(0.0, 5.0)
    assert chaser.at(100.0) == (None, None, "waiting")


def test_a_jump_moves_the_lock_once_the_new_place_has_n_messages_and_plays_on_meanwhile():
    chaser = Chaser(lock_frames=3)
    feed_run(chaser, 0.0, 10.0, 5)
    assert chaser.at(0.2).show_t == pytest.approx(10.2)
    chaser.heard(0.24, 60.0)                             # the master located 50 s on
    assert chaser.at(0.25).show_t == pytest.approx(10.25)
    chaser.heard(0.28, 60.04)
    assert chaser.at(0.29).show_t == pytest.approx(10.29) and chaser.jumps == 0
    chaser.heard(0.32, 60.08)                            # the third there: the lock moves
    assert chaser.at(0.33).show_t == pytest.approx(60.09) and chaser.jumps == 1


def test_one_stray_message_changes_nothing():
    chaser = Chaser(lock_frames=3)
    feed_run(chaser, 0.0, 10.0, 5)
    chaser.heard(0.2, 3600.0)                            # a stale duplicate, a clock step: alone
    feed_run(chaser, 0.24, 10.24, 3)
    assert chaser.at(0.33).show_t == pytest.approx(10.33) and chaser.jumps == 0
    assert chaser.at(0.33).state == "locked"


def test_a_source_running_backwards_unlocks_and_forward_relocks():
    chaser = Chaser(lock_frames=2)
    feed_run(chaser, 0.0, 10.0, 3)
    for k in range(50):                                  # two seconds of it: alive, past the freewheel limit
        chaser.heard(0.2 + k * 0.04, 9.8 - k * 0.04, forward=False)
    assert chaser.at(2.2) == (None, None, "waiting")
    feed_run(chaser, 2.3, 9.0, 2)
    assert chaser.at(2.4).show_t == pytest.approx(9.1)


def test_a_cue_locks_at_once_and_runs_free_until_stopped():
    chaser = Chaser(lock_frames=4, freewheel_s=1.0)
    chaser.cue(5.0, 42.5)
    assert chaser.at(5.0).show_t == pytest.approx(42.5)
    free = chaser.at(65.0)                               # a minute on: no freewheel limit after a cue
    assert free.show_t == pytest.approx(102.5) and free.state == "free"
    chaser.stop("the master sent /cue/2/stop")
    assert chaser.at(65.01) == (None, "the master sent /cue/2/stop", "stopped")


def test_jittered_and_dropped_messages_play_within_a_millisecond_and_never_jerk():
    """50 messages a second, each late by 0..4 ms, a fifth lost: the show time played at 100 Hz is never ahead
    of the master's nor behind it by more than the longest delay (the least delayed message of the window wins;
    about a millisecond on average), and its steps are one tick give or take the slew."""
    rng = np.random.default_rng(17)
    chaser = Chaser()
    master_t0 = 1000.0                                   # the master's timecode 0 on our clock
    sends = np.arange(0.0, 20.0, 0.02)
    arrivals = sends + rng.uniform(0.0, 0.004, len(sends))
    kept = rng.random(len(sends)) > 0.2
    events = sorted(zip(arrivals[kept] + master_t0, sends[kept]))
    ticks = master_t0 + np.arange(0.5, 20.0, 0.01)
    played, e = [], 0
    for t in ticks:
        while e < len(events) and events[e][0] <= t:
            chaser.heard(*events[e])
            e += 1
        played.append(chaser.at(t).show_t)
    played = np.array(played)
    truth = ticks - master_t0
    assert np.all(played <= truth + 1e-9) and np.all(played >= truth - 0.004)
    assert np.mean(truth - played) < 0.001
    steps = np.diff(played)
    assert np.all(np.abs(steps - 0.01) <= SLEW_FRACTION * 0.01 + 1e-9)
