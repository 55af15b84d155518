"""What open says when the rig's servos are not all there as the rig describes them: one line per kind.

Data form: each function takes the joints found wanting, as `Absent` records in rig joint order, and
returns one line for `BackendError`. A rig of 24 joints on a bus of 3 servos is one line naming the
missing IDs as ranges (``4-24``) and the first few joints, not 21 sentences; the wrong models are
grouped by what was found; every latched hardware error is named, with the command that clears it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

__all__ = ["Absent", "id_ranges", "latched_errors", "not_answering", "rig_file", "some_of", "wrong_models"]

SHOWN_JOINTS = 3  # joints named in a line before "+N more"


@dataclass(frozen=True)
class Absent:
    """A joint whose servo open found wanting; `detail`: the model found, or the latched error."""

    joint: str
    id: int
    detail: str = ""


def id_ranges(ids) -> str:
    """'1, 4-6, 9' for the IDs 1 4 5 6 9 (sorted, each run of consecutive IDs as one range)."""
    runs: list[list[int]] = []
    for i in sorted(set(ids)):
        if runs and i == runs[-1][-1] + 1:
            runs[-1].append(i)
        else:
            runs.append([i])
    return ", ".join(str(r[0]) if len(r) == 1 else f"{r[0]}-{r[-1]}" for r in runs)


def some_of(names, shown: int = SHOWN_JOINTS) -> str:
    """'a, b, c, +4 more': the first `shown` names, and how many are left unsaid."""
    names = list(names)
    rest = len(names) - shown
    return ", ".join(names[:shown] + ([f"+{rest} more"] if rest > 0 else []))


def not_answering(absent: list[Absent], total: int, port: str, baudrate: int) -> str:
    """The servos that do not answer a ping: how many of the rig's, which IDs and joints, what to check."""
    ids, joints = id_ranges(a.id for a in absent), some_of(a.joint for a in absent)
    if len(absent) == total:
        return (f"none of the rig's {total} servos answers on {port} at {baudrate} baud (IDs {ids}); check the "
                f"power and the baud rate (`puppetrig scan --port {port}` tries every baud and lists what answers)")
    verb = "does" if len(absent) == 1 else "do"
    return (f"{len(absent)} of {total} servos {verb} not answer on {port} at {baudrate} baud: IDs {ids} "
            f"({joints}); check power, wiring, ID and baud (`puppetrig scan --port {port}` lists what answers)")


def wrong_models(wrong: list[Absent], expected: dict[str, str]) -> str:
    """Servos of another model than the rig says, grouped by the model found (`detail`), with the models the
    rig says for them (`expected`, by joint)."""
    groups: dict[str, list[Absent]] = {}
    for a in wrong:
        groups.setdefault(a.detail, []).append(a)
    parts = []
    for found, members in groups.items():
        wanted = some_of(dict.fromkeys(expected[m.joint] for m in members))
        which, verb = ("ID", "is") if len(members) == 1 else ("IDs", "are")
        parts.append(f"{which} {id_ranges(m.id for m in members)} ({some_of(m.joint for m in members)}) "
                     f"{verb} {found}, the rig says {wanted}")
    return "wrong servo model: " + "; ".join(parts)


def latched_errors(latched: list[Absent], rig_file: str) -> str:
    """Every joint whose servo holds a latched hardware error (`detail`: which), and the reboot clearing it."""
    return "; ".join(f"joint {a.joint}: servo {a.id} has a latched hardware error ({a.detail}); "
                     f"`puppetrig reboot {rig_file} --joint {a.joint}` clears it" for a in latched)


def rig_file(path) -> str:
    """The rig file as `puppetrig reboot` takes it: relative to here where it lies below, else as loaded;
    RIG for a rig not from a file."""
    path = Path(path)
    if path.suffix not in (".yaml", ".yml"):
        return "RIG"
    try:
        return str(path.resolve().relative_to(Path.cwd()))
    except ValueError:
        return str(path)
