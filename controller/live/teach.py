"""Teach mode: poses, keys and recorded takes captured from a hand-moved puppet, saved as a show.

Data form
---------
Captures arrive in the rig's units and order: ``angles (J,)`` radians for one instant, a take as
``t_s (N,)`` seconds (strictly increasing, usually the control rate) with ``angles (N, J)`` radians,
``J = rig.n_joints``; ``joints`` picks which joints a capture writes (names, None = all).

A :class:`TeachBook` holds the show being authored in its file form (DESIGN.md's "Show" section):
poses as ``{pose: {joint: deg}}``, tracks as ``{joint: {"interp"?, "keys": [key, ...]}}`` with each key
a mapping ``{"t", "deg", "interp"?, "ease"?, "in"?, "out"?}``, and keyframes ``{"t", "pose", ...}``.
Everything a capture writes is a key with its own ``interp: linear`` (written ``[t_s, deg, linear]``),
so the saved show plays back the straight lines between keys that :func:`thin_take` checked,
whatever the track's default interp is.

Degrees are written to :data:`DEG_DECIMALS` places and times to :data:`TIME_DECIMALS`; a take is
thinned with its tolerance less that rounding, so the show *as saved* stays within ``tol_deg`` of
every recorded sample.
"""

from __future__ import annotations

import copy
import difflib
import math
import os
import re
import shutil
import tempfile
from dataclasses import replace
from datetime import datetime
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import yaml

from kinematics import ConfigError, Rig
from kinematics.config import load_yaml
from kinematics.files import write_atomic

from controller.calibration.rig_text import backup_path
from controller.live.teach_text import text_in_place
from controller.show import Show, ShowSpec, load_show
from controller.thinning import BALANCE_MIN_SAMPLES, thin

__all__ = ["BALANCE_MIN_SAMPLES", "DEG_DECIMALS", "SAME_KEY_S", "TIME_DECIMALS", "TeachBook", "thin_take"]

#: Degrees in the file: 0.01 deg is a ninth of an XM430's 0.088 deg tick, so rounding never moves a
#: servo by a tick, and a puppeteer can still read the numbers.
DEG_DECIMALS = 2
#: Seconds in the file: 1 us keeps a 100 Hz take's times exact (0.01 s steps) and moves a key by so
#: little that even a 1000 deg/s joint shifts by 0.0005 deg.
TIME_DECIMALS = 6
#: A captured key replaces an existing one this close in time: a tenth of a 100 Hz control tick, so
#: two presses of "capture" at one show time edit one key rather than stack two.
SAME_KEY_S = 1e-3
#: The mark of a file written here; a re-save replaces the old line rather than stacking them.
HEADER = "# recorded by puppetrig teach"

#: ``FILE: tracks.JOINT`` or ``FILE: poses.POSE`` at the start of a loader's problem line.
_TRACK_OR_POSE = re.compile(r"^([^:]+: (?:tracks|poses)\.[^.\[:]+)")

_ROUND_DEG = 0.5 * 10.0 ** -DEG_DECIMALS
_ROUND_S = 0.5 * 10.0 ** -TIME_DECIMALS
#: Float slack on the rounding budget, far below anything a servo or a test can see.
_FLOAT_SLACK_DEG = 1e-9


# --- thinning ---------------------------------------------------------------------------------

def thin_take(t_s, angles, tol_deg: float) -> list[np.ndarray]:
    """Key indices per joint such that straight lines between kept keys pass within `tol_deg` of every sample.

    Ramer-Douglas-Peucker with the vertical (angle) distance, as linear interpolation in time sees it
    (:func:`controller.thinning.thin`), with its balance rule for long takes: a segment longer than
    :data:`BALANCE_MIN_SAMPLES` whose split leaves more than three quarters on one side also has that
    side cut at its middle (a key RDP might not have kept; takes that short are thinned exactly as RDP does).

    t_s : (N,) float64, seconds, strictly increasing, N >= 1.
    angles : (N, J) float64, radians.
    tol_deg : float >= 0, degrees.
    Returns a list of J sorted int arrays, each holding 0 and N - 1.
    """
    t, values = _check_take(t_s, angles)
    if not tol_deg >= 0:
        raise ValueError(f"tol_deg: {tol_deg!r} must be a number >= 0")
    tol_rad = math.radians(tol_deg)
    # A joint at a time: its arrays stay in cache, faster than one batch over all joints.
    return [thin(t, values[:, j], tol_rad, balance_min_samples=BALANCE_MIN_SAMPLES) for j in range(values.shape[1])]


