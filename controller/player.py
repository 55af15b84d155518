"""The real-time player: a show, sampled tick by tick, through the safety layer, to a backend.

Timing: tick i is due at ``t0 + i / rate`` (absolute deadlines from the start, so no drift
accumulates, as mido's ``MidiFile.play`` schedules). Ticks ``i < n_soft`` are the soft start
(show time below 0); then show time ``s = from + (i - n_soft) · dt · speed``. A tick that
starts more than `LATE_FRACTION` of a tick after its deadline is late; when whole ticks were
missed the player skips ahead to the current one rather than sending the missed commands in a
burst (a burst would move the servos faster than the limiter planned).

The clock is injected: `MonotonicClock` sleeps for real, `SimulatedClock` only advances (for
``--fast`` and tests). Stopping: a SIGINT / SIGTERM sets a flag that the loop sees within one
tick; the player then brakes every joint to rest inside its acceleration limit, applies the
rig's ``on_stop`` and returns the signal in the report (the CLI exits 130 / 143).
"""

from __future__ import annotations

import csv
import logging
import math
import signal
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from controller.backend import Backend, BackendError, ServoState
from controller.safety import Limiter, Limits, soft_start, stopping_distance
from controller.show import Show

log = logging.getLogger(__name__)

LATE_FRACTION = 0.25      # a tick this far past its deadline (in ticks) counts as late
FAR_OUTSIDE_RAD = math.radians(10.0)  # a present angle this far outside the range refuses the start
BLOCK_TICKS = 256         # the show is sampled this many ticks ahead at a time
MAX_BRAKE_TICKS = 2000    # upper bound on braking after a stop request (20 s at 100 Hz)
EXIT_START_REFUSED = 3    # a joint far outside its range: mounting or calibration
EXIT_FAULT = 4            # the backend failed or a servo fault stopped the show


class Clock(Protocol):
    def now(self) -> float: ...
    def sleep_until(self, t: float) -> None: ...


class MonotonicClock:
    """Wall time from `time.monotonic`; sleeps until a deadline (never `time.time`)."""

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


class StartRefused(RuntimeError):
    """The present pose is not one the show may start from (a wrongly mounted or uncalibrated servo)."""


@dataclass(frozen=True)
class PlayOptions:
    speed: float = 1.0          # show seconds per wall second
    start_s: float = 0.0        # --from
    end_s: float | None = None  # --to (default: the show's end)
    loops: int = 1              # --loops: the show's duration times this many
    soft_start_fraction: float = 0.5  # of the speed/accel limits, for the move to the first frame


@dataclass
class PlayReport:
    ticks: int = 0
    soft_start_ticks: int = 0
    late_ticks: int = 0
    skipped_ticks: int = 0
    max_lateness_s: float = 0.0
    stopped_by: int | None = None  # signal number, or None when the show ran to its end
    show_time_s: float = 0.0
    limited_ticks: int = 0         # ticks where safety changed the show's command
    fault: str | None = None       # why the backend stopped the show (on_fault: stop, a lost bus)
    faults: list[str] = field(default_factory=list)  # joints reported faulty while the show went on
    lateness_s: list[float] = field(default_factory=list, repr=False)

    @property
    def exit_code(self) -> int:
        if self.fault is not None:
            return EXIT_FAULT
        return 0 if self.stopped_by is None else 128 + self.stopped_by


class TickLog:
    """The ``--log`` CSV: one row per tick, flushed as it goes so an interrupted run keeps its log."""

    def __init__(self, path: str | Path, joint_names):
        self._file = open(path, "w", newline="", buffering=1)
        self._writer = csv.writer(self._file)
        self._writer.writerow(["t_s", "late"] + [f"{j}.goal_deg" for j in joint_names]
                              + [f"{j}.present_deg" for j in joint_names])

    def row(self, t_s: float, late: bool, goal: np.ndarray, present: np.ndarray) -> None:
        self._writer.writerow([f"{t_s:.6f}", int(late)] + [f"{v:.6f}" for v in np.degrees(goal)]
                              + [f"{v:.4f}" for v in np.degrees(present)])
        self._file.flush()

    def close(self) -> None:
        self._file.close()


class StopSignals:
    """SIGINT/SIGTERM set a flag instead of raising, restored on exit (main thread only)."""

    def __init__(self):
        self.signum: int | None = None
        self._old = {}

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            for sig in (signal.SIGINT, signal.SIGTERM):
                self._old[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame):
        self.signum = signum

    def __exit__(self, *exc):
        for sig, handler in self._old.items():
            signal.signal(sig, handler)


def limits_of(rig) -> Limits:
    return Limits(lower=rig.lower, upper=rig.upper, max_speed=rig.max_speed, max_accel=rig.max_accel)


def check_start_pose(rig, present: np.ndarray) -> None:
    """Refuse a start from a pose far outside the joint ranges, naming the joint."""
    for j, joint in enumerate(rig.joints):
        p = present[j]
        if not np.isfinite(p) or p < joint.lower - FAR_OUTSIDE_RAD or p > joint.upper + FAR_OUTSIDE_RAD:
            raise StartRefused(
                f"{rig.path.name}: joint {joint.name} (servo {joint.servo.id}) reads {math.degrees(p):.1f} deg, "
                f"far outside its range {math.degrees(joint.lower):g}..{math.degrees(joint.upper):g}; "
                "check how the servo is mounted and its zero_ticks / direction (puppetrig calibrate)")


