"""The desk timeline's show: every joint's keys in show time, edited key by key, with undo, saved in place.

Data form: per joint index j, ``written[j]``: the keys of ``tracks.JOINT.keys`` in file order, resolved to absolute
time (s) and angle (degrees) as `controller.show_moves.resolve_keys` does (holds and relative keys made absolute);
``extra[j]``: the keys cues and pose keyframes put there (read only); ``spans[j]``: the cues' spans, inside which a
cue wins over the track's own keys (those are kept in `written` but not shown or played). The keys the timeline
shows and plays, `visible(j)`, are the written ones outside the spans plus the extra ones, sorted by time.

Rules of an edit, the same for every kind (move, value, interp, insert, delete, nudge):
- only keys of plain tracks are edited; a key a cue or a pose keyframe put there is refused with a line naming
  the cue (edit its move) or the keyframe (edit its pose), as is a track made from the sound (``from_audio``);
- an edit moves only the selected key: a relative key (``dt`` / ``ddeg``) after it is rewritten relative to its
  new neighbour so it stays where it was, and a hold whose previous angle changed becomes ``deg:`` at its angle;
- a key keeps its neighbours in time (it may not pass them), its joint's range, its handles' room, and stays out
  of cue spans and off keyframe times; an edit that would break one is refused and changes nothing;
- times are written to `TIME_DECIMALS` places, degrees to `DEG_DECIMALS` (teach's file precision).

Each edit changes the model and the file's text (`controller.live.show_file.ShowText`) side by side; `save`
writes the text only when the loader, reading it back, gives the show the timeline holds (sampled, 1e-9 rad).
Undo and redo step through up to `UNDO_STEPS` states, each the text and the keys together.
"""

from __future__ import annotations

import copy
import math
import os
import shutil
import tempfile
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import yaml

from kinematics import ConfigError, Rig
from kinematics.files import write_atomic

from controller.calibration.rig_text import backup_path
from controller.live.show_file import ShowText, number_text
from controller.live.teach import DEG_DECIMALS, TIME_DECIMALS  # the file's precision: teach writes keys so too
from controller.show import Show, ShowSpec, _handle_problems, _track
from controller.show_moves import Key, expand_cues, resolve_keys

UNDO_STEPS = 200
MATCH_RAD = 1e-9  # loaded back "equal": far below a servo tick (0.0015 rad) and above float noise
#: What the interp menu offers: a label -> (interp, ease) written on the key; None leaves the field out.
INTERP_CHOICES = {"track default": (None, None), "step": ("step", None), "linear": ("linear", None),
                  "cubic": ("cubic", None), "bezier": ("bezier", None), "min_jerk": ("min_jerk", None),
                  "ease in": (None, "in"), "ease out": (None, "out"), "ease in_out": (None, "in_out")}


@dataclass
class TKey:
    """One key on the timeline: show time (s), degrees, its own interp / ease / handles, where it comes from."""

    t: float
    deg: float
    interp: str | None = None
    ease: str | None = None
    handle_in: tuple[float, float] | None = None
    handle_out: tuple[float, float] | None = None
    origin: str = ""  # "tracks.jaw.keys[2]", "cues[3] (blink.lids, key 1)", "keyframes[0] (up.elbow)"
    written: int | None = None  # its index in tracks.JOINT.keys; None: read only

    @property
    def choice(self) -> str:
        return next((label for label, pair in INTERP_CHOICES.items() if pair == (self.interp, self.ease)),
                    self.interp or "track default")


