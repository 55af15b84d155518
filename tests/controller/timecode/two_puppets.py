"""Two `puppetrig play` processes, two rigs on two virtual buses, chasing one OSC time master in this process.

Shared by the suite's short run (test_two_puppets.py) and the 5-minute soak (tests/benchmarks/bench_timecode.py).
The master sends ``/puppetrig/time`` at `rate_hz` on absolute deadlines, each message to each player late by a
random 0..`jitter_s` and a `drop` fraction lost, then falls silent; the players' ``--log`` CSVs (show time and goals
per tick, with the tick's ``clock_s`` on this machine's monotonic clock) are laid against the master's truth.
"""

from __future__ import annotations

import csv
import queue
import re
import socket
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[3]
PUPPETS = (("arm3", ROOT / "configs" / "shows" / "wave.yaml"), ("head", ROOT / "configs" / "shows" / "glance.yaml"))
LISTENING = re.compile(r"chasing OSC time on ([\d.]+):(\d+)")
START_DEADLINE_S = 60.0   # a loaded machine imports mujoco slowly; only a real fault misses these
STOP_DEADLINE_S = 30.0


def osc_time(t: float) -> bytes:
    """``/puppetrig/time t`` as OSC 1.0 bytes, built by hand: the address and the type tag padded to 4 bytes, then
    a big-endian float64 (type 'd': hours of timecode keep their microseconds)."""
    import struct

    return b"/puppetrig/time\0" + b",d\0\0" + struct.pack(">d", t)


@dataclass
class Puppet:
    name: str
    show: Path
    log: Path
    process: subprocess.Popen | None = None
    lines: queue.Queue = field(default_factory=queue.Queue)
    stderr: list[str] = field(default_factory=list)
    address: tuple[str, int] | None = None

    def read_stderr(self) -> None:
        for line in self.process.stdout:
            self.lines.put(line)
        self.lines.put(None)

    def wait_listening(self, deadline: float) -> None:
        while self.address is None:
            try:
                line = self.lines.get(timeout=max(deadline - time.monotonic(), 0.0))
            except queue.Empty:
                raise AssertionError(f"{self.name}: not listening within {START_DEADLINE_S:g} s") from None
            if line is None:
                raise AssertionError(f"{self.name}: exited before listening: {''.join(self.stderr)}")
            self.stderr.append(line)
            found = LISTENING.search(line)
            if found:
                self.address = (found.group(1), int(found.group(2)))

    def wait_ticking(self, deadline: float) -> None:
        """Until its log has a tick (the backend open, the puppet held waiting for the master): polled."""
        while not (self.log.exists() and self.log.read_text().count("\n") >= 2):
            if time.monotonic() > deadline or self.process.poll() is not None:
                raise AssertionError(f"{self.name}: no tick within {START_DEADLINE_S:g} s: {''.join(self.stderr)}")
            time.sleep(0.05)  # polling a file, under a deadline

    def finish(self, timeout: float) -> int:
        rc = self.process.wait(timeout=timeout)
        while (line := self.lines.get(timeout=timeout)) is not None:
            self.stderr.append(line)
        return rc


@dataclass
class Run:
    t0: float                      # the master's timecode 0 on the monotonic clock
    last_sent: float               # the clock time of its last message
    sent: int
    dropped: int
    codes: dict[str, int]
    logs: dict[str, dict[str, np.ndarray]]
    stderr: dict[str, str]
    wall_s: float


