"""Test helpers for the mock backend with physics, whose emulator steps MuJoCo on wall time in its own
process: nothing here waits a fixed time or counts ticks.

- `HeldUntilPowered`: a `MujocoMotion` whose puppet is held still (a hand on the arm) until the first
  servo's torque is on. Without it a raised arm falls for as long as the host takes to open the bus, and
  `DynamixelBackend.open` then holds it wherever it had got to (goal = present): on a loaded machine the
  held pose depended on the scheduler. Picklable (a module-level class, no pytest import), so it crosses
  to the emulator process.
- `settled`: poll a reading until it stops changing; `poll`: until it meets a condition; each with a
  deadline only a real fault misses.
"""

from __future__ import annotations

import time

import numpy as np

from controller.dynamixel.tables import Item
from sim.mujoco_motion import MujocoMotion

SETTLE_DEADLINE_S = 30.0


class HeldUntilPowered(MujocoMotion):
    def __call__(self, bank):
        servos = super().__call__(bank)
        held = [True]

        def motion(bank, dt_s):
            if held[0]:
                held[0] = not any(s is not None and s.read(Item.TORQUE_ENABLE) for s in servos.servos)
                if held[0]:
                    return
            servos(bank, dt_s)
        return motion


def settled(read, tol: float, reads: int = 20, poll_s: float = 0.01, deadline_s: float = SETTLE_DEADLINE_S):
    """The last value of ``read()`` (an array) once `reads` readings in a row lie within `tol` of each other
    (per element); AssertionError naming the spread if that does not happen within `deadline_s`.

    The emulator answers a read only between its motion steps, and a step after a stall still makes up
    `sim.mujoco_motion.MAX_CATCH_UP_S` of physics, so `reads` answered readings `poll_s` apart span
    physics time however slow the host: a joint still moving cannot pass for settled.
    """
    window: list[np.ndarray] = []
    end = time.monotonic() + deadline_s
    while True:
        window = (window + [np.asarray(read(), dtype=float)])[-reads:]
        spread = np.ptp(np.stack(window), axis=0)
        if len(window) == reads and np.all(spread <= tol):
            return window[-1]
        if time.monotonic() > end:
            raise AssertionError(f"not settled within {deadline_s:g} s: spread {spread} over the last "
                                 f"{len(window)} readings (tolerance {tol})")
        time.sleep(poll_s)  # polling, not synchronisation: the readings decide


def poll(read, done, poll_s: float = 0.01, deadline_s: float = SETTLE_DEADLINE_S):
    """The first ``read()`` for which ``done(value)`` holds; AssertionError with the last value after `deadline_s`."""
    end = time.monotonic() + deadline_s
    while not done(value := read()):
        if time.monotonic() > end:
            raise AssertionError(f"not reached within {deadline_s:g} s: last reading {value}")
        time.sleep(poll_s)  # polling, not synchronisation: the condition decides
    return value
