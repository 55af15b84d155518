"""Calibration on emulated servos: a shoulder servo mounted reversed and offset, found by hand, then
checked by the slow dry run with torque on (issue #7)."""

from __future__ import annotations

import math
import os
import shutil
import signal
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from controller.backend import DryBackend
from controller.calibration.dry_run import DRY_RUN_SPEED_FRACTION, REACH_TOLERANCE_DEG, DryRunRefused, dry_run
from controller.calibration.joint import JointCalibration, calibrate_joint, read_raw_ticks
from controller.calibration.rig_text import backup_path, rig_from_text, update_rig_text, write_rig
from controller.calibration.wizard import READINGS, CalibrationWizard, StepOrderError
from controller.cli.calibrate import calibrate_interactive, run_calibrate
from controller.dynamixel import protocol
from controller.dynamixel.bus import DynamixelBackend
from controller.dynamixel.tables import CONTROL_TABLES, Item
from controller.clock import SimulatedClock
from controller.safety import Limits, check_commands, limits_of
from controller.dynamixel.servo_map import ServoMap
from kinematics import ConfigError, load_rig
from kinematics.servos import SERVO_MODELS

RIGS = Path(__file__).resolve().parents[2] / "configs" / "rigs"
TRUE_ZERO = 2400          # where the horn really is at the rest pose
TRUE_DIRECTION = -1       # positive joint motion lowers the ticks
TICKS_PER_DEG = 4096 / 360.0


def true_ticks(deg: float) -> float:
    return TRUE_ZERO + TRUE_DIRECTION * deg * TICKS_PER_DEG


@pytest.fixture
def rig_path(tmp_path):
    path = tmp_path / "arm3.yaml"
    shutil.copy(RIGS / "arm3.yaml", path)
    return path


@pytest.fixture
def backend(rig_path):
    from sim.mock_backend import MockBackend

    rig = load_rig(rig_path)  # says direction 1, zero 2048: wrong for the shoulder
    b = MockBackend(rig, physics=False, positions_ticks={1: TRUE_ZERO, 2: 2048, 3: 2048})
    b.open()
    b.relax()
    yield b
    b.close()


def test_reversed_offset_servo_plays_true_angles(rig_path, backend):
    bus = backend.bus
    bus.move_by_hand(1, true_ticks(0))
    rest = read_raw_ticks(backend)[0]
    bus.move_by_hand(1, true_ticks(25))
    positive = read_raw_ticks(backend)[0]
    sweep = []
    for deg in np.linspace(-80, 95, 15):
        bus.move_by_hand(1, true_ticks(deg))
        sweep.append(read_raw_ticks(backend)[0])
    model = SERVO_MODELS["XL430-W250"]
    cal = calibrate_joint(rest, positive, sweep, model, 1.0, joint_name="shoulder")
    assert cal.zero_ticks == TRUE_ZERO and cal.direction == -1
    lo, hi = cal.range_deg  # whole degrees, 3 deg inside the reach (Present Position is whole ticks)
    assert cal.reached_deg[0] + 3 <= lo < cal.reached_deg[0] + 4 and cal.reached_deg[1] - 4 < hi <= cal.reached_deg[1] - 3
    assert cal.reached_deg == pytest.approx((-80, 95), abs=0.1)

    old = rig_path.read_text()
    diff = write_rig(rig_path, update_rig_text(old, "shoulder", cal))
    assert "+      servo: {id: 1, model: XL430-W250, direction: -1, zero_ticks: 2400, gear_ratio: 1.0}" in diff
    assert backup_path(rig_path).read_text() == old
    new_text = rig_path.read_text()
    assert "# left: positive turns up (tangent) toward forward (normal)" in new_text
    assert "# arm3: a three-servo desk arm" in new_text
    assert sum(a != b for a, b in zip(old.splitlines(), new_text.splitlines())) == 2

    new_rig = load_rig(rig_path)
    smap = ServoMap.from_rig(new_rig)
    for deg in (-60.0, -5.5, 0.0, 17.3, 88.0):
        bus.move_by_hand(1, round(true_ticks(deg)))
        ticks = read_raw_ticks(backend)
        got = math.degrees(smap.to_angles(ticks)[0])
        assert abs(got - deg) <= 360 / 4096  # within a tick
    assert np.degrees([new_rig.joints[0].lower, new_rig.joints[0].upper]) == pytest.approx(cal.range_deg)


