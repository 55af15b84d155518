"""Channel values to DMX frames: levels per channel, laid into 512-slot universes.

Data form: ``values (T, C)`` float in each channel's units (`ShowChannels.sample`); ``levels (T, C)`` int64 in
0..full_scale (255, or 65535 for a 16-bit channel), the value as a fraction of the channel's top times the full
scale, rounded to nearest; a frame is ``(T, 512) uint8`` per universe, slot 1 at index 0. A 16-bit channel puts its
coarse byte at `address` and its fine byte at `address + 1` (the DMX convention a fixture's 16-bit mode reads).
Slots no channel names are sent as 0: puppetrig sends whole universes, so a universe is the puppet's own.
"""

from __future__ import annotations

import numpy as np

from controller.show_channels import SLOTS, ShowChannels


class Patch:
    """Where each channel's bytes go: built once per show, then `frames(values)` per send."""

    def __init__(self, channels: ShowChannels):
        self.universes = channels.universes
        self._top = np.array([c.top for c in channels.channels], dtype=float)
        self._full = np.array([c.full_scale for c in channels.channels], dtype=np.int64)
        self._slots: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = {}
        for u in self.universes:
            index, column, shift = [], [], []
            for c, ch in enumerate(channels.channels):
                if ch.universe != u:
                    continue
                for k, slot in enumerate(ch.slots):  # coarse first: byte k of width w is bits 8 (w - 1 - k) up
                    index.append(slot - 1)
                    column.append(c)
                    shift.append(8 * (ch.width - 1 - k))
            self._slots[u] = (np.array(index), np.array(column), np.array(shift))

    def levels(self, values) -> np.ndarray:
        """(T, C) int64 DMX levels of values (T, C) in the channels' units, clamped to their range."""
        fraction = np.clip(np.asarray(values, dtype=float) / self._top, 0.0, 1.0)
        return np.rint(fraction * self._full).astype(np.int64)

    def frames(self, values) -> dict[int, np.ndarray]:
        """{universe: (T, 512) uint8} for values (T, C)."""
        levels = self.levels(np.atleast_2d(values))
        out = {}
        for u, (index, column, shift) in self._slots.items():
            frame = np.zeros((levels.shape[0], SLOTS), dtype=np.uint8)
            frame[:, index] = (levels[:, column] >> shift) & 0xFF
            out[u] = frame
        return out


def section_times(show, show_t, start_s: float = 0.0, loops: int = 1) -> np.ndarray:
    """The show times (T,) whose channel values play at the player's show times `show_t` (T,), wrapped as
    `Player._sample` wraps the joints: a looping show wraps, ``--loops N`` wraps until its last pass's end; the
    soft start (show times below --from) shows the section's first frame."""
    t = np.maximum(np.asarray(show_t, dtype=float), start_s)
    d = show.duration
    if d <= 0 or not (show.loop or loops > 1):
        return t
    wrapped = np.mod(t, d)
    if not show.loop:
        wrapped[t >= d * loops] = d
    return wrapped