def read_log(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, data = rows[0], np.array(rows[1:], dtype=float)
    return {name: data[:, i] for i, name in enumerate(header)}


def run_two_puppets(out: Path, show_s: float, backend: str = "mock", rate_hz: float = 50.0, jitter_s: float = 0.003,
                    drop: float = 0.1, seed: int = 17, freewheel_s: float = 1.0) -> Run:
    """Both players started, listening and ticking (holding, not locked), the master run for `show_s` seconds of timecode from 0, then silent;
    returns once both exited (their logs read)."""
    started = time.monotonic()
    puppets = [Puppet(name, show, out / f"{name}.csv") for name, show in PUPPETS]
    for p in puppets:
        p.log.unlink(missing_ok=True)  # a log left from an earlier run must not count as ticking
        loops = int(np.ceil((show_s + 10.0) / _duration(p.show)))  # the show outlasts the master
        p.process = subprocess.Popen(
            [str(Path(sys.executable).with_name("puppetrig")), "play", str(p.show), "--backend", backend, "--quiet",
             "--chase", "osc:127.0.0.1:0", "--freewheel", str(freewheel_s), "--loops", str(loops),
             "--log", str(p.log)],
            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # its words, both streams
        threading.Thread(target=p.read_stderr, daemon=True).start()
    try:
        deadline = time.monotonic() + START_DEADLINE_S
        for p in puppets:
            p.wait_listening(deadline)
            p.wait_ticking(deadline)
        t0, last, sent, dropped = _master(puppets, show_s, rate_hz, jitter_s, drop, seed)
        codes = {p.name: p.finish(freewheel_s + STOP_DEADLINE_S) for p in puppets}
    finally:
        for p in puppets:
            if p.process.poll() is None:
                p.process.kill()
    return Run(t0, last, sent, dropped, codes, {p.name: read_log(p.log) for p in puppets},
               {p.name: "".join(p.stderr) for p in puppets}, time.monotonic() - started)


def _duration(show: Path) -> float:
    from controller.show import load_show

    return load_show(show).duration


def _master(puppets, show_s, rate_hz, jitter_s, drop, seed):
    """The master's send loop: absolute deadlines on the monotonic clock; each message late by a random delay."""
    rng = np.random.default_rng(seed)
    period = 1.0 / rate_hz
    sent = dropped = 0
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        t0 = time.monotonic()
        k, last = 0, t0
        while k * period <= show_s:
            due = t0 + k * period
            time.sleep(max(due - time.monotonic(), 0.0))
            stamp = time.monotonic()
            delays = rng.uniform(0.0, jitter_s, len(puppets))
            lost = rng.random(len(puppets)) < drop
            for i in np.argsort(delays):  # each player's copy late by its own delay
                time.sleep(max(stamp + delays[i] - time.monotonic(), 0.0))
                if lost[i]:
                    dropped += 1
                    continue
                sock.sendto(osc_time(stamp - t0), puppets[i].address)
                sent += 1
            last, k = stamp, k + 1
    return t0, last, sent, dropped


def line_up(run: Run, dt: float) -> dict[str, float]:
    """Figures of the run (seconds): each player's show time against the master's at its ticks while the
    master ran (``max_err_<name>``, ``p99_err_<name>``), and the two players' show times at the same instants
    (``max_apart``); ``locked_s_<name>``: how long each followed."""
    figures, followed = {}, {}
    for name, log in run.logs.items():
        t_s, clock_s = log["t_s"], log["clock_s"]
        keep = np.isfinite(t_s) & (clock_s <= run.last_sent)
        err = t_s[keep] - (clock_s[keep] - run.t0)
        figures[f"max_err_{name}"] = float(np.abs(err).max())
        figures[f"max_err_at_{name}"] = float(clock_s[keep][np.argmax(np.abs(err))] - run.t0)
        figures[f"p99_err_{name}"] = float(np.percentile(np.abs(err), 99))
        figures[f"locked_s_{name}"] = float(clock_s[keep][-1] - clock_s[keep][0])
        followed[name] = (clock_s[keep], t_s[keep])
    (ca, ta), (cb, tb) = followed.values()
    both = (ca >= cb[0]) & (ca <= cb[-1])
    figures["max_apart"] = float(np.abs(ta[both] - np.interp(ca[both], cb, tb)).max())
    return figures


def stopped_after(run: Run) -> dict[str, float]:
    """Per player: seconds from the master's last message to the player's last tick (the brake's included)."""
    return {name: float(log["clock_s"][-1] - run.last_sent) for name, log in run.logs.items()}
