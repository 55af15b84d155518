"""One joint's baked stream, fitted so that the board's limiter, held to the rig's limits, follows it exactly.

Data form: ``raw (T,)`` float, the offline run's goals in ticks, and ``targets (T,)`` float, the show's own
targets in ticks (controller/bake/offline.py); streams as controller/bake/codec.py writes them; decoded goals,
references and commands ``(T,)`` int64 Q16 ticks; a `JointTicks` (controller/bake/fixed.py) holds the rig's
limits in the units the C limiter checks (Q16 ticks a tick, a tick^2).

Why the fit must know the limits: the C core limits every command to the rig's range, speed and acceleration,
as the host does, in every phase. A limiter that falls behind a stream riding its limit (a bang-bang move the
show asks faster than the rig allows) cannot catch up without overshooting, and the overshoot grows: a stream
one Q16 unit a tick^2 over the limit for a second strays tens of ticks. So the stream must never exceed the
limits at all: `reference` is the show limited by the C limiter itself (exactly legal, within a few hundredths
of a tick of the host's float run), the cubics must decode to ticks the limiter passes unchanged (`Legal`: the
step within the speed bound and the braking room to either end, its change within the acceleration bound),
and wherever one does not, the ticks around it are marked exact and decode to the reference exactly, by runs
of its own second differences; every tick exact is the worst case, and decodes to the reference.
`track` is the C limiter on a whole stream, integer for integer, for the final check.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from controller.bake import codec
from controller.bake.fixed import ONE_Q16, JointTicks, TickLimiter
from kinematics import ConfigError

FIT_TICKS = 0.9       # the fit's tolerance: every decoded tick this close to the offline run
VERIFY_TICKS = 0.99   # decoded and limited, every tick this close: its goal rounds to within one tick of the host's
MAX_ROUNDS = 64       # fits of one joint; each marks more ticks exact
BEFORE, AFTER = 3, 2  # ticks marked exact around one the limiter would change: room to land on the reference


def _steps(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(T,) first and second differences of x (T,), from rest before tick 0 (where the limiter starts)."""
    d1 = np.diff(x, prepend=x[:1])
    return d1, np.diff(d1, prepend=0)


def _isqrt(n: np.ndarray) -> np.ndarray:
    r = np.floor(np.sqrt(n.astype(np.float64))).astype(np.int64)
    for _ in range(2):  # float's rounding, corrected to the exact integer root
        r = np.where(r * r > n, r - 1, r)
        r = np.where((r + 1) * (r + 1) <= n, r + 1, r)
    return r


