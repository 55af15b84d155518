"""Make `line.wav`: a short voice-like line ("hello there, I am a talking head") synthesised in code.

No recording and nothing downloaded: a glottal pulse train on a falling-rising pitch contour, shaped by the
formants of each syllable's vowel (a cascade of two-pole resonators, Klatt 1980), with breath noise for the
"h", a hiss for the "s"/"t" and a short closure between syllables, so the jaw has syllables and gaps to follow.
16 kHz, 16-bit mono, about 3 s (under 100 kB). Run it again to remake the file exactly (seeded):

    .venv/bin/python configs/audio/make_line.py            # writes configs/audio/line.wav
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np

SR = 16000
#: Vowel formants (F1, F2, F3) Hz, after Peterson & Barney (1952), an adult male.
VOWELS = {"a": (730, 1090, 2440), "e": (530, 1840, 2480), "i": (270, 2290, 3010), "o": (570, 840, 2410),
          "u": (300, 870, 2240), "@": (500, 1500, 2500)}
#: The line: onset s, duration s, vowel, pitch at start and end Hz, leading consonant (h: breath, s: hiss, -: none).
SYLLABLES = [
    (0.30, 0.16, "e", 140, 150, "h"),   # hel-
    (0.48, 0.28, "o", 155, 120, "-"),   # -lo
    (0.95, 0.14, "e", 150, 145, "-"),   # there
    (1.30, 0.24, "a", 160, 150, "-"),   # I
    (1.58, 0.12, "a", 145, 140, "-"),   # am
    (1.74, 0.10, "@", 140, 135, "-"),   # a
    (1.96, 0.20, "o", 150, 140, "t"),   # tal-
    (2.20, 0.14, "i", 140, 130, "-"),   # -king
    (2.52, 0.34, "e", 135, 105, "h"),   # head
]


def _resonate(x: np.ndarray, freq: float, bandwidth: float) -> np.ndarray:
    """One formant: a two-pole resonator at `freq` with `bandwidth` Hz, unit gain at 0 Hz (Klatt's form)."""
    from scipy.signal import lfilter

    r = np.exp(-np.pi * bandwidth / SR)
    c, b = -r * r, 2 * r * np.cos(2 * np.pi * freq / SR)
    return lfilter([1.0 - b - c], [1.0, -b, -c], x)


def _voiced(n: int, f0_start: float, f0_end: float) -> np.ndarray:
    """A glottal source: one pulse a pitch period, softened to the -12 dB/octave of a real larynx."""
    from scipy.signal import lfilter

    f0 = np.linspace(f0_start, f0_end, n)
    phase = np.cumsum(f0 / SR)
    pulses = np.diff(np.floor(phase), prepend=0.0)
    return lfilter([1.0], [1.0, -1.9, 0.9025], pulses)  # a double pole at 0.95: the spectral tilt


def _envelope(n: int, attack_s: float = 0.03, release_s: float = 0.06) -> np.ndarray:
    a, r = min(int(attack_s * SR), n // 2), min(int(release_s * SR), n // 2)
    env = np.ones(n)
    env[:a] = np.sin(np.linspace(0, np.pi / 2, a)) ** 2
    env[n - r:] = np.cos(np.linspace(0, np.pi / 2, r)) ** 2
    return env


def _consonant(kind: str, rng) -> np.ndarray:
    from scipy.signal import butter, sosfilt

    n = int((0.07 if kind == "h" else 0.05) * SR)
    noise = rng.standard_normal(n)
    band = (400, 3000) if kind == "h" else (3500, 7000)
    out = sosfilt(butter(2, band, btype="bandpass", fs=SR, output="sos"), noise)
    return out * _envelope(n, 0.02, 0.02) * (0.05 if kind == "h" else 0.08)


def make_line(seed: int = 13) -> np.ndarray:
    """The line, (N,) float32 mono in [-1, 1] at `SR`, peaking at -3 dBFS."""
    rng = np.random.default_rng(seed)
    y = np.zeros(int(3.1 * SR))
    for onset, duration, vowel, f_start, f_end, consonant in SYLLABLES:
        n = int(duration * SR)
        sound = _voiced(n, f_start, f_end)
        for formant, bandwidth in zip(VOWELS[vowel], (90, 110, 170)):
            sound = _resonate(sound, formant, bandwidth)
        sound *= _envelope(n) / np.abs(sound).max()
        start = int(onset * SR)
        y[start:start + n] += sound
        if consonant != "-":
            hiss = _consonant(consonant, rng)
            y[max(start - hiss.size, 0):start] += hiss[-min(start, hiss.size):]
    y += 1e-4 * rng.standard_normal(y.size)  # a quiet room, far below the gate
    return (0.7 * y / np.abs(y).max()).astype(np.float32)


def main(argv: list[str]) -> int:
    import soundfile

    out = Path(argv[0]) if argv else Path(__file__).with_name("line.wav")
    soundfile.write(out, make_line(), SR, subtype="PCM_16")
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
