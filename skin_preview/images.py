"""Pictures as ``(H, W, 3)`` uint8 RGB arrays (row 0 at the top): labels, panels, contact sheets, and their files.

What :mod:`skin_preview.render` produces is composed here (a label in a corner, panels side by side,
a grid of frames labelled with their show times) and written out: PNG, GIF or MP4, and the ``.npz``
of arrays that the preview writes beside them.

Files are written atomically (:func:`kinematics.files.atomic_path`): a temporary file in the
destination's folder, then ``os.replace``, so a reader sees the old file or the new one. PNG and GIF
go through imageio's Pillow plugin, MP4 through imageio-ffmpeg (H.264, yuv420p; a soundtrack, when given, is
muxed in as AAC by :mod:`skin_preview.mux`). Pillow stores a run
of identical GIF frames as one frame with their summed duration, so a GIF of a show with holds has
fewer frames than were rendered (the timing is the same). Pillow and imageio are imported by the
functions that use them.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from kinematics import ConfigError
from kinematics.files import atomic_path

__all__ = [
    "WRITERS", "contact_sheet", "label", "side_by_side", "text_block", "time_decimals", "time_text", "write_frames",
    "write_gif", "write_mp4", "write_npz", "write_png",
]

#: Labels and text blocks sit on a dark box at this opacity (0..255): legible on the light backdrop and
#: on the floor alike, while the picture still shows through.
BOX_ALPHA = 150
#: Pixels of the dark rule between side-by-side panels.
PANEL_RULE_PX = 2


# --------------------------------------------------------------------------- composition


def _font(size_px: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size_px)
    except TypeError:  # Pillow < 10.1: one bitmap size
        return ImageFont.load_default()


def label(image: np.ndarray, text: str, where: str = "top-left") -> np.ndarray:
    """A copy of ``image (H, W, 3)`` uint8 with ``text`` in white, outlined in black, on a translucent dark
    box in a corner (``top-left`` or ``bottom-left``); the letters 1/16 of the height."""
    from PIL import Image, ImageDraw

    im = Image.fromarray(np.ascontiguousarray(image)).convert("RGBA")
    size = max(10, im.height // 16)
    margin, stroke, font = max(3, size // 3), max(1, size // 10), _font(size)
    y = margin if where == "top-left" else im.height - margin - size
    left, top, right, bottom = ImageDraw.Draw(im).textbbox((margin, y), text, font=font, stroke_width=stroke)
    pad = max(2, margin // 2)
    im = _dark_box(im, (left - pad, top - pad, right + pad, bottom + pad))
    ImageDraw.Draw(im).text((margin, y), text, fill=(255, 255, 255), font=font, stroke_width=stroke,
                            stroke_fill=(0, 0, 0))
    return np.asarray(im.convert("RGB"))


def _dark_box(im, rect):
    """``im`` (RGBA) with the rectangle ``(x0, y0, x1, y1)`` darkened (BOX_ALPHA black over it)."""
    from PIL import Image, ImageDraw

    overlay = Image.new("RGBA", im.size, (0, 0, 0, 0))
    ImageDraw.Draw(overlay).rectangle(rect, fill=(0, 0, 0, BOX_ALPHA))
    return Image.alpha_composite(im, overlay)


def text_block(image: np.ndarray, rows: Sequence[Sequence[str]], where: str = "top-left",
               size_px: int | None = None) -> np.ndarray:
    """A copy of ``image (H, W, 3)`` uint8 with a table of text on a translucent dark box in a corner
    (``top-left``, ``top-right``, ``bottom-left``, ``bottom-right``): ``rows`` of cells, columns aligned
    (the first to the left, the others to the right, as numbers). ``size_px`` default: 1/24 of the height."""
    from PIL import Image, ImageDraw

    im = Image.fromarray(np.ascontiguousarray(image)).convert("RGBA")
    size = size_px or max(10, im.height // 24)
    font, margin, stroke = _font(size), max(3, size // 3), max(1, size // 10)
    draw = ImageDraw.Draw(im)
    n_cols = max(len(r) for r in rows)
    widths = [max((draw.textlength(r[c], font=font) for r in rows if c < len(r)), default=0) for c in range(n_cols)]
    gap, line = size, round(1.25 * size)
    box_w = int(sum(widths) + gap * (n_cols - 1) + 2 * margin)
    box_h = int(line * len(rows) + margin)
    x0 = margin if where.endswith("left") else im.width - margin - box_w
    y0 = margin if where.startswith("top") else im.height - margin - box_h
    im = _dark_box(im, (x0, y0, x0 + box_w, y0 + box_h))
    draw = ImageDraw.Draw(im)
    for r, cells in enumerate(rows):
        x, y = x0 + margin, y0 + margin // 2 + r * line
        for c, cell in enumerate(cells):
            left = x if c == 0 else x + widths[c] - draw.textlength(cell, font=font)
            draw.text((left, y), cell, fill=(255, 255, 255), font=font, stroke_width=stroke, stroke_fill=(0, 0, 0))
            x += widths[c] + gap
    return np.asarray(im.convert("RGB"))


def time_decimals(times: Sequence[float]) -> int:
    """Decimals that tell ``times`` apart in their labels: 2 (a frame at 60 fps is 0.017 s), 3 where two
    distinct times are closer than 0.01 s (a sheet at chosen moments may be)."""
    gaps = np.diff(np.unique(np.round(np.asarray(times, dtype=np.float64), 9)))
    return 3 if gaps.size and gaps.min() < 0.01 else 2


def time_text(t: float, decimals: int = 2) -> str:
    """A frame's show-time label, e.g. ``t = 3.10 s``."""
    return f"t = {t:.{decimals}f} s"