class Timeline:
    """The show of one file as the desk edits it. `loaded` is the show as the loader read it at open."""

    def __init__(self, text: str, path: Path, loaded: Show):
        self.path, self.rig, self.loaded = Path(path), loaded.rig, loaded
        self.file = self.path.name
        self.doc = ShowText(text, self.file)
        self.saved_text = text
        self._build(ShowSpec.model_validate(yaml.safe_load(text)))
        self._undo: list[tuple] = []
        self._redo: list[tuple] = []
        differs = compare_shows(self.show(), loaded)
        if differs:  # the timeline must show what plays; if it cannot, it must not edit
            raise ConfigError([f"{self.file}: the timeline cannot follow this show ({differs}); edit it in the file"])

    @classmethod
    def open(cls, path, rig: Rig, load) -> Timeline:
        path = Path(path)
        return cls(path.read_text(encoding="utf-8"), path, load(path, rig=rig))

    def _build(self, spec: ShowSpec) -> None:
        rig, file = self.rig, self.file
        self.written: dict[int, list[TKey]] = {}
        self.extra: dict[int, list[TKey]] = {}
        self.spans: dict[int, list[tuple[float, float, str]]] = {}
        self.defaults: dict[int, str] = {}
        self.generated: dict[int, object] = {}
        for name, track in spec.tracks.items():
            if name not in rig.joint_names:  # a DMX channel's track (`controller.show_channels`): not the timeline's
                continue
            j = rig.joint_index(name)
            self.defaults[j] = track.interp
            if track.from_audio is not None:
                self.generated[j] = self.loaded.tracks[j]
                continue
            keys, _ = resolve_keys(track.keys, range(len(track.keys)), f"tracks.{name}.keys", file)
            self.written[j] = [_tkey(k, written=i) for i, k in enumerate(keys)]
        cued, _ = expand_cues(spec, rig, file, range(len(spec.cues)))
        for j, cues in cued.items():
            self.spans[j] = [(*c.span, f"cues[{c.cue}] ({c.move})") for c in cues]
            self.extra.setdefault(j, []).extend(_tkey(k) for c in cues for k in c.keys)
        for i, kf in enumerate(spec.keyframes):
            for joint, deg in spec.poses.get(kf.pose, {}).items():
                self.extra.setdefault(rig.joint_index(joint), []).append(
                    TKey(kf.t, deg, kf.interp, kf.ease, origin=f"keyframes[{i}] ({kf.pose}.{joint})"))

    # --- reading -------------------------------------------------------------------------------------
    def keyed_joints(self) -> list[int]:
        return sorted(set(self.written) | set(self.extra) | set(self.generated))

    def visible(self, j: int) -> list[TKey]:
        """Joint j's keys as the show plays them, sorted by time."""
        own = [k for k in self.written.get(j, []) if self._cue_over(j, k.t) is None]
        return sorted(own + self.extra.get(j, []), key=lambda k: k.t)

    def show(self) -> Show:
        """The show the timeline holds, built from its keys the way the loader builds a track."""
        tracks = list(self.loaded.tracks)
        for j in range(self.rig.n_joints):
            if j in self.generated:
                continue
            keys = [_key(k) for k in self.visible(j)]
            tracks[j] = _track(keys, self.defaults.get(j, "cubic")) if keys else None
        channels = getattr(self.loaded, "channels", None)  # they play on, unedited, and count in the length
        duration = max([float(t.times[-1]) for t in tracks if t is not None] + [channels.duration if channels else 0.0])
        return replace(self.loaded, tracks=tuple(tracks), duration=duration)

    @property
    def dirty(self) -> bool:
        return self.doc.text != self.saved_text

    @property
    def can_undo(self) -> int:
        return len(self._undo)

    @property
    def can_redo(self) -> int:
        return len(self._redo)

    def nearest(self, j: int, t: float) -> int:
        keys = self.visible(j)
        if not keys:
            raise ValueError(f"{self.rig.joint_names[j]} has no keys")
        return int(np.argmin([abs(k.t - t) for k in keys]))

    # --- edits ---------------------------------------------------------------------------------------
    def set_key(self, j: int, index: int, t: float | None = None, deg: float | None = None,
                choice: str | None = None) -> str:
        """Key `index` of joint j (in `visible` order) to time t, angle deg and interp `choice` (None: keep)."""
        def edit():
            key = self._editable(j, index)
            new = replace(key, t=key.t if t is None else _round_t(t), deg=key.deg if deg is None else _round_deg(deg))
            if choice is not None:
                if choice not in INTERP_CHOICES:
                    raise ValueError(f"interp: {choice!r}; choose one of {', '.join(INTERP_CHOICES)}")
                new.interp, new.ease = INTERP_CHOICES[choice]
            self.written[j][key.written] = new
            self._rewrite(j, key.written)
            self._rewrite_dependent(j, key.written + 1)
            return new
        new = self._edit(j, edit)
        return f"{self.rig.joint_names[j]} key at {new.t:g} s, {new.deg:g}°, {new.choice}"

    def nudge(self, j: int, index: int, dt: float = 0.0, ddeg: float = 0.0) -> str:
        key = self.visible(j)[index]
        return self.set_key(j, index, t=key.t + dt, deg=key.deg + ddeg)

    def delete_key(self, j: int, index: int) -> str:
        def edit():
            key = self._editable(j, index)
            w = key.written
            self.doc.delete_key(self.rig.joint_names[j], w)
            del self.written[j][w]
            self._renumber(j)
            self._rewrite_dependent(j, w)
            return key
        key = self._edit(j, edit)
        return f"deleted {self.rig.joint_names[j]}'s key at {key.t:g} s"

    def insert_key(self, joints: list[int], t: float, degs: list[float]) -> str:
        """New keys at time t, one per joint (a plain ``[t, deg]`` on its track, made if it has none): one undo step."""
        t = _round_t(t)

        def edit():
            for j, deg in zip(joints, degs):
                self._insert_one(j, t, _round_deg(deg))
        self._edit(joints, edit)
        return f"key at {t:g} s on {', '.join(self.rig.joint_names[j] for j in joints)}"

    def _insert_one(self, j: int, t: float, deg: float) -> None:
        name = self.rig.joint_names[j]
        if j in self.generated:
            raise ValueError(f"{self.file}: tracks.{name}: is made from the show's sound (from_audio); it has no keys "
                             "to edit")
        clash = next((k for k in self.visible(j) + self.written.get(j, []) if abs(k.t - t) < 0.5e-6), None)
        if clash is not None:
            raise ValueError(f"{name} has a key at {t:g} s already ({clash.origin}): select it and edit it")
        cue = self._cue_over(j, t)
        if cue is not None:
            raise ValueError(f"{name}: {t:g} s lies inside {cue}, which wins there; pick a time outside it")
        keys = self.written.setdefault(j, [])
        p = sum(k.t < t for k in keys)
        self.doc.insert_key(name, p, f"[{number_text(t, TIME_DECIMALS)}, {number_text(deg, DEG_DECIMALS)}]")
        keys.insert(p, TKey(t, deg))
        self._renumber(j)
        self._rewrite_dependent(j, p + 1)

    def undo(self) -> str:
        if not self._undo:
            raise ValueError("nothing to undo")
        self._redo.append(self._snapshot())
        self._restore(self._undo.pop())
        return f"undone ({len(self._undo)} more to undo)"

    def redo(self) -> str:
        if not self._redo:
            raise ValueError("nothing to redo")
        self._undo.append(self._snapshot())
        self._restore(self._redo.pop())
        return f"redone ({len(self._redo)} more to redo)"

    # --- saving --------------------------------------------------------------------------------------
    def save(self, load, path: Path | None = None) -> Show:
        """Write the text to the file atomically (the previous file kept as FILE.bak) when the loader, reading it
        back, gives the show the timeline holds; else raise `ConfigError` (one line) and write nothing."""
        path = Path(path or self.path)
        text = self.doc.text
        loaded = load_text(text, path, self.rig, load)
        differs = compare_shows(self.show(), loaded)
        if differs:
            raise ConfigError([f"{path.name}: the edited text would not load back as the timeline shows it "
                               f"({differs}); nothing saved, {path.name} is unchanged"])
        if path.exists():
            shutil.copy2(path, backup_path(path))
        write_atomic(path, text)
        self.saved_text = text
        self.loaded = load(path, rig=self.rig)  # from its own name: its messages and sound name the file
        return self.loaded

    # --- inside --------------------------------------------------------------------------------------
    def _editable(self, j: int, index: int) -> TKey:
        keys = self.visible(j)
        name = self.rig.joint_names[j]
        if not 0 <= index < len(keys):
            raise ValueError(f"{name} has keys 0..{len(keys) - 1}, not {index}")
        key = keys[index]
        if key.written is None:
            fix = "edit the pose" if key.origin.startswith("keyframes") else "edit the move it places"
            raise ValueError(f"{name}'s key at {key.t:g} s comes from {key.origin}; the timeline edits track keys "
                             f"only ({fix} in the file)")
        return key

    def _edit(self, joints, edit):
        """Run one edit; keep it (an undo step) when the keys stay sound, else restore the state before it."""
        before = self._snapshot()
        try:
            out = edit()
            for j in [joints] if isinstance(joints, int) else joints:
                self._check(j, before[1].get(j, []))
        except Exception:
            self._restore(before)
            raise
        self._undo = (self._undo + [before])[-UNDO_STEPS:]
        self._redo.clear()
        return out

    def _check(self, j: int, before: list[TKey]) -> None:
        name = self.rig.joint_names[j]
        joint = self.rig.joints[j]
        lo, hi = math.degrees(joint.lower), math.degrees(joint.upper)
        keys = self.written.get(j, [])
        for a, b in zip(keys, keys[1:]):
            if b.t <= a.t:
                raise ValueError(f"{name}: a key may not pass its neighbour (keys at {a.t:g} s and {b.t:g} s); delete "
                                 "it and insert one there instead")
        for k in keys:
            if k.t < 0:
                raise ValueError(f"{name}: {k.t:g} s is before the show starts")
            if not lo - 5e-7 <= k.deg <= hi + 5e-7:
                raise ValueError(f"{name}: {k.deg:g}° is outside its range {lo:g}..{hi:g}°")
        was = {_shape(k) for k in before}
        for k in [k for k in keys if _shape(k) not in was]:  # what this edit moved or made
            cue = self._cue_over(j, k.t)
            if cue is not None:
                raise ValueError(f"{name}: {k.t:g} s lies inside {cue}, which wins there; pick a time outside it")
            if any(abs(x.t - k.t) < 0.5e-6 for x in self.extra.get(j, [])):
                raise ValueError(f"{name}: a keyframe or cue already keys {k.t:g} s")
        problems = _handle_problems([_key(k) for k in self.visible(j)], self.file)
        if problems:
            raise ValueError(problems[0])

    def _cue_over(self, j: int, t: float) -> str | None:
        return next((label for lo, hi, label in self.spans.get(j, []) if lo <= t <= hi), None)

    def _renumber(self, j: int) -> None:
        name = self.rig.joint_names[j]
        for i, k in enumerate(self.written[j]):
            k.written, k.origin = i, f"tracks.{name}.keys[{i}]"

    def _rewrite(self, j: int, w: int) -> None:
        """Write key w of joint j's track from the model, then take its t / deg back as the file resolves them."""
        name = self.rig.joint_names[j]
        keys = self.written[j]
        key, prev = keys[w], keys[w - 1] if w > 0 else None
        fields = written_fields(self.doc.key_fields(name, w), key, prev)
        self.doc.replace_key(name, w, fields)
        key.t = prev.t + float(fields["dt"]) if "dt" in fields else float(fields["t"])
        key.deg = (prev.deg if "hold" in fields else prev.deg + float(fields["ddeg"])) if prev is not None and (
            "hold" in fields or "ddeg" in fields) else float(fields["deg"])

    def _rewrite_dependent(self, j: int, w: int) -> None:
        """Key w, when written relative to the key before it (dt, ddeg, hold): rewritten so it stays put."""
        if w < len(self.written.get(j, [])):
            fields = self.doc.key_fields(self.rig.joint_names[j], w)
            if {"dt", "ddeg", "hold"} & set(fields):
                self._rewrite(j, w)

    def _snapshot(self) -> tuple:
        return self.doc.text, copy.deepcopy(self.written), dict(self.defaults)

    def _restore(self, state: tuple) -> None:
        text, written, defaults = state
        self.doc = ShowText(text, self.file)
        self.written, self.defaults = copy.deepcopy(written), dict(defaults)


