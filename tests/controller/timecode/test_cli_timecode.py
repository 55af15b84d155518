"""`play`'s timecode options: bad ones are one line and exit 2 before anything opens; --send-osc on the wire."""

from __future__ import annotations

import socket
import struct
from pathlib import Path

import pytest

from controller.cli import main

ROOT = Path(__file__).resolve().parents[3]
WAVE = str(ROOT / "configs" / "shows" / "wave.yaml")


@pytest.mark.parametrize("argv, says", [
    (["--chase", "smpte"], "--chase: 'smpte': give mtc[:PORT] or osc[:[HOST:]PORT]"),
    (["--chase", "osc:127.0.0.1:port"], "--chase: 'osc:127.0.0.1:port': the port must be a number 0..65535"),
    (["--chase", "osc:0", "--fast", "--backend", "sim"], "--fast: not with --chase"),
    (["--chase", "osc:0", "--speed", "2"], "--speed: not with --chase"),
    (["--chase", "osc:0", "--from", "1"], "--from: not with --chase"),
    (["--chase", "osc:0", "--freewheel", "0"], "--freewheel: 0 must be more than 0 s"),
    (["--chase", "osc:0", "--lock-frames", "0"], "--lock-frames: 0 must be 1 or more"),
    (["--cue", "1=4"], "--cue: only with --chase osc"),
    (["--chase", "mtc", "--cue", "1=4"], "--cue: only with --chase osc"),
    (["--chase", "osc:0", "--cue", "1"], "--cue: '1': give N=SECONDS"),
    (["--send-osc", "9000"], "--send-osc: '9000': give HOST:PORT"),
    (["--send-osc", "localhost:x"], "--send-osc: 'localhost:x': the port must be a number"),
    (["--send-osc", "localhost:9000", "--osc-rate", "0"], "--osc-rate: 0 must be a positive number"),
])
def test_a_bad_timecode_option_is_one_line_and_exit_2(argv, says, capsys):
    assert main(["play", WAVE, "--backend", "dry", *argv]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err


def test_a_show_with_sound_cannot_chase_unless_silent(tmp_path, capsys):
    show = tmp_path / "sound.yaml"  # talk's sound without its jaw's from_audio (which takes seconds to make)
    show.write_text(f"name: sound\nrig: {ROOT / 'configs' / 'rigs' / 'arm3.yaml'}\n"
                    f"audio: {{file: {ROOT / 'configs' / 'audio' / 'line.wav'}}}\n"
                    "tracks:\n  shoulder:\n    keys: [[0, 0], [1, 10]]\n")
    assert main(["play", str(show), "--chase", "osc:0"]) == 2
    assert "has sound, which cannot follow a master; add --no-audio" in capsys.readouterr().err


def test_a_port_in_use_is_exit_2_and_nothing_moved(capsys):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as taken:
        taken.bind(("127.0.0.1", 0))
        port = taken.getsockname()[1]
        assert main(["play", WAVE, "--backend", "dry", "--quiet", "--chase", f"osc:127.0.0.1:{port}"]) == 2
    err = capsys.readouterr().err
    assert f"cannot listen on 127.0.0.1:{port}" in err and "ticks" not in err


def test_send_osc_puts_every_tick_s_time_on_the_wire_then_stop(capsys):
    """A --fast dry run as the master: one /puppetrig/time a tick (float32 per OSC 1.0, parsed here by hand),
    rising by the tick, the soft start's negative times first, and /puppetrig/stop at the end."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as listener:
        listener.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 21)
        listener.bind(("127.0.0.1", 0))
        listener.settimeout(10.0)
        host, port = listener.getsockname()
        assert main(["play", WAVE, "--backend", "dry", "--fast", "--quiet", "--to", "1",
                     "--send-osc", f"{host}:{port}"]) == 0
        packets = []
        while not packets or not packets[-1].startswith(b"/puppetrig/stop"):
            packets.append(listener.recv(1024))
    times = []
    for p in packets[:-1]:
        assert p[:20] == b"/puppetrig/time\0,f\0\0"
        times.append(struct.unpack(">f", p[20:24])[0])
    assert times[-1] == pytest.approx(1.0, abs=1e-6) and times[0] <= 0.0
    assert all(b - a == pytest.approx(0.01, abs=1e-5) for a, b in zip(times, times[1:]))