def test_interactive_steps_on_mock(rig_path, backend):
    rig = load_rig(rig_path)
    steps = iter([0, 30, None])

    def ask(prompt):
        deg = next(steps)
        if deg is None:  # the sweep: the sampler thread runs while the puppeteer moves the joint
            for d in (-70, -20, 40, 85):
                backend.bus.move_by_hand(1, true_ticks(d))
                until_sampled(backend.bus)
        else:
            backend.bus.move_by_hand(1, true_ticks(deg))
        return ""

    found = calibrate_interactive(rig, backend, ["shoulder"], ask=ask, say=lambda *a: None)
    cal = found["shoulder"]
    assert (cal.zero_ticks, cal.direction) == (TRUE_ZERO, -1)
    assert cal.reached_deg[0] == pytest.approx(-70, abs=0.1) and cal.reached_deg[1] == pytest.approx(85, abs=0.1)


def test_too_small_positive_move_is_one_line():
    model = SERVO_MODELS["XL430-W250"]
    with pytest.raises(ConfigError) as exc:
        calibrate_joint(2400, 2400 - 3 * TICKS_PER_DEG, [2000, 2800], model, 1.0, joint_name="shoulder")
    msg = str(exc.value)
    assert "\n" not in msg and "shoulder" in msg and "further" in msg


def test_narrow_sweep_refused():
    model = SERVO_MODELS["XL430-W250"]
    with pytest.raises(ConfigError, match="sweep it from one end"):
        calibrate_joint(2048, 2048 + 6 * TICKS_PER_DEG, [2048 - 10, 2048 + 10], model)


BLOCK = """\
name: block  # a block-style rig
bones:
  - name: base
    length: 0.1
  - name: arm
    parent: base
    length: 0.1
    joint:
      name: j
      axis: binormal
      range_deg:      # keep me
        - -90
        - 90
      max_speed_dps: 100
      max_accel_dps2: 100
      servo:
        id: 1         # servo comment
        model: XL430-W250
        zero_ticks: 2048
      # trailing comment
"""

FLOW = """\
name: flow
bones:
  - {name: base, length: 0.1}
  - name: arm
    parent: base
    length: 0.1
    joint: {name: j, axis: binormal, range_deg: [-90, 90], max_speed_dps: 100, max_accel_dps2: 100,
            servo: {id: 1, model: XL430-W250}}   # flow comment
"""


@pytest.mark.parametrize("text", [BLOCK, FLOW], ids=["block", "flow"])
def test_update_rig_text_styles(tmp_path, text):
    cal = JointCalibration(zero_ticks=2400, direction=-1, range_deg=(-40, 60), reached_deg=(-43.0, 63.0))
    new = update_rig_text(text, "j", cal)
    for comment in ("# keep me", "# servo comment", "# trailing comment", "# a block-style rig", "# flow comment"):
        assert (comment in text) == (comment in new)
    path = tmp_path / "r.yaml"
    path.write_text(text)
    write_rig(path, new)
    servo = load_rig(path).joints[0]
    assert (servo.servo.zero_ticks, servo.servo.direction) == (2400, -1)
    assert math.degrees(servo.lower) == pytest.approx(-40) and math.degrees(servo.upper) == pytest.approx(60)
    assert backup_path(path).read_text() == text


def test_unknown_joint_and_invalid_result(tmp_path):
    cal = JointCalibration(zero_ticks=2400, direction=-1, range_deg=(-40, 60), reached_deg=(-43.0, 63.0))
    with pytest.raises(ConfigError, match="did you mean 'j'"):
        update_rig_text(BLOCK, "jj", cal)
    path = tmp_path / "r.yaml"
    path.write_text(BLOCK)
    bad = JointCalibration(zero_ticks=5000, direction=1, range_deg=(-40, 60), reached_deg=(-43.0, 63.0))
    with pytest.raises(ConfigError):
        write_rig(path, update_rig_text(BLOCK, "j", bad))
    assert path.read_text() == BLOCK and not backup_path(path).exists()


