"""`puppetrig scan` and `puppetrig reboot`: finding servos on a bus and clearing a latched error."""

from __future__ import annotations

import sys

from controller.dynamixel.tables import BAUD_RATE_BY_CODE

#: Scanned first: ROBOTIS's factory 57600, then the rates puppets run at.
SCAN_ORDER = (57600, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 115200, 9600)


def add_scan_parser(sub) -> None:
    scan = sub.add_parser("scan", help="find the servos on a bus (broadcast ping across baud rates)",
                          description="Broadcast-ping every baud rate and print each servo's ID, model, "
                                      "firmware and baud, and a rig snippet for them.")
    scan.add_argument("--port", action="append", metavar="PORT",
                      help="serial port (repeatable: each is scanned in turn; default: the --rig's buses, "
                           "else /dev/ttyUSB0)")
    scan.add_argument("--rig", help="scan the ports of this rig's buses (`bus:` or `buses:`)")
    scan.add_argument("--baud", type=int, action="append", metavar="B",
                      help="scan only this baud rate (repeatable; default: all the servos support)")
    scan.set_defaults(func=cmd_scan)


def add_reboot_parser(sub) -> None:
    reboot = sub.add_parser("reboot", help="reboot a servo to clear a latched hardware error",
                            description="Reboot the servo of one joint (its torque comes back off).")
    reboot.add_argument("rig", help="the rig file")
    reboot.add_argument("--joint", required=True, help="the joint whose servo to reboot")
    reboot.add_argument("--port", help="serial port (default: the port of the joint's bus)")
    reboot.set_defaults(func=cmd_reboot)


def cmd_scan(args) -> int:
    from kinematics import ConfigError

    from controller.backend import BackendError
    from controller.dynamixel.scan import scan

    bauds = args.baud or list(SCAN_ORDER)
    bad = [b for b in bauds if b not in BAUD_RATE_BY_CODE.values()]
    if bad:
        raise ConfigError([f"--baud: {bad[0]} is not a Dynamixel baud rate "
                           f"(allowed: {', '.join(map(str, sorted(BAUD_RATE_BY_CODE.values())))})"])
    buses = _ports_to_scan(args)
    several = len(buses) > 1
    found, failed = {}, False
    for name, port in buses.items():
        try:
            found[name] = scan(port, bauds)
        except BackendError as exc:  # one port gone: said, and the others still scanned
            print(str(exc), file=sys.stderr)
            failed = True
            continue
        if several:
            print(f"bus {name}: {port}")
        if not found[name]:
            print(f"no servos answered on {port} at {', '.join(map(str, bauds))} baud")
            continue
        print(f"{'id':>4}  {'model':<12} {'firmware':>8}  {'baud':>8}")
        for s in found[name]:
            print(f"{s.id:>4}  {s.model_name:<12} {s.firmware:>8}  {s.baudrate:>8}")
    if not any(found.values()):
        return 4 if failed else 1
    _print_snippet(found, buses)
    return 4 if failed else 0


def _ports_to_scan(args) -> dict[str, str]:
    """{bus name: port}: the --port ports (named bus1, bus2, ... where there are several), or the --rig's buses."""
    if args.rig is not None and not args.port:
        from kinematics import load_rig

        return {bus.name: bus.port for bus in load_rig(args.rig).buses}
    ports = list(dict.fromkeys(args.port or ["/dev/ttyUSB0"]))  # a port given twice is scanned once
    return {f"bus{i + 1}": port for i, port in enumerate(ports)} if len(ports) > 1 else {"bus": ports[0]}


def _print_snippet(found: dict, buses: dict[str, str]) -> None:
    print("\n# rig snippet: one joint per servo found; fill in names, axes and ranges")
    several = len(buses) > 1
    if several:  # IDs are unique per bus: each servo names the bus it answered on
        print("buses:")
        for name, servos in found.items():
            baud = f", baudrate: {servos[0].baudrate}" if servos else ""
            print(f"  {name}: {{port: {buses[name]}{baud}}}")
    for name, servos in found.items():
        bus = f"bus: {name}, " if several else ""
        for s in servos:
            print(f"      servo: {{{bus}id: {s.id}, model: {s.model_name}, direction: 1, zero_ticks: 2048, "
                  f"gear_ratio: 1.0}}   # at {s.baudrate} baud")


def cmd_reboot(args) -> int:
    from kinematics import ConfigError, load_rig

    from controller.backend import BackendError
    from controller.dynamixel.scan import reboot

    rig = load_rig(args.rig)
    if args.joint not in rig.joint_names:
        raise ConfigError([f"--joint: no joint named {args.joint!r} in rig {rig.name} "
                           f"(joints: {', '.join(rig.joint_names)})"])
    servo = rig.joints[rig.joint_index(args.joint)].servo
    try:
        bus = rig.on_bus(servo.bus) if len(rig.bus_names) > 1 else rig  # the joint's own bus
        reboot(args.port or bus.bus_port, bus.bus_baudrate, servo.id)
    except BackendError as exc:
        print(str(exc), file=sys.stderr)
        return 4
    print(f"rebooted servo {servo.id} ({args.joint}); its torque is off until a show or `live` turns it on")
    return 0
