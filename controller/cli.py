"""puppetrig: drive an animatronic puppet from a rig file and keyframe shows.

Commands:
  check RIG|SHOW   validate a rig (print its bone table) or a show against its rig;
                   with --sim, preflight the show on the MuJoCo puppet
  play SHOW        play a show: dry run, MuJoCo (sim), emulated servos (mock) or real ones (dynamixel)
  sim export RIG OUT.xml   write the rig's MuJoCo model, to open in MuJoCo's viewer
  preview SHOW --out FILE   render or export the skinned shell through a show (PNG, GIF, MP4, NPZ, glTF)
  weights RIG      compute the shell's skin weights and write them for inspection
  scan             find the servos on a bus: ID, model, firmware, baud
  reboot RIG --joint NAME   reboot a servo to clear a latched hardware error
  emulate RIG      serve the rig's servos on a virtual Protocol 2.0 bus (a pseudo-terminal)
  live RIG         the live desk in a browser (sliders, shell, teach mode), OSC and MIDI, through the safety layer
  calibrate RIG    set each joint's zero_ticks, direction and range by moving the puppet by hand
  import MODEL.glb --map servos.yaml --out DIR   a rigged, skinned, animated glTF as a rig, a shell and shows

Every command takes --help. Exit status: 0 fine, 1 a preflight (check --sim) failed, 2 a bad file or argument,
3 a start refused (a servo far outside its range), 4 a bus or servo fault,
130 / 143 stopped by Ctrl-C / SIGTERM.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from kinematics import ConfigError, Rig, load_rig
from kinematics.config import load_yaml

EXIT_OK, EXIT_PREFLIGHT_FAILED, EXIT_BAD_INPUT = 0, 1, 2


def _axis_label(rig: Rig, joint) -> str:
    names = {(1.0, 0.0, 0.0): "tangent", (0.0, 1.0, 0.0): "normal", (0.0, 0.0, 1.0): "binormal"}
    key = tuple(float(round(v, 12)) for v in joint.axis)
    return names.get(key, "[" + ", ".join(f"{v:g}" for v in joint.axis) + "]")


def rig_table(rig: Rig):
    """The bone table `check` prints: one row per bone, file order."""
    from rich.table import Table

    table = Table(title=f"rig {rig.name}: {rig.n_bones} bones, {rig.n_joints} servos, "
                        f"{rig.control_rate_hz:g} Hz, on_stop {rig.on_stop}",
                  title_justify="left")
    for col in ("bone", "parent", "length m", "joint", "axis", "range deg", "deg/s", "id", "servo"):
        table.add_column(col, justify="right" if col in ("length m", "range deg", "deg/s", "id") else "left")
    for bone in rig.bones:
        parent = rig.bones[bone.parent].name if bone.parent >= 0 else "-"
        row = [bone.name, parent, f"{bone.length:.3f}"]
        if bone.joint >= 0:
            j = rig.joints[bone.joint]
            row += [j.name, _axis_label(rig, j),
                    f"{math.degrees(j.lower):g} .. {math.degrees(j.upper):g}",
                    f"{math.degrees(j.max_speed):g}", str(j.servo.id), j.servo.model.name]
        else:
            row += ["(fixed)", "", "", "", "", ""]
        table.add_row(*row)
    return table


def _console():
    from rich.console import Console

    # Wide enough for the bone table when piped to a file or CI log.
    return Console(width=None if sys.stdout.isatty() else 140, highlight=False)


def cmd_check(args) -> int:
    path = Path(args.file)
    data = load_yaml(path)
    if isinstance(data, dict) and ("tracks" in data or "keyframes" in data):
        from controller.show import load_show

        show = load_show(path, rig_path=args.rig)
        from controller.show_report import show_report

        _console().print(show_report(show))
        if args.sim:
            return _preflight(show, args.plot)
        return EXIT_OK
    rig = load_rig(path)
    _console().print(rig_table(rig))
    return EXIT_OK


def _preflight(show, plot_path) -> int:
    from sim.preflight import plot_preflight, preflight_report, run_preflight

    if plot_path is not None and not Path(plot_path).parent.is_dir():
        raise ConfigError([f"--plot: folder {Path(plot_path).parent} does not exist"])
    result = run_preflight(show)
    _console().print(preflight_report(result))
    if plot_path is not None:
        plot_preflight(result, plot_path)
        print(f"wrote {plot_path}")
    return EXIT_OK if result.passed else EXIT_PREFLIGHT_FAILED


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="puppetrig", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)

    check = sub.add_parser("check", help="validate a rig or a show file",
                           description="Validate a rig (and print its bone table) or a show against its rig "
                                       "(and print its tracks, duration and peak speed and acceleration).")
    check.add_argument("file", help="a rig or show YAML file")
    check.add_argument("--rig", help="the rig to check a show against (default: the show's `rig:`)")
    check.add_argument("--sim", action="store_true",
                       help="also play the show on the MuJoCo puppet and report tracking error, torque against "
                            "stall, saturation, range hits and self-collisions; exit 1 when a threshold of the "
                            "rig's `preflight:` block is crossed")
    check.add_argument("--plot", metavar="PNG", help="with --sim: draw goal vs simulated angle and torque per joint")
    check.set_defaults(func=cmd_check)

    _add_play(sub)
    from sim.export_cli import add_sim_parser

    add_sim_parser(sub)
    from controller.bus_cli import add_bus_parsers

    add_bus_parsers(sub)
    from sim.virtual_bus import add_emulate_parser

    add_emulate_parser(sub)
    from controller.live_cli import add_live_parser

    add_live_parser(sub)
    from controller.calibrate_cli import add_calibrate_parser

    add_calibrate_parser(sub)
    from controller.import_cli import add_import_parser

    add_import_parser(sub)
    from controller.preview_cli import add_preview_parser, add_weights_parser

    add_preview_parser(sub)
    add_weights_parser(sub)
    return parser


def _add_play(sub) -> None:
    from controller.play_cli import add_play_parser

    add_play_parser(sub)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        for line in exc.problems:
            print(line, file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