def _check_take(t_s, angles) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t_s, dtype=float)
    values = np.asarray(angles, dtype=float)
    if t.ndim != 1 or t.size == 0:
        raise ValueError(f"t_s: expected (N,) with N >= 1, got shape {t.shape}")
    if values.ndim != 2 or values.shape[0] != t.size:
        raise ValueError(f"angles: expected (N, J) = ({t.size}, J), got shape {values.shape}")
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(values))):
        raise ValueError("t_s, angles: a take must be finite numbers (no NaN or inf)")
    if np.any(np.diff(t) <= 0):
        k = int(np.flatnonzero(np.diff(t) <= 0)[0]) + 1
        raise ValueError(f"t_s: sample {k} at {t[k]:g} s does not come after {t[k - 1]:g} s; times must increase")
    return t, values


# --- the show being authored --------------------------------------------------------------------

class TeachBook:
    """A show being taught on a rig: poses, tracks and keyframes in file form, saved as show YAML.

    Build it with :meth:`new` or :meth:`from_show`; ``name`` and ``loop`` may be set directly.
    """

    def __init__(self, rig: Rig, name: str, loop: bool = False, poses=None, tracks=None, keyframes=None,
                 comments: Sequence[str] = ()):
        self.rig = rig
        self.name = name
        self.loop = loop
        self._poses: dict[str, dict[str, float]] = dict(poses or {})
        self._tracks: dict[str, dict] = dict(tracks or {})
        self._keyframes: list[dict] = list(keyframes or [])
        self._comments = [c for c in comments if not c.startswith(HEADER)]
        self.sound = False  # the show has `audio:` or `from_audio` tracks, which `to_yaml` cannot write yet
        self.authored = ""  # the show's moves / cues / holds / relative keys, which `to_yaml` cannot write yet
        self._source = None  # (file, its show as read, its loader): `save` there rewrites only what changed

    @classmethod
    def new(cls, rig: Rig, name: str = "taught") -> TeachBook:
        """An empty show for `rig`."""
        if not name:
            raise ValueError("name: a show needs a non-empty name")
        return cls(rig, name)

    @classmethod
    def from_show(cls, path: str | Path, rig: Rig | None = None, load=load_show) -> TeachBook:
        """The show at `path` (checked by `load`: `load_show`, or the CLI's, which makes ``from_audio`` tracks), on
        `rig` or the rig its ``rig:`` names."""
        path = Path(path)
        rig = load(path, rig=rig).rig
        spec = ShowSpec.model_validate(load_yaml(path))
        dump = spec.model_dump(by_alias=True, exclude_unset=True, exclude_none=True)
        tracks = {joint: {**track, "keys": [_plain(k) for k in track.get("keys", [])]}
                  for joint, track in dump.get("tracks", {}).items()}
        book = cls(rig, spec.name, spec.loop, poses=dump.get("poses"), tracks=tracks,
                   keyframes=dump.get("keyframes"), comments=_leading_comments(path))
        book.sound = "audio" in dump or any("from_audio" in t for t in dump.get("tracks", {}).values())
        book.authored = _authored_forms(dump)
        book._source = (path.resolve(), book._state(), load)
        return book

    # --- what the desk reads ---------------------------------------------------------------
    @property
    def poses(self) -> dict[str, dict[str, float]]:
        """Named poses, ``{pose: {joint: deg}}`` (a copy)."""
        return {name: dict(joints) for name, joints in self._poses.items()}

    def keys(self, joint: str) -> list[dict]:
        """Joint's track keys as written (copies); keyframes add theirs on load."""
        self._joint_indices([joint])
        return copy.deepcopy(self._tracks.get(joint, {}).get("keys", []))

    # --- captures -----------------------------------------------------------------------------
    def capture_pose(self, name: str, angles, joints: Iterable[str] | None = None) -> None:
        """Store pose `name` from `angles (J,)` radians: the chosen joints only, in degrees to 0.01.

        A pose of the same name is replaced whole, and keyframes that use it follow the new pose.
        """
        if not isinstance(name, str) or not name:
            raise ValueError("name: a pose needs a non-empty name")
        names, values = self._instant(angles, joints)
        self._poses[name] = dict(zip(names, _deg(values)))

    def capture_key(self, t_s: float, angles, joints: Iterable[str] | None = None) -> None:
        """Key the chosen joints at show time `t_s` from `angles (J,)` radians, replacing keys within 1 ms."""
        t = _time(t_s)
        names, values = self._instant(angles, joints)
        self._explode_keyframes(names, t - SAME_KEY_S, t + SAME_KEY_S)
        for joint, deg in zip(names, _deg(values)):
            self._splice(joint, [_linear_key(t, deg)], t - SAME_KEY_S, t + SAME_KEY_S)

    def add_take(self, t_s, angles, joints: Iterable[str], tol_deg: float, interp: str = "linear") -> dict[str, int]:
        """Thin a take `angles (N, J)` radians at `t_s (N,)` s and put its keys on the chosen joints' tracks.

        Each track's keys within the take's time span (plus 1 ms) are replaced. Returns the number of
        keys per joint. Only ``interp="linear"`` is offered: it is the one the thinning guarantees.
        """
        if interp != "linear":
            raise ValueError(f"interp: {interp!r}; a take is thinned for linear playback, so only 'linear' "
                             "reproduces it within tol_deg")
        t, values = _check_take(t_s, angles)
        if values.shape[1] != self.rig.n_joints:
            raise ValueError(f"angles: expected (N, {self.rig.n_joints}) for rig {self.rig.name}, "
                             f"got shape {values.shape}")
        names = list(joints)
        picked = values[:, self._joint_indices(names)]
        times = _round_times(t)
        keys = thin_take(t, picked, tol_deg - _rounding_budget_deg(t, picked, tol_deg))
        lo, hi = times[0] - SAME_KEY_S, times[-1] + SAME_KEY_S
        self._explode_keyframes(names, lo, hi)
        for c, joint in enumerate(names):
            kept = keys[c]
            self._splice(joint, [_linear_key(tk, dk) for tk, dk in zip(times[kept], _deg(picked[kept, c]))], lo, hi)
        return {joint: int(k.size) for joint, k in zip(names, keys)}

    # --- saving -------------------------------------------------------------------------------
    def to_yaml(self, path: str | Path, now: datetime | None = None) -> str:
        """The show file's text as it would be saved at `path` (its ``rig:`` relative to path's folder)."""
        now = now or datetime.now().astimezone()
        rig_rel = os.path.relpath(Path(self.rig.path).resolve(), Path(path).resolve().parent)
        lines = [f"{HEADER} on {now.isoformat(timespec='seconds')}", *self._comments,
                 f"name: {_flow(self.name)}", f"rig: {_flow(Path(rig_rel).as_posix())}",
                 f"loop: {_flow(bool(self.loop))}"]
        if self._poses:
            lines += ["poses:"] + [f"  {_flow(p)}: {_flow(j)}" for p, j in self._poses.items()]
        lines += _track_lines(self._tracks)
        if self._keyframes:
            lines += ["keyframes:"] + [f"  - {_flow(kf)}" for kf in self._keyframes]
        return "\n".join(lines) + "\n"

    def save(self, path: str | Path, now: datetime | None = None) -> Show:
        """Write the show to `path` atomically, the previous file kept as ``PATH.bak``; return it as loaded.

        The text is loaded back with `load_show` on this rig first; a show that would not load raises
        `ConfigError` (one line per problem, naming the file and field) and nothing is written.
        """
        path = Path(path)
        if self._source is not None and path.exists() and path.resolve() == self._source[0]:
            return self._save_in_place(path, now)
        if self.sound:  # written without them the show would lose its sound and its jaw: refuse, not lose
            raise ConfigError([f"{path.name}: audio: teach cannot save a show with sound yet (its `audio:` and "
                               "`from_audio` tracks would be lost); nothing saved"])
        if self.authored:  # written flat they would be lost or garbled: refuse, not lose
            raise ConfigError([f"{path.name}: {self.authored}: teach cannot save a show written with moves, cues, "
                               "holds or relative keys yet (they would be lost); nothing saved"])
        if not Path(self.rig.path).is_file():
            raise ConfigError([f"{path.name}: rig: {self.rig.path} is not a file, so the show could not find its "
                               "rig; save the rig first; nothing saved"])
        text = self.to_yaml(path, now)
        show = _check_text(text, path, self.rig)
        if path.exists():
            try:
                shutil.copy2(path, backup_path(path))
            except OSError as exc:
                raise ConfigError([f"{path}: cannot back up to {backup_path(path).name}: {exc.strerror}; "
                                   "nothing saved"]) from None
        write_atomic(path, text)
        return replace(show, path=path)

    def _save_in_place(self, path: Path, now: datetime | None) -> Show:
        """Save into the file the book was read from: comments, anchors, moves, cues and sound stay as written, and
        only the poses, tracks and keyframes the captures changed are rewritten (`controller.live.teach_text`)."""
        _, before, load = self._source
        dated = f"{HEADER} on {(now or datetime.now().astimezone()).isoformat(timespec='seconds')}"
        try:
            text = text_in_place(path.read_text(encoding="utf-8"), path.name, before, self._state(), _key_line,
                                 _flow, (HEADER, dated))
        except ValueError as exc:
            raise ConfigError([f"{exc}; nothing saved, {path.name} is unchanged"]) from None
        _check_text(text, path, self.rig, load, beside=True)
        shutil.copy2(path, backup_path(path))
        write_atomic(path, text)
        self._source = (path.resolve(), self._state(), load)
        return load(path, rig=self.rig)  # read from its own name: its messages and sound name the file

    def _state(self) -> dict:
        return copy.deepcopy({"poses": self._poses, "tracks": self._tracks, "keyframes": self._keyframes})

    # --- inside -----------------------------------------------------------------------------
    def _joint_indices(self, names: Sequence[str]) -> np.ndarray:
        for name in names:
            if name not in self.rig.joint_names:
                near = difflib.get_close_matches(str(name), self.rig.joint_names, n=1)
                hint = f"; did you mean {near[0]!r}?" if near else f" (joints: {', '.join(self.rig.joint_names)})"
                raise ValueError(f"joints: no joint named {name!r} in rig {self.rig.name}{hint}")
        if len(set(names)) != len(names):
            raise ValueError(f"joints: {list(names)} names a joint twice")
        return np.array([self.rig.joint_index(n) for n in names], dtype=int)

    def _instant(self, angles, joints) -> tuple[list[str], np.ndarray]:
        """The chosen joints' names and their angles (radians) from a rig-wide `angles (J,)`."""
        values = np.asarray(angles, dtype=float)
        if values.shape != (self.rig.n_joints,):
            raise ValueError(f"angles: expected ({self.rig.n_joints},) for rig {self.rig.name}, "
                             f"got shape {values.shape}")
        names = list(self.rig.joint_names if joints is None else joints)
        picked = values[self._joint_indices(names)]
        if not np.all(np.isfinite(picked)):
            raise ValueError("angles: the chosen joints' angles must be finite numbers")
        return names, picked

    def _splice(self, joint: str, new_keys: list[dict], lo: float, hi: float) -> None:
        """Replace joint's keys with t in [lo, hi] by `new_keys`, then refit the neighbours' handles."""
        track = self._tracks.setdefault(joint, {"keys": []})
        if any("t" not in k or "deg" not in k for k in track["keys"]):  # a hold or a relative key has no own t / deg
            raise ValueError(f"tracks.{joint}: has holds or relative keys (dt / ddeg), which a capture cannot replace "
                             "by time; edit them on the desk's timeline or in the file")
        kept = [k for k in track["keys"] if not lo <= k["t"] <= hi]
        track["keys"] = _fit_handles(sorted(kept + new_keys, key=lambda k: k["t"]))

    def _explode_keyframes(self, joints: Sequence[str], lo: float, hi: float) -> None:
        """Turn keyframes in [lo, hi] that key any of `joints` into the track keys they stand for.

        A keyframe keys every joint its pose names, so a capture on one of them cannot replace just
        that joint's part; written out per track (as `load_show` expands them), the others play on unchanged.
        """
        chosen = set(joints)
        for kf in [kf for kf in self._keyframes if lo <= kf["t"] <= hi]:
            pose = self._poses.get(kf["pose"], {})
            if not chosen & set(pose):
                continue
            self._keyframes.remove(kf)
            extra = {k: kf[k] for k in ("interp", "ease") if k in kf}
            for joint, deg in pose.items():
                track = self._tracks.setdefault(joint, {"keys": []})
                track["keys"] = _fit_handles(sorted(track["keys"] + [{"t": kf["t"], "deg": deg, **extra}],
                                                    key=lambda k: k["t"]))


