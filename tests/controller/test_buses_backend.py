"""Several buses in one rig (issue 17): the dynamixel backend on two virtual buses, side by side.

The reference for what reached each bus is the bytes the bus's emulator read (``record_wire``), cut into
Protocol 2.0 packets by a parser written here from the e-manual's packet layout, their CRC checked with
dynamixel-sdk's own `updateCRC`. That the buses' traffic overlaps is read off the emulators' timestamps
(one monotonic clock for every process), not timed.
"""

from __future__ import annotations

import math
import struct
import threading

import dynamixel_sdk as sdk
import numpy as np
import pytest
import yaml

from controller.backend import BackendError
from controller.clock import MonotonicClock
from controller.dynamixel.bus import DynamixelBackend
from controller.dynamixel.buses import BusesBackend, dynamixel_backend
from controller.dynamixel.tables import Item
from controller.player import Player
from controller.show import load_show
from kinematics import ConfigError, load_rig, rig_from_dict
from sim.virtual_bus import VirtualBus

from ..kinematics.rigs import CONFIGS
from .test_rig_buses import two_bus_rig_dict

SYNC_WRITE, FAST_SYNC_READ = 0x83, 0x8A
GOAL_POSITION = 116
START = {"left": {1: 2148.0, 2: 2248.0}, "right": {1: 1748.0, 2: 1648.0}}  # horns where the test puts them


def rig_on(tmp_path, on_fault="stop", on_stop="hold", baud=1_000_000, ids=(1, 2)):
    data = two_bus_rig_dict(ids, ids)
    data.update(on_fault=on_fault, on_stop=on_stop)
    for bus in data["buses"].values():
        bus["baudrate"] = baud
    path = tmp_path / "two.yaml"
    path.write_text(yaml.safe_dump(data))
    return load_rig(path)


class Buses:
    """One virtual bus per rig bus (horns at START), and the rig's backend opened on them."""

    def __init__(self, rig, **options):
        self.rig = rig
        self.virtual = {name: VirtualBus.from_rig(rig.on_bus(name), positions_ticks=START[name], **options)
                        for name in rig.bus_names}

    def __enter__(self):
        for bus in self.virtual.values():
            bus.start()
        ports = {name: bus.port for name, bus in self.virtual.items()}
        self.backend = dynamixel_backend(self.rig, DynamixelBackend, ports)
        return self

    def __exit__(self, *exc):
        try:
            self.backend.close()
        finally:
            for bus in self.virtual.values():
                bus.close()


# --- an independent reading of the wire -----------------------------------------------------------
def packets(chunks, direction="in"):
    """(time s, id, instruction, params) of each whole packet in the chunks of one direction, in order; the
    time is that of the chunk holding the packet's first byte. CRC checked with the SDK's own loop."""
    stream, times = b"", []
    for t, way, data in chunks:
        if way == direction:
            times += [t] * len(data)
            stream += data
    out, i = [], 0
    while True:
        i = stream.find(b"\xff\xff\xfd\x00", i)
        if i < 0 or i + 7 > len(stream):
            return out
        servo_id, length = stream[i + 4], struct.unpack_from("<H", stream, i + 5)[0]
        end = i + 7 + length
        if end > len(stream):
            return out
        crc = sdk.Protocol2PacketHandler().updateCRC(0, list(stream[i:end - 2]), end - 2 - i)
        assert struct.unpack_from("<H", stream, end - 2)[0] == crc, f"bad CRC at byte {i}"
        out.append((times[i], servo_id, stream[i + 7], stream[i + 8:end - 2]))
        i = end


def goals_written(params: bytes) -> tuple[int, dict[int, int]]:
    """A Sync Write's (address, {id: value}) for 4-byte data: address, length, then ID and 4 bytes a servo."""
    address, size = struct.unpack_from("<HH", params)
    assert size == 4
    body = params[4:]
    return address, {body[k]: struct.unpack_from("<i", body, k + 1)[0] for k in range(0, len(body), 5)}


def expected_ticks(angle_rad: float) -> int:
    return round(2048 + angle_rad * 4096 / (2 * math.pi))  # zero 2048, direction 1, gear 1, 4096 ticks a turn