#: A key's absolute fields and their decimals, and the relative field written for each (`dt` for `t`, ...).
_DECIMALS = {"t": TIME_DECIMALS, "deg": DEG_DECIMALS}
_RELATIVE = {"dt": "t", "ddeg": "deg"}


def written_fields(old: dict[str, str], key: TKey, prev: TKey | None) -> dict[str, str]:
    """A key's fields (name -> text) rewritten for `key`'s t, deg, interp and ease; unchanged values keep their text.

    A relative field stays relative to `prev` (a key with none before it is written absolute); a hold whose previous
    angle is not the key's any more becomes ``deg``.
    """
    fields: dict[str, str] = {}
    for name, text in old.items():
        if name in _RELATIVE:
            absolute = _RELATIVE[name]
            value, decimals = getattr(key, absolute), _DECIMALS[absolute]
            if prev is None:
                fields[absolute] = number_text(value, decimals)
            else:
                fields[name] = _same_or(text, value - getattr(prev, absolute), decimals)
        elif name in _DECIMALS:
            fields[name] = _same_or(text, getattr(key, name), _DECIMALS[name])
        elif name == "hold":
            if prev is not None and prev.deg == key.deg:
                fields["hold"] = text
            else:
                fields["deg"] = number_text(key.deg, DEG_DECIMALS)
        elif name not in ("interp", "ease"):
            fields[name] = text
    if key.interp is not None:
        fields["interp"] = old["interp"] if old.get("interp") == key.interp else key.interp
    if key.ease is not None:
        fields["ease"] = key.ease
    return fields


