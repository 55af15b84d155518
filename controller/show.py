"""Shows: keyframed joint tracks in a YAML file, checked against a rig, sampled in radians.

Form: DESIGN.md's "Show" section. A `Show` holds one `interpolate.Track` per rig joint (None for
a joint the show leaves alone, which holds its rest angle 0) in radians and seconds;
`Show.sample(times (T,)) -> (T, J)` is vectorized over times.

Key forms: ``[t_s, deg]``, ``[t_s, deg, interp]``, ``[t_s, hold]`` or a mapping ``{t | dt, deg | ddeg | hold,
interp, ease, in, out}`` (holds and relative keys: `controller.show_moves`).
A key's interp governs the segment from it to the next key; ``ease: in | out | in_out`` is a bezier
preset; explicit ``in``/``out`` handles ``[dt_s, ddeg]`` make their segment bezier. Keyframes put a
key on every track their pose names. ``audio: {file, offset_s, gain_db}`` names the show's soundtrack
(`ShowAudio`: a path and its place on the show's timeline; `controller.audio` decodes and plays it).
A track may be ``{from_audio: {threshold_db, ...}}`` instead of keys: checked here, made from the sound by
the `generate` that `load_show`'s caller passes (the core does not import `controller.audio`).
``moves:`` and ``cues:`` place reusable moves (`controller.show_moves`: speed, scale, mirror, which key wins);
what the loader accepts but an author should know (a cue over a track's keys, a pose keyframe landing between
keys) is in `Show.warnings`, which `check` prints.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from kinematics import ConfigError, Rig, load_rig
from kinematics.config import pydantic_problems, read_yaml

from controller.bezier import ease_handles
from controller.interpolate import Interp, Track, sample
from controller.show_channels import ShowChannels, build_channels
from controller.show_moves import Key as _Key
from controller.show_moves import cue_wins, expand_cues, joint_lookup, pose_between, resolve_keys

InterpName = Literal["step", "linear", "cubic", "bezier", "min_jerk"]
EaseName = Literal["in", "out", "in_out"]
INTERP = {"step": Interp.STEP, "linear": Interp.LINEAR, "cubic": Interp.CUBIC,
          "bezier": Interp.BEZIER, "min_jerk": Interp.MIN_JERK}


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True, populate_by_name=True)


class KeySpec(_Spec):
    t: float | None = Field(default=None, ge=0)
    dt: float | None = Field(default=None, gt=0)  # seconds after the previous key
    deg: float | None = None
    ddeg: float | None = None  # degrees from the previous key
    hold: bool = False  # the previous key's angle
    interp: InterpName | None = None
    ease: EaseName | None = None
    handle_in: tuple[float, float] | None = Field(default=None, alias="in")
    handle_out: tuple[float, float] | None = Field(default=None, alias="out")

    @model_validator(mode="before")
    @classmethod
    def _short_form(cls, data):
        if isinstance(data, (list, tuple)):
            if len(data) not in (2, 3):
                raise ValueError(f"a key is [t_s, deg] or [t_s, deg, interp], got {len(data)} items (or "
                                 "[t_s, hold])")
            if data[1] == "hold":
                return dict(zip(("t", "hold", "interp"), (data[0], True, *data[2:])))
            return dict(zip(("t", "deg", "interp"), data))
        if isinstance(data, dict) and not {"deg", "ddeg"} & data.keys():  # a DMX channel's key: value, dvalue
            return {{"value": "deg", "dvalue": "ddeg"}.get(k, k): v for k, v in data.items()}
        return data

    @model_validator(mode="after")
    def _one_time_one_angle(self):
        if (self.t is None) == (self.dt is None):
            raise ValueError("give `t` (show seconds) or `dt` (seconds after the previous key), one of them")
        if (self.deg is not None) + (self.ddeg is not None) + self.hold != 1:
            raise ValueError("give one of `deg`, `ddeg` (degrees from the previous key) or `hold: true` (the "
                             "previous key's angle)")
        return self

    @model_validator(mode="after")
    def _ease_is_bezier(self):
        if self.ease is not None and self.interp not in (None, "bezier"):
            raise ValueError(f"ease: {self.ease} is a bezier preset; it cannot go with interp: {self.interp}")
        return self


class FromAudioSpec(_Spec):
    """``tracks: {jaw: {from_audio: {...}}}``: the track is made from the show's sound each time the show is
    loaded (`controller.audio.jaw`, wired in by the CLI). Each field left out takes `puppetrig jaw`'s default;
    levels are the file's own dBFS, before `audio.gain_db`."""

    threshold_db: float | None = Field(default=None, gt=-120, lt=0)
    attack_ms: float | None = Field(default=None, ge=0, le=2000)
    release_ms: float | None = Field(default=None, ge=0, le=5000)
    open: float | None = Field(default=None, gt=0, le=1)
    lead_ms: float | None = Field(default=None, ge=0, le=1000)
    tolerance_deg: float | None = Field(default=None, gt=0, le=10)
    full_db: float | None = Field(default=None, gt=-120, le=0)
    band_hz: tuple[float, float] | None = None  # (low, high) Hz; checked where the track is made


