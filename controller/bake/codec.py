"""The baked goal stream of one joint: segments in fixed point, as varint bytes.

Data form: a stream is ``bytes``: the first knot (p Q4 ticks, m Q8 ticks a control tick), then per segment a
header ``L << 1 | kind`` (L its length in ticks) and its fields, each an LEB128 varint (signed ones zigzag
coded). The decoder's state is exact: the last goal x, its step s and second difference d (Q16 ticks; at rest
before tick 0), the knot pk (Q4) and the slope m (Q8). Two kinds (player.c pr_decoder_next; `decode` here is
its reference):

- ``CUBIC`` (dp, dm): the cubic Hermite from x with slope m to the knot p1 = pk + dp with slope m1 = m + dm,
  exactly in integers, at tick i of L: ``p(i) L^3 = (2i^3 - 3i^2 L + L^3) x + (i^3 - 2i^2 L + i L^2) L m
  + (3i^2 L - 2i^3) p1 + (i^3 - i^2 L) L m1``; the last tick is p1 exactly.
- ``RUN`` (da): L ticks of the constant second difference a = d + da: s += a, x += s, exactly. After it the
  knot is x rounded to Q4 and the slope the run's, (2s + a) / 2 rounded to Q8.

Why Hermite segments: a limited show is smooth almost everywhere, so a cubic spans tens of ticks within a
tick, a hold costs one 4-byte segment per 511 ticks, and the slopes are shared at the knots (C1). Delta or
second-difference codes store every tick: at 100 Hz even one bit a tick is 750 bytes a servo-minute. Why runs:
where a show rides the rig's acceleration or speed limit (a bang-bang move), the board's limiter, held to the
rig's limits, follows only a stream that never exceeds them by one Q16 unit (a limiter that falls behind a
stream at its limit cannot catch up without overshooting), and a cubic through knots rounded to 1/16 tick
cannot promise that; a run reproduces the limiter's own bang-bang exactly, in a few bytes a ramp.
`encode` fits greedily: from each knot the longest cubic (up to `MAX_SEGMENT` ticks) whose end knot, the
data's value and slope there quantized, decodes within ``tol`` ticks of every tick (and that `legal` accepts);
the ticks marked ``exact`` are decoded to the exact Q16 goals given, by runs (controller/bake/fit.py).
"""

from __future__ import annotations

import numpy as np

MAX_SEGMENT = 511          # ticks: keeps p(i) * L^3 inside int64 (player.c uses int64_t)
P_SCALE, M_SCALE = 16, 256  # knots in Q4 ticks, slopes in Q8 ticks a tick
CUBIC, RUN = 0, 1          # segment kinds, the header's low bit


# --- varints --------------------------------------------------------------------------------------------------
def varint(n: int) -> bytes:
    """Unsigned LEB128."""
    out = bytearray()
    while True:
        byte = n & 0x7F
        n >>= 7
        if n:
            out.append(byte | 0x80)
        else:
            out.append(byte)
            return bytes(out)


def zigzag(n: int) -> int:
    return (n << 1) if n >= 0 else ((-n << 1) - 1)


def _read_varint(data: bytes, at: int) -> tuple[int, int]:
    value, shift = 0, 0
    while True:
        byte = data[at]
        at += 1
        value |= (byte & 0x7F) << shift
        if not byte & 0x80:
            return value, at
        shift += 7


def _read_signed(data: bytes, at: int) -> tuple[int, int]:
    z, at = _read_varint(data, at)
    return (z >> 1) ^ -(z & 1), at


# --- the segment arithmetic, vectorized: int64 numpy, the same integers as player.c ----------------------------
def _basis(L: int):
    i = np.arange(1, L + 1, dtype=np.int64)
    a = 2 * i**3 - 3 * i**2 * L + L**3
    b = (i**3 - 2 * i**2 * L + i * L**2) * L
    c = 3 * i**2 * L - 2 * i**3
    d = (i**3 - i**2 * L) * L
    return a, b, c, d


