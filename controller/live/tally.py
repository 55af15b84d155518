"""Live inputs on the way in: degrees and poses as radians, and the inputs turned away or changed,
counted per joint and reason and warned about at a bounded rate.

Data form: counts {joint name: {reason: int}} (a pose's joints are named as the pose's joints; a pose
rejected as a whole counts under ``"pose"``). Reasons:

- ``not a number``: NaN, inf or not numeric at all; the input is rejected (nothing moves);
- ``out of range``: a finite angle outside the joint's range; it is clamped to the nearest end and
  taken (the joint goes as far as it may, not further).

Before issue 15 both happened silently: a fader sending 1000° moved its joint to the end stop with no
word, and a NaN from a broken patch did nothing with no word. Now each is counted (the status line and
the desk show the counts) and logged as a warning: the first of each joint and reason at once, then
at most one per `WARN_EVERY_S` with how many came in between, so a 100 Hz stream of bad values is a
line every few seconds, not a flood.
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Mapping

import numpy as np

log = logging.getLogger(__name__)

NOT_A_NUMBER = "not a number"
OUT_OF_RANGE = "out of range"
WARN_EVERY_S = 2.0


def joint_radians(deg, lower: float, upper: float) -> tuple[float, str | None]:
    """An input in degrees as radians clamped into [lower, upper] rad, and the reason it was changed.

    Returns (rad, None) for an angle inside the range, (the nearer end, OUT_OF_RANGE) for one outside it,
    (nan, NOT_A_NUMBER) for NaN, inf or a value that is not a number.
    """
    try:
        rad = math.radians(float(deg))
    except (TypeError, ValueError, OverflowError):
        return math.nan, NOT_A_NUMBER
    if not math.isfinite(rad):
        return math.nan, NOT_A_NUMBER
    clamped = min(max(rad, lower), upper)
    return clamped, (OUT_OF_RANGE if clamped != rad else None)


def pose_angles(pose, poses: Mapping[str, np.ndarray], n: int, joint_index) -> np.ndarray:
    """A pose input as (n,) rad, NaN for joints it leaves alone: a name in `poses`, {joint: deg}, or (n,) rad.

    joint_index : joint name -> index (KeyError naming the rig's joints for an unknown one).
    """
    if isinstance(pose, str):
        if pose not in poses:
            raise KeyError(f"no pose {pose!r} (poses: {', '.join(poses) or 'none; give --show'})")
        return np.array(poses[pose], dtype=float)
    if isinstance(pose, Mapping):
        goal = np.full(n, np.nan)
        for name, deg in pose.items():
            goal[joint_index(name)] = math.radians(float(deg))
        return goal
    goal = np.array(pose, dtype=float)
    if goal.shape != (n,):
        raise ValueError(f"a pose of angles must have shape ({n},) radians, got {goal.shape}")
    return goal


class InputTally:
    """Counts of inputs rejected or clamped, per joint and reason; thread-safe (inputs come from any thread)."""

    def __init__(self, warn_every_s: float = WARN_EVERY_S, now=time.monotonic):
        self._counts: dict[tuple[str, str], int] = {}
        self._warned: dict[tuple[str, str], tuple[float, int]] = {}  # (joint, reason) -> (when, count then)
        self._lock = threading.Lock()
        self.warn_every_s, self._now = warn_every_s, now

    def note(self, joint: str, reason: str, detail: str) -> None:
        """Count one input of `joint` turned away or changed for `reason`; `detail` says what happened to it."""
        key = (joint, reason)
        with self._lock:
            n = self._counts[key] = self._counts.get(key, 0) + 1
            t = self._now()
            last = self._warned.get(key)
            if last is not None and t - last[0] < self.warn_every_s:
                return
            self._warned[key] = (t, n)
        since = n - 1 - (last[1] if last is not None else 0)
        more = f" ({since} more like it since the last warning, {n} in all)" if since > 0 else ""
        log.warning("joint %s: %s%s", joint, detail, more)

    def by_joint(self) -> dict[str, dict[str, int]]:
        """{joint: {reason: count}}, joints in the order their first problem came."""
        with self._lock:
            out: dict[str, dict[str, int]] = {}
            for (joint, reason), n in self._counts.items():
                out.setdefault(joint, {})[reason] = n
            return out

    def total(self, reason: str) -> int:
        with self._lock:
            return sum(n for (_, r), n in self._counts.items() if r == reason)


def problems_summary(problems: dict[str, dict[str, int]], most: int = 3) -> str:
    """'rejected 2 (elbow 2), clamped 7 (wrist 5, elbow 2)': the worst `most` joints of each reason; '' if none."""
    parts = []
    for reason, word in ((NOT_A_NUMBER, "rejected"), (OUT_OF_RANGE, "clamped")):
        per_joint = sorted(((n[reason], j) for j, n in problems.items() if n.get(reason)), reverse=True)
        if per_joint:
            worst = ", ".join(f"{j} {n}" for n, j in per_joint[:most]) + (", …" if len(per_joint) > most else "")
            parts.append(f"{word} {sum(n for n, _ in per_joint)} ({worst})")
    return ", ".join(parts)
