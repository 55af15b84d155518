"""A show's keys as written, made absolute: holds, relative keys, and moves placed by cues.

Holds and relative keys (in a track or a move): ``[t, hold]`` or ``{t: 3.0, hold: true}`` repeats the previous key's
angle; ``{dt: 0.5, ddeg: 10}`` is 0.5 s and +10 deg after the previous key (``t`` and ``ddeg``, or ``dt`` and ``deg``,
mix too); ``ease:`` on a hold eases the next move out of rest. "Previous" is the previous key written in the same track
(or move joint), before cues and keyframes join it; a track's or move's first key must give ``t`` and ``deg``.

Moves and cues: ``moves: {blink: {lids: [[0, 0], [0.12, 70], [0.26, 0]]}}`` names keys per joint with times
relative to the move's start; ``cues: [{t: 3.0, move: blink, speed: 1.2, scale: 0.5, mirror: ...}]`` places a move at
show time t. A key at move time m lands at ``t + m / speed`` (speed 2 plays twice as fast), its angle times ``scale``;
bezier handles ``[dt, ddeg]`` scale the same way.

``mirror: true`` swaps each ``_l`` joint with its ``_r`` partner (a joint without either suffix stays); a joint with
no partner in the rig is a problem. ``mirror: {brow_l: brow_r, neck_pan: -neck_pan}`` gives the pairs: each pair
works both ways, a leading ``-`` negates the angle (a servo mounted the other way round, or a pan that must turn to
the other side), a joint paired with ``-itself`` is negated in place, and a joint of the move the map does not name
stays as it is.

Which wins: a cue wins over the track's own keys on the same joint. A key of the track at or inside a cue's span
(its first to last key on that joint) is left out, and `check` warns naming both. Two cues that overlap on one
joint are a problem. A pose keyframe that lands between the joint's keys (its own and its cues') is merged in as a
key there, with a warning.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass

from kinematics import Rig


@dataclass
class Key:
    """One key in absolute show time and degrees; `where` is its field path for messages."""

    t: float
    deg: float
    interp: str | None
    ease: str | None
    handle_in: tuple[float, float] | None
    handle_out: tuple[float, float] | None
    where: str
    pose: str | None = None  # set on a key a pose keyframe put there


@dataclass
class Cued:
    """The keys one cue put on one joint, and their span (show s)."""

    cue: int
    move: str
    keys: list[Key]

    @property
    def span(self) -> tuple[float, float]:
        return self.keys[0].t, self.keys[-1].t


def joint_lookup(rig: Rig, name: str, where: str, file: str) -> tuple[int | None, list[str]]:
    if name in rig.joint_names:
        return rig.joint_index(name), []
    near = difflib.get_close_matches(name, rig.joint_names, n=1)
    hint = f"; did you mean {near[0]!r}?" if near else f" (joints: {', '.join(rig.joint_names)})"
    return None, [f"{file}: {where}: no joint named {name!r} in rig {rig.name}{hint}"]


def resolve_keys(specs, indices, prefix: str, file: str, owner: str = "track") -> tuple[list[Key], list[str]]:
    """`KeySpec`s (file positions `indices`, field `prefix`) as absolute keys; hold and relative keys take the
    previous written key's time and angle."""
    keys: list[Key] = []
    problems: list[str] = []
    prev: Key | None = None
    for i, k in zip(indices, specs):
        where = f"{prefix}[{i}]"
        if (k.t is None or k.deg is None) and prev is None:
            problems.append(f"{file}: {where}: {_form(k)} is taken from the previous key, and this {owner} has none "
                            f"before it; a {owner}'s first key gives `t` and `deg`")
            continue
        t = k.t if k.t is not None else prev.t + k.dt
        deg = k.deg if k.deg is not None else prev.deg if k.hold else prev.deg + k.ddeg
        keys.append(Key(t, deg, k.interp, k.ease, k.handle_in, k.handle_out, where))
        prev = keys[-1]
    problems += order_problems(keys, file)
    return keys, problems


def _form(k) -> str:
    return "a hold" if k.hold else "a relative key (`dt`)" if k.t is None else "a relative key (`ddeg`)"


def order_problems(keys: list[Key], file: str) -> list[str]:
    return [f"{file}: {b.where}: t {b.t:g} s does not come after the previous key's {a.t:g} s; "
            "keys must be written in increasing time"
            for a, b in zip(keys, keys[1:]) if b.t <= a.t]


