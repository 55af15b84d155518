"""The real-time player: a show, sampled tick by tick, through the one command stream, to a backend.

Timing: the `controller.stream.CommandStream` schedule, tick i due at ``t0 + i / rate``. Ticks
``i < n_soft`` are the soft start (show time below 0); then show time ``s = from + (i - n_soft) · dt ·
speed``. When whole ticks were missed the stream skips ahead to the current one rather than sending the
missed commands in a burst (a burst would move the servos faster than the limiter planned).

The clock is injected (`controller.clock`): `MonotonicClock` sleeps for real, `SimulatedClock` only
advances (for ``--fast`` and tests). Stopping: a SIGINT / SIGTERM sets a flag that the loop sees within
one tick; the player then brakes every joint to rest inside its acceleration limit, applies the rig's
``on_stop`` and returns the signal in the report (the CLI exits 130 / 143).

A show with sound runs on the audio device's clock (`controller.audio.clock`): `on_show_start(clock_t, show_t)`
is told, once the soft start is planned, the clock time of the show's first frame, so the sound starts on it
(``lead_s`` holds the pose that long first, so the first frame is not already in the device's buffer);
`on_show_end()` is told once when the motion stops (its end, a stop request before the brake, a fault), so the
sound stops with it. A clock that loses its source (the sound device gone) raises `ClockLost`: the player brakes,
on the system clock the audio clock fell back to, applies ``on_stop`` and reports the fault.

Chasing a master (``show_time``, a `ShowTimeSource` such as `controller.timecode.chase.Chaser`): the show time of
each tick is the master's, asked at the tick's clock time, instead of the player's own schedule. Not locked, the
puppet holds (it brakes to rest where it is). Locking, or the master jumping, moves it to where the master will be
by a move planned like the soft start (its limits, through the limiter like every command); then it follows.
``on_tick`` is told the ticks that have a show time (not those waiting for the master: the log's t_s says -inf).
The master stopped (silent past its freewheel limit, or said so): brake, ``on_stop``, ``master_stopped`` says why
(exit `EXIT_MASTER_STOPPED`). The show's end ends it as usual.
"""

from __future__ import annotations

import csv
import logging
import math
import signal
import threading
from collections import deque
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from controller.backend import Backend, BackendError, ServoState
from controller.clock import Clock, MonotonicClock
from controller.show import Show
from controller.stream import CommandStream, ticks_for

log = logging.getLogger(__name__)

BLOCK_TICKS = 1024        # the show is sampled this many ticks ahead at a time (a call costs ~1 ms + 4 us a tick)
LIMITED_ATOL_RAD = 1e-9   # a command this far from the show's target counts as limited
EXIT_START_REFUSED = 3    # a joint far outside its range: mounting or calibration
EXIT_FAULT = 4            # the backend failed or a servo fault stopped the show
EXIT_MASTER_STOPPED = 5   # a chased timecode master stopped (or was lost) before the show's end
JUMP_TICKS = 2            # a chased show time this far (in ticks) from the last tick's run on is a jump


@dataclass(frozen=True)
class PlayOptions:
    speed: float = 1.0          # show seconds per wall second
    start_s: float = 0.0        # --from
    end_s: float | None = None  # --to (default: the show's end)
    loops: int = 1              # --loops: the show's duration times this many
    soft_start_fraction: float = 0.5  # of the speed/accel limits, for the move to the first frame
    lead_s: float = 0.0         # held at the present pose before the soft start (a soundtrack's device buffer)


LATENESS_KEPT = 65_536  # ticks: 11 minutes at 100 Hz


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
    opened: bool = False           # the backend's open() returned; a run that fails before sent no goal
    master_stopped: str | None = None  # why a chased master counts as stopped (brake, on_stop)
    #: The lateness of the last `LATENESS_KEPT` ticks (a benchmark's percentiles); bounded, so a show looping
    #: all day keeps flat memory (a list of every tick grew 11 MB an hour at 100 Hz).
    lateness_s: deque = field(default_factory=lambda: deque(maxlen=LATENESS_KEPT), repr=False)

    @property
    def exit_code(self) -> int:
        if self.fault is not None:
            return EXIT_FAULT
        if self.master_stopped is not None and self.stopped_by is None:
            return EXIT_MASTER_STOPPED
        return 0 if self.stopped_by is None else 128 + self.stopped_by


class ClockLost(BackendError):
    """The clock the show runs on lost its source (a sound device that vanished); it runs on, on the system clock."""


class ShowTimeSource(Protocol):
    """A master the player chases: ``at(clock_t)`` is asked once a tick with the clock time, and answers with
    ``.show_t`` (show seconds, or None: not locked, hold) and ``.stopped`` (why the master stopped, or None)."""

    def at(self, clock_t: float): ...


