"""Several buses in one rig (issue 17): the `buses:` form, its checks, and each bus's share of the rig."""

from pathlib import Path

import numpy as np
import pytest
import yaml

from controller.cli import main
from kinematics import ConfigError, load_rig, rig_from_dict
from kinematics.rig import DEFAULT_BUS

ROOT = Path(__file__).resolve().parents[2]
RIGS = ROOT / "configs" / "rigs"


def two_bus_rig_dict(left=(1, 2), right=(1, 2), buses=None) -> dict:
    """A base with four arms: two servos on bus `left`, two on `right`, by default with the same IDs on both."""
    bones = [{"name": "base", "length": 0.05, "origin": [0, 0, 0], "tangent": [0, 0, 1], "normal": [1, 0, 0]}]
    for side, ids in (("left", left), ("right", right)):
        for k, servo_id in enumerate(ids):
            bones.append({"name": f"{side}{k}", "parent": "base", "length": 0.1,
                          "attach": [0.05, 0.02 * len(bones), 0],
                          "joint": {"name": f"{side}_{k}", "axis": "binormal", "range_deg": [-90, 90],
                                    "max_speed_dps": 180, "max_accel_dps2": 900,
                                    "servo": {"bus": side, "id": servo_id, "model": "XM430-W350"}}})
    if buses is None:
        buses = {"left": {"port": "/dev/ttyUSB0", "baudrate": 1_000_000},
                 "right": {"port": "/dev/ttyUSB1", "baudrate": 57600, "max_temperature_c": 60}}
    return {"name": "two", "buses": buses, "bones": bones}


def problems(data) -> list[str]:
    with pytest.raises(ConfigError) as info:
        rig_from_dict(data, "two.yaml")
    return info.value.problems


def test_the_same_id_on_two_buses_is_accepted_and_each_servo_is_on_its_bus():
    rig = rig_from_dict(two_bus_rig_dict(), "two.yaml")
    assert rig.bus_names == ("left", "right")
    assert [(j.servo.bus, j.servo.id) for j in rig.joints] == [("left", 1), ("left", 2), ("right", 1), ("right", 2)]
    assert rig.joints_on("right").tolist() == [2, 3]
    assert (rig.bus_port, rig.bus_baudrate) == ("/dev/ttyUSB0", 1_000_000)  # the first bus's
    assert rig.max_temperature_c == 60  # the strictest bus's


def test_a_duplicate_id_on_one_bus_is_one_line_naming_the_bus():
    assert problems(two_bus_rig_dict(left=(3, 3))) == [
        "two.yaml: bones[2].joint.servo.id: duplicate servo id 3 on bus 'left' (already used at "
        "bones[1].joint.servo.id); IDs are unique per bus"]


def test_a_servo_on_an_unknown_bus_is_one_line_with_the_buses_allowed():
    data = two_bus_rig_dict()
    data["bones"][3]["joint"]["servo"]["bus"] = "rigth"
    assert problems(data) == ["two.yaml: bones[3].joint.servo.bus: no bus named 'rigth'; did you mean 'right'? "
                              "(buses: left, right)"]


def test_a_servo_without_a_bus_is_an_error_unless_the_rig_has_one_bus():
    data = two_bus_rig_dict()
    del data["bones"][4]["joint"]["servo"]["bus"]
    assert problems(data) == ["two.yaml: bones[4].joint.servo.bus: missing: the rig has 2 buses (left, right); "
                              "name the one this servo is on"]
    data = two_bus_rig_dict(right=(), buses={"only": {"port": "/dev/ttyACM0"}})
    for bone in data["bones"][1:]:
        del bone["joint"]["servo"]["bus"]
    rig = rig_from_dict(data, "one.yaml")
    assert rig.bus_names == ("only",) and {j.servo.bus for j in rig.joints} == {"only"}
    assert rig.bus_port == "/dev/ttyACM0"


