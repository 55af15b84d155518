"""`puppetrig check RIG|SHOW`: validate a rig (its bone table) or a show against its rig; `--sim` preflights it.

Every problem of the file is told at once, one line each (exit 2). A preflight stopped by Ctrl-C / SIGTERM says
where it stopped and exits 130 / 143, never PASSED. A preflight figure within 10 % of its threshold (and not over
it) is a near miss: a warning line after the report, and a line in the plot's title.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

from kinematics import ConfigError, Rig, load_rig
from kinematics.config import read_yaml

EXIT_OK, EXIT_PREFLIGHT_FAILED = 0, 1
#: Keys only a show has (a rig has `bones`): how `check` tells which kind of file it was given.
SHOW_KEYS = ("tracks", "keyframes", "poses", "rig", "loop", "moves", "cues", "channels")
#: What matplotlib writes (Agg, PDF, SVG, PS backends), by the suffix it goes by.
PLOT_SUFFIXES = (".png", ".pdf", ".svg", ".jpg", ".jpeg", ".webp", ".tif", ".tiff", ".eps", ".ps")


def _axis_label(rig: Rig, joint) -> str:
    names = {(1.0, 0.0, 0.0): "tangent", (0.0, 1.0, 0.0): "normal", (0.0, 0.0, 1.0): "binormal"}
    key = tuple(float(round(v, 12)) for v in joint.axis)
    return names.get(key, "[" + ", ".join(f"{v:g}" for v in joint.axis) + "]")


def rig_table(rig: Rig):
    """The bone table `check` prints: one row per bone, file order."""
    from rich.table import Table

    several = len(rig.bus_names) > 1  # then a column says which bus each servo is on
    on = f" on {len(rig.buses)} buses ({', '.join(f'{b.name} {b.port}' for b in rig.buses)})" if several else ""
    table = Table(title=f"rig {rig.name}: {rig.n_bones} bones, {rig.n_joints} servos{on}, "
                        f"{rig.control_rate_hz:g} Hz, on_stop {rig.on_stop}",
                  title_justify="left")
    columns = ("bone", "parent", "length m", "joint", "axis", "range deg", "deg/s") + ("bus",) * several + ("id", "servo")
    for col in columns:
        table.add_column(col, justify="right" if col in ("length m", "range deg", "deg/s", "id") else "left")
    for bone in rig.bones:
        parent = rig.bones[bone.parent].name if bone.parent >= 0 else "-"
        row = [bone.name, parent, f"{bone.length:.3f}"]
        if bone.joint >= 0:
            j = rig.joints[bone.joint]
            row += [j.name, _axis_label(rig, j),
                    f"{math.degrees(j.lower):g} .. {math.degrees(j.upper):g}",
                    f"{math.degrees(j.max_speed):g}"] + [j.servo.bus] * several + [str(j.servo.id), j.servo.model.name]
        else:
            row += ["(fixed)", "", "", "", "", ""] + [""] * several
        table.add_row(*row)
    return table


def _console():
    from rich.console import Console

    # Wide enough for the bone table when piped to a file or CI log.
    return Console(width=None if sys.stdout.isatty() else 140, highlight=False)


def cmd_check(args) -> int:
    path = Path(args.file)
    if args.plot is not None and not args.sim:
        raise ConfigError([f"--plot: draws the preflight of a show; add --sim (puppetrig check {path} --sim "
                           f"--plot {args.plot})"])
    if args.plot is not None:
        from controller.cli.outputs import check_output

        check_output("--plot", args.plot, suffixes=PLOT_SUFFIXES, inputs=[path])
    strain_limit = None
    if args.strain or args.max_stretch is not None:  # the strain check's module only when asked for
        from controller.cli.strain import check_strain_arguments

        strain_limit = check_strain_arguments(args, path)
    data, _ = read_yaml(path)  # which kind of file; its problems are told by the loader below
    if data is None:
        raise ConfigError([f"{path.name}: (top level): the file is empty; a rig is a mapping with `name` and "
                           "`bones`, a show one with `name`, `rig` and `tracks`"])
    if not isinstance(data, dict):
        raise ConfigError([f"{path.name}: (top level): neither a rig nor a show; a rig is a mapping with `name` "
                           "and `bones`, a show one with `name`, `rig` and `tracks`"])
    if "bones" not in data and any(key in data for key in SHOW_KEYS):
        from controller.cli.shows import load_show_for_cli as load_show  # makes from_audio tracks

        show = load_show(path, rig_path=args.rig)
        audio = None
        if show.audio is not None:  # decoded before anything is said: a bad file is its one line, exit 2
            from controller.audio.decode import read_audio

            audio = read_audio(show.audio.path, show.audio.where)
        from controller.cli.show_report import show_report

        _console().print(show_report(show, audio))
        _dmx_report(show)
        status = EXIT_OK
        if args.strain:
            from controller.cli.strain import run_strain_check

            status = run_strain_check(show, strain_limit, args.skinning, _console())
        if args.sim:  # the preflight runs on a simulated clock: the sound is not played, only drawn
            preflight = _preflight(show, args.plot, audio)
            return preflight if preflight != EXIT_OK else status
        return status
    if args.sim:
        raise ConfigError([f"--sim: preflights a show; {path.name} is a rig, not a show: give a show that plays "
                           "on it"])
    if args.rig is not None:
        raise ConfigError([f"--rig: the rig to check a show against; {path.name} is a rig, not a show"])
    if args.strain:
        raise ConfigError([f"--strain: skins the shell through a show; {path.name} is a rig, not a show: give a "
                           "show that plays on it"])
    rig = load_rig(path)
    _console().print(rig_table(rig))
    return EXIT_OK


def _dmx_report(show) -> None:
    """The show's DMX channels (their addresses and universes are checked as the show loads), and the protocols
    its universes rule out."""
    if show.channels is None:
        return
    from controller.cli.dmx_options import channel_table, protocol_notes

    _console().print(channel_table(show))
    for line in protocol_notes(show):
        _console().print(f"warning: {line}", style="yellow")


def _preflight(show, plot_path, audio=None) -> int:
    from sim.preflight import plot_preflight, preflight_report, run_preflight

    started = []

    def first_tick(show_t: float) -> None:  # said once the player runs (and its Ctrl-C / SIGTERM stop is set)
        if not started:
            started.append(show_t)
            print(f"preflight: simulating {show.duration:g} s of {show.name} on {show.rig.name}; Ctrl-C stops it",
                  file=sys.stderr, flush=True)

    result = run_preflight(show, on_tick=first_tick)
    _console().print(preflight_report(result))
    near = near_misses(result)
    for line in near:
        _console().print(f"warning: {line}", style="yellow")
    if plot_path is not None:
        plot_preflight(result, plot_path, waveform=_waveform(show, audio), notes=near)
        print(f"wrote {plot_path}")
    if result.stopped_by is not None:
        return 128 + result.stopped_by
    return EXIT_OK if result.passed else EXIT_PREFLIGHT_FAILED


#: A figure at or above this fraction of its threshold, and not over it, is a near miss.
NEAR_MISS_FRACTION = 0.9


def near_misses(result) -> list[str]:
    """One line per preflight figure (of `result.joints`) within 10 % of the rig's `preflight:` threshold."""
    lim = result.show.rig.preflight
    lines = []
    for jp in result.joints:
        figures = (
            (jp.peak_error_deg, lim.max_tracking_error_deg,
             f"lags its goal by {jp.peak_error_deg:.2f} deg at t={jp.peak_error_t:.2f} s",
             f"{lim.max_tracking_error_deg:g} deg"),
            (jp.torque_fraction, lim.max_torque_fraction, f"needs {jp.torque_fraction:.1%} of its stall torque",
             f"{lim.max_torque_fraction:.0%}"),
            (jp.saturated_s, lim.max_saturated_s, f"is at its torque limit for {jp.saturated_s:.2f} s",
             f"{lim.max_saturated_s:g} s"),
            (jp.past_range_deg, lim.range_margin_deg, f"swings {jp.past_range_deg:.2f} deg past its range end",
             f"{lim.range_margin_deg:g} deg"))
        lines += [f"{jp.joint}: {text}, within 10 % of its limit {limit_text}: a near miss"
                  for value, limit, text, limit_text in figures if 0 < NEAR_MISS_FRACTION * limit <= value <= limit]
    return lines