class TrackSpec(_Spec):
    interp: InterpName = "cubic"
    keys: list[KeySpec] = Field(default_factory=list)
    from_audio: FromAudioSpec | None = None

    @model_validator(mode="after")
    def _keys_or_sound(self):
        if self.from_audio is not None and self.keys:
            raise ValueError("give `keys` or `from_audio` (the track made from the show's sound), not both")
        return self


class KeyframeSpec(_Spec):
    t: float = Field(ge=0)
    pose: str
    interp: InterpName | None = None
    ease: EaseName | None = None


class CueSpec(_Spec):
    t: float = Field(ge=0)
    move: str = Field(min_length=1)
    speed: float = Field(default=1.0, gt=0)  # time scale: 2 plays the move twice as fast
    scale: float = 1.0  # angle scale
    mirror: bool | dict[str, str] = False  # true: swap `_l`/`_r` joints; {a: b} or {a: -b}: these pairs


class AudioSpec(_Spec):
    file: str = Field(min_length=1)
    offset_s: float = 0.0  # show time at which the file's first sample plays; negative trims the start
    gain_db: float = Field(default=0.0, ge=-60, le=20)  # past +20 dB a voice line only clips


class ShowSpec(_Spec):
    name: str = Field(min_length=1)
    rig: str | None = None
    loop: bool = False
    audio: AudioSpec | None = None
    poses: dict[str, dict[str, float]] = Field(default_factory=dict)
    tracks: dict[str, TrackSpec] = Field(default_factory=dict)
    keyframes: list[KeyframeSpec] = Field(default_factory=list)
    moves: dict[str, dict[str, list[KeySpec]]] = Field(default_factory=dict)
    cues: list[CueSpec] = Field(default_factory=list)
    channels: dict[str, Any] = Field(default_factory=dict)  # DMX channels: checked by controller.show_channels


@dataclass(frozen=True)
class ShowAudio:
    """A show's soundtrack as written: the file (resolved against the show's folder), where its first sample
    plays in show time, its gain. `where` names the field for messages ("wave.yaml: audio.file"). Decoding is
    `controller.audio.soundtrack`'s (the show itself stays free of sound libraries)."""

    path: Path
    offset_s: float = 0.0
    gain_db: float = 0.0
    where: str = "audio.file"


@dataclass(frozen=True)
class GeneratedTrack:
    """A track the show asks to be made from its sound: joint index `joint`, the `from_audio` fields written
    (`options`, without the ones left out) and `where` ("talk.yaml: tracks.jaw.from_audio") for messages."""

    joint: int
    name: str
    options: dict
    where: str