def _round_div(n: np.ndarray, d: int) -> np.ndarray:
    return np.where(n >= 0, (n + d // 2) // d, -((-n + d // 2) // d))


def segment_q16(L: int, x0: int, m0: int, p1: int, m1: int) -> np.ndarray:
    """(L,) int64: the decoded Q16 goals of ticks 1..L of a cubic from x0 (Q16) (the last one is p1 exactly)."""
    a, b, c, d = _basis(L)
    num = a * x0 + 256 * (b * m0 + c * (16 * p1) + d * m1)
    out = _round_div(num, L**3)
    out[-1] = p1 * 4096
    return out


def run_q16(L: int, x0: int, s0: int, a: int) -> np.ndarray:
    """(L,) int64: the goals of ticks 1..L of a run of second difference a from x0 with step s0 (Q16)."""
    i = np.arange(1, L + 1, dtype=np.int64)
    return x0 + s0 * i + a * (i * (i + 1) // 2)


def _round_int(n: int, d: int) -> int:
    return (n + d // 2) // d if n >= 0 else -((-n + d // 2) // d)


class State:
    """The decoder's state between segments (see the module doc): x, s, d in Q16, pk in Q4, m in Q8."""

    def __init__(self, p: int, m: int):
        self.x, self.s, self.d, self.pk, self.m = p * 4096, 0, 0, p, m

    def after(self, values: np.ndarray, kind: int, p1: int = 0, m1: int = 0) -> None:
        """Move past a segment that decoded to values (L,) Q16."""
        prev = np.concatenate([[self.x - self.s, self.x], values[-3:]])
        s, d = int(prev[-1] - prev[-2]), int(prev[-1] - 2 * prev[-2] + prev[-3])
        self.x, self.s, self.d = int(values[-1]), s, d
        if kind == CUBIC:
            self.pk, self.m = p1, m1
        else:
            self.pk, self.m = _round_int(self.x, 4096), _round_int(2 * s + d, 512)


def read_segment(data: bytes, at: int, state: State) -> tuple[np.ndarray, int]:
    """The decoded goals (L,) of the segment at byte `at` and the byte after it; `state` moved past it."""
    header, at = _read_varint(data, at)
    L, kind = header >> 1, header & 1
    if kind == CUBIC:
        dp, at = _read_signed(data, at)
        dm, at = _read_signed(data, at)
        p1, m1 = state.pk + dp, state.m + dm
        values = segment_q16(L, state.x, state.m, p1, m1)
        state.after(values, CUBIC, p1, m1)
    else:
        da, at = _read_signed(data, at)
        values = run_q16(L, state.x, state.s, state.d + da)
        state.after(values, RUN)
    return values, at


def decode(data: bytes, n_ticks: int) -> np.ndarray:
    """(n_ticks,) int64 Q16 goals of one stream; after its last segment the joint holds (pr_decoder_next)."""
    p, at = _read_signed(data, 0)
    m, at = _read_signed(data, at)
    state = State(p, m)
    out = [np.array([state.x], dtype=np.int64)]
    total = 1
    while at < len(data) and total < n_ticks:
        if data[at] == 0:  # a zero header: hold
            break
        values, at = read_segment(data, at, state)
        out.append(values)
        total += len(values)
    values = np.concatenate(out)
    if len(values) < n_ticks:
        values = np.concatenate([values, np.full(n_ticks - len(values), state.x, dtype=np.int64)])
    return values[:n_ticks]
# --- the fit --------------------------------------------------------------------------------------------------
def slopes(y: np.ndarray) -> np.ndarray:
    """(N,) the slope of y (N,) at every tick, ticks a tick: the fourth-order central difference inside,
    one-sided at the ends (a knot's slope taken from the data, so the next segment starts on the curve)."""
    m = np.gradient(y)
    if len(y) >= 5:
        m[2:-2] = (y[:-4] - 8 * y[1:-3] + 8 * y[3:-1] - y[4:]) / 12.0
    return m


def _fit(y: np.ndarray, m_data: np.ndarray, a: int, L: int, state: State, tol: float, legal, tail):
    """The end knot (p1, m1) and decoded Q16 ticks a+1..a+L of the cubic a..a+L if it decodes within tol ticks
    of y (and `legal` accepts it), or None.

    The knot is the data's own value and slope there, quantized: the next segment then starts on the curve.
    (A least-squares knot fits its own segment a little longer but leaves the next one off the curve: on the
    example shows it made segments 4-5 ticks long instead of tens.)"""
    p1, m1 = round(y[a + L] * P_SCALE), round(m_data[a + L] * M_SCALE)
    values = segment_q16(L, state.x, state.m, p1, m1)
    if np.abs(values - y[a + 1:a + L + 1] * 65536.0).max() > tol * 65536.0:
        return None
    if legal is not None and not legal(a, np.concatenate([tail, values])):
        return None
    return p1, m1, values


def encode(y, tol: float = 0.5, exact=None, legal=None) -> bytes:
    """Fit the goal ticks y (N,) float of one joint within tol ticks; the stream's bytes.

    exact: None or (mask (N,) bool, goals (N,) int64 Q16): the masked ticks decode to those goals exactly (the
    first two of a stretch land on them from wherever the cubic before left off, then runs of their own second
    differences). legal(a, window): whether a cubic from tick a may decode to window, the Q16 ticks a-1..a+L
    (tick -1 is tick 0: the stream starts at rest); one it refuses is fitted shorter, down to one tick, which
    is taken whatever `legal` says (controller/bake/fit.py then marks the ticks around it exact)."""
    y = np.asarray(y, dtype=np.float64)
    n = len(y)
    mask, goals = exact if exact is not None else (np.zeros(n, dtype=bool), None)
    p = round(y[0] * P_SCALE)
    m_data = slopes(y) if n > 1 else np.zeros(n)
    state = State(p, round(m_data[0] * M_SCALE))
    out = bytearray(varint(zigzag(p)) + varint(zigzag(state.m)))
    masked = np.append(np.flatnonzero(mask), n)
    step = np.diff(goals, prepend=goals[:1]) if exact is not None else None
    decoded = np.empty(n, dtype=np.int64)
    decoded[0] = state.x
    a = 0
    while a < n - 1:
        if mask[a + 1]:
            L, run = _exact_run(goals, step, mask, a, state)
            values = run_q16(L, state.x, state.s, run)
            out += varint(L << 1 | RUN) + varint(zigzag(run - state.d))
            state.after(values, RUN)
        else:
            most = min(MAX_SEGMENT, int(masked[np.searchsorted(masked, a + 1)]) - 1 - a)
            tail = decoded[max(a - 1, 0):a + 1] if a else decoded[[0, 0]]
            p1, m1, values = _fit_from(y, m_data, a, most, state, tol, legal, tail)
            L = len(values)
            out += varint(L << 1 | CUBIC) + varint(zigzag(p1 - state.pk)) + varint(zigzag(m1 - state.m))
            state.after(values, CUBIC, p1, m1)
        decoded[a + 1:a + L + 1] = values
        a += L
    return bytes(out)


def _exact_run(goals: np.ndarray, step: np.ndarray, mask: np.ndarray, a: int, state: State) -> tuple[int, int]:
    """(L, second difference) of the run from tick a toward the exact goals (N,) Q16 (step: their first
    differences, 0 at tick 0): on them (position and step), their longest stretch of one second difference;
    off them, one tick that lands on the next goal."""
    if state.x != goals[a] or state.s != step[a]:
        return 1, int(goals[a + 1]) - state.x - state.s
    d2 = np.diff(step[a:a + 1 + MAX_SEGMENT])
    same = (d2 == d2[0]) & mask[a + 1:a + 1 + len(d2)]
    return (int(np.argmin(same)) if not same.all() else len(same)), int(d2[0])


def _fit_from(y, m_data, a: int, most: int, state: State, tol: float, legal, tail):
    """The longest cubic from tick a (at most `most` ticks) that fits: doubled while it fits, then the gap to
    the first length that failed halved; one tick always fits (the knot there, within a sixteenth of a tick)."""
    best = _fit(y, m_data, a, 1, state, tol, legal, tail)
    if best is None:
        p1 = round(y[a + 1] * P_SCALE)
        best = (p1, round(m_data[a + 1] * M_SCALE), np.array([p1 * 4096], dtype=np.int64))
    best_L, L, fail = 1, 2, most + 1
    while L <= most:
        fit = _fit(y, m_data, a, L, state, tol, legal, tail)
        if fit is None:
            fail = L
            break
        best_L, best = L, fit
        L = min(2 * L, most) if L < most else most + 1
    while fail - best_L > 1:
        mid = (best_L + fail) // 2
        fit = _fit(y, m_data, a, mid, state, tol, legal, tail)
        if fit is None:
            fail = mid
        else:
            best_L, best = mid, fit
    return best