class TickLog:
    """The ``--log`` CSV: one row per tick, flushed as it goes so an interrupted run keeps its log. ``clock_s``
    (last): the player's clock at the tick's deadline, the instant its ``t_s`` is the show's time
    (``time.monotonic`` on hardware: one time base for every process on the machine, so the logs of two players
    chasing one master can be laid side by side)."""

    def __init__(self, path: str | Path, joint_names, clock: Clock | None = None):
        self._file = open(path, "w", newline="", buffering=1)
        self._writer = csv.writer(self._file)
        self._clock = clock or MonotonicClock()
        self._writer.writerow(["t_s", "late"] + [f"{j}.goal_deg" for j in joint_names]
                              + [f"{j}.present_deg" for j in joint_names] + ["clock_s"])

    def row(self, t_s: float, late: bool, goal: np.ndarray, present: np.ndarray,
            clock_s: float | None = None) -> None:
        clock_s = self._clock.now() if clock_s is None else clock_s
        self._writer.writerow([f"{t_s:.6f}", int(late)] + [f"{v:.6f}" for v in np.degrees(goal)]
                              + [f"{v:.4f}" for v in np.degrees(present)] + [f"{clock_s:.6f}"])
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


class Player:
    """Plays one show on one backend. `on_tick(report, show_time_s)` is called after every tick."""

    def __init__(self, show: Show, backend: Backend, clock: Clock | None = None,
                 options: PlayOptions = PlayOptions(), log_path: str | Path | None = None,
                 on_tick: Callable[[PlayReport, float], None] | None = None,
                 on_show_start: Callable[[float, float], None] | None = None,
                 on_show_end: Callable[[], None] | None = None, show_time: ShowTimeSource | None = None):
        if options.speed <= 0 or not math.isfinite(options.speed):
            raise ValueError(f"--speed must be a positive number, got {options.speed}")
        self.show, self.backend = show, backend
        self.rig = show.rig
        self.clock = clock or MonotonicClock()
        self.options = options
        self.log_path = log_path
        self.on_tick = on_tick
        self.on_show_start, self.on_show_end = on_show_start, on_show_end
        self.show_time = show_time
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
        log_file = TickLog(self.log_path, self.rig.joint_names, self.clock) if self.log_path else None
        stream = None
        try:
            with self.stop_request:
                self.backend.open()
                self.report.opened = True
                stream = CommandStream(self.rig, self.backend, self.clock)
                (self._play if self.show_time is None else self._chase)(stream, log_file)
        except BackendError as exc:
            self._end_show()
            self.report.fault = str(exc)
            if isinstance(exc, ClockLost) and stream is not None and stream.limiter is not None:
                try:
                    stream.brake()  # the servos still answer: to rest inside the limits before on_stop
                except BackendError as lost:  # ... unless the bus went too: on_stop is tried below
                    log.error("could not brake: %s", lost)
        finally:
            self._end_show()
            try:
                if stream is not None:  # a dead bus cannot take on_stop: said, and the port still released
                    failed = stream.stop(self.rig.on_stop)
                    self.report.fault = self.report.fault or failed
            finally:
                self.backend.close()
                if log_file:
                    log_file.close()
        return self.report

    def _end_show(self) -> None:
        hook, self.on_show_end = self.on_show_end, None  # once
        if hook is not None:
            hook()

    def _play(self, stream: CommandStream, log_file: TickLog | None) -> None:
        start_s, end_s = self._show_span()
        stream.start()
        dt = self.rig.dt
        step_s = dt * self.options.speed
        block_start, block = 0, self._sample(start_s + np.arange(BLOCK_TICKS) * step_s)
        soft = stream.soft_start(block[0], speed_fraction=self.options.soft_start_fraction)
        if self.options.lead_s > 0:  # held where it stands, at rest, before the move to the first frame
            hold = np.repeat(stream.limiter.position[None], math.ceil(self.options.lead_s / dt), axis=0)
            soft = np.concatenate([hold, soft])
        n_soft = len(soft)
        n_total = n_soft + ticks_for(end_s - start_s, step_s)
        self.report.soft_start_ticks = n_soft
        stream.reschedule(restart_time=True)  # tick 0 is due once the plan is made, not before
        if self.on_show_start is not None:  # the soundtrack starts on the show's first frame
            self.on_show_start(stream.t0 + n_soft * dt, start_s)
        while True:
            tick = stream.wait(last=n_total - 1)
            i = tick.index
            if i < n_soft:
                show_t, target = (i - n_soft) * dt + start_s, soft[i]
            else:
                k = i - n_soft
                show_t = start_s + k * step_s
                if k >= block_start + BLOCK_TICKS:  # skipped past the block sampled ahead
                    block_start = k
                    block = self._sample(start_s + (k + np.arange(BLOCK_TICKS)) * step_s)
                target = block[k - block_start]
            command = stream.tick(target)
            self._account(tick, show_t, command, target)
            self._note_faults(stream.state)
            if log_file:
                log_file.row(show_t, tick.late, command, stream.state.position,
                             stream.t0 + tick.t_s - tick.lateness_s)
            if self.on_tick:
                self.on_tick(self.report, show_t)
            if self.stop_request.signum is not None:
                self.report.stopped_by = self.stop_request.signum
                self._end_show()
                stream.brake(on_tick=None if log_file is None else
                             lambda brake_tick, cmd: log_file.row(show_t, False, cmd, stream.state.position,
                                                         stream.t0 + brake_tick.t_s - brake_tick.lateness_s))
                return
            if i == n_total - 1:
                return
            if i + 1 - n_soft == block_start + BLOCK_TICKS:  # the next block, sampled after this tick's write
                block_start += BLOCK_TICKS
                block = self._sample(start_s + (block_start + np.arange(BLOCK_TICKS)) * step_s)

    def _chase(self, stream: CommandStream, log_file: TickLog | None) -> None:
        """Each tick's show time from the master (`show_time`): hold, move there, follow (module docstring)."""
        end_s = self._show_span()[1]
        stream.start()
        stream.reschedule(restart_time=True)
        dt = self.rig.dt
        move, move_from, last = None, 0.0, None  # the planned move and its start; (clock, show time) last followed
        show_t = -math.inf  # before the first lock: the log's t_s and on_tick say -inf
        while True:
            tick = stream.wait()
            # The master's time at the tick's deadline, not at its late start: the show's steps stay one tick
            # apart, as the limiter plans them (a late tick's jittered time would read as a jump in speed).
            now = stream.t0 + tick.t_s - tick.lateness_s
            chase = self.show_time.at(now)
            if chase.stopped is not None:
                self.report.master_stopped = chase.stopped
                break
            if chase.show_t is None:  # not locked: to rest where it is
                target, move, last = stream.brake_target(), None, None
            else:
                show_t = chase.show_t
                if last is None or abs(show_t - (last[1] + now - last[0])) > JUMP_TICKS * dt:
                    move, move_from = self._move_to(stream, show_t), now
                last = (now, show_t)
                k = 0 if move is None else round((now - move_from) / dt)
                if move is not None and k < len(move):
                    target = move[k]
                else:
                    move, target = None, self._sample(np.array([show_t]))[0]
            command = stream.tick(target)
            self._account(tick, show_t if math.isfinite(show_t) else self.report.show_time_s, command, target)
            self._note_faults(stream.state)
            if log_file:
                log_file.row(show_t, tick.late, command, stream.state.position, now)
            if self.on_tick and chase.show_t is not None:  # a show time to tell (not while waiting)
                self.on_tick(self.report, show_t)
            if self.stop_request.signum is not None:
                self.report.stopped_by = self.stop_request.signum
                break
            if move is None and show_t >= end_s:
                return
        self._end_show()
        stream.brake(on_tick=None if log_file is None else
                     lambda brake_tick, cmd: log_file.row(show_t, False, cmd, stream.state.position,
                                                         stream.t0 + brake_tick.t_s - brake_tick.lateness_s))

    def _move_to(self, stream: CommandStream, show_t: float) -> np.ndarray:
        """(N, J) rad: the soft start's move from the last command to where the show will be when it ends, the
        master running on at one second a second from `show_t` now (its length and its end found together)."""
        n = 1
        for _ in range(4):
            target = self._sample(np.array([show_t + (n - 1) * self.rig.dt]))[0]
            path = stream.soft_start(target, speed_fraction=self.options.soft_start_fraction)
            if len(path) == n:
                break
            n = len(path)
        return path

    def _account(self, tick, show_t: float, command, target) -> None:
        r = self.report
        r.ticks += 1
        r.skipped_ticks += tick.skipped
        r.late_ticks += tick.late
        r.max_lateness_s = max(r.max_lateness_s, tick.lateness_s)
        r.lateness_s.append(tick.lateness_s)
        r.show_time_s = show_t
        if np.abs(command - target).max() > LIMITED_ATOL_RAD:
            r.limited_ticks += 1

    def _note_faults(self, state: ServoState) -> None:
        if not any(state.errors):
            return
        for joint, fault in zip(self.rig.joints, state.errors):
            line = f"joint {joint.name}: {fault}"
            if fault and line not in self.report.faults:
                self.report.faults.append(line)
                log.warning("%s (on_fault: continue, the other joints play on)", line)
