"""Soak: two puppets on one timecode for five minutes, the issue's test at full length, for the README's figures.

    python -m tests.benchmarks.soak_timecode                 # 5 minutes of master, mock backend (two virtual buses)
    python -m tests.benchmarks.soak_timecode --minutes 1 --backend sim

Two `puppetrig play` processes (arm3 / wave, head / glance, looped to outlast the master) chase one OSC master in
this process: /puppetrig/time at 50 Hz, each copy late by 0..3 ms, 10 % lost, then silence. Not part of
`make bench` (it takes the minutes it measures); the suite runs a 6-second version
(tests/controller/timecode/test_two_puppets.py). It reports, from the players' --log CSVs:
- each player's show time against the master's at every tick while the master ran (max, 99th percentile);
- the two players' show times at the same instants (max apart);
- late and skipped ticks (the machine's load: a skipped tick's goal is the show's further on, still limited);
- how long after the master's last message each player's last tick came (freewheel + brake), their exit codes;
- every goal checked with `controller.safety.check_commands` against its rig's limits.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from controller.safety import check_commands, limits_of
from controller.show import load_show
from tests.controller.timecode.two_puppets import (
    PUPPETS,
    line_up,
    run_two_puppets,
    stopped_after,
)


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=5.0)
    parser.add_argument("--backend", choices=("mock", "sim"), default="mock")
    parser.add_argument("--keep", metavar="DIR", help="leave the players' logs in DIR")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(args.keep or tmp)
        out.mkdir(parents=True, exist_ok=True)
        run = run_two_puppets(out, args.minutes * 60, backend=args.backend)
    figures = line_up(run, dt=0.01)
    print(f"master: {args.minutes:g} min, {run.sent} messages sent, {run.dropped} dropped; wall {run.wall_s:.0f} s")
    for name, show_path in PUPPETS:
        log, rig = run.logs[name], load_show(show_path).rig
        goals = np.radians(np.stack([log[f"{j}.goal_deg"] for j in rig.joint_names], axis=1))
        broken = check_commands(goals[1:], limits_of(rig), rig.dt, goals[0], tol=1e-4)
        steps = np.diff(log["t_s"][np.isfinite(log["t_s"])])
        print(f"{name}: exit {run.codes[name]}; show time vs master max {figures[f'max_err_{name}'] * 1e3:.2f} ms, "
              f"(at {figures[f'max_err_at_{name}']:.1f} s), p99 {figures[f'p99_err_{name}'] * 1e3:.2f} ms over {figures[f'locked_s_{name}']:.0f} s; "
              f"{int(log['late'].sum())} of {len(log['late'])} ticks late, {int((steps > 0.015).sum())} skips; "
              f"stopped {stopped_after(run)[name]:.2f} s after the master's last message; "
              f"limits {'kept' if not broken else 'BROKEN: ' + '; '.join(broken)}")
    print(f"the two players apart at the same instants: max {figures['max_apart'] * 1e3:.2f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
