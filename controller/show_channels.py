"""A show's DMX channels: LED eyes, lights and effects keyed beside the joints, in the channel's own units.

Form: the show's ``channels:`` block declares each channel's place in a DMX universe; its keys are a track of
the same name in ``tracks:``, written as a joint track is, with values where a joint has degrees::

    channels:
      eye_led: {universe: 0, address: 12}                      # one 8-bit slot; values 0..255
      eye_glow: {universe: 0, address: 13, range: unit}        # values 0..1, sent as 0..255
      fog: {universe: 0, address: 20, width: 2, on_stop: 0}    # 16-bit: coarse at 20, fine at 21; 0..65535
    tracks:
      eye_led: {interp: step, keys: [[0, 0], [0.5, 255], {t: 2.0, value: 40, ease: in_out}, [3.0, 0]]}

Key forms: ``[t_s, v]``, ``[t_s, v, interp]``, ``[t_s, hold]``, ``{t | dt, value | dvalue | hold, interp, ease}``
(``value``/``dvalue`` spell a joint key's ``deg``/``ddeg``); interp ``step | linear | cubic | bezier | min_jerk``
and ``ease`` presets as for joints, the track's own default ``cubic``. Bezier handles (``in``/``out``), poses,
keyframes, moves, cues and ``from_audio`` are joint-only. A channel is not a joint: no safety limiter, the sampled
value is clamped to the channel's range (a bezier segment may overshoot its keys). ``on_stop`` (default 0,
blackout) is what the channel is left at when a play ends, is interrupted or faults. A channel without a track
sends 0.

Checks (each one line, "file: field: what is allowed"): address 1..512 and ``address + width - 1 <= 512``;
universe 0..63999 (Art-Net takes 0..32767, sACN 1..63999: which one plays is checked when `play --dmx` picks
one); two channels sharing a slot of one universe; a channel named like a rig joint; keys and ``on_stop``
outside the channel's range; a track naming neither a joint nor a channel (one line, with the nearest name).
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from kinematics import Rig
from kinematics.config import pydantic_problems

from controller.bezier import ease_handles
from controller.interpolate import Interp, Track, sample
from controller.show_moves import resolve_keys

UNIVERSE_MAX = 63999      # sACN's top universe; Art-Net's Port-Address tops out at 32767
SLOTS = 512               # DMX512 slots in a universe, addressed 1..512
ARTNET_UNIVERSES = (0, 32767)
SACN_UNIVERSES = (1, 63999)
_INTERP = {"step": Interp.STEP, "linear": Interp.LINEAR, "cubic": Interp.CUBIC, "bezier": Interp.BEZIER,
           "min_jerk": Interp.MIN_JERK}


class ChannelSpec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True, populate_by_name=True)

    universe: int = Field(ge=0, le=UNIVERSE_MAX)
    address: int = Field(ge=1, le=SLOTS)  # the first slot, 1-based as a lighting desk numbers them
    width: Literal[1, 2] = 1              # 2: a 16-bit value, coarse byte first
    value_range: Literal["dmx", "unit"] = Field(default="dmx", alias="range")
    on_stop: float = 0.0                  # in the channel's units


class _ChannelsSpec(BaseModel):
    """The whole block, so pydantic's locations read ``channels.fog.address``."""

    model_config = ConfigDict(extra="forbid", frozen=True)
    channels: dict[str, ChannelSpec]


@dataclass(frozen=True)
class Channel:
    """One DMX channel: `width` slots from `address` (1-based) in `universe`; values in 0..`top` (1 for a
    ``range: unit`` channel, else the full scale 255 or 65535); `where` names it for messages."""

    name: str
    universe: int
    address: int
    width: int = 1
    unit: bool = False
    on_stop: float = 0.0
    where: str = ""

    @property
    def full_scale(self) -> int:
        return (1 << (8 * self.width)) - 1

    @property
    def top(self) -> float:
        return 1.0 if self.unit else float(self.full_scale)

    @property
    def slots(self) -> range:
        return range(self.address, self.address + self.width)


@dataclass(frozen=True, eq=False)
class ShowChannels:
    """A show's checked channels and their tracks (`tracks[c]` in the channel's units, or None: sends 0)."""

    channels: tuple[Channel, ...]
    tracks: tuple[Track | None, ...]

    @property
    def duration(self) -> float:
        return max((float(t.times[-1]) for t in self.tracks if t is not None), default=0.0)

    @property
    def universes(self) -> tuple[int, ...]:
        return tuple(sorted({c.universe for c in self.channels}))

    def sample(self, times) -> np.ndarray:
        """Values (T, C) in each channel's units at show times (T,) s (the caller wraps a looping show),
        clamped to 0..top."""
        t = np.atleast_1d(np.asarray(times, dtype=float))
        out = np.zeros(t.shape + (len(self.channels),))
        for c, track in enumerate(self.tracks):
            if track is not None:
                out[..., c] = sample(track, t)
        return np.clip(out, 0.0, np.array([c.top for c in self.channels]))

    def stop_values(self) -> np.ndarray:
        """(C,) each channel's `on_stop` value."""
        return np.array([c.on_stop for c in self.channels], dtype=float)