@dataclass(frozen=True, eq=False)
class Show:
    """A checked show. `tracks[j]` is joint j's Track (radians) or None; `poses` are (J,) radians, NaN = not set."""

    name: str
    path: Path
    rig: Rig
    loop: bool
    tracks: tuple[Track | None, ...]
    poses: dict[str, np.ndarray] = field(repr=False)
    duration: float = 0.0
    audio: ShowAudio | None = None
    generated: tuple[GeneratedTrack, ...] = ()  # made by `load_show(generate=...)`; their tracks[j] are then set
    warnings: tuple[str, ...] = ()  # one line each, "file: field: ..."; the show plays, `check` tells them
    channels: ShowChannels | None = None  # DMX channels and their tracks (`controller.show_channels`)

    def sample(self, times) -> np.ndarray:
        """Joint angles (T, J) radians at show times (T,) seconds; wraps when the show loops."""
        t = np.atleast_1d(np.asarray(times, dtype=float))
        if self.loop and self.duration > 0:
            t = np.mod(t, self.duration)
        out = np.zeros(t.shape + (self.rig.n_joints,))
        for j, track in enumerate(self.tracks):
            if track is not None:
                out[..., j] = sample(track, t)
        return out

    @property
    def start_pose(self) -> np.ndarray:
        """The show's first frame (J,), where the soft start takes the puppet."""
        return self.sample([0.0])[0]


def load_show(path: str | Path, rig_path: str | Path | None = None, rig: Rig | None = None,
              generate=None) -> Show:
    """Read and check a show. `rig_path` (the CLI's --rig) or `rig` override the show's `rig:`.

    generate : ``(Show) -> Show``, what makes the tracks a show asks for with ``from_audio`` (`Show.generated`;
      the core cannot import the sound code, so the caller hands it in: `controller.cli.shows.load_show_for_cli`).
      Without it such a show is refused (one line naming the track): a jaw left silent would be a wrong show.

    Raises `ConfigError` with every problem of the file at once: the schema's (a NaN, a misspelled key), then
    what the checks against the rig find in the rest (an unknown joint, a key outside its range).
    """
    path = Path(path)
    data, problems = read_yaml(path)  # a key written twice is told beside the rest
    if data is None:
        raise ConfigError(problems + [f"{path.name}: (top level): the file is empty; a show is a mapping with "
                                      "`name`, `rig` and `tracks`"])
    if not isinstance(data, dict):
        raise ConfigError(problems + [f"{path.name}: (top level): a show is a mapping with `name`, `rig` and "
                                      "`tracks`"])
    kept = _Kept()
    try:
        spec = ShowSpec.model_validate(data)
    except ValidationError as exc:
        problems += pydantic_problems(path.name, exc, ShowSpec)
        spec = _valid_part(data, exc, path, kept, rig_known=rig is not None or rig_path is not None)
        if spec is None:
            raise ConfigError(problems) from None
    try:
        if rig is None:
            rig = load_rig(_rig_path(spec, path, rig_path))
        show = _build(spec, path, rig, kept)
    except ConfigError as exc:
        raise ConfigError(problems + exc.problems) from None
    if problems:
        raise ConfigError(problems)
    if show.generated and generate is None:
        raise ConfigError([f"{show.generated[0].where}: this command plays keyed tracks only; write the keys "
                           f"with `puppetrig jaw AUDIO --into {path.name} --out SHOW.yaml`"])
    return generate(show) if show.generated else show


@dataclass
class _Kept:
    """Original positions of the keys and keyframes that `_valid_part` kept, so messages name them as written."""

    keys: dict[str, list[int]] = field(default_factory=dict)  # track name -> index in the file of each kept key
    keyframes: list[int] | None = None
    cues: list[int] | None = None  # a cue of a move the schema refused is left out with it

    def key_index(self, track: str, n: int):
        return self.keys.get(track, range(n))

    def keyframe_index(self, n: int):
        return self.keyframes if self.keyframes is not None else range(n)

    def cue_index(self, n: int):
        return self.cues if self.cues is not None else range(n)


