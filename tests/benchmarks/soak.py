"""Soak: an hour of a looping show through `puppetrig play`, as a user runs it, for the README's reliability figures.

    python -m tests.benchmarks.soak --backend sim   # --fast: an hour of show time in well under a minute
    python -m tests.benchmarks.soak --backend mock  # real time: an hour on the wall clock

Not part of `make bench` (the mock soak takes the hour it measures). It reports:
- show-clock drift: wall time from the first logged tick to the process's exit, against the ticks the player
  counted (written + skipped) times the control period; the player schedules each tick at t0 + i * dt, so a
  clock that drifts shows here, while a late or skipped tick does not move the schedule;
- memory: the resident set of the player and its children (the mock's emulator) at the first tick, at the
  end, and the largest seen, sampled every few seconds;
- safety: every logged goal checked with `controller.safety.check_commands` against the rig's limits.
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
EXE = Path(sys.executable).with_name("puppetrig")
SUMMARY = re.compile(r"(\d+) ticks \((\d+) soft start\), (\d+) late, (\d+) skipped")


def _tree_rss_kib(pid: int) -> int:
    """Resident set of `pid` and its descendants (the mock's emulator process), KiB."""
    total, todo = 0, [pid]
    while todo:
        p = todo.pop()
        try:
            status = Path(f"/proc/{p}/status").read_text()
            total += int(re.search(r"VmRSS:\s+(\d+)", status).group(1))
            for task in Path(f"/proc/{p}/task").iterdir():
                children = (task / "children").read_text().split()
                todo += [int(c) for c in children]
        except (OSError, AttributeError):
            continue
    return total


def _rows_logged(path: Path) -> int:
    try:
        with open(path, "rb") as f:
            return sum(1 for _ in f) - 1
    except OSError:
        return 0


def soak(show: Path, backend: str, hours: float, sample_s: float = 5.0) -> dict:
    from controller.show import load_show

    loaded = load_show(show)
    loops = max(1, math.ceil(hours * 3600.0 / loaded.duration))
    log = Path(tempfile.mkdtemp(prefix="soak-")) / "soak.csv"
    argv = [str(EXE), "play", str(show), "--backend", backend, "--loops", str(loops), "--log", str(log), "--quiet"]
    if backend == "sim":
        argv.append("--fast")
    proc = subprocess.Popen(argv, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    while _rows_logged(log) < 1 and proc.poll() is None:
        time.sleep(0.005)  # polling for the first tick, not synchronisation: the log decides
    t_first = time.monotonic()
    rss_start = rss_max = _tree_rss_kib(proc.pid)
    rss_end = rss_start
    while proc.poll() is None:
        try:
            proc.wait(timeout=sample_s)
        except subprocess.TimeoutExpired:
            rss_end = _tree_rss_kib(proc.pid)
            rss_max = max(rss_max, rss_end)
    t_exit = time.monotonic()
    out = proc.stdout.read()
    return {"show": loaded, "fast": backend == "sim", "loops": loops, "log": log, "out": out, "rc": proc.returncode,
            "wall_s": t_exit - t_first, "rss_kib": (rss_start, rss_end, rss_max)}


def _check_log(result: dict) -> tuple[int, list[str]]:
    from controller.safety import check_commands, limits_of

    rig = result["show"].rig
    with open(result["log"], newline="") as f:
        reader = csv.reader(f)
        header = next(reader)
        goal_cols = [i for i, name in enumerate(header) if name.endswith(".goal_deg")]
        goals = np.radians(np.array([[float(row[i]) for i in goal_cols] for row in reader]))
    # The log holds degrees to 6 decimals: +-5e-7 deg is up to 4 * 8.7e-9 rad / dt^2 = 3.5e-4 rad/s^2 of
    # acceleration at 100 Hz, ~2e-5 of a typical limit; 1e-4 relative is that rounding, not a real overshoot.
    problems = check_commands(goals[1:], limits_of(rig), rig.dt, goals[0], tol=1e-4, names=rig.joint_names)
    return len(goals), problems


def report(result: dict) -> list[tuple[str, str]]:
    show = result["show"]
    rig = show.rig
    n_rows, problems = _check_log(result)
    m = SUMMARY.search(result["out"])
    ticks, soft, late, skipped = (int(g) for g in m.groups()) if m else (n_rows, 0, 0, 0)
    counted_s = (ticks + skipped) * rig.dt
    start, end, peak = (kib / 1024 for kib in result["rss_kib"])
    return [
        ("show", f"{show.name} on {rig.name}, {result['loops']} loops = {result['loops'] * show.duration / 3600:.2f} h "
                 f"of show time"),
        ("exit status", str(result["rc"])),
        ("ticks written / soft start / late / skipped", f"{ticks} / {soft} / {late} / {skipped}"),
        ("wall time first tick -> exit", f"{result['wall_s']:.2f} s"),
        ("ticks counted x control period", f"{counted_s:.2f} s"),
        ("drift (wall - counted, exit included)", "n/a: --fast runs on the simulated clock" if result["fast"]
         else f"{result['wall_s'] - counted_s:+.3f} s"),
        ("RSS at first tick / end / peak (player + emulator)", f"{start:.0f} / {end:.0f} / {peak:.0f} MiB"),
        ("goals logged, checked against the rig's limits", str(n_rows)),
        ("commands outside limits", "0" if not problems else "; ".join(problems)),
    ]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--backend", choices=("sim", "mock"), default="sim")
    parser.add_argument("--hours", type=float, default=1.0)
    parser.add_argument("--show", default=str(ROOT / "configs" / "shows" / "bow.yaml"))
    args = parser.parse_args(argv)
    result = soak(Path(args.show), args.backend, args.hours)
    print(f"## soak, {args.backend}")
    for label, value in report(result):
        print(f"  {label:<55} {value}", flush=True)
    os.remove(result["log"])
    return 0 if result["rc"] == 0 else 1


if __name__ == "__main__":
    sys.exit(main())
