"""The one command stream: joint targets in, limited goals out to a backend, one tick at a time.

Every path that moves a servo goes through a `CommandStream`: the player, the live controller, the
calibration dry run (and the bake, which runs it offline on a `SimulatedClock`). Nothing else calls
``backend.write_goals``. Data form: (J,) float64 radians in rig joint order.

A tick (`tick`): the backend catches up to the clock (``advance``: a simulation steps its physics), the
servos are read (``read_state``: the state this tick's decisions and logs use), the targets pass the
`Limiter` (range, speed, acceleration), and the command is written (``write_goals``). Reading before
writing keeps the command the freshest thing on the wire and lets a joint held by hand follow its
present angle in the same tick.

The schedule (`wait`): tick i is due at ``t0 + i * dt``, absolute deadlines from the start, so no drift
accumulates. A tick that starts a whole tick or more late is handled by the stream's ``on_late``:
``"skip"`` jumps to the tick due now (the player, live control: a burst of missed commands would move the
servos faster than the limiter planned), ``"shift"`` moves the schedule back (the dry run: its plan gets
slower than asked, never faster).

The start (`start`): the measured pose is read, a pose far outside the ranges is refused
(`controller.safety.StartRefused`), and the limiter starts there, at rest; `soft_start` plans the
synchronized minimum-jerk move from there to a first frame. The end: `brake` brings every joint to rest
inside its acceleration limit, tick by tick on the clock; `stop` applies the rig's ``on_stop``.

The stream owns no I/O of its own: the clock and the backend are handed in.
"""

from __future__ import annotations

import logging
import math
from typing import NamedTuple

import numpy as np

from controller.backend import Backend, BackendError, ServoState
from controller.clock import Clock
from controller.limiter import Limiter
from controller.safety import Limits, check_start_pose, limits_of, soft_start, stopping_distance

log = logging.getLogger(__name__)

LATE_FRACTION = 0.25      # a tick this far past its deadline (in ticks) counts as late
MAX_BRAKE_TICKS = 2000    # upper bound on braking after a stop request (20 s at 100 Hz)
AT_REST_RAD_S = 1e-9      # a joint slower than this has stopped
ON_LATE = ("skip", "shift")


class Tick(NamedTuple):
    """When a tick ran. index : its number since `start` (skipped ticks counted). t_s : clock seconds since
    the start. lateness_s : how far past its deadline it began. skipped : whole ticks skipped before it.
    late : lateness beyond `LATE_FRACTION` of a tick. (A NamedTuple: made every tick, it must be cheap.)"""

    index: int
    t_s: float
    lateness_s: float
    skipped: int
    late: bool


