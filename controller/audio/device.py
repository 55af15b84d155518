"""The playback device: a show's soundtrack out of the sound card, and the card's clock into an `AudioClock`.

miniaudio (pyminiaudio) bundles its backends (ALSA, PulseAudio, JACK, CoreAudio, WASAPI, ...) in its wheels, so
a fresh machine needs no PortAudio or system packages. Its callback asks for a block of frames; `Playback`
renders them from the `Soundtrack` (`render(first_frame, n)`) and reports to the clock
``(frames delivered - buffer, host time, buffer)``: the frames the DAC has played, had the callback come on
time, and the frames queued behind them (`controller.audio.clock`). The buffer is ``PERIODS · PERIOD_MS``:
what the device plays after a callback before it needs the next.

`--audio-device null` is miniaudio's null backend: it discards the sound on its own timer, so the whole device
path runs on a machine without a sound card (tests, a headless rehearsal of the timing). miniaudio is imported
inside the functions: `puppetrig check` must not pay for it.
"""

from __future__ import annotations

import contextlib
import logging
import os
from dataclasses import dataclass

from kinematics import ConfigError

from controller.audio.clock import AudioClock
from controller.audio.soundtrack import Soundtrack
from controller.clock import MonotonicClock

log = logging.getLogger(__name__)

PERIOD_MS = 10     # a callback every 10 ms: the clock's step between reports, under one 100 Hz tick
PERIODS = 3        # periods in the device buffer: 30 ms of sound queued ride out a late callback
START_TIMEOUT_S = 2.0
PACE_CHECK_S = 0.25  # host seconds after the start over which the device must take sound no faster than it plays
PACE_SLACK = 1.05    # ... give or take this (a crystal is off by 0.1 %; the first blocks come in a burst)
NULL = "null"
NO_DEVICE_HINT = "--no-audio plays the motion on the system clock, without sound; --list-audio-devices lists outputs"


@dataclass(frozen=True)
class OutputDevice:
    index: int
    name: str
    backend: str


@contextlib.contextmanager
def _quiet_stderr():
    """ALSA's C library writes a screenful to fd 2 when there is no card; the CLI's one line must stay one line."""
    try:
        saved = os.dup(2)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)


def _real_backends():
    import miniaudio

    return [b for b in miniaudio.Backend if b not in (miniaudio.Backend.NULL, miniaudio.Backend.CUSTOM)]


def _devices():
    """(miniaudio.Devices, [its playback device dicts]): the context must outlive the device ids it hands out."""
    import miniaudio

    with _quiet_stderr():
        try:
            devices = miniaudio.Devices(backends=_real_backends())
            return devices, devices.get_playbacks()
        except miniaudio.MiniaudioError:
            return None, []


def list_devices() -> list[OutputDevice]:
    """The sound outputs miniaudio finds, numbered as ``--audio-device INDEX`` takes them."""
    devices, playbacks = _devices()
    backend = devices.backend if devices is not None else ""
    return [OutputDevice(i, p["name"], backend) for i, p in enumerate(playbacks)]


