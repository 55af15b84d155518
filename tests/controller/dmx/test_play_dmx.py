"""`puppetrig play SHOW --backend mock --dmx artnet:127.0.0.1:PORT` end to end, in a subprocess: the eye LEDs'
frames on the wire follow the show, and the last frames are blackout, whether the show ends or is stopped."""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import DEADLINE_S, ROOT, receive, receive_all
from .packets import parse_artdmx

SHOW = ROOT / "configs" / "shows" / "glance_eyes.yaml"
PLAY = [str(Path(sys.executable).with_name("puppetrig")), "play", str(SHOW), "--backend", "mock", "--quiet"]
FINAL_REPEATS = 3


def _blackout(p) -> bool:
    return not any(p.data)


@pytest.mark.slow
def test_play_sends_the_eye_leds_and_ends_in_blackout(receiver):
    host, port = receiver.getsockname()
    run = subprocess.run(PLAY + ["--from", "6", "--to", "7", "--dmx", f"artnet:{host}:{port}"], cwd=ROOT,
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    packets = [parse_artdmx(p) for p in receive_all(receiver)]
    assert len(packets) > FINAL_REPEATS and {p.port_address for p in packets} == {0}
    assert [p.sequence for p in packets] == list(range(1, len(packets) + 1))
    show, final = packets[:-FINAL_REPEATS], packets[-FINAL_REPEATS:]
    # glance_eyes between 6 and 7 s, read off the file: both eyes 160, stepped down to 60 from 6.6 to 6.8 s;
    # the brow light holds 0.2 of full (51) from 3.85 to 8.5 s; nothing else is patched
    # (the dip shows unless a stall of 0.2 s skips it, which only a choked machine does: not asserted)
    seen = {tuple(p.data[:3]) for p in show}
    assert (160, 160, 51) in seen and seen <= {(160, 160, 51), (60, 60, 51)}, seen
    assert all(not any(p.data[3:]) for p in show)
    assert all(_blackout(p) for p in final)
    assert f"DMX: {len(packets)} frames to artnet {host}:{port}" in run.stdout


@pytest.mark.slow
def test_ctrl_c_leaves_the_lights_dark(receiver):
    host, port = receiver.getsockname()
    proc = subprocess.Popen(PLAY + ["--from", "1.1", "--dmx", f"artnet:{host}:{port}"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        first = parse_artdmx(receive(receiver, 1)[0])  # the player is running: its Ctrl-C handler is set
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=DEADLINE_S * 3)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signal.SIGINT, err
    packets = [first] + [parse_artdmx(p) for p in receive_all(receiver)]
    assert tuple(first.data[:2]) == (255, 255)  # the eyes at full from 1.1 s
    assert all(_blackout(p) for p in packets[-FINAL_REPEATS:])
    assert not any(_blackout(p) for p in packets[:-FINAL_REPEATS])