# --- the slow dry run (issue #7): torque on, the new calibration, through the safety layer ------------------

GOAL_ADDRESS = CONTROL_TABLES["XL430-W250"][Item.GOAL_POSITION].address
SHOULDER_MAX_DPS = 180.0  # arm3.yaml
SWEEP_DEG = (-25.0, 30.0)  # a short sweep keeps the dry run short (the range about -22..27)
LEFT_AT_DEG = 15.0         # where the puppeteer lets go after the sweep


def until_sampled(bus, packets: int = 4) -> None:
    """Wait until the calibrate sampler has read the bus since the hand moved: `packets` more instructions
    reached the emulator (a read_state is a position read and at most one slow item, so by the fourth a
    whole read after the move has been taken); polled, with a deadline only a stalled sampler misses."""
    seen = bus.stats()["packets"]
    end = time.monotonic() + 30
    while bus.stats()["packets"] < seen + packets:
        assert time.monotonic() < end, "the sampler thread did not read the bus within 30 s"
        time.sleep(0.005)  # polling, not synchronisation: the emulator's packet count decides


class FastForwardClock:
    """Monotonic time run `speedup` times fast. The virtual servos move in real time, so the dry run's goals
    must not outrun them: at 5x, 20 % of the shoulder's 180 deg/s is 180 deg/s of wall time, under the 225
    deg/s Profile Velocity the backend sets. A SimulatedClock would send them as fast as the bus answers."""

    def __init__(self, speedup: float = 5.0):
        self.speedup, self._start = speedup, time.monotonic()

    def now(self) -> float:
        return (time.monotonic() - self._start) * self.speedup

    def sleep_until(self, t: float) -> None:
        delay = (t - self.now()) / self.speedup
        if delay > 0:
            time.sleep(delay)


class TappedBackend(DynamixelBackend):
    """The dynamixel backend with a tap on its port: every byte it puts on the virtual bus, in order."""

    def __init__(self, rig, port):
        super().__init__(rig, port=port)
        self.wire: list[bytes] = []

    def open(self):
        super().open()
        write = self.port.writePort

        def tap(data):
            self.wire.append(bytes(data))
            return write(data)

        self.port.writePort = tap


def goal_packets(wire) -> dict[int, np.ndarray]:
    """{servo id: (N,) Goal Position ticks} from the Sync Write packets on the wire, decoded independently."""
    goals: dict[int, list[int]] = {}
    for packet in protocol.PacketParser(inter_byte_timeout_s=None).feed(b"".join(wire)):
        if not isinstance(packet, protocol.InstructionPacket) or packet.instruction != protocol.Instruction.SYNC_WRITE:
            continue
        address, size = int.from_bytes(packet.params[0:2], "little"), int.from_bytes(packet.params[2:4], "little")
        if address != GOAL_ADDRESS:
            continue
        assert size == 4
        body = packet.params[4:]
        for k in range(0, len(body), 5):
            goals.setdefault(body[k], []).append(int.from_bytes(body[k + 1:k + 5], "little", signed=True))
    return {id: np.array(v) for id, v in goals.items()}


def true_deg(ticks) -> np.ndarray:
    """Joint degrees of the reversed, offset shoulder, from the mounting alone (not the rig)."""
    return (np.asarray(ticks, dtype=float) - TRUE_ZERO) / (TRUE_DIRECTION * TICKS_PER_DEG)


def assert_inside_range(goals_ticks, lo_deg: float, hi_deg: float, start_deg: float) -> None:
    """Every goal inside [lo, hi] (in ticks of the true mounting, rounded inward), except on the way in from a
    start outside it: never further out than the start, and once inside, inside for good."""
    ticks = sorted((true_ticks(lo_deg), true_ticks(hi_deg)))
    lo_t, hi_t = math.ceil(ticks[0] - 1e-9), math.floor(ticks[1] + 1e-9)
    start_t = true_ticks(start_deg)
    inside = (goals_ticks >= lo_t) & (goals_ticks <= hi_t)
    assert inside.any()
    first_in = int(np.argmax(inside))
    assert inside[first_in:].all(), goals_ticks[first_in:][~inside[first_in:]]
    outside = goals_ticks[:first_in]
    assert ((outside >= min(lo_t, math.floor(start_t))) & (outside <= max(hi_t, math.ceil(start_t)))).all()


