"""controller/stream.py: the one command stream (issue 12). Start, tick order, schedule, brake, stop."""

import ast
import math
from pathlib import Path

import numpy as np
import pytest

from controller.backend import BackendError, DryBackend
from controller.clock import SimulatedClock
from controller.safety import StartRefused, check_commands, limits_of
from controller.stream import CommandStream
from kinematics import load_rig

from ..kinematics.rigs import CONFIGS

ROOT = CONFIGS.parent
ARM3 = CONFIGS / "rigs" / "arm3.yaml"


class Analyser(DryBackend):
    """A dry backend that logs every call in order, like a logic analyser on the bus."""

    def __init__(self, rig, start=None):
        super().__init__(rig, start)
        self.calls: list[tuple] = []

    def advance(self, t_s):
        self.calls.append(("advance", t_s))

    def read_state(self):
        self.calls.append(("read",))
        return super().read_state()

    def write_goals(self, angles):
        self.calls.append(("write", np.array(angles)))
        super().write_goals(angles)


@pytest.fixture
def arm3():
    return load_rig(ARM3)


def opened(rig, start=None):
    backend = Analyser(rig, start)
    backend.open()
    return backend


def test_a_tick_advances_reads_limits_then_writes(arm3):
    clock = SimulatedClock(5.0)
    backend = opened(arm3, start=[0.1, -0.2, 0.0])
    stream = CommandStream(arm3, backend, clock)
    np.testing.assert_array_equal(stream.start(), [0.1, -0.2, 0.0])
    backend.calls.clear()
    clock.sleep_until(5.02)
    command = stream.tick(np.array([1.0, 1.0, 1.0]))
    assert [c[0] for c in backend.calls] == ["advance", "read", "write"]
    assert backend.calls[0][1] == pytest.approx(0.02)  # clock seconds since the start
    # One tick from rest can move by at most max_accel * dt^2 (the velocity may change by a * dt).
    step = np.abs(command - [0.1, -0.2, 0.0])
    assert np.all(step <= arm3.max_accel * arm3.dt**2 * (1 + 1e-12))
    np.testing.assert_array_equal(backend.calls[2][1], command)


def test_the_start_refuses_a_pose_far_outside_and_writes_nothing(arm3):
    backend = opened(arm3, start=[math.radians(150), 0.0, 0.0])  # the shoulder's range is +-90
    stream = CommandStream(arm3, backend, SimulatedClock())
    with pytest.raises(StartRefused, match="joint shoulder .* reads 150.0 deg"):
        stream.start()
    assert not [c for c in backend.calls if c[0] == "write"]


def test_a_feasible_path_passes_unchanged_and_every_command_is_within_the_limits(arm3):
    clock = SimulatedClock()
    backend = opened(arm3, start=[0.3, 0.2, -0.1])
    stream = CommandStream(arm3, backend, clock)
    present = stream.start()
    path = stream.soft_start(np.array([-0.5, 1.0, 0.4]))
    commands = []
    for row in path:
        stream.wait()
        commands.append(stream.tick(row))
    np.testing.assert_allclose(commands, path, rtol=0, atol=1e-12)
    assert check_commands(np.array(commands), limits_of(arm3), arm3.dt, present) == []


def test_late_ticks_skip_or_shift(arm3):
    for on_late, expected in (("skip", (3, 2)), ("shift", (1, 0))):
        clock = SimulatedClock()
        stream = CommandStream(arm3, opened(arm3), clock, on_late=on_late)
        stream.start()
        assert stream.wait().index == 0
        clock.t += 3.5 * arm3.dt  # the machine stalled: tick 1 starts 2.5 ticks late
        tick = stream.wait()
        assert (tick.index, tick.skipped) == expected
        assert tick.late
        following = stream.wait()
        assert following.index == tick.index + 1 and following.lateness_s == 0.0


def test_skipping_never_passes_the_last_tick(arm3):
    clock = SimulatedClock()
    stream = CommandStream(arm3, opened(arm3), clock)
    stream.start()
    clock.t += 50 * arm3.dt
    assert stream.wait(last=7).index == 7


def test_brake_stops_inside_the_acceleration_limit(arm3):
    clock = SimulatedClock()
    backend = opened(arm3)
    stream = CommandStream(arm3, backend, clock)
    present = stream.start()
    commands = []
    for _ in range(40):  # get every joint moving fast
        stream.wait()
        commands.append(stream.tick(arm3.upper))
    assert np.abs(stream.limiter.velocity).min() > 0
    braked = []
    n = stream.brake(on_tick=lambda tick, command: braked.append(command))
    assert n == len(braked) > 0
    assert np.all(np.abs(stream.limiter.velocity) < 1e-9)
    assert check_commands(np.array(commands + braked), limits_of(arm3), arm3.dt, present) == []
    assert np.all(np.array(braked) <= arm3.upper)


def test_a_limp_joint_follows_the_hand_and_the_others_go_on(arm3):
    backend = opened(arm3)
    stream = CommandStream(arm3, backend, SimulatedClock())
    stream.start()
    backend.torque(np.array([False, True, False]), False)
    backend.position[1] = 0.7  # the hand moves the elbow
    command = stream.tick(np.array([0.01, -0.5, 0.01]), hand=np.array([False, True, False]))
    assert command[1] == 0.7 and stream.limiter.velocity[1] == 0.0
    assert command[0] > 0 and command[2] > 0


def test_stop_applies_on_stop_and_a_dead_bus_is_reported_not_raised(arm3):
    backend = opened(arm3)
    stream = CommandStream(arm3, backend, SimulatedClock())
    assert stream.stop("relax") is None and backend.events[-1] == "relax"

    class Dead(DryBackend):
        def hold(self):
            raise BackendError("the port is gone")

    assert CommandStream(arm3, Dead(arm3), SimulatedClock()).stop("hold") == "the port is gone"


def test_on_late_must_be_known(arm3):
    with pytest.raises(ValueError, match="on_late must be one of skip, shift"):
        CommandStream(arm3, DryBackend(arm3), SimulatedClock(), on_late="burst")


def test_nothing_but_the_stream_writes_goals():
    """DESIGN.md: every path to the servos goes through CommandStream; a backend may wrap its parent's."""
    writers = []
    for top in ("controller", "sim", "skin_preview", "kinematics"):
        for path in sorted((ROOT / top).rglob("*.py")):
            tree = ast.parse(path.read_text(encoding="utf-8"))
            for fn in ast.walk(tree):
                if not isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
                    continue
                for node in ast.walk(fn):
                    if (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                            and node.func.attr == "write_goals" and fn.name != "write_goals"):
                        writers.append(f"{path.relative_to(ROOT)}:{node.lineno} in {fn.name}")
    assert writers == ["controller/stream.py:" + str(_stream_write_line()) + " in tick"]


def _stream_write_line() -> int:
    text = (ROOT / "controller" / "stream.py").read_text(encoding="utf-8").splitlines()
    return next(i for i, line in enumerate(text, 1) if "self.backend.write_goals(" in line)


def test_the_stream_does_no_io_of_its_own():
    """The bake runs the stream offline: it imports no clock, file, socket or signal module of its own."""
    tree = ast.parse(Path(ROOT / "controller" / "stream.py").read_text(encoding="utf-8"))
    imported = {alias.name.split(".")[0] for node in ast.walk(tree) if isinstance(node, ast.Import)
                for alias in node.names}
    imported |= {node.module.split(".")[0] for node in ast.walk(tree)
                 if isinstance(node, ast.ImportFrom) and node.module}
    assert not imported & {"time", "os", "io", "socket", "signal", "threading", "serial", "csv", "pathlib"}
