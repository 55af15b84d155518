"""`puppetrig check RIG|SHOW`: validate a rig (its bone table) or a show against its rig; `--sim` preflights it."""

from __future__ import annotations

import math
import sys
from pathlib import Path

from kinematics import ConfigError, Rig, load_rig
from kinematics.config import load_yaml

EXIT_OK, EXIT_PREFLIGHT_FAILED = 0, 1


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
        from controller.cli.show_report import show_report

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
    check.add_argument("--plot", metavar="PNG", help="with --sim: draw goal vs simulated angle and torque per joint")
    check.set_defaults(func=cmd_check)
