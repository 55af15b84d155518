"""The audio-locked clock: the control loop's time is the sound's time, read from the playback device.

A sound card's crystal is off by up to ~0.1 % (60 ms a minute): a show timed by the system clock drifts away
from its own soundtrack, which a jaw makes plain. `AudioClock` is a `controller.clock.Clock` whose `now()` is
the audio timeline, seconds of frames played (``frames_played / rate``), so motion cannot drift from sound.

The device side is data, not a side effect (STYLE.md, "Sound"): from its callback the device `report`s
``(frames_played, host_time, frames_queued)``: by host-clock time ``host_time`` the DAC had played
``frames_played`` frames, and ``frames_queued`` more are in its buffer (it plays on through them, whatever
happens to the callbacks). A fake device in the tests reports them on simulated time;
`controller.audio.device` reports them from miniaudio's callback. Between reports `now()` runs on the host clock at the device's measured rate:

- rate: audio seconds per host second over every stretch of steady play so far (a crystal's error is constant,
  and the long baseline averages the callbacks' jitter away); nominal 1 until that is `RATE_BASELINE_S` long;
- offset: a callback only ever comes late, so the best estimate of where the DAC is, is the least-late of the
  recent reports: the upper envelope of ``audio - rate · host`` over the last `WINDOW` reports;
- a stall: `now()` never runs past the frames the device has been given (played + queued; without a queue
  figure, one block past what it played), so a device that stops holds the motion with it; a report that shows
  the sound fell behind (`RESYNC_S`) starts the estimate anew, and until a window of new reports is in, the
  sound is taken to go on from where the clock held it (the device restarts from where it ran dry, while its
  reports, which assume a full buffer, lag behind until the buffer refills);
- never backwards: `now()` holds until the estimate passes what it last said.

A device silent for `lost_after_s` is lost: the clock goes on on the host clock (so the player can brake) and,
by the rig's ``on_fault``, raises `controller.player.ClockLost` once (``stop``) or notes it in `lost` (``continue``).
"""

from __future__ import annotations

import logging
import threading
from collections import deque

from controller.clock import Clock, MonotonicClock
from controller.player import ClockLost

log = logging.getLogger(__name__)

WINDOW = 64              # reports in the offset's envelope (~0.3-1 s of callbacks)
RESYNC_S = 0.008         # a report this far behind the envelope: the sound stalled and restarted
RATE_BASELINE_S = 2.0    # host seconds of reports before the measured rate replaces the nominal 1
RATE_EVERY_S = 1.0       # host seconds between updates of the measured rate
RATE_BOUNDS = (0.99, 1.01)  # a device clock off by more than 1 % is a misread, not a crystal
BLOCK_DECAY = 0.99       # per report: the largest recent block forgets a one-off
BLOCK_MARGIN_S = 0.001   # how far past the last block `now()` may run before the next report
POLL_S = 0.005           # longest host sleep inside `sleep_until` (reports arrive meanwhile)
MIN_SLEEP_S = 0.0002     # shortest (a deadline a hair away)
LOST_AFTER_S = 0.5       # a device with no callback for this long has gone


