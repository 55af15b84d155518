"""`check` and `play` of a show with `audio:`: what check reports, bad audio as one line and exit 2 before
anything moves, and play on miniaudio's null device and with --no-audio (issue 13)."""

import csv
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import soundfile
import yaml

from controller.backend import DryBackend
from controller.clock import SimulatedClock
from controller.cli import main
from controller.player import Player
from controller.show import load_show

from .test_decode import bad_files

ROOT = Path(__file__).resolve().parents[3]
ARM3 = ROOT / "configs" / "rigs" / "arm3.yaml"
EXE = Path(sys.executable).with_name("puppetrig")


def write_show(folder: Path, audio: dict | None, last_key_s: float = 1.0, name: str = "s.yaml") -> Path:
    spec = {"name": "talk", "rig": str(ARM3),
            "tracks": {"shoulder": {"keys": [[0, 0], [last_key_s / 2, 10], [last_key_s, 0]]}}}
    if audio is not None:
        spec["audio"] = audio
    path = folder / name
    path.write_text(yaml.safe_dump(spec))
    return path


def write_line(folder: Path, seconds: float, rate: int = 22050, channels: int = 2, name="line.wav") -> Path:
    t = np.arange(int(seconds * rate)) / rate
    soundfile.write(folder / name, np.repeat(0.2 * np.sin(2 * np.pi * 200 * t)[:, None], channels, 1), rate)
    return folder / name