def assert_slow(goals_ticks, fraction: float, max_dps: float, dt: float) -> None:
    """Goal speed under fraction · max_speed: per tick within one tick of rounding, over 10 ticks within 0.1."""
    bound = fraction * max_dps * TICKS_PER_DEG * dt  # ticks a tick
    assert np.abs(np.diff(goals_ticks)).max() <= bound + 1
    assert np.abs(goals_ticks[10:] - goals_ticks[:-10]).max() <= 10 * bound + 1


def hand_calibration(rig_path) -> tuple[JointCalibration, str]:
    """What the puppeteer's hand steps on the reversed, offset shoulder propose, and the rig text with it."""
    sweep = [true_ticks(d) for d in np.linspace(*SWEEP_DEG, 10)]
    cal = calibrate_joint(round(true_ticks(0)), round(true_ticks(30)), np.round(sweep), SERVO_MODELS["XL430-W250"],
                          joint_name="shoulder")
    return cal, update_rig_text(rig_path.read_text(), "shoulder", cal)


@pytest.fixture
def bus(rig_path):
    from sim.virtual_bus import VirtualBus

    rig = load_rig(rig_path)
    with VirtualBus.from_rig(rig, positions_ticks={1: TRUE_ZERO, 2: 2048, 3: 2048}) as b:
        yield b


def test_dry_run_stays_in_the_new_range_slowly_and_reaches_each_pose(rig_path, bus):
    cal, text = hand_calibration(rig_path)
    assert (cal.zero_ticks, cal.direction) == (TRUE_ZERO, -1)
    new_rig = rig_from_text(text, rig_path)
    left_at = SWEEP_DEG[1]  # let go at the sweep's end: a few degrees past the new range, which comes in from there
    bus.move_by_hand(1, true_ticks(left_at))
    bus.move_by_hand(3, 2100)  # the wrist drooped while limp: it holds there
    backend = TappedBackend(new_rig, bus.port)
    backend.open()
    try:
        report = dry_run(new_rig, backend, "shoulder", clock=FastForwardClock())
        dry_wire = list(backend.wire)
        assert report.ok, report.problems()
        assert backend.torque_on and backend.stopped_with is None  # a full run ends holding, torque on
    finally:
        backend.close()
    lo, hi = cal.range_deg
    assert [leg.pose for leg in report.legs] == ["rest", "min", "max", "rest"]
    half_tick = 0.5 / TICKS_PER_DEG
    assert [leg.target_deg for leg in report.legs] == pytest.approx([0, lo + half_tick, hi - half_tick, 0])
    for leg in report.legs:
        assert abs(leg.reached_deg - leg.target_deg) <= REACH_TOLERANCE_DEG

    goals = goal_packets(dry_wire)
    shoulder = goals[1]
    assert len(shoulder) == len(report.commands)  # one Sync Write a tick, every joint in it
    assert left_at > hi and true_ticks(left_at) < true_ticks(hi)  # outside the range; reversed: hi is low ticks
    assert_inside_range(shoulder, lo, hi, start_deg=left_at)
    # Each pose was commanded, and reached on the virtual servo (its own Present Position, true mounting).
    for deg in (0, lo, hi):
        assert np.abs(true_deg(shoulder) - deg).min() <= 1 / TICKS_PER_DEG
    assert abs(true_deg(bus.servo(1).snapshot()["position_ticks"])) <= REACH_TOLERANCE_DEG
    assert_slow(shoulder, DRY_RUN_SPEED_FRACTION, SHOULDER_MAX_DPS, new_rig.dt)
    assert report.peak_speed_dps <= DRY_RUN_SPEED_FRACTION * SHOULDER_MAX_DPS * (1 + 1e-9)
    assert (goals[2] == 2048).all() and (goals[3] == 2100).all()  # the other joints held where they were

    # The commands pass the safety checks at the new range and the scaled limits, and so at the rig's own.
    f = DRY_RUN_SPEED_FRACTION
    full = limits_of(new_rig)
    slow = Limits(lower=full.lower, upper=full.upper, max_speed=full.max_speed * f, max_accel=full.max_accel * f)
    assert check_commands(report.commands, slow, new_rig.dt, report.start_position) == []
    assert math.degrees(report.start_position[0]) == pytest.approx(left_at, abs=0.1)


