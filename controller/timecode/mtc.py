"""MIDI Timecode (MTC): frame labels ↔ seconds, full-frame SysEx and quarter-frame messages, both ways.

Data form: a timecode is an `Frame` label (hours, minutes, seconds, frames) at a `Rate`; its time in seconds is
the real time since 00:00:00:00 (frame count × frame period), so 29.97 drop-frame runs at 30000/1001 frames a
second and its labels skip frames 0 and 1 at the start of every minute except minutes 0, 10, 20, ... (SMPTE
12M). Messages are raw MIDI bytes (a `bytes`), as mido's ``Message.bytes()`` gives them:

- full frame (a locate): ``F0 7F 7F 01 01 hh mm ss ff F7``, hh = ``0rrhhhhh`` (rr: the rate code);
- quarter frame: ``F1 0nnndddd``, piece n = 0..7 carries frames low / high nibble, seconds low / high, minutes
  low / high, hours low, and ``0rrh`` (rate code and the hours' top bit).

Timing (the MIDI Timecode spec, MMA RP-004): piece 0 of a cycle is sent at the start of the frame the cycle
encodes, one piece every quarter frame, so a cycle of 8 pieces spans two frames and the time it encodes is
known once piece 7 arrives, 1.75 frames later. `QuarterFrameAssembler` therefore stamps each assembled time
with the arrival of its piece 0. Pieces arriving 7, 6, ... 0 are a source running backwards (a tape shuttle):
its cycles are stamped at their first piece and marked ``forward=False`` (the chaser does not follow them).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple


@dataclass(frozen=True)
class Rate:
    name: str            # as --mtc-rate takes it
    code: int            # the 2-bit rate code in the hours byte
    nominal_fps: int     # frames a second counted in the labels
    fps: float           # real frames a second
    drop_frame: bool


RATES = {r.name: r for r in (
    Rate("24", 0, 24, 24.0, False),
    Rate("25", 1, 25, 25.0, False),
    Rate("29.97df", 2, 30, 30000 / 1001, True),
    Rate("30", 3, 30, 30.0, False),
)}
RATE_BY_CODE = {r.code: r for r in RATES.values()}

_DF_PER_MINUTE = 30 * 60 - 2      # 1798 labels in a minute that drops two
_DF_PER_10_MINUTES = 10 * _DF_PER_MINUTE + 2   # 17982: minute 0 of ten keeps its two


class Frame(NamedTuple):
    hours: int
    minutes: int
    seconds: int
    frames: int

    def __str__(self) -> str:
        return f"{self.hours:02d}:{self.minutes:02d}:{self.seconds:02d}:{self.frames:02d}"


def frame_count(label: Frame, rate: Rate) -> int:
    """The number of frames from 00:00:00:00 to `label` (drop-frame labels skip their dropped numbers)."""
    h, m, s, f = label
    count = ((h * 60 + m) * 60 + s) * rate.nominal_fps + f
    if rate.drop_frame:
        minutes = h * 60 + m
        count -= 2 * (minutes - minutes // 10)
    return count


def label_of(count: int, rate: Rate) -> Frame:
    """The label of frame number `count` since 00:00:00:00 (wrapping at 24 hours, as MTC does)."""
    if rate.drop_frame:
        tens, rest = divmod(count, _DF_PER_10_MINUTES)
        # Within ten minutes: the first minute has 1800 labels, the nine others 1798 (their 0 and 1 skipped).
        count += 18 * tens + (2 * ((rest - 2) // _DF_PER_MINUTE) if rest >= 2 else 0)
    fps = rate.nominal_fps
    count %= 24 * 3600 * fps
    seconds, f = divmod(count, fps)
    minutes, s = divmod(seconds, 60)
    h, m = divmod(minutes, 60)
    return Frame(h, m, s, f)


def seconds_of(label: Frame, rate: Rate) -> float:
    """Real seconds from 00:00:00:00 to the start of `label`."""
    return frame_count(label, rate) / rate.fps


def frame_at(t_s: float, rate: Rate) -> int:
    """The number of the frame that is showing at `t_s` seconds (t_s >= 0)."""
    return math.floor(t_s * rate.fps + 1e-9)


# --- messages -----------------------------------------------------------------------------------------------
def full_frame(label: Frame, rate: Rate) -> bytes:
    """The full-frame SysEx of `label` (a locate)."""
    h, m, s, f = label
    return bytes([0xF0, 0x7F, 0x7F, 0x01, 0x01, (rate.code << 5) | h, m, s, f, 0xF7])


def quarter_frames(label: Frame, rate: Rate) -> list[bytes]:
    """The 8 quarter-frame messages (pieces 0..7) of a cycle that encodes `label`."""
    h, m, s, f = label
    values = (f & 0xF, f >> 4, s & 0xF, s >> 4, m & 0xF, m >> 4, h & 0xF, (rate.code << 1) | (h >> 4))
    return [bytes([0xF1, (piece << 4) | v]) for piece, v in enumerate(values)]


class Timecode(NamedTuple):
    """A time heard from the source: at clock time `clock_t` it was at `t_s` timecode seconds."""

    clock_t: float
    t_s: float
    rate: Rate
    forward: bool = True   # False: the pieces came 7..0 (a source running backwards)
    locate: bool = False   # a full frame: a jump to here, or the master standing still


def parse_full_frame(data: bytes) -> tuple[Frame, Rate] | None:
    """(label, rate) of a full-frame SysEx, or None for any other message."""
    if len(data) != 10 or data[:5] != b"\xf0\x7f\x7f\x01\x01" or data[9] != 0xF7:
        return None
    hh, m, s, f = data[5:9]
    rate = RATE_BY_CODE[(hh >> 5) & 0x3]
    label = Frame(hh & 0x1F, m, s, f)
    return (label, rate) if _valid(label, rate) else None


def _valid(label: Frame, rate: Rate) -> bool:
    h, m, s, f = label
    if not (h < 24 and m < 60 and s < 60 and f < rate.nominal_fps):
        return False
    return not (rate.drop_frame and s == 0 and f < 2 and m % 10 != 0)  # a dropped label never exists


class QuarterFrameAssembler:
    """Quarter-frame and full-frame messages in, `Timecode`s out. Pure: fed (clock time, bytes), no I/O.

    A cycle counts only when its 8 pieces arrive in order, one after the other (0..7 forward, 7..0 backward);
    a piece out of order starts over (a dropped message never makes a wrong time). A full frame gives its time
    at once (``locate=True``) and starts a new cycle.
    """

    def __init__(self):
        self._values: list[int] = []
        self._first_t = 0.0
        self._forward = True

    def feed(self, clock_t: float, data: bytes) -> Timecode | None:
        if len(data) == 2 and data[0] == 0xF1:
            return self._piece(clock_t, data[1] >> 4 & 0x7, data[1] & 0xF)
        parsed = parse_full_frame(bytes(data))
        if parsed is None:
            return None
        self._values = []
        label, rate = parsed
        return Timecode(clock_t, seconds_of(label, rate), rate, locate=True)

    def _piece(self, clock_t: float, piece: int, value: int) -> Timecode | None:
        if self._values:
            got = len(self._values)
            if piece == (got if self._forward else 7 - got):
                self._values.append(value)
                if len(self._values) < 8:
                    return None
                values = self._values if self._forward else self._values[::-1]
                self._values = []
                return self._assembled(values)
        self._values = []
        if piece in (0, 7):  # a cycle starts on piece 0 (forward) or piece 7 (backward)
            self._values, self._first_t, self._forward = [value], clock_t, piece == 0
        return None

    def _assembled(self, v: list[int]) -> Timecode | None:
        rate = RATE_BY_CODE[(v[7] >> 1) & 0x3]
        label = Frame(v[6] | (v[7] & 1) << 4, v[4] | v[5] << 4, v[2] | v[3] << 4, v[0] | v[1] << 4)
        if not _valid(label, rate):
            return None
        return Timecode(self._first_t, seconds_of(label, rate), rate, forward=self._forward)
