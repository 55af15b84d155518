"""A show file's text edited in place: a key's numbers replaced where they changed, everything else byte for byte.

Data form: the file's text (``str``) and, parsed from it after every edit, PyYAML's node tree with each node's
character span (``start_mark.index`` .. ``end_mark.index``). A written key is addressed as (joint, i): the i-th
item of ``tracks.JOINT.keys``, and read as its *fields*, an ordered ``{name: source text}`` with names from
``t, dt, deg, ddeg, hold, interp, ease, in, out`` (``[1.6, 0]`` reads ``{"t": "1.6", "deg": "0"}``,
``[2, hold]`` reads ``{"t": "2", "hold": "hold"}``).

Why text and not a round-trip YAML library: ruamel.yaml's round trip re-indents a file to one indent and joins a
flow list wrapped over lines into one long line (the example shows do both), so a one-number edit would rewrite
half the file. Here an edit touches only the characters of what changed: comments, anchors, wrapping, spacing and
the spelling of every other number stay as written. A key whose form must change (an ease added to ``[t, deg]``)
is rewritten on its own, as one flow item. Keys shared through an anchor and alias, or merged with ``<<``, are
refused: an edit there would change every place that uses them.
"""

from __future__ import annotations

import json
import re

import yaml

#: The short list form's fields, by position.
LIST_FORMS = (("t", "deg"), ("t", "deg", "interp"), ("t", "hold"), ("t", "hold", "interp"))
_PLAIN_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class ShowText:
    """The text of one show file, with the key edits the timeline makes (`file` names it in messages)."""

    def __init__(self, text: str, file: str):
        self.file = file
        self.text = text
        self._parse()

    def _parse(self) -> None:
        self.root = yaml.compose(self.text, Loader=yaml.SafeLoader)
        seen: dict[int, int] = {}
        self._count(self.root, seen)
        self._shared = {node_id for node_id, n in seen.items() if n > 1}

    def _count(self, node, seen: dict[int, int]) -> None:
        if node is None:
            return
        seen[id(node)] = seen.get(id(node), 0) + 1
        if seen[id(node)] > 1:
            return
        if isinstance(node, yaml.SequenceNode):
            for item in node.value:
                self._count(item, seen)
        elif isinstance(node, yaml.MappingNode):
            for key, value in node.value:
                self._count(key, seen)
                self._count(value, seen)

    # --- finding -----------------------------------------------------------------------------------
    def _tracks(self):
        return _get(self.root, "tracks") if isinstance(self.root, yaml.MappingNode) else None

    def _keys_node(self, joint: str):
        """The sequence node of tracks.JOINT.keys, checked editable; None when the joint has no track."""
        tracks = self._tracks()
        track = _get(tracks, joint) if isinstance(tracks, yaml.MappingNode) else None
        if track is None:
            return None
        where = f"{self.file}: tracks.{joint}"
        keys = _get(track, "keys") if isinstance(track, yaml.MappingNode) else None
        if not isinstance(keys, yaml.SequenceNode):
            raise ValueError(f"{where}: has no `keys` list here to edit (edit it in the file)")
        for node, what in ((track, where), (keys, f"{where}.keys")):
            if id(node) in self._shared or _has_merge(node):
                raise ValueError(f"{what}: is shared through a YAML anchor (&) and alias (*) or a merge (<<), so an "
                                 "edit here would change every place that uses it; edit it in the file")
        return keys

    def key_count(self, joint: str) -> int:
        keys = self._keys_node(joint)
        return 0 if keys is None else len(keys.value)

    def _key_node(self, joint: str, i: int):
        keys = self._keys_node(joint)
        if keys is None or not 0 <= i < len(keys.value):
            raise IndexError(f"{self.file}: tracks.{joint}.keys[{i}]: no such key")
        node = keys.value[i]
        if id(node) in self._shared or _has_merge(node):
            raise ValueError(f"{self.file}: tracks.{joint}.keys[{i}]: is shared through a YAML anchor and alias; "
                             "edit it in the file")
        return keys, node

    def key_fields(self, joint: str, i: int) -> dict[str, str]:
        """The fields of tracks.JOINT.keys[i] as written: {name: source text}, in the file's order."""
        return {name: self._slice(node) for name, node in _field_nodes(self._key_node(joint, i)[1]).items()}

    def _slice(self, node) -> str:
        return self.text[_body_start(self.text, node):node.end_mark.index]

    # --- editing -----------------------------------------------------------------------------------
    def replace_key(self, joint: str, i: int, fields: dict[str, str]) -> None:
        """Write tracks.JOINT.keys[i] with `fields` ({name: text}): only the changed values' characters where the
        field names stay; the key alone, as one flow item, where they change."""
        _, node = self._key_node(joint, i)
        old = _field_nodes(node)
        if list(old) == list(fields):
            edits = [(_body_start(self.text, n), n.end_mark.index, fields[name]) for name, n in old.items()
                     if self._slice(n) != fields[name]]
            for start, end, text in sorted(edits, reverse=True):
                self.text = self.text[:start] + text + self.text[end:]
        elif getattr(node, "flow_style", False):
            short = isinstance(node, yaml.SequenceNode) and tuple(fields) in LIST_FORMS
            self._splice(_body_start(self.text, node), node.end_mark.index, render_key(fields, short))
        else:
            raise ValueError(f"{self.file}: tracks.{joint}.keys[{i}]: is written as a block mapping; this edit would "
                             "change its fields (edit it in the file, or write the key as {t: ..., deg: ...})")
        self._parse()

    def insert_key(self, joint: str, i: int, key_text: str) -> None:
        """Put `key_text` (a flow key, e.g. ``[1.5, 20]``) as tracks.JOINT.keys[i], the track made if it has none."""
        keys = self._keys_node(joint)
        if keys is None:
            self._insert_track(joint, key_text)
            return
        items = keys.value
        if keys.flow_style:
            if not items:
                at = _body_start(self.text, keys) + 1  # just after "["
                self._splice(at, at, key_text)
            elif i < len(items):
                at = _body_start(self.text, items[i])
                self._splice(at, at, f"{key_text}, ")
            else:
                at = items[-1].end_mark.index
                self._splice(at, at, f", {key_text}")
            return
        ref = items[min(i, len(items) - 1)]
        line = self.text.rfind("\n", 0, ref.start_mark.index) + 1
        prefix = self.text[line:ref.start_mark.index]
        if prefix.strip() != "-":
            raise ValueError(f"{self.file}: tracks.{joint}.keys: items not written one per line as `- key`; insert "
                             "this key in the file")
        if i < len(items):
            self._splice(line, line, f"{prefix}{key_text}\n")
        elif not getattr(ref, "flow_style", False):  # a block mapping's span runs on to the next line: no safe end to insert at
            raise ValueError(f"{self.file}: tracks.{joint}.keys: the last key is a block mapping; insert this key "
                             "in the file")
        else:
            end = _line_end(self.text, ref.end_mark.index)
            self._splice(end, end, f"\n{prefix}{key_text}")

    def delete_key(self, joint: str, i: int) -> None:
        """Take tracks.JOINT.keys[i] out (a track keeps at least one key: its last is deleted in the file)."""
        keys, node = self._key_node(joint, i)
        items = keys.value
        if len(items) == 1:
            raise ValueError(f"{self.file}: tracks.{joint}: this is the track's only key; delete the track in the file")
        if keys.flow_style:
            if i + 1 < len(items):
                self._splice(_body_start(self.text, node), _body_start(self.text, items[i + 1]), "")
            else:
                self._splice(items[i - 1].end_mark.index, node.end_mark.index, "")
            return
        line = self.text.rfind("\n", 0, node.start_mark.index) + 1
        if self.text[line:node.start_mark.index].strip() != "-" or not getattr(node, "flow_style", False):
            raise ValueError(f"{self.file}: tracks.{joint}.keys[{i}]: not written on a line of its own; delete it "
                             "in the file")
        end = _line_end(self.text, node.end_mark.index)
        self._splice(line, min(end + 1, len(self.text)), "")

    # --- whole values (teach's in-place save) ------------------------------------------------------------
    def node_at(self, *path: str):
        """The value node at a field path (``node_at("poses", "up")``), or None where the file has none."""
        node = self.root
        for name in path:
            node = _get(node, name)
        if node is not None and (id(node) in self._shared or _has_merge(node)):
            raise ValueError(f"{self.file}: {'.'.join(path)}: is shared through a YAML anchor and alias; edit it in "
                             "the file")
        return node

    def replace_value(self, path: tuple[str, ...], text: str) -> None:
        """Write the value at `path` as `text` (one flow value) where it is a flow value or a scalar."""
        node = self.node_at(*path)
        if node is None or not (isinstance(node, yaml.ScalarNode) or node.flow_style):
            raise ValueError(f"{self.file}: {'.'.join(path)}: not a one-line value here to replace; edit it in the file")
        self._splice(_body_start(self.text, node), node.end_mark.index, text)

    def replace_sequence(self, path: tuple[str, ...], items: list[str]) -> None:
        """Write the list at `path` with `items` (flow texts) in its own style: ``[a, b]``, or one ``- item`` a line."""
        node = self.node_at(*path)
        where = f"{self.file}: {'.'.join(path)}"
        if not isinstance(node, yaml.SequenceNode):
            raise ValueError(f"{where}: not a list here to rewrite; edit it in the file")
        start = _body_start(self.text, node)
        if node.flow_style or not node.value:
            self._splice(start, node.end_mark.index, "[" + ", ".join(items) + "]")
            return
        if not all(getattr(item, "flow_style", True) for item in node.value):
            raise ValueError(f"{where}: has items written as block mappings; edit it in the file")
        indent = " " * node.start_mark.column
        body = f"\n{indent}".join(f"- {item}" for item in items) if items else "[]"
        self._splice(start, _line_end(self.text, node.value[-1].end_mark.index), body)

    def insert_entry(self, field: str, name: str, text: str) -> None:
        """Add ``name: text`` (a flow value) to the top-level mapping `field` (made at the end if the file has none)."""
        parent = self.node_at(field)
        key = name if _PLAIN_NAME.match(name) else json.dumps(name)
        if parent is None:
            if isinstance(self.root, yaml.MappingNode) and any(k.value == field for k, _ in self.root.value):
                raise ValueError(f"{self.file}: {field}: is empty; write `{field}: {{}}` in the file")
            tail = "" if self.text.endswith("\n") or not self.text else "\n"
            self._splice(len(self.text), len(self.text), f"{tail}{field}:\n  {key}: {text}\n")
        elif not isinstance(parent, yaml.MappingNode):
            raise ValueError(f"{self.file}: {field}: not a mapping; edit it in the file")
        elif parent.flow_style or not parent.value:
            at = _body_start(self.text, parent) + 1
            self._splice(at, at, f"{key}: {text}" + (", " if parent.value else ""))
        else:
            first = parent.value[0][0]
            line = self.text.rfind("\n", 0, first.start_mark.index) + 1
            self._splice(line, line, f"{self.text[line:first.start_mark.index]}{key}: {text}\n")

    def _insert_track(self, joint: str, key_text: str) -> None:
        tracks = self._tracks()
        name = joint if _PLAIN_NAME.match(joint) else json.dumps(joint)
        if tracks is None or (isinstance(tracks, yaml.ScalarNode) and tracks.tag.endswith(":null")):
            if isinstance(self.root, yaml.MappingNode) and any(k.value == "tracks" for k, _ in self.root.value):
                raise ValueError(f"{self.file}: tracks: is empty; write `tracks: {{}}` or a first track in the file")
            tail = "" if self.text.endswith("\n") or not self.text else "\n"
            self._splice(len(self.text), len(self.text), f"{tail}tracks:\n  {name}:\n    keys: [{key_text}]\n")
            return
        if not isinstance(tracks, yaml.MappingNode) or id(tracks) in self._shared:
            raise ValueError(f"{self.file}: tracks: cannot add a track here; add tracks.{joint} in the file")
        if tracks.flow_style:
            at = _body_start(self.text, tracks) + 1
            sep = ", " if tracks.value else ""
            self._splice(at, at, f"{name}: {{keys: [{key_text}]}}{sep}")
            return
        first_key, first_value = tracks.value[0]
        line = self.text.rfind("\n", 0, first_key.start_mark.index) + 1
        indent = self.text[line:first_key.start_mark.index]
        step = 2
        if isinstance(first_value, yaml.MappingNode) and not first_value.flow_style and first_value.value:
            step = max(1, first_value.value[0][0].start_mark.column - first_key.start_mark.column)
        self._splice(line, line, f"{indent}{name}:\n{indent}{' ' * step}keys: [{key_text}]\n")

    def _splice(self, start: int, end: int, text: str) -> None:
        self.text = self.text[:start] + text + self.text[end:]
        self._parse()