class StopAfter:
    """A stop request (as `StopSignals` records one) arriving after `n` ticks' checks."""

    def __init__(self, n: int, signum: int = signal.SIGINT):
        self.n, self.target = n, signum

    @property
    def signum(self):
        self.n -= 1
        return self.target if self.n < 0 else None


@pytest.mark.parametrize("on_stop", ["hold", "relax"])
def test_dry_run_stop_request_brakes_then_applies_on_stop(rig_path, on_stop):
    text = rig_path.read_text().replace("on_stop: hold", f"on_stop: {on_stop}")
    rig = rig_from_text(text, rig_path)
    backend = DryBackend(rig)
    backend.open()
    report = dry_run(rig, backend, "elbow", clock=SimulatedClock(), stop=StopAfter(30))
    assert report.stopped_by == signal.SIGINT and not report.ok and report.on_stop == on_stop
    assert backend.stopped_with == on_stop and backend.events[-1] == on_stop
    assert [leg.pose for leg in report.legs] == ["rest"]  # already there; stopped on the way to min
    cmd = report.commands
    assert abs(cmd[30, 1] - cmd[29, 1]) > 0.01 * rig.dt  # it was moving when the stop came
    assert check_commands(cmd, Limits(rig.lower, rig.upper, rig.max_speed * 0.2, rig.max_accel * 0.2), rig.dt,
                          report.start_position) == []
    assert np.allclose(cmd[-1], cmd[-2], atol=1e-12)  # braked to rest


def test_dry_run_blocked_joint_is_a_fault_and_stops(rig_path):
    rig = load_rig(rig_path)

    class Blocked(DryBackend):
        """The shoulder meets a hard stop at 10 deg inside its range."""

        def write_goals(self, angles):
            angles = np.array(angles, dtype=float)
            angles[0] = min(angles[0], math.radians(10.0))
            super().write_goals(angles)

    backend = Blocked(rig, start=[math.radians(5.0), 0, 0])
    backend.open()
    report = dry_run(rig, backend, "shoulder", clock=SimulatedClock())
    assert report.fault and "blocks it" in report.fault
    assert [leg.pose for leg in report.legs] == ["rest", "min"]  # it stopped on the way to max
    assert backend.stopped_with == rig.on_stop and not report.ok
    assert any(line.startswith("shoulder: ") for line in report.problems())


def test_dry_run_refuses_a_joint_far_outside_its_range(rig_path):
    rig = load_rig(rig_path)
    backend = DryBackend(rig, start=[math.radians(-120.0), 0, 0])
    backend.open()
    with pytest.raises(DryRunRefused, match="shoulder.*far outside its new range -90..90"):
        dry_run(rig, backend, "shoulder", clock=SimulatedClock())
    assert backend.goals_written == 0


# --- the CLI: prompts, --yes, --no-dry-run, skip, q and Ctrl-C ---------------------------------------------

def cli_args(rig_path, *, yes=False, no_dry_run=False, joints=("shoulder",)):
    """`puppetrig calibrate RIG --joint ... [--yes] [--no-dry-run]`, parsed by the real parser."""
    from controller.cli import build_parser

    argv = ["calibrate", str(rig_path), "--backend", "mock", *(a for j in joints for a in ("--joint", j))]
    argv += ["--yes"] * yes + ["--no-dry-run"] * no_dry_run
    args = build_parser("calibrate").parse_args(argv)
    assert (args.yes, args.no_dry_run) == (yes, no_dry_run)
    return args


#: How each servo is mounted (joint degrees -> its ticks), the hand steps' poses, and where the sweep ends.
MOUNTS = {"shoulder": (1, true_ticks, (0, 30, *SWEEP_DEG, LEFT_AT_DEG)),
          "elbow": (2, lambda deg: 2048 + deg * TICKS_PER_DEG, (0, 25, -8, 40, 10))}


