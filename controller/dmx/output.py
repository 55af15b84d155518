"""The DMX output of one play: the show's channels sampled at the player's tick and sent at the DMX rate.

`DmxOutput.on_tick(report, show_t)` is the Player's per-tick hook (the CLI chains it beside the progress line).
It sends when the tick's place on the stream's schedule (tick index times the control period, not a clock read,
so the pacing is the same on every clock) reaches the next frame's due time, due times every ``1 / rate_hz`` s
from the first tick: at most one frame a tick, so a rate at or above the control rate sends every tick; a late
tick sends once and the due time skips ahead, never a burst. `stop()` (and leaving the ``with`` block, however
the play ended: its end, Ctrl-C, a fault, an exception) sends each channel's ``on_stop`` frame `FINAL_REPEATS`
times, ends an sACN stream, and closes the socket. A send the network refuses is counted and logged once; the
puppet plays on.
"""

from __future__ import annotations

import logging

import numpy as np

from controller.dmx.frames import Patch, section_times

log = logging.getLogger(__name__)

DEFAULT_RATE_HZ = 44.0   # DMX512's refresh ceiling for a full universe (22.7 ms a frame on the wire)
FINAL_REPEATS = 3        # UDP may drop one; a fog machine left on is worse than two spare packets
BLOCK_TICKS = 1024       # the channels are sampled this many ticks ahead at a time, as the player samples joints
GRID_ATOL_S = 1e-9       # a show time this near a tick's is that tick's (the player computes both alike)


class DmxOutput:
    """Sends `show.channels` through `sender` (an `ArtNetSender` or `SacnSender`: ``send({universe: bytes})``,
    ``terminate()``, ``close()``) at `rate_hz`, for the section from `start_s` played `loops` times at `speed`.

    A call per value costs about 1 ms (one `interpolate.sample` a track); the player's show times lie on the grid
    ``start_s + k * dt * speed``, so the channels are sampled on that grid a block at a time and looked up; a show
    time off the grid (a caller other than the player) is sampled on its own."""

    def __init__(self, show, sender, rate_hz: float = DEFAULT_RATE_HZ, start_s: float = 0.0, loops: int = 1,
                 speed: float = 1.0):
        if show.channels is None:
            raise ValueError(f"{show.name}: has no `channels:`; nothing to send over DMX")
        if not rate_hz > 0:
            raise ValueError(f"DMX rate {rate_hz!r} Hz: must be positive")
        self.show, self.sender = show, sender
        self.patch = Patch(show.channels)
        self._period_s = 1.0 / rate_hz
        self._dt = show.rig.dt
        self._start_s, self._loops = start_s, loops
        self._step_s = self._dt * speed  # as `Player._play` steps show time
        self._block_start, self._block = 0, None
        self._next_s: float | None = None
        self._closed = False
        self.frames_sent = 0     # frames sent (all universes of one send count once)
        self.failed_sends = 0
        self.error: str | None = None  # the first refused send

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        return False

    def on_tick(self, report, show_t: float) -> None:
        t_s = (report.ticks + report.skipped_ticks - 1) * self._dt  # this tick's place on the schedule
        if self._next_s is None:
            self._next_s = t_s
        if t_s < self._next_s - 1e-9:  # (the slack: a due time that sums to a hair past its tick)
            return
        self._next_s += self._period_s
        if self._next_s <= t_s:  # late by a frame or more: the next is due a period from now, not in a burst
            self._next_s = t_s + self._period_s
        self.send_values(self.values_at(show_t))

    def values_at(self, show_t: float) -> np.ndarray:
        """(C,) the channels' values at the player's show time."""
        k = max(0, round((show_t - self._start_s) / self._step_s))
        if show_t > self._start_s and abs(self._start_s + k * self._step_s - show_t) > GRID_ATOL_S:
            return self._sample(np.array([show_t]))[0]
        if self._block is None or not self._block_start <= k < self._block_start + BLOCK_TICKS:
            self._block_start = k
            self._block = self._sample(self._start_s + (k + np.arange(BLOCK_TICKS)) * self._step_s)
        return self._block[k - self._block_start]

    def _sample(self, show_t: np.ndarray) -> np.ndarray:
        return self.show.channels.sample(section_times(self.show, show_t, self._start_s, self._loops))

    def send_values(self, values) -> None:
        frames = {u: f[0].tobytes() for u, f in self.patch.frames(np.asarray(values)[None]).items()}
        try:
            self.sender.send(frames)
            self.frames_sent += 1
        except OSError as exc:
            self._refused(exc)

    def _refused(self, exc: OSError) -> None:
        self.failed_sends += 1
        if self.error is None:
            self.error = f"{self.sender.target}: {exc}"
            log.warning("DMX send refused (%s); the show plays on, later refusals are counted", self.error)

    def stop(self) -> None:
        """The on_stop frame, FINAL_REPEATS times, then the end of the stream; once."""
        if self._closed:
            return
        self._closed = True
        try:
            for _ in range(FINAL_REPEATS):
                self.send_values(self.show.channels.stop_values())
            try:
                self.sender.terminate()
            except OSError as exc:
                self._refused(exc)
        finally:
            self.sender.close()