def test_check_reports_the_sound_and_where_it_and_the_keys_end(tmp_path, capsys):
    write_line(tmp_path, 1.5)
    assert main(["check", str(write_show(tmp_path, {"file": "line.wav", "offset_s": 0.25}, last_key_s=1.0))]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "audio line.wav: 1.50 s, 22050 Hz, 2 channels; plays at show time 0.25 .. 1.75 s" in out
    assert "the audio runs to 1.75 s, past the last key at 1 s" in out
    assert "past the end of the audio" not in out
    assert main(["check", str(write_show(tmp_path, {"file": "line.wav"}, last_key_s=3.0))]) == 0
    out = " ".join(capsys.readouterr().out.split())
    assert "keys run to 3 s, past the end of the audio at 1.50 s" in out
    assert "past the last key" not in out
    assert main(["check", str(write_show(tmp_path, {"file": "line.wav"}, last_key_s=1.5))]) == 0
    assert "warning" not in capsys.readouterr().out


def test_bad_audio_is_one_line_and_exit_2_for_check_and_play(tmp_path, capsys):
    for name, (path, words) in bad_files(tmp_path).items():
        show = write_show(tmp_path, {"file": path.name})
        log = tmp_path / "log.csv"
        for argv in (["check", str(show)], ["check", str(show), "--sim"],
                     ["play", str(show), "--log", str(log), "--quiet"]):
            assert main(argv) == 2, (name, argv)
            captured = capsys.readouterr()
            (line,) = captured.err.strip().splitlines()
            assert line.startswith("s.yaml: audio.file: ") and words in line, (name, line)
            assert captured.out == ""
            assert not log.exists()  # the player never opened: nothing played, nothing moved


def test_a_show_with_sound_plays_at_speed_1_only(tmp_path, capsys):
    write_line(tmp_path, 1.0)
    show = write_show(tmp_path, {"file": "line.wav"})
    assert main(["play", str(show), "--speed", "2", "--quiet"]) == 2
    assert "--speed: 2: a show with sound plays at speed 1" in capsys.readouterr().err


def test_fast_runs_ignore_the_sound(tmp_path, capsys):
    # No sound device is opened (this machine has none): --fast plays the motion on the simulated clock.
    write_line(tmp_path, 0.5)
    show = write_show(tmp_path, {"file": "line.wav"}, last_key_s=0.5)
    assert main(["play", str(show), "--fast", "--quiet"]) == 0
    assert "talk: finished at show time 0.50 s" in capsys.readouterr().out


def test_no_sound_device_is_one_line_and_exit_2(tmp_path):
    write_line(tmp_path, 0.5)
    show = write_show(tmp_path, {"file": "line.wav"}, last_key_s=0.5)
    run = subprocess.run([EXE, "play", str(show), "--quiet"], capture_output=True, text=True, timeout=60)
    if run.returncode == 0:
        pytest.skip("this machine has a sound device")
    assert run.returncode == 2
    (line,) = run.stderr.strip().splitlines()  # ALSA's own screenful is kept off the terminal
    assert line.startswith("no sound device to play s.yaml's audio on") and "--no-audio" in line


def test_the_sound_stops_with_the_motion_on_a_stop_request(tmp_path):
    show = load_show(write_show(tmp_path, None, last_key_s=2.0))
    writes, ends, starts = [], [], []

    class Counting(DryBackend):
        def write_goals(self, angles):
            super().write_goals(angles)
            writes.append(angles)

    def on_tick(report, show_t):
        if show_t >= 0.5:
            player.stop_request.signum = signal.SIGINT  # what the SIGINT handler sets

    player = Player(show, Counting(show.rig), clock=SimulatedClock(), on_tick=on_tick,
                    on_show_start=lambda clock_t, show_t: starts.append((clock_t, show_t)),
                    on_show_end=lambda: ends.append(len(writes)))
    report = player.run()
    assert report.stopped_by == signal.SIGINT
    assert starts == [(pytest.approx(report.soft_start_ticks * 0.01), 0.0)]
    assert ends == [report.ticks]  # muted on the tick the stop was seen, before the first braking tick
    assert len(writes) > report.ticks  # ... and the brake came after


def _log_rows(log: Path):
    with open(log) as f:
        return list(csv.DictReader(f))


@pytest.mark.slow
@pytest.mark.parametrize("backend,extra", [("sim", ["--no-audio"]), ("sim", ["--audio-device", "null"]),
                                           ("mock", ["--audio-device", "null"])])
def test_play_with_sound_on_the_null_device_or_without(tmp_path, backend, extra):
    write_line(tmp_path, 0.6, rate=48000, channels=1)
    show = write_show(tmp_path, {"file": "line.wav", "offset_s": 0.1}, last_key_s=0.6)
    log = tmp_path / "log.csv"
    run = subprocess.run([EXE, "play", str(show), "--backend", backend, "--log", str(log), "--quiet", *extra],
                         capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert "talk: finished at show time 0.60 s" in run.stdout
    t = np.array([float(r["t_s"]) for r in _log_rows(log)])
    assert t[-1] == pytest.approx(0.6) and np.all(np.diff(t) > 0)


@pytest.mark.slow
def test_sigterm_stops_sound_and_motion_on_the_null_device(tmp_path):
    write_line(tmp_path, 8.0, rate=48000, channels=1)
    show = write_show(tmp_path, {"file": "line.wav"}, last_key_s=8.0)
    log = tmp_path / "log.csv"
    proc = subprocess.Popen([EXE, "play", str(show), "--audio-device", "null", "--log", str(log), "--quiet"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 30
    while not (log.exists() and log.read_text().count("\n") > 40) and time.monotonic() < deadline:
        time.sleep(0.02)  # polling for the player to be under way, not timing it
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=30)
    assert proc.returncode == 143, err
    assert "stopped by signal 15" in out
    assert float(_log_rows(log)[-1]["t_s"]) < 8.0


def test_list_audio_devices_lists_or_says_there_are_none(capsys):
    assert main(["play", "--list-audio-devices"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out and (out[0].startswith("0: ") or out[0].startswith("no sound outputs found"))


def test_check_sim_plot_draws_the_waveform_under_the_joints(tmp_path, capsys):
    import matplotlib.image

    write_line(tmp_path, 1.0)
    silent, talking = tmp_path / "silent.png", tmp_path / "talking.png"
    assert main(["check", str(write_show(tmp_path, None, name="q.yaml")), "--sim", "--plot", str(silent)]) == 0
    assert main(["check", str(write_show(tmp_path, {"file": "line.wav"})), "--sim", "--plot", str(talking)]) == 0
    capsys.readouterr()
    h_silent, h_talking = (matplotlib.image.imread(p).shape[0] for p in (silent, talking))
    assert h_talking - h_silent == pytest.approx(1.2 * 110, abs=2)  # the 1.2-inch strip at 110 dpi
