"""A snapshot of live control, for a status line or a desk: what `LiveController.state()` returns.

Data form: angles (J,) float64 radians in rig joint order; counts as ints; `as_degrees` gives the
JSON-friendly form in degrees.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class LiveState:
    """A snapshot for a status line or a desk. Angles (J,) rad in rig joint order.

    present : read from the backend last tick. command : the last goal sent (the Limiter's output).
    target : what the inputs ask for (clamped into range). alarms : joint name -> latched error.
    """

    t_s: float
    mode: str
    present: np.ndarray
    command: np.ndarray
    target: np.ndarray
    alarms: dict[str, str] = field(default_factory=dict)
    watchdog: bool = False
    pose_moving: bool = False
    limp: np.ndarray | None = None  # (J,) bool, torque off
    temperature_c: np.ndarray | None = None  # (J,) the servos' last reported temperatures, where read
    playing: str = ""  # "pose" / a show's name, while one moves the puppet
    recording: bool = False
    ticks: int = 0
    late_ticks: int = 0
    skipped_ticks: int = 0
    inputs: int = 0
    ignored: int = 0
    rejected: int = 0  # inputs turned away: NaN, inf, not a number (`controller.live.tally`)
    clamped: int = 0  # inputs outside their joint's range, taken as the nearer end
    input_problems: dict[str, dict[str, int]] = field(default_factory=dict)  # {joint: {reason: count}}
    fault: str | None = None

    def as_degrees(self, joint_names) -> dict:
        """JSON-friendly form: {"joints": {name: {"present", "command", "target"} in degrees}, ...}."""
        joints = {name: {"present": float(np.degrees(self.present[j])),
                         "command": float(np.degrees(self.command[j])),
                         "target": float(np.degrees(self.target[j]))}
                  for j, name in enumerate(joint_names)}
        return {"t_s": self.t_s, "mode": self.mode, "joints": joints, "alarms": dict(self.alarms),
                "watchdog": self.watchdog, "pose_moving": self.pose_moving, "ticks": self.ticks,
                "late_ticks": self.late_ticks, "inputs": self.inputs, "ignored": self.ignored,
                "rejected": self.rejected, "clamped": self.clamped,
                "input_problems": {j: dict(n) for j, n in self.input_problems.items()}, "fault": self.fault}
