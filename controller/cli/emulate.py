"""`puppetrig emulate RIG`: serve the rig's servos on a virtual Protocol 2.0 bus (a pseudo-terminal).

``python -m controller.cli.emulate RIG ...`` is ``puppetrig emulate RIG ...``.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time

from sim.virtual_bus import VirtualBus, VirtualBusError

EXIT_OK, EXIT_BAD_INPUT, EXIT_FAILED = 0, 2, 1
DELAYED_REPLIES = 8  # --fault delay: how many of the servo's next replies come late


def _add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("rig", help="the rig YAML file whose servos to emulate")
    parser.add_argument("--baud", type=int, default=None, metavar="B",
                        help="the servos' baud rate in bps (default: the rig's bus.baudrate)")
    parser.add_argument("--latency-ms", type=float, default=0.0, metavar="X",
                        help="USB adapter latency added to every reply, in ms (default 0; an FTDI's default is 16)")
    parser.add_argument("--instant", action="store_true",
                        help="answer at once instead of taking a real bus's wire time")
    parser.add_argument("--fault", action="append", default=[], metavar="KIND:ID[:VALUE]@T",
                        help="inject a fault T seconds after the start (repeatable): vanish:ID, reappear:ID, "
                             "drop:ID[:COUNT], corrupt-crc:ID[:COUNT], delay:ID:MS (its next 8 replies MS late), "
                             "heat:ID:DEG_C, "
                             "hardware-error:ID:BITS (overload=32, overheating=4, input voltage=1, "
                             "encoder=8, electrical shock=16); e.g. --fault vanish:2@5")
    parser.set_defaults(func=cmd_emulate)


#: --fault kinds -> (VirtualBus method, whether VALUE is required, VALUE's type)
_CLI_FAULTS = {"vanish": ("vanish", False, None), "reappear": ("reappear", False, None),
               "drop": ("drop_replies", False, int), "corrupt-crc": ("corrupt_next_crc", False, int),
               "delay": ("delay_replies", True, float),
               "heat": ("heat", True, float), "hardware-error": ("raise_hardware_error", True, int)}


def parse_fault(text: str) -> tuple[float, str, tuple]:
    """``"heat:2:85@3.5"`` -> (3.5, "heat", (2, 85.0)); a ConfigError naming the flag otherwise."""
    from kinematics import ConfigError

    def bad(why: str):
        return ConfigError([f"--fault {text}: {why} (form KIND:ID[:VALUE]@T, kinds: {', '.join(_CLI_FAULTS)})"])

    spec, at, when = text.partition("@")
    parts = spec.split(":")
    if not at or parts[0] not in _CLI_FAULTS or len(parts) not in (2, 3):
        raise bad("not a fault")
    method, needs_value, kind = _CLI_FAULTS[parts[0]]
    try:
        t_s, servo_id = float(when), int(parts[1])
        value = kind(parts[2]) if len(parts) == 3 and kind else None
    except ValueError:
        raise bad("ID, VALUE and T must be numbers") from None
    if needs_value and value is None:
        raise bad(f"{parts[0]} needs a VALUE")
    if not t_s >= 0:
        raise bad("T must be 0 or more seconds")
    if parts[0] == "delay" and not 0 <= value <= 60_000:
        raise bad("a delay's MS must be 0..60000")
    return t_s, method, (servo_id,) if value is None else (servo_id, value)


def add_emulate_parser(sub) -> None:
    """Add ``emulate`` to the CLI's subparsers."""
    emulate = sub.add_parser("emulate", help="serve a virtual Dynamixel bus for a rig on a pseudo-terminal",
                             description="Emulate the rig's servos (Protocol 2.0, X-series control tables) on a "
                                         "pseudo-terminal that dynamixel-sdk opens like a U2D2. Prints the port "
                                         "path, then serves until Ctrl-C or SIGTERM.")
    _add_arguments(emulate)


def cmd_emulate(args) -> int:
    from kinematics import ConfigError, load_rig

    rig = load_rig(args.rig)
    if rig.n_joints == 0:
        raise ConfigError([f"{rig.path.name}: bones: the rig has no joints, so there are no servos to emulate"])
    if not args.latency_ms >= 0:
        raise ConfigError([f"--latency-ms: {args.latency_ms:g} must be 0 or more"])
    try:
        bus = VirtualBus.from_rig(rig, baud=args.baud or rig.bus_baudrate, wire_timing=not args.instant,
                                  latency_ms=args.latency_ms)
    except ConfigError:  # the rig's own (several buses): already one line
        raise
    except ValueError as exc:
        if args.baud:
            raise ConfigError([f"--baud: {exc}"]) from None
        raise ConfigError([f"{rig.path.name}: bus.baudrate: {exc} (or pass --baud)"]) from None
    baud = args.baud or rig.bus_baudrate
    faults = sorted(parse_fault(text) for text in args.fault)
    unknown = sorted({f[2][0] for f in faults} - {j.servo.id for j in rig.joints})
    if unknown:
        raise ConfigError([f"--fault: no servo {unknown[0]} on rig {rig.name}"])
    stop = threading.Event()
    previous = signal.signal(signal.SIGTERM, lambda signum, frame: stop.set())
    try:
        bus.start()
        started = time.monotonic()
        print(bus.port, flush=True)
        print(f"{rig.name}: servos {', '.join(map(str, bus.ids))} at {baud} bps on {bus.port}; Ctrl-C stops",
              file=sys.stderr, flush=True)
        while not stop.wait(min(0.25, max(0.0, faults[0][0] - (time.monotonic() - started))) if faults else 0.25):
            while faults and time.monotonic() - started >= faults[0][0]:
                t_s, method, fault_args = faults.pop(0)
                if method == "delay_replies":  # (id, ms): a train of late replies, as a busy host or adapter gives
                    bus.delay_replies(fault_args[1] / 1000.0, id=fault_args[0], count=DELAYED_REPLIES)
                else:
                    getattr(bus, method)(*fault_args)
                print(f"t={t_s:g} s: {method} {' '.join(map(str, fault_args))}", file=sys.stderr, flush=True)
            if not bus.alive:
                print("puppetrig emulate: the emulator process died", file=sys.stderr)
                return EXIT_FAILED
    except VirtualBusError as exc:
        print(f"puppetrig emulate: {str(exc).splitlines()[0]}", file=sys.stderr)
        return EXIT_FAILED
    except KeyboardInterrupt:
        pass  # Ctrl-C is how one stops it
    finally:
        bus.close()
        signal.signal(signal.SIGTERM, previous)
    return EXIT_OK


def main(argv: list[str] | None = None) -> int:
    """``python -m controller.cli.emulate RIG ...`` is ``puppetrig emulate RIG ...``."""
    from controller.cli import main as puppetrig

    return puppetrig(["emulate", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
