"""A show's soundtrack placed on its timeline: which file sample plays at which device frame.

Data form: `Soundtrack.samples` (N, C) float32, the decoded file with its gain applied, at `rate` frames a
second (the device is opened at this rate; miniaudio converts to the card's own). File sample ``i`` plays at
show time ``offset_s + i / rate`` (a negative offset trims the start).

The device counts frames from when it was opened; `Soundtrack.start_at(clock_t, show_t)` says that the
frame played at device-clock time ``clock_t`` (seconds of frames, `controller.audio.clock`) is show time
``show_t``. `render(first_frame, n)` then returns the n frames from device frame ``first_frame`` on, all integer
arithmetic so the sound is sample-exact on the timeline the control loop runs on: silence before the show's
first frame, after the file's end and once `mute` was called (a stop).
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np

from controller.audio.decode import Audio, read_audio


@dataclass
class Soundtrack:
    """The decoded sound of a show. loop_s : the period the show's time wraps with (played N times), or None."""

    samples: np.ndarray
    rate: int
    offset_s: float
    loop_s: float | None = None
    _start_frame: int | None = field(default=None, repr=False)  # device frame that plays file sample 0
    _muted: bool = field(default=False, repr=False)
    _lock: threading.Lock = field(default_factory=threading.Lock, repr=False)

    @property
    def channels(self) -> int:
        return int(self.samples.shape[1])

    @property
    def duration_s(self) -> float:
        return self.samples.shape[0] / self.rate

    @property
    def end_s(self) -> float:
        """Show time at which the sound ends."""
        return self.offset_s + self.duration_s

    # --- placement, from the player's thread -------------------------------------------------------
    def start_at(self, clock_t: float, show_t: float) -> None:
        """The device frame at clock time `clock_t` s plays show time `show_t` s (the show's first frame)."""
        frame = round(clock_t * self.rate) - round((show_t - self.offset_s) * self.rate)
        with self._lock:
            self._start_frame = frame
            self._muted = False

    def mute(self) -> None:
        """Silence from the next block on (Ctrl-C, SIGTERM, the end of the show): sound stops with the motion."""
        with self._lock:
            self._muted = True

    @property
    def started(self) -> bool:
        return self._start_frame is not None

    # --- the device's callback ---------------------------------------------------------------------
    def render(self, first_frame: int, n: int) -> np.ndarray:
        """(n, C) float32: the device frames ``first_frame .. first_frame + n - 1``."""
        out = np.zeros((n, self.channels), dtype=np.float32)
        with self._lock:
            start, muted = self._start_frame, self._muted
        if start is None or muted:
            return out
        index = first_frame - start + np.arange(n)  # file sample index of each device frame
        if self.loop_s is not None:  # a show played N times: its sound starts again with each pass
            period = round(self.loop_s * self.rate)
            lead = round(self.offset_s * self.rate)  # show frame = file index + lead
            show_frame = index + lead
            index = np.where(show_frame >= 0, show_frame % max(period, 1), show_frame) - lead
        ok = (index >= 0) & (index < self.samples.shape[0])
        out[ok] = self.samples[index[ok]]
        return out


def load_soundtrack(show, loops: int = 1) -> Soundtrack | None:
    """The show's soundtrack decoded (None for a silent show); a bad file is one `ConfigError` line naming
    the show file and `audio.file`. `loops` > 1: the sound starts again with each pass, as the motion does."""
    if show.audio is None:
        return None
    audio = read_audio(show.audio.path, show.audio.where)
    return soundtrack_of(audio, show.audio.offset_s, show.audio.gain_db,
                         loop_s=show.duration if loops > 1 and show.duration > 0 else None)


def soundtrack_of(audio: Audio, offset_s: float = 0.0, gain_db: float = 0.0,
                  loop_s: float | None = None) -> Soundtrack:
    """A `Soundtrack` from decoded `audio`, its gain applied (clipped to full scale, as a DAC would)."""
    samples = audio.samples
    if gain_db != 0:
        samples = np.clip(samples * np.float32(10 ** (gain_db / 20)), -1, 1).astype(np.float32)
    return Soundtrack(samples=samples, rate=audio.rate, offset_s=offset_s, loop_s=loop_s)
