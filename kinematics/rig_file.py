"""The rig file: its schema (pydantic) and the checks a puppeteer can act on.

Form: a YAML mapping as DESIGN.md's "Rig" section writes it, degrees, seconds and metres.
`load_rig(path)` reads it, runs every check and returns a frozen `Rig`
(`kinematics/rig.py`), or raises `ConfigError` with one line per problem.
"""

from __future__ import annotations

import difflib
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

from .config import ConfigError, pydantic_problems, read_yaml
from .rig import AXIS_NAMES, DEFAULT_BUS, Bone, Joint, Preflight, Rig, Servo, Shell, ShellPart, rotation_about
from .rig_buses import ServoOnBus, both_given, build_buses, bus_names, check_buses, on_bus
from .servos import SERVO_MODELS
from .cage_file import CageSpec, build_cages, check_cages
from .shell_file import DEFAULT_RADIUS_M, ShellSpec, check_shell

#: How far hand-written root axes may be from unit length and orthogonal (dot product)
#: before the rig is refused. Loose enough for `0.7071`, tight enough to catch a typo;
#: within it the axes are re-orthonormalized exactly.
AXIS_TOLERANCE = 1e-3

#: Baud rates an X-series servo can be set to (control table item 8).
BAUDRATES = (9600, 57600, 115200, 1_000_000, 2_000_000, 3_000_000, 4_000_000, 4_500_000)

MAX_SERVO_ID = 252  # 253..255 are reserved in Protocol 2.0; 254 is broadcast.

Vec3 = tuple[float, float, float]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class ServoSpec(_Spec):
    id: int = Field(ge=0, le=MAX_SERVO_ID)
    model: str
    direction: Literal[1, -1] = 1
    zero_ticks: int = 2048
    gear_ratio: float = Field(default=1.0, gt=0)
    bus: str | None = Field(default=None, min_length=1)  # a name under the rig's `buses:`


class JointSpec(_Spec):
    name: str = Field(min_length=1)
    axis: str | Vec3
    range_deg: tuple[float, float]
    max_speed_dps: float = Field(gt=0)
    max_accel_dps2: float = Field(gt=0)
    servo: ServoSpec


class BoneSpec(_Spec):
    name: str = Field(min_length=1)
    parent: str | None = None
    length: float = Field(ge=0)
    origin: Vec3 | None = None
    tangent: Vec3 | None = None
    normal: Vec3 | None = None
    attach: Vec3 | None = None
    rest_deg: dict[str, float] = Field(default_factory=dict)
    joint: JointSpec | None = None
    mass_kg: float | None = Field(default=None, gt=0)


class BusSpec(_Spec):
    port: str = "/dev/ttyUSB0"
    baudrate: int = 1_000_000
    max_temperature_c: float = Field(default=70.0, gt=0, le=100)

    @field_validator("baudrate")
    @classmethod
    def _dynamixel_baud(cls, baud: int) -> int:
        if baud not in BAUDRATES:
            raise ValueError(f"{baud} is not a Dynamixel baud rate (allowed: {', '.join(map(str, BAUDRATES))})")
        return baud


class PreflightSpec(_Spec):
    max_tracking_error_deg: float = Field(default=10.0, gt=0)
    max_torque_fraction: float = Field(default=0.9, gt=0, le=1)
    max_saturated_s: float = Field(default=0.1, ge=0)
    range_margin_deg: float = Field(default=0.5, ge=0)
    self_collisions: Literal["fail", "warn"] = "fail"


class RigSpec(_Spec):
    name: str = Field(min_length=1)
    control_rate_hz: float = Field(default=100.0, gt=0, le=1000)
    on_stop: Literal["hold", "relax"] = "hold"
    on_fault: Literal["stop", "continue"] = "stop"
    bus: BusSpec | None = None  # one bus (the default's port and baud rate when neither is given) ...
    buses: dict[str, BusSpec] | None = Field(default=None, min_length=1)  # ... or several (`kinematics.rig_buses`)
    bones: list[BoneSpec]
    shell: ShellSpec | None = None
    cages: dict[str, CageSpec] | None = None  # soft parts of the shell (kinematics.cage_file)
    preflight: PreflightSpec = PreflightSpec()

    @field_validator("bones")
    @classmethod
    def _has_a_root(cls, bones: list[BoneSpec]) -> list[BoneSpec]:
        if not bones:
            raise ValueError("empty; a rig needs at least one bone, its root (`name`, `length`, `origin`)")
        return bones