class Puppeteer:
    """Answers the prompts: moves the virtual servos by hand for the torque-off steps (`MOUNTS`), then
    `answers` (by the start of the prompt, "dry_run" or "write", a string or a list in turn) for the rest;
    records every prompt and line shown."""

    def __init__(self, bus, **answers):
        self.bus, self.answers, self.prompts, self.lines = bus, answers, [], []

    def ask(self, prompt):
        self.prompts.append(prompt)
        step, name = prompt.split(" ")[:2]
        if name in MOUNTS and step in ("Put", "Move", "Sweep"):
            servo, ticks, (rest, positive, *sweep) = MOUNTS[name]
            for deg in {"Put": [rest], "Move": [positive], "Sweep": sweep}[step]:
                self.bus.move_by_hand(servo, ticks(deg))
                if step == "Sweep":  # the sampler thread reads at 50 Hz meanwhile
                    until_sampled(self.bus)
            return ""
        key = {"Dry": "dry_run", "Write": "write"}[step]
        answer = self.answers[key]
        return answer.pop(0) if isinstance(answer, list) else answer

    def say(self, *args, **kwargs):
        self.lines.append(" ".join(str(a) for a in args))


def make_tapped(bus, made: list):
    """The CLI's backend factory on the test's bus; every backend it makes is appended to `made`."""
    def make(rig):
        made.append(TappedBackend(rig, bus.port))
        return made[-1]
    return make


def test_cli_yes_runs_the_dry_run_unasked_then_writes(rig_path, bus):
    made = []
    who = Puppeteer(bus)
    code = run_calibrate(cli_args(rig_path, yes=True), make_backend=make_tapped(bus, made), ask=who.ask,
                         say=who.say, clock=FastForwardClock())
    assert code == 0, who.lines
    assert not any(p.startswith(("Dry run", "Write")) for p in who.prompts)
    assert len(made) == 2 and made[1].rig.joints[0].servo.direction == -1  # the dry run ran on the new calibration
    assert made[1].stopped_with == "hold"  # arm3's on_stop, after the dry run
    new_rig = load_rig(rig_path)
    assert (new_rig.joints[0].servo.zero_ticks, new_rig.joints[0].servo.direction) == (TRUE_ZERO, -1)
    shoulder = goal_packets(made[1].wire)[1]
    lo, hi = np.degrees([new_rig.joints[0].lower, new_rig.joints[0].upper])
    assert_inside_range(shoulder, lo, hi, start_deg=LEFT_AT_DEG)
    assert_slow(shoulder, DRY_RUN_SPEED_FRACTION, SHOULDER_MAX_DPS, new_rig.dt)
    assert np.abs(true_deg(shoulder) - lo).min() < 0.1 and np.abs(true_deg(shoulder) - hi).min() < 0.1
    assert any("the dry run reached every pose" in line for line in who.lines)


def test_cli_no_dry_run_moves_nothing(rig_path, bus):
    made = []
    who = Puppeteer(bus, write="y")
    code = run_calibrate(cli_args(rig_path, no_dry_run=True), make_backend=make_tapped(bus, made),
                         ask=who.ask, say=who.say, clock=SimulatedClock())
    assert code == 0 and len(made) == 1  # only the torque-off calibration opened the servos
    assert not any(p.startswith("Dry run") for p in who.prompts)
    assert bus.servo(1).read(Item.TORQUE_ENABLE) == 0  # left limp, as calibration leaves it
    assert load_rig(rig_path).joints[0].servo.direction == -1
    assert any("no dry run (--no-dry-run)" in line for line in who.lines)


