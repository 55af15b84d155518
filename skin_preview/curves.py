"""A strip of the show's joint curves under a preview frame, with a playhead at the frame's show time.

What the preflight plot shows (each moving joint's angle in degrees against show time), squeezed into a
band as wide as the picture, so a director sees the pose and where it sits in the performance in one
file. All moving joints share one degree axis (its range written at the left, top and bottom); each
has its colour, named in the legend along the top.

Geometry, which the tests work by hand: the plot spans columns ``PAD_PX .. width - 1 - PAD_PX``; show
time ``t`` of a show of ``duration`` s sits at column ``PAD_PX + round(t / duration * (width - 1 - 2 PAD_PX))``,
where the playhead's ``PLAYHEAD_PX`` columns (``PLAYHEAD_RGB``, drawn last, full height) start. The
curves are sampled once per column, so the strip is drawn once and each frame only paints the playhead.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

__all__ = ["PAD_PX", "PLAYHEAD_PX", "PLAYHEAD_RGB", "CurveStrip", "strip_height"]

#: Columns left free at each side of the plot, so the playhead at t = 0 and t = duration shows whole.
PAD_PX = 6
PLAYHEAD_PX = 2
#: No curve uses it: the playhead is the one pure white in the strip.
PLAYHEAD_RGB = (255, 255, 255)
BACKGROUND_RGB = (20, 22, 28)
GRID_RGB = (60, 64, 74)
TEXT_RGB = (170, 174, 184)
#: Curve colours (matplotlib's tab10, less its grey), cycled over the joints.
PALETTE = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189), (140, 86, 75),
           (227, 119, 194), (188, 189, 34), (23, 190, 207))
#: Radians a joint must sweep over the show to count as moved (the preflight plot's test).
MOVED_RAD = 1e-9


def strip_height(frame_height: int) -> int:
    """Pixels of the strip under a frame ``frame_height`` tall: a quarter of it, at least 64, always even
    (an MP4's frames stay even-sized when the frame is)."""
    return max(64, frame_height // 4) // 2 * 2


def _font(size_px: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size_px)
    except TypeError:  # Pillow < 10.1: one bitmap size
        return ImageFont.load_default()


class CurveStrip:
    """The curves of a show, drawn once; :meth:`under` stacks them, with the playhead, under a frame.

    sample : show time (N,) s -> angles (N, J) rad (``Show.sample``). joint_names : the J joints' names.
    """

    def __init__(self, sample: Callable[[np.ndarray], np.ndarray], duration: float, joint_names: Sequence[str],
                 width: int, height: int):
        if width < 2 * PAD_PX + 2 or height < 16:
            raise ValueError(f"curve strip: {width}x{height} px is too small to plot in")
        self.duration = float(duration)
        self.width, self.height = int(width), int(height)
        columns = np.arange(PAD_PX, self.width - PAD_PX)
        times = (columns - PAD_PX) / self.span_px * self.duration if self.duration > 0 else np.zeros(len(columns))
        degrees = np.degrees(np.atleast_2d(np.asarray(sample(times), dtype=np.float64)))
        moved = np.flatnonzero(np.ptp(np.radians(degrees), axis=0) > MOVED_RAD)
        self.joints = [joint_names[j] for j in moved]
        self.background = self._draw(columns, degrees[:, moved])

    @property
    def span_px(self) -> int:
        """Columns from show time 0 to the show's end."""
        return self.width - 1 - 2 * PAD_PX

    def column(self, t: float) -> int:
        """The first column of the playhead at show time ``t``."""
        frac = min(max(t / self.duration, 0.0), 1.0) if self.duration > 0 else 0.0
        return PAD_PX + round(frac * self.span_px)

    def at(self, t: float) -> np.ndarray:
        """The strip ``(height, width, 3)`` uint8 with the playhead at show time ``t``."""
        strip = self.background.copy()
        x = self.column(t)
        strip[:, x:x + PLAYHEAD_PX] = PLAYHEAD_RGB
        return strip

    def under(self, frame: np.ndarray, t: float) -> np.ndarray:
        """``frame (H, width, 3)`` with the strip at ``t`` below it: ``(H + height, width, 3)``."""
        if frame.shape[1] != self.width:
            raise ValueError(f"curve strip: {self.width} px wide, the frame {frame.shape[1]}")
        return np.concatenate([frame, self.at(t)], axis=0)

    def _draw(self, columns: np.ndarray, degrees: np.ndarray) -> np.ndarray:
        from PIL import Image, ImageDraw

        im = Image.new("RGB", (self.width, self.height), BACKGROUND_RGB)
        draw = ImageDraw.Draw(im)
        size = max(9, min(14, self.height // 7))
        font = _font(size)
        top, bottom = size + 4, self.height - 3  # the legend's row above the plot
        self._grid(draw, top, bottom)
        if degrees.shape[1] == 0:
            draw.text((PAD_PX, top), "no joint moves in this show", fill=TEXT_RGB, font=font)
            return np.asarray(im).copy()
        low, high = float(degrees.min()), float(degrees.max())
        if high - low < 1e-6:
            low, high = low - 1.0, high + 1.0
        rows = bottom - (degrees - low) / (high - low) * (bottom - top)
        for j in range(degrees.shape[1]):
            colour = PALETTE[j % len(PALETTE)]
            draw.line(list(zip(columns.tolist(), rows[:, j].tolist())), fill=colour, width=1)
        draw.text((PAD_PX + 1, top), f"{high:+.0f}°", fill=TEXT_RGB, font=font)
        draw.text((PAD_PX + 1, bottom - size - 2), f"{low:+.0f}°", fill=TEXT_RGB, font=font)
        x = PAD_PX
        for j, name in enumerate(self.joints):  # the legend: names in their curves' colours, as far as they fit
            w = draw.textlength(name, font=font)
            if x + w > self.width - PAD_PX:
                break
            draw.text((x, 1), name, fill=PALETTE[j % len(PALETTE)], font=font)
            x += int(w) + size
        return np.asarray(im).copy()

    def _grid(self, draw, top: int, bottom: int) -> None:
        """A faint line at each whole second (each 5 s past 20 s, each 30 s past 2 min)."""
        step = 1.0 if self.duration <= 20 else 5.0 if self.duration <= 120 else 30.0
        for s in np.arange(0.0, self.duration + 1e-9, step):
            x = self.column(float(s))
            draw.line([(x, top), (x, bottom)], fill=GRID_RGB, width=1)
