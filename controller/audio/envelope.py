"""A voice's loudness on short hops: band-pass to the voice band, then the RMS level of each hop, in dB.

Data form (as librosa writes its features: arrays in, arrays out, the rate and hop named and passed in)
-----------------------------------------------------------------------------------------------------
- ``y (N,) float32``: mono samples in [-1, 1] at ``sr`` samples a second.
- :func:`voice_band` returns ``(N,) float32``, ``y`` through a Butterworth band-pass (second-order
  sections, run forward once: a causal filter, so it is one linear pass; its group delay in the pass band,
  :func:`band_delay_s`, is a fraction of a millisecond and is taken off the hop times by the caller).
- :func:`rms_db` returns ``(F,) float64``, the RMS level of each hop of ``hop_length`` samples in dB
  relative to full scale (a full-scale sine is -3 dB), frame ``f`` covering samples
  ``[f * hop_length, (f + 1) * hop_length)``; :func:`hop_times` gives each hop's centre in seconds.

Why this band: the jaw follows syllables, whose energy is the voiced sound's first formants (a few hundred
hertz to about 3 kHz); below it sits rumble, breath pops and mains hum, above it hiss and sibilants, which
are loud without opening the mouth much.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["BAND_TOP_OF_NYQUIST", "VOICE_BAND_HZ", "band_delay_s", "hop_times", "rms_db", "voice_band", "voice_sos"]

#: The band the jaw listens to, Hz (see the module docstring).
VOICE_BAND_HZ = (250.0, 3000.0)
#: Order of the Butterworth prototype (the band-pass is twice that); 2 keeps the filter short (a causal
#: pass of a few milliseconds' ringing) and one pass over ten minutes of 48 kHz sound about 0.2 s.
BAND_ORDER = 2
#: A band's top edge is kept below this fraction of the sample rate (under Nyquist, where the filter is sound).
BAND_TOP_OF_NYQUIST = 0.45
#: The floor of the dB scale: digital silence reads this rather than minus infinity.
SILENCE_DB = -120.0


def voice_sos(sr: int, band_hz: tuple[float, float] = VOICE_BAND_HZ) -> np.ndarray:
    """Second-order sections (S, 6) float64 of the voice band-pass at `sr` (the top edge kept below Nyquist)."""
    from scipy.signal import butter

    lo, hi = band_hz
    hi = min(hi, BAND_TOP_OF_NYQUIST * sr)
    if not 0 < lo < hi:
        raise ValueError(f"voice band {band_hz} Hz does not fit a sample rate of {sr} Hz")
    return butter(BAND_ORDER, [lo, hi], btype="bandpass", fs=sr, output="sos")


def band_delay_s(sr: int, band_hz: tuple[float, float] = VOICE_BAND_HZ) -> float:
    """The band-pass's group delay, seconds, at the geometric centre of the band (where a voice's energy is)."""
    from scipy.signal import group_delay, sos2tf

    lo, hi = band_hz
    centre = math.sqrt(lo * min(hi, BAND_TOP_OF_NYQUIST * sr))
    b, a = sos2tf(voice_sos(sr, band_hz))
    _, delay = group_delay((b, a), w=[centre], fs=sr)
    return float(delay[0]) / sr


def voice_band(y, sr: int, band_hz: tuple[float, float] = VOICE_BAND_HZ) -> np.ndarray:
    """``y (N,)`` band-passed to the voice band, (N,) float32 (causal: delayed by :func:`band_delay_s`)."""
    from scipy.signal import sosfilt

    y = np.asarray(y, dtype=np.float32)
    if y.ndim != 1:
        raise ValueError(f"y: expected (N,) mono samples, got shape {y.shape}")
    # float32 sections: half the time of float64 over millions of samples, and plenty for a level.
    return sosfilt(voice_sos(sr, band_hz).astype(np.float32), y)


def rms_db(y, hop_length: int) -> np.ndarray:
    """RMS level (F,) float64 in dBFS of each whole hop of ``hop_length`` samples of ``y (N,)``; a last,
    partial hop counts over the samples it has. F = ceil(N / hop_length)."""
    y = np.asarray(y)
    if y.ndim != 1:
        raise ValueError(f"y: expected (N,) samples, got shape {y.shape}")
    if hop_length < 1:
        raise ValueError(f"hop_length: {hop_length} must be 1 or more samples")
    n_whole = y.size // hop_length
    power = np.einsum("ij,ij->i", *(2 * [y[:n_whole * hop_length].reshape(n_whole, hop_length)]),
                      dtype=np.float64) / hop_length
    if y.size > n_whole * hop_length:
        tail = y[n_whole * hop_length:].astype(np.float64)
        power = np.append(power, np.mean(tail * tail))
    with np.errstate(divide="ignore"):
        return np.maximum(10.0 * np.log10(power), SILENCE_DB)


def hop_times(n_hops: int, hop_length: int, sr: int) -> np.ndarray:
    """The centre (F,) float64 of each hop, seconds from the first sample."""
    return (np.arange(n_hops) + 0.5) * (hop_length / sr)