def expand_cues(spec, rig: Rig, file: str, cue_index) -> tuple[dict[int, list[Cued]], list[str]]:
    """Every cue's keys per joint index, in show time; and the problems (unknown move, joint, mirror partner, two
    cues overlapping on a joint). `cue_index` gives each kept cue's position in the file."""
    problems: list[str] = []
    moves: dict[str, dict[str, list[Key]]] = {}
    for name, joints in spec.moves.items():
        moves[name] = {}
        for joint, specs in joints.items():
            problems += joint_lookup(rig, joint, f"moves.{name}.{joint}", file)[1]
            keys, bad = resolve_keys(specs, range(len(specs)), f"moves.{name}.{joint}", file, owner="move")
            problems += bad
            if keys and joint in rig.joint_names:
                moves[name][joint] = keys
    cued: dict[int, list[Cued]] = {}
    for i, cue in zip(cue_index, spec.cues):
        if cue.move not in spec.moves:
            near = difflib.get_close_matches(cue.move, list(spec.moves), n=1)
            hint = f"; did you mean {near[0]!r}?" if near else f" (moves: {', '.join(spec.moves) or 'none'})"
            problems.append(f"{file}: cues[{i}].move: no move named {cue.move!r}{hint}")
            continue
        pairs, bad = _mirror_pairs(cue.mirror, list(moves[cue.move]), rig, f"cues[{i}].mirror", file)
        problems += bad
        for joint, keys in moves[cue.move].items():
            target, sign = pairs.get(joint, (joint, 1.0))
            if target not in rig.joint_names:
                continue
            label = joint if target == joint and sign > 0 else f"{joint} mirrored to {'-' if sign < 0 else ''}{target}"
            placed = [_placed(k, cue, sign, f"cues[{i}] ({cue.move}.{label}, key {k.where.rsplit('[', 1)[1][:-1]})")
                      for k in keys]
            cued.setdefault(rig.joint_index(target), []).append(Cued(i, cue.move, placed))
    for j, cues in cued.items():
        cues.sort(key=lambda c: c.span[0])
        problems += [f"{file}: cues[{b.cue}]: {b.move} on {rig.joint_names[j]} at {b.span[0]:g}..{b.span[1]:g} s "
                     f"overlaps cues[{a.cue}] ({a.move}, {a.span[0]:g}..{a.span[1]:g} s); one cue at a time per joint"
                     for a, b in zip(cues, cues[1:]) if b.span[0] <= a.span[1]]
    return cued, problems


def _placed(k: Key, cue, sign: float, where: str) -> Key:
    def handle(h):
        return None if h is None else (h[0] / cue.speed, h[1] * cue.scale * sign)

    # + 0.0: a mirrored rest key is 0, not -0, in what `check` prints
    return Key(cue.t + k.t / cue.speed, k.deg * cue.scale * sign + 0.0, k.interp, k.ease,
               handle(k.handle_in), handle(k.handle_out), where)


def _mirror_pairs(mirror, joints: list[str], rig: Rig, where: str, file: str):
    """{joint: (target, sign)} for a cue's `mirror` (False, True or a {joint: [-]joint} map) over a move's joints."""
    if mirror is False:
        return {}, []
    problems: list[str] = []
    pairs: dict[str, tuple[str, float]] = {}
    if mirror is True:
        for joint in joints:
            side = joint[-2:]
            if side not in ("_l", "_r"):
                continue
            partner = joint[:-2] + ("_r" if side == "_l" else "_l")
            if partner in rig.joint_names:
                pairs[joint] = (partner, 1.0)
            else:
                problems.append(f"{file}: {where}: {joint} has no partner {partner!r} in rig {rig.name} (`mirror: "
                                f"true` swaps `_l` and `_r` joints; give the pairs instead, e.g. mirror: "
                                f"{{{joint}: other_joint}})")
        return pairs, problems
    for a, written in mirror.items():
        sign, b = (-1.0, written[1:].strip()) if written.startswith("-") else (1.0, written.strip())
        ok = True
        for name, field in ((a, f"{where}.{a}"), (b, f"{where}.{a}")):
            bad = joint_lookup(rig, name, field, file)[1]
            problems += bad
            ok = ok and not bad
        if not ok:
            continue
        for src, dst in ((a, b), (b, a)):
            if src in pairs and pairs[src] != (dst, sign):
                problems.append(f"{file}: {where}.{a}: {src} is paired twice ({pairs[src][0]} and {dst}); name each "
                                "joint in one pair")
            pairs[src] = (dst, sign)
    return pairs, problems


def cue_wins(own: list[Key], cued: list[Cued], joint: str, file: str) -> tuple[list[Key], list[str]]:
    """The track's own keys that no cue's span covers, and a warning for each one left out."""
    kept, warnings = [], []
    for k in own:
        over = next((c for c in cued if c.span[0] <= k.t <= c.span[1]), None)
        if over is None:
            kept.append(k)
        else:
            warnings.append(f"{file}: {k.where}: at {k.t:g} s it lies inside cues[{over.cue}] ({over.move} on "
                            f"{joint}, {over.span[0]:g}..{over.span[1]:g} s): the cue wins, this key is left out")
    return kept, warnings


def pose_between(keys: list[Key], joint: str, file: str) -> list[str]:
    """A warning for each pose keyframe's key that lands strictly between two of the joint's other keys
    (`keys` sorted by time)."""
    others = [k for k in keys if k.pose is None]
    warnings = []
    for k in keys:
        if k.pose is None:
            continue
        before = [o for o in others if o.t < k.t]
        after = [o for o in others if o.t > k.t]
        if before and after:
            a, b = before[-1], after[0]
            warnings.append(f"{file}: {k.where.split(' ')[0]}: pose {k.pose!r} at {k.t:g} s lands between "
                            f"{joint}'s keys at {a.t:g} s ({a.where}) and {b.t:g} s ({b.where}); it is merged in "
                            f"as a key there (move it, or take {joint} out of the pose)")
    return warnings