def test_cli_skip_and_quit_move_nothing_then_ask_before_writing(rig_path, bus):
    text = rig_path.read_text().replace("on_stop: hold", "on_stop: relax")
    rig_path.write_text(text)
    made = []
    who = Puppeteer(bus, dry_run=["s", "nonsense", "q"], write="y")
    code = run_calibrate(cli_args(rig_path, joints=("shoulder", "elbow")), make_backend=make_tapped(bus, made),
                         ask=who.ask, say=who.say, clock=SimulatedClock())
    assert code == 0, who.lines
    asked = [p for p in who.prompts if not p.startswith(("Put", "Move", "Sweep"))]
    assert asked[0].startswith("Dry run shoulder") and asked[1].startswith("Dry run elbow")
    assert asked[2] == "Dry run elbow: Enter = run, s = skip, q = stop "  # an answer it does not know: again
    assert asked[3].startswith("Write") and len(asked) == 4
    assert goal_packets(made[1].wire) == {}  # skipped and stopped: not one goal sent
    assert made[1].stopped_with == "relax"  # q applied on_stop
    assert [bus.servo(i).read(Item.TORQUE_ENABLE) for i in (1, 2, 3)] == [0, 0, 0]
    assert any("not dry-run: shoulder, elbow" in line for line in who.lines)
    written = load_rig(rig_path)
    assert [j.servo.direction for j in written.joints[:2]] == [-1, 1]


class CtrlCAt(FastForwardClock):
    """A clock on which the puppeteer presses Ctrl-C (a real SIGINT to this process) `at_ticks` into the
    dry run: counted in ticks, not seconds, so a loaded machine (late ticks shift the schedule) still
    stops it at the same command."""

    def __init__(self, at_ticks: int):
        super().__init__()
        self.at_ticks, self.ticks, self.fired = at_ticks, 0, False

    def sleep_until(self, t: float) -> None:
        super().sleep_until(t)
        self.ticks += 1
        if self.ticks > self.at_ticks and not self.fired:
            self.fired = True
            os.kill(os.getpid(), signal.SIGINT)


def test_cli_ctrl_c_during_the_dry_run_leaves_on_stop_and_the_rig_unchanged(rig_path, bus):
    text = rig_path.read_text().replace("on_stop: hold", "on_stop: relax")
    rig_path.write_text(text)
    made = []
    who = Puppeteer(bus, dry_run="")
    clock = CtrlCAt(150)  # 1.5 s of dry run
    before = signal.getsignal(signal.SIGINT)  # default_int_handler, or SIG_IGN when started in the background
    code = run_calibrate(cli_args(rig_path), make_backend=make_tapped(bus, made), ask=who.ask, say=who.say,
                         clock=clock)
    assert clock.fired and code == 128 + signal.SIGINT, (code, who.lines)
    assert any("stopped by signal 2" in line for line in who.lines)  # the dry run's brake, not a traceback
    assert rig_path.read_text() == text and not backup_path(rig_path).exists()
    assert made[1].stopped_with == "relax"
    assert [bus.servo(i).read(Item.TORQUE_ENABLE) for i in (1, 2, 3)] == [0, 0, 0]
    assert signal.getsignal(signal.SIGINT) is before  # StopSignals restored what was there
    shoulder = goal_packets(made[1].wire)[1]
    assert_slow(shoulder, DRY_RUN_SPEED_FRACTION, SHOULDER_MAX_DPS, made[1].rig.dt)
    assert abs(true_deg(shoulder[-1]) - LEFT_AT_DEG) > 5  # it was on its way when Ctrl-C came


# --- the state machine (issue 12): one order of steps, driven by the terminal wizard and the desk ----------

@settings(max_examples=40, deadline=None)
@given(zero=st.integers(1500, 2600), direction=st.sampled_from([-1, 1]), order=st.permutations(READINGS))
def test_wizard_takes_the_readings_in_any_order_and_proposes_the_hand_worked_calibration(zero, direction, order):
    steps = CalibrationWizard(load_rig(RIGS / "arm3.yaml")).begin("shoulder")
    ticks = lambda deg: zero + direction * deg * TICKS_PER_DEG  # how the horn is mounted
    values = {"rest": ticks(0), "positive": ticks(30), "sweep": [ticks(d) for d in np.linspace(-60, 80, 8)]}
    for k, step in enumerate(order):
        with pytest.raises(StepOrderError) as exc:
            steps.propose()
        assert exc.value.missing == tuple(r for r in READINGS if r not in order[:k])  # in step order
        assert str(exc.value) == f"calibration of shoulder needs step(s) {', '.join(exc.value.missing)} first"
        steps.mark(step, values[step])
    cal = steps.propose()
    # Reached -60..80 deg (the sweep's ends); the range whole degrees 3 inside: -57..77.
    assert (cal.zero_ticks, cal.direction, cal.range_deg) == (zero, direction, (-57, 77))
    assert cal.reached_deg == pytest.approx((-60, 80), abs=1e-9)
    steps.sweep([])  # an empty sweep (Enter pressed at once) is a sweep not taken
    with pytest.raises(StepOrderError, match=r"needs step\(s\) sweep first"):
        steps.propose()