def _check_text(text: str, path: Path, rig: Rig, load=load_show, beside: bool = False) -> Show:
    """Load `text` as the show `path` would be, without touching `path`; ConfigError says nothing was saved.

    beside : read it from a hidden file in path's folder, so ``audio:`` and sound-made tracks resolve as there.
    """
    with tempfile.TemporaryDirectory(prefix="puppetrig-teach-") as folder:
        trial = Path(folder) / path.name  # same name, so the loader's messages name the user's file
        if beside:
            fd, name = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=path.suffix, dir=path.parent)
            os.close(fd)
            trial = Path(name)
        try:
            trial.write_text(text, encoding="utf-8")
            return load(trial, rig=rig)
        except ConfigError as exc:
            kept = f", {path.name} is unchanged" if path.exists() else ""
            problems = [line.replace(trial.name, path.name) for line in exc.problems]
            raise ConfigError([f"{line}; nothing saved{kept}" for line in _first_per_field(problems)]) from None
        finally:
            trial.unlink(missing_ok=True)


def _first_per_field(problems: list[str]) -> list[str]:
    """The first problem of each track or pose, with a count of the rest.

    A take pushed past a joint's range by hand breaks hundreds of keys at once; one line per track
    says what to fix without burying the other tracks' problems.
    """
    groups: dict[str, list[str]] = {}
    for line in problems:
        match = _TRACK_OR_POSE.match(line)
        groups.setdefault(match.group(1) if match else line, []).append(line)
    return [lines[0] + (f" (and {len(lines) - 1} more in {field.split(': ', 1)[1]})" if len(lines) > 1 else "")
            for field, lines in groups.items()]