def build_channels(raw: dict[str, Any], tracks: dict, rig: Rig, file: str, key_index
                   ) -> tuple[ShowChannels | None, list[str], list[str]]:
    """The show's ``channels:`` (`raw`, as read) with their tracks from `tracks` (name -> `TrackSpec`).

    key_index : ``(track_name, n) -> indices``, each kept key's position in the file (the show loader's).
    Returns (the channels or None without a block, problems, warnings). A channel the schema refuses is told
    and left out; its track is then not checked (nor told as naming an unknown joint).
    """
    if not raw:
        return None, [], []
    problems: list[str] = []
    specs: dict[str, ChannelSpec] = {}
    try:
        specs = dict(_ChannelsSpec.model_validate({"channels": raw}).channels)
    except ValidationError as exc:
        problems += pydantic_problems(file, exc, _ChannelsSpec)
        bad = {err["loc"][1] for err in exc.errors() if len(err["loc"]) >= 2}
        for name in set(raw) - bad:
            specs[name] = ChannelSpec.model_validate(raw[name])
    channels, built, warnings = [], [], []
    for name, spec in specs.items():
        where = f"channels.{name}"
        channel = Channel(name, spec.universe, spec.address, spec.width, spec.value_range == "unit",
                          spec.on_stop, f"{file}: {where}")
        problems += _channel_problems(channel, rig)
        track = tracks.get(name)
        if track is None:
            warnings.append(f"{file}: {where}: no track in `tracks:`; the channel sends 0 all show")
            built.append(None)
        else:
            t, bad = _channel_track(channel, track, f"tracks.{name}", file, key_index(name, len(track.keys)))
            problems += bad
            built.append(t)
        channels.append(channel)
    problems += _overlap_problems(channels)
    problems += [_unknown_track(name, raw, rig, file) for name in tracks if name not in raw
                 and name not in rig.joint_names]
    order = sorted(range(len(channels)), key=lambda c: (channels[c].universe, channels[c].address))
    return (ShowChannels(tuple(channels[c] for c in order), tuple(built[c] for c in order)),
            problems, warnings)


def _unknown_track(name: str, raw: dict, rig: Rig, file: str) -> str:
    known = list(rig.joint_names) + list(raw)
    near = difflib.get_close_matches(name, known, n=1)
    hint = (f"; did you mean {near[0]!r}?" if near else
            f" (joints: {', '.join(rig.joint_names)}; channels: {', '.join(raw)})")
    return f"{file}: tracks.{name}: no joint of rig {rig.name} nor channel named {name!r}{hint}"


def _range_text(channel: Channel) -> str:
    if channel.unit:
        return "0..1 (`range: unit`)"
    bits = "an 8-bit" if channel.width == 1 else "a 16-bit"
    return f"0..{channel.full_scale} ({bits} DMX value; `range: unit` takes 0..1)"


def _channel_problems(channel: Channel, rig: Rig) -> list[str]:
    problems = []
    last = channel.address + channel.width - 1
    if last > SLOTS:
        problems.append(f"{channel.where}.address: {channel.address} with width {channel.width} runs to slot "
                        f"{last}; a universe has slots 1..{SLOTS}, so the address must be at most "
                        f"{SLOTS - channel.width + 1}")
    if not 0 <= channel.on_stop <= channel.top:
        problems.append(f"{channel.where}.on_stop: {channel.on_stop:g} is outside the channel's range "
                        f"{_range_text(channel)}")
    if channel.name in rig.joint_names:
        problems.append(f"{channel.where}: {channel.name!r} is also a joint of rig {rig.name}, so its track "
                        "would drive both; name the channel apart (e.g. "
                        f"{channel.name}_led)")
    return problems


def _overlap_problems(channels: list[Channel]) -> list[str]:
    problems, owner = [], {}
    for channel in channels:
        for slot in channel.slots:
            other = owner.setdefault((channel.universe, slot), channel)
            if other is not channel:
                problems.append(f"{channel.where}.address: slot {slot} of universe {channel.universe} is already "
                                f"{other.name}'s (address {other.address}, width {other.width}); one channel a slot")
                break
    return problems


def _channel_track(channel: Channel, spec, prefix: str, file: str, indices) -> tuple[Track | None, list[str]]:
    """A channel's `TrackSpec` as a Track in the channel's units, or None with its problems."""
    if spec.from_audio is not None:
        return None, [f"{file}: {prefix}.from_audio: makes joint tracks only; give {channel.name} `keys`"]
    keys, problems = resolve_keys(spec.keys, indices, f"{prefix}.keys", file)
    for k in keys:
        if k.handle_in is not None or k.handle_out is not None:
            problems.append(f"{file}: {k.where}: bezier handles (`in`/`out`) shape joint motion; a channel's key "
                            "takes `interp` or `ease`")
        if not (0 <= k.deg <= channel.top) or not math.isfinite(k.deg):
            problems.append(f"{file}: {k.where}: {k.deg:g} is outside {channel.name}'s range {_range_text(channel)}")
    if problems or not keys:
        return None, problems
    return _track(keys, spec.interp), []


def _track(keys, default: str) -> Track:
    """Keys (value in `.deg`, sorted, checked) as a Track; an ease is a bezier segment with the preset's handles."""
    n = len(keys)
    times = np.array([k.t for k in keys], dtype=float)
    values = np.array([k.deg for k in keys], dtype=float)
    interp = np.array([_INTERP[k.interp or ("bezier" if k.ease else default)] for k in keys])
    h_in = np.full((n, 2), np.nan)
    h_out = np.full((n, 2), np.nan)
    for k in range(n - 1):
        if keys[k].ease is not None:
            h_out[k], h_in[k + 1] = ease_handles(keys[k].ease, times[k], values[k], times[k + 1], values[k + 1])
    return Track(times=times, values=values, interp=interp, handle_in=h_in, handle_out=h_out)