def load_rig(path: str | Path) -> Rig:
    """Read, check and build a rig. Raises `ConfigError` (one line per problem, every problem of the file)."""
    path = Path(path)
    data, problems = read_yaml(path)  # a key written twice is told beside the rest
    try:
        rig = rig_from_dict(data, path)
    except ConfigError as exc:
        raise ConfigError(problems + exc.problems) from None
    if problems:
        raise ConfigError(problems)
    return rig


def rig_from_dict(data, path: str | Path = "<rig>") -> Rig:
    """Check a parsed rig mapping and build the `Rig`; `path` names it in messages."""
    path = Path(path)
    name = path.name
    if data is None:
        raise ConfigError([f"{name}: (top level): the file is empty; a rig is a mapping with `name` and `bones`"])
    if not isinstance(data, dict):
        raise ConfigError([f"{name}: (top level): a rig is a mapping with `name` and `bones`"])
    try:
        spec = RigSpec.model_validate(data)
    except ValidationError as exc:
        # The schema's problems, and what the checks below find in the parts that stand on their own.
        raise ConfigError(pydantic_problems(name, exc, RigSpec) + _check_parts(data, name)) from None
    problems = _check(spec, name)
    if problems:
        raise ConfigError(problems)
    return _build(spec, path)


# --- checks: each returns problem lines, never raises -------------------------------

@dataclass(frozen=True)
class _Outline:
    """What the name and tree checks read of one bone (None: not given, or not usable)."""

    index: int
    name: str | None
    parent: str | None
    joint: str | None = None
    servo_id: int | None = None
    servo_bus: str | None = None


def _outline(spec: RigSpec) -> list[_Outline]:
    return [_Outline(i, b.name, b.parent, b.joint.name if b.joint else None, b.joint.servo.id if b.joint else None,
                     b.joint.servo.bus if b.joint else None)
            for i, b in enumerate(spec.bones)]


def _servos_on_buses(outline: list[_Outline], data, name: str) -> list[str]:
    """`kinematics.rig_buses.check_buses` over the joints' servos (`data`: the rig's mapping, or its spec)."""
    bus, buses = (data.get("bus"), data.get("buses")) if isinstance(data, dict) else (data.bus, data.buses)
    if bus is not None and buses is not None:
        return both_given(name)
    if buses is not None and not isinstance(buses, dict):
        return []  # not a mapping of buses: the schema says so
    servos = [ServoOnBus(b.index, b.servo_bus, b.servo_id) for b in outline if b.joint is not None]
    return check_buses(servos, bus_names(bus, buses), buses is not None, name)


def _check(spec: RigSpec, name: str) -> list[str]:
    outline = _outline(spec)
    problems = [*_check_names(outline, name), *_check_tree(outline, name), *_servos_on_buses(outline, spec, name)]
    for i, bone in enumerate(spec.bones):
        where = f"{name}: bones[{i}]"
        problems += _check_frame(bone, where)
        if bone.joint is not None:
            problems += _check_joint(bone.joint, f"{where}.joint")
    bone_names = [b.name for b in spec.bones]
    return problems + check_shell(spec.shell, bone_names, name) + check_cages(spec.cages, bone_names, name)


def _valid(model, data):
    """`model` validated from `data`, or None where the schema refuses it (already told)."""
    try:
        return model.model_validate(data)
    except ValidationError:
        return None


def _text(value) -> str | None:
    return value if isinstance(value, str) and value else None