def render_key(fields: dict[str, str], short: bool) -> str:
    """One key as a flow item: ``[t, deg(, interp)]`` when `short`, else ``{name: text, ...}``."""
    if short:
        return "[" + ", ".join(fields.values()) + "]"
    return "{" + ", ".join(f"{name}: {'true' if name == 'hold' else text}" for name, text in fields.items()) + "}"


def number_text(x: float, decimals: int) -> str:
    """A number as a puppeteer writes it and PyYAML reads it back: fixed point, no trailing zeros (``35``, ``1.25``)."""
    text = f"{round(float(x), decimals) + 0.0:.{decimals}f}".rstrip("0").rstrip(".")
    return "0" if text in ("", "-0") else text


def _get(mapping, name: str):
    if not isinstance(mapping, yaml.MappingNode):
        return None
    for key, value in mapping.value:
        if isinstance(key, yaml.ScalarNode) and key.value == name:
            return value
    return None


def _has_merge(node) -> bool:
    return isinstance(node, yaml.MappingNode) and any(k.tag == "tag:yaml.org,2002:merge" or k.value == "<<"
                                                      for k, _ in node.value)


def _field_nodes(node) -> dict[str, object]:
    """A key node's fields: {name: value node}."""
    if isinstance(node, yaml.SequenceNode):
        items = node.value
        names = ["t", "hold" if len(items) > 1 and getattr(items[1], "value", None) == "hold" else "deg", "interp"]
        return dict(zip(names, items))
    if isinstance(node, yaml.MappingNode):
        return {key.value: value for key, value in node.value}
    raise ValueError("a key is a list [t, deg] or a mapping {t: ..., deg: ...}")


def _body_start(text: str, node) -> int:
    """Where a node's own text starts, after an anchor (&name) or a tag (!x) written before it."""
    at = node.start_mark.index
    while at < node.end_mark.index and text[at] in "&!":
        space = re.compile(r"\s+").search(text, at)
        at = space.end() if space else at
    return at


def _line_end(text: str, at: int) -> int:
    end = text.find("\n", at)
    return len(text) if end < 0 else end