# --- the tests ----------------------------------------------------------------------------------------
def test_a_one_bus_rig_gets_the_plain_backend_and_several_buses_one_backend_each(tmp_path):
    arm3 = load_rig(CONFIGS / "rigs" / "arm3.yaml")
    assert type(dynamixel_backend(arm3, DynamixelBackend)) is DynamixelBackend
    rig = rig_on(tmp_path)
    backend = dynamixel_backend(rig, DynamixelBackend, {"right": "/dev/null-right"})
    assert isinstance(backend, BusesBackend) and list(backend.buses) == ["left", "right"]
    assert [b.port_path for b in backend.buses.values()] == ["/dev/ttyUSB0", "/dev/null-right"]
    assert [b.rig.joint_names for b in backend.buses.values()] == [("left_0", "left_1"), ("right_0", "right_1")]
    # A virtual bus serves one bus: the one named (IDs repeat across buses), never all of them merged.
    with pytest.raises(ConfigError, match=r"^two.yaml: buses: rig two has 2 buses \(left, right\)"):
        VirtualBus.from_rig(rig)
    right = VirtualBus.from_rig(rig, bus="right", positions_ticks=START["right"])
    assert right.ids == [1, 2]


def test_each_joints_goal_goes_to_its_bus_and_id_and_readings_come_back_in_rig_order(tmp_path):
    rig = rig_on(tmp_path)
    with Buses(rig, record_wire=True) as buses:
        backend = buses.backend
        backend.open()
        state = backend.read_state()
        start = [START["left"][1], START["left"][2], START["right"][1], START["right"][2]]
        np.testing.assert_allclose(state.position, (np.array(start) - 2048) * 2 * math.pi / 4096)
        goals = np.array([0.10, -0.20, 0.30, -0.40])  # the same IDs on both buses, each its own goal
        backend.write_goals(goals)
        backend.read_state()
        for name, joints in (("left", [0, 1]), ("right", [2, 3])):
            writes = [p for p in packets(buses.virtual[name].wire_log()) if p[2] == SYNC_WRITE]
            address, values = goals_written(writes[-1][3])
            assert address == GOAL_POSITION
            assert values == {1: expected_ticks(goals[joints[0]]), 2: expected_ticks(goals[joints[1]])}
            for servo_id, j in ((1, joints[0]), (2, joints[1])):
                assert buses.virtual[name].servo(servo_id).read(Item.GOAL_POSITION) == expected_ticks(goals[j])


def test_the_buses_talk_at_the_same_time_and_a_tick_ends_when_both_answered(tmp_path):
    rig = rig_on(tmp_path, ids=tuple(range(1, 9)))  # 8 servos a bus: each tick's traffic takes 1.5 ms a bus
    with Buses(rig, record_wire=True, wire_timing=True) as buses:
        backend = buses.backend
        backend.open()
        for bus in buses.virtual.values():
            bus.wire_log()  # open's traffic is not the ticks'
        n = 20
        for k in range(n):
            backend.write_goals(np.full(16, 0.01 * k))
            backend.read_state()
        spans = {}
        for name, bus in buses.virtual.items():
            chunks = bus.wire_log()
            writes = [t for t, _, inst, _ in packets(chunks) if inst == SYNC_WRITE]
            outs = [t for t, way, _ in chunks if way == "out"]
            assert len(writes) == n
            # A tick on this bus: from its Sync Write to the last reply before the next tick's Sync Write.
            spans[name] = [(w, max(t for t in outs if w < t < (writes[k + 1] if k + 1 < n else math.inf)))
                           for k, w in enumerate(writes)]
    left, right = spans["left"], spans["right"]
    overlapping = sum(a0 < b1 and b0 < a1 for (a0, a1), (b0, b1) in zip(left, right))
    # One bus after the other would never overlap: the second's write would follow the first's last reply.
    print(f"{overlapping} of {n} ticks overlap")
    assert overlapping > n // 2, (overlapping, left, right)
    # ... and no bus starts tick k + 1 before every bus has answered tick k.
    for k in range(n - 1):
        assert min(left[k + 1][0], right[k + 1][0]) > max(left[k][1], right[k][1])


def test_a_lost_bus_stops_the_rig_naming_the_bus_and_its_joints_and_on_stop_reaches_the_other(tmp_path):
    rig = rig_on(tmp_path, on_fault="stop", on_stop="relax")
    show = tmp_path / "wave.yaml"
    show.write_text(yaml.safe_dump({"name": "wave", "rig": "two.yaml",
                                    "tracks": {"left_0": {"keys": [[0, 0], [1, 20], [2, 0]]},
                                               "right_0": {"keys": [[0, 0], [1, -20], [2, 0]]}}}))
    with Buses(rig) as buses:
        right = buses.virtual["right"]
        ticks = []

        def on_tick(report, t):
            ticks.append(t)
            if len(ticks) == 20:
                right.close()  # its emulator, and the far side of its port, gone: an unplugged adapter

        report = Player(load_show(show), buses.backend, clock=MonotonicClock(), on_tick=on_tick).run()
        assert report.exit_code == 4
        assert report.fault.startswith("bus right (joints right_0, right_1): lost the connection to ")
        left = buses.virtual["left"]
        assert not left.servo(1).snapshot()["torque_on"] and not left.servo(2).snapshot()["torque_on"]  # relaxed


