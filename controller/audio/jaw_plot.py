"""`puppetrig jaw --plot`: the waveform, the voice band's level and the jaw's angle against show time.

Three panels sharing the time axis: the sound (each hop's min and max, so ten minutes draw as fast as three
seconds), the level in dBFS with the gate and the full level, and the jaw: the led target, the followed curve
and the keys. matplotlib (Agg) is imported here, in the function; the file is written atomically.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from kinematics.files import atomic_path


def _hop_extremes(y: np.ndarray, hop: int) -> tuple[np.ndarray, np.ndarray]:
    n = y.size // hop
    frames = y[:n * hop].reshape(n, hop)
    return frames.min(axis=1), frames.max(axis=1)


def plot_jaw(path: str | Path, track, y, sr: int, offset_s: float, threshold_db: float, title: str,
             band_hz: tuple[float, float] = (250.0, 3000.0)) -> None:
    """Draw `track` (a `controller.audio.jaw.JawTrack`) over the mono sound ``y (N,)`` at `sr` into `path`;
    `band_hz` names the band whose level is drawn."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hop = max(1, round(sr * (track.hop_t[1] - track.hop_t[0])) if track.hop_t.size > 1 else sr // 100)
    low, high = _hop_extremes(np.asarray(y), hop)
    t_wave = offset_s + (np.arange(low.size) + 0.5) * hop / sr
    fig, (ax_wave, ax_level, ax_jaw) = plt.subplots(3, 1, sharex=True, figsize=(12, 7),
                                                    gridspec_kw={"height_ratios": [1, 1, 1.4]})
    try:
        ax_wave.fill_between(t_wave, low, high, color="0.35", linewidth=0)
        ax_wave.set_ylabel("sound")
        ax_wave.set_ylim(-1, 1)
        ax_level.plot(track.hop_t, track.level_db, color="tab:blue", linewidth=0.8,
                      label=f"level, {band_hz[0]:g} .. {band_hz[1]:g} Hz")
        ax_level.axhline(threshold_db, color="tab:red", linestyle="--", linewidth=0.8, label="gate")
        ax_level.axhline(track.full_db, color="tab:green", linestyle=":", linewidth=0.8, label="full level")
        ax_level.set_ylim(max(threshold_db - 30, -120), 0)
        ax_level.set_ylabel("dBFS")
        ax_level.legend(loc="upper right", fontsize="small")
        ax_jaw.plot(track.t, track.target_deg, color="0.6", linewidth=0.8, label="from the voice (led)")
        ax_jaw.plot(track.t, track.angle_deg, color="tab:orange", linewidth=1.2, label="within the joint's limits")
        ax_jaw.plot(track.key_t, track.key_deg, "k.", markersize=2, label=f"keys ({track.key_t.size})")
        ax_jaw.set_ylabel("angle, deg")
        ax_jaw.set_xlabel("show time, s")
        ax_jaw.legend(loc="upper right", fontsize="small")
        fig.suptitle(title)
        fig.tight_layout()
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100)
    finally:
        plt.close(fig)
