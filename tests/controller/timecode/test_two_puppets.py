"""The issue's test, short: two `puppetrig play` processes (arm3 and head, each on its own virtual bus: the mock
backend) chase one OSC master on loopback that jitters and drops messages; their show times line up with the
master's and each other's within one control tick, and both stop cleanly when it falls silent. The 5-minute run
is `make bench` (tests/benchmarks/bench_timecode.py)."""

from __future__ import annotations

import numpy as np
import pytest

from controller.player import EXIT_MASTER_STOPPED
from controller.safety import check_commands, limits_of
from controller.show import load_show
from tests.controller.timecode.two_puppets import (
    PUPPETS,
    line_up,
    run_two_puppets,
    stopped_after,
)

SHOW_S = 4.0  # of the master; the 5-minute run is tests/benchmarks/soak_timecode.py
FREEWHEEL_S = 1.0


@pytest.mark.slow
def test_two_puppets_on_one_osc_master_line_up_and_stop_with_it(tmp_path):
    run = run_two_puppets(tmp_path, SHOW_S, backend="mock", jitter_s=0.003, drop=0.1, freewheel_s=FREEWHEEL_S)
    assert run.dropped > 0 and run.sent > 0
    for name, code in run.codes.items():
        assert code == EXIT_MASTER_STOPPED, run.stderr[name]
        assert "the master stopped" in run.stderr[name]
    figures = line_up(run, dt=0.01)
    for name, _ in PUPPETS:
        assert figures[f"max_err_{name}"] <= 0.01, figures    # each within a tick of the master, every tick
        assert figures[f"locked_s_{name}"] > SHOW_S - 2.0, figures
    assert figures["max_apart"] <= 0.01, figures               # and of each other at the same instants
    for name, after in stopped_after(run).items():            # freewheeled, then braked and held
        assert FREEWHEEL_S - 0.02 <= after <= FREEWHEEL_S + 3.0, (name, after)
    for name, show_path in PUPPETS:                           # every goal through the limiter: the move to the
        rig = load_show(show_path).rig                        # master at the lock too, never a teleport
        log = run.logs[name]
        goals = np.radians(np.stack([log[f"{j}.goal_deg"] for j in rig.joint_names], axis=1))
        assert check_commands(goals[1:], limits_of(rig), rig.dt, goals[0], tol=1e-4) == [], name