class CommandStream:
    """Targets to servos through the safety layer, for one rig on one open backend.

    rig : the rig. backend : an open `Backend` for it. clock : a `controller.clock.Clock`.
    limits : the `Limits` to enforce (default: the rig's, `controller.safety.limits_of`).
    on_late : "skip" or "shift" (module docstring).

    After `start`: ``limiter`` is the stream's `Limiter`, ``state`` the last `ServoState` read,
    ``command`` the last command written (J,), ``t0`` the clock time of tick 0.
    """

    def __init__(self, rig, backend: Backend, clock: Clock, limits: Limits | None = None, on_late: str = "skip"):
        if on_late not in ON_LATE:
            raise ValueError(f"on_late must be one of {', '.join(ON_LATE)}, not {on_late!r}")
        self.rig, self.backend, self.clock = rig, backend, clock
        self.limits = limits if limits is not None else limits_of(rig)
        self.dt = rig.dt
        self.on_late = on_late
        self.limiter: Limiter | None = None
        self.state: ServoState | None = None
        self.command: np.ndarray | None = None
        self.t0 = 0.0
        self._next = 0      # the index of the next tick `wait` schedules
        self._origin = 0.0  # clock time of tick 0 of the schedule (moves back on a shifted late tick)

    # --- start ---------------------------------------------------------------------------------------
    def start(self, check: bool = True, present=None) -> np.ndarray:
        """Read the measured pose (J,) rad and start the stream there, at rest; the schedule starts now.

        present : the pose just read, when the caller has read it already (its own checks come first).

        check : refuse a pose far outside the ranges, or a joint that reads no number (`StartRefused`;
        nothing is written). Unchecked (the dry run checks its own joint), a joint that reads no number
        starts at 0.
        """
        if present is None:
            present = self.backend.read_state().position
        present = np.array(present, dtype=float)
        if check:
            check_start_pose(self.rig, present)
        self.restart(present)
        self.t0 = self._origin = self.clock.now()
        self._next = 0
        return present

    def restart(self, present) -> np.ndarray:
        """The limiter at `present` (J,) rad, at rest (non-finite readings: the last command); returns where."""
        last = self.limiter.position if self.limiter is not None else np.zeros(self.rig.n_joints)
        at = np.where(np.isfinite(present), present, last)
        if self.limiter is None:
            self.limiter = Limiter(self.limits, self.dt, position=at)
        else:
            self.limiter.reset(at)
        self.command = self.limiter.position.copy()
        return at

    def soft_start(self, target, speed_fraction: float = 0.5) -> np.ndarray:
        """(N, J) rad: the synchronized minimum-jerk move from the last command to `target` (`safety.soft_start`)."""
        return soft_start(self.limiter.position, target, self.limits, self.dt, speed_fraction=speed_fraction)

    # --- the schedule ----------------------------------------------------------------------------------
    def reschedule(self, restart_time: bool = False) -> None:
        """Tick 0 of a new schedule is due now (a loop that starts some time after `start`).

        restart_time : the backend's time starts again from 0 now too (`t0`), as for a show whose first
        tick is its time 0; otherwise it goes on from `start`.
        """
        self._origin = self.clock.now()
        self._next = 0
        if restart_time:
            self.t0 = self._origin

    def wait(self, last: int | None = None) -> Tick:
        """Sleep until the next tick's deadline; a tick late by whole ticks skips or shifts (``on_late``).

        last : the index not to skip past (the end of a show), when skipping.
        """
        dt, i = self.dt, self._next
        deadline = self._origin + i * dt
        self.clock.sleep_until(deadline)
        now = self.clock.now()
        lateness, skipped = now - deadline, 0
        if lateness >= dt:
            if self.on_late == "shift":
                self._origin = now - i * dt
            else:
                skipped = int(lateness // dt)
                if last is not None:
                    skipped = max(0, min(skipped, last - i))
                i += skipped
                lateness = now - (self._origin + i * dt)
        self._next = i + 1
        return Tick(index=i, t_s=now - self.t0, lateness_s=lateness, skipped=skipped,
                    late=lateness > LATE_FRACTION * dt)

    # --- ticks -----------------------------------------------------------------------------------------
    def read(self) -> ServoState:
        """The backend catches up to the clock and the servos are read (`state`); nothing is written."""
        self.backend.advance(self.clock.now() - self.t0)
        self.state = self.backend.read_state()
        return self.state

    def tick(self, targets, hand: np.ndarray | None = None) -> np.ndarray:
        """One tick now: advance, read, limit `targets` (J,) rad, write; returns the command (J,) rad.

        hand : (J,) bool, joints a hand holds (torque off): their stream restarts at their present angle,
        at rest, and their command is that angle, so torque on holds them where the hand left them.
        """
        state = self.read()
        if hand is not None and hand.any():
            present = np.asarray(state.position, dtype=float)
            at = np.where(hand & np.isfinite(present), present, self.limiter.position)
            self.limiter.reset_joints(hand, at)
            targets = np.where(hand, at, targets)
        command = self.limiter.step(targets)
        self.backend.write_goals(command)
        self.command = command
        return command

    def follow(self) -> ServoState:
        """A tick that writes nothing (servos stopped or limp): the stream follows the present pose instead."""
        state = self.read()
        self.restart(np.asarray(state.position, dtype=float))
        return state

    # --- the end ---------------------------------------------------------------------------------------
    def brake_target(self) -> np.ndarray:
        """(J,) rad: where each joint comes to rest if it brakes now at its acceleration limit (inside the range)."""
        v = self.limiter.velocity
        stop_at = self.limiter.position + np.sign(v) * stopping_distance(v, self.limits.max_accel, self.dt)
        return np.clip(stop_at, self.limits.lower, self.limits.upper)

    def brake(self, on_tick=None, max_ticks: int = MAX_BRAKE_TICKS) -> int:
        """Bring every joint to rest inside its acceleration limit, one scheduled tick at a time.

        on_tick : called with (Tick, command) after each braking tick (logs). Returns the ticks it took.
        """
        for n in range(max_ticks):
            if np.all(np.abs(self.limiter.velocity) < AT_REST_RAD_S):
                return n
            target = self.brake_target()
            tick = self.wait()
            command = self.tick(target)
            if on_tick is not None:
                on_tick(tick, command)
        return max_ticks

    def stop(self, on_stop: str) -> str | None:
        """Apply `on_stop` ("hold" / "relax"); a backend that cannot (a dead bus) is logged, its error returned."""
        try:
            self.backend.stop(on_stop)
        except BackendError as exc:
            log.error("could not apply on_stop %s: %s", on_stop, exc)
            return str(exc)
        return None


def ticks_for(duration_s: float, step_s: float) -> int:
    """Ticks that cover ``0 .. duration_s`` at ``step_s`` show seconds a tick, both ends included."""
    return int(math.floor(duration_s / step_s + 1e-9)) + 1
