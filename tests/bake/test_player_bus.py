"""The baked POSIX player, built with the command `puppetrig bake` prints, against `sim.VirtualBus` from the rig:
what the emulated servos received (every packet the player sent, tapped and parsed by the Python Protocol 2.0
codec) compared with what the Python player sends for the same show from the same pose (`controller.player` on
a simulated clock). The player runs on its simulated clock (--sim-clock): the schedule is the real one, with no
waiting, and its times are deterministic."""

from __future__ import annotations

import re
import shlex
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from controller.bake import bake, build_command, write_sources
from controller.bake.fixed import joint_ticks
from controller.bake.offline import RecordingBackend, raw_goal_ticks
from controller.clock import SimulatedClock
from controller.dynamixel import protocol
from controller.dynamixel.servo_map import ServoMap
from controller.dynamixel.tables import Item
from controller.player import Player
from controller.safety import Limits, check_commands
from controller.show import load_show
from sim.virtual_bus import VirtualBus
from tests.bake.cbuild import compiler
from tests.bake.stress import STRESS

pytestmark = pytest.mark.slow

ROOT = Path(__file__).resolve().parents[2]
WAVE = ROOT / "configs" / "shows" / "wave.yaml"
GOAL, TORQUE = 116, 64  # X-series addresses (controller/dynamixel/tables.py)
DEADLINE_S = 30.0       # generous: only a hung player misses it


def build(show, folder: Path, **options) -> Path:
    compiler()
    write_sources(bake(show), folder, "posix", **options)
    result = subprocess.run(shlex.split(build_command(folder)), capture_output=True, text=True, check=False)
    assert result.returncode == 0, result.stderr
    return folder / "puppetrig_show"


@pytest.fixture(scope="module")
def wave():
    return load_show(WAVE)


@pytest.fixture(scope="module")
def wave_player(wave, tmp_path_factory):
    return build(wave, tmp_path_factory.mktemp("wave"))


def play(binary: Path, bus: VirtualBus, tmp_path: Path, *args: str):
    """Run the baked player on the bus: (exit status, stderr, [(t_us, InstructionPacket)] it sent)."""
    tap = tmp_path / "tap.txt"
    result = subprocess.run([str(binary), "--port", bus.port, "--sim-clock", "--tap", str(tap), *args],
                            stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=DEADLINE_S,
                            check=False)
    return result.returncode, result.stderr, parse_tap(tap)


def parse_tap(tap: Path):
    packets = []
    for line in tap.read_text().splitlines():
        t_us, hex_bytes = line.split()
        events = protocol.PacketParser().feed(bytes.fromhex(hex_bytes), 0.0)
        assert len(events) == 1 and isinstance(events[0], protocol.InstructionPacket), events  # CRC checked
        packets.append((int(t_us), events[0]))
    return packets


def sync_writes(packets, address: int, ids):
    """[(t_us, (J,) values in rig order)] of the Sync Writes to `address`."""
    out = []
    for t_us, packet in packets:
        if packet.instruction != protocol.Instruction.SYNC_WRITE:
            continue
        at, size = int.from_bytes(packet.params[:2], "little"), int.from_bytes(packet.params[2:4], "little")
        if at != address:
            continue
        values, body = {}, packet.params[4:]
        for k in range(0, len(body), 1 + size):
            values[body[k]] = int.from_bytes(body[k + 1:k + 1 + size], "little", signed=True)
        out.append((t_us, [values[i] for i in ids]))
    return out


def python_goals(show, start_ticks) -> tuple[int, np.ndarray]:
    """The Python player from the same pose: (soft start ticks, (N, J) goal ticks as the bus backend sends them)."""
    rig = show.rig
    smap = ServoMap.from_rig(rig)
    backend = RecordingBackend(rig, start=smap.to_angles(start_ticks))
    report = Player(show, backend, SimulatedClock()).run()
    lo, hi = smap.position_limits(rig)
    lo, hi = np.minimum(lo, start_ticks), np.maximum(hi, start_ticks)  # bus.py _configure widens them
    return report.soft_start_ticks, np.clip(smap.to_ticks(np.array(backend.goals)), lo, hi)


def soft_ticks(stderr: str) -> int:
    return int(re.search(r"soft start: (\d+) ticks", stderr).group(1))


def ids_of(rig):
    return [j.servo.id for j in rig.joints]


