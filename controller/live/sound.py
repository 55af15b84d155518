"""The live desk's shows with their sound: one output device, the show playing now on it, its time the sound's.

`LiveController.play` takes a show to its first frame by the soft start. A show with `audio:` has its soundtrack
placed on the device's timeline when that soft start is made: show time 0 at the soft start's end (at least
`START_AHEAD_S` ahead, so the device has not rendered that part yet). The soft start runs on the controller's
ticks; then the first frame is held until the sound reaches show time 0, and from there on the row of the show
commanded each tick is the one the sound is playing, ``round(show time / dt)``, show time read from the device's
`AudioClock` (`controller.audio.clock`). The live loop itself stays on its own clock: sliders, poses and the
watchdog must keep their rate whether a sound device is there or not, between shows and when one vanishes; only a
show's frame index is locked to the sound, so it cannot drift from it (a card's crystal is off by up to 0.1 %: a
frame skipped or held once in ~10 s, which the limiter smooths).

The sound stops (muted from the device's next block) whenever the show does: its end, another show, a pose, a
slider, a stop, a torque switch, the last desk page closing, the controller closing (`follow`, each tick, sees
that the profile it sounds for is no longer the one playing). A device silent for `LOST_AFTER_S` while a show
plays is lost: a one-line warning, and the show goes on silent on the controller's ticks.

`Channel` is what the device renders from (a `Soundtrack`'s face: rate, channels, render, mute): the soundtrack
of the show playing now, silence otherwise. All of `LiveSound` runs under the controller's backend lock.
"""

from __future__ import annotations

import logging
import threading

import numpy as np

from controller.audio.clock import LOST_AFTER_S

log = logging.getLogger(__name__)

#: The device renders up to its buffer (30 ms) and a block ahead of what it plays: a show's sound placed at
#: least this far ahead is heard from its first sample (placed sooner, its start would already be silence).
START_AHEAD_S = 0.1


class Channel:
    """One output's sound at `rate` frames/s and `channels`: the soundtrack of the show playing now."""

    def __init__(self, rate: int, channels: int):
        self.rate, self.channels = int(rate), int(channels)
        self._track = None
        self._lock = threading.Lock()

    def play(self, track, clock_t: float) -> None:
        """`track`'s show time 0 plays at device-clock time `clock_t`; the track before it stops."""
        track.start_at(clock_t, 0.0)
        with self._lock:
            before, self._track = self._track, track
        if before is not None and before is not track:
            before.mute()

    def mute(self) -> None:
        with self._lock:
            track, self._track = self._track, None
        if track is not None:
            track.mute()

    def render(self, first_frame: int, n: int) -> np.ndarray:
        with self._lock:
            track = self._track
        if track is None:
            return np.zeros((n, self.channels), dtype=np.float32)
        return track.render(first_frame, n)


class LiveSound:
    """The soundtracks of the live shows (name -> `Soundtrack`) on `channel`, timed by `clock` (its `AudioClock`).

    dt : the control period (s), one profile row a tick. Driven by `LiveController`: `arm` when a show's
    profile is made, `frame` each tick of it, `follow` every tick, `stop` on a stop or close.
    """

    def __init__(self, clock, channel: Channel, tracks: dict, dt: float, lost_after_s: float = LOST_AFTER_S):
        self.clock, self.channel, self.dt, self.lost_after_s = clock, channel, float(dt), lost_after_s
        self.tracks = {}
        for name, track in tracks.items():
            if (track.rate, track.channels) != (channel.rate, channel.channels):
                log.warning("show %s: its sound is %d Hz, %d channels, the output plays %d Hz, %d channels: "
                            "it plays silent", name, track.rate, track.channels, channel.rate, channel.channels)
            else:
                self.tracks[name] = track
        self._on = None        # (profile, lead, clock time of the show's first frame) while its sound is placed
        self._seen = (0.0, 0.0)  # (audio time, host time it was first seen): a device that stopped counting
        self.started = 0       # shows whose sound was placed (for the tests)
        self.lost: str | None = None

    def arm(self, profile: np.ndarray, name: str, lead: int) -> None:
        """`profile`'s rows from `lead` on are show `name`'s frames: its sound (if any) is placed now, its show
        time 0 at the end of the soft start, or `START_AHEAD_S` from now if that comes sooner."""
        track = self.tracks.get(name)
        if track is None:
            self.stop()  # another show's sound ends with it
            return
        now = self.clock.now()
        t0 = now + max(lead * self.dt, START_AHEAD_S)
        self.channel.play(track, t0)
        self._on, self._seen = (profile, lead, t0), (now, self.clock.host.now())
        self.started += 1

    def frame(self, profile: np.ndarray, i: int) -> int:
        """The row of `profile` to command this tick, `i` by the controller's count: the soft start by the count,
        then the first frame held until the sound reaches it, then the row the sound is playing."""
        if self._on is None or self._on[0] is not profile or i < self._on[1]:
            return i
        _, lead, t0 = self._on
        now = self.clock.now()
        if not self._alive(now):
            return i
        if now < t0:
            return lead
        return min(lead + round((now - t0) / self.dt), len(profile) - 1)

    def _alive(self, audio_t: float) -> bool:
        """False once the device's time stood still for `lost_after_s` of host time (then silent, on ticks)."""
        h = self.clock.host.now()
        if audio_t > self._seen[0]:
            self._seen = (audio_t, h)
            return True
        if h - self._seen[1] < self.lost_after_s:
            return True
        self.lost = (f"{self.clock.name} stopped playing (no progress for {h - self._seen[1]:.2f} s): "
                     "the show goes on silent")
        log.warning("%s", self.lost)
        self.stop()
        return False

    def follow(self, playing: np.ndarray | None) -> None:
        """Each tick: `playing` is the profile the controller plays now (None: none); a sound not its own stops."""
        if self._on is not None and self._on[0] is not playing:
            self.stop()

    def stop(self) -> None:
        self._on = None
        self.channel.mute()

    @property
    def playing(self) -> bool:
        """A show's sound is placed (it may still be in the soft start, or in the silence before the sound)."""
        return self._on is not None


def load_tracks(shows: dict) -> dict:
    """name -> `Soundtrack` for the shows with `audio:` (decoded now: a bad file is a `ConfigError`)."""
    from controller.audio.soundtrack import load_soundtrack

    tracks = {name: load_soundtrack(show) for name, show in shows.items()}
    return {name: track for name, track in tracks.items() if track is not None}
