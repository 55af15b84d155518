"""Per-joint torque (`Backend.torque(mask, on)`) on the sim, mock and dry backends."""

import math

import numpy as np
import pytest

from controller.backend import Backend, BackendError, DryBackend, joint_mask
from controller.dynamixel.tables import Item
from controller.live.controller import LiveController
from controller.clock import MonotonicClock
from controller.dynamixel.servo_map import ServoMap
from kinematics import load_rig
from sim.backend import SimBackend
from sim.mock_backend import MockBackend

from ..kinematics.rigs import CONFIGS

ARM3 = CONFIGS / "rigs" / "arm3.yaml"


def test_joint_mask_takes_masks_and_indices():
    assert joint_mask([1], 3).tolist() == [False, True, False]
    assert joint_mask(np.array([True, False, True]), 3).tolist() == [True, False, True]
    with pytest.raises(ValueError, match="shape"):
        joint_mask(np.array([True, False]), 3)
    with pytest.raises(ValueError, match="0..2"):
        joint_mask([3], 3)


def test_sim_limp_joint_sags_while_the_others_hold():
    rig = load_rig(ARM3)
    start = np.radians([60.0, 0.0, 0.0])  # the arm raised: gravity pulls the limp shoulder away
    with SimBackend(rig, start=start) as sim:
        sim.write_goals(start)
        sim.torque([0], False)
        assert sim.torque_mask.tolist() == [False, True, True]
        for k in range(1, 101):
            sim.advance(k * 0.01)
        angles = sim.read_state().position
        assert abs(math.degrees(angles[0]) - 60.0) > 10.0  # fell under gravity
        assert abs(math.degrees(angles[2])) < 2.0  # the wrist held its goal
        sagged = angles[0]
        sim.torque([0], True)  # holds where it fell, not back at 60 degrees
        for k in range(101, 201):
            sim.advance(k * 0.01)
        assert math.degrees(sim.read_state().position[0]) == pytest.approx(math.degrees(sagged), abs=3.0)


def test_mock_torque_reaches_each_virtual_servo_and_holds_where_moved_by_hand():
    rig = load_rig(ARM3)
    servo_map = ServoMap.from_rig(rig)
    backend = MockBackend(rig, physics=False)
    with backend:
        backend.read_state()
        backend.torque([1], False)
        bus = backend.bus
        ids = [j.servo.id for j in rig.joints]
        assert [bus.servo(i).read(Item.TORQUE_ENABLE) for i in ids] == [1, 0, 1]
        moved = np.radians([0.0, 25.0, 0.0])
        bus.move_by_hand(ids[1], float(servo_map.to_ticks(moved)[1]))
        assert math.degrees(backend.read_state().position[1]) == pytest.approx(25.0, abs=0.2)
        backend.torque([1], True)
        assert bus.servo(ids[1]).read(Item.TORQUE_ENABLE) == 1
        # Torque on wrote the goal at the present position first: the servo stays put.
        assert bus.servo(ids[1]).read(Item.GOAL_POSITION) == pytest.approx(servo_map.to_ticks(moved)[1], abs=1)
        assert backend.torque_mask.all()


def test_live_teach_on_mock_follows_the_hand_then_holds():
    rig = load_rig(ARM3)
    backend = MockBackend(rig, physics=False)
    ctl = LiveController(rig, backend, clock=MonotonicClock())
    servo_map = ServoMap.from_rig(rig)
    with ctl:
        ctl.torque("elbow", False)
        by_hand = np.radians([0.0, 40.0, 0.0])
        backend.bus.move_by_hand(rig.joints[1].servo.id, float(servo_map.to_ticks(by_hand)[1]))
        ctl.run(max_ticks=5)
        assert math.degrees(ctl.state().command[1]) == pytest.approx(40.0, abs=0.2)
        ctl.torque("elbow", True)
        ctl.run(max_ticks=20)
        assert math.degrees(ctl.state().present[1]) == pytest.approx(40.0, abs=0.3)


def test_backends_without_per_joint_torque_refuse_a_partial_mask():
    class AllOrNothing(DryBackend):
        torque = Backend.torque  # the contract's default

    rig = load_rig(ARM3)
    b = AllOrNothing(rig)
    b.open()
    with pytest.raises(BackendError, match="no per-joint torque"):
        b.torque([0], False)
    b.torque(np.ones(3, dtype=bool), False)
    assert not b.torque_on


def test_a_goal_at_the_range_end_is_clipped_to_the_written_limit_not_dropped():
    # arm3's wrist ends at 150 deg = 1706.67 ticks from zero: the limit is rounded in to 3754, the
    # goal's nearest tick would be 3755, which a servo refuses (it would keep its previous goal).
    rig = load_rig(ARM3)
    wrist = rig.joints[2]
    with MockBackend(rig, physics=False) as backend:
        backend.read_state()
        backend.write_goals(np.array([0.0, 0.0, wrist.upper]))
        servo = backend.bus.servo(wrist.servo.id)
        limit = servo.read(Item.MAX_POSITION_LIMIT)
        assert limit == 2048 + math.floor(150 / 360 * 4096)
        assert servo.read(Item.GOAL_POSITION) == limit
