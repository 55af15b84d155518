"""Decoding: every format the issue names gives back the samples soundfile's writer was handed, and every bad
file is one line naming the show field and the problem (issue 13, "The show's soundtrack")."""

import numpy as np
import pytest
import soundfile

from controller.audio.decode import audio_info, read_audio
from kinematics import ConfigError

RATES = (8000, 22050, 44100, 48000, 96000)
#: (format, subtype, suffix, worst error against the float original): one step of the format's quantiser.
LOSSLESS = [
    ("WAV", "PCM_U8", "wav", 1 / 128),
    ("WAV", "PCM_16", "wav", 1 / 2**15),
    ("WAV", "PCM_24", "wav", 1 / 2**23),
    ("WAV", "PCM_32", "wav", 1 / 2**31 + 1e-7),  # read as float32: its own rounding, ~6e-8 near 0.5
    ("WAV", "FLOAT", "wav", 1e-7),
    ("WAV", "DOUBLE", "wav", 1e-7),
    ("FLAC", "PCM_16", "flac", 1 / 2**15),
    ("FLAC", "PCM_24", "flac", 1 / 2**23),
    ("AIFF", "PCM_16", "aiff", 1 / 2**15),
    ("AIFF", "PCM_24", "aiff", 1 / 2**23),
    ("AIFF", "FLOAT", "aiff", 1e-7),
]


def tones(rate: int, channels: int, seconds: float = 0.25) -> np.ndarray:
    """(N, C) float64: a different tone on each channel, well inside full scale."""
    t = np.arange(int(rate * seconds)) / rate
    waves = [0.5 * np.sin(2 * np.pi * 440 * t), 0.3 * np.sin(2 * np.pi * 660 * t + 1.0)]
    return np.stack(waves[:channels], axis=1)


@pytest.mark.parametrize("fmt,subtype,suffix,tol", LOSSLESS, ids=[f"{f}-{s}" for f, s, _, _ in LOSSLESS])
@pytest.mark.parametrize("channels", (1, 2))
def test_lossless_formats_decode_to_the_written_samples(tmp_path, fmt, subtype, suffix, tol, channels):
    for rate in RATES:
        x = tones(rate, channels)
        path = tmp_path / f"x{rate}.{suffix}"
        soundfile.write(path, x, rate, format=fmt, subtype=subtype)
        audio = read_audio(path)
        assert (audio.rate, audio.channels, audio.frames) == (rate, channels, len(x))
        assert audio.samples.dtype == np.float32
        np.testing.assert_allclose(audio.samples, x, rtol=0, atol=tol)
        info = audio_info(path)
        assert (info.rate, info.channels, info.frames) == (rate, channels, len(x))
        assert info.duration_s == pytest.approx(len(x) / rate)


@pytest.mark.parametrize("channels", (1, 2))
def test_ogg_vorbis_decodes_close_to_the_written_samples(tmp_path, channels):
    # Vorbis is lossy: the same length and rate, and a waveform that correlates with the original.
    for rate in (22050, 44100, 48000):
        x = tones(rate, channels, seconds=0.5)
        path = tmp_path / f"x{rate}.ogg"
        soundfile.write(path, x, rate, format="OGG", subtype="VORBIS")
        audio = read_audio(path)
        assert (audio.rate, audio.channels, audio.frames) == (rate, channels, len(x))
        for c in range(channels):
            got, want = audio.samples[:, c].astype(float), x[:, c]
            assert np.corrcoef(got, want)[0, 1] > 0.999
            assert np.sqrt(np.mean((got - want) ** 2)) < 0.01 * np.sqrt(np.mean(want**2)) + 2e-3


def test_float_samples_past_full_scale_are_clipped(tmp_path):
    path = tmp_path / "hot.wav"
    soundfile.write(path, np.array([[0.5], [1.5], [-2.0]]), 8000, subtype="FLOAT")
    np.testing.assert_allclose(read_audio(path).samples[:, 0], [0.5, 1.0, -1.0])


def test_mono_averages_the_channels(tmp_path):
    path = tmp_path / "st.wav"
    soundfile.write(path, np.array([[0.5, 0.25], [-0.5, 0.0]]), 8000, subtype="FLOAT")
    np.testing.assert_allclose(read_audio(path).mono(), [0.375, -0.25])


def _cut(tmp_path, name, x, rate, **kw):
    full = tmp_path / f"full-{name}"
    soundfile.write(full, x, rate, **kw)
    data = full.read_bytes()
    (tmp_path / name).write_bytes(data[: len(data) // 2])
    return tmp_path / name


def bad_files(tmp_path):
    """name -> (path, words the one line must hold)."""
    rng = np.random.default_rng(13)
    noise = rng.uniform(-0.5, 0.5, (48000, 1))
    (tmp_path / "text.wav").write_text("not a sound file at all, just words\n" * 20)
    (tmp_path / "empty.wav").write_bytes(b"")
    soundfile.write(tmp_path / "zero.wav", np.zeros((0, 1)), 48000)
    (tmp_path / "folder.wav").mkdir()
    (tmp_path / "song.mp4").write_bytes(b"\x00\x00\x00\x18ftypmp42" + bytes(400))
    return {
        "missing": (tmp_path / "nope.wav", "no such file"),
        "text": (tmp_path / "text.wav", "not a sound file"),
        "empty": (tmp_path / "empty.wav", "empty"),
        "zero samples": (tmp_path / "zero.wav", "no samples"),
        "folder": (tmp_path / "folder.wav", "folder"),
        "unknown format": (tmp_path / "song.mp4", "not a sound file"),
        "truncated wav": (_cut(tmp_path, "cut.wav", noise, 48000, subtype="PCM_16"), "truncated"),
        "truncated aiff": (_cut(tmp_path, "cut.aiff", noise, 48000, format="AIFF"), "truncated"),
        "truncated flac": (_cut(tmp_path, "cut.flac", noise, 48000), "cannot be read"),
        "truncated ogg": (_cut(tmp_path, "cut.ogg", noise, 48000), "no samples"),
    }


def test_bad_files_are_one_line_naming_the_field_and_the_problem(tmp_path):
    for name, (path, words) in bad_files(tmp_path).items():
        with pytest.raises(ConfigError) as err:
            read_audio(path, "s.yaml: audio.file")
        (line,) = err.value.problems
        assert "\n" not in line, name
        assert line.startswith(f"s.yaml: audio.file: {path}: "), (name, line)
        assert words in line, (name, line)
