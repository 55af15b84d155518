"""The rig file's ``shell:`` block: its schema (pydantic) and the checks that need the bones.

Form (metres; a part's vectors are in its bone's frame: tangent x along the bone, normal y, binormal z):

- ``shell: {mesh: shells/arm3.obj, weights: blend}``: a scanned or modelled mesh;
- ``shell: {generate: tube, radius_m: 0.03, taper: 0.25}``: a sleeve around the bones; ``radius_m`` is one
  number or a mapping ``{upper_arm: 0.04, forearm: 0.03}`` (bones not named get :data:`DEFAULT_RADIUS_M`);
- ``shell: {generate: sculpt, parts: [...], blend_m: 0.01, cell_m: 0.004}``: primitives on bones, blended
  with a smooth union and meshed (``skin_preview/sculpt.py``); a part is
  ``{bone: head, shape: ellipsoid, radii_m: [..], offset_m: [..]}``, ``{shape: sphere, radius_m}``,
  ``{shape: capsule, radius_m, to_m}`` or ``{shape: cone, radius_m, end_radius_m, to_m}``; ``carve: true``
  cuts it from the parts listed before it (a mouth, an eye socket; an eyeball listed after its socket stays);
  a part's own ``blend_m`` is the radius it melts in with (an eyeball's small, a jaw's large). Its weights default to ``parts`` (each part's share of the union).

``weights: heat`` is bone heat (:mod:`skin_preview.heat`) on any shell; ``max_stretch: 1.3`` is the stretch
ratio past which `check SHOW --strain` fails (and the saturation of `preview SHOW --strain`'s colours).
"""

from __future__ import annotations

import difflib
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

#: A tube bone's radius where the rig names none, metres: a finger-thick sleeve at desk-arm sizes.
DEFAULT_RADIUS_M = 0.02

Vec3 = tuple[float, float, float]

#: What each shape reads besides ``bone``, ``offset_m`` and ``carve`` (the rest is refused, so a
#: ``radii_m`` on a sphere is told rather than silently ignored).
SHAPE_FIELDS = {
    "sphere": ("radius_m",),
    "ellipsoid": ("radii_m",),
    "capsule": ("radius_m", "to_m"),
    "cone": ("radius_m", "end_radius_m", "to_m"),
}


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class PartSpec(_Spec):
    bone: str = Field(min_length=1)
    shape: Literal["sphere", "ellipsoid", "capsule", "cone"]
    offset_m: Vec3 = (0.0, 0.0, 0.0)
    radius_m: float | None = Field(default=None, gt=0, le=2)
    radii_m: tuple[float, float, float] | None = None
    end_radius_m: float | None = Field(default=None, gt=0, le=2)
    to_m: Vec3 | None = None
    carve: bool = False
    blend_m: float | None = Field(default=None, gt=0, le=0.2)  # this part's blend, crisper (an eyeball) or softer

    @model_validator(mode="after")
    def _fields_of_its_shape(self):
        wanted = SHAPE_FIELDS[self.shape]
        missing = [f for f in wanted if getattr(self, f) is None]
        extra = [f for f in ("radius_m", "radii_m", "end_radius_m", "to_m")
                 if f not in wanted and getattr(self, f) is not None]
        if missing or extra:
            told = [f"missing {', '.join(missing)}"] if missing else []
            told += [f"{', '.join(extra)} not used"] if extra else []
            raise ValueError(f"a {self.shape} takes {', '.join(wanted)} ({'; '.join(told)})")
        if self.radii_m is not None and not all(0 < r <= 2 for r in self.radii_m):
            raise ValueError(f"radii_m: every semi-axis must be > 0 and <= 2 m, got {list(self.radii_m)}")
        return self


class ShellSpec(_Spec):
    mesh: str | None = None
    generate: Literal["tube", "sculpt"] | None = None
    radius_m: float | dict[str, float] = DEFAULT_RADIUS_M
    taper: float = Field(default=0.25, ge=0, lt=1)
    parts: list[PartSpec] | None = Field(default=None, min_length=1)
    blend_m: float = Field(default=0.01, gt=0, le=0.2)
    cell_m: float = Field(default=0.004, ge=0.001, le=0.1)
    weights: Literal["nearest", "blend", "from-file", "parts", "heat"] | None = None
    max_stretch: float = Field(default=1.3, gt=1, le=10)  # `check SHOW --strain` fails past it (or below 1 / it)

    @model_validator(mode="after")
    def _one_source(self):
        if (self.mesh is None) == (self.generate is None):
            raise ValueError("give exactly one of `mesh: <file>` or `generate: tube` (or `generate: sculpt` with its `parts`)")
        if (self.generate == "sculpt") != (self.parts is not None):
            raise ValueError("`parts:` goes with `generate: sculpt`, and a sculpt needs its parts")
        if self.weights == "parts" and self.generate != "sculpt":
            raise ValueError("weights: `parts` is the sculpt's own weights; use nearest, blend, heat or from-file")
        radii = self.radius_m.values() if isinstance(self.radius_m, dict) else [self.radius_m]
        if not all(0 < r <= 1 for r in radii):
            raise ValueError(f"radius_m: every radius must be > 0 and <= 1 m, got {self.radius_m!r}")
        return self

    @property
    def weight_method(self) -> str:
        return self.weights or ("parts" if self.generate == "sculpt" else "blend")


def check_shell(shell: ShellSpec | None, bone_names: list[str], name: str) -> list[str]:
    """The shell's bone names against the rig's: one line per unknown name, with the nearest and the allowed."""
    if shell is None:
        return []
    named = []
    if isinstance(shell.radius_m, dict):
        named += [(bone, f"shell.radius_m.{bone}") for bone in shell.radius_m]
    named += [(part.bone, f"shell.parts[{i}].bone") for i, part in enumerate(shell.parts or ())]
    problems = []
    for bone, where in named:
        if bone not in bone_names:
            near = difflib.get_close_matches(bone, bone_names, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            problems.append(f"{name}: {where}: no bone named {bone!r}{hint} (allowed: {', '.join(bone_names)})")
    return problems
