"""Backends by name, imported only when chosen (mujoco and dynamixel_sdk are heavy).

A rig with several buses (`buses:`) gets one bus backend a bus, side by side
(`controller.dynamixel.buses`), on ``dynamixel`` and ``mock`` alike; ``--port`` then names the bus it
moves: ``--port left=/dev/ttyUSB2,right=/dev/ttyUSB3``.
"""

from __future__ import annotations

from kinematics import ConfigError, Rig

from controller.backend import Backend, DryBackend

BACKENDS = ("dry", "sim", "mock", "dynamixel")


def add_backend_arguments(parser) -> None:
    """--backend, --port and --baud, as every command that drives a puppet takes them."""
    parser.add_argument("--backend", choices=BACKENDS, default="dry",
                        help="dry: no hardware, goals reached at once; sim: the MuJoCo puppet; mock: the dynamixel "
                             "code on emulated servos; dynamixel: real servos (default: dry)")
    parser.add_argument("--port", help="with --backend dynamixel: the serial port (default: the rig's bus.port); "
                                       "on a rig of several buses NAME=PORT[,NAME=PORT...]")
    parser.add_argument("--baud", type=int, help="with --backend dynamixel: the baud rate (default: the rig's)")


def make_backend(name: str, rig: Rig, port: str | None = None, baudrate: int | None = None) -> Backend:
    """The backend called `name` for `rig`; `port` / `baudrate` override the rig's bus for `dynamixel`."""
    if name == "dry":
        return DryBackend(rig)
    if name == "sim":
        from sim.backend import SimBackend

        return SimBackend(rig)
    if name == "mock":
        from sim.mock_backend import mock_backend

        return mock_backend(rig)
    if name == "dynamixel":
        from controller.dynamixel.bus import DynamixelBackend
        from controller.dynamixel.buses import dynamixel_backend

        return dynamixel_backend(rig, DynamixelBackend, bus_ports(rig, port), baudrate)
    raise ValueError(f"unknown backend {name!r} (choose from {', '.join(BACKENDS)})")


def bus_ports(rig: Rig, port: str | None) -> dict[str, str]:
    """--port as {bus name: port}: a plain path for a one-bus rig; NAME=PORT pairs, comma-separated, where it
    has several (a ConfigError naming the allowed names otherwise)."""
    names = rig.bus_names
    if not port:
        return {}
    if len(names) == 1 and "=" not in port:
        return {names[0]: port}
    ports = {}
    for pair in port.split(","):
        name, sep, path = pair.strip().partition("=")
        if not sep or not path or name not in names:
            raise ConfigError([f"--port: {pair.strip()!r}: give NAME=PORT for each bus to move, comma-separated "
                               f"(buses of rig {rig.name}: {', '.join(names)})"])
        ports[name] = path
    return ports