def _check_parts(data: dict, name: str) -> list[str]:
    """`_check` on a rig the schema refused: names and tree from the raw bones, frame and joint checks on every
    bone (else every joint) that validates alone. So one pass tells a NaN length and a misspelled servo model."""
    bones = data.get("bones")
    if not isinstance(bones, list) or not bones:
        return []
    outline, problems = [], []
    for i, raw in enumerate(bones):
        raw = raw if isinstance(raw, dict) else {}
        joint = raw.get("joint") if isinstance(raw.get("joint"), dict) else {}
        servo = joint.get("servo") if isinstance(joint.get("servo"), dict) else {}
        sid = servo.get("id")
        outline.append(_Outline(i, _text(raw.get("name")), raw.get("parent"), _text(joint.get("name")),
                                sid if isinstance(sid, int) and not isinstance(sid, bool) else None,
                                _text(servo.get("bus"))))
    problems += _check_names(outline, name) + _servos_on_buses(outline, data, name)
    # The tree only when every bone's name and parent can be read: else a bone the schema refused would
    # show up again as "no bone named ..." under its children.
    if all(b.name is not None and (b.parent is None or _text(b.parent)) for b in outline):
        problems += _check_tree(outline, name)
    for i, raw in enumerate(bones):
        where = f"{name}: bones[{i}]"
        bone = _valid(BoneSpec, raw)
        if bone is not None:
            problems += _check_frame(bone, where)
            joint = bone.joint
        else:  # the bone is refused (told above); its joint may still stand on its own
            joint = raw.get("joint") if isinstance(raw, dict) else None
            joint = _valid(JointSpec, joint) if joint is not None else None
        if joint is not None:
            problems += _check_joint(joint, f"{where}.joint")
    return problems


def _duplicates(items: list[tuple[object, str]], what: str, name: str) -> list[str]:
    first: dict[object, str] = {}
    out = []
    for value, where in items:
        if value in first:
            out.append(f"{name}: {where}: duplicate {what} {value!r} (already used at {first[value]})")
        else:
            first[value] = where
    return out


def _check_names(outline: list[_Outline], name: str) -> list[str]:
    bones = [(b.name, f"bones[{b.index}].name") for b in outline if b.name is not None]
    joints = [(b.joint, f"bones[{b.index}].joint.name") for b in outline if b.joint is not None]
    return _duplicates(bones, "bone name", name) + _duplicates(joints, "joint name", name)


