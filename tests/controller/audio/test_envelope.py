"""The voice envelope: levels against hand-worked values, the band against the filter's own response."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.audio.envelope import SILENCE_DB, band_delay_s, hop_times, rms_db, voice_band


def test_rms_db_of_known_signals():
    sr, hop = 48000, 480
    t = np.arange(sr) / sr
    sine = np.sin(2 * np.pi * 1000.0 * t)  # 10 whole cycles a hop
    assert rms_db(sine, hop) == pytest.approx(np.full(100, 20 * math.log10(1 / math.sqrt(2))), abs=1e-9)
    assert rms_db(np.full(1000, 0.5), 100) == pytest.approx(np.full(10, 20 * math.log10(0.5)))
    assert np.all(rms_db(np.zeros(1000), 100) == SILENCE_DB)


def test_a_last_partial_hop_counts_over_its_own_samples():
    y = np.r_[np.zeros(100), np.full(30, 0.1)]
    level = rms_db(y, 100)
    assert level.shape == (2,)
    assert level[1] == pytest.approx(-20.0)
    assert hop_times(2, 100, 1000) == pytest.approx([0.05, 0.15])


@pytest.mark.parametrize("freq, low, high", [(50.0, -np.inf, -20.0), (1000.0, -1.0, 0.5), (9000.0, -np.inf, -20.0)])
def test_the_voice_band_passes_formants_and_stops_hum_and_hiss(freq, low, high):
    sr = 48000
    t = np.arange(2 * sr) / sr
    out = voice_band(np.sin(2 * np.pi * freq * t).astype(np.float32), sr)[sr:]  # past the filter's ringing
    gain_db = 20 * math.log10(np.sqrt(np.mean(out.astype(np.float64) ** 2)) * math.sqrt(2))
    assert low <= gain_db <= high


def test_band_delay_is_the_phase_slope_at_the_band_centre():
    from scipy.signal import freqz_sos

    from controller.audio.envelope import voice_sos

    sr = 16000
    centre = math.sqrt(250.0 * 3000.0)
    f = np.array([centre - 1.0, centre + 1.0])
    _, h = freqz_sos(voice_sos(sr), worN=f, fs=sr)
    phase = np.unwrap(np.angle(h))
    delay = -(phase[1] - phase[0]) / (2 * np.pi * (f[1] - f[0]))
    assert band_delay_s(sr) == pytest.approx(delay, rel=1e-3)
    assert 0 < band_delay_s(sr) < 0.002


def test_bad_shapes_are_refused():
    with pytest.raises(ValueError, match=r"expected \(N,\)"):
        voice_band(np.zeros((10, 2)), 16000)
    with pytest.raises(ValueError, match="hop_length"):
        rms_db(np.zeros(10), 0)
