"""Synthetic voices with known syllables, for the jaw's tests and benchmark (numpy and scipy only).

A syllable is a burst of noise band-limited to 300 .. 2500 Hz (a 4th-order Butterworth, run forward and back with
`scipy.signal.sosfiltfilt`, so the burst starts where it is placed, not a filter's delay later), at a peak of
`level` and with 2 ms raised-cosine edges (a click-free start that is still an onset within a hop).
"""

from __future__ import annotations

import numpy as np

SYLLABLE_BAND_HZ = (300.0, 2500.0)
EDGE_S = 0.002


def syllables(onsets_s, durations_s, total_s: float, sr: int = 16000, level: float = 0.3,
              seed: int = 0, band_hz=SYLLABLE_BAND_HZ) -> np.ndarray:
    """(N,) float32 mono: silence with a burst of noise in `band_hz` at each onset (s) lasting its duration (s)."""
    from scipy.signal import butter, sosfiltfilt

    rng = np.random.default_rng(seed)
    sos = butter(4, band_hz, btype="bandpass", fs=sr, output="sos")
    y = np.zeros(int(round(total_s * sr)), dtype=np.float64)
    edge = int(EDGE_S * sr)
    ramp = 0.5 - 0.5 * np.cos(np.linspace(0.0, np.pi, edge))
    for onset, duration in zip(onsets_s, durations_s):
        n = int(round(duration * sr))
        burst = sosfiltfilt(sos, rng.standard_normal(n + 2 * sr // 10))[sr // 10: sr // 10 + n]
        burst *= level / np.abs(burst).max()
        burst[:edge] *= ramp
        burst[-edge:] *= ramp[::-1]
        start = int(round(onset * sr))
        y[start:start + n] += burst
    return y.astype(np.float32)


def speech_like(total_s: float, sr: int = 48000, seed: int = 1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A long line for the benchmark: syllables of 80 .. 300 ms with gaps of 40 .. 400 ms.
    Returns ``y (N,)`` float32, onsets (S,) s and durations (S,) s."""
    rng = np.random.default_rng(seed)
    count = int(total_s / 0.2) + 2
    durations = rng.uniform(0.08, 0.3, count)
    gaps = rng.uniform(0.04, 0.4, count)
    onsets = 0.2 + np.cumsum(np.r_[0.0, (durations + gaps)[:-1]])
    keep = onsets + durations < total_s - 0.1
    onsets, durations = onsets[keep], durations[keep]
    return syllables(onsets, durations, total_s, sr=sr, seed=seed), onsets, durations
