"""Backends by name, imported only when chosen (mujoco and dynamixel_sdk are heavy)."""

from __future__ import annotations

from kinematics import Rig

from controller.backend import Backend, DryBackend

BACKENDS = ("dry", "sim", "mock", "dynamixel")


def add_backend_arguments(parser) -> None:
    """--backend, --port and --baud, as every command that drives a puppet takes them."""
    parser.add_argument("--backend", choices=BACKENDS, default="dry",
                        help="dry: no hardware, goals reached at once; sim: the MuJoCo puppet; mock: the dynamixel "
                             "code on emulated servos; dynamixel: real servos (default: dry)")
    parser.add_argument("--port", help="with --backend dynamixel: the serial port (default: the rig's bus.port)")
    parser.add_argument("--baud", type=int, help="with --backend dynamixel: the baud rate (default: the rig's)")


def make_backend(name: str, rig: Rig, port: str | None = None, baudrate: int | None = None) -> Backend:
    """The backend called `name` for `rig`; `port` / `baudrate` override the rig's bus for `dynamixel`."""
    if name == "dry":
        return DryBackend(rig)
    if name == "sim":
        from sim.backend import SimBackend

        return SimBackend(rig)
    if name == "mock":
        from sim.mock_backend import MockBackend

        return MockBackend(rig)
    if name == "dynamixel":
        from controller.dynamixel.bus import DynamixelBackend

        return DynamixelBackend(rig, port=port, baudrate=baudrate)
    raise ValueError(f"unknown backend {name!r} (choose from {', '.join(BACKENDS)})")