def test_bus_and_buses_together_and_a_bus_name_on_a_one_bus_rig_are_refused():
    data = two_bus_rig_dict()
    data["bus"] = {"port": "/dev/ttyUSB0"}
    assert problems(data) == ["two.yaml: buses: give `bus:` (one bus) or `buses:` (several, each servo naming "
                              "its own), not both"]
    data = yaml.safe_load((RIGS / "arm3.yaml").read_text())
    data["bones"][1]["joint"]["servo"]["bus"] = "left"
    (line,) = problems(data)
    assert line.startswith("two.yaml: bones[1].joint.servo.bus: no bus named 'left': the rig has one bus, `bus:`; "
                           "list several under `buses:`")


def test_bus_problems_are_told_beside_schema_problems_in_one_pass():
    data = two_bus_rig_dict(left=(3, 3))
    data["bones"][4]["joint"]["range_deg"] = "wide"  # the schema refuses this bone
    lines = problems(data)
    assert any("bones[4].joint.range_deg" in line for line in lines)
    assert any("duplicate servo id 3 on bus 'left'" in line for line in lines)


def test_every_single_bus_rig_is_unchanged():
    for path in sorted(RIGS.glob("*.yaml")):
        rig = load_rig(path)
        raw = yaml.safe_load(path.read_text())
        if "buses" in raw:
            continue
        bus = raw.get("bus", {})
        assert rig.bus_names == (DEFAULT_BUS,)
        assert {j.servo.bus for j in rig.joints} == {DEFAULT_BUS}
        assert rig.bus_port == bus.get("port", "/dev/ttyUSB0")
        assert rig.bus_baudrate == bus.get("baudrate", 1_000_000)


def test_a_bus_share_keeps_the_bones_and_only_its_joints_in_rig_order():
    rig = rig_from_dict(two_bus_rig_dict(), "two.yaml")
    right = rig.on_bus("right")
    assert right.joint_names == ("right_0", "right_1") and [j.index for j in right.joints] == [0, 1]
    assert (right.bus_port, right.bus_baudrate, right.max_temperature_c) == ("/dev/ttyUSB1", 57600, 60)
    assert right.bone_names == rig.bone_names
    # Its FK is the rig's with the other bus's joints at rest.
    angles = np.array([0.0, 0.0, 0.3, -0.5])
    np.testing.assert_allclose(right.forward(angles[2:]), rig.forward(angles), atol=1e-12)


def test_the_two_bus_example_is_hero_with_its_arms_on_a_second_bus():
    hero, two = load_rig(RIGS / "hero.yaml"), load_rig(RIGS / "hero_two_bus.yaml")
    assert two.joint_names == hero.joint_names and two.bus_names == ("body", "arms")
    arms = [j.name for j in two.joints if j.servo.bus == "arms"]
    assert arms and all(name.endswith(("_l", "_r")) for name in arms)
    np.testing.assert_allclose(two.rest(), hero.rest())


def test_check_names_the_rig_file_and_field_of_each_bus_problem(tmp_path, capsys):
    data = two_bus_rig_dict(left=(3, 3))
    data["bones"][3]["joint"]["servo"]["bus"] = "middle"
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(data))
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["bad.yaml: bones[2].joint.servo.id: duplicate servo id 3 on bus 'left' (already used at "
                   "bones[1].joint.servo.id); IDs are unique per bus",
                   "bad.yaml: bones[3].joint.servo.bus: no bus named 'middle' (buses: left, right)"]
    assert main(["check", str(RIGS / "hero_two_bus.yaml")]) == 0
    out = capsys.readouterr().out
    assert "on 2 buses (body /dev/ttyUSB0, arms /dev/ttyUSB1)" in out


def test_a_bus_no_servo_is_on_is_one_line():
    data = two_bus_rig_dict()
    data["buses"]["spare"] = {"port": "/dev/ttyUSB2"}
    assert problems(data) == ["two.yaml: buses.spare: no servo is on this bus; put servos on it "
                              "(`servo: {bus: spare, ...}`) or remove it"]