def _valid_part(data: dict, exc: ValidationError, path: Path, kept: _Kept, rig_known: bool) -> ShowSpec | None:
    """The part of a show the schema accepts, for the checks against the rig; None where nothing sound is left.

    Each refused piece (told already) is left out at the smallest grain that keeps the rest: a key, a keyframe,
    a pose entry, a track's field (a bad track is kept empty, so its joint name is still checked), a top-level
    field. The positions of the keys and keyframes kept go into `kept`.
    """
    tracks = dict(data.get("tracks") or {}) if isinstance(data.get("tracks"), dict) else {}
    poses = dict(data.get("poses") or {}) if isinstance(data.get("poses"), dict) else {}
    keyframes = list(data.get("keyframes") or []) if isinstance(data.get("keyframes"), list) else []
    moves = dict(data.get("moves") or {}) if isinstance(data.get("moves"), dict) else {}
    cues = list(data.get("cues") or []) if isinstance(data.get("cues"), list) else []
    top = {k: v for k, v in data.items() if k in ShowSpec.model_fields}
    drop_keys: dict[str, set[int]] = {}
    drop_keyframes: set[int] = set()
    drop_cues: set[int] = set()
    for err in exc.errors(include_url=False):
        loc = tuple(err["loc"])
        head = loc[0] if loc else None
        if head == "tracks" and len(loc) >= 2 and loc[1] in tracks:
            track = tracks[loc[1]] if isinstance(tracks[loc[1]], dict) else {}
            if len(loc) >= 4 and loc[2] == "keys" and isinstance(loc[3], int):
                drop_keys.setdefault(loc[1], set()).add(loc[3])
            elif len(loc) >= 3:
                track = {k: v for k, v in track.items() if k != loc[2]}
            tracks[loc[1]] = track
        elif head == "poses" and len(loc) >= 2 and loc[1] in poses:
            pose = poses[loc[1]] if isinstance(poses[loc[1]], dict) else {}
            poses[loc[1]] = {k: v for k, v in pose.items() if len(loc) < 3 or k != loc[2]}
        elif head == "keyframes" and len(loc) >= 2 and isinstance(loc[1], int):
            drop_keyframes.add(loc[1])
        elif head == "cues" and len(loc) >= 2 and isinstance(loc[1], int):
            drop_cues.add(loc[1])
        elif head == "moves" and len(loc) >= 2 and loc[1] in moves:
            moves.pop(loc[1])
            drop_cues.update(i for i, c in enumerate(cues) if isinstance(c, dict) and c.get("move") == loc[1])
        elif head == "rig" and not rig_known:
            return None  # no rig to check the rest against
        elif head is not None:  # a top-level field (a whole `tracks` that is no mapping is empty already)
            top.pop(head, None)
    for name, bad in drop_keys.items():
        keys = tracks[name].get("keys") if isinstance(tracks[name].get("keys"), list) else []
        kept.keys[name] = [i for i in range(len(keys)) if i not in bad]
        tracks[name] = {**tracks[name], "keys": [keys[i] for i in kept.keys[name]]}
    kept.keyframes = [i for i in range(len(keyframes)) if i not in drop_keyframes]
    kept.cues = [i for i in range(len(cues)) if i not in drop_cues]
    top.update(tracks=tracks, poses=poses, keyframes=[keyframes[i] for i in kept.keyframes], moves=moves,
               cues=[cues[i] for i in kept.cues])
    top.setdefault("name", path.stem)
    try:
        return ShowSpec.model_validate(top)
    except ValidationError:  # what was left out left something else unsound: the schema's lines must do
        return None


def _rig_path(spec: ShowSpec, path: Path, override) -> Path:
    if override is not None:
        return Path(override)
    if spec.rig is None:
        raise ConfigError([f"{path.name}: rig: missing; give `rig: ../rigs/<name>.yaml` or --rig"])
    return (path.parent / spec.rig).resolve()


# --- keys: gathered from tracks and keyframes, then checked ---------------------------

def _range_problem(rig: Rig, j: int, deg: float, where: str, file: str) -> list[str]:
    joint = rig.joints[j]
    lo, hi = math.degrees(joint.lower), math.degrees(joint.upper)
    # Half a micro-degree of slack: a key written at the range end must pass after deg->rad->deg.
    if lo - 5e-7 <= deg <= hi + 5e-7:
        return []
    by = lo - deg if deg < lo else deg - hi
    return [f"{file}: {where}: {deg:g} deg is outside {joint.name}'s range {lo:g}..{hi:g} by {by:.3g} deg"]


