"""The chaser: timestamped times from a master in, the show time to play now out (lock, freewheel, jumps).

Pure and clock-free: every call is given the clock time (seconds, the player's clock) it happens at. The
receivers (`controller.timecode.osc`, `.midi`) call `heard` from their threads; the player asks `at` once a
tick (`controller.player.ShowTimeSource`). Thread-safe by one lock.

The model: the master runs at one second a second, so each message gives a phase ``timecode - clock_t``. A
message can arrive late (a busy network, a burst) but never early, so the phase taken is the largest of the
last `WINDOW_S` of messages (the least delayed), and the phase played slews toward it by at most
`SLEW_FRACTION` of real time (a jittery master never jerks the targets).

- Lock: `lock_frames` messages in a row that agree within `tolerance_s`. Before the lock, and while relocking,
  `at` says ``show_t=None``: the player holds.
- Freewheel: once locked, a silent master is played on by this clock for up to `freewheel_s`; then `at` says
  ``stopped``: the master has stopped (or is lost), and the player brakes and applies on_stop.
- Jump: messages that disagree with the lock by more than `tolerance_s` but agree with each other, `lock_frames`
  of them in a row, are a master that located elsewhere: the lock moves there (the player moves to the new place
  at the soft start's limits). Until then the old lock plays on, so one stray message changes nothing.
- Backwards (an MTC source shuttling back) unlocks; a master running forward again relocks.
- Cues (QLab-style, `cue`): a deliberate locate: locked at once, and free-running on this clock, with no
  freewheel limit, until the next message; `stop` (``/puppetrig/stop``, ``/cue/<n>/stop``) stops at once.
- Offset: show time = timecode - `offset_s` (``--offset 3600``: timecode 01:00:00:00 is the show's 0).
"""

from __future__ import annotations

import threading
from collections import deque
from typing import NamedTuple

LOCK_FRAMES = 4          # messages in a row that agree before the show follows
FREEWHEEL_S = 1.0        # played on through a silence this long, then the master counts as stopped
TOLERANCE_S = 0.1        # a message further than this from the lock is a jump (jitter stays far below it)
WINDOW_S = 0.5           # the phase is the least delayed message of this last stretch
SLEW_FRACTION = 0.05     # the phase played moves toward the heard one at most 5 % of real time
QUIET_S = 0.25           # a master silent this long shows as freewheeling (the progress line only)


class Chase(NamedTuple):
    """What the player plays now. show_t : show seconds, or None (not locked: hold). stopped : why the master
    counts as stopped (brake, on_stop), else None. state : "waiting", "locked", "freewheel", "free" (after a
    cue), "stopped" (for the progress line)."""

    show_t: float | None
    stopped: str | None
    state: str


class Chaser:
    """Follows one master (module docstring). The times given to `heard` and `at` must come from one clock."""

    def __init__(self, lock_frames: int = LOCK_FRAMES, freewheel_s: float = FREEWHEEL_S, offset_s: float = 0.0,
                 tolerance_s: float = TOLERANCE_S):
        if lock_frames < 1:
            raise ValueError(f"lock_frames must be 1 or more, not {lock_frames}")
        if not freewheel_s > 0:
            raise ValueError(f"freewheel_s must be > 0, not {freewheel_s}")
        self.lock_frames, self.freewheel_s, self.offset_s = lock_frames, freewheel_s, offset_s
        self.tolerance_s = tolerance_s
        self._lock = threading.Lock()
        self._phases: deque[tuple[float, float]] = deque()  # (clock_t, phase) of the run of agreeing messages
        self._agreeing = 0
        self._elsewhere: list[tuple[float, float]] = []    # a run that disagrees with it: a jump, once long enough
        self._locked = self._free = False
        self._ever_locked = False
        self._last_heard: float | None = None
        self._played: float | None = None   # the phase played (slewed), once locked
        self._asked: float | None = None    # the clock time of the last `at`
        self._stopped: str | None = None
        self.jumps = 0                      # times the master jumped while locked (a report's figure)

    # --- the receivers' side -------------------------------------------------------------------------------
    def heard(self, clock_t: float, timecode_s: float, forward: bool = True) -> None:
        """The master was at `timecode_s` when its message arrived at `clock_t`."""
        with self._lock:
            if self._stopped is not None:
                return
            if not forward:  # alive, but not to be followed
                self._unlock()
                self._last_heard = clock_t
                return
            phase = timecode_s - clock_t
            if self._phases and abs(phase - self._heard_phase()) > self.tolerance_s:
                if not self._elsewhere or abs(phase - max(p for _, p in self._elsewhere)) > self.tolerance_s:
                    self._elsewhere = []
                self._elsewhere.append((clock_t, phase))
                if len(self._elsewhere) < self.lock_frames:
                    return
                self.jumps += self._locked
                elsewhere = self._elsewhere
                self._unlock()
                self._phases.extend(elsewhere)
                self._agreeing = len(elsewhere) - 1
            else:
                self._elsewhere = []
                self._phases.append((clock_t, phase))
            self._last_heard, self._free = clock_t, False
            while self._phases[0][0] < clock_t - WINDOW_S:
                self._phases.popleft()
            self._agreeing += 1
            if self._agreeing >= self.lock_frames:
                self._locked = self._ever_locked = True

    def cue(self, clock_t: float, timecode_s: float) -> None:
        """A cue started: the show is at `timecode_s` now and runs on from there (locked at once, no freewheel)."""
        with self._lock:
            if self._stopped is not None:
                return
            self._unlock()
            self._phases.append((clock_t, timecode_s - clock_t))
            self._last_heard = clock_t
            self._locked = self._ever_locked = self._free = True

    def stop(self, why: str) -> None:
        """The master said it stopped."""
        with self._lock:
            self._stopped = self._stopped or why

    def _unlock(self) -> None:
        self._phases.clear()
        self._elsewhere = []
        self._agreeing = 0
        self._locked = self._free = False
        self._played = None

    def _heard_phase(self) -> float:
        return max(p for _, p in self._phases)

    # --- the player's side ---------------------------------------------------------------------------------
    def at(self, clock_t: float) -> Chase:
        """The show time to play at clock time `clock_t` (`Chase`)."""
        with self._lock:
            asked, self._asked = self._asked, clock_t
            if self._stopped is None and self._ever_locked and not self._free \
                    and clock_t - self._last_heard > self.freewheel_s:
                self._stopped = f"no timecode for {self.freewheel_s:g} s (the freewheel limit): the master stopped"
            if self._stopped is not None:
                return Chase(None, self._stopped, "stopped")
            if not self._locked:
                return Chase(None, None, "waiting")
            heard = self._heard_phase()
            if self._played is None or asked is None:
                self._played = heard
            else:
                step = SLEW_FRACTION * max(clock_t - asked, 0.0)
                self._played += min(max(heard - self._played, -step), step)
            state = "free" if self._free else "freewheel" if clock_t - self._last_heard > QUIET_S else "locked"
            return Chase(clock_t + self._played - self.offset_s, None, state)
