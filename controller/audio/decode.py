"""Sound files in: `audio_info` (the header, cheap) and `read_audio` (every sample, float32 in [-1, 1]).

Read with soundfile (libsndfile, bundled in its wheels): WAV (8/16/24/32-bit int and float), FLAC, OGG, AIFF
and the rest libsndfile knows; any rate, any channel count. Every failure is one `kinematics.ConfigError`
line, ``"{where}: {path}: {problem}"``, where `where` names the file and field that gave the path
(``"wave.yaml: audio.file"``), so the CLI prints it and exits 2 before anything plays or moves.

soundfile is imported inside the functions: `puppetrig check` of a silent show must not pay for it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinematics import ConfigError


@dataclass(frozen=True)
class AudioInfo:
    """What a sound file's header says. format : libsndfile's name for it ("WAV", "FLAC", ...)."""

    frames: int
    rate: int
    channels: int
    duration_s: float
    format: str


@dataclass(frozen=True, eq=False)
class Audio:
    """Decoded sound. samples : (N, C) float32 in [-1, 1]; rate : frames a second; path : where it came from."""

    samples: np.ndarray
    rate: int
    path: Path

    @property
    def frames(self) -> int:
        return int(self.samples.shape[0])

    @property
    def channels(self) -> int:
        return int(self.samples.shape[1])

    @property
    def duration_s(self) -> float:
        return self.frames / self.rate

    def mono(self) -> np.ndarray:
        """(N,) float32: the channels averaged (a voice is the same on both sides of a stereo file)."""
        return self.samples.mean(axis=1, dtype=np.float32)


#: libsndfile's header dump of a WAV / AIFF cut short: ``data : 16000 (should be 7978)``.
_TRUNCATED = re.compile(r"^\s*(data|SSND)\s*:\s*(\d+)\s*\(should be (\d+)\)", re.MULTILINE)


def _fail(where: str, path: Path, problem: str) -> ConfigError:
    head = f"{where}: " if where else ""
    return ConfigError([f"{head}{path}: {problem}"])


def _check_path(path: Path, where: str) -> None:
    if not path.exists():
        raise _fail(where, path, "no such file")
    if path.is_dir():
        raise _fail(where, path, "is a folder, not a sound file")
    if path.stat().st_size == 0:
        raise _fail(where, path, "is empty (0 bytes), not a sound file")


def _reason(exc: Exception) -> str:
    """libsndfile's own words, without soundfile's "Error opening '...':" preamble (the line names the path)."""
    text = str(getattr(exc, "error_string", "") or exc).strip()
    return text.rstrip(".").replace("\n", " ")


def _open_problem(exc: Exception) -> str:
    reason = _reason(exc)
    if "unknown format" in reason.lower() or "not recognised" in reason.lower():
        return (f"not a sound file soundfile can read ({reason}); give WAV, FLAC, OGG or AIFF")
    return f"cannot be read: {reason}"


def audio_info(path, where: str = "") -> AudioInfo:
    """The header of the sound file at `path`, without decoding it; `ConfigError` where it cannot be used."""
    import soundfile

    path = Path(path)
    _check_path(path, where)
    try:
        info = soundfile.info(str(path))
    except (RuntimeError, OSError, TypeError, ValueError) as exc:  # LibsndfileError is a RuntimeError
        raise _fail(where, path, _open_problem(exc)) from None
    if info.frames <= 0 or info.samplerate <= 0 or info.channels <= 0:  # an OGG cut short reads as 0 frames
        raise _fail(where, path, "holds no samples (an empty recording, or a file cut short)")
    short = _TRUNCATED.search(info.extra_info or "")
    if short:  # libsndfile plays what is there and says so only in its header dump
        raise _fail(where, path, f"is truncated: its {short[1]} chunk promises {short[2]} bytes, the file "
                                 f"holds {short[3]}")
    return AudioInfo(frames=int(info.frames), rate=int(info.samplerate), channels=int(info.channels),
                     duration_s=info.frames / info.samplerate, format=str(info.format))


def read_audio(path, where: str = "") -> Audio:
    """Every sample of the sound file at `path`, (N, C) float32 in [-1, 1]; `ConfigError` where it cannot be used.

    A file that holds fewer samples than its header promises (cut off in a copy) is refused: played, it would
    end early and leave the motion talking to silence.
    """
    import soundfile

    path = Path(path)
    info = audio_info(path, where)
    try:
        samples, rate = soundfile.read(str(path), dtype="float32", always_2d=True)
    except (RuntimeError, OSError, TypeError, ValueError) as exc:
        raise _fail(where, path, _open_problem(exc)) from None
    if samples.shape[0] == 0:
        raise _fail(where, path, "holds no samples")
    if samples.shape[0] < info.frames:
        raise _fail(where, path, f"is truncated: the header promises {info.frames} frames, the file holds "
                                 f"{samples.shape[0]}")
    if not np.isfinite(samples).all():
        raise _fail(where, path, "holds samples that are not numbers (NaN or infinite)")
    # Float files may hold samples past full scale; a DAC clips them anyway, and the envelope must not see more.
    np.clip(samples, -1.0, 1.0, out=samples)
    samples.flags.writeable = False
    return Audio(samples=samples, rate=int(rate), path=path)
