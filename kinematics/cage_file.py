"""The rig file's ``cages:`` block: coarse closed cages that carry a soft part of the shell (lips, cheeks).

Form (metres, the rig's rest pose; skin_preview/cage_part.py does the deforming)::

    cages:
      lips:
        mesh: head_lips_cage.obj    # a closed triangle mesh (OBJ), beside the rig file; vertices numbered from 0
        part: inside                # which shell vertices it carries: every one inside the cage, or
                                    # {bones: [jaw]}: those inside whose heaviest skin weight is one of these bones
        falloff_m: 0.006            # inside the cage the shell follows it fully from this depth on, blending
                                    # smoothly into its skinned position toward the cage's surface
        default: {bone: head}       # the cage vertices not listed under `vertices`
        vertices:                   # cage vertex index, range A-B or list A,B,C: what moves them
          0-5: {bone: jaw}                       # rigidly with one bone
          6,9: {bones: {head: 0.5, jaw: 0.5}}    # or a blend of bones (linear; weights normalised)

A cage vertex follows its bones as a skinned vertex would (linear blending of the bones' rest-to-posed
transforms), and the shell vertices inside follow the cage by mean-value coordinates computed once at rest.
Listing a vertex twice, naming an unknown bone or a vertex the cage does not have is refused, one line each.
"""

from __future__ import annotations

import difflib
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, model_validator

__all__ = ["Cage", "CageDriver", "CagePartSpec", "CageSpec", "DriverSpec", "build_cages", "check_cages",
           "vertex_keys"]


class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class DriverSpec(_Spec):
    bone: str | None = Field(default=None, min_length=1)
    bones: dict[str, float] | None = Field(default=None, min_length=1)

    @model_validator(mode="after")
    def _one_driver(self):
        if (self.bone is None) == (self.bones is None):
            raise ValueError("give one of `bone: <name>` or `bones: {<name>: <weight>, ...}`")
        if self.bones is not None and not all(w > 0 for w in self.bones.values()):
            raise ValueError(f"bones: every weight must be > 0, got {self.bones}")
        return self

    def weights(self) -> tuple[tuple[str, float], ...]:
        """(bone, weight) pairs, weights summing to 1."""
        if self.bone is not None:
            return ((self.bone, 1.0),)
        total = sum(self.bones.values())
        return tuple((b, w / total) for b, w in self.bones.items())


class CagePartSpec(_Spec):
    bones: list[str] = Field(min_length=1)


class CageSpec(_Spec):
    mesh: str = Field(min_length=1)
    part: Literal["inside"] | CagePartSpec = "inside"
    falloff_m: float = Field(default=0.005, ge=0, le=0.2)
    default: DriverSpec
    vertices: dict[int | str, DriverSpec] = {}


@dataclass(frozen=True)
class CageDriver:
    """What moves one cage vertex: bones and their weights (summing to 1)."""

    bones: tuple[tuple[str, float], ...]


@dataclass(frozen=True)
class Cage:
    """One cage of the rig (the ``cages:`` block), as the loader built it."""

    name: str
    mesh: Path                            # resolved beside the rig file
    part_bones: tuple[str, ...] | None    # None: every shell vertex inside the cage
    falloff_m: float
    default: CageDriver
    vertices: tuple[tuple[tuple[int, ...], CageDriver], ...]  # (cage vertex indices, what moves them), file order


def vertex_keys(key) -> list[int] | None:
    """The cage vertex indices a `vertices:` key names (``3``, ``"0-5"``, ``"6,9"``), or None if it is none of those."""
    if isinstance(key, int):
        return [key] if key >= 0 else None
    text = str(key).replace(" ", "")
    if re.fullmatch(r"\d+-\d+", text):
        lo, hi = (int(t) for t in text.split("-"))
        return list(range(lo, hi + 1)) if lo <= hi else None
    if re.fullmatch(r"\d+(,\d+)*", text):
        return [int(t) for t in text.split(",")]
    return None


def check_cages(cages: dict[str, CageSpec] | None, bone_names: list[str], name: str) -> list[str]:
    """One line per unknown bone (with the nearest and the allowed), bad vertex key, or vertex listed twice."""
    problems = []
    for cage, spec in (cages or {}).items():
        where = f"{name}: cages.{cage}"
        named = [(b, f"{where}.part.bones") for b in (spec.part.bones if isinstance(spec.part, CagePartSpec) else ())]
        for label, driver in [("default", spec.default), *((f"vertices.{k}", d) for k, d in spec.vertices.items())]:
            named += [(b, f"{where}.{label}") for b, _ in driver.weights()]
        for bone, at in named:
            if bone not in bone_names:
                near = difflib.get_close_matches(bone, bone_names, n=1)
                hint = f"; did you mean {near[0]!r}?" if near else ""
                problems.append(f"{at}: no bone named {bone!r}{hint} (allowed: {', '.join(bone_names)})")
        seen: dict[int, str] = {}
        for key in spec.vertices:
            indices = vertex_keys(key)
            if indices is None:
                problems.append(f"{where}.vertices: {key!r} is not a cage vertex index (0, 1, ...), a range A-B "
                                "or a list A,B,C")
                continue
            for i in indices:
                if i in seen:
                    problems.append(f"{where}.vertices: cage vertex {i} is under both {seen[i]!r} and {key!r}; "
                                    "give each vertex one driver")
                    break
                seen[i] = str(key)
    return problems


def build_cages(cages: dict[str, CageSpec] | None, folder: Path) -> tuple[Cage, ...]:
    """The checked ``cages:`` block as :class:`Cage` rows (meshes resolved against the rig file's ``folder``)."""
    built = []
    for cage, spec in (cages or {}).items():
        part = tuple(spec.part.bones) if isinstance(spec.part, CagePartSpec) else None
        vertices = tuple((tuple(vertex_keys(k)), CageDriver(d.weights())) for k, d in spec.vertices.items())
        built.append(Cage(cage, (folder / spec.mesh).resolve(), part, spec.falloff_m,
                          CageDriver(spec.default.weights()), vertices))
    return tuple(built)