#: Columns of the waveform drawn under the joint curves: its peak envelope, not every sample.
WAVEFORM_COLUMNS = 4000


def _waveform(show, audio):
    """(times (M,) show s, low (M,), high (M,)): the sound's min/max per column, placed on the show's timeline."""
    if audio is None:
        return None
    import numpy as np

    mono = audio.mono() * np.float32(10 ** (show.audio.gain_db / 20))
    per = max(1, math.ceil(len(mono) / WAVEFORM_COLUMNS))
    pad = (-len(mono)) % per
    cols = np.pad(mono, (0, pad)).reshape(-1, per)
    times = show.audio.offset_s + (np.arange(len(cols)) + 0.5) * per / audio.rate
    return times, np.clip(cols.min(axis=1), -1, 1), np.clip(cols.max(axis=1), -1, 1)


def add_check_parser(sub) -> None:
    check = sub.add_parser("check", help="validate a rig or a show file",
                           description="Validate a rig (and print its bone table) or a show against its rig "
                                       "(and print its tracks, duration and peak speed and acceleration).")
    check.add_argument("file", help="a rig or show YAML file")
    check.add_argument("--rig", help="the rig to check a show against (default: the show's `rig:`)")
    check.add_argument("--sim", action="store_true",
                       help="also play the show on the MuJoCo puppet and report tracking error, torque against "
                            "stall, saturation, range hits and self-collisions; exit 1 when a threshold of the "
                            "rig's `preflight:` block is crossed")
    check.add_argument("--plot", metavar="PNG",
                       help="with --sim: draw goal vs simulated angle and torque per joint (.png, .pdf, .svg, ...)")
    check.add_argument("--strain", action="store_true",
                       help="also skin the shell through the show and report per bone region the worst stretch and "
                            "compression and when; exit 1 when one goes past --max-stretch (or below its inverse)")
    check.add_argument("--max-stretch", type=float, default=None, metavar="RATIO",
                       help="with --strain: the largest allowed stretch ratio, > 1 (default: the rig's "
                            "shell.max_stretch, 1.3 unless set); compression "
                            "below 1 / RATIO fails too")
    check.add_argument("--skinning", choices=("dqs", "lbs"), default="dqs",
                       help="with --strain: the skinning the shell is deformed by (default dqs)")
    check.set_defaults(func=cmd_check)