def side_by_side(images: Sequence[np.ndarray], labels: Sequence[str] | None = None) -> np.ndarray:
    """Panels ``(H, W_i, 3)`` left to right in one ``(H, sum W_i, 3)`` image, each with its label (top left),
    a dark rule of PANEL_RULE_PX where two panels meet."""
    if labels is not None:
        images = [label(im, text) for im, text in zip(images, labels, strict=True)]
    images = [np.array(im) for im in images]
    for left, right in zip(images, images[1:]):
        left[:, -(PANEL_RULE_PX // 2 or 1):] = 20
        right[:, :PANEL_RULE_PX // 2] = 20
    return np.concatenate(images, axis=1)


def contact_sheet(frames: Sequence[np.ndarray], times: Sequence[float], columns: int | None = None,
                  pad_px: int = 4) -> np.ndarray:
    """A grid of frames ``(H, W, 3)`` (row by row, ``columns`` default ceil(sqrt(N))), each labelled
    with its show time (:func:`time_text`, bottom left), on a dark background with ``pad_px`` between cells."""
    n = len(frames)
    if n == 0 or len(times) != n:
        raise ValueError(f"frames and times: expected the same positive count, got {n} and {len(times)}")
    columns = columns or math.ceil(math.sqrt(n))
    rows = math.ceil(n / columns)
    h, w = frames[0].shape[:2]
    decimals = time_decimals(times)
    sheet = np.full((rows * h + (rows + 1) * pad_px, columns * w + (columns + 1) * pad_px, 3), 24, dtype=np.uint8)
    for i, (frame, t) in enumerate(zip(frames, times)):
        r, c = divmod(i, columns)
        y, x = pad_px + r * (h + pad_px), pad_px + c * (w + pad_px)
        sheet[y:y + h, x:x + w] = label(frame, time_text(t, decimals), where="bottom-left")
    return sheet


# --------------------------------------------------------------------------- files


def _check_image(image) -> np.ndarray:
    im = np.asarray(image)
    if im.ndim != 3 or im.shape[2] != 3 or im.dtype != np.uint8:
        raise ValueError(f"image: expected (H, W, 3) uint8, got {im.dtype} {im.shape}")
    return im


def write_png(path: str | Path, image) -> None:
    """Write one ``(H, W, 3)`` uint8 image as PNG, atomically."""
    import imageio.v3 as iio

    im = _check_image(image)
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, im, extension=".png")


def write_gif(path: str | Path, frames: Iterable[np.ndarray], fps: float) -> int:
    """Write frames as a looping GIF at ``fps``, atomically; returns the number of frames given.

    GIF delays are whole hundredths of a second, so fps is rounded to 100 / round(100 / fps).
    All frames are held in memory (Pillow writes the GIF in one go).
    """
    import imageio.v3 as iio

    stack = np.stack([_check_image(f) for f in frames])
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, stack, extension=".gif", duration=1000.0 / fps, loop=0)
    return len(stack)


def _even(im: np.ndarray) -> np.ndarray:
    """Pad to even width and height by repeating the last row/column (yuv420p needs even sizes)."""
    h, w = im.shape[:2]
    return np.pad(im, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge") if (h % 2 or w % 2) else im


def write_mp4(path: str | Path, frames: Iterable[np.ndarray], fps: float, audio=None) -> int:
    """Write frames as an H.264 MP4 at ``fps``, atomically, streaming them to ffmpeg; returns the count.

    audio : optional ``(samples (N, C) float32, rate)``, sound on the video's timeline (sample 0 plays with
        frame 0), muxed in as AAC by :func:`skin_preview.mux.mux_audio`.
    """
    import imageio.v2 as iio2

    count = 0
    with atomic_path(path) as tmp:
        silent = tmp.with_name(tmp.stem + ".silent.mp4")  # the pictures alone, before the sound is muxed in
        try:
            writer = iio2.get_writer(silent if audio is not None else tmp, format="FFMPEG", mode="I", fps=fps,
                                     codec="libx264", quality=8, pixelformat="yuv420p", macro_block_size=1,
                                     ffmpeg_log_level="error")
            try:
                for frame in frames:
                    writer.append_data(_even(_check_image(frame)))
                    count += 1
            finally:
                writer.close()
            if audio is not None:
                from skin_preview.mux import mux_audio

                mux_audio(silent, audio[0], audio[1], tmp)
        finally:
            silent.unlink(missing_ok=True)
    return count


def write_npz(path: str | Path, **arrays) -> None:
    """Write arrays to an uncompressed ``.npz`` (no pickles), atomically."""
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **{k: np.asarray(v) for k, v in arrays.items()})
            f.flush()
            os.fsync(f.fileno())


WRITERS = {".gif": write_gif, ".mp4": write_mp4}


def write_frames(path: str | Path, frames: Iterable[np.ndarray], fps: float, audio=None) -> int:
    """Write an animation by the suffix of ``path``: ``.gif`` or ``.mp4``. Returns the frame count.
    audio : ``(samples (N, C), rate)`` for an MP4 (see :func:`write_mp4`); a GIF has no sound, so it is refused."""
    suffix = Path(path).suffix.lower()
    if suffix not in WRITERS:
        raise ConfigError([f"{path}: unknown animation suffix {suffix!r}; use .gif or .mp4"])
    if audio is not None:
        if suffix != ".mp4":
            raise ConfigError([f"{path}: a {suffix} has no sound; write an .mp4 to hear the soundtrack"])
        return write_mp4(path, frames, fps, audio=audio)
    return WRITERS[suffix](path, frames, fps)