def _rounding_budget_deg(t: np.ndarray, angles: np.ndarray, tol_deg: float) -> float:
    """What writing keys to the file's decimals may add to the error of the thinned take, degrees.

    Rounding a key's degrees moves the lines through it by at most half a step; rounding its time by
    dt moves them by at most the steepest chord's slope times dt, and no chord between samples is
    steeper than the steepest pair of neighbours.
    """
    speed_dps = float(np.max(np.abs(np.diff(np.degrees(angles), axis=0)) / np.diff(t)[:, None], initial=0.0))
    budget = _ROUND_DEG + speed_dps * _ROUND_S + _FLOAT_SLACK_DEG
    if not tol_deg > budget:
        raise ValueError(f"tol_deg: {tol_deg!r} is too fine for the show file, whose keys hold "
                         f"{10.0 ** -DEG_DECIMALS:g} deg and {10.0 ** -TIME_DECIMALS:g} s; use more than {budget:.3g}")
    return budget


def _round_times(t: np.ndarray) -> np.ndarray:
    times = np.round(t, TIME_DECIMALS) + 0.0
    if times[0] < 0:
        raise ValueError(f"t_s: {t[0]:g} s is before the show starts (0 s)")
    if np.any(np.diff(times) <= 0):
        raise ValueError(f"t_s: two samples closer than the file's {10.0 ** -TIME_DECIMALS:g} s")
    return times


