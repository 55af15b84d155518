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
    """SafeLoader that notes every key written twice in one mapping (in ``duplicates``), keeping the last.

    PyYAML silently keeps the last of two equal keys; a puppeteer who pasted a second
    `range_deg` under a joint would get whichever came last without a word. Noted rather than
    raised, so that the rest of the file is still checked and every problem told in one pass.
    """

    def __init__(self, stream):
        super().__init__(stream)
        self.duplicates: list[tuple[Any, int, int, int]] = []  # key, line, column, first line (0-based)

    def construct_mapping(self, node, deep=False):
        seen: dict[Any, int] = {}
        for key_node, _ in node.value:
            key = self.construct_object(key_node, deep=deep)
            try:
                first = seen.get(key)
            except TypeError:  # an unhashable key: SafeConstructor says so below, with its line
                break
            if first is not None:
                mark = key_node.start_mark
                self.duplicates.append((key, mark.line, mark.column, first))
            seen[key] = key_node.start_mark.line
        return yaml.constructor.SafeConstructor.construct_mapping(self, node, deep=deep)


def read_yaml(path: str | Path) -> tuple[Any, list[str]]:
    """Parse a YAML file into (data, problems): a key written twice is a problem line, the rest still read.

    A file that cannot be parsed at all (missing, binary, a syntax error) raises a one-line `ConfigError`.
    """
    path = Path(path)
    loader = _UniqueKeyLoader(_read_text(path))
    try:
        data = loader.get_single_data()
    except yaml.MarkedYAMLError as exc:
        mark = exc.problem_mark
        where = f"line {mark.line + 1} column {mark.column + 1}" if mark else "somewhere"
        problem = exc.problem or exc.context or "syntax error"
        raise ConfigError([f"{path.name}: {where}: YAML syntax: {problem}"]) from None
    except yaml.YAMLError as exc:
        raise ConfigError([f"{path.name}: YAML syntax: {exc}"]) from None
    finally:
        loader.dispose()
    problems = [f"{path.name}: line {line + 1} column {col + 1}: YAML syntax: key {key!r} appears twice in one "
                f"mapping (first on line {first + 1}); delete one" for key, line, col, first in loader.duplicates]
    return data, problems


def load_yaml(path: str | Path) -> Any:
    """Parse a YAML file; every problem (syntax, a key written twice) raises a `ConfigError` with its line."""
    data, problems = read_yaml(path)
    if problems:
        raise ConfigError(problems)
    return data


def _read_text(path: Path) -> str:
    """The file's text; a missing, unreadable, binary or non-UTF-8 file is one line naming it."""
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise ConfigError([f"{path}: no such file"]) from None
    except IsADirectoryError:
        raise ConfigError([f"{path}: is a folder; give a YAML file"]) from None
    except OSError as exc:
        raise ConfigError([f"{path}: cannot read: {exc.strerror or exc}"]) from None
    if b"\0" in raw:
        raise ConfigError([f"{path.name}: not a text file (it holds NUL bytes); give a YAML file"])
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        line = raw.count(b"\n", 0, exc.start) + 1
        raise ConfigError([f"{path.name}: line {line}: not UTF-8 text (byte 0x{raw[exc.start]:02x} at offset "
                           f"{exc.start}); save it as UTF-8, or give a YAML file rather than a binary one"]) from None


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
    """One line per pydantic error, worded for a puppeteer rather than a programmer.

    A misspelled required key is one line, not two: ``nmae: unknown key; did you mean 'name'?`` stands
    for pydantic's "name: missing" and "nmae: extra" together.
    """
    errors = exc.errors(include_url=False)
    missing = {tuple(err["loc"]) for err in errors if err["type"] == "missing"}
    meant: set[tuple] = set()  # the missing keys that a misspelled key stands for: told on its line
    lines: list[tuple[tuple, str]] = []
    for err in errors:
        loc = tuple(err["loc"])
        kind = err["type"]
        where = f"{name}: {field_path(loc)}"
        if kind == "extra_forbidden":
            allowed = _allowed_keys(model_cls, loc)
            near = difflib.get_close_matches(str(loc[-1]), allowed, n=1)
            if near and loc[:-1] + (near[0],) in missing:
                meant.add(loc[:-1] + (near[0],))
                lines.append((loc, f"{where}: unknown key; did you mean {near[0]!r}? (required, and not given)"))
            else:
                hint = f"; did you mean {near[0]!r}?" if near else ""
                lines.append((loc, f"{where}: unknown key{hint} (allowed: {', '.join(allowed)})"))
        elif kind == "missing":
            lines.append((loc, f"{where}: missing (required)"))
        elif kind == "finite_number":
            lines.append((loc, f"{where}: must be a finite number, not {err.get('input')!r}"))
        elif kind == "string_too_short":
            lines.append((loc, f"{where}: must not be empty"))
        elif kind == "too_short":
            n = err.get("ctx", {}).get("min_length", 1)
            lines.append((loc, f"{where}: empty; give at least {n} item{'s' if n != 1 else ''}"))
        else:
            msg = err["msg"]
            if msg.startswith("Value error, "):
                msg = msg[len("Value error, "):]
            lines.append((loc, f"{where}: {msg}"))
    return [line for loc, line in lines if not (loc in meant and loc in missing)]
