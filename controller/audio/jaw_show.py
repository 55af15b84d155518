"""The show a jaw track goes into: a new show naming its audio, an existing show with its jaw replaced
(text), or a loaded show whose ``from_audio`` tracks are made from its sound (:func:`fill_from_audio`).

Text out (YAML). The jaw's keys are written by hand, one ``[t, deg]`` line each (a ten-minute line is tens of
thousands of keys, and PyYAML's emitter takes seconds a thousand); everything else goes through
``yaml.safe_dump``. An existing show keeps its leading comments, its other fields in their order, and its
other tracks; comments inside it are not kept (the file is rewritten, atomically, by the caller).
"""

from __future__ import annotations

import numpy as np

__all__ = ["OPTION_NAMES", "describe", "fill_from_audio", "jaw_key_lines", "merged_show_text", "new_show_text"]

#: A show's ``from_audio`` fields -> `JawOptions` fields (the file says ``open``, as --open does).
OPTION_NAMES = {"threshold_db": "threshold_db", "attack_ms": "attack_ms", "release_ms": "release_ms",
                "open": "open_fraction", "lead_ms": "lead_ms", "tolerance_deg": "tolerance_deg",
                "full_db": "full_db", "band_hz": "band_hz"}


def fill_from_audio(show, lead_s_of):
    """`show` (a `controller.show.Show`) with each of its `generated` tracks made from its sound, and its
    duration grown to cover them. lead_s_of : ``(joint) -> float`` s, the motion's lead where the track names
    no ``lead_ms`` (the CLI passes the servo model's lag). The sound is decoded once for all the tracks;
    a bad file or bad options are one `ConfigError` line naming the show file and the field."""
    import dataclasses

    from kinematics import ConfigError

    from controller.audio.decode import read_audio
    from controller.audio.jaw import JawOptions, jaw_from_voice, joint_limits
    from controller.interpolate import Interp, Track

    if not show.generated:
        return show
    audio = read_audio(show.audio.path, show.audio.where)
    y = audio.mono()
    tracks = list(show.tracks)
    for g in show.generated:
        joint = show.rig.joints[g.joint]
        options = JawOptions(**{OPTION_NAMES[k]: (tuple(v) if k == "band_hz" else v) for k, v in g.options.items()})
        labels = {field: key for key, field in OPTION_NAMES.items()}  # each line starts with its field's name
        bad = options.problems(labels) or options.rate_problems(audio.rate, labels)
        if bad:
            raise ConfigError([f"{g.where}.{bad[0]}"])
        made = jaw_from_voice(y, audio.rate, joint_limits(joint, show.rig.dt), options, lead_s_of(joint),
                              offset_s=show.audio.offset_s)
        tracks[g.joint] = Track.from_keys(made.key_t, np.radians(made.key_deg), Interp.CUBIC)
    duration = max((float(t.times[-1]) for t in tracks if t is not None), default=0.0)
    return dataclasses.replace(show, tracks=tuple(tracks), duration=duration)


def _number(x: float, decimals: int) -> str:
    """A number as YAML reads it back: fixed-point, trailing zeros dropped (never ``1e-06``, read as a string)."""
    text = f"{float(x) + 0.0:.{decimals}f}".rstrip("0").rstrip(".")
    return "0" if text in ("", "-0") else text


def jaw_key_lines(key_t, key_deg, deg_decimals: int, time_decimals: int = 9) -> list[str]:
    """``    keys:`` and one ``      - [t, deg]`` line per key (cubic, the track's default)."""
    lines = ["    keys:"]
    lines += [f"      - [{_number(t, time_decimals)}, {_number(d, deg_decimals)}]"
              for t, d in zip(np.asarray(key_t).tolist(), np.asarray(key_deg).tolist())]
    return lines


def _dump(data: dict) -> str:
    import yaml

    return yaml.safe_dump(data, sort_keys=False, default_flow_style=None, width=120, allow_unicode=True)


def new_show_text(name: str, rig_file: str, audio: dict, joint: str, key_lines: list[str],
                  header: list[str]) -> str:
    """A show of one track: ``name``, ``rig``, ``audio`` (``{file, offset_s}``), ``tracks: {joint: ...}``."""
    head = _dump({"name": name, "rig": rig_file, "loop": False, "audio": audio})
    return "\n".join([*header, head.rstrip("\n"), "tracks:", f"  {_key(joint)}:", *key_lines]) + "\n"


def merged_show_text(data: dict, comments: list[str], joint: str, key_lines: list[str],
                     header: list[str], audio: dict | None = None) -> str:
    """`data` (a show's YAML mapping) with the track of `joint` replaced by `key_lines`, its other tracks and
    fields kept in their order; `audio` (when given) set as its ``audio`` field."""
    fields = {k: v for k, v in data.items() if k != "tracks"}
    if audio is not None:
        fields["audio"] = audio
    others = {k: v for k, v in (data.get("tracks") or {}).items() if k != joint}
    lines = [*comments, *header, _dump(fields).rstrip("\n"), "tracks:"]
    if others:
        lines += ["  " + line for line in _dump(others).rstrip("\n").splitlines()]
    lines += [f"  {_key(joint)}:", *key_lines]
    return "\n".join(lines) + "\n"


def _key(name: str) -> str:
    import json
    import re

    return name if re.fullmatch(r"[A-Za-z_][A-Za-z0-9_.-]*", name) else json.dumps(name)  # JSON is YAML


def describe(track, options, sr: int, channels: int, duration_s: float) -> list[str]:
    """Comment lines that say where the keys came from (so a puppeteer can make them again)."""
    return [f"# jaw track made by `puppetrig jaw` from {duration_s:.2f} s of sound ({sr} Hz, {channels} ch): "
            f"gate {options.threshold_db:g} dB, full level {track.full_db:.1f} dB, attack {options.attack_ms:g} ms, "
            f"release {options.release_ms:g} ms,",
            f"# open {options.open_fraction:g} of the range ({track.closed_deg:g} -> {track.open_deg:.4g} deg), "
            f"lead {1000 * track.lead_s:.0f} ms, within {options.tolerance_deg:g} deg, band "
            f"{options.band_hz[0]:g}..{options.band_hz[1]:g} Hz; {track.key_t.size} keys"]
