"""The servo mapping file (``servos.yaml``): which glTF joints are hinges driven by which servo, about which axis.

Data form
---------
:class:`MappingSpec` (pydantic, frozen), from :func:`load_mapping`: the rig's header fields (``name``,
``control_rate_hz``, ``on_stop``, ``bus``) and ``joints: {<glTF joint name>: MapJointSpec}``, each
the rig's joint fields (``name``, ``axis``, ``range_deg`` optional, speeds, ``servo``). The glTF
joints it does not name become fixed bones.

The axis vocabulary
-------------------
The mapping's ``axis:`` (:data:`MAPPING_AXES`): ``x``, ``y``, ``z``, ``-x``, ``-y``, ``-z`` name the glTF
joint's own local axes (what Blender shows as the bone's local X, Y, Z: Blender's +y runs along the
bone), ``[x, y, z]`` is a vector in that local frame; ``tangent``, ``normal``, ``binormal`` (and
``-tangent``, ``-normal``, ``-binormal``, written to the rig file as vectors) name the imported bone's frame (tangent = along the bone, a twist; normal and binormal as
:mod:`controller.gltf.frames` chooses them). The rig file gets the same physical axis in the bone
frame, ``A^T`` times it (exact; ``A`` the bone's relabelling, :func:`controller.gltf.frames.tangent_axes`):
a name where it is one of the bone frame's axes, else the vector (:func:`mapped_axis`). A negative
axis turns the angles' sign.

Messages: a mapping's problems name the mapping file and its field (``servos.yaml: joints.<glTF
joint>.axis: ...``); a rig-check problem about a mapped joint is reworded so (:func:`in_mapping_terms`).
"""

from __future__ import annotations

import difflib
import math
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from kinematics.config import ConfigError, load_yaml, pydantic_problems
from kinematics.rig_file import BusSpec, JointSpec

#: The imported bone frame's axis names (kinematics.rig.AXIS_NAMES): tangent along the bone.
BONE_AXES = ("tangent", "normal", "binormal")
#: The mapping's ``axis:`` names for the glTF joint's own local axes (Blender's bone-local X, Y, Z),
#: as unit vectors in that frame. ``tangent``, ``normal`` and ``binormal`` (kinematics.rig.AXIS_NAMES)
#: name the imported bone's frame, and ``[x, y, z]`` is a vector in the glTF joint's local frame.
GLTF_AXES: dict[str, tuple[float, float, float]] = {
    "x": (1.0, 0.0, 0.0), "y": (0.0, 1.0, 0.0), "z": (0.0, 0.0, 1.0),
    "-x": (-1.0, 0.0, 0.0), "-y": (0.0, -1.0, 0.0), "-z": (0.0, 0.0, -1.0),
}
#: The bone frame's axes turned round (a negative axis turns the angles' sign, as ``-x`` does).
NEGATED_BONE_AXES = tuple(f"-{a}" for a in BONE_AXES)
#: Every name a mapping's ``axis:`` takes (besides a vector), for messages and the CLI help.
MAPPING_AXES = (*GLTF_AXES, *BONE_AXES, *NEGATED_BONE_AXES)


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class MapJointSpec(JointSpec):
    """A mapped joint: the rig's joint fields; without ``range_deg`` the import proposes one from the clips.
    ``axis`` is in the glTF joint's terms (``x`` .. ``-z``, or ``[x, y, z]`` in its local frame) or the
    imported bone frame's (``tangent``, ``normal``, ``binormal``): :data:`MAPPING_AXES`, :func:`mapped_axis`."""

    range_deg: tuple[float, float] | None = None


class MappingSpec(_Spec):
    """``servos.yaml``: which glTF joints are driven by which servo (the rest become fixed bones)."""

    name: str | None = Field(default=None, min_length=1)
    control_rate_hz: float = Field(default=100.0, gt=0, le=1000)
    on_stop: Literal["hold", "relax"] = "hold"
    bus: BusSpec = BusSpec()
    joints: dict[str, MapJointSpec] = Field(default_factory=dict)


def load_mapping(path) -> MappingSpec:
    """The mapping file at `path`, checked; ConfigError (one line per problem, naming the field) otherwise."""
    path = Path(path)
    data = load_yaml(path)
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError([f"{path.name}: (top level): a mapping file is a mapping with `joints:`"])
    try:
        return MappingSpec.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(pydantic_problems(path.name, exc, MappingSpec)) from None


# --------------------------------------------------------------------------- axes

def mapped_axis(axis, frame_axes: np.ndarray, field_name: str):
    """The rig's joint axis for a mapping's ``axis`` (module docstring): a name of
    ``kinematics.rig.AXIS_NAMES`` when it is one of the bone frame's axes, else ``[x, y, z]`` in the
    bone frame. frame_axes (3, 3): the bone frame in the glTF joint's local frame
    (:func:`controller.gltf.frames.tangent_axes`), a signed permutation, so the conversion is exact. Raises ConfigError (one line, naming `field_name`)."""
    from kinematics.rig import AXIS_NAMES

    if isinstance(axis, str):
        if axis in AXIS_NAMES:
            return axis
        if axis in NEGATED_BONE_AXES:  # the rig file has no negative names: its vector in the bone frame
            return [-x + 0.0 for x in AXIS_NAMES[axis[1:]]]
        if axis not in GLTF_AXES:
            plain = axis.strip().lower().removeprefix("+")  # "Z", "+y": a name written another way
            near = [plain] if plain in MAPPING_AXES else difflib.get_close_matches(plain, MAPPING_AXES, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            raise ConfigError([f"{field_name}: {axis!r} is not an axis (allowed: {', '.join(GLTF_AXES)}: the glTF "
                               f"joint's local axes, as Blender's bone-local X, Y, Z; {', '.join(BONE_AXES)} (or "
                               f"{', '.join(NEGATED_BONE_AXES)}): the imported bone's frame, tangent along the "
                               f"bone; or [x, y, z] in the glTF joint's local frame){hint}"])
        v = np.array(GLTF_AXES[axis])
    else:
        v = np.array(axis, dtype=float)
        if not np.linalg.norm(v) > 1e-9:
            raise ConfigError([f"{field_name}: zero vector; give a direction in the glTF joint's local frame, "
                               "such as [0, 0, 1], or a name such as `z`"])
    rig = np.asarray(frame_axes).T @ v
    named = next((n for n, e in AXIS_NAMES.items() if np.array_equal(rig, e)), None)
    return named if named is not None else [float(x) + 0.0 for x in rig]


def axis_label(v: np.ndarray) -> str:
    """A mapping's ``axis:`` for a unit vector in the glTF joint's local frame: ``x``, ``y`` or ``z``
    within 1 deg (either sign: the sign only flips the angles), else ``[x, y, z]``."""
    for name in ("x", "y", "z"):
        if abs(float(np.dot(v, GLTF_AXES[name]))) > math.cos(math.radians(1.0)):
            return name
    return "[" + ", ".join(f"{x:.3f}" for x in v) + "]"


# --------------------------------------------------------------------------- messages

def in_mapping_terms(problems: list[str], bones: list[dict], rig_file: str, map_name: str) -> list[str]:
    """Rig-check lines about ``bones[i].joint...`` reworded as ``<map>: joints.<glTF joint>...``."""
    import re

    def field(m):
        return f"joints.{bones[int(m.group(1))]['name']}"

    out = []
    for line in problems:
        if re.match(rf"{re.escape(rig_file)}: bones\[\d+\]\.joint\b", line):
            line = map_name + re.sub(r"bones\[(\d+)\]\.joint", field, line[len(rig_file):])
        out.append(line)
    return out
