"""The dynamixel backend's control-cycle rate on the virtual bus with wire timing on, against the
limit the bus itself sets, and the CPU the host process uses doing it (the SDK's busy-wait would
make that 100 %) and the emulator process uses serving it.

The limit: a cycle is one Sync Write of the goals (no reply) and one Fast Sync Read of the present
positions, back to back on one half-duplex wire, 10 bits a byte, plus the USB latency once (the
read's reply; the write has none to wait for). Return Delay Time is 0, as the backend sets it.
The virtual bus models exactly that (`sim.virtual_bus`), so a host that took no time at all would
reach 100 %; what is missing is the host's own time per cycle (the SDK and the backend in Python)
and the emulator's lateness, both printed. Each figure is the median of `REPEATS` runs.
"""

from __future__ import annotations

import os
import resource
import statistics
import time

import numpy as np

from controller.dynamixel import protocol
from controller.dynamixel.bus import SLOW_ITEMS, DynamixelBackend
from kinematics import rig_from_dict
from sim.emulator_process import BITS_PER_BYTE
from sim.virtual_bus import VirtualBus

RUN_S = 2.0
REPEATS = 3
LATENCY_S = 1e-3
POSITION = (132, 4)  # Present Position
GOAL = (116, 4)


def _rig(n_servos: int, baud: int):
    bones = [{"name": "base", "length": 0.05, "origin": [0, 0, 0], "tangent": [0, 0, 1], "normal": [1, 0, 0]}]
    for i in range(n_servos):
        bones.append({"name": f"b{i}", "parent": "base", "length": 0.05, "attach": [0.05, 0.01 * i, 0],
                      "joint": {"name": f"j{i}", "axis": "binormal", "range_deg": [-90, 90],
                                "max_speed_dps": 180, "max_accel_dps2": 900,
                                "servo": {"id": i + 1, "model": "XM430-W350"}}})
    return rig_from_dict({"name": f"bench{n_servos}", "bus": {"baudrate": baud}, "bones": bones})


def bus_limit_s(n: int, baud: int, latency_s: float, slow_item_bytes: float) -> tuple[float, float]:
    """Seconds per cycle the wire allows: (positions only, positions + the rotating slow read).

    Sync Write: header 4 + ID + LEN 2 + INST + address 2 + length 2 + n x (ID + 4) + CRC 2;
    Fast Sync Read: 14 + n; its reply, one status packet: 8 + n x (ERR + ID + 4 + CRC 2).
    """
    ids = list(range(1, n + 1))
    write = len(protocol.sync_write(*GOAL, {i: bytes(4) for i in ids}))
    read = len(protocol.fast_sync_read(*POSITION, ids))
    status = len(protocol.encode_fast_sync_read_status([(i, 0, bytes(4)) for i in ids]))
    assert (write, read, status) == (14 + 5 * n, 14 + n, 8 + 8 * n)
    byte_s = BITS_PER_BYTE / baud
    fast = (write + read + status) * byte_s + latency_s
    # The slow item is a plain Sync Read: each servo answers with its own status packet (11 + data
    # bytes), one after the other; the last one's latency is the one the host waits for.
    slow = (len(protocol.sync_read(0, 2, ids)) + n * (11 + slow_item_bytes)) * byte_s + latency_s
    return fast, fast + slow


def _cpu_s(pid: int | None = None) -> float:
    if pid is None:
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _measure(n: int, baud: int, latency_s: float, slow: bool, step_s: float) -> tuple[float, float, float, float]:
    """(cycles/s, host CPU fraction, emulator CPU fraction, mean reply lateness in s) of one run."""
    rig = _rig(n, baud)
    with VirtualBus.from_rig(rig, wire_timing=True, latency_ms=latency_s * 1e3, step_s=step_s) as bus:
        backend = DynamixelBackend(rig, port=bus.port)
        backend.open()
        try:
            goals = np.zeros(n)
            read = backend.read_state if slow else backend._read_positions
            for _ in range(20):  # warm up
                backend.write_goals(goals)
                read()
            stats0 = bus.stats()
            cycles, cpu0, emu0 = 0, _cpu_s(), _cpu_s(bus.pid)
            start = time.perf_counter()
            while time.perf_counter() - start < RUN_S:
                goals = np.full(n, 0.2 * np.sin(cycles * 0.01))
                backend.write_goals(goals)
                read()
                cycles += 1
            wall = time.perf_counter() - start
            cpu, emu = _cpu_s() - cpu0, _cpu_s(bus.pid) - emu0
            stats1 = bus.stats()
        finally:
            backend.close()
    replies = max(stats1["replies"] - stats0["replies"], 1)
    return cycles / wall, cpu / wall, emu / wall, (stats1["late_s_total"] - stats0["late_s_total"]) / replies


def run() -> list[tuple[str, str]]:
    rows = []
    slow_bytes = float(np.mean([2 if "current" in i or "voltage" in i else 4 if "velocity" in i else 1
                                for i in SLOW_ITEMS]))
    for n, baud in ((16, 1_000_000), (32, 4_000_000)):
        fast_s, full_s = bus_limit_s(n, baud, LATENCY_S, slow_bytes)
        for slow, limit_s, what in ((False, fast_s, "goals + positions"), (True, full_s, "+ rotating slow item")):
            # Servo motion stepped every 1 ms (the emulator's default) and every 10 ms: the emulator is
            # Python, and with all servos moving its own CPU, not the host's, could set the pace.
            for step_s in (1e-3, 10e-3):
                runs = [_measure(n, baud, LATENCY_S, slow, step_s) for _ in range(REPEATS)]
                rate, cpu, emu, late_s = (statistics.median(column) for column in zip(*runs))
                host_ms = cpu / rate * 1e3
                rows.append((f"{n} servos @ {baud / 1e6:g} Mbit/s, {what}, motion step {step_s * 1e3:g} ms",
                             f"{rate:4.0f} Hz of a {1 / limit_s:4.0f} Hz bus limit ({rate * limit_s:.0%}); "
                             f"host CPU {cpu:.0%} ({host_ms:.2f} ms a cycle), emulator {emu:.0%}, "
                             f"replies late {late_s * 1e6:.0f} us"))
    return rows
