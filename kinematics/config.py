"""Reading the YAML files puppeteers write, and saying what is wrong with them.

Every problem is one line: ``<file>: <field path>: <what is wrong and what is allowed>``,
e.g. ``arm3.yaml: bones[2].joint.range_deg: min 30 is above max 10``. A `ConfigError`
carries all the lines found in one file, so a puppeteer fixes them in one pass.
Shared by the rig loader and the show loader (`controller/show.py`).
"""

from __future__ import annotations

import difflib
from pathlib import Path
from typing import Any, Iterable

import yaml


class ConfigError(ValueError):
    """A rig or show file that cannot be used. ``problems`` holds one line per problem."""

    def __init__(self, problems: Iterable[str]):
        self.problems = list(problems)
        super().__init__("\n".join(self.problems))


def field_path(loc: Iterable[Any]) -> str:
    """``("bones", 2, "joint", "range_deg")`` -> ``"bones[2].joint.range_deg"``."""
    out = ""
    for part in loc:
        if isinstance(part, int):
            out += f"[{part}]"
        else:
            out += f".{part}" if out else str(part)
    return out or "(top level)"


# libyaml's parser when PyYAML was built with it: a 10-minute recorded take is ~40k keys, which
# the pure-Python parser takes seconds over. Same safe constructors either way.
_SafeBase = getattr(yaml, "CSafeLoader", yaml.SafeLoader)


class _UniqueKeyLoader(_SafeBase):
    """SafeLoader that refuses a key written twice in one mapping.

    PyYAML silently keeps the last of two equal keys; a puppeteer who pasted a second
    `range_deg` under a joint would get whichever came last without a word.
    """

    def construct_mapping(self, node, deep=False):
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            if key in seen:
                raise yaml.MarkedYAMLError(
                    problem=f"key {key!r} appears twice in one mapping (first on line {seen[key] + 1})",
                    problem_mark=key_node.start_mark,
                )
            seen[key] = key_node.start_mark.line
        return yaml.constructor.SafeConstructor.construct_mapping(self, node, deep=deep)


def load_yaml(path: str | Path) -> Any:
    """Parse a YAML file; syntax errors become a one-line `ConfigError` with the line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError([f"{path}: no such file"]) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError([f"{path}: cannot read: {exc}"]) from None
    try:
        return yaml.load(text, Loader=_UniqueKeyLoader)
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f"line {mark.line + 1} column {mark.column + 1}" if mark else "somewhere"
        problem = exc.problem or exc.context or "syntax error"
        raise ConfigError([f"{path.name}: {where}: YAML syntax: {problem}"]) from None
    except yaml.YAMLError as exc:
        raise ConfigError([f"{path.name}: YAML syntax: {exc}"]) from None


def _allowed_keys(model_cls, loc) -> list[str]:
    """Keys allowed where an unknown key stood, walking the pydantic annotations along `loc`."""
    annotation = model_cls
    for part in loc[:-1]:
        fields = getattr(_inner_model(annotation), "model_fields", None)
        if fields is not None and isinstance(part, str) and part in _field_names(fields):
            annotation = _field_names(fields)[part].annotation
        else:  # a list index or a mapping key: step into the container's item type
            args = [a for a in getattr(annotation, "__args__", ()) if a is not type(None)]
            annotation = args[-1] if args else None
    model = _inner_model(annotation)
    return list(_field_names(model.model_fields)) if model is not None else []


def _field_names(fields) -> dict:
    """Field infos keyed by the name a user writes (the alias where there is one)."""
    return {(info.alias or name): info for name, info in fields.items()}


def _inner_model(annotation):
    """The pydantic model inside `Model`, `list[Model]`, `dict[str, Model]`, `Model | None`."""
    if hasattr(annotation, "model_fields"):
        return annotation
    for arg in reversed(getattr(annotation, "__args__", ())):
        inner = _inner_model(arg)
        if inner is not None:
            return inner
    return None


def pydantic_problems(name: str, exc, model_cls) -> list[str]:
    """One line per pydantic error, worded for a puppeteer rather than a programmer."""
    lines = []
    for err in exc.errors(include_url=False):
        loc = tuple(err["loc"])
        kind = err["type"]
        if kind == "extra_forbidden":
            key = loc[-1]
            allowed = _allowed_keys(model_cls, loc)
            near = difflib.get_close_matches(str(key), allowed, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else ""
            lines.append(f"{name}: {field_path(loc)}: unknown key{hint} (allowed: {', '.join(allowed)})")
        elif kind == "missing":
            lines.append(f"{name}: {field_path(loc)}: missing (required)")
        elif kind in ("finite_number",):
            lines.append(f"{name}: {field_path(loc)}: must be a finite number, not {err.get('input')!r}")
        else:
            msg = err["msg"]
            if msg.startswith("Value error, "):
                msg = msg[len("Value error, "):]
            lines.append(f"{name}: {field_path(loc)}: {msg}")
    return lines
