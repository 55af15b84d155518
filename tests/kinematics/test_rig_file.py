"""One test per class of bad rig: the message names the file and the field, and never a traceback."""

import copy

import pytest
import yaml

from kinematics import ConfigError, load_rig, rig_from_dict

from .rigs import CONFIGS


@pytest.fixture
def arm():
    return yaml.safe_load((CONFIGS / "rigs" / "arm3.yaml").read_text())


def problems(data, tmp_path=None, name="arm3.yaml"):
    with pytest.raises(ConfigError) as info:
        rig_from_dict(data, name)
    lines = info.value.problems
    assert all(line.startswith(f"{name}: ") and "\n" not in line for line in lines)
    return "\n".join(lines)


def test_example_rigs_load():
    for path in sorted((CONFIGS / "rigs").glob("*.yaml")):
        rig = load_rig(path)
        assert rig.n_joints == len({(j.servo.bus, j.servo.id) for j in rig.joints})  # IDs are unique per bus


def test_yaml_syntax_error_gives_line(tmp_path):
    path = tmp_path / "broken.yaml"
    path.write_text("name: x\nbones:\n  - name: a\n    length: [0.1\n")
    with pytest.raises(ConfigError, match=r"^broken.yaml: line \d+ column \d+: YAML syntax"):
        load_rig(path)


def test_key_written_twice_is_refused(tmp_path):
    path = tmp_path / "twice.yaml"
    path.write_text("name: x\nname: y\nbones: []\n")
    with pytest.raises(ConfigError, match=r"twice.yaml: line 2 .*'name' appears twice"):
        load_rig(path)


def test_unknown_key_suggests_the_right_one(arm):
    arm["bones"][1]["lenght"] = 0.2
    msg = problems(arm)
    assert "bones[1].lenght: unknown key; did you mean 'length'?" in msg


def test_missing_field(arm):
    del arm["bones"][2]["joint"]["max_speed_dps"]
    assert "bones[2].joint.max_speed_dps: missing (required)" in problems(arm)


def test_duplicate_bone_joint_and_servo_id(arm):
    arm["bones"][3]["name"] = "forearm"
    arm["bones"][3]["joint"]["name"] = "elbow"
    arm["bones"][3]["joint"]["servo"]["id"] = 2
    msg = problems(arm)
    assert "bones[3].name: duplicate bone name 'forearm' (already used at bones[2].name)" in msg
    assert "bones[3].joint.name: duplicate joint name 'elbow'" in msg
    assert "bones[3].joint.servo.id: duplicate servo id 2" in msg


@pytest.mark.parametrize("servo_id", [-1, 253, 254])
def test_servo_id_outside_range(arm, servo_id):
    arm["bones"][1]["joint"]["servo"]["id"] = servo_id
    assert "bones[1].joint.servo.id: " in problems(arm)


def test_no_root(arm):
    arm["bones"][0]["parent"] = "hand"
    for key in ("origin", "tangent", "normal"):
        del arm["bones"][0][key]
    msg = problems(arm)
    assert "bones: no root bone" in msg
    assert "cycle" in msg


def test_two_roots(arm):
    del arm["bones"][2]["parent"]
    assert "bones: 2 root bones (bones[0] (base), bones[2] (forearm))" in problems(arm)


def test_unknown_parent(arm):
    arm["bones"][2]["parent"] = "uper_arm"
    assert "bones[2].parent: no bone named 'uper_arm'; did you mean 'upper_arm'?" in problems(arm)


def test_cycle(arm):
    arm["bones"].append({"name": "a", "parent": "b", "length": 0.1})
    arm["bones"].append({"name": "b", "parent": "a", "length": 0.1})
    assert "bones form a cycle (a -> b -> a)" in problems(arm)


def test_non_unit_root_axis_says_by_how_much(arm):
    arm["bones"][0]["tangent"] = [0, 0, 1.2]
    assert "bones[0].tangent: length is 1.2, off unit length by 0.2" in problems(arm)


