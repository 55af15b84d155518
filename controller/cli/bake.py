"""`puppetrig bake SHOW --out DIR`: a show baked into C firmware that plays it on a microcontroller, no computer.

The show runs offline through the command stream (the rig's limits and control rate, no hardware); each joint's
limited goals, in servo ticks, are stored as fixed-point cubic Hermite segments that decode to within one tick
of every control tick, and as exact runs where the show rides the rig's limits, so that the board's limiter,
held to the rig's limits in every phase, passes every decoded goal unchanged. DIR gets the portable C player
(decoder, limiter in ticks, soft start, Protocol 2.0, watchdog, trigger, on_stop), the show data as C source,
the target's main (a POSIX program for a serial port or `puppetrig emulate`'s pseudo-terminal, or an Arduino
sketch for OpenCR or an ESP32) and a README for flashing.
A show that will not fit the target's flash, or does not match its rig, is refused (exit 2) before anything is
written.
"""

from __future__ import annotations

import argparse
import re

from kinematics import ConfigError

TRIGGER_FORM = re.compile(r"^(always|serial|pin:\d{1,3})$")


def add_bake_parser(sub) -> None:
    from controller.bake import TARGETS

    bake = sub.add_parser("bake", help="bake a show into C firmware that plays it on a microcontroller",
                          description=__doc__.split("\n\n", 1)[1], formatter_class=argparse.RawDescriptionHelpFormatter)
    bake.add_argument("show", metavar="SHOW", help="the show YAML file")
    bake.add_argument("--rig", help="bake for this rig instead of the show's `rig:`")
    bake.add_argument("--out", required=True, metavar="DIR", help="the folder to write the player into")
    bake.add_argument("--target", default="posix", choices=TARGETS,
                      help="posix: a host program (serial port or pseudo-terminal); opencr: an OpenCR 1.0 sketch "
                           "(its DXL port); esp32: an ESP32 sketch (a UART with a half-duplex direction pin) "
                           "(default: posix)")
    bake.add_argument("--trigger", default="always", metavar="always|serial|pin:N",
                      help="when the show starts: at power-up (always), on a 'g' over the serial console, or "
                           "when input pin N goes low (a button to ground) (default: always)")
    bake.add_argument("--loop", action="store_true", help="play the show again after it ends (after the next "
                                                          "trigger unless --trigger always)")
    bake.set_defaults(func=cmd_bake)


def _check_trigger(trigger: str, target: str) -> None:
    if not TRIGGER_FORM.match(trigger):
        raise ConfigError([f"--trigger: {trigger!r} is not a trigger; use always, serial or pin:N (N a pin number)"])
    if trigger.startswith("pin:") and target == "posix":
        raise ConfigError(["--trigger: a pin trigger needs a board (--target opencr or esp32); a POSIX player "
                           "takes 'g' on its standard input with --trigger serial"])


def cmd_bake(args) -> int:
    from pathlib import Path

    from controller.bake import bake, build_command, check_fits, write_sources
    from controller.cli.outputs import check_output_folder
    from controller.cli.shows import load_show_for_cli as load_show  # makes from_audio tracks

    out = check_output_folder("--out", args.out)
    _check_trigger(args.trigger, args.target)
    show = load_show(args.show, rig_path=args.rig)
    if Path(out).resolve() == show.path.parent.resolve():
        raise ConfigError([f"--out: {out}: is the show's own folder; name a folder for the player, such as baked/"])
    baked = bake(show)
    check_fits(baked, args.target)
    written = write_sources(baked, out, args.target, trigger=args.trigger, loop=args.loop)
    rig = show.rig
    minutes = baked.n_ticks * rig.dt / 60.0
    print(f"{show.name}: {rig.n_joints} servos, {baked.n_ticks} ticks at {rig.control_rate_hz:g} Hz "
          f"({minutes * 60:.2f} s), trigger {args.trigger}{', looped' if args.loop else ''}")
    print(f"show data: {baked.data_bytes} bytes, {baked.bytes_per_servo_minute:.0f} bytes per servo-minute "
          f"(a 30 fps sample table takes ~10800)")
    for name, size in zip(rig.joint_names, (len(s) for s in baked.streams)):
        print(f"  {name}: {size} bytes")
    print(f"wrote {len(written)} files in {out}")
    if args.target == "posix":
        print("build:")
        print(f"  {build_command(Path(out))}")
        print(f"run against emulated servos:  puppetrig emulate {rig.path}  (prints a port), then")
        print(f"  {Path(out) / 'puppetrig_show'} --port PORT")
    else:
        print(f"flash: open {Path(out) / 'puppetrig_show' / 'puppetrig_show.ino'} in the Arduino IDE "
              f"(see {Path(out) / 'README.md'})")
    return 0
