"""`play --backend mock` under SIGTERM to its whole process group (issue 15).

`timeout` and systemd signal the whole group. The emulator process runs in a session of its own, so the
signal reaches only the player, which brakes and applies the rig's on_stop on servos that still answer:
exit 143, "servos left in hold". The emulator goes when its parent does, however the parent ends.
Each test waits on what the processes say (a log growing, a pid line), never on a sleep.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

from .test_interruptions import DEADLINE_S, _finish, _long_show, _poll, _start


@pytest.mark.slow
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_play_mock_signalled_as_a_group_applies_on_stop_and_exits_128_plus_the_signal(tmp_path, sig):
    log = tmp_path / "play.csv"
    proc = _start(["play", _long_show(tmp_path), "--backend", "mock", "--log", log, "--quiet"], tmp_path)
    # Rows in the log: the bus is open and the show runs (past open, in or after the soft start).
    _poll(lambda: log.exists() and log.read_text().count("\n") > 20, proc, "a growing log")
    os.killpg(proc.pid, sig)
    out, err = _finish(proc)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err, err
    assert f"stopped by signal {int(sig)}" in out + err and "servos left in hold" in out + err, err


_PARENT = textwrap.dedent("""
    import sys
    from sim.virtual_bus import VirtualBus
    bus = VirtualBus({1: "XM430-W350"}).start()
    print(bus.pid, flush=True)
    sys.stdin.read()  # until killed
""")


def _gone(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as stat:
            return stat.read().split(")")[-1].split()[0] == "Z"  # a zombie has exited
    except FileNotFoundError:
        return True


@pytest.mark.slow
def test_the_emulator_has_its_own_group_and_exits_when_its_parent_is_killed():
    parent = subprocess.Popen([sys.executable, "-c", _PARENT], stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                              start_new_session=True, cwd=os.getcwd())
    try:
        line = parent.stdout.readline()  # the emulator reported ready
        assert line.strip().isdigit(), line
        emulator = int(line)
        assert os.getpgid(emulator) != os.getpgid(parent.pid)  # a group signal misses it
        os.killpg(parent.pid, signal.SIGKILL)  # no clean close: the pipe just closes
        parent.wait(DEADLINE_S)
        end = time.monotonic() + DEADLINE_S
        while not _gone(emulator):
            assert time.monotonic() < end, f"emulator {emulator} outlived its parent by {DEADLINE_S:g} s"
            time.sleep(0.01)  # polling, not synchronisation: the condition decides
    finally:
        if parent.poll() is None:
            parent.kill()
            parent.wait()
