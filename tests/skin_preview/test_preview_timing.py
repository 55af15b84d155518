"""Previews that follow the performance (issue 18): sheets at chosen moments, a show-time label on every frame,
and the curve strip with its playhead, all read back from the pixels of the files `puppetrig preview` writes.

References are independent of the code under test: the label is compared with the text drawn here by Pillow
(the font, size and place are the ones `skin_preview.images.label` documents: Pillow's default font at
H // 16 px, min 10, a margin of size // 3, min 3, from the bottom left), the playhead's column is worked by
hand from the strip's width and the show's duration, and the MP4's streams are read by ffmpeg itself.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from skin_preview.images import time_decimals

from .cli import one_line_error, run
from ..kinematics.rigs import CONFIGS

ROOT = Path(__file__).resolve().parents[2]
TALK = CONFIGS / "shows" / "talk.yaml"
WHITE = (255, 255, 255)


def reference_text_mask(text: str, height: int, width: int) -> np.ndarray:
    """Where ``text``'s fill is bright (:func:`white`), drawn as a label is in a ``height``-row frame (bottom left)."""
    from PIL import Image, ImageDraw, ImageFont

    size = max(10, height // 16)
    margin = max(3, size // 3)
    im = Image.new("RGB", (width, height), (0, 0, 0))
    ImageDraw.Draw(im).text((margin, height - margin - size), text, fill=WHITE, font=ImageFont.load_default(size=size),
                            stroke_width=max(1, size // 10), stroke_fill=(0, 0, 0))
    return white(np.asarray(im))


def white(image: np.ndarray) -> np.ndarray:
    """Near-white pixels: the label's fill, antialiased against its black outline (the floor and the lit
    foam stay below 200 in some channel)."""
    return np.all(image >= 200, axis=2)


def bottom_left(mask: np.ndarray) -> np.ndarray:
    """The lower-left quarter, where the time label sits (the shell may have highlights elsewhere)."""
    h, w = mask.shape
    return mask[h // 2:, : w // 2]


def playhead_columns(strip: np.ndarray, threshold: int = 255) -> list[int]:
    """Columns that are (near) white the whole strip high: the playhead."""
    full = np.all(strip >= threshold, axis=2).mean(axis=0) > 0.9
    return np.flatnonzero(full).tolist()


def test_time_decimals_tell_close_moments_apart():
    assert time_decimals([0.0, 0.05, 0.1]) == 2
    assert time_decimals([3.0, 3.004, 3.2]) == 3
    assert time_decimals([1.0]) == 2


def test_png_at_carries_its_time(gl, sweep, tmp_path):
    import imageio.v3 as iio

    for t in ("0.10", "0.40"):
        run("preview", sweep, "--size", "160x96", "--at", t, "--quiet", "--out", tmp_path / f"at{t}.png")
    a, b = (iio.imread(tmp_path / f"at{t}.png") for t in ("0.10", "0.40"))
    assert a.shape == b.shape == (96, 160, 3)
    ref_a, ref_b = reference_text_mask("t = 0.10 s", 96, 160), reference_text_mask("t = 0.40 s", 96, 160)
    assert ref_a.sum() > 30 and not np.array_equal(ref_a, ref_b)
    assert np.array_equal(bottom_left(white(a)), bottom_left(ref_a))
    assert np.array_equal(bottom_left(white(b)), bottom_left(ref_b))


def test_playhead_moves_by_the_hand_worked_columns(gl, sweep, tmp_path):
    import imageio.v3 as iio

    # 213 px wide: the plot spans columns 6 .. 206, 200 px for the sweep's 0.5 s, so 400 px a second.
    # The strip is max(64, 96 // 4) = 64 rows; t = 0.1 s is column 6 + 40 = 46, t = 0.4 s is 6 + 160 = 166.
    for t in ("0.1", "0.4"):
        run("preview", sweep, "--size", "213x96", "--at", t, "--curves", "--quiet", "--out", tmp_path / f"c{t}.png")
    a, b = (iio.imread(tmp_path / f"c{t}.png") for t in ("0.1", "0.4"))
    assert a.shape == b.shape == (96 + 64, 213, 3)
    assert playhead_columns(a[96:]) == [46, 47]
    assert playhead_columns(b[96:]) == [166, 167]
    assert np.any(a[96:] != b[96:])  # the strip under the picture, not over it
    assert np.array_equal(bottom_left(white(a[:96])), bottom_left(reference_text_mask("t = 0.10 s", 96, 213)))
    # The curves, on one degree axis: elbow 0 -> 120 deg and wrist 0 -> 150 deg, linearly over the 0.5 s, in
    # the first two colours of the palette (shoulder does not move, so it is not drawn). Rows from the 0 deg row
    # (both curves at t = 0, column 6) are proportional to degrees: at any time elbow / wrist = 120 / 150.
    from skin_preview.curves import PALETTE

    strip = a[96:]

    def row(colour, column):
        rows = np.flatnonzero(np.all(strip[:, column] == colour, axis=1))
        assert rows.size, (colour, column)
        return rows.mean()

    zero = row(PALETTE[1], 6)
    for column in (106, 206):  # t = 0.25 s and t = 0.5 s
        assert (zero - row(PALETTE[0], column)) / (zero - row(PALETTE[1], column)) == pytest.approx(0.8, abs=0.05)
    assert zero - row(PALETTE[1], 106) == pytest.approx((zero - row(PALETTE[1], 206)) / 2, abs=1.0)  # linear


def test_gif_frames_each_carry_their_time_and_playhead(gl, sweep, tmp_path):
    import imageio.v3 as iio

    # 0.5 s at 4 fps: frames at 0, 0.25, 0.5 s; plot columns 6 .. 206 of a 213 px strip -> 6, 106, 206.
    run("preview", sweep, "--size", "213x96", "--fps", "4", "--curves", "--quiet", "--out", tmp_path / "s.gif")
    frames = iio.imread(tmp_path / "s.gif", index=None)
    assert frames.shape == (3, 96 + 64, 213, 3)
    assert [playhead_columns(f[96:], threshold=240)[0] for f in frames] == [6, 106, 206]
    labels = [bottom_left(np.all(f[:96] >= 240, axis=2)) for f in frames]
    assert not np.array_equal(labels[0], labels[1]) and not np.array_equal(labels[1], labels[2])


def test_sheet_times_has_one_labelled_tile_per_time(gl, sweep, tmp_path):
    import imageio.v3 as iio

    run("preview", sweep, "--size", "80x48", "--sheet-times", "0.1,0.2,0.45", "--quiet", "--out", tmp_path / "s.png")
    sheet = iio.imread(tmp_path / "s.png")
    pad, h, w = 4, 48, 80
    assert sheet.shape == (2 * h + 3 * pad, 2 * w + 3 * pad, 3)  # 3 tiles in a 2 x 2 grid
    tiles = [sheet[pad + r * (h + pad):pad + r * (h + pad) + h, pad + c * (w + pad):pad + c * (w + pad) + w]
             for r in range(2) for c in range(2)]
    for tile, t in zip(tiles, ("0.10", "0.20", "0.45")):
        assert np.array_equal(bottom_left(white(tile)), bottom_left(reference_text_mask(f"t = {t} s", h, w)))
    assert np.all(tiles[3] == 24)  # the fourth cell is empty background
    # The same moments in another order: the same tiles, in that order (one camera frames all the sheet's poses,
    # whatever their order), so each tile shows the pose at its own time.
    run("preview", sweep, "--size", "80x48", "--sheet-times", "0.45,0.1,0.2", "--quiet", "--out", tmp_path / "b.png")
    other = iio.imread(tmp_path / "b.png")
    again = [other[pad + r * (h + pad):pad + r * (h + pad) + h, pad + c * (w + pad):pad + c * (w + pad) + w]
             for r in range(2) for c in range(2)]
    assert np.array_equal(again[1], tiles[0]) and np.array_equal(again[2], tiles[1])
    assert np.array_equal(again[0], tiles[2]) and not np.array_equal(tiles[0], tiles[2])


def test_sheet_range_includes_both_ends(gl, sweep, tmp_path):
    import imageio.v3 as iio

    run("preview", sweep, "--size", "80x48", "--sheet-range", "0.1:0.4:4", "--quiet", "--out", tmp_path / "r.png")
    sheet = iio.imread(tmp_path / "r.png")
    pad, h, w = 4, 48, 80
    assert sheet.shape == (2 * h + 3 * pad, 2 * w + 3 * pad, 3)
    for i, t in enumerate(("0.10", "0.20", "0.30", "0.40")):
        r, c = divmod(i, 2)
        tile = sheet[pad + r * (h + pad):pad + r * (h + pad) + h, pad + c * (w + pad):pad + c * (w + pad) + w]
        assert np.array_equal(bottom_left(white(tile)), bottom_left(reference_text_mask(f"t = {t} s", h, w)))


def test_mp4_with_curves_is_taller_and_keeps_its_sound(gl, tmp_path):
    pytest.importorskip("imageio_ffmpeg")
    import imageio.v3 as iio

    from skin_preview.mux import ffmpeg_exe

    run("preview", TALK, "--size", "96x64", "--fps", "2", "--curves", "--quiet", "--out", tmp_path / "t.mp4")
    frames = iio.imread(tmp_path / "t.mp4", index=None)
    assert frames.shape[1:] == (64 + 64, 96, 3)  # render height + the strip's max(64, 64 // 4) rows
    streams = subprocess.run([ffmpeg_exe(), "-hide_banner", "-i", str(tmp_path / "t.mp4")],
                             capture_output=True, text=True).stderr
    assert "Video: h264" in streams and "Audio: aac" in streams


def test_bad_values_are_one_line_and_write_nothing(sweep, tmp_path):
    out = tmp_path / "x.png"
    assert "--sheet-range" in one_line_error("preview", sweep, "--sheet-range", "0.3:0.2:4", "--out", out)
    assert "START:END:COUNT" in one_line_error("preview", sweep, "--sheet-range", "0.1:0.2", "--out", out)
    assert "COUNT" in one_line_error("preview", sweep, "--sheet-range", "0.1:0.2:1", "--out", out)
    assert "outside the show" in one_line_error("preview", sweep, "--sheet-range", "0.1:9:3", "--out", out)
    assert "outside the show" in one_line_error("preview", sweep, "--sheet-times", "0.1,0.6", "--out", out)
    assert "'x' is not a number" in one_line_error("preview", sweep, "--sheet-times", "0.1,x", "--out", out)
    assert "is not a number" in one_line_error("preview", sweep, "--sheet-times", "0.1,,0.2", "--out", out)
    both = one_line_error("preview", sweep, "--sheet-times", "0.1", "--sheet-range", "0.1:0.2:3", "--out", out)
    assert both.startswith("--sheet-range: not with --sheet-times")
    assert "--at" in one_line_error("preview", sweep, "--sheet-times", "0.1", "--at", "0.2", "--out", out)
    assert ".png" in one_line_error("preview", sweep, "--sheet-times", "0.1", "--out", tmp_path / "x.gif")
    assert "--curves" in one_line_error("preview", sweep, "--curves", "--out", tmp_path / "x.npz")
    assert "--curves" in one_line_error("preview", sweep, "--curves", "--out", tmp_path / "x.glb")
    assert "--curves" in one_line_error("preview", sweep, "--curves", "--sheet", "4", "--out", out)
    assert sorted(tmp_path.iterdir()) == [sweep]


@pytest.mark.slow
def test_cli_exit_2_with_one_line(sweep, tmp_path):
    done = subprocess.run([sys.executable, "-c", "import sys; from controller.cli import main; sys.exit(main())",
                           "preview", str(sweep), "--sheet-range", "3:2:4", "--out", str(tmp_path / "x.png")],
                          cwd=ROOT, capture_output=True, text=True)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("--sheet-range:"), done.stderr
    assert sorted(tmp_path.iterdir()) == [sweep]
