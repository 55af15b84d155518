"""The ``mock`` backend: the real ``dynamixel`` backend (dynamixel-sdk, every byte of Protocol 2.0)
talking to emulated servos on a pseudo-terminal (`sim.virtual_bus.VirtualBus`).

Nothing is stubbed between the player and the emulated servos: the same code path as real hardware,
so a show that plays on ``mock`` exercises the bus code a real puppet will run. With ``physics`` (the
default) the servos are moved by the rig's MuJoCo model in the emulator process
(`sim.mujoco_motion.MujocoMotion`): present positions lag their goals, sag under gravity and stall at
the servo's torque, and torque off drops a joint. Without it each servo follows its trapezoidal
profile exactly (`sim.servo_emulator.ProfileMotion`), which is faster and load-free.

A rig with several buses (`buses:`) gets one virtual bus per rig bus, each its own emulator process and
pseudo-terminal, behind the same side-by-side backend as real buses (`mock_backend`,
`controller.dynamixel.buses`). Each bus's physics is the rig's share on it (`Rig.on_bus`): the whole
puppet, with the joints of the other buses fixed at rest.
"""

from __future__ import annotations

from controller.backend import Backend
from controller.dynamixel.bus import DynamixelBackend
from controller.dynamixel.buses import dynamixel_backend
from kinematics import Rig

from sim.virtual_bus import VirtualBus


class MockBackend(DynamixelBackend):
    """`DynamixelBackend` on a `VirtualBus` of the rig's servos, started on open and stopped on close.

    physics : servos moved by MuJoCo (`MujocoMotion`) rather than by their profile alone.
    bus_options : passed to `VirtualBus.from_rig` (wire_timing, latency_ms, positions_ticks, motion);
        a ``motion`` given here replaces the one ``physics`` picks.
    """

    name = "mock"
    #: The emulator is a process of its own that a loaded host may not schedule for a while after it
    #: reported ready: open's first pings wait for it this long (a real fault still ends open, later).
    open_deadline_s = 10.0

    def __init__(self, rig: Rig, physics: bool = True, **bus_options):
        super().__init__(rig, port="(virtual bus not started)")
        self.physics = bool(physics)
        if self.physics and bus_options.get("motion") is None:
            from sim.mujoco_motion import MujocoMotion

            bus_options["motion"] = MujocoMotion(rig)
        self.motion = bus_options.get("motion")  # the factory the emulator runs; None: ProfileMotion
        self.bus = VirtualBus.from_rig(rig, **bus_options)

    def open(self) -> None:
        self.bus.start()
        self.port_path = self.bus.port
        super().open()

    def close(self) -> None:
        try:
            super().close()
        finally:
            self.bus.close()


def mock_backend(rig: Rig, physics: bool = True, **bus_options) -> Backend:
    """The ``mock`` backend for `rig`: a `MockBackend` on a one-bus rig; on several buses one a bus, side by side
    (`controller.dynamixel.buses.BusesBackend`). `bus_options` go to every bus's `VirtualBus.from_rig`."""
    return dynamixel_backend(rig, lambda share, port, baudrate: MockBackend(share, physics, **bus_options))