def _time(t_s: float) -> float:
    t = float(t_s)
    if not (math.isfinite(t) and t >= 0):
        raise ValueError(f"t_s: {t_s!r} must be a time >= 0 s")
    return round(t, TIME_DECIMALS) + 0.0


def _deg(radians: np.ndarray) -> list[float]:
    """Radians to file degrees; ``+ 0.0`` turns -0.0 into 0.0, which reads better."""
    return [float(d) for d in np.round(np.degrees(radians), DEG_DECIMALS) + 0.0]


def _linear_key(t: float, deg: float) -> dict:
    return {"t": float(t), "deg": float(deg), "interp": "linear"}


def _fit_handles(keys: list[dict]) -> list[dict]:
    """Keys whose explicit bezier handles fit their segments again after keys came or went around them.

    A handle longer than its segment is shrunk, both components by one factor (as Blender and
    `interpolate` do when playing, but `load_show` refuses it written so); an ``in`` handle into a
    key whose previous key is not bezier any more has no segment to shape and is dropped.
    """
    out = [dict(k) for k in keys]
    for k, key in enumerate(out):
        if "out" in key and k + 1 < len(out):
            key["out"] = _shrunk(key["out"], out[k + 1]["t"] - key["t"])
        if "in" in key and k > 0:
            if out[k - 1].get("interp", "bezier") != "bezier":
                del key["in"]
            else:
                key["in"] = _shrunk(key["in"], key["t"] - out[k - 1]["t"])
    return out


