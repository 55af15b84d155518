"""Several buses in one rig (issue 17): 48 servos on 3 virtual buses against 16 on one, side by side.

Every bus runs at 1 Mbit/s with wire timing on (`sim.virtual_bus`: bytes at the baud rate, the USB latency
once a reply), so one 16-servo bus has the limit `bench_bus.bus_limit_s` works out for a full tick (Sync
Write of the goals, Fast Sync Read of the positions, the rotating slow item). Three such buses, driven side
by side (`controller.dynamixel.buses`), should cost no more than one: the figure is the 3-bus rig's cycle
rate as a fraction of that one-bus limit (goal >= 90 %), beside the one-bus rig's own, and the host CPU per
cycle of each (all threads of this process). The two rigs are measured in turns, `REPEATS` times each, and
each figure is the median. Each emulator is a process of its own: on a machine with fewer free cores than
the four processes the 3-bus run wants, the emulators' lateness (printed) is what is measured.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from controller.dynamixel.bus import SLOW_ITEMS, DynamixelBackend
from controller.dynamixel.buses import dynamixel_backend
from kinematics import rig_from_dict
from sim.virtual_bus import VirtualBus

from .bench_bus import LATENCY_S, _cpu_s, bus_limit_s

RUN_S = 2.0
REPEATS = 5
SERVOS_A_BUS = 16
BAUD = 1_000_000


def _rig(n_buses: int):
    """`n_buses` buses of `SERVOS_A_BUS` servos each, IDs 1..16 on every bus (one `bus:` for a single one)."""
    names = [f"bus{b}" for b in range(n_buses)]
    bones = [{"name": "base", "length": 0.05, "origin": [0, 0, 0], "tangent": [0, 0, 1], "normal": [1, 0, 0]}]
    for b, name in enumerate(names):
        for i in range(SERVOS_A_BUS):
            servo = {"id": i + 1, "model": "XM430-W350"} | ({"bus": name} if n_buses > 1 else {})
            bones.append({"name": f"{name}_b{i}", "parent": "base", "length": 0.05,
                          "attach": [0.05, 0.01 * i, 0.01 * b],
                          "joint": {"name": f"{name}_j{i}", "axis": "binormal", "range_deg": [-90, 90],
                                    "max_speed_dps": 180, "max_accel_dps2": 900, "servo": servo}})
    data = {"name": f"bench{n_buses}x{SERVOS_A_BUS}", "bones": bones}
    if n_buses > 1:
        data["buses"] = {name: {"port": f"/dev/virtual-{name}", "baudrate": BAUD} for name in names}
    else:
        data["bus"] = {"baudrate": BAUD}
    return rig_from_dict(data)


def _measure(rig, full: bool) -> tuple[float, float, float]:
    """(cycles/s, host CPU s a cycle, mean reply lateness s over the buses) of one run: full ticks (`read_state`,
    the slow item in rotation included), or goals and positions only (each bus's position read)."""
    virtual = {name: VirtualBus.from_rig(rig.on_bus(name) if len(rig.bus_names) > 1 else rig, wire_timing=True,
                                         latency_ms=LATENCY_S * 1e3) for name in rig.bus_names}
    try:
        for bus in virtual.values():
            bus.start()
        backend = dynamixel_backend(rig, DynamixelBackend, {name: bus.port for name, bus in virtual.items()})
        backend.open()
        try:
            n = rig.n_joints
            read = backend.read_state if full else _position_read(backend, len(rig.bus_names))
            for k in range(20):  # warm up
                backend.write_goals(np.zeros(n))
                read()
            stats0 = [bus.stats() for bus in virtual.values()]
            cycles, cpu0 = 0, _cpu_s()
            start = time.perf_counter()
            while time.perf_counter() - start < RUN_S:
                backend.write_goals(np.full(n, 0.2 * np.sin(cycles * 0.01)))
                read()
                cycles += 1
            wall, cpu = time.perf_counter() - start, _cpu_s() - cpu0
            stats1 = [bus.stats() for bus in virtual.values()]
        finally:
            backend.close()
    finally:
        for bus in virtual.values():
            bus.close()
    late = [(b["late_s_total"] - a["late_s_total"]) / max(b["replies"] - a["replies"], 1)
            for a, b in zip(stats0, stats1)]
    return cycles / wall, cpu / cycles, float(np.mean(late))


def _position_read(backend, n_buses: int):
    """The tick's position read alone: the backend's own on one bus; on several, each bus's, side by side."""
    if n_buses == 1:
        return backend._read_positions
    return lambda: backend._run(lambda name, bus: bus._read_positions())


def run() -> list[tuple[str, str]]:
    slow_bytes = float(np.mean([2 if "current" in i or "voltage" in i else 4 if "velocity" in i else 1
                                for i in SLOW_ITEMS]))
    limits = dict(zip((False, True), bus_limit_s(SERVOS_A_BUS, BAUD, LATENCY_S, slow_bytes)))
    rigs = {1: _rig(1), 3: _rig(3)}
    runs: dict[tuple[bool, int], list] = {(full, n): [] for full in (False, True) for n in rigs}
    for _ in range(REPEATS):  # in turns, so a busy spell of the machine falls on both rigs
        for full, n_buses in runs:
            runs[full, n_buses].append(_measure(rigs[n_buses], full))
    rows = []
    for (full, n_buses), samples in runs.items():
        rate, cpu_s, late_s = (statistics.median(column) for column in zip(*samples))
        limit_s = limits[full]
        what = "full tick" if full else "goals + positions"
        rows.append((f"{n_buses * SERVOS_A_BUS} servos on {n_buses} bus{'es' if n_buses > 1 else ''}, {what}",
                     f"{rate:4.0f} Hz of one 16-servo bus's {1 / limit_s:4.0f} Hz limit ({rate * limit_s:.0%}); "
                     f"host CPU {cpu_s * 1e3:.2f} ms a cycle; replies late {late_s * 1e6:.0f} us"))
    return rows
