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

Every command takes --help. Exit status: 0 fine, 1 a preflight (check --sim) or a strain check (check --strain)
failed, 2 a bad file, argument or output path (checked before anything runs), 3 a start refused (a servo far
outside its range), 4 a bus or servo fault, 5 the timecode master a play chased (--chase) stopped or went silent
past the freewheel time before the show's end, 130 / 143 stopped by Ctrl-C / SIGTERM (one line; files are
written whole or not at all).
"""

from __future__ import annotations

import argparse
import importlib
import signal
import sys
import threading
from contextlib import contextmanager

from kinematics import ConfigError

EXIT_BAD_INPUT = 2

#: Commands that take SIGINT / SIGTERM themselves (brake, the rig's on_stop, the emulator closed) and say
#: how they stopped. Every other command moves no servo: `main` stops it with one line and 130 / 143.
OWN_SIGNALS = frozenset({"play", "live", "calibrate", "emulate"})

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
    "weights": ("controller.cli.weights", "add_weights_parser", "compute a rig's skin weights and save them (.npz)"),
    "jaw": ("controller.cli.jaw", "add_jaw_parser", "write a jaw track that follows a voice recording"),
    "bake": ("controller.cli.bake", "add_bake_parser",
             "bake a show into C firmware that plays it on a microcontroller, no computer needed"),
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


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised like Ctrl-C's KeyboardInterrupt, so that the same `finally` blocks clean up
    (`kinematics.files.atomic_path` removes its temporary file) and nothing half-written is left."""

    signum = signal.SIGTERM


def _raise_terminated(signum, frame):
    raise Terminated()


@contextmanager
def _sigterm_raises():
    """SIGTERM raises `Terminated` inside the block (SIGINT raises KeyboardInterrupt already)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGTERM, _raise_terminated)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interruption(exc: BaseException) -> KeyboardInterrupt | None:
    """The Ctrl-C / SIGTERM behind `exc`, if one is in its chain (a writer that failed as the signal
    reached it and its child process, an ffmpeg say, turned into a one-line ConfigError)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def _interrupted(command: str, stop: KeyboardInterrupt) -> int:
    signum = getattr(stop, "signum", signal.SIGINT)
    how = "Ctrl-C (SIGINT)" if signum == signal.SIGINT else signal.Signals(signum).name
    print(f"{command}: interrupted by {how}; stopped before the end, no file half-written", file=sys.stderr)
    return 128 + signum


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(_command_in(argv)).parse_args(argv)
    if args.command in OWN_SIGNALS:
        try:
            return args.func(args)
        except ConfigError as exc:
            return _bad_input(exc)
    try:
        with _sigterm_raises():
            return args.func(args)
    except ConfigError as exc:
        stop = _interruption(exc)
        return _bad_input(exc) if stop is None else _interrupted(args.command, stop)
    except KeyboardInterrupt as stop:
        return _interrupted(args.command, stop)


def _bad_input(exc: ConfigError) -> int:
    for line in exc.problems:
        print(line, file=sys.stderr)
    return EXIT_BAD_INPUT


if __name__ == "__main__":
    sys.exit(main())