class Playback:
    """A soundtrack playing on an output device; `clock` is its `AudioClock`. A context manager: stops on exit.

    device : None (the default output), an index or a (part of a) name from `list_devices`, or "null".
    on_fault : the rig's, for a device that vanishes mid-show. what : the sound, for messages
    ("wave.yaml's audio").
    """

    def __init__(self, soundtrack: Soundtrack, device: str | None = None, on_fault: str = "stop",
                 what: str = "the show's sound"):
        self.soundtrack = soundtrack
        self.host = MonotonicClock()
        self._device, self.name = _open(soundtrack, device, what)
        self.buffer_frames = PERIODS * round(soundtrack.rate * PERIOD_MS / 1000)
        self.clock = AudioClock(soundtrack.rate, host=self.host, name=f"sound device {self.name!r}",
                                on_fault=on_fault)
        self.delivered = 0
        self.error: str | None = None

    def _blocks(self):
        n = yield b""
        while True:
            try:
                block = self.soundtrack.render(self.delivered, n)
                self.delivered += n
                self.clock.report(self.delivered - self.buffer_frames, self.host.now(), self.buffer_frames)
                data = block.tobytes()  # (n, C) C-order float32: interleaved, as the device takes it
            except Exception as exc:  # an exception here would end the sound silently
                self.error = f"{type(exc).__name__}: {exc}"
                log.error("sound callback failed: %s", self.error)
                data = bytes(4 * n * self.soundtrack.channels)
            n = yield data

    def __enter__(self) -> "Playback":
        blocks = self._blocks()
        next(blocks)
        self._device.start(blocks)
        started = self.host.now()
        if not self.clock.wait_started(START_TIMEOUT_S):
            self.close()
            raise ConfigError([f"sound device {self.name!r}: started but asked for no sound in "
                               f"{START_TIMEOUT_S:g} s; {NO_DEVICE_HINT}"])
        self._check_pace(started)
        return self

    def _check_pace(self, started: float) -> None:
        """A device that swallows sound faster than it plays it (ALSA's "null" PCM) keeps no time to lock to."""
        self.host.sleep_until(started + PACE_CHECK_S)
        elapsed = self.host.now() - started
        taken_s = self.delivered / self.soundtrack.rate
        if taken_s > elapsed * PACE_SLACK + self.buffer_frames / self.soundtrack.rate + PERIOD_MS / 1000:
            self.close()
            raise ConfigError([f"sound device {self.name!r}: took {taken_s:.1f} s of sound in {elapsed:.2f} s, so "
                               "it keeps no time to lock the show to; choose another output (--list-audio-devices)"
                               ", `--audio-device null`, or --no-audio"])

    def __exit__(self, *exc) -> bool:
        self.close()
        return False

    def close(self) -> None:
        self.soundtrack.mute()
        if self._device is not None:
            with contextlib.suppress(Exception):
                self._device.stop()
            with contextlib.suppress(Exception):
                self._device.close()
            self._device = None


def _open(soundtrack: Soundtrack, device: str | None, what: str):
    """(miniaudio.PlaybackDevice, its name) for `device` (see `Playback`); `ConfigError` where there is none."""
    import miniaudio

    kwargs = dict(output_format=miniaudio.SampleFormat.FLOAT32, nchannels=soundtrack.channels,
                  sample_rate=soundtrack.rate, buffersize_msec=PERIOD_MS, callback_periods=PERIODS)
    if device is not None and device.strip().lower() == NULL:
        return miniaudio.PlaybackDevice(backends=[miniaudio.Backend.NULL], **kwargs), "null (sound discarded)"
    devices, playbacks = _devices()
    chosen, name = None, "the default output"
    if device is not None:
        chosen = _choose(device, playbacks)
        name = chosen["name"]
    with _quiet_stderr():
        try:
            opened = miniaudio.PlaybackDevice(backends=_real_backends(),
                                              device_id=chosen["id"] if chosen else None, **kwargs)
        except miniaudio.MiniaudioError as exc:
            problem = (f"no sound device to play {what} on" if chosen is None else
                       f"--audio-device: {name!r} would not open to play {what}")
            raise ConfigError([f"{problem} (miniaudio: {exc.args[0]}); {NO_DEVICE_HINT}"]) from None
    opened._keep = devices  # the ids it was opened with belong to this context
    if chosen is None:
        name = f"the default output ({opened.backend})"
    return opened, name


def _choose(device: str, playbacks: list[dict]) -> dict:
    names = [p["name"] for p in playbacks]
    listed = "; ".join(f"{i}: {n}" for i, n in enumerate(names)) or "none found"
    if device.strip().isdigit():
        i = int(device)
        if i < len(playbacks):
            return playbacks[i]
        raise ConfigError([f"--audio-device: no output number {i} (outputs: {listed})"])
    hits = [p for p in playbacks if device.lower() in p["name"].lower()]
    exact = [p for p in hits if p["name"].lower() == device.lower()]
    if len(exact) == 1 or len(hits) == 1:
        return (exact or hits)[0]
    if not hits:
        raise ConfigError([f"--audio-device: no output named {device!r} (outputs: {listed}; or `null`)"])
    raise ConfigError([f"--audio-device: {device!r} names {len(hits)} outputs ({', '.join(p['name'] for p in hits)});"
                       " give more of the name or its number"])
