"""Being the master: the show's clock out as MIDI Timecode or OSC time, for other controllers to chase.

Both are driven by the player's ``on_tick(report, show_t)`` (`controller.player.Player`), so they run on the
show's own clock (the sound device's when the show has sound) and stop with it. Pure: each is handed a ``send``
callable (bytes for MTC, (address, value) for OSC) and the show time of each tick; `controller.timecode.ports`
gives them their MIDI port or UDP socket.

- `MtcMaster`: the quarter frames whose time has come (one every quarter frame, 8 to a two-frame cycle, piece 0
  on the cycle's first frame), a full frame before the first cycle, after a jump, and every `FULL_FRAME_EVERY_S`
  (on a cycle's first frame, where it agrees with the quarter frames), and a last full frame where it stopped.
  Nothing before timecode 0 (the soft start, with no offset): MTC has no negative times.
- `OscMaster`: ``/puppetrig/time <timecode s>`` every tick (or at `rate_hz`), the soft start's negative times
  included, so chasers lock before the show's first frame; ``/puppetrig/stop`` at the end.

Timecode = show time + `offset_s` (the chaser's ``--offset`` undoes it).
"""

from __future__ import annotations

import math
from collections.abc import Callable

from controller.timecode.mtc import (
    RATES,
    Rate,
    frame_at,
    full_frame,
    label_of,
    quarter_frames,
)

FULL_FRAME_EVERY_S = 1.0   # a periodic full frame, so a chaser that joins late locates at once
JUMP_S = 0.5               # a show time this far from the quarter frames' run is a jump: locate again


class MtcMaster:
    """MTC out of the show's ticks. send : called with each message's bytes. rate : a `Rate` or its name."""

    def __init__(self, send: Callable[[bytes], None], rate: Rate | str = "25", offset_s: float = 0.0):
        self.send, self.offset_s = send, offset_s
        self.rate = RATES[rate] if isinstance(rate, str) else rate
        self._cycle: int | None = None   # the first frame of the cycle being sent
        self._piece = 0                  # the next piece of it
        self._pieces: list[bytes] = []
        self._full_due = -math.inf       # timecode seconds of the next periodic full frame
        self._last_t: float | None = None

    def on_tick(self, report, show_t: float) -> None:
        t = show_t + self.offset_s
        if not t >= 0:
            return
        fps = self.rate.fps
        if self._cycle is None or abs(t - self._last_t) > JUMP_S or t < self._last_t:
            first = math.ceil(t * fps - 1e-9)
            self._cycle, self._piece, self._full_due = first + (first % 2), 0, -math.inf
        self._last_t = t
        while (self._cycle + self._piece / 4) / fps <= t + 1e-9:
            if self._piece == 0:
                label = label_of(self._cycle, self.rate)
                if self._cycle / fps >= self._full_due:
                    self.send(full_frame(label, self.rate))
                    self._full_due = self._cycle / fps + FULL_FRAME_EVERY_S
                self._pieces = quarter_frames(label, self.rate)
            self.send(self._pieces[self._piece])
            self._piece += 1
            if self._piece == 8:
                self._cycle, self._piece = self._cycle + 2, 0

    def close(self) -> None:
        """The show stopped: a last full frame where it stands (a locate: chasers hold there, then stop)."""
        if self._last_t is not None:
            self.send(full_frame(label_of(frame_at(self._last_t, self.rate), self.rate), self.rate))


class OscMaster:
    """OSC time out of the show's ticks. send : called with (address, value). rate_hz : None (every tick) or how
    many messages a second."""

    def __init__(self, send: Callable[[str, float], None], rate_hz: float | None = None, offset_s: float = 0.0):
        if rate_hz is not None and not rate_hz > 0:
            raise ValueError(f"rate_hz must be > 0, not {rate_hz}")
        self.send, self.offset_s = send, offset_s
        self.period_s = None if rate_hz is None else 1.0 / rate_hz
        self._slot: int | None = None   # the period of timecode the last message was sent in

    def on_tick(self, report, show_t: float) -> None:
        t = show_t + self.offset_s
        if not math.isfinite(t):
            return
        if self.period_s is None:
            self.send("/puppetrig/time", float(t))
            return
        slot = math.floor(t / self.period_s + 1e-6)  # the first tick of each period sends
        if slot != self._slot:
            self.send("/puppetrig/time", float(t))
            self._slot = slot

    def close(self) -> None:
        self.send("/puppetrig/stop", 0.0)
