"""What `puppetrig check SHOW` prints: each track's keys, duration, and the peak speed and
acceleration the show asks of each joint at the control rate, flagged where the safety layer
will have to slow the show down; for a show with `audio:`, the sound's length, rate and channels, and where
keys and sound do not end together; and the loader's warnings (`Show.warnings`: a cue over a track's own keys, a
pose keyframe landing between a track's keys)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.show import INTERP, Show


@dataclass(frozen=True)
class TrackDemand:
    """What one joint's track asks for, measured tick by tick as the player will send it."""

    joint: str
    keys: int
    min_deg: float
    max_deg: float
    peak_speed_dps: float
    peak_speed_t: float
    peak_accel_dps2: float
    peak_accel_t: float
    max_speed_dps: float
    max_accel_dps2: float

    @property
    def too_fast(self) -> bool:
        return self.peak_speed_dps > self.max_speed_dps * (1 + 1e-9)

    @property
    def too_sudden(self) -> bool:
        return self.peak_accel_dps2 > self.max_accel_dps2 * (1 + 1e-9)


def track_demands(show: Show) -> list[TrackDemand]:
    """Per tracked joint: peak speed and acceleration of the commands at the rig's control rate.

    Differences of the sampled ticks, not analytic derivatives: a step or an ease preset's
    corner is what the servo would be asked for in one tick.
    """
    rig = show.rig
    dt = rig.dt
    ticks = np.arange(int(math.floor(show.duration / dt)) + 2) * dt
    frames = np.degrees(show.sample(ticks))
    speed = np.diff(frames, axis=0) / dt
    accel = np.diff(speed, axis=0) / dt
    out = []
    for j, track in enumerate(show.tracks):
        if track is None:
            continue
        joint = rig.joints[j]
        i_v = int(np.argmax(np.abs(speed[:, j]))) if len(speed) else 0
        i_a = int(np.argmax(np.abs(accel[:, j]))) if len(accel) else 0
        out.append(TrackDemand(
            joint=joint.name, keys=track.n_keys,
            min_deg=float(frames[:, j].min()), max_deg=float(frames[:, j].max()),
            peak_speed_dps=float(abs(speed[i_v, j])) if len(speed) else 0.0, peak_speed_t=ticks[i_v],
            peak_accel_dps2=float(abs(accel[i_a, j])) if len(accel) else 0.0, peak_accel_t=ticks[i_a],
            max_speed_dps=math.degrees(joint.max_speed), max_accel_dps2=math.degrees(joint.max_accel)))
    return out


def audio_lines(show: Show, audio) -> list[str]:
    """What `check` says of the show's sound: `audio` is its `controller.audio.decode.Audio` (None: silent)."""
    if audio is None:
        return []
    a = show.audio
    end_s = a.offset_s + audio.duration_s
    lines = [f"audio {a.path.name}: {audio.duration_s:.2f} s, {audio.rate} Hz, {audio.channels} "
             f"channel{'s' if audio.channels != 1 else ''}; plays at show time {a.offset_s:g} .. {end_s:.2f} s"
             f"{f', gain {a.gain_db:g} dB' if a.gain_db else ''}"]
    if show.duration > end_s + TIMING_SLACK_S:
        lines.append(f"warning: keys run to {show.duration:g} s, past the end of the audio at {end_s:.2f} s: the "
                     "motion goes on in silence")
    if end_s > show.duration + TIMING_SLACK_S:
        lines.append(f"warning: the audio runs to {end_s:.2f} s, past the last key at {show.duration:g} s: the show "
                     "ends there and cuts the sound (add a key at its end, or trim the file)")
    if a.offset_s > TIMING_SLACK_S:
        lines.append(f"note: the audio starts at show time {a.offset_s:g} s (audio.offset_s)")
    return lines


#: Keys and sound that end within this of each other end together (well under a 100 Hz tick's ear).
TIMING_SLACK_S = 0.005


def show_report(show: Show, audio=None):
    """A rich renderable: the track table, one line per joint the safety layer will slow, and the sound's
    lines (`audio_lines`) when `audio` is given."""
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    demands = track_demands(show)
    table = Table(title=f"show {show.name} on rig {show.rig.name}: {show.duration:g} s"
                        f"{', loops' if show.loop else ''}, {len(demands)} tracks", title_justify="left")
    for col in ("joint", "keys", "deg min..max", "peak deg/s", "limit", "peak deg/s²", "limit "):
        table.add_column(col, justify="left" if col == "joint" else "right")
    for d in demands:
        table.add_row(d.joint, str(d.keys), f"{d.min_deg:.1f} .. {d.max_deg:.1f}",
                      _flag(d.peak_speed_dps, d.too_fast), f"{d.max_speed_dps:g}",
                      _flag(d.peak_accel_dps2, d.too_sudden), f"{d.max_accel_dps2:g}")
    keys = [Text(_keys_line(show, j), style="dim") for j, track in enumerate(show.tracks) if track is not None]
    notes = []
    for d in demands:
        if d.too_fast:
            notes.append(f"{d.joint}: asks {d.peak_speed_dps:.0f} deg/s at t={d.peak_speed_t:.2f} s, over its "
                         f"{d.max_speed_dps:g}; the safety layer will slow it there and it will lag the show")
        if d.too_sudden:
            notes.append(f"{d.joint}: asks {d.peak_accel_dps2:.0f} deg/s² at t={d.peak_accel_t:.2f} s, over its "
                         f"{d.max_accel_dps2:g}; the safety layer will ease it in")
    if not notes:
        notes.append("every track is within its joint's speed and acceleration limits: it plays as written")
    sound = [Text(line, style="yellow" if line.startswith("warning") else "") for line in audio_lines(show, audio)]
    authored = [Text(f"warning: {w}", style="yellow") for w in show.warnings]  # cues over keys, poses between
    return Group(table, Text("keys (s: deg, then the interpolation to the next key):"), *keys,
                 *(Text(n) for n in notes), *sound, *authored)


_INTERP_NAMES = {int(v): k for k, v in INTERP.items()}
MAX_KEYS_SHOWN = 12


def _keys_line(show: Show, j: int) -> str:
    """`jaw: 0 s: 0, 2.6 s: 0 linear, ...` for one track (bezier handles and ease shown as bezier)."""
    track = show.tracks[j]
    parts = []
    for k in range(min(track.n_keys, MAX_KEYS_SHOWN)):
        text = f"{track.times[k]:g} s: {math.degrees(track.values[k]):.4g}"
        if k + 1 < track.n_keys:
            text += f" {_INTERP_NAMES[int(track.interp[k])]}"
        parts.append(text)
    more = f", ... {track.n_keys - MAX_KEYS_SHOWN} more" if track.n_keys > MAX_KEYS_SHOWN else ""
    return f"  {show.rig.joint_names[j]}: " + ", ".join(parts) + more


def _flag(value: float, over: bool) -> str:
    text = f"{value:.0f}"
    return f"[bold red]{text} ![/]" if over else text
