"""One joint's calibration from hand-moved servos: raw ticks in, a frozen `JointCalibration` out.

Data form: raw Present Position ticks (the servo's own frame, before the rig's `ServoMap`), floats;
one rest reading, one reading after a move the positive way, and a sweep (N,) end to end. Out comes
a frozen `JointCalibration` (zero_ticks, direction, range_deg, reached_deg), which
`controller.calibration.rig_text` writes into the rig file.

Raw ticks are read through the backend's public API: ``read_state()`` gives the map's angles, and the
map is affine, so `ServoMap.raw_ticks` gives the Present Position back exactly (`read_raw_ticks`). No
second port, no private SDK calls.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from kinematics import ConfigError
from kinematics.servos import ServoModel

#: A move the positive way must turn the joint at least this far, so noise and backlash (a few
#: ticks, well under a degree) cannot flip the direction.
MIN_POSITIVE_MOVE_DEG = 5.0

#: The proposed range stays this far inside what the sweep reached: the hand-found ends are hard
#: stops or cable limits, and the servo should never drive into them.
RANGE_MARGIN_DEG = 3.0

#: Narrowest range worth proposing; less means the sweep did not really go end to end.
MIN_RANGE_DEG = 2.0


@dataclass(frozen=True)
class JointCalibration:
    """What a calibration found for one joint.

    zero_ticks : raw ticks at the rest pose (joint angle 0).
    direction : +1 when positive joint angles raise the servo's ticks, -1 when they lower them.
    range_deg : (min, max) whole degrees, ``RANGE_MARGIN_DEG`` inside the reach, within the servo's travel.
    reached_deg : (min, max) joint degrees the sweep actually reached.
    """

    zero_ticks: int
    direction: int
    range_deg: tuple[int, int]
    reached_deg: tuple[float, float]


def calibrate_joint(raw_ticks_rest: float, raw_ticks_positive: float, raw_ticks_sweep, servo_model: ServoModel,
                    gear_ratio: float = 1.0, joint_name: str = "joint",
                    margin_deg: float = RANGE_MARGIN_DEG) -> JointCalibration:
    """Zero, direction and a proposed range from raw ticks.

    raw_ticks_sweep : (N,) float, N >= 1, Present Position samples while the joint was swept end to end.
    Raises `ConfigError` (one line, naming `joint_name` and a next step) on a move too small to trust,
    a rest pose outside the servo's position-mode travel, or a sweep too narrow for a range.
    """
    sweep = np.asarray(raw_ticks_sweep, dtype=float)
    if sweep.ndim != 1 or sweep.size == 0:
        raise ValueError(f"raw_ticks_sweep: expected (N,) with N >= 1, got shape {sweep.shape}")
    if not gear_ratio > 0:
        raise ValueError(f"gear_ratio: {gear_ratio} must be positive")
    ticks_per_deg = servo_model.resolution_ticks / 360.0 * gear_ratio
    zero = int(round(float(raw_ticks_rest)))
    if not servo_model.position_min_ticks <= zero <= servo_model.position_max_ticks:
        raise ConfigError([f"{joint_name}: the rest pose reads tick {zero}, outside the {servo_model.name}'s "
                           f"{servo_model.position_min_ticks}..{servo_model.position_max_ticks} in position mode; "
                           "re-seat the horn nearer the middle of its turn and calibrate again"])
    moved_deg = (float(raw_ticks_positive) - float(raw_ticks_rest)) / ticks_per_deg
    if abs(moved_deg) < MIN_POSITIVE_MOVE_DEG:
        raise ConfigError([f"{joint_name}: the positive move turned it only {abs(moved_deg):.1f} deg "
                           f"(needs {MIN_POSITIVE_MOVE_DEG:g} or more); move it further the positive way, "
                           "a good 20 deg"])
    direction = 1 if moved_deg > 0 else -1
    samples = np.concatenate([sweep, [float(raw_ticks_rest), float(raw_ticks_positive)]])
    angles = (samples - zero) / (direction * ticks_per_deg)
    reached = (float(angles.min()), float(angles.max()))
    # The servo's position-mode travel, in joint degrees: load_rig refuses a range beyond it.
    ends = (np.array([servo_model.position_min_ticks, servo_model.position_max_ticks]) - zero) / (direction * ticks_per_deg)
    lo = max(math.ceil(reached[0] + margin_deg - 1e-9), math.ceil(ends.min() - 1e-9))
    hi = min(math.floor(reached[1] - margin_deg + 1e-9), math.floor(ends.max() + 1e-9))
    if hi - lo < MIN_RANGE_DEG:
        raise ConfigError([f"{joint_name}: the sweep reached only {reached[0]:.1f}..{reached[1]:.1f} deg, too "
                           f"little for a range {margin_deg:g} deg inside it; sweep it from one end to the other"])
    return JointCalibration(zero_ticks=zero, direction=direction, range_deg=(int(lo), int(hi)), reached_deg=reached)


def read_raw_ticks(backend) -> np.ndarray:
    """Present Position (J,) float raw ticks of an open `DynamixelBackend` (or `MockBackend`), rig joint order.

    Inverts the backend's affine map on ``read_state().position``; exact to float rounding.
    """
    return backend.map.raw_ticks(backend.read_state().position)
