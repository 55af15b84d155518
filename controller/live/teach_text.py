"""Teach's save into the show it was read from: only what the captures changed is rewritten in the file's text.

Data form: the book's show in file form before and after the captures, each ``{"poses": {pose: {joint: deg}},
"tracks": {joint: {"interp"?, "keys": [key mapping, ...]}}, "keyframes": [keyframe mapping, ...]}``
(`controller.live.teach.TeachBook`'s form), and the file's text (`controller.live.show_file.ShowText` edits it).

What is rewritten: a pose the captures replaced (its one value), the keys the captures changed (each kept key keeps
its text and its comment; where a list cannot be edited key by key, the whole ``keys`` list, in the style it was
written: a flow list, or one ``- key`` a line), the ``keyframes`` list when a capture turned some
into track keys; a new pose or track is added. Everything else, comments, anchors, moves, cues, ``audio:`` and the
spelling of untouched numbers, stays byte for byte. The line teach marks its files with is dated anew where the file
has one. The renderers of keys and values are teach's (passed in: its file format stays in one place).
"""

from __future__ import annotations

from difflib import SequenceMatcher

from controller.live.show_file import ShowText


def text_in_place(text: str, file: str, before: dict, after: dict, key_line, flow, header: tuple[str, str]) -> str:
    """The file's `text` with the changes from `before` to `after` written in place (ValueError: cannot, why)."""
    doc = ShowText(text, file)
    for pose, joints in after["poses"].items():
        if pose not in before["poses"]:
            doc.insert_entry("poses", pose, flow(joints))
        elif before["poses"][pose] != joints:
            doc.replace_value(("poses", pose), flow(joints))
    for joint, track in after["tracks"].items():
        keys = [key_line(k) for k in track["keys"]]
        old = before["tracks"].get(joint)
        if old is None:
            if keys:
                doc.insert_key(joint, 0, ", ".join(keys))  # a new track, its keys in one flow list
        elif old.get("keys") != track["keys"]:
            _rewrite_keys(doc, joint, old.get("keys", []), track["keys"], key_line)
    if after["keyframes"] != before["keyframes"]:
        doc.replace_sequence(("keyframes",), [flow(kf) for kf in after["keyframes"]])
    mark, dated = header
    lines = doc.text.split("\n")
    return "\n".join(dated if line.startswith(mark) else line for line in lines)


def _rewrite_keys(doc: ShowText, joint: str, old: list[dict], new: list[dict], key_line) -> None:
    """Turn the written keys `old` into `new` by inserting and deleting keys only where they differ."""
    text = doc.text
    ops = SequenceMatcher(a=[repr(k) for k in old], b=[repr(k) for k in new], autojunk=False).get_opcodes()
    try:
        for tag, i1, i2, j1, j2 in reversed(ops):  # from the end, so earlier positions hold
            if tag == "equal":
                continue
            for n, key in enumerate(new[j1:j2]):  # in first: a track never runs out of keys on the way
                doc.insert_key(joint, i2 + n, key_line(key))
            for i in reversed(range(i1, i2)):
                doc.delete_key(joint, i)
    except ValueError:  # a list written so that keys cannot be placed one by one: the whole list, in its style
        doc.text = text
        doc._parse()
        doc.replace_sequence(("tracks", joint, "keys"), [key_line(k) for k in new])
