"""The baked POSIX player's inputs against `sim.VirtualBus`: the serial trigger, the stop input on standard input
and as SIGTERM, and a looping show. Each waits for the player's own stderr lines (events), never for time."""

from __future__ import annotations

import signal
import subprocess
import time

import pytest

from controller.dynamixel.tables import Item
from controller.show import load_show
from sim.virtual_bus import VirtualBus
from tests.bake.test_player_bus import DEADLINE_S, WAVE, build

pytestmark = pytest.mark.slow


class Running:
    """The player on the bus, its stderr read line by line up to an event."""

    def __init__(self, binary, bus, *args):
        self.process = subprocess.Popen([str(binary), "--port", bus.port, *args], stdin=subprocess.PIPE,
                                        stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []

    def wait_for(self, start: str) -> None:
        deadline = time.monotonic() + DEADLINE_S
        while time.monotonic() < deadline:
            line = self.process.stderr.readline()
            self.lines.append(line)
            if line.startswith(start) or not line:
                break
        assert self.lines[-1].startswith(start), self.lines

    def send(self, text: str) -> None:
        self.process.stdin.write(text)
        self.process.stdin.flush()

    def finish(self) -> tuple[int, str]:
        try:
            status = self.process.wait(timeout=DEADLINE_S)
            return status, "".join(self.lines) + self.process.stderr.read()
        finally:
            if self.process.poll() is None:
                self.process.kill()
                self.process.wait()


@pytest.fixture(scope="module")
def wave():
    return load_show(WAVE)


def test_serial_trigger_waits_holding_then_plays(wave, tmp_path):
    binary = build(wave, tmp_path / "serial", trigger="serial")
    with VirtualBus.from_rig(wave.rig) as bus:
        player = Running(binary, bus, "--sim-clock")
        player.wait_for("ready:")
        assert bus.servo(1).read(Item.TORQUE_ENABLE) == 1  # holding its pose while it waits
        player.send("g\n")
        player.wait_for("soft start:")
        status, stderr = player.finish()
    assert status == 0 and "show end: 651 ticks sent" in stderr, stderr


@pytest.mark.parametrize("how, exit_status", [("s", 0), ("SIGTERM", 128 + signal.SIGTERM)])
def test_stop_input_in_real_time_brakes_and_holds(wave, tmp_path, how, exit_status):
    binary = build(wave, tmp_path / "stop")
    with VirtualBus.from_rig(wave.rig) as bus:
        player = Running(binary, bus)
        player.wait_for("show:")
        if how == "s":
            player.send("s\n")
        else:
            player.process.send_signal(signal.SIGTERM)
        player.wait_for("stop input at show tick")
        status, stderr = player.finish()
        assert [bus.servo(i).read(Item.TORQUE_ENABLE) for i in (1, 2, 3)] == [1, 1, 1]
    assert status == exit_status and "on_stop: hold" in stderr and "show end" not in stderr, stderr


def test_a_looped_show_plays_again_until_stopped(wave, tmp_path):
    binary = build(wave, tmp_path / "loop", loop=True)
    with VirtualBus.from_rig(wave.rig) as bus:
        player = Running(binary, bus, "--sim-clock")
        player.wait_for("show end:")
        player.wait_for("show:")  # the second pass
        player.send("s\n")
        player.wait_for("on_stop:")
        status, stderr = player.finish()
    assert status == 0, stderr
