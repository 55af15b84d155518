"""Live puppeteering: per-joint targets set by inputs (sliders, OSC, MIDI), played tick by tick.

Data form: targets, commands and present angles are (J,) float64 radians in rig joint order; the
input methods take degrees (`set_joint`) or a show pose (`set_pose`), as the puppeteer writes them.

One `LiveController` owns one `controller.stream.CommandStream`: every tick, the per-joint targets pass
its limiter (range, speed, acceleration) before `backend.write_goals`, whatever input set them. Rules, in
one place:

- ``set_joint(name, deg)``: that joint's target; clamped into the joint's range (counted in ``clamped``),
  NaN/inf ignored (``rejected``), both per joint and reason in `tally` (`controller.live.tally`). It
  cancels a pose move in progress (the other joints keep the point the move had reached).
- ``set_pose(name | {joint: deg} | (J,) rad)``: a move to the pose along `safety.soft_start`
  (synchronized minimum jerk at `soft_start_fraction` of the limits) from the present command;
  joints the pose leaves alone (NaN, as in `Show.poses`) keep their targets.
- Watchdog: when no input arrived for ``input_timeout_s`` (no pose move running, no input attached:
  an open desk page is attached until it closes, and its closing holds at once), the targets
  freeze once at the present commanded pose, or, for a joint still moving, at the point where it
  can brake to rest inside its acceleration limit (equal to the commanded pose for a joint at
  rest). ``state().watchdog`` is then True; the next input clears it.
- ``stop()``: applies the rig's ``on_stop`` (hold / relax) at once, with no braking (it is the
  emergency stop), and ignores inputs (counted in ``ignored``) until ``resume()``, which turns
  torque on, restarts from the present pose and accepts inputs again.
- ``torque(joints, on)``: per joint (a name, a list of names, or None for every joint) through
  ``Backend.torque``. A torque-off ("limp") joint takes no inputs (counted in ``ignored``), pose
  moves and shows leave it alone, and its command follows its present angle, so torque on holds it
  where the hand left it and restarts its limiter there, at rest. With every joint limp the mode
  is ``limp`` and no goals are written at all.
- ``play(name | Show)``: a show through the same limits: soft start to its first frame, then its
  frames at the control rate as targets; any joint input or pose cancels it where it has got to. With
  `sound` (`controller.live.sound`), a show's soundtrack starts on its first frame and times its frames.
- ``start_take()`` / ``end_take()``: teach mode's recording: the present angles of every tick
  between them, (t_s (N,), angles (N, J) rad), for `controller.live.teach` to thin into keys.

Threads: input methods may be called from any thread (the OSC server, a MIDI callback); they take
a lock for the target state only. Backend calls happen on the tick thread and in `stop` /
`resume` / `torque`, under a second lock, so a goal is never written after a stop has been applied;
`run_paused` lends the backend to a job that drives the servos itself (the desk's calibration dry run)
with the loop paused, and adopts the new rig it leaves the backend speaking.
Drive it with `tick()` (one tick, now), `run()` (absolute deadlines, as the player) or `start()`
(`run` in a thread, ended by `shutdown`). Tests use a `SimulatedClock` and `run(max_ticks=N)`.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Mapping

import numpy as np

from controller.backend import Backend, BackendError
from controller.clock import Clock, MonotonicClock
from controller.live.state import LiveState
from controller.live.tally import NOT_A_NUMBER, OUT_OF_RANGE, InputTally, joint_radians, pose_angles
from controller.safety import limits_of
from controller.stream import CommandStream

log = logging.getLogger(__name__)

LIVE, STOPPED, LIMP = "live", "stopped", "limp"  # modes: taking inputs / after stop() / torque off
DEFAULT_INPUT_TIMEOUT_S = 0.5


class LiveController:
    """Live control of one rig on one backend. `poses`: name -> (J,) rad with NaN (a show's poses)."""

    def __init__(self, rig, backend: Backend, clock: Clock | None = None,
                 input_timeout_s: float = DEFAULT_INPUT_TIMEOUT_S, poses: Mapping[str, np.ndarray] | None = None,
                 soft_start_fraction: float = 0.5):
        if not (input_timeout_s > 0 and math.isfinite(input_timeout_s)):
            raise ValueError(f"input_timeout_s must be a positive number of seconds, got {input_timeout_s}")
        self.rig, self.backend = rig, backend
        self.clock = clock or MonotonicClock()
        self.input_timeout_s = float(input_timeout_s)
        self.poses = dict(poses or {})
        self.soft_start_fraction = soft_start_fraction
        self.limits = limits_of(rig)
        self.dt = rig.dt
        self._index = {name: j for j, name in enumerate(rig.joint_names)}
        self._lock = threading.Lock()      # target state (inputs vs tick)
        self._io_lock = threading.RLock()  # backend calls and mode changes
        self._halt = threading.Event()
        self._thread: threading.Thread | None = None
        self._opened = False
        self._stream: CommandStream | None = None
        n = rig.n_joints
        self._present = np.zeros(n)
        self._targets = np.zeros(n)
        self._pending_pose: np.ndarray | None = None
        self._pending_show: np.ndarray | None = None
        self._profile: np.ndarray | None = None
        self._profile_what = self._show_name = ""
        self._limp = np.zeros(n, dtype=bool)
        self._take: list | None = None
        self._temperature: np.ndarray | None = None
        self._attached = 0  # inputs present though silent (desk pages): no silence watchdog meanwhile
        self.shows: dict[str, object] = {}
        self.sound = None  # a `controller.live.sound.LiveSound`: the shows' soundtracks, when there is a device
        self._profile_i = 0
        self._mode = LIVE
        self._watchdog = False
        self._alarms: dict[str, str] = {}
        self._last_input_t = 0.0
        self._counts = {"ticks": 0, "late_ticks": 0, "skipped_ticks": 0, "inputs": 0, "ignored": 0}
        self.tally = InputTally()
        self.fault: str | None = None

    # --- lifecycle -------------------------------------------------------------------
    def open(self) -> None:
        """Open the backend, refuse a start far outside the ranges (StartRefused), start from the present pose."""
        with self._io_lock:
            self.backend.open()
            self._opened = True
            self._stream = CommandStream(self.rig, self.backend, self.clock, self.limits)
            self._restart_from(self._stream.start())
            self._last_input_t = self._stream.t0

    def close(self) -> None:
        """End the loop thread, apply on_stop (unless stop() already did) and close the backend."""
        self.shutdown()
        with self._io_lock:
            if self.sound is not None:
                self.sound.stop()
            if not self._opened:
                return
            self._opened = False
            try:
                if self._mode != STOPPED:  # stop() has applied it already
                    self.backend.stop(self.rig.on_stop)
            except BackendError as exc:
                log.error("could not apply on_stop %s: %s", self.rig.on_stop, exc)
                self.fault = self.fault or str(exc)
            finally:
                self.backend.close()

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _restart_from(self, present: np.ndarray) -> None:
        """Stream, targets and command at `present` (J,) rad (non-finite readings: the last command)."""
        with self._lock:
            present = self._stream.restart(present)
            self._present = present.copy()
            self._targets = np.clip(present, self.limits.lower, self.limits.upper)
            self._pending_pose = None
            self._pending_show = None
            self._profile = None
            self._limp[:] = False
            self._watchdog = False

    # --- inputs (any thread) ----------------------------------------------------------
    def joint_index(self, name: str) -> int:
        try:
            return self._index[name]
        except KeyError:
            raise KeyError(f"no joint {name!r} in rig {self.rig.name} "
                           f"(joints: {', '.join(self.rig.joint_names)})") from None

    def _accept(self) -> bool:
        """Count an input; False (and counted as ignored) while stopped or limp. Call under _lock."""
        if self._mode != LIVE:
            self._counts["ignored"] += 1
            return False
        self._counts["inputs"] += 1
        self._last_input_t = self.clock.now()
        self._watchdog = False
        return True

    def set_joint(self, name: str, deg: float) -> bool:
        """Target of joint `name` in degrees (clamped into its range). False when ignored or rejected."""
        j = self.joint_index(name)
        lo, hi = self.limits.lower[j], self.limits.upper[j]
        rad, why = joint_radians(deg, lo, hi)
        if why == NOT_A_NUMBER:
            self.tally.note(name, why, f"input {deg!r} is not a number: ignored")
            return False
        with self._lock:
            if self._limp[j]:  # the hand has it
                self._counts["ignored"] += 1
                return False
            if not self._accept():
                return False
            self._profile = None  # a slider takes over from a pose move where it has got to
            self._pending_pose = self._pending_show = None
            self._targets[j] = rad
        if why is not None:
            self.tally.note(name, why, f"input {float(deg):g}° clamped to {math.degrees(rad):g}° "
                                       f"(range {math.degrees(lo):g}..{math.degrees(hi):g}°)")
        return True

    def set_pose(self, pose) -> bool:
        """Move to a pose via the soft start: a name in `poses`, a {joint: deg} mapping, or (J,) rad (NaN: leave)."""
        goal = pose_angles(pose, self.poses, self.rig.n_joints, self.joint_index)
        if np.isinf(goal).any():
            self.tally.note("pose", NOT_A_NUMBER, "a pose with an infinite angle: ignored")
            return False
        with self._lock:
            if not self._accept():
                return False
            self._pending_pose = goal
            self._pending_show = None
            return True

    def play(self, show) -> bool:
        """Play a show (a name in `shows`, or a `controller.show.Show` of this rig) from its start.

        Its frames are sampled at the control rate now; the soft start takes the puppet to the first.
        """
        if isinstance(show, str):
            if show not in self.shows:
                raise KeyError(f"no show {show!r} (shows: {', '.join(self.shows) or 'none; give --show'})")
            show = self.shows[show]
        if show.rig.joint_names != self.rig.joint_names:
            raise ValueError(f"show {show.name!r} is for rig {show.rig.name!r}, not {self.rig.name!r}")
        frames = show.sample(np.arange(int(round(show.duration / self.dt)) + 1) * self.dt)
        with self._lock:
            if not self._accept():
                return False
            self._pending_show, self._show_name = frames, show.name
            self._pending_pose = None
            return True

    def run_paused(self, action, adopt=None, stop_if=None):
        """Pause the loop, run ``action(backend)`` with the backend to itself, restart the loop; its result.

        For a job that drives the servos itself (a calibration's dry run). Nothing else reaches the backend
        meanwhile: the loop thread ends first (`shutdown`) and the backend lock is held throughout, so a
        torque switch or a stop from another thread waits for it. When the action returns: `adopt`, a rig
        the action switched the backend to (a new calibration of the same joints, as
        `controller.calibration.dry_run.reopen_with` does), is driven from the present pose on (limits,
        limiter and targets restart there) once the backend speaks it, even when the action then raised:
        the controller's limits must be those of the servo map the backend has. Then, when
        ``stop_if(result)`` is true (the action left the servos in on_stop), the controller stops as
        `stop()` does. The loop is (re)started either way.
        """
        if adopt is not None and tuple(adopt.joint_names) != tuple(self.rig.joint_names):
            raise ValueError(f"rig {adopt.name!r} has other joints than {self.rig.name!r}; restart live with it")
        self.shutdown()
        try:
            with self._io_lock:
                try:
                    result = action(self.backend)
                finally:
                    if adopt is not None and self.backend.rig is adopt:
                        self._adopt_rig(adopt)
                if stop_if is not None and stop_if(result):
                    self.stop()
            return result
        finally:
            self.start()

    def _adopt_rig(self, rig) -> None:
        """Drive `rig` from now on, from the present pose: the loop paused, the backend speaking `rig`."""
        with self._io_lock:
            self.rig, self.limits, self.dt = rig, limits_of(rig), rig.dt
            t0 = self._stream.t0
            self._stream = CommandStream(rig, self.backend, self.clock, self.limits)
            self._restart_from(self._stream.start(check=False))
            self._stream.t0 = t0  # the backend's time goes on

    def attach_input(self) -> None:
        """An input that is there even when it says nothing (an open desk page, its sliders still).

        While any is attached the silence watchdog does not hold: a slider let go at its target must
        still be reached, however long the joint takes, and however busy the machine. The input's
        going away (`detach_input`) is what holds.
        """
        with self._lock:
            self._attached += 1

    def detach_input(self, reason: str) -> None:
        """An attached input went away; the last one to go holds the puppet at once (`hold_inputs`)."""
        with self._lock:
            self._attached = max(0, self._attached - 1)
            last = self._attached == 0
        if last:
            self.hold_inputs(reason)

    def hold_inputs(self, reason: str) -> None:
        """Hold now, as the watchdog does (brake to rest where each joint can), ending any pose move or show.

        For an input that is known to be gone (the last desk page closed) rather than only silent.
        """
        with self._lock:
            self._pending_pose = self._pending_show = self._profile = None
            self._last_input_t = -math.inf
        log.info("live: %s: holding", reason)

    def stop(self) -> None:
        """Apply the rig's on_stop now and ignore inputs until `resume()`."""
        with self._io_lock:
            with self._lock:
                self._mode = STOPPED
                self._pending_pose = None
                self._pending_show = None
                self._profile = None
            if self.sound is not None:
                self.sound.stop()
            if self._opened:
                self.backend.stop(self.rig.on_stop)
            log.info("live: stopped (%s); inputs ignored until resume", self.rig.on_stop)

    def resume(self) -> None:
        """After a stop: torque on, restart from the present pose, accept inputs."""
        with self._io_lock:
            if self._opened:
                self.backend.hold()
                self._restart_from(np.array(self.backend.read_state().position, dtype=float))
            with self._lock:
                self._mode = LIVE
                self._last_input_t = self.clock.now()

    def _joint_mask(self, joints) -> np.ndarray:
        """(J,) bool from None (every joint), a joint name, or names."""
        if joints is None:
            return np.ones(self.rig.n_joints, dtype=bool)
        names = [joints] if isinstance(joints, str) else list(joints)
        mask = np.zeros(self.rig.n_joints, dtype=bool)
        mask[[self.joint_index(n) for n in names]] = True
        return mask

    def torque(self, joints, on: bool) -> None:
        """Torque on/off for a joint, some joints (names) or every joint (None). See the module rules."""
        mask = self._joint_mask(joints)
        with self._io_lock:
            if not self._opened:
                return
            self.backend.torque(mask, on)
            if on:
                present = np.array(self.backend.read_state().position, dtype=float)
                self._wake(mask, present)
            else:
                with self._lock:
                    self._limp |= mask
                    self._pending_pose = self._pending_show = self._profile = None
                    if self._limp.all() and self._mode == LIVE:
                        self._mode = LIMP

    def _wake(self, mask: np.ndarray, present: np.ndarray) -> None:
        """Torque came on for `mask`: restart those joints at `present`, at rest."""
        with self._lock:
            lim = self._stream.limiter
            at = np.where(mask & np.isfinite(present), present, lim.position)
            lim.reset_joints(mask, at)
            self._targets[mask] = np.clip(at, self.limits.lower, self.limits.upper)[mask]
            self._limp &= ~mask
            if self._mode == LIMP:  # a stop stays a stop until resume()
                self._mode = LIVE
                self._last_input_t = self.clock.now()

    @property
    def limp(self) -> np.ndarray:
        """(J,) bool: joints with torque off."""
        with self._lock:
            return self._limp.copy()

    # --- teach: a take of the present angles at the control rate ------------------------------
    def start_take(self) -> None:
        with self._lock:
            self._take = []

    def end_take(self) -> tuple[np.ndarray, np.ndarray]:
        """The take since `start_take`: (t_s (N,) from its first tick, angles (N, J) rad)."""
        with self._lock:
            take, self._take = self._take or [], None
        if not take:
            return np.zeros(0), np.zeros((0, self.rig.n_joints))
        t = np.array([row[0] for row in take])
        return t - t[0], np.array([row[1] for row in take])

    @property
    def recording(self) -> bool:
        return self._take is not None

    def state(self) -> LiveState:
        with self._lock:
            stream = self._stream
            command = stream.limiter.position.copy() if stream is not None else self._present.copy()
            t0 = stream.t0 if stream is not None else 0.0
            return LiveState(t_s=self.clock.now() - t0, mode=self._mode, present=self._present.copy(),
                             command=command, target=self._targets.copy(), alarms=dict(self._alarms),
                             watchdog=self._watchdog, pose_moving=self._profile is not None or
                             self._pending_pose is not None or self._pending_show is not None,
                             limp=self._limp.copy(), temperature_c=None if self._temperature is None
                             else self._temperature.copy(), playing=self._profile_what if self._profile is not None
                             else "", recording=self._take is not None, fault=self.fault, **self._counts,
                             **self._tally_fields())

    def _tally_fields(self) -> dict:  # inputs rejected / clamped, from `tally`
        return {"rejected": self.tally.total(NOT_A_NUMBER), "clamped": self.tally.total(OUT_OF_RANGE),
                "input_problems": self.tally.by_joint()}

    # --- the loop ---------------------------------------------------------------------
    def _next_target(self, now: float) -> np.ndarray:
        """This tick's target (J,) rad: a pose move's next point, the watchdog's hold, or the inputs'."""
        stream = self._stream
        with self._lock:
            if self._pending_pose is not None:
                goal = np.where(np.isnan(self._pending_pose) | self._limp, self._targets, self._pending_pose)
                self._profile = stream.soft_start(goal, speed_fraction=self.soft_start_fraction)
                self._profile_i, self._profile_what = 0, "pose"
                self._pending_pose = None
            if self._pending_show is not None:
                frames = np.where(self._limp, self._targets, self._pending_show)
                lead = stream.soft_start(frames[0], speed_fraction=self.soft_start_fraction)
                self._profile = np.concatenate([lead, frames])
                self._profile_i, self._profile_what = 0, self._show_name
                self._pending_show = None
                if self.sound is not None:
                    self.sound.arm(self._profile, self._show_name, len(lead))
            if self._profile is not None:
                if self.sound is not None:  # a show with sound: the row its sound is playing
                    self._profile_i = self.sound.frame(self._profile, self._profile_i)
                self._targets = self._profile[self._profile_i].copy()
                self._profile_i += 1
                if self._profile_i >= len(self._profile):
                    self._profile = None
                    self._last_input_t = now  # the watchdog counts from the end of a pose move
            elif not self._watchdog and not self._attached and now - self._last_input_t > self.input_timeout_s:
                self._targets = stream.brake_target()
                self._watchdog = True
                log.info("live: no input for %.2f s: holding", self.input_timeout_s)
            return self._targets.copy()

    def tick(self) -> None:
        """One control tick now: read the servos, step the stream toward the targets, write the goal."""
        if not self._opened:
            raise RuntimeError("LiveController.tick: call open() first")
        now = self.clock.now()
        with self._io_lock:
            stream = self._stream
            if self._mode == LIVE:  # the hand has the limp joints: they follow their present angle
                stream.tick(self._next_target(now), hand=self._limp)
                state = stream.state
            else:  # stopped or limp: nothing is written; follow the servos so a restart starts where they are
                state = stream.follow()
            if self.sound is not None:  # a show ended or interrupted (by any input or mode) ends its sound
                self.sound.follow(self._profile if self._mode == LIVE else None)
            present = np.array(state.position, dtype=float)
            alarms = {j.name: e for j, e in zip(self.rig.joints, state.errors) if e}
            temperature = None if state.temperature_c is None else np.array(state.temperature_c, dtype=float)
        with self._lock:
            self._present = present
            self._temperature = temperature
            if self._take is not None:
                self._take.append((now, present.copy()))
            for name, err in alarms.items():
                if self._alarms.get(name) != err:
                    log.warning("live: joint %s: %s", name, err)
            self._alarms = alarms
            self._counts["ticks"] += 1

    def run(self, max_ticks: int | None = None) -> None:
        """Tick at the rig's rate on absolute deadlines until `shutdown()`, a backend fault or `max_ticks`.

        Missed whole ticks are skipped (counted), never sent in a burst. A BackendError ends the loop
        with `fault` set and on_stop applied.
        """
        self._stream.reschedule()
        done = 0
        while not self._halt.is_set() and (max_ticks is None or done < max_ticks):
            timing = self._stream.wait()
            self._counts["skipped_ticks"] += timing.skipped
            self._counts["late_ticks"] += int(timing.late)
            try:
                self.tick()
            except BackendError as exc:
                log.error("live: backend fault: %s", exc)
                self.fault = str(exc)
                try:
                    self.stop()
                except BackendError:
                    pass
                return
            done += 1

    def start(self) -> None:
        """Run the loop in a daemon thread (after `open()`)."""
        if self._thread is not None and self._thread.is_alive():
            return
        self._halt.clear()
        self._thread = threading.Thread(target=self.run, name="puppetrig-live", daemon=True)
        self._thread.start()

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def shutdown(self, timeout_s: float = 2.0) -> None:
        """End the loop thread (no on_stop here: `close()` applies it)."""
        self._halt.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        self._thread = None