def check_show_goals(show, stderr, packets, start_ticks):
    """The show's goals within one tick of the Python player's, tick for tick, on the control period."""
    rig = show.rig
    goals = sync_writes(packets, GOAL, ids_of(rig))
    n_soft = soft_ticks(stderr)
    n_soft_py, expected = python_goals(show, np.array(start_ticks, dtype=float))
    assert abs(n_soft - n_soft_py) <= 1
    show_c = goals[1 + n_soft:1 + n_soft + len(expected) - n_soft_py]  # after the hold at start, the soft start
    show_py = expected[n_soft_py:]
    assert len(show_c) == len(show_py)
    values = np.array([v for _, v in show_c])
    assert np.abs(values - show_py).max() <= 1
    times_us = np.array([t for t, _ in show_c]) - show_c[0][0]
    period_us = round(rig.dt * 1e6)
    assert np.abs(times_us - np.arange(len(show_c)) * period_us).max() < period_us
    return goals, n_soft


def test_wave_plays_as_the_python_player_sends_it(wave, wave_player, tmp_path):
    with VirtualBus.from_rig(wave.rig) as bus:
        status, stderr, packets = play(wave_player, bus, tmp_path)
        assert status == 0, stderr
        goals, _ = check_show_goals(wave, stderr, packets, [j.servo.zero_ticks for j in wave.rig.joints])
        # end of show: on_stop hold: goals at the present pose, torque on
        assert "on_stop: hold" in stderr
        assert [bus.servo(i).read(Item.TORQUE_ENABLE) for i in ids_of(wave.rig)] == [1, 1, 1]
        assert [bus.servo(i).read(Item.GOAL_POSITION) for i in ids_of(wave.rig)] == goals[-1][1]
    # written at start, before torque on: the position limits and the bus watchdog of every servo
    written = {(p.id, int.from_bytes(p.params[:2], "little")): int.from_bytes(p.params[2:], "little")
               for _, p in packets if p.instruction == protocol.Instruction.WRITE}
    for joint, ticks in zip(wave.rig.joints, joint_ticks(wave.rig)):
        assert written[(joint.servo.id, 52)] == ticks.limit_lo and written[(joint.servo.id, 48)] == ticks.limit_hi
        assert written[(joint.servo.id, 98)] == 5  # 100 ms in 20 ms units


def test_soft_start_from_a_far_pose_obeys_the_limits(wave, wave_player, tmp_path):
    rig = wave.rig
    start = [2700, 3400, 700]  # shoulder +57 deg, elbow +119 deg, wrist -119 deg: far from the first frame
    with VirtualBus.from_rig(rig, positions_ticks=dict(zip(ids_of(rig), map(float, start)))) as bus:
        status, stderr, packets = play(wave_player, bus, tmp_path)
    assert status == 0, stderr
    goals, n_soft = check_show_goals(wave, stderr, packets, start)
    path = np.array([start] + [v for _, v in goals[1:2 + n_soft]], dtype=float)  # from the pose into the show
    smap = ServoMap.from_rig(rig)
    tpr = np.abs(smap.ticks_per_rad)
    speed, accel = np.diff(path, axis=0), np.diff(path, 2, axis=0)
    # the limits in ticks, plus the rounding of each goal to whole ticks (1 tick a step, 2 a second difference)
    assert (np.abs(speed) <= rig.max_speed * rig.dt * tpr + 1).all()
    assert (np.abs(accel) <= rig.max_accel * rig.dt**2 * tpr + 2).all()
    lo, hi = smap.position_limits(rig)
    assert ((path[1:] >= np.minimum(lo, start)) & (path[1:] <= np.maximum(hi, start))).all()
    assert n_soft > 50  # a real move at half the limits, not a jump


def test_stop_input_brakes_to_rest_then_applies_on_stop(wave, wave_player, tmp_path):
    rig = wave.rig
    with VirtualBus.from_rig(rig) as bus:
        status, stderr, packets = play(wave_player, bus, tmp_path, "--stop-at", "250")
        assert status == 0, stderr
        assert "stop input at show tick 250: braking" in stderr and "on_stop: hold" in stderr
        goals = np.array([v for _, v in sync_writes(packets, GOAL, ids_of(rig))], dtype=float)
        assert [bus.servo(i).read(Item.TORQUE_ENABLE) for i in ids_of(rig)] == [1, 1, 1]
    n_soft = soft_ticks(stderr)
    assert len(goals) < 1 + n_soft + 300  # stopped well before the show's 651 ticks
    tpr = np.abs(ServoMap.from_rig(rig).ticks_per_rad)
    brake = goals[1 + n_soft + 248:-1]
    assert (np.abs(np.diff(brake, 2, axis=0)) <= rig.max_accel * rig.dt**2 * tpr + 2).all()
    assert (np.abs(np.diff(brake[-3:], axis=0)) <= 1).all()  # at rest when on_stop comes


