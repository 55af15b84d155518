"""The rig file's text, edited for a calibration: only the calibrated scalars change, every other byte stays.

Data form: the rig YAML as one string. `update_rig_text` sets a joint's ``servo.zero_ticks``,
``servo.direction`` and ``range_deg`` from a `JointCalibration`, keeping comments, flow or block style
and key order byte for byte; `rig_diff` shows the change, `rig_from_text` builds the `Rig` a text
describes (for a dry run before the write), and `write_rig` checks, backs up (``RIG.yaml.bak``,
`backup_path`) and writes it atomically.
"""

from __future__ import annotations

import difflib
import shutil
from pathlib import Path

import yaml

from kinematics import ConfigError
from kinematics.files import write_atomic

from controller.calibration.joint import JointCalibration


def _get(mapping: yaml.MappingNode, key: str):
    for k, v in mapping.value:
        if isinstance(k, yaml.ScalarNode) and k.value == key:
            return k, v
    return None, None


def _find_joint(root, joint_name: str, name: str):
    _, bones = _get(root, "bones") if isinstance(root, yaml.MappingNode) else (None, None)
    names = []
    if isinstance(bones, yaml.SequenceNode):
        for bone in bones.value:
            if not isinstance(bone, yaml.MappingNode):
                continue
            _, joint = _get(bone, "joint")
            if isinstance(joint, yaml.MappingNode):
                _, jname = _get(joint, "name")
                if isinstance(jname, yaml.ScalarNode):
                    if jname.value == joint_name:
                        return joint
                    names.append(jname.value)
    near = difflib.get_close_matches(joint_name, names, n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    raise ConfigError([f"{name}: no joint named {joint_name!r}{hint} (joints: {', '.join(names) or 'none'})"])


def _insert_key(text: str, mapping: yaml.MappingNode, key: str, value: str) -> tuple[int, int, str]:
    """An edit (start, end, replacement) adding ``key: value`` at the end of `mapping`."""
    if mapping.flow_style:
        close = text.rindex("}", 0, mapping.end_mark.index)
        sep = ", " if mapping.value else ""
        return close, close, f"{sep}{key}: {value}"
    first_key = mapping.value[0][0]
    indent = " " * first_key.start_mark.column
    at = mapping.value[-1][1].end_mark.index
    if at > 0 and text[at - 1] == "\n":
        return at, at, f"{indent}{key}: {value}\n"
    eol = text.find("\n", at)
    eol = len(text) if eol < 0 else eol
    return eol, eol, f"\n{indent}{key}: {value}"


def update_rig_text(yaml_text: str, joint_name: str, calibration: JointCalibration, name: str = "<rig>") -> str:
    """The rig YAML with `joint_name`'s servo.zero_ticks, servo.direction and range_deg set from `calibration`.

    Only those scalars change (a missing zero_ticks or direction is added to the servo mapping); comments,
    flow and block styles and every other byte stay. Raises `ConfigError` (one line) when the joint,
    its servo or a two-number range_deg is missing.
    """
    try:
        root = yaml.compose(yaml_text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        raise ConfigError([f"{name}: YAML syntax: {str(exc).splitlines()[0]}"]) from None
    joint = _find_joint(root, joint_name, name)
    where = f"{name}: joint {joint_name!r}"
    _, servo = _get(joint, "servo")
    _, rng = _get(joint, "range_deg")
    if not isinstance(servo, yaml.MappingNode) or not servo.value:
        raise ConfigError([f"{where}: has no `servo:` mapping to calibrate"])
    if not (isinstance(rng, yaml.SequenceNode) and len(rng.value) == 2
            and all(isinstance(v, yaml.ScalarNode) for v in rng.value)):
        raise ConfigError([f"{where}.range_deg: expected [min, max] to replace"])
    edits = []
    for node, value in zip(rng.value, calibration.range_deg):
        edits.append((node.start_mark.index, node.end_mark.index, str(int(value))))
    for key, value in (("zero_ticks", calibration.zero_ticks), ("direction", calibration.direction)):
        _, node = _get(servo, key)
        if node is None:
            edits.append(_insert_key(yaml_text, servo, key, str(int(value))))
        elif isinstance(node, yaml.ScalarNode) and node.style is None:
            edits.append((node.start_mark.index, node.end_mark.index, str(int(value))))
        else:
            raise ConfigError([f"{where}.servo.{key}: expected a plain number to replace"])
    out = yaml_text
    for start, end, new in sorted(edits, key=lambda e: e[0], reverse=True):
        out = out[:start] + new + out[end:]
    return out


def backup_path(path: str | Path) -> Path:
    """Where `write_rig` keeps the previous rig: ``arm3.yaml`` -> ``arm3.yaml.bak``."""
    path = Path(path)
    return path.with_name(path.name + ".bak")


def rig_diff(old_text: str, new_text: str, path: str | Path) -> str:
    """A unified diff of the rig file, '' when nothing changed."""
    name = Path(path).name
    return "".join(difflib.unified_diff(old_text.splitlines(keepends=True), new_text.splitlines(keepends=True),
                                        fromfile=f"{name} (before)", tofile=f"{name} (calibrated)"))


def rig_from_text(text: str, path: str | Path):
    """The `Rig` that `text` describes, as if it were the file at `path` (relative paths resolve there).

    For the dry run of a calibration that is not written yet. Raises `ConfigError` (the rig loader's lines).
    """
    from kinematics.rig_file import rig_from_dict

    path = Path(path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError([f"{path.name}: the calibrated text is not YAML ({str(exc).splitlines()[0]}); "
                           "nothing written"]) from None
    return rig_from_dict(data, path)


def write_rig(path: str | Path, new_text: str) -> str:
    """Check `new_text` loads as a rig, copy the old file to ``RIG.yaml.bak``, write atomically; return the diff.

    Raises `ConfigError` (the rig loader's lines) and writes nothing when the new text is not a valid rig.
    """
    path = Path(path)
    old_text = path.read_text(encoding="utf-8")
    rig_from_text(new_text, path)  # raises ConfigError before anything is touched
    try:
        shutil.copy2(path, backup_path(path))
    except OSError as exc:
        raise ConfigError([f"{path}: cannot back up to {backup_path(path).name}: {exc.strerror}; nothing written"]) from None
    write_atomic(path, new_text)
    return rig_diff(old_text, new_text, path)