def test_non_orthogonal_root_axes_say_the_angle(arm):
    arm["bones"][0]["normal"] = [1, 0, 0.1]
    arm["bones"][0]["normal"] = [0.99503719, 0, 0.09950372]  # unit, 84.29 deg from the tangent
    assert "bones[0].normal: not perpendicular to tangent: dot product 0.0995, angle 84.29 deg" in problems(arm)


def test_hand_written_unit_vector_is_accepted(arm):
    arm["bones"][0]["tangent"] = [0, 0.7071, 0.7071]
    arm["bones"][0]["normal"] = [1, 0, 0]
    rig = rig_from_dict(arm, "arm3.yaml")
    import numpy as np

    np.testing.assert_allclose(np.linalg.norm(rig.rest()[0, :3, :3], axis=0), 1.0, atol=1e-15)


def test_zero_joint_axis(arm):
    arm["bones"][1]["joint"]["axis"] = [0, 0, 0]
    assert "bones[1].joint.axis: zero vector" in problems(arm)


def test_unknown_axis_name(arm):
    arm["bones"][1]["joint"]["axis"] = "binormall"
    assert "bones[1].joint.axis: 'binormall' is not an axis" in problems(arm)


def test_negative_length(arm):
    arm["bones"][2]["length"] = -0.18
    assert "bones[2].length: " in problems(arm)


@pytest.mark.parametrize("where,value", [(("bones", 1, "length"), float("nan")),
                                         (("bones", 0, "origin"), [0, float("inf"), 0]),
                                         (("bones", 2, "joint", "range_deg"), [float("-inf"), 10])])
def test_nan_and_inf_anywhere(arm, where, value):
    node = arm
    for key in where[:-1]:
        node = node[key]
    node[where[-1]] = value
    assert "finite number" in problems(arm)


def test_range_min_above_max_matches_issue_wording(arm):
    arm["bones"][2]["joint"]["range_deg"] = [30, 10]
    assert "arm3.yaml: bones[2].joint.range_deg: min 30 is above max 10" in problems(arm)


def test_range_beyond_servo_travel(arm):
    arm["bones"][3]["joint"]["range_deg"] = [-150, 200]
    msg = problems(arm)
    assert "bones[3].joint.range_deg: max 200 deg needs servo 3 (XL430-W250) at tick 4324, outside its 0..4095" in msg


def test_gear_ratio_shrinks_the_reachable_range(arm):
    arm["bones"][1]["joint"]["servo"]["gear_ratio"] = 2.0
    # 2:1 gearing: +-90 deg at the joint is +-180 at the servo; +180 is tick 4096, one past the end.
    assert "bones[1].joint.range_deg: max 90 deg needs servo 1 (XL430-W250) at tick 4096" in problems(arm)


def test_unknown_servo_model(arm):
    arm["bones"][1]["joint"]["servo"]["model"] = "XL430-W25"
    assert "bones[1].joint.servo.model: unknown servo model 'XL430-W25'; did you mean 'XL430-W250'?" in problems(arm)


def test_bad_enums_and_rates(arm):
    arm["on_stop"] = "freeze"
    arm["bus"]["baudrate"] = 250000
    arm["control_rate_hz"] = 0
    msg = problems(arm)
    assert "on_stop: Input should be 'hold' or 'relax'" in msg
    assert "bus.baudrate: 250000 is not a Dynamixel baud rate" in msg
    assert "control_rate_hz: " in msg


def test_child_with_root_fields(arm):
    arm["bones"][1]["origin"] = [0, 0, 0]
    assert "bones[1].origin: only the root bone has `origin`" in problems(arm)


def test_shell_needs_one_source(arm):
    arm["shell"] = {"weights": "blend"}
    assert "shell: give exactly one of `mesh: <file>` or `generate: tube`" in problems(arm)