def _shrunk(handle: list[float], room_s: float) -> list[float]:
    dt, ddeg = handle
    if abs(dt) <= room_s:
        return list(handle)
    scale = room_s / abs(dt)
    return [dt * scale, ddeg * scale]


def _plain(key: dict) -> dict:
    """A dumped KeySpec as plain YAML-able values (tuples become lists)."""
    return {k: list(v) if isinstance(v, tuple) else v for k, v in key.items()}


def _leading_comments(path: Path) -> list[str]:
    lines = []
    for line in path.read_text(encoding="utf-8").splitlines():
        if not line.startswith("#"):
            break
        lines.append(line)
    return lines


def _track_lines(tracks: dict[str, dict]) -> list[str]:
    lines = ["tracks:" if tracks else "tracks: {}"]
    for joint, track in tracks.items():
        lines.append(f"  {_flow(joint)}:")
        if "interp" in track:
            lines.append(f"    interp: {_flow(track['interp'])}")
        lines.append("    keys:" if track["keys"] else "    keys: []")
        lines += [f"      - {_key_line(k)}" for k in track["keys"]]
    return lines


def _key_line(key: dict) -> str:
    """The short form ``[t, deg]`` / ``[t, deg, interp]`` where it says everything, else the mapping.

    Written by hand rather than by `yaml.safe_dump`, which takes a good part of a second per thousand keys.
    """
    if not set(key) <= {"t", "deg", "interp"}:
        return _flow(key)
    interp = f", {key['interp']}" if "interp" in key else ""  # one of show.py's InterpName words
    return f"[{_number(key['t'])}, {_number(key['deg'])}{interp}]"


def _number(x) -> str:
    """A float as YAML reads it back exactly: fixed-point when it has few decimals (no ``1e-06``, which
    PyYAML would read as a string), else PyYAML's own spelling."""
    x = float(x)
    if abs(x) < 1e9 and x == round(x, TIME_DECIMALS):
        return f"{x + 0.0:.{TIME_DECIMALS}f}".rstrip("0").rstrip(".")
    return _flow(x)


def _flow(value) -> str:
    """One value as a single line of YAML (flow style; names quoted where YAML would misread them)."""
    text = yaml.safe_dump(_tidy(value), default_flow_style=True, sort_keys=False, width=math.inf,
                          allow_unicode=True)
    return text.removesuffix("\n...\n").strip()


def _tidy(value):
    """Whole-number floats as ints (``35`` rather than ``35.0``, as puppeteers write them); the loader reads both."""
    if isinstance(value, float) and value.is_integer() and abs(value) < 2**53:
        return int(value)
    if isinstance(value, dict):
        return {k: _tidy(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_tidy(v) for v in value]
    return value


def _authored_forms(dump: dict) -> str:
    """The show file's fields that `to_yaml` cannot write back ("moves, cues, tracks.jaw.keys[2]"), or ""."""
    found = [field for field in ("moves", "cues") if dump.get(field)]
    for joint, track in dump.get("tracks", {}).items():
        for i, key in enumerate(track.get("keys", [])):
            held = isinstance(key, (list, tuple)) and len(key) > 1 and key[1] == "hold"
            if held or (isinstance(key, dict) and ({"hold", "dt", "ddeg"} & set(key))):
                found.append(f"tracks.{joint}.keys[{i}]")
                break
    return ", ".join(found)