ACTIONS = (*READINGS, "propose", "write", "dry_run")


@settings(max_examples=40, deadline=None)
@given(write_first=st.booleans(), actions=st.lists(st.sampled_from(ACTIONS), max_size=12))
def test_wizard_allows_a_step_exactly_when_the_steps_it_needs_are_done(write_first, actions):
    """Against a model of the diagram: propose after every reading, write once per proposal, the dry run after
    a proposal (the terminal) or after a write (the desk, write_first)."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "arm3.yaml"
        shutil.copy(RIGS / "arm3.yaml", path)
        wizard = CalibrationWizard(load_rig(path), write_first=write_first, hints={"write": "press 4 later"})
        assert wizard.missing("propose") == ["torque_off"]
        steps = wizard.begin("shoulder")
        values = {"rest": true_ticks(0), "positive": true_ticks(30), "sweep": [true_ticks(-60), true_ticks(80)]}
        taken, proposed, unwritten, written = set(), False, False, False
        for action in actions:
            if action in READINGS:
                steps.mark(action, values[action])
                taken.add(action)
                continue
            allowed = {"propose": taken == set(READINGS), "write": unwritten,
                       "dry_run": written if write_first else proposed}[action]
            assert (wizard.missing(action) == []) == allowed, action
            run = {"propose": wizard.propose, "write": wizard.write,
                   "dry_run": lambda: wizard.dry_run(None, "shoulder")}[action]
            if not allowed:
                with pytest.raises(StepOrderError) as exc:
                    run()  # nothing touched: the dry run raises before it looks at the backend
                assert exc.value.step == action and exc.value.missing
                assert action != "write" or str(exc.value) == "press 4 later"  # the front end's own words
            elif action == "dry_run":
                new_rig = wizard.checked_rig  # the rig the dry run would drive, built once
                assert new_rig is wizard.checked_rig
                assert (new_rig.joints[0].servo.zero_ticks, new_rig.joints[0].servo.direction) == (TRUE_ZERO, -1)
            else:
                run()
                proposed = proposed or action == "propose"
                unwritten, written = action == "propose", written or action == "write"
        assert (path.read_text() != (RIGS / "arm3.yaml").read_text()) == written
        assert backup_path(path).exists() == written


def test_wizard_terminal_order_dry_runs_the_proposal_before_writing_it(rig_path):
    old = rig_path.read_text()
    wizard = CalibrationWizard(load_rig(rig_path))
    steps = wizard.begin("elbow")
    for step, deg in (("rest", 0), ("positive", 25), ("sweep", [-8, 40])):
        ticks = 2048 + np.asarray(deg, dtype=float) * TICKS_PER_DEG  # the elbow is mounted as the rig says
        steps.mark(step, ticks)
    assert wizard.propose()["elbow"].range_deg == (-5, 37)  # -8..40 reached, 3 deg inside
    assert "range_deg: [-5, 37]" in wizard.diff and rig_path.read_text() == old
    new_rig = wizard.checked_rig
    backend = DryBackend(new_rig)
    backend.open()
    report = wizard.dry_run(backend, "elbow", clock=SimulatedClock())
    assert report.ok and wizard.reports == {"elbow": report} and rig_path.read_text() == old
    assert [leg.pose for leg in report.legs] == ["rest", "min", "max", "rest"]
    wizard.write()
    assert load_rig(rig_path).joints[1].lower == pytest.approx(math.radians(-5))
    assert backup_path(rig_path).read_text() == old