def _build(spec: ShowSpec, path: Path, rig: Rig, kept: _Kept) -> Show:
    file = path.name
    problems: list[str] = []
    poses = _build_poses(spec, rig, file, problems)
    keys: dict[int, list[_Key]] = {}
    defaults: dict[int, str] = {}
    generated: list[GeneratedTrack] = []
    warnings: list[str] = []
    cued, bad = expand_cues(spec, rig, file, kept.cue_index(len(spec.cues)))
    problems += bad
    for name, track in spec.tracks.items():
        if name in spec.channels or (spec.channels and name not in rig.joint_names):
            continue  # a DMX channel's track, or (in a show with channels) an unknown name: build_channels
        j, bad = joint_lookup(rig, name, f"tracks.{name}", file)
        problems += bad
        if j is None:
            continue
        if track.from_audio is not None:
            generated.append(GeneratedTrack(j, name, track.from_audio.model_dump(exclude_none=True),
                                            f"{file}: tracks.{name}.from_audio"))
            if spec.audio is None:
                problems.append(f"{file}: tracks.{name}.from_audio: makes the track from the show's sound; give "
                                "the show `audio: {file: voice.wav}`")
        defaults[j] = track.interp
        own, bad = resolve_keys(track.keys, kept.key_index(name, len(track.keys)), f"tracks.{name}.keys", file)
        problems += bad
        keys[j], shadowed = cue_wins(own, cued.get(j, []), name, file)
        warnings += shadowed
    for j, js_cued in cued.items():
        keys.setdefault(j, []).extend(k for c in js_cued for k in c.keys)
    _add_keyframes(spec, rig, keys, poses, file, problems, kept)
    channels, bad, notes = build_channels(spec.channels, spec.tracks, rig, file, kept.key_index)
    problems, warnings = problems + bad, warnings + notes
    for g in generated:
        if keys.get(g.joint):
            by = "keyframes" if any(k.pose for k in keys[g.joint]) else "cues"
            problems.append(f"{g.where}: {by} also set {g.name}; take it out of their "
                            f"{'poses' if by == 'keyframes' else 'moves'} (its track is made from the sound)")
    tracks: list[Track | None] = [None] * rig.n_joints
    for j, js_keys in keys.items():
        if not js_keys:
            continue
        js_keys.sort(key=lambda k: k.t)
        problems += _clash_problems(js_keys, file)
        warnings += pose_between(js_keys, rig.joint_names[j], file)
        for k in js_keys:
            problems += _range_problem(rig, j, k.deg, k.where, file)
        problems += _handle_problems(js_keys, file)
        if not problems:
            tracks[j] = _track(js_keys, defaults.get(j, "cubic"))
    audio = _audio(spec, path, problems)
    if problems:
        raise ConfigError(problems)
    duration = max([float(t.times[-1]) for t in tracks if t is not None] + [channels.duration if channels else 0.0])
    return Show(name=spec.name, path=path, rig=rig, loop=spec.loop, tracks=tuple(tracks),
                poses=poses, duration=duration, audio=audio, generated=tuple(generated),
                warnings=tuple(warnings), channels=channels)


def _audio(spec: ShowSpec, path: Path, problems: list[str]) -> ShowAudio | None:
    """The soundtrack's path, checked as far as is cheap here (the file is there); its samples are checked
    where they are decoded."""
    if spec.audio is None:
        return None
    where = f"{path.name}: audio.file"
    file = path.parent / spec.audio.file
    if not file.exists():
        problems.append(f"{where}: {file}: no such file (the path is relative to the show's folder)")
    elif file.is_dir():
        problems.append(f"{where}: {file}: is a folder, not a sound file")
    return ShowAudio(path=file, offset_s=spec.audio.offset_s, gain_db=spec.audio.gain_db, where=where)