class AudioClock:
    """`now()` / `sleep_until(t)` on the audio timeline, in seconds of frames played at `rate`.

    rate : the device's nominal frames per second. host : the clock the reports' host times are on
    (`MonotonicClock` for a real device; a simulated one in tests). name : the device, for messages.
    on_fault : the rig's "stop" | "continue", for a device that vanishes.
    """

    def __init__(self, rate: int, host: Clock | None = None, name: str = "the sound device",
                 on_fault: str = "stop", lost_after_s: float = LOST_AFTER_S):
        self.rate = int(rate)
        self.host = host or MonotonicClock()
        self.name, self.on_fault, self.lost_after_s = name, on_fault, lost_after_s
        self.lost: str | None = None
        self.resyncs = 0
        self._lock = threading.Lock()
        self._env: deque[tuple[int, float, float]] = deque()  # (report number, audio - rate·host, host), values
        #                                                        decreasing: the window's maximum first
        self._count = 0
        self._ratio = 1.0
        self._base: tuple[float, float] | None = None  # (audio, host) where this stretch of steady play starts
        self._base_reports = 0
        self._best = (0.0, 0.0)  # (audio, host): where the DAC was at the latest report, by the envelope
        self._steady = (0.0, 0.0)  # (audio, host) seconds of the stretches of steady play before it
        self._queued_s = 0.0
        self._last: tuple[float, float] | None = None  # (audio, host) of the latest report
        self._block_s = 0.0
        self._rate_due = float("-inf")
        self._said = float("-inf")
        self._restart: tuple[float, float, int] | None = None  # (audio, host, until report) after a resync
        self._fallback: tuple[float, float] | None = None  # (audio, host) where the host clock took over

    # --- the device's side (its callback thread) ----------------------------------------------------
    def report(self, frames_played: int, host_time: float, frames_queued: int = 0) -> None:
        """By host time `host_time` the device had played `frames_played` frames; `frames_queued` more wait in
        its buffer."""
        audio = frames_played / self.rate
        with self._lock:
            before = self._estimate(host_time) if self._last is not None else None
            self._queued_s = frames_queued / self.rate
            if self._last is not None:  # the largest recent block: how far the next report may be
                step = max(audio - self._last[0], 0.0)
                self._block_s = max(step, self._block_s * BLOCK_DECAY)
            value = audio - self._ratio * host_time
            if self._env and value < self._env[0][1] - RESYNC_S:  # fell behind: a stall, the sound restarted
                self._env.clear()
                self._steady = (self._steady[0] + self._best[0] - self._base[0],
                                self._steady[1] + self._best[1] - self._base[1])
                self._base = None
                self.resyncs += 1
                # The sound went on from where the clock had it (a late callback) or from where it ran dry (a
                # stall): either way from here, now. The new reports say so only once the buffer is full again.
                self._restart = (max(before, self._said), host_time, self._count + WINDOW)
            self._push(value, host_time)
            self._track_base(audio, host_time, value)
            self._best = (self._env[0][1] + self._ratio * host_time, host_time)
            self._update_rate(host_time)
            self._last = (audio, host_time)

    def _push(self, value: float, host_time: float) -> None:
        """The sliding-window maximum of ``audio - rate · host`` over the last `WINDOW` reports."""
        self._count += 1
        while self._env and self._env[-1][1] <= value:
            self._env.pop()
        self._env.append((self._count, value, host_time))
        while self._env[0][0] <= self._count - WINDOW:
            self._env.popleft()

    def _track_base(self, audio: float, host_time: float, value: float) -> None:
        """The start of a stretch of steady play: the least late of its first `WINDOW` reports (a lone report
        can be a whole block late, which would skew the rate measured from it for seconds)."""
        if self._base is None:
            self._base, self._base_reports = (audio, host_time), 0
        elif self._base_reports < WINDOW:
            self._base_reports += 1
            if value > self._base[0] - self._ratio * self._base[1]:
                self._base = (audio, host_time)

    def _update_rate(self, host_time: float) -> None:
        """Audio seconds per host second over the steady stretches so far, from the best estimates at each end."""
        span_audio = self._steady[0] + self._best[0] - self._base[0]
        span_host = self._steady[1] + self._best[1] - self._base[1]
        if span_host < RATE_BASELINE_S or host_time < self._rate_due:
            return
        self._rate_due = host_time + RATE_EVERY_S
        ratio = min(max(span_audio / span_host, RATE_BOUNDS[0]), RATE_BOUNDS[1])
        if ratio != self._ratio:  # the envelope's values are on the old rate: restate each at its host time
            shift = self._ratio - ratio
            self._env = deque((k, v + shift * h, h) for k, v, h in self._env)
            self._best = (self._env[0][1] + ratio * host_time, host_time)
            self._ratio = ratio

    @property
    def started(self) -> bool:
        return self._last is not None

    @property
    def ratio(self) -> float:
        """Audio seconds per host second, as measured (1.001: the device runs 0.1 % fast)."""
        return self._ratio

    # --- the player's side -------------------------------------------------------------------------------
    def _estimate(self, h: float) -> float:
        """Where the DAC is at host time `h`, by the reports so far (the lock held)."""
        t = self._env[0][1] + self._ratio * h
        if self._restart is not None:
            if self._count >= self._restart[2]:  # the envelope has a window's worth of the new stretch again
                self._restart = None
            else:
                t = max(t, self._restart[0] + self._ratio * (h - self._restart[1]))
        ahead = self._queued_s if self._queued_s > 0 else self._block_s + BLOCK_MARGIN_S
        return min(t, self._last[0] + ahead)

    def now(self) -> float:
        h = self.host.now()
        with self._lock:
            if self._fallback is not None:
                t = self._fallback[0] + (h - self._fallback[1])
            elif self._last is None:
                t = 0.0
            else:
                t = self._estimate(h)
            t = max(t, self._said)
            self._said = t
        return t

    def sleep_until(self, t: float) -> None:
        while True:
            now = self.now()
            if now >= t:
                return
            h = self.host.now()
            self._check_alive(h, now)
            step = max((t - now) / self._ratio, MIN_SLEEP_S)  # a hair's step still moves a simulated host on
            if self._fallback is None:
                step = min(step, POLL_S)
            self.host.sleep_until(h + step)

    def _check_alive(self, h: float, now: float) -> None:
        if self._fallback is not None or self._last is None or h - self._last[1] < self.lost_after_s:
            return
        with self._lock:
            self._fallback = (now, h)
        self.lost = (f"{self.name} stopped playing (no callback for {h - self._last[1]:.2f} s at audio time "
                     f"{now:.2f} s)")
        if self.on_fault == "stop":
            raise ClockLost(self.lost)
        log.warning("%s; on_fault: continue, the motion plays on on the system clock", self.lost)

    def wait_started(self, timeout_s: float) -> bool:
        """Wait (on the host clock) for the device's first report; False when none came in `timeout_s`."""
        deadline = self.host.now() + timeout_s
        while not self.started and self.host.now() < deadline:
            self.host.sleep_until(self.host.now() + POLL_S)
        return self.started