def _check_tree(outline: list[_Outline], name: str) -> list[str]:
    names = [b.name for b in outline]
    roots = [b.index for b in outline if b.parent is None]
    problems = []
    if not roots:
        problems.append(f"{name}: bones: no root bone: exactly one bone must have no `parent`")
    elif len(roots) > 1:
        listed = ", ".join(f"bones[{i}] ({names[i]})" for i in roots)
        problems.append(f"{name}: bones: {len(roots)} root bones ({listed}); exactly one may have no `parent`")
    parent_of = {}
    for bone in outline:
        i = bone.index
        if bone.parent is None:
            continue
        if bone.parent not in names:
            near = difflib.get_close_matches(bone.parent, names, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            problems.append(f"{name}: bones[{i}].parent: no bone named {bone.parent!r}{hint}")
        elif bone.parent == bone.name:
            problems.append(f"{name}: bones[{i}].parent: bone {bone.name!r} cannot be its own parent")
        else:
            parent_of[bone.name] = bone.parent
    problems += _check_cycles(parent_of, names, name)
    return problems


def _check_cycles(parent_of: dict[str, str], names: list[str], name: str) -> list[str]:
    reported: set[str] = set()
    problems = []
    for start in names:
        chain, node = [], start
        while node in parent_of and node not in chain:
            chain.append(node)
            node = parent_of[node]
        if node in chain and node not in reported:
            loop = chain[chain.index(node):]
            reported.update(loop)
            i = names.index(node)
            problems.append(f"{name}: bones[{i}].parent: bones form a cycle "
                            f"({' -> '.join(loop + [node])}); every chain must end at the root")
    return problems


def _check_frame(bone: BoneSpec, where: str) -> list[str]:
    problems = []
    if bone.parent is None:
        if bone.attach is not None:
            problems.append(f"{where}.attach: the root bone is placed by `origin`, not `attach`")
        problems += _check_root_axes(bone, where)
    else:
        for key in ("origin", "tangent", "normal"):
            if getattr(bone, key) is not None:
                problems.append(f"{where}.{key}: only the root bone has `{key}`; "
                                "a child is placed by `attach` and `rest_deg`")
    for axis in bone.rest_deg:
        if axis not in AXIS_NAMES:
            problems.append(f"{where}.rest_deg: unknown axis {axis!r} (allowed: {', '.join(AXIS_NAMES)})")
    return problems


def _check_root_axes(bone: BoneSpec, where: str) -> list[str]:
    problems = []
    t = np.array(bone.tangent if bone.tangent is not None else (1.0, 0.0, 0.0))
    n = np.array(bone.normal if bone.normal is not None else (0.0, 1.0, 0.0))
    for key, v in (("tangent", t), ("normal", n)):
        norm = float(np.linalg.norm(v))
        if abs(norm - 1.0) > AXIS_TOLERANCE:
            problems.append(f"{where}.{key}: length is {norm:.4g}, off unit length by {abs(norm - 1):.3g} "
                            f"(allowed {AXIS_TOLERANCE:g}); use a unit vector")
    dot = float(t @ n)
    if abs(dot) > AXIS_TOLERANCE:
        angle = math.degrees(math.acos(max(-1.0, min(1.0, dot / max(np.linalg.norm(t) * np.linalg.norm(n), 1e-300)))))
        problems.append(f"{where}.normal: not perpendicular to tangent: dot product {dot:.3g}, "
                        f"angle {angle:.2f} deg (must be 90 within {AXIS_TOLERANCE:g})")
    return problems


def _check_joint(joint: JointSpec, where: str) -> list[str]:
    problems = []
    if isinstance(joint.axis, str):
        if joint.axis not in AXIS_NAMES:
            problems.append(f"{where}.axis: {joint.axis!r} is not an axis "
                            f"(allowed: {', '.join(AXIS_NAMES)} or [x, y, z])")
    elif np.linalg.norm(joint.axis) < 1e-9:
        problems.append(f"{where}.axis: zero vector; give a direction such as [0, 0, 1] or `binormal`")
    lo, hi = joint.range_deg
    if lo >= hi:
        problems.append(f"{where}.range_deg: min {lo:g} is {'above' if lo > hi else 'equal to'} max {hi:g}")
    servo = joint.servo
    model = SERVO_MODELS.get(servo.model)
    if model is None:
        near = difflib.get_close_matches(servo.model, list(SERVO_MODELS), n=1)
        hint = f"; did you mean {near[0]!r}?" if near else ""
        problems.append(f"{where}.servo.model: unknown servo model {servo.model!r}{hint} "
                        f"(known: {', '.join(SERVO_MODELS)})")
        return problems
    if not model.position_min_ticks <= servo.zero_ticks <= model.position_max_ticks:
        problems.append(f"{where}.servo.zero_ticks: {servo.zero_ticks} is outside the {servo.model}'s "
                        f"{model.position_min_ticks}..{model.position_max_ticks}")
        return problems
    if lo < hi:
        problems += _check_servo_travel(joint, model, where)
    return problems


def _check_servo_travel(joint: JointSpec, model, where: str) -> list[str]:
    """Both ends of the joint range must map to ticks the servo reaches in position mode."""
    servo = joint.servo
    ticks_per_deg = model.resolution_ticks / 360.0 * servo.gear_ratio * servo.direction
    problems = []
    for label, deg in (("min", joint.range_deg[0]), ("max", joint.range_deg[1])):
        ticks = servo.zero_ticks + deg * ticks_per_deg
        if not model.position_min_ticks <= ticks <= model.position_max_ticks:
            problems.append(
                f"{where}.range_deg: {label} {deg:g} deg needs servo {servo.id} ({servo.model}) at tick "
                f"{ticks:.0f}, outside its {model.position_min_ticks}..{model.position_max_ticks} in "
                f"position mode; narrow the range or move zero_ticks")
    return problems


# --- building the frozen Rig ---------------------------------------------------------

def _root_offset(bone: BoneSpec) -> np.ndarray:
    """`T(origin) · [tangent | normal | binormal]`, the axes re-orthonormalized exactly."""
    t = np.array(bone.tangent if bone.tangent is not None else (1.0, 0.0, 0.0), dtype=float)
    n = np.array(bone.normal if bone.normal is not None else (0.0, 1.0, 0.0), dtype=float)
    t /= np.linalg.norm(t)
    n -= (n @ t) * t
    n /= np.linalg.norm(n)
    m = np.eye(4)
    m[:3, 0], m[:3, 1], m[:3, 2] = t, n, np.cross(t, n)
    m[:3, 3] = bone.origin if bone.origin is not None else (0.0, 0.0, 0.0)
    return m


def _child_offset(bone: BoneSpec, parent_length: float) -> np.ndarray:
    """`T(attach) · R_rest`, R_rest the intrinsic rotations of `rest_deg` in written order."""
    m = np.eye(4)
    m[:3, 3] = bone.attach if bone.attach is not None else (parent_length, 0.0, 0.0)
    rot = np.eye(3)
    for axis, deg in bone.rest_deg.items():
        rot = rot @ rotation_about(AXIS_NAMES[axis], math.radians(deg))
    m[:3, :3] = rot
    return m


def _axis_vector(axis) -> np.ndarray:
    v = np.array(AXIS_NAMES[axis] if isinstance(axis, str) else axis, dtype=float)
    return v / np.linalg.norm(v)


def _build(spec: RigSpec, path: Path) -> Rig:
    index = {b.name: i for i, b in enumerate(spec.bones)}
    names = bus_names(None, spec.buses)  # a servo without `bus:` is on the rig's only bus
    bones, joints = [], []
    for i, b in enumerate(spec.bones):
        parent = index[b.parent] if b.parent is not None else -1
        offset = _root_offset(b) if parent < 0 else _child_offset(b, spec.bones[parent].length)
        joint_index = -1
        if b.joint is not None:
            joint_index = len(joints)
            joints.append(_build_joint(b.joint, joint_index, i, on_bus(b.joint.servo.bus, names)))
        bones.append(Bone(b.name, i, parent, b.length, offset, joint_index, b.mass_kg))
    shell = None
    if spec.shell is not None:
        mesh = (path.parent / spec.shell.mesh).resolve() if spec.shell.mesh else None
        shell = _build_shell(spec.shell, mesh)
    buses = build_buses(spec.bus if spec.bus is not None else BusSpec(), spec.buses)
    return Rig(name=spec.name, path=path, control_rate_hz=spec.control_rate_hz, on_stop=spec.on_stop,
               on_fault=spec.on_fault, bus_port=buses[0].port, bus_baudrate=buses[0].baudrate,
               max_temperature_c=min(b.max_temperature_c for b in buses), buses=buses,
               bones=tuple(bones), joints=tuple(joints), shell=shell, cages=build_cages(spec.cages, path.parent),
               preflight=Preflight(**spec.preflight.model_dump()))


def _build_shell(spec: ShellSpec, mesh: Path | None) -> Shell:
    radius = spec.radius_m if isinstance(spec.radius_m, float | int) else DEFAULT_RADIUS_M
    by_bone = tuple(spec.radius_m.items()) if isinstance(spec.radius_m, dict) else ()
    parts = tuple(ShellPart(**p.model_dump()) for p in spec.parts or ())
    return Shell(mesh=mesh, generate=spec.generate, weights=spec.weight_method, radius_m=float(radius),
                 radius_by_bone=by_bone, taper=spec.taper, parts=parts, blend_m=spec.blend_m, cell_m=spec.cell_m,
                 max_stretch=spec.max_stretch)


def _build_joint(j: JointSpec, index: int, bone: int, bus: str = DEFAULT_BUS) -> Joint:
    s = j.servo
    servo = Servo(id=s.id, model=SERVO_MODELS[s.model], direction=s.direction,
                  zero_ticks=s.zero_ticks, gear_ratio=s.gear_ratio, bus=bus)
    return Joint(name=j.name, index=index, bone=bone, axis=_axis_vector(j.axis),
                 lower=math.radians(j.range_deg[0]), upper=math.radians(j.range_deg[1]),
                 max_speed=math.radians(j.max_speed_dps), max_accel=math.radians(j.max_accel_dps2),
                 servo=servo)
