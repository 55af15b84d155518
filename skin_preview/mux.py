"""An MP4's soundtrack: sound muxed beside the rendered frames, with the ffmpeg that imageio-ffmpeg ships.

Data form: ``samples (N, C) float32`` in [-1, 1] at ``rate`` frames a second, already placed on the video's
timeline: sample ``i`` plays at video time ``i / rate``, the same time 0 as the first frame (the caller places
the show's soundtrack: its offset, gain and trim). The video stream is copied as it is; the sound is encoded
as AAC, whose encoder delay (priming) ffmpeg records in the MP4's edit list, so players start both streams
together and sound and pictures line up to the sample, far inside one video frame.

The raw samples go to ffmpeg on its stdin (``-f f32le``): no temporary sound file, no libsndfile here.
"""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import numpy as np

from kinematics import ConfigError

__all__ = ["AAC_BITRATE", "ffmpeg_exe", "mux_audio"]

#: Enough for a voice line and music in a preview; a preview is for watching, not for mastering.
AAC_BITRATE = "160k"


def ffmpeg_exe() -> str:
    """The path of imageio-ffmpeg's bundled ffmpeg (or the one IMAGEIO_FFMPEG_EXE names)."""
    import imageio_ffmpeg

    return imageio_ffmpeg.get_ffmpeg_exe()


def _check_samples(samples, rate: int) -> np.ndarray:
    s = np.asarray(samples, dtype=np.float32)
    if s.ndim == 1:
        s = s[:, None]
    if s.ndim != 2 or s.shape[0] == 0 or not 1 <= s.shape[1] <= 8:
        raise ValueError(f"samples: expected (N, C) float32 with N >= 1 and 1 <= C <= 8, got shape {s.shape}")
    if not (isinstance(rate, (int, np.integer)) and 1000 <= rate <= 384000):
        raise ValueError(f"rate: {rate!r} must be a whole number of frames a second, 1000 .. 384000")
    return np.ascontiguousarray(s)


def mux_audio(video: str | Path, samples, rate: int, out: str | Path) -> None:
    """Write `out`: the MP4 `video`'s picture stream copied, with ``samples (N, C)`` at `rate` as AAC from time 0."""
    s = _check_samples(samples, rate)
    cmd = [ffmpeg_exe(), "-hide_banner", "-y", "-loglevel", "error", "-i", os.fspath(video),
           "-f", "f32le", "-ar", str(int(rate)), "-ac", str(s.shape[1]), "-i", "pipe:0",
           "-map", "0:v:0", "-map", "1:a:0", "-c:v", "copy", "-c:a", "aac", "-b:a", AAC_BITRATE,
           "-movflags", "+faststart", os.fspath(out)]
    run = subprocess.run(cmd, input=s.astype("<f4").tobytes(), capture_output=True)
    if run.returncode != 0:
        last = (run.stderr.decode(errors="replace").strip().splitlines() or ["no message"])[-1]
        raise ConfigError([f"{out}: ffmpeg could not add the soundtrack (exit {run.returncode}): {last}"])
