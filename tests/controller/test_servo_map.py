"""Radians <-> ticks against hand-worked values, and the joint range as the servo's position limits."""

import math

import numpy as np
import pytest
import yaml
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.dynamixel.servo_map import ServoMap
from kinematics import rig_from_dict

from ..kinematics.rigs import CONFIGS


def arm(direction=1, gear=1.0, zero=2048):
    data = yaml.safe_load((CONFIGS / "rigs" / "arm3.yaml").read_text())
    servo = data["bones"][2]["joint"]["servo"]
    servo.update(direction=direction, gear_ratio=gear, zero_ticks=zero)
    return rig_from_dict(data)


def test_ticks_by_hand():
    rig = arm(direction=-1, gear=2.0, zero=3100)
    m = ServoMap.from_rig(rig)
    # Elbow at +45 deg, reversed, 2:1 gearing: the servo turns -90 deg = -1024 ticks from 3100;
    # the wrist (direct) at 90 deg is a quarter turn, +1024 ticks from 2048.
    ticks = m.to_ticks(np.radians([0, 45, 90]))
    assert ticks.tolist() == [2048, 3100 - 1024, 2048 + 1024]
    np.testing.assert_allclose(m.to_angles(ticks), np.radians([0, 45, 90]), atol=1e-12)


def test_round_trip_within_half_a_tick():
    rig = arm(gear=1.5, zero=1200)
    m = ServoMap.from_rig(rig)
    rng = np.random.default_rng(0)
    angles = rng.uniform(rig.lower, rig.upper, size=(100, rig.n_joints))
    back = m.to_angles(m.to_ticks(angles))
    assert np.all(np.abs(back - angles) <= 0.5 * 2 * math.pi / 4096 / np.abs(m.turns_ratio) + 1e-15)


def test_position_limits_are_the_range_rounded_inward():
    rig = arm(direction=-1)
    m = ServoMap.from_rig(rig)
    lo, hi = m.position_limits(rig)
    # elbow -10..135 deg reversed: ticks 2048 - 135*4096/360 = 512 .. 2048 + 10*4096/360 = 2161.78 -> 2161
    assert (lo[1], hi[1]) == (512, 2161)
    inside = m.to_angles(np.stack([lo, hi]))
    assert np.all(inside.min(0) >= rig.lower - 1e-12) and np.all(inside.max(0) <= rig.upper + 1e-12)


def test_velocity_units():
    rig = arm(direction=-1, gear=2.0, zero=3100)
    m = ServoMap.from_rig(rig)
    # 100 units of 0.229 rpm on a reversed 2:1 elbow: the joint turns at -22.9/2 rpm.
    rad_s = m.velocity_to_rad_s(np.array([0, 100, 0]), 0.229)
    assert math.isclose(rad_s[1], -22.9 / 2 * 2 * math.pi / 60, rel_tol=1e-12)


def test_raw_ticks_by_hand():
    rig = arm(direction=-1, gear=2.0, zero=3100)
    m = ServoMap.from_rig(rig)
    # The elbow, reversed at 2:1, turns its servo 2 * 4096 / 2pi ticks a radian, downward: 0.1 rad is
    # 4096 * 0.1 / pi = 130.3797... ticks below 3100, not rounded; the wrist at -0.25 turn is 2048 - 1024.
    raw = m.raw_ticks([0.0, 0.1, -math.pi / 2])
    assert raw.dtype == np.float64
    np.testing.assert_allclose(raw, [2048.0, 3100 - 409.6 / math.pi, 1024.0], rtol=0, atol=1e-9)
    # Beyond the servo's travel it is not clipped either (a hand can push a limp joint there).
    assert m.raw_ticks([0.0, -4.0, 0.0])[1] == pytest.approx(3100 + 4 * 4096 / math.pi)


@settings(max_examples=60, deadline=None)
# The elbow's -10..135 deg must fit the servo's 0..4095 ticks (load_rig refuses it otherwise): gear <= 1 and
# a zero near the middle keep 135 deg within 1536 ticks of it.
@given(direction=st.sampled_from([-1, 1]), gear=st.floats(0.25, 1.0), zero=st.integers(1600, 2450),
       angles=st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3))
def test_raw_ticks_is_the_affine_map_that_to_angles_and_to_ticks_share(direction, gear, zero, angles):
    m = ServoMap.from_rig(arm(direction=direction, gear=gear, zero=zero))
    raw = m.raw_ticks(angles)
    # The elbow by the formula of the module docstring, written out: z + d * g * theta * n / 2pi.
    assert raw[1] == pytest.approx(zero + direction * gear * angles[1] * 4096 / (2 * math.pi), abs=1e-9)
    np.testing.assert_allclose(m.to_angles(raw), angles, rtol=0, atol=1e-12)
    assert m.to_ticks(angles).tolist() == np.clip(np.rint(raw), m.min_ticks, m.max_ticks).astype(int).tolist()
    # (..., J) in, (..., J) out: a batch of frames is each frame on its own.
    batch = np.stack([angles, np.zeros(3), np.negative(angles)])
    np.testing.assert_array_equal(m.raw_ticks(batch)[0], raw)
