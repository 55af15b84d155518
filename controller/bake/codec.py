"""The baked goal stream of one joint: piecewise cubic Hermite segments in fixed point, as varint bytes.

Data form: a stream is ``bytes``: the first knot (p Q4 ticks, m Q8 ticks a control tick), then per segment its
length L in ticks, the change of p and the change of m to the next knot, each an LEB128 varint (signed ones
zigzag coded). Between knots the decoder evaluates, at tick i of L, the cubic Hermite through both knots with
their slopes, exactly in integers (player.c pr_decoder_next; `decode` here is its reference):

    p(i) * L^3 = (2i^3 - 3i^2 L + L^3) p0 + (i^3 - 2i^2 L + i L^2) L m0 + (3i^2 L - 2i^3) p1 + (i^3 - i^2 L) L m1

Why Hermite segments rather than deltas: a limited show is smooth almost everywhere (speed and acceleration
are bounded), so a cubic spans tens of ticks within a tick, a hold costs one 4-byte segment per 511 ticks,
and the slopes are shared at the knots (C1: the decoded stream has no velocity steps for the limiter to see as
jumps). Delta or second-difference codes store every tick: at 100 Hz even one bit a tick is 750 bytes a
servo-minute before the varint overhead. `encode` fits greedily: from each knot the longest segment (up to
`MAX_SEGMENT` ticks) whose end knot, the data's value and slope there quantized, decodes within ``tol`` ticks
of every tick (the bake uses 0.9: the player's goal then rounds to within one tick of the host's).
"""

from __future__ import annotations

import numpy as np

MAX_SEGMENT = 511          # ticks: keeps p(i) * L^3 * 256 inside int64 (player.c uses int64_t)
P_SCALE, M_SCALE = 16, 256  # knots in Q4 ticks, slopes in Q8 ticks a tick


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


def segment_q16(L: int, p0: int, m0: int, p1: int, m1: int) -> np.ndarray:
    """(L,) int64: the decoded Q16 goals of ticks 1..L of a segment (the last one is p1 exactly)."""
    a, b, c, d = _basis(L)
    num = a * (16 * p0) + b * m0 + c * (16 * p1) + d * m1
    out = _round_div(num * 256, L**3)
    out[-1] = p1 * 4096
    return out


def decode(data: bytes, n_ticks: int) -> np.ndarray:
    """(n_ticks,) int64 Q16 goals of one stream; after its last knot the joint holds it (pr_decoder_next)."""
    p, at = _read_signed(data, 0)
    m, at = _read_signed(data, at)
    out = [np.array([p * 4096], dtype=np.int64)]
    total = 1
    while at < len(data) and total < n_ticks:
        L, at = _read_varint(data, at)
        dp, at = _read_signed(data, at)
        dm, at = _read_signed(data, at)
        out.append(segment_q16(L, p, m, p + dp, m + dm))
        p, m, total = p + dp, m + dm, total + L
    values = np.concatenate(out)
    if len(values) < n_ticks:
        values = np.concatenate([values, np.full(n_ticks - len(values), p * 4096, dtype=np.int64)])
    return values[:n_ticks]


# --- the fit --------------------------------------------------------------------------------------------------
def slopes(y: np.ndarray) -> np.ndarray:
    """(N,) the slope of y (N,) at every tick, ticks a tick: the fourth-order central difference inside,
    one-sided at the ends (a knot's slope taken from the data, so the next segment starts on the curve)."""
    m = np.gradient(y)
    if len(y) >= 5:
        m[2:-2] = (y[:-4] - 8 * y[1:-3] + 8 * y[3:-1] - y[4:]) / 12.0
    return m


def _fit(y: np.ndarray, m_data: np.ndarray, a: int, L: int, p0: int, m0: int, tol: float):
    """The end knot (p1, m1) of the segment a..a+L if it decodes within tol ticks of y, or None.

    The knot is the data's own value and slope there, quantized: the next segment then starts on the curve.
    (A least-squares knot fits its own segment a little longer but leaves the next one off the curve: on the
    example shows it made segments 4-5 ticks long instead of tens.)"""
    p1, m1 = round(y[a + L] * P_SCALE), round(m_data[a + L] * M_SCALE)
    if np.abs(segment_q16(L, p0, m0, p1, m1) - y[a + 1:a + L + 1] * 65536.0).max() <= tol * 65536.0:
        return p1, m1
    return None


def encode(y, tol: float = 0.5) -> bytes:
    """Fit the raw goal ticks y (N,) float of one joint within tol ticks; the stream's bytes."""
    y = np.asarray(y, dtype=np.float64)
    n = len(y)
    p = round(y[0] * P_SCALE)
    m_data = slopes(y) if n > 1 else np.zeros(n)
    m = round(m_data[0] * M_SCALE)
    out = bytearray(varint(zigzag(p)) + varint(zigzag(m)))
    a = 0
    while a < n - 1:
        most = min(MAX_SEGMENT, n - 1 - a)
        best_L, best = 1, _fit(y, m_data, a, 1, p, m, tol)
        if best is None:  # one tick always fits: the knot there, within a sixteenth of a tick
            best = (round(y[a + 1] * P_SCALE), round(m_data[a + 1] * M_SCALE))
        L, fail = 2, most + 1
        while L <= most:  # double while it fits, then halve the gap to the first length that failed
            knot = _fit(y, m_data, a, L, p, m, tol)
            if knot is None:
                fail = L
                break
            best_L, best = L, knot
            L = min(2 * L, most) if L < most else most + 1
        while fail - best_L > 1:
            mid = (best_L + fail) // 2
            knot = _fit(y, m_data, a, mid, p, m, tol)
            if knot is None:
                fail = mid
            else:
                best_L, best = mid, knot
        p1, m1 = best
        out += varint(best_L) + varint(zigzag(p1 - p)) + varint(zigzag(m1 - m))
        p, m, a = p1, m1, a + best_L
    return bytes(out)
