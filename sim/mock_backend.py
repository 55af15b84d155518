"""The ``mock`` backend: the real ``dynamixel`` backend (dynamixel-sdk, every byte of Protocol 2.0)
talking to emulated servos on a pseudo-terminal (`sim.virtual_bus.VirtualBus`).

Nothing is stubbed between the player and the emulated servos: the same code path as real hardware,
so a show that plays on ``mock`` exercises the bus code a real puppet will run. With ``physics`` (the
default) the servos are moved by the rig's MuJoCo model in the emulator process
(`sim.mujoco_motion.MujocoMotion`): present positions lag their goals, sag under gravity and stall at
the servo's torque, and torque off drops a joint. Without it each servo follows its trapezoidal
profile exactly (`sim.servo_emulator.ProfileMotion`), which is faster and load-free.
"""

from __future__ import annotations

from controller.dynamixel.bus import DynamixelBackend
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