def compare_shows(shown: Show, loaded: Show) -> str:
    """Where two shows of one rig differ when sampled (at every key, between keys and on a fine grid), or ""."""
    times = [np.linspace(0.0, max(shown.duration, loaded.duration) + 0.5, 2001)]
    for show in (shown, loaded):
        for track in show.tracks:
            if track is not None:
                times += [track.times, (track.times[1:] + track.times[:-1]) / 2]
    t = np.unique(np.concatenate(times))
    a, b = shown.sample(t), loaded.sample(t)
    gap = np.abs(a - b)
    for j in range(shown.rig.n_joints):
        if (shown.tracks[j] is None) != (loaded.tracks[j] is None):
            return f"tracks.{shown.rig.joint_names[j]} is keyed in one and not the other"
    if gap.max(initial=0.0) <= MATCH_RAD:
        return ""
    i, j = np.unravel_index(np.argmax(gap), gap.shape)
    return (f"tracks.{shown.rig.joint_names[j]} differs by {math.degrees(gap[i, j]):.3g}° at {t[i]:g} s: "
            f"{math.degrees(a[i, j]):.4g}° shown, {math.degrees(b[i, j]):.4g}° read back")


def load_text(text: str, path: Path, rig: Rig, load) -> Show:
    """`text` read by `load` as if it were `path` (a hidden file beside it: `rig:` and `audio:` resolve the same)."""
    fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
    trial = Path(name)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as out:
            out.write(text)
        return load(trial, rig=rig)
    except ConfigError as exc:
        first = exc.problems[0].replace(trial.name, path.name) if exc.problems else "it does not load"
        raise ConfigError([f"{first}; nothing saved, {path.name} is unchanged"]) from None
    finally:
        trial.unlink(missing_ok=True)


def _same_or(text: str, value: float, decimals: int) -> str:
    try:
        old = float(yaml.safe_load(text))
    except (TypeError, ValueError, yaml.YAMLError):
        old = math.nan
    return text if abs(old - value) < 0.5 * 10.0 ** -(decimals + 2) else number_text(value, decimals)


def _round_t(t: float) -> float:
    t = float(t)
    if not math.isfinite(t):
        raise ValueError(f"t: {t!r} is not a time")
    return round(t, TIME_DECIMALS) + 0.0


def _round_deg(deg: float) -> float:
    deg = float(deg)
    if not math.isfinite(deg):
        raise ValueError(f"deg: {deg!r} is not an angle")
    return round(deg, DEG_DECIMALS) + 0.0


def _shape(k: TKey) -> tuple:
    return round(k.t, TIME_DECIMALS), round(k.deg, DEG_DECIMALS), k.interp, k.ease


def _tkey(k: Key, written: int | None = None) -> TKey:
    return TKey(k.t, k.deg, k.interp, k.ease, k.handle_in, k.handle_out, k.where, written)


def _key(k: TKey) -> Key:
    return Key(k.t, k.deg, k.interp, k.ease, k.handle_in, k.handle_out, k.origin)