def test_all_problems_reported_at_once(arm):
    bad = copy.deepcopy(arm)
    bad["bones"][1]["joint"]["servo"]["model"] = "nope"
    bad["bones"][2]["parent"] = "nobody"
    bad["bones"][3]["joint"]["range_deg"] = [10, -10]
    assert len(problems(bad).splitlines()) == 3


def test_not_a_mapping():
    with pytest.raises(ConfigError, match=r"x.yaml: \(top level\): a rig is a mapping"):
        rig_from_dict(["bones"], "x.yaml")


# --- every problem at once, one clear line each (issue 15) -------------------------------------------------------

def test_nan_length_and_three_misspelled_models_in_one_pass(arm):
    """Regression (issue 15): the NaN stopped the check; the three servo models were told only after its fix."""
    arm["bones"][1]["length"] = float("nan")
    for i in (1, 2, 3):
        arm["bones"][i]["joint"]["servo"]["model"] = "XL430-W25"
    lines = problems(arm).splitlines()
    assert lines[0] == "arm3.yaml: bones[1].length: must be a finite number, not nan"
    assert [line.split(": ")[1] for line in lines[1:]] == [f"bones[{i}].joint.servo.model" for i in (1, 2, 3)]


def test_a_refused_bone_still_has_its_names_and_tree_checked(arm):
    arm["bones"][2]["length"] = "long"
    arm["bones"][3]["parent"] = "forarm"
    arm["bones"][3]["joint"]["servo"]["id"] = 1
    msg = problems(arm)
    assert "bones[2].length: " in msg
    assert "bones[3].parent: no bone named 'forarm'; did you mean 'forearm'?" in msg
    assert "bones[3].joint.servo.id: duplicate servo id 1" in msg


def test_a_misspelled_required_key_is_one_line(arm):
    arm["bones"][2]["joint"]["nmae"] = arm["bones"][2]["joint"].pop("name")
    assert problems(arm).splitlines() == [
        "arm3.yaml: bones[2].joint.nmae: unknown key; did you mean 'name'? (required, and not given)"]


def test_empty_bones_is_one_plain_line(arm):
    arm["bones"] = []
    assert problems(arm).splitlines() == [
        "arm3.yaml: bones: empty; a rig needs at least one bone, its root (`name`, `length`, `origin`)"]


def test_empty_name_is_plain():
    assert "name: must not be empty" in problems({"name": "", "bones": [{"name": "b", "length": 0.1}]})


def test_empty_file(tmp_path):
    path = tmp_path / "x.yaml"
    path.write_text("")
    with pytest.raises(ConfigError) as info:
        load_rig(path)
    assert info.value.problems == ["x.yaml: (top level): the file is empty; a rig is a mapping with `name` and `bones`"]


@pytest.mark.parametrize("content,says", [(b"\x89PNG\r\n\x1a\n\x00\x00", "not a text file (it holds NUL bytes)"),
                                          (b"name: caf\xe9\n", "line 1: not UTF-8 text (byte 0xe9 at offset 9)")])
def test_binary_or_non_utf8_file_is_one_line(tmp_path, content, says):
    path = tmp_path / "x.yaml"
    path.write_bytes(content)
    with pytest.raises(ConfigError) as info:
        load_rig(path)
    assert len(info.value.problems) == 1 and says in info.value.problems[0]
    assert info.value.problems[0].startswith("x.yaml: ")


def test_every_key_written_twice_is_told_with_the_other_problems(tmp_path):
    path = tmp_path / "twice.yaml"
    path.write_text("name: x\nname: y\ncontrol_rate_hz: 1\ncontrol_rate_hz: 0\nbones: []\n")
    with pytest.raises(ConfigError) as info:
        load_rig(path)
    lines = info.value.problems
    assert [line.split(": ")[1] for line in lines[:2]] == ["line 2 column 1", "line 4 column 1"]
    assert any("control_rate_hz: " in line for line in lines[2:]) and any("bones: empty" in line for line in lines)
