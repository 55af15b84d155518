"""Joint radians <-> servo ticks, vectorized over joints (and frames).

For joint j with servo direction d, gear ratio g, zero ticks z and resolution n ticks a turn::

    ticks = z + d · g · θ · n / 2π          θ = (ticks - z) / (d · g · n / 2π)

The joint range becomes each servo's Min/Max Position Limit (items 52/48), rounded inward, so the
servo itself refuses a goal the host must not send, whatever happens upstream.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kinematics import Rig
from kinematics.arrays import readonly


@dataclass(frozen=True, eq=False)
class ServoMap:
    """Per-joint affine maps, arrays (J,): zero_ticks, ticks_per_rad (signed by direction), and the servo ranges."""

    zero_ticks: np.ndarray
    ticks_per_rad: np.ndarray
    min_ticks: np.ndarray  # the servo's position mode range, (J,)
    max_ticks: np.ndarray
    resolution: np.ndarray  # ticks a turn, (J,)

    @classmethod
    def from_rig(cls, rig: Rig) -> "ServoMap":
        servos = [j.servo for j in rig.joints]
        return cls(
            zero_ticks=readonly([s.zero_ticks for s in servos]),
            ticks_per_rad=readonly([s.direction * s.gear_ratio * s.model.resolution_ticks / (2 * math.pi)
                                     for s in servos]),
            min_ticks=readonly([s.model.position_min_ticks for s in servos], int),
            max_ticks=readonly([s.model.position_max_ticks for s in servos], int),
            resolution=readonly([s.model.resolution_ticks for s in servos]))

    def raw_ticks(self, angles) -> np.ndarray:
        """Ticks (..., J) float for joint angles (..., J) radians, unrounded and unclipped: the exact inverse
        of `to_angles` (a Present Position read back through the map, for calibration)."""
        return self.zero_ticks + np.asarray(angles, dtype=float) * self.ticks_per_rad

    def to_ticks(self, angles) -> np.ndarray:
        """Goal ticks (..., J) int64 for joint angles (..., J) radians, rounded to the nearest tick."""
        return np.clip(np.rint(self.raw_ticks(angles)), self.min_ticks, self.max_ticks).astype(np.int64)

    def to_angles(self, ticks) -> np.ndarray:
        """Joint angles (..., J) radians for present ticks (..., J)."""
        return (np.asarray(ticks, dtype=float) - self.zero_ticks) / self.ticks_per_rad

    def velocity_to_rad_s(self, raw_velocity, unit_rpm: float) -> np.ndarray:
        """Present Velocity in the servo's unit (`unit_rpm` a count) to joint rad/s, direction and gearing applied."""
        servo_rad_s = np.asarray(raw_velocity, dtype=float) * unit_rpm * 2 * math.pi / 60.0
        return servo_rad_s / self.turns_ratio

    @property
    def turns_ratio(self) -> np.ndarray:
        """Signed servo turns per joint turn, direction · gear_ratio (J,)."""
        return self.ticks_per_rad * 2 * math.pi / self.resolution

    def position_limits(self, rig: Rig) -> tuple[np.ndarray, np.ndarray]:
        """Min and Max Position Limit ticks (J,) for the joint ranges, rounded inward."""
        a, b = self.raw_ticks(rig.lower), self.raw_ticks(rig.upper)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        # Inward: a limit never lets the servo turn past the range by a fraction of a tick.
        return (np.clip(np.ceil(lo - 1e-9), self.min_ticks, self.max_ticks).astype(np.int64),
                np.clip(np.floor(hi + 1e-9), self.min_ticks, self.max_ticks).astype(np.int64))