def _build_poses(spec: ShowSpec, rig: Rig, file: str, problems: list[str]) -> dict[str, np.ndarray]:
    poses = {}
    for pose, joints in spec.poses.items():
        angles = np.full(rig.n_joints, np.nan)
        for name, deg in joints.items():
            j, bad = joint_lookup(rig, name, f"poses.{pose}.{name}", file)
            problems += bad
            if j is not None:
                problems += _range_problem(rig, j, deg, f"poses.{pose}.{name}", file)
                angles[j] = math.radians(deg)
        angles.flags.writeable = False
        poses[pose] = angles
    return poses


def _add_keyframes(spec, rig, keys, poses, file, problems, kept: _Kept) -> None:
    for i, kf in zip(kept.keyframe_index(len(spec.keyframes)), spec.keyframes):
        where = f"keyframes[{i}].pose"
        if kf.pose not in poses:
            near = difflib.get_close_matches(kf.pose, list(poses), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else f" (poses: {', '.join(poses) or 'none'})"
            problems.append(f"{file}: {where}: no pose named {kf.pose!r}{hint}")
            continue
        for j in np.flatnonzero(~np.isnan(poses[kf.pose])):
            deg = spec.poses[kf.pose][rig.joint_names[j]]
            keys.setdefault(int(j), []).append(
                _Key(kf.t, deg, kf.interp, kf.ease, None, None, f"keyframes[{i}] ({kf.pose}.{rig.joint_names[j]})",
                     pose=kf.pose))


def _clash_problems(keys: list[_Key], file: str) -> list[str]:
    return [f"{file}: {b.where}: a key at t {b.t:g} s is already set by {a.where}"
            for a, b in zip(keys, keys[1:]) if b.t == a.t and "keyframes" in a.where + b.where]


def _handle_problems(keys: list[_Key], file: str) -> list[str]:
    problems = []
    for k, key in enumerate(keys):
        if key.handle_out is not None and k + 1 < len(keys):
            room = keys[k + 1].t - key.t
            if not 0 <= key.handle_out[0] <= room:
                problems.append(f"{file}: {key.where}.out: handle time {key.handle_out[0]:g} s must lie in "
                                f"0..{room:g} s (it may not run backwards or past the next key)")
        if key.handle_in is not None and k > 0:
            room = key.t - keys[k - 1].t
            if not -room <= key.handle_in[0] <= 0:
                problems.append(f"{file}: {key.where}.in: handle time {key.handle_in[0]:g} s must lie in "
                                f"-{room:g}..0 s (it may not run forwards or past the previous key)")
            prev = keys[k - 1]
            if prev.interp not in (None, "bezier"):
                problems.append(f"{file}: {key.where}.in: the segment into this key is {prev.interp} "
                                f"({prev.where}); handles shape bezier segments only")
    return problems


def _segment_interp(key: _Key, nxt: _Key | None, default: str) -> str:
    if key.interp is not None:
        return key.interp
    if key.ease is not None or key.handle_out is not None or (nxt is not None and nxt.handle_in is not None):
        return "bezier"
    return default


def _track(keys: list[_Key], default: str) -> Track:
    n = len(keys)
    times = np.array([k.t for k in keys])
    values = np.radians([k.deg for k in keys])
    interp = np.empty(n, dtype=int)
    h_in = np.full((n, 2), np.nan)
    h_out = np.full((n, 2), np.nan)
    for k, key in enumerate(keys):
        nxt = keys[k + 1] if k + 1 < n else None
        interp[k] = INTERP[_segment_interp(key, nxt, default)]
        if key.ease is not None and nxt is not None:
            out, into = ease_handles(key.ease, times[k], values[k], times[k + 1], values[k + 1])
            h_out[k] = out
            h_in[k + 1] = into
    for k, key in enumerate(keys):  # explicit handles win over an ease preset's same side
        if key.handle_out is not None:
            h_out[k] = (key.handle_out[0], math.radians(key.handle_out[1]))
        if key.handle_in is not None:
            h_in[k] = (key.handle_in[0], math.radians(key.handle_in[1]))
    return Track(times=times, values=values, interp=interp, handle_in=h_in, handle_out=h_out)
