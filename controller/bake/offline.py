"""The show run offline through the one command stream: the limited goals a baked player replays.

Data form: ``goals_rad (T, J)`` float64, the command of every show tick 0..T-1 (`ticks_for` the show's duration at
the rig's control rate), and ``raw_ticks (T, J)`` the same through the servo map, unrounded; `raw_target_ticks`
the show's own targets of those ticks through the servo map, before any limit.

The run is the player's, without hardware or waiting: a `CommandStream` on a `SimulatedClock` with a backend
that records what it is told and reports the servos where they were told to be. It starts at the show's first
frame, at rest (the baked player's own soft start brings the servos there first), and ticks through the show
with the rig's limits, so what is baked is what `puppetrig play` would send after its soft start.
"""

from __future__ import annotations

import numpy as np

from controller.backend import DryBackend
from controller.clock import SimulatedClock
from controller.dynamixel.servo_map import ServoMap
from controller.stream import CommandStream, ticks_for


class RecordingBackend(DryBackend):
    """A dry backend that keeps every goal it was sent, (J,) rad each, in ``goals``."""

    name = "recording"

    def __init__(self, rig, start=None):
        super().__init__(rig, start=start)
        self.goals: list[np.ndarray] = []

    def write_goals(self, angles) -> None:
        super().write_goals(angles)
        self.goals.append(np.array(angles, dtype=float))


def limited_goals(show) -> np.ndarray:
    """(T, J) rad: the command stream's goals for every show tick, from the first frame at rest."""
    rig = show.rig
    n_ticks = ticks_for(show.duration, rig.dt)
    targets = show.sample(np.arange(n_ticks) * rig.dt)
    first = np.clip(targets[0], rig.lower, rig.upper)
    backend = RecordingBackend(rig, start=first)
    backend.open()
    stream = CommandStream(rig, backend, SimulatedClock())
    stream.start(present=first)
    for k in range(n_ticks):
        stream.wait(last=n_ticks - 1)
        stream.tick(targets[k])
    backend.close()
    return np.array(backend.goals)


def raw_goal_ticks(show) -> np.ndarray:
    """(T, J) float: the limited goals in raw servo ticks (direction, zero and gearing applied, unrounded)."""
    return ServoMap.from_rig(show.rig).raw_ticks(limited_goals(show))


def raw_target_ticks(show) -> np.ndarray:
    """(T, J) float: the show's targets of every show tick in raw servo ticks, unlimited and unrounded."""
    rig = show.rig
    return ServoMap.from_rig(rig).raw_ticks(show.sample(np.arange(ticks_for(show.duration, rig.dt)) * rig.dt))
