"""Clocks the control loops run on: `now()` in seconds and `sleep_until(t)`, injected, never read from the system.

- `MonotonicClock`: wall time from ``time.monotonic`` (hardware; never ``time.time``, which jumps);
- `SimulatedClock`: jumps to each deadline at once (``--fast``, tests, offline runs such as a bake);
- the audio device's clock for shows with sound comes in beside these (DESIGN.md, the audio issue).

Deadlines are absolute (``t0 + i * dt``, as mido's ``MidiFile.play`` schedules), so no drift accumulates;
`controller.stream.CommandStream.wait` keeps that schedule.
"""

from __future__ import annotations

import time
from typing import Protocol


class Clock(Protocol):
    def now(self) -> float: ...
    def sleep_until(self, t: float) -> None: ...


class MonotonicClock:
    """Wall time from `time.monotonic`; sleeps until a deadline."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, t: float) -> None:
        delay = t - time.monotonic()
        if delay > 0:
            time.sleep(delay)


class SimulatedClock:
    """A clock that jumps to each deadline at once: `--fast` runs and tests."""

    def __init__(self, start: float = 0.0):
        self.t = start

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)
