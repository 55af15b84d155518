"""`puppetrig jaw`: a jaw track from ten minutes of 48 kHz voice (goal: 1 s on 2 cores), and its stages."""

from __future__ import annotations

from pathlib import Path

from kinematics import load_rig

from controller.audio.envelope import rms_db, voice_band
from controller.audio.jaw import JawOptions, jaw_from_voice, joint_limits

from tests.controller.audio.synth_voice import speech_like

from .timing import fmt, median_seconds

HEAD = Path(__file__).resolve().parents[2] / "configs" / "rigs" / "head.yaml"
SR = 48000
MINUTES = 10


def run() -> list[tuple[str, str]]:
    rig = load_rig(HEAD)
    limits = joint_limits(rig.joints[rig.joint_index("jaw")], rig.dt)
    y, onsets, _ = speech_like(MINUTES * 60.0, sr=SR)
    options = JawOptions()
    jaw_from_voice(y[: SR * 5], SR, limits, options, 0.023)  # numba's compile (cached on disk) is not the bench
    track = jaw_from_voice(y, SR, limits, options, 0.023)
    t_all = median_seconds(lambda: jaw_from_voice(y, SR, limits, options, 0.023), repeat=5, warmup=1)
    t_band = median_seconds(lambda: voice_band(y, SR), repeat=5, warmup=1)
    banded = voice_band(y, SR)
    t_rms = median_seconds(lambda: rms_db(banded, SR // 100), repeat=5, warmup=1)
    return [
        (f"jaw track from {MINUTES} min of {SR // 1000} kHz voice ({onsets.size} syllables), goal <= 1 s",
         f"{fmt(t_all)}  ({track.key_t.size} keys)"),
        ("  of which: voice band-pass", fmt(t_band)),
        ("  of which: RMS level on 10 ms hops", fmt(t_rms)),
    ]