def test_with_on_fault_continue_a_lost_bus_is_dropped_and_the_other_plays_on(tmp_path):
    rig = rig_on(tmp_path, on_fault="continue")
    with Buses(rig) as buses:
        backend = buses.backend
        backend.open()
        backend.read_state()
        buses.virtual["right"].close()
        backend.write_goals(np.zeros(4))
        state = backend.read_state()
        assert state.errors[:2] == ("", "")
        assert all(e.startswith("bus right lost: ") and "lost the connection to" in e for e in state.errors[2:])
        np.testing.assert_allclose(state.position[2:], (np.array([1748.0, 1648.0]) - 2048) * 2 * math.pi / 4096)
        backend.write_goals(np.array([0.2, -0.1, 0.5, 0.5]))
        backend.read_state()
        assert buses.virtual["left"].servo(1).read(Item.GOAL_POSITION) == expected_ticks(0.2)
        backend.stop("hold")  # the lost bus is not asked again
        assert backend.stopped_with == "hold"


def test_a_bus_that_fails_to_open_leaves_the_others_on_stop_and_says_which(tmp_path):
    rig = rig_on(tmp_path, on_stop="relax")
    left = VirtualBus.from_rig(rig.on_bus("left"))
    with left:
        backend = dynamixel_backend(rig, DynamixelBackend, {"left": left.port, "right": str(tmp_path / "no-port")})
        try:
            with pytest.raises(BackendError, match=r"^bus right \(joints right_0, right_1\): "):
                backend.open()
            assert not left.servo(1).snapshot()["torque_on"]
        finally:
            backend.close()
        assert not [t for t in threading.enumerate() if t.name.startswith("bus-")]


def test_scan_lists_every_port_given_and_a_snippet_of_both_buses(tmp_path, capsys):
    from controller.cli import main

    with VirtualBus({1: "XM430-W350", 2: "XL430-W250"}) as a, VirtualBus({1: "XL330-M077"}) as b:
        assert main(["scan", "--port", a.port, "--port", b.port, "--baud", "1000000"]) == 0
        out = capsys.readouterr().out
        assert f"bus bus1: {a.port}" in out and f"bus bus2: {b.port}" in out
        assert f"  bus1: {{port: {a.port}, baudrate: 1000000}}" in out
        assert "servo: {bus: bus1, id: 2, model: XL430-W250" in out
        assert "servo: {bus: bus2, id: 1, model: XL330-M077" in out
        data = two_bus_rig_dict()
        data["buses"] = {"left": {"port": a.port}, "right": {"port": b.port}}
        rig = tmp_path / "rig.yaml"
        rig.write_text(yaml.safe_dump(data))
        assert main(["scan", "--rig", str(rig), "--baud", "1000000"]) == 0
        out = capsys.readouterr().out
        assert f"bus left: {a.port}" in out and "servo: {bus: right, id: 1, model: XL330-M077" in out


def test_the_desk_groups_alarms_by_bus_where_the_rig_has_several(tmp_path):
    from controller.live.desk import alarm_lines

    rig = rig_from_dict(two_bus_rig_dict(), "two.yaml")
    alarms = {"right_1": "servo 2 stopped answering", "left_0": "hardware error overload"}
    assert alarm_lines(rig, alarms) == ["**bus left**", "- **left_0**: hardware error overload",
                                        "**bus right**", "- **right_1**: servo 2 stopped answering"]
    arm3 = load_rig(CONFIGS / "rigs" / "arm3.yaml")
    assert alarm_lines(arm3, {"elbow": "hot"}) == ["- **elbow**: hot"]


@pytest.mark.slow
def test_the_two_bus_hero_plays_its_show_on_the_mock_backend(tmp_path, capsys):
    import csv

    from controller.cli import main

    log = tmp_path / "bow.csv"
    show = CONFIGS / "shows" / "bow_two_bus.yaml"
    code = main(["play", str(show), "--backend", "mock", "--to", "2", "--quiet", "--log", str(log)])
    assert code == 0, capsys.readouterr().err
    rows = list(csv.DictReader(log.open()))
    last = rows[-1]
    # A joint of each bus followed its goal there: the arms' right shoulder and the body's neck.
    for joint in ("shoulder_pitch_r", "neck_tilt"):
        lag = max(abs(float(r[f"{joint}.goal_deg"]) - float(r[f"{joint}.present_deg"])) for r in rows)
        assert lag < 15, (joint, lag)
    assert float(last["shoulder_pitch_r.present_deg"]) > 40 and float(last["neck_tilt.present_deg"]) < -5