def brake_rooms(q: np.ndarray, hs: int) -> np.ndarray:
    """fixed.brake_room of every q (T,) >= 0."""
    m = (_isqrt(4 * ((2 * q) // hs) + 1) + 1) // 2
    return q // m + (m - 1) * (hs // 2)


def passes(before: np.ndarray, x: np.ndarray, d1: np.ndarray, d2: np.ndarray, joint: JointTicks) -> np.ndarray:
    """(K,) bool: whether the limiter, on the target at `before` and moving with it, passes each next target x
    unchanged: inside the range, its step d1 within the speed bound and the braking room to either end, the
    step's change d2 within hs (every clip of pr_limiter_step is then a no-op, and it is on the target again)."""
    lo, hi, hs, smax = joint.lo_q16, joint.hi_q16, joint.hs_q16, joint.smax_q16
    inside = (before >= lo) & (before <= hi) & (x >= lo) & (x <= hi)
    q_up, q_down = np.clip(hi - before, 0, None), np.clip(before - lo, 0, None)
    up, down = np.minimum(brake_rooms(q_up, hs), smax), np.minimum(brake_rooms(q_down, hs), smax)
    return inside & (np.abs(d2) <= hs) & (d1 <= up) & (-d1 <= down)


class Legal:
    """codec.encode's `legal` for one joint: a cubic whose every tick the limiter passes unchanged."""

    def __init__(self, joint: JointTicks):
        self.joint = joint

    def __call__(self, a: int, window: np.ndarray) -> bool:
        d1 = np.diff(window)
        return bool(passes(window[1:-1], window[2:], d1[1:], np.diff(d1), self.joint).all())


def changed_ticks(x: np.ndarray, joint: JointTicks) -> np.ndarray:
    """The ticks of the decoded stream x (T,) Q16 that the limiter, following it from rest, would change."""
    d1, d2 = _steps(x)
    return np.flatnonzero(~passes(np.concatenate([x[:1], x[:-1]]), x, d1, d2, joint))


def track(targets: np.ndarray, joint: JointTicks) -> np.ndarray:
    """(T,) int64: the commands of the C limiter (fixed.TickLimiter, from rest at the first target) for the
    decoded targets (T,) Q16: where it passes them unchanged (`passes`, numpy at every tick at once) they are
    the targets; only the stretches after a tick it changes are stepped one by one, until the limiter is on
    the target again with the target's step."""
    x = np.clip(np.asarray(targets, dtype=np.int64), joint.lo_q16, joint.hi_q16)
    d1, _ = _steps(x)
    off = changed_ticks(x, joint)
    commands = x.copy()
    k, n = (int(off[0]) if off.size else len(x)), len(x)
    while k < n:
        limiter = TickLimiter(joint, int(x[k - 1]))
        limiter.s = limiter.st = int(d1[k - 1])
        while k < n:
            commands[k] = limiter.step(int(x[k]))
            k += 1
            if limiter.p == x[k - 1] and limiter.s == d1[k - 1]:
                break
        after = np.searchsorted(off, k)
        k = int(off[after]) if after < off.size else n
    return commands


def strays(stream: bytes, joint: JointTicks, raw: np.ndarray) -> np.ndarray:
    """(T,) float: how far in ticks the decoded, limited stream is from the offline run raw (T,)."""
    return np.abs(track(codec.decode(stream, len(raw)), joint) / ONE_Q16 - raw)


def reference(targets: np.ndarray, start: float, joint: JointTicks, follow_q16: int) -> np.ndarray:
    """(T,) int64 Q16: the show's targets (T,) float ticks limited by the C limiter from rest at tick 0, at
    start (ticks) taken to the stream's first knot (1/16 tick), with the host's threshold for a jump,
    `follow_q16` (fixed.host_follow_q16: the host's decisions, where the board's own threshold would follow a
    stream's fit error too)."""
    first = round(start * codec.P_SCALE) * (ONE_Q16 // codec.P_SCALE)
    limiter = TickLimiter(replace(joint, follow_q16=follow_q16), first)
    limiter.tgt = int(round(targets[0] * ONE_Q16)) if len(targets) else first  # tick 0: at rest on the first frame
    later = np.round(np.asarray(targets[1:]) * ONE_Q16).astype(np.int64).tolist()
    return np.array([first] + [limiter.step(t) for t in later], dtype=np.int64)


def riding_ticks(goals: np.ndarray, joint: JointTicks) -> np.ndarray:
    """The ticks where the reference goals (T,) Q16 ride the speed or acceleration bound."""
    d1, d2 = _steps(goals)
    return np.flatnonzero((np.abs(d2) >= joint.hs_q16) | (np.abs(d1) >= joint.smax_q16))


def _around(ticks: np.ndarray, n: int, before: int = BEFORE, after: int = AFTER) -> np.ndarray:
    near = (np.asarray(ticks)[:, None] + np.arange(-before, after + 1)[None, :]).ravel()
    return np.unique(near[(near >= 1) & (near < n)])


def fit_joint(raw: np.ndarray, targets: np.ndarray, joint: JointTicks, follow_q16: int) -> bytes:
    """One joint's stream that the C limiter at the rig's limits passes unchanged, within a tick of raw (T,)
    float ticks (targets (T,): the show's own, in ticks; follow_q16: the host's jump threshold); a ConfigError
    naming the joint if none does."""
    raw = np.asarray(raw, dtype=np.float64)
    n = len(raw)
    goals = reference(targets, raw[0], joint, follow_q16)
    apart = float(np.abs(goals / ONE_Q16 - raw).max(initial=0.0))
    tol = FIT_TICKS - apart
    exact = np.zeros(n, dtype=bool)
    # the first guess: where the reference rides its limits, with two ticks before to land on it
    exact[_around(riding_ticks(goals, joint), n, 2, 0)] = True
    legal = Legal(joint)
    for _ in range(MAX_ROUNDS):
        stream = codec.encode(goals / ONE_Q16, tol, (exact, goals), legal)
        changed = _around(changed_ticks(codec.decode(stream, n), joint), n)
        changed = changed[~exact[changed]]
        if not changed.size:
            break
        exact[changed] = True
    worst = float(strays(stream, joint, raw).max(initial=0.0))
    if worst < VERIFY_TICKS:
        return stream
    raise ConfigError([f"joint {joint.id}: the baked stream strays {worst:.2f} ticks from the show after the "
                       "limiter"])
