"""The baked show: bytes per servo-minute for each example show, for the limit-riding stress show of the tests
and for a synthetic 10-minute, 24-servo hero show (anchors: a 30 fps sample table ~10800 B, Bottango ~36-45 B a
curve segment; goals <= 1 kB per servo-minute on the examples, the hero show well inside OpenCR's 1 MB), the
ticks stored exact (runs: where a show rides the rig's limits), and the C core's tick cost on this machine
(decode + limit + Sync Write pack for 24 servos, goal <= 50 us), timed by a C loop in tests/bake/harness.c."""

from __future__ import annotations

import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from controller.bake import bake, codec, generate
from controller.cli.shows import load_show_for_cli as load_show  # makes from_audio tracks
from kinematics import ConfigError
from tests.bake.stress import STRESS

ROOT = Path(__file__).resolve().parents[2]
HERO_MINUTES = 10.0
TIMING_TICKS = 200_000


def hero_show(folder: Path, minutes: float = HERO_MINUTES, seed: int = 14) -> Path:
    """A show file: every hero joint moving all the time, a key every 0.4-2.5 s anywhere in 80 % of its range."""
    from kinematics import load_rig

    rig_path = ROOT / "configs" / "rigs" / "hero.yaml"
    rig = load_rig(rig_path)
    rng = np.random.default_rng(seed)
    lines = ["name: hero_long", f"rig: {rig_path}", "tracks:"]
    for j, name in enumerate(rig.joint_names):
        lo, hi = np.degrees(rig.lower[j]), np.degrees(rig.upper[j])
        mid, half = (lo + hi) / 2, 0.4 * (hi - lo)
        times = np.cumsum(rng.uniform(0.4, 2.5, size=int(minutes * 60 / 0.4) + 2))
        times = np.concatenate([[0.0], times[times < minutes * 60], [minutes * 60]])
        keys = ", ".join(f"[{t:.3f}, {mid + half * rng.uniform(-1, 1):.2f}]" for t in times)
        lines += [f"  {name}:", f"    keys: [{keys}]"]
    path = folder / "hero_long.yaml"
    path.write_text("\n".join(lines) + "\n")
    return path


def runs_share(baked) -> float:
    """The share of the show's ticks, over all joints, that its streams store as exact runs."""
    ticks = 0
    for stream in baked.streams:
        at = codec._read_signed(stream, codec._read_signed(stream, 0)[1])[1]
        while at < len(stream):
            header, _ = codec._read_varint(stream, at)
            ticks += (header >> 1) if header & 1 else 0
            _, at = codec.read_segment(stream, at, codec.State(0, 0))
    return ticks / max(baked.n_ticks * len(baked.streams), 1)


def _row(name: str, baked) -> tuple[str, str]:
    return (f"{name} ({baked.show.rig.name}, {len(baked.streams)} servos, {baked.n_ticks * baked.show.rig.dt:.1f} s): "
            "bytes per servo-minute", f"{baked.bytes_per_servo_minute:.0f} B (total {baked.data_bytes} B, "
            f"{100 * runs_share(baked):.0f} % of ticks in exact runs)")


def run() -> list[tuple[str, str]]:
    rows = []
    for path in sorted((ROOT / "configs" / "shows").glob("*.yaml")):
        try:
            show = load_show(path)
        except ConfigError as exc:  # a show its rig or its sound refuses
            rows.append((f"{path.stem}: skipped", str(exc).splitlines()[0][:60]))
            continue
        rows.append(_row(path.stem, bake(show)))
    with tempfile.TemporaryDirectory() as tmp:
        stress = Path(tmp) / "stress.yaml"
        stress.write_text(STRESS.format(rig=ROOT / "configs" / "rigs" / "arm3.yaml"))
        rows.append(_row("stress (tests/bake: bang-bang at the limits)", bake(load_show(stress))))
        started = time.perf_counter()
        baked = bake(load_show(hero_show(Path(tmp))))
        took = time.perf_counter() - started
        room = generate.FLASH_FOR_DATA["opencr"]
        rows.append((f"hero {HERO_MINUTES:g} min x {len(baked.streams)} servos: bytes per servo-minute",
                     f"{baked.bytes_per_servo_minute:.0f} B ({100 * runs_share(baked):.0f} % of ticks in exact runs)"))
        rows.append(("  total, and its share of OpenCR's flash for show data",
                     f"{baked.data_bytes / 1024:.0f} kB ({100 * baked.data_bytes / room:.0f} % of "
                     f"{room / 1024:.0f} kB)"))
        rows.append(("  bake time (offline run, fit, integer check)", f"{took:.1f} s"))
        rows += _tick_cost(Path(tmp), max(baked.streams, key=len))
    return rows


def _tick_cost(folder: Path, stream: bytes) -> list[tuple[str, str]]:
    if shutil.which("cc") is None:
        return [("C tick cost", "skipped: no C compiler (cc)")]
    from tests.bake.cbuild import build_harness

    harness = build_harness(folder)
    samples = []
    for _ in range(7):
        out = subprocess.run([str(harness)], input=f"T {TIMING_TICKS} 24 {stream.hex()}\n", capture_output=True,
                             text=True, check=True).stdout
        samples.append(float(out.split()[0]))
    return [("C tick (decode + limit + Sync Write pack), 24 servos, -O2: median of 7",
             f"{np.median(samples) / 1000:.2f} µs (goal <= 50 µs)")]
