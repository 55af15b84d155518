"""The player: what one tick costs (show sample + safety) on the hero rig, and how late real-time
ticks are at 100 Hz over 30 s on this machine."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from controller.backend import DryBackend
from controller.clock import MonotonicClock
from controller.safety import limits_of
from controller.player import BLOCK_TICKS, Player, PlayOptions
from controller.limiter import Limiter
from controller.show import load_show

from .timing import fmt, median_seconds

BOW = Path(__file__).resolve().parents[2] / "configs" / "shows" / "bow.yaml"
REALTIME_S = 30.0


def run() -> list[tuple[str, str]]:
    show = load_show(BOW)
    rig = show.rig
    limiter = Limiter(limits_of(rig), rig.dt, position=show.start_pose)
    ticks = np.arange(BLOCK_TICKS) * rig.dt
    targets = show.sample(ticks)
    t_block = median_seconds(lambda: show.sample(ticks), repeat=15)
    t_single = median_seconds(lambda: show.sample([1.0]), repeat=15, number=50)
    t_step = median_seconds(lambda: limiter.step(targets[17]), repeat=15, number=500)
    rows = [
        (f"show.sample, hero bow ({rig.n_joints} joints), per tick in blocks of {BLOCK_TICKS}",
         fmt(t_block / BLOCK_TICKS)),
        ("show.sample, hero bow, one tick alone", fmt(t_single)),
        ("safety Limiter.step, 24 joints", fmt(t_step)),
        ("per-tick cost as the player pays it (sample + safety)", fmt(t_block / BLOCK_TICKS + t_step)),
    ]
    return rows + _realtime(show)


def _realtime(show) -> list[tuple[str, str]]:
    """Play on the dry backend with the real clock for REALTIME_S seconds of ticks."""
    player = Player(show, DryBackend(show.rig), clock=MonotonicClock(),
                    options=PlayOptions(loops=int(np.ceil(REALTIME_S / show.duration)), end_s=REALTIME_S))
    report = player.run()
    late = np.array(report.lateness_s)
    return [(f"real-time lateness at 100 Hz over {REALTIME_S:g} s ({report.ticks} ticks): median",
             fmt(float(np.median(late)))),
            ("  p99", fmt(float(np.percentile(late, 99)))),
            ("  max", fmt(float(late.max()))),
            ("  late ticks (> 1/4 tick) / skipped", f"{report.late_ticks} / {report.skipped_ticks}")]