class Player:
    """Plays one show on one backend. `on_tick(report, show_time_s)` is called after every tick."""

    def __init__(self, show: Show, backend: Backend, clock: Clock | None = None,
                 options: PlayOptions = PlayOptions(), log_path: str | Path | None = None,
                 on_tick: Callable[[PlayReport, float], None] | None = None):
        if options.speed <= 0 or not math.isfinite(options.speed):
            raise ValueError(f"--speed must be a positive number, got {options.speed}")
        self.show, self.backend = show, backend
        self.rig = show.rig
        self.clock = clock or MonotonicClock()
        self.options = options
        self.log_path = log_path
        self.on_tick = on_tick
        self.report = PlayReport()
        self.stop_request = StopSignals()

    # --- the section of show time to play -----------------------------------------------
    def _show_span(self) -> tuple[float, float]:
        o = self.options
        total = self.show.duration * max(o.loops, 1)
        end = total if o.end_s is None else min(o.end_s, total)
        if not 0 <= o.start_s <= end:
            raise ValueError(f"--from {o.start_s:g} must lie in 0..{end:g} s (the section's end)")
        return o.start_s, end

    def _sample(self, show_times: np.ndarray) -> np.ndarray:
        if self.options.loops > 1 and self.show.duration > 0 and not self.show.loop:
            # Played N times: wrap like a looping show, but end on the last key of the last pass.
            wrapped = np.mod(show_times, self.show.duration)
            wrapped[show_times >= self.show.duration * self.options.loops] = self.show.duration
            show_times = wrapped
        return self.show.sample(show_times)

    # --- the run ---------------------------------------------------------------------
    def run(self) -> PlayReport:
        log_file = TickLog(self.log_path, self.rig.joint_names) if self.log_path else None
        opened = False
        try:
            with self.stop_request:
                self.backend.open()
                opened = True
                self._play(log_file)
        except BackendError as exc:
            self.report.fault = str(exc)
        finally:
            try:
                if opened:
                    self.backend.stop(self.rig.on_stop)
            except BackendError as exc:  # a dead bus cannot take on_stop; say so, still release the port
                log.error("could not apply on_stop %s: %s", self.rig.on_stop, exc)
                self.report.fault = self.report.fault or str(exc)
            finally:
                self.backend.close()
                if log_file:
                    log_file.close()
        return self.report

    def _play(self, log_file: TickLog | None) -> None:
        rig, dt = self.rig, self.rig.dt
        start_s, end_s = self._show_span()
        present = self.backend.read_state().position
        check_start_pose(rig, present)
        limits = limits_of(rig)
        first = self._sample(np.array([start_s]))[0]
        soft = soft_start(present, first, limits, dt, speed_fraction=self.options.soft_start_fraction)
        limiter = Limiter(limits, dt, position=present)
        n_soft = len(soft)
        step_s = dt * self.options.speed
        n_show = int(math.floor((end_s - start_s) / step_s + 1e-9)) + 1
        n_total = n_soft + n_show
        self.report.soft_start_ticks = n_soft
        t0 = self.clock.now()
        block_start, block = -1, None
        i = 0
        while i < n_total:
            deadline = t0 + i * dt
            self.clock.sleep_until(deadline)
            now = self.clock.now()
            lateness = now - deadline
            if lateness >= dt:  # whole ticks missed: skip to the one due now
                skip = int(lateness // dt)
                skip = min(skip, n_total - 1 - i)
                self.report.skipped_ticks += skip
                i += skip
                deadline = t0 + i * dt
                lateness = now - deadline
            late = lateness > LATE_FRACTION * dt
            if i < n_soft:
                show_t, target = (i - n_soft) * dt + start_s, soft[i]
            else:
                k = i - n_soft
                show_t = start_s + k * step_s
                if block is None or k >= block_start + BLOCK_TICKS:
                    block_start = k
                    block = self._sample(start_s + (k + np.arange(BLOCK_TICKS)) * step_s)
                target = block[k - block_start]
            self.backend.advance(now - t0)
            state = self.backend.read_state()
            command = limiter.step(target)
            self.backend.write_goals(command)
            self._account(late, lateness, show_t, command, target)
            self._note_faults(state)
            if log_file:
                log_file.row(show_t, late, command, state.position)
            if self.on_tick:
                self.on_tick(self.report, show_t)
            if self.stop_request.signum is not None:
                self.report.stopped_by = self.stop_request.signum
                self._brake(limiter, log_file, t0, i + 1, show_t)
                return
            i += 1

    def _account(self, late: bool, lateness: float, show_t: float, command, target) -> None:
        r = self.report
        r.ticks += 1
        r.late_ticks += int(late)
        r.max_lateness_s = max(r.max_lateness_s, lateness)
        r.lateness_s.append(lateness)
        r.show_time_s = show_t
        if not np.allclose(command, target, rtol=0, atol=1e-9):
            r.limited_ticks += 1

    def _note_faults(self, state: ServoState) -> None:
        for joint, fault in zip(self.rig.joints, state.errors):
            line = f"joint {joint.name}: {fault}"
            if fault and line not in self.report.faults:
                self.report.faults.append(line)
                log.warning("%s (on_fault: continue, the other joints play on)", line)

    def _brake(self, limiter: Limiter, log_file, t0: float, i: int, show_t: float) -> None:
        """Bring every joint to rest inside its limits, so a stop never jolts the puppet."""
        dt = self.rig.dt
        for n in range(MAX_BRAKE_TICKS):
            v = limiter.velocity
            if np.all(np.abs(v) < 1e-9):
                break
            stop_at = limiter.position + np.sign(v) * stopping_distance(np.abs(v), self.rig.max_accel, dt)
            self.clock.sleep_until(t0 + (i + n) * dt)
            self.backend.advance(self.clock.now() - t0)
            state: ServoState = self.backend.read_state()
            command = limiter.step(np.clip(stop_at, self.rig.lower, self.rig.upper))
            self.backend.write_goals(command)
            if log_file:
                log_file.row(show_t, False, command, state.position)