def test_end_of_show_relaxes_on_a_relax_rig(wave, tmp_path):
    rig_text = (ROOT / "configs" / "rigs" / "arm3.yaml").read_text()
    rig_path = tmp_path / "arm3_relax.yaml"
    rig_path.write_text(re.sub(r"(?m)^on_stop: hold.*$", "on_stop: relax", rig_text))
    show = load_show(WAVE, rig_path=rig_path)
    assert show.rig.on_stop == "relax"
    binary = build(show, tmp_path / "relax")
    with VirtualBus.from_rig(show.rig) as bus:
        status, stderr, packets = play(binary, bus, tmp_path)
        assert status == 0 and "on_stop: relax" in stderr, stderr
        assert [bus.servo(i).read(Item.TORQUE_ENABLE) for i in ids_of(show.rig)] == [0, 0, 0]
    torque = sync_writes(packets, TORQUE, ids_of(show.rig))
    assert torque[-1][1] == [0, 0, 0]


def test_a_servo_that_vanishes_stops_the_show(wave, wave_player):
    """on_fault: stop (arm3's default): the show stops, on_stop is applied to the others, exit 4. Real time
    here (the show takes 6.5 s), so the servo vanishes in the middle of it."""
    rig = wave.rig
    assert rig.on_fault == "stop"
    with VirtualBus.from_rig(rig) as bus:
        process = subprocess.Popen([str(wave_player), "--port", bus.port], stdin=subprocess.DEVNULL,
                                   stderr=subprocess.PIPE, text=True)
        try:
            lines = []
            deadline = time.monotonic() + DEADLINE_S
            while time.monotonic() < deadline:  # the stderr line that says the show has started
                lines.append(process.stderr.readline())
                if lines[-1].startswith("show:") or not lines[-1]:
                    break
            assert lines[-1].startswith("show:"), lines
            bus.vanish(2)
            stderr = "".join(lines) + process.stderr.read()
            status = process.wait(timeout=DEADLINE_S)
        finally:
            if process.poll() is None:
                process.kill()
                process.wait()
        assert status == 4, stderr
        assert "fault: servo 2 does not answer" in stderr and "on_stop: hold" in stderr
        assert "show end" not in stderr
        assert [bus.servo(i).read(Item.TORQUE_ENABLE) for i in (1, 3)] == [1, 1]




def rounding_limits(rig) -> Limits:
    """The rig's limits plus the rounding of goals to whole ticks, and nothing more: half a tick on the range,
    a tick a step, two ticks a second difference (each goal within half a tick of the command it rounds)."""
    tick = 1.0 / np.abs(ServoMap.from_rig(rig).ticks_per_rad)  # rad a tick, per joint
    return Limits(lower=rig.lower - tick / 2, upper=rig.upper + tick / 2, max_speed=rig.max_speed + tick / rig.dt,
                  max_accel=rig.max_accel + 2 * tick / rig.dt**2)


def test_a_show_that_rides_the_limits_plays_within_a_tick_at_the_rigs_limits(tmp_path):
    """Jumps the limiter turns into bang-bang moves at the acceleration and speed limits: the board's limiter,
    held to the rig's limits in the show too, sends goals within a tick of the Python player's, and every goal
    it sends, from the pose it read to the end, obeys the rig's limits up to the rounding to whole ticks
    (controller.safety.check_commands, the host's own check)."""
    path = tmp_path / "stress.yaml"
    path.write_text(STRESS.format(rig=ROOT / "configs" / "rigs" / "arm3.yaml"))
    show = load_show(path)
    rig = show.rig
    raw = raw_goal_ticks(show)
    tpr = np.abs(ServoMap.from_rig(rig).ticks_per_rad)
    riding = np.abs(np.diff(raw, 2, axis=0)) >= 0.999 * rig.max_accel * rig.dt**2 * tpr
    assert riding.sum(axis=0).min() > 30  # every joint rides its acceleration limit 0.3 s or more (the steps 1.5 s)
    binary = build(show, tmp_path / "stress")
    start = [j.servo.zero_ticks for j in rig.joints]
    with VirtualBus.from_rig(rig) as bus:
        status, stderr, packets = play(binary, bus, tmp_path)
    assert status == 0, stderr
    goals, _ = check_show_goals(show, stderr, packets, start)
    smap = ServoMap.from_rig(rig)
    # every goal the limiter made; the last write is on_stop's hold at the pose last read (the host's bus does
    # the same), which the show, ending in a move, leaves behind the goals
    commands = smap.to_angles(np.array([v for _, v in goals[:-1]], dtype=float))
    assert "on_stop: hold" in stderr
    assert check_commands(commands, rounding_limits(rig), rig.dt, smap.to_angles(np.array(start, dtype=float)),
                          names=rig.joint_names) == []
