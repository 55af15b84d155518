"""The player chasing a master on a simulated clock: hold until locked, move there within the soft start's limits,
follow exactly, move (never teleport) when the master jumps, stop cleanly when it stops."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from controller.backend import DryBackend
from controller.clock import SimulatedClock
from controller.player import EXIT_MASTER_STOPPED, Player, PlayOptions
from controller.safety import Limits, check_commands, limits_of
from controller.show import load_show
from controller.timecode.chase import Chaser

ROOT = Path(__file__).resolve().parents[3]
WAVE = ROOT / "configs" / "shows" / "wave.yaml"


class ScriptedMaster:
    """A master heard by a `Chaser` on the player's clock: a message every `every_s` from clock `start`, its
    timecode `tc_at_start` then, running on at one second a second; `jumps` {clock: seconds added}; silent from
    `until`."""

    def __init__(self, chaser, start, tc_at_start, until, every_s=0.02, jumps=None):
        self.chaser, self.start, self.tc0, self.until, self.every = chaser, start, tc_at_start, until, every_s
        self.jumps = dict(jumps or {})
        self._next = start

    def truth(self, clock_t):
        return self.tc0 + (clock_t - self.start) + sum(np.where(clock_t >= at, by, 0.0) for at, by in self.jumps.items())

    def at(self, clock_t):
        while self._next <= clock_t and self._next < self.until:
            self.chaser.heard(self._next, self.truth(self._next))
            self._next += self.every
        return self.chaser.at(clock_t)


class Recording(DryBackend):
    def __init__(self, rig, clock):
        super().__init__(rig)
        self.clock, self.clock_s, self.goals = clock, [], []

    def write_goals(self, angles) -> None:
        super().write_goals(angles)
        self.clock_s.append(self.clock.now())
        self.goals.append(np.array(angles, dtype=float))


def chase(master_kwargs, loops=3):
    show = load_show(WAVE)
    clock = SimulatedClock()
    master = ScriptedMaster(Chaser(lock_frames=3, freewheel_s=1.0), **master_kwargs)
    backend = Recording(show.rig, clock)
    report = Player(show, backend, clock=clock, options=PlayOptions(loops=loops), show_time=master).run()
    return show, master, backend, report, np.array(backend.clock_s), np.array(backend.goals)


def reference(show, show_t, loops=3):
    """The show's pose at show time(s) `show_t`, played `loops` times (wrapped as the player wraps)."""
    t = np.atleast_1d(show_t)
    return show.sample(np.where(t >= show.duration * loops, show.duration, np.mod(t, show.duration)))


def test_it_holds_until_locked_moves_there_gently_follows_and_stops_when_the_master_stops():
    show, master, backend, report, clock_s, goals = chase(dict(start=0.5, tc_at_start=2.0, until=8.0))
    limits, dt = limits_of(show.rig), show.rig.dt
    locked_at = 0.5 + 2 * 0.02                             # the third message
    assert np.all(goals[clock_s < locked_at] == 0.0)       # held where it stood
    assert check_commands(goals, limits, dt, np.zeros(show.rig.n_joints)) == []
    # Followed exactly once there: the pose of the master's time at every tick (the rejoin took < 3 s).
    follow = (clock_s > locked_at + 3.0) & (clock_s < 7.98)
    np.testing.assert_allclose(goals[follow], reference(show, master.truth(clock_s[follow])), atol=1e-9)
    # The move there is the soft start's: from rest, inside half the limits, until it meets the show.
    moving = (clock_s >= locked_at) & (clock_s < locked_at + 3.0)
    met = np.flatnonzero(np.all(np.abs(goals[moving] - reference(show, master.truth(clock_s[moving]))) < 1e-9, 1))
    assert met.size and met[0] > 10
    half = Limits(limits.lower, limits.upper, 0.5 * limits.max_speed, 0.5 * limits.max_accel)
    assert check_commands(goals[moving][:met[0]], half, dt, goals[clock_s < locked_at][-1], tol=1e-6) == []
    # Silent from 8.0 (last message 7.98): freewheeled 1 s, then braked to rest and held by on_stop.
    assert report.master_stopped and "freewheel" in report.master_stopped
    assert report.exit_code == EXIT_MASTER_STOPPED
    assert 7.98 + 1.0 < clock_s[-1] < 7.98 + 1.0 + 1.0
    assert np.all(goals[-1] == goals[-2]) and backend.events[-2:] == ["hold", "close"]
    assert report.show_time_s == pytest.approx(master.truth(7.98 + 1.0), abs=0.02)


def test_a_jump_of_the_master_is_a_move_within_the_limits_then_followed():
    show, master, _, report, clock_s, goals = chase(dict(start=0.0, tc_at_start=0.0, until=9.0,
                                                         jumps={3.0: 4.0}))
    limits, dt = limits_of(show.rig), show.rig.dt
    assert check_commands(goals, limits, dt, np.zeros(show.rig.n_joints)) == []   # never a teleport
    before = (clock_s > 2.0) & (clock_s < 3.0)
    after = (clock_s > 6.0) & (clock_s < 8.98)
    for span in (before, after):
        np.testing.assert_allclose(goals[span], reference(show, master.truth(clock_s[span])), atol=1e-9)
    jump = np.flatnonzero(clock_s >= 3.0)[0]
    target_then = reference(show, master.truth(3.0))[0]
    assert np.abs(goals[jump] - goals[jump - 1]).max() < np.abs(target_then - goals[jump - 1]).max()
    assert report.exit_code == EXIT_MASTER_STOPPED


def test_the_show_s_end_ends_a_chase_that_the_master_runs_past():
    show, master, _, report, clock_s, goals = chase(dict(start=0.0, tc_at_start=0.0, until=60.0), loops=1)
    assert report.exit_code == 0 and report.master_stopped is None
    assert report.show_time_s >= show.duration and clock_s[-1] < show.duration + 0.1
    np.testing.assert_allclose(goals[-1], reference(show, show.duration, loops=1)[0], atol=1e-9)


def test_a_master_that_never_starts_holds_the_puppet_until_the_signal():
    """No lock, ever: every goal is the start pose, on_tick is never told a show time; Ctrl-C (here: the stop
    flag set at clock 2 s) ends it with 130."""
    show = load_show(WAVE)
    clock = SimulatedClock()
    backend = Recording(show.rig, clock)
    chaser, told = Chaser(), []

    class Silent:
        def at(self, clock_t):
            if clock_t >= 2.0:
                player.stop_request.signum = 2
            return chaser.at(clock_t)

    player = Player(show, backend, clock=clock, show_time=Silent(), on_tick=lambda r, t: told.append(t))
    report = player.run()
    assert report.stopped_by == 2 and report.exit_code == 130
    assert len(backend.goals) > 150 and np.all(np.array(backend.goals) == 0.0) and told == []
