"""A sound device on simulated time, for the audio clock's tests and benchmark: no sound card, no sleeps.

`SimHost` is a host clock that jumps to each deadline and fires the events scheduled on the way (the device's
callbacks). `FakeDevice` is a DAC whose crystal runs off by `error`, fed by jittered callbacks of random block
sizes, one of which stalls; its `played(h)` is the truth the tests hold the clock to.
"""

from __future__ import annotations

import bisect
import heapq
import itertools

import numpy as np


class SimHost:
    """A simulated host clock (`controller.clock.Clock`) with events that fire as its time passes them."""

    def __init__(self):
        self.t = 0.0
        self._events: list = []
        self._order = itertools.count()

    def now(self) -> float:
        return self.t

    def at(self, t: float, fn) -> None:
        heapq.heappush(self._events, (t, next(self._order), fn))

    def sleep_until(self, t: float) -> None:
        while self._events and self._events[0][0] <= t:
            when, _, fn = heapq.heappop(self._events)
            self.t = max(self.t, when)
            fn()
        self.t = max(self.t, t)


class FakeDevice:
    """A playback device on `host` reporting to `clock` (an `AudioClock`), as `controller.audio.device` does.

    The DAC plays ``rate · (1 + error)`` frames a host second (error 0.001: its crystal runs 0.1 % fast) out of
    a buffer of `buffer` frames, which callbacks refill a block at a time (block sizes drawn from `blocks`)
    once there is room, each up to `jitter_s` late. Each callback reports ``(frames delivered - buffer,
    host time, buffer)``: the frames played had it come on time, and the frames queued behind them. Once, the
    callback due after `stall_at` comes `stall_s` late (a thread descheduled): the buffer runs dry and the sound
    pauses until it comes.
    After `vanish_at` no callback comes (an unplugged device). `played(h)` is the truth.
    """

    def __init__(self, host: SimHost, clock, rate: int = 48_000, error: float = 0.0, blocks=(480, 480),
                 buffer: int = 1440, jitter_s: float = 0.0, stall_at: float | None = None,
                 stall_s: float = 0.05, vanish_at: float | None = None, seed: int = 0):
        self.host, self.clock, self.rate = host, clock, rate
        self.speed = rate * (1 + error)  # frames a host second
        self.blocks, self.buffer, self.jitter_s = blocks, buffer, jitter_s
        self.stall_at, self.stall_s, self.vanish_at = stall_at, stall_s, vanish_at
        self.rng = np.random.default_rng(seed)
        self.delivered = 0
        self._drawn: list[int] = []
        self._hosts: list[float] = []     # host time of each callback
        self._state: list[tuple[float, int]] = []  # (frames played, frames delivered) just after it

    def played(self, h: float) -> float:
        """The truth: frames the DAC has played by host time `h` (it plays on until its buffer is empty)."""
        k = bisect.bisect_right(self._hosts, h) - 1
        if k < 0:
            return 0.0
        played, delivered = self._state[k]
        return min(float(delivered), played + self.speed * (h - self._hosts[k]))

    @property
    def last_callback_s(self) -> float:
        """Host time of the latest callback."""
        return self._hosts[-1]

    def _draw(self) -> int:
        if not self._drawn:  # drawn in bulk: one numpy call a block would cost more than the clock itself
            self._drawn = self.rng.integers(self.blocks[0], self.blocks[1] + 1, size=4096).tolist()[::-1]
        return self._drawn.pop()

    def start(self) -> None:
        self._block = self._draw()
        while self.delivered + self._block <= self.buffer:  # the buffer filled before the DAC starts
            self.delivered += self._block
            self._block = self._draw()
        self._hosts.append(self.host.now())
        self._state.append((0.0, self.delivered))
        self.clock.report(self.delivered - self.buffer, self.host.now(), self.buffer)
        self._schedule(self.host.now(), 0.0)

    def _callback(self, a: float) -> None:
        played = self.played(a)
        block, self._block = self._block, self._draw()
        self.delivered += block  # due once there was room for it; a late one leaves the buffer short
        self._hosts.append(a)
        self._state.append((played, self.delivered))
        self.clock.report(self.delivered - self.buffer, a, self.buffer)
        self._schedule(a, played)

    def _schedule(self, a: float, played: float) -> None:
        # The next block fits once the DAC has played down to `buffer - block` frames queued.
        due = a + max(self.delivered + self._block - self.buffer - played, 0) / self.speed
        due += self.rng.uniform(0, self.jitter_s)
        if self.stall_at is not None and due >= self.stall_at:
            due, self.stall_at = due + self.stall_s, None
        if self.vanish_at is None or due <= self.vanish_at:
            self.host.at(due, lambda: self._callback(due))


def show_of_length(folder, seconds: float, rig_path):
    """A one-track show on `rig_path` that lasts `seconds` (a slow swing: no joint limit is near)."""
    import yaml

    from controller.show import load_show

    path = folder / f"long{seconds:g}.yaml"
    path.write_text(yaml.safe_dump({"name": "long", "rig": str(rig_path), "tracks": {
        "shoulder": {"keys": [[0, 0], [seconds / 2, 30], [seconds, 0]]}}}))
    return load_show(path)


def play_locked(show, error: float, stall_at: float | None, seed: int = 0, rate: int = 48_000,
                vanish_at: float | None = None, on_fault: str = "stop"):
    """Play `show` on a `DryBackend` through an `AudioClock` fed by a `FakeDevice` (simulated host time, jittered
    callbacks of 256..1024 frames, a 2048-frame buffer, one 50 ms stall at `stall_at`).

    Returns (report, offsets_s (T,), clock, device): offsets_s[i] is the show time the i-th show tick
    commanded minus the show time of the sound the DAC was playing as the command was written (device frame
    f plays show time ``show_t0 + f / rate - clock_t0``, where the player placed the show's first frame at
    clock time clock_t0), soft start left out.
    """
    from controller.audio.clock import AudioClock
    from controller.backend import DryBackend
    from controller.player import Player, PlayOptions

    host = SimHost()
    clock = AudioClock(rate, host=host, on_fault=on_fault)
    device = FakeDevice(host, clock, rate=rate, error=error, blocks=(256, 1024), buffer=2048, jitter_s=0.004,
                        stall_at=stall_at, vanish_at=vanish_at, seed=seed)
    placed, ticks = [], []
    device.start()
    player = Player(show, DryBackend(show.rig), clock=clock, options=PlayOptions(lead_s=0.1),
                    on_tick=lambda report, show_t: ticks.append((show_t, host.now())),
                    on_show_start=lambda clock_t, show_t: placed.append((clock_t, show_t)))
    report = player.run()
    (clock_t0, show_t0), = placed
    show_t, host_t = np.array(ticks).T
    keep = show_t >= show_t0  # the show's ticks, not the soft start's
    played_s = np.array([device.played(h) for h in host_t[keep]]) / rate
    return report, show_t[keep] - (show_t0 + played_s - clock_t0), clock, device
