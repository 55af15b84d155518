"""`puppetrig jaw AUDIO --rig RIG --out SHOW`: a jaw track that follows the voice in a sound file.

The voice band's loudness on one-tick hops, through a noise gate, attack and release, mapped onto the joint's
range (closed at its rest end, open toward the other), led by the servo's lag and thinned to keys that keep the
joint's speed and acceleration limits (`puppetrig check` of the result is clean). The show written names the
sound in `audio:`, so `puppetrig play` plays both; with --into the track replaces one track of an existing show.
"""

from __future__ import annotations

import os
from pathlib import Path

from kinematics import ConfigError

from controller.audio.jaw import JawOptions

SHOW_SUFFIXES = (".yaml", ".yml")
DEFAULTS = JawOptions()


def add_jaw_parser(sub) -> None:
    import argparse

    jaw = sub.add_parser("jaw", help="a jaw track that follows the voice in a sound file",
                         description=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    jaw.add_argument("audio", metavar="AUDIO", help="the voice: WAV, FLAC, OGG or AIFF, mono or stereo, any rate")
    jaw.add_argument("--rig", help="the rig (default with --into: the show's `rig:`)")
    jaw.add_argument("--joint", default="jaw", help="the joint to drive (default: jaw)")
    jaw.add_argument("--out", required=True, metavar="SHOW.yaml", help="the show to write (may be the --into show)")
    jaw.add_argument("--into", metavar="SHOW", help="put the track into this show, keeping its other tracks")
    jaw.add_argument("--offset-s", type=float, metavar="S",
                     help="show time at which the sound's first sample plays (default: the --into show's "
                          "audio.offset_s, else 0)")
    jaw.add_argument("--threshold-db", type=float, default=DEFAULTS.threshold_db, metavar="DB",
                     help=f"noise gate: quieter than this (dBFS of the voice band) keeps the jaw shut "
                          f"(default {DEFAULTS.threshold_db:g})")
    jaw.add_argument("--attack-ms", type=float, default=DEFAULTS.attack_ms, metavar="MS",
                     help=f"the shortest time to open fully (default {DEFAULTS.attack_ms:g})")
    jaw.add_argument("--release-ms", type=float, default=DEFAULTS.release_ms, metavar="MS",
                     help=f"the jaw is shut this long after the sound stops, so gaps longer than this shut the mouth "
                          f"(never sooner than the joint can close; default {DEFAULTS.release_ms:g})")
    jaw.add_argument("--open", dest="open_fraction", type=float, default=DEFAULTS.open_fraction, metavar="F",
                     help=f"how far loud syllables open the jaw, a fraction of the way from closed to the range's "
                          f"other end (default {DEFAULTS.open_fraction:g})")
    jaw.add_argument("--full-db", type=float, metavar="DB",
                     help="the level that opens the jaw by --open (default: the recording's own loud level, the "
                          "95th percentile of the hops above the gate)")
    jaw.add_argument("--lead-ms", type=float, metavar="MS",
                     help="how far the motion runs ahead of the sound (default: the servo's lag, from the rig's "
                          "servo model: the simulated servo's damping / kp, 23 ms for an XL330-M288)")
    jaw.add_argument("--tolerance-deg", type=float, default=DEFAULTS.tolerance_deg, metavar="DEG",
                     help=f"the keys stay within DEG of the followed curve at every tick "
                          f"(default {DEFAULTS.tolerance_deg:g})")
    jaw.add_argument("--band", dest="band_hz", type=float, nargs=2, default=DEFAULTS.band_hz,
                     metavar=("LOW_HZ", "HIGH_HZ"),
                     help=f"the band whose loudness drives the joint (default {DEFAULTS.band_hz[0]:g} "
                          f"{DEFAULTS.band_hz[1]:g}: the voice, for a jaw; e.g. 3000 8000, the sibilants, for lips, "
                          f"or 80 400, the voice's body, for brows)")
    jaw.add_argument("--plot", metavar="PNG", help="draw the waveform, the level and the jaw angle against time")
    jaw.set_defaults(func=cmd_jaw)


def _check_paths(args) -> None:
    from controller.cli.check import PLOT_SUFFIXES
    from controller.cli.outputs import check_output

    for flag, given in (("--rig", args.rig), ("--into", args.into)):
        if given is not None and not Path(given).is_file():
            problem = "is a folder, not a YAML file" if Path(given).is_dir() else "no such file"
            raise ConfigError([f"{flag}: {given}: {problem}"])
    inputs = [p for p in (args.audio, args.rig) if p]
    check_output("--out", args.out, suffixes=SHOW_SUFFIXES, inputs=inputs, example="jaw.show.yaml")
    if args.plot is not None:
        check_output("--plot", args.plot, suffixes=PLOT_SUFFIXES, inputs=inputs + [args.out] + [args.into or args.out])


def _options(args) -> JawOptions:
    options = JawOptions(threshold_db=args.threshold_db, attack_ms=args.attack_ms, release_ms=args.release_ms,
                         open_fraction=args.open_fraction, lead_ms=args.lead_ms, tolerance_deg=args.tolerance_deg,
                         full_db=args.full_db, band_hz=tuple(args.band_hz))
    problems = options.problems()
    if problems:
        raise ConfigError(problems)
    return options


def _joint(rig, name: str, where: str):
    if name not in rig.joint_names:
        raise ConfigError([f"--joint: {name!r}: no such joint in {where} (joints: {', '.join(rig.joint_names)})"])
    return rig.joints[rig.joint_index(name)]


def _rel(path: Path, folder: Path) -> str:
    return Path(os.path.relpath(Path(path).resolve(), folder.resolve())).as_posix()


def _into_show(args, joint_name: str):
    """The --into show, loaded (checked) and as YAML data, with its leading comments; refused where keyframes set
    the joint (their keys would land in the generated track)."""
    from kinematics.config import read_yaml

    from controller.show import load_show

    # its own from_audio tracks are not made: this command replaces one of them, or adds a track beside them
    show = load_show(args.into, rig_path=args.rig, generate=lambda unmade: unmade)
    data, _ = read_yaml(args.into)
    poses = data.get("poses") or {}
    for i, kf in enumerate(data.get("keyframes") or []):
        if joint_name in (poses.get(kf.get("pose")) or {}):
            raise ConfigError([f"{Path(args.into).name}: keyframes[{i}]: pose {kf.get('pose')!r} sets {joint_name}, "
                               f"whose track `jaw` makes from the voice; take {joint_name} out of the pose"])
    text = Path(args.into).read_text(encoding="utf-8")
    comments = []
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        if "made by `puppetrig jaw`" not in line and not line.startswith("# open "):
            comments.append(line)
    return show, data, comments


def cmd_jaw(args) -> int:
    from kinematics import load_rig
    from kinematics.files import write_atomic

    from controller.audio.decode import read_audio
    from controller.audio.jaw import jaw_from_voice, joint_limits
    from controller.audio.jaw_show import describe, jaw_key_lines, merged_show_text, new_show_text
    from controller.cli.shows import servo_lag_s

    _check_paths(args)
    options = _options(args)
    out = Path(args.out)
    show = data = comments = None
    if args.into is not None:
        show, data, comments = _into_show(args, args.joint)
        rig = show.rig
    elif args.rig is None:
        raise ConfigError(["--rig: missing; give the rig the jaw belongs to (or --into SHOW, whose rig is used)"])
    else:
        rig = load_rig(args.rig)
    joint = _joint(rig, args.joint, rig.path.name)
    audio = read_audio(args.audio, where="AUDIO")
    if options.rate_problems(audio.rate):
        raise ConfigError(options.rate_problems(audio.rate))
    same_audio = show is not None and show.audio is not None and _same(show.audio.path, args.audio)
    offset = args.offset_s if args.offset_s is not None else (show.audio.offset_s if same_audio else 0.0)
    lead_s = servo_lag_s(joint)
    y = audio.mono()
    track = jaw_from_voice(y, audio.rate, joint_limits(joint, rig.dt), options, lead_s, offset_s=offset)
    header = describe(track, options, audio.rate, audio.channels, audio.duration_s)
    keys = jaw_key_lines(track.key_t, track.key_deg, joint_limits(joint, rig.dt).decimals())
    audio_entry = {"file": _rel(args.audio, out.parent), "offset_s": float(offset)}
    if data is None:
        text = new_show_text(Path(args.audio).stem, _rel(rig.path, out.parent), audio_entry, joint.name, keys, header)
    else:
        if "rig" in data and not Path(args.into).parent.resolve() == out.parent.resolve():
            data = {**data, "rig": _rel(Path(args.into).parent / data["rig"], out.parent)}
        if "audio" in data and not Path(args.into).parent.resolve() == out.parent.resolve():
            data = {**data, "audio": {**data["audio"],
                                      "file": _rel(Path(args.into).parent / data["audio"]["file"], out.parent)}}
        text = merged_show_text(data, comments, joint.name, keys, header,
                                audio=None if show.audio is not None else audio_entry)
    write_atomic(out, text)
    lead_from = "--lead-ms" if options.lead_ms is not None else f"the {joint.servo.model.name}'s lag"
    print(f"wrote {out}: {joint.name} track of {track.key_t.size} keys over {track.key_t[-1]:.2f} s from "
          f"{Path(args.audio).name} ({audio.duration_s:.2f} s, {audio.rate} Hz, {audio.channels} ch); opens "
          f"{track.closed_deg:g} -> {track.open_deg:.4g} deg, gate {options.threshold_db:g} dB, full level "
          f"{track.full_db:.1f} dB, lead {1000 * track.lead_s:.0f} ms ({lead_from})")
    if options.release_ms / 1000.0 < track.shortest_release_s:
        print(f"note: {joint.name} needs {1000 * track.shortest_release_s:.0f} ms to shut from {track.open_deg:.4g} "
              f"deg within its limits, longer than --release-ms {options.release_ms:g}; it shuts as fast as it can")
    if show is not None and show.audio is not None and not same_audio:
        print(f"note: {Path(args.into).name} plays {show.audio.path.name}, not {Path(args.audio).name}; the jaw "
              f"is timed from its audio.offset_s ({offset:g} s) as if the voice lines up with it")
    if args.plot is not None:
        from controller.audio.jaw_plot import plot_jaw

        plot_jaw(args.plot, track, y, audio.rate, offset, options.threshold_db,
                 title=f"{joint.name} from {Path(args.audio).name}: {track.key_t.size} keys", band_hz=options.band_hz)
        print(f"wrote {args.plot}")
    return 0


def _same(a, b) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False
