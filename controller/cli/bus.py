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
    scan.add_argument("--port", default="/dev/ttyUSB0", help="serial port (default /dev/ttyUSB0)")
    scan.add_argument("--baud", type=int, action="append", metavar="B",
                      help="scan only this baud rate (repeatable; default: all the servos support)")
    scan.set_defaults(func=cmd_scan)


def add_reboot_parser(sub) -> None:
    reboot = sub.add_parser("reboot", help="reboot a servo to clear a latched hardware error",
                            description="Reboot the servo of one joint (its torque comes back off).")
    reboot.add_argument("rig", help="the rig file")
    reboot.add_argument("--joint", required=True, help="the joint whose servo to reboot")
    reboot.add_argument("--port", help="serial port (default: the rig's bus.port)")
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
    try:
        found = scan(args.port, bauds)
    except BackendError as exc:
        print(str(exc), file=sys.stderr)
        return 4
    if not found:
        print(f"no servos answered on {args.port} at {', '.join(map(str, bauds))} baud")
        return 1
    print(f"{'id':>4}  {'model':<12} {'firmware':>8}  {'baud':>8}")
    for s in found:
        print(f"{s.id:>4}  {s.model_name:<12} {s.firmware:>8}  {s.baudrate:>8}")
    print("\n# rig snippet: one joint per servo found; fill in names, axes and ranges")
    for s in found:
        print(f"      servo: {{id: {s.id}, model: {s.model_name}, direction: 1, zero_ticks: 2048, gear_ratio: 1.0}}"
              f"   # at {s.baudrate} baud")
    return 0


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
        reboot(args.port or rig.bus_port, rig.bus_baudrate, servo.id)
    except BackendError as exc:
        print(str(exc), file=sys.stderr)
        return 4
    print(f"rebooted servo {servo.id} ({args.joint}); its torque is off until a show or `live` turns it on")
    return 0
