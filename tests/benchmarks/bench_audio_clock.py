"""Motion-to-audio offset at the end of a 10-minute show played on the audio-locked clock, on a sound device whose
crystal runs 0.1 % fast or slow, with one 50 ms stall and jittered callback blocks (issue 13; goal: within one
control tick, 10 ms at 100 Hz). All on simulated host time (`tests.controller.audio.fake_device`), so the
figures are the clock's, not this machine's load. The system clock's offset is given beside it: what the same
show would drift by without the lock. Medians over `SEEDS` runs each."""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from tests.controller.audio.fake_device import play_locked, show_of_length

SHOW_S = 600.0
SEEDS = (1, 2, 3)
ARM3 = Path(__file__).resolve().parents[2] / "configs" / "rigs" / "arm3.yaml"


def run() -> list[tuple[str, str]]:
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        show = show_of_length(Path(folder), SHOW_S, ARM3)
        for error in (+0.001, -0.001):
            ends, worst, drift, cpu = [], [], [], []
            for seed in SEEDS:
                start = time.perf_counter()
                _, offsets, _, device = play_locked(show, error=error, stall_at=SHOW_S / 3, seed=seed)
                cpu.append(time.perf_counter() - start)
                ends.append(abs(offsets[-1]))
                worst.append(np.abs(offsets).max())
                host_end = device.last_callback_s
                drift.append(abs(device.played(host_end) / device.rate - host_end))
            tick = 0.01
            rows += [
                (f"device {error:+.1%}: offset at the end of 10 min (goal <= 1 tick)",
                 f"{statistics.median(ends) * 1e3:.3f} ms ({statistics.median(ends) / tick:.2f} tick)"),
                (f"device {error:+.1%}: worst offset over the show",
                 f"{statistics.median(worst) * 1e3:.2f} ms ({statistics.median(worst) / tick:.2f} tick)"),
                (f"device {error:+.1%}: system clock's offset at the end (no lock)",
                 f"{statistics.median(drift) * 1e3:.0f} ms"),
                (f"device {error:+.1%}: CPU time to simulate the 10-minute show", f"{statistics.median(cpu):.2f} s"),
            ]
    return rows
