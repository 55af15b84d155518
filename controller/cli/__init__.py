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
import importlib
import sys

from kinematics import ConfigError

EXIT_BAD_INPUT = 2

#: Every command: name -> (module, the function that adds its parser, the one-line help).
#: Registered by name: only the command being run is imported (`puppetrig check` must not pay for
#: mujoco, trimesh, viser or numba), so the help lines live here rather than in the modules.
COMMANDS: dict[str, tuple[str, str, str]] = {
    "check": ("controller.cli.check", "add_check_parser", "validate a rig or a show file"),
    "play": ("controller.cli.play", "add_play_parser", "play a show on a backend"),
    "sim": ("controller.cli.sim_export", "add_sim_parser", "the MuJoCo model of a rig"),
    "scan": ("controller.cli.bus", "add_scan_parser", "find the servos on a bus (broadcast ping across baud rates)"),
    "reboot": ("controller.cli.bus", "add_reboot_parser", "reboot a servo to clear a latched hardware error"),
    "emulate": ("controller.cli.emulate", "add_emulate_parser",
                "serve a virtual Dynamixel bus for a rig on a pseudo-terminal"),
    "live": ("controller.cli.live", "add_live_parser", "puppeteer a rig live: a browser desk, OSC and MIDI"),
    "calibrate": ("controller.cli.calibrate", "add_calibrate_parser",
                  "find each joint's zero, direction and range by hand, torque off; then a slow dry run"),
    "import": ("controller.cli.import_gltf", "add_import_parser",
               "import a skinned glTF model (.glb / .gltf) as a rig, shell mesh, weights and shows"),
    "preview": ("controller.cli.preview", "add_preview_parser",
                "render or export the puppet's skinned shell over a show"),
    "weights": ("controller.cli.preview", "add_weights_parser", "compute a rig's skin weights and save them (.npz)"),
}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The `puppetrig` parser; only `command`'s module is imported (None: none, for the top-level help).

    The other commands get a placeholder subparser with their help line, so `puppetrig --help` lists them
    all and an unknown command is still argparse's own error.
    """
    parser = argparse.ArgumentParser(prog="puppetrig", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name, (module, adder, help_line) in COMMANDS.items():
        if name == command:
            getattr(importlib.import_module(module), adder)(sub)
        else:
            sub.add_parser(name, help=help_line, add_help=False)
    return parser


def _command_in(argv: list[str]) -> str | None:
    """The command word of `argv` (the first argument that is a command's name), or None."""
    for arg in argv:
        if not arg.startswith("-"):
            return arg if arg in COMMANDS else None
    return None


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(_command_in(argv)).parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        for line in exc.problems:
            print(line, file=sys.stderr)
        return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
