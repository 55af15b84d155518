"""Live shows with their sound (issue 13): the soundtrack starts on the show's first frame, the frames follow the
sound device's clock, and anything that interrupts the show mutes it; the desk's show button and the CLI's
loading and device choice. No sound card: a `FakeDevice` on simulated time (tests/controller/audio), whose
``played(h)`` is the truth, and miniaudio's null device for the CLI."""

from __future__ import annotations

import queue
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from controller.audio.clock import AudioClock
from controller.audio.soundtrack import Soundtrack
from controller.backend import DryBackend
from controller.cli.shows import load_show_for_cli
from controller.live.controller import LiveController
from controller.live.sound import Channel, LiveSound
from kinematics import ConfigError, load_rig

from .audio.fake_device import FakeDevice, SimHost, show_of_length

ROOT = Path(__file__).resolve().parents[2]
ARM3 = ROOT / "configs/rigs/arm3.yaml"
HEAD = ROOT / "configs/rigs/head.yaml"
TALK = ROOT / "configs/shows/talk.yaml"  # a jaw made `from_audio`, sound at show time 0.5 s
EXE = Path(sys.executable).with_name("puppetrig")
RATE = 48_000


def ramp(seconds: float, sign: int = 1) -> Soundtrack:
    """A soundtrack whose sample i is i + 1 (times `sign`): what it renders says which sample plays; 0: silence."""
    n = int(seconds * RATE)
    return Soundtrack(samples=(sign * np.arange(1, n + 1, dtype=np.float32))[:, None], rate=RATE, offset_s=0.0)


class Rig:
    """A live controller on simulated time with a fake sound device whose crystal runs `error` fast."""

    def __init__(self, tmp_path, seconds: float = 4.0, error: float = 0.0, others=()):
        self.host = SimHost()
        self.clock = AudioClock(RATE, host=self.host)
        self.channel = Channel(RATE, 1)
        self.device = RenderingDevice(self.host, self.clock, self.channel, rate=RATE, error=error,
                                      blocks=(256, 1024), buffer=2048, jitter_s=0.004, seed=3)
        self.show = show_of_length(tmp_path, seconds, ARM3)
        self.tracks = {self.show.name: ramp(seconds + 1)}
        rig = self.show.rig
        self.ctl = LiveController(rig, DryBackend(rig), clock=self.host, input_timeout_s=10.0)
        self.ctl.shows[self.show.name] = self.show
        for name, track in others:
            self.ctl.shows[name] = replace(self.show, name=name)
            self.tracks[name] = track
        self.sound = Spy(self.clock, self.channel, self.tracks, rig.dt)
        self.ctl.sound = self.sound
        self.device.start()
        self.ctl.open()

    def playing_sample(self) -> float:
        """The value of the sample the DAC plays now (0: silence), as the device rendered it."""
        return self.device.heard(self.host.now())

    def goes_silent(self) -> bool:
        """Every block the device renders from now on is silence, and within 0.1 s (longer than its buffer and
        a block, 64 ms) the DAC plays silence."""
        mark = len(self.device.blocks_out)
        self.host.sleep_until(self.host.now() + 0.1)  # the device's callbacks come meanwhile
        return not np.concatenate(self.device.blocks_out[mark:]).any() and self.playing_sample() == 0

    def ticks(self, n: int) -> None:
        """`n` control ticks, each at its deadline on the simulated host (the device's callbacks fire between)."""
        for _ in range(n):
            self.host.sleep_until(self.host.now() + self.ctl.dt)
            self.ctl.tick()

    def tick_until(self, condition, most: int = 2000) -> None:
        for _ in range(most):
            if condition():
                return
            self.ticks(1)
        raise AssertionError("the condition never came true")


class RenderingDevice(FakeDevice):
    """The fake DAC, rendering each block from `channel` when its callback comes (as `Playback` does), so
    `heard(h)` is the sample it plays at host time h: what was rendered then, not what would be now."""

    def __init__(self, host, clock, channel, **kw):
        super().__init__(host, clock, **kw)
        self.channel, self.blocks_out = channel, []

    def _render(self) -> None:
        done = sum(len(b) for b in self.blocks_out)
        self.blocks_out.append(self.channel.render(done, self.delivered - done)[:, 0])

    def start(self) -> None:
        super().start()
        self._render()

    def _callback(self, a: float) -> None:
        super()._callback(a)
        self._render()

    def heard(self, h: float) -> float:
        return float(np.concatenate(self.blocks_out)[int(self.played(h))])


class Spy(LiveSound):
    """Records, for every show tick, the host time, the row commanded and its lead; and where the sound was placed."""

    def __init__(self, *args):
        super().__init__(*args)
        self.rows, self.placed = [], []
        play = self.channel.play

        def placing(track, clock_t):
            self.placed.append((clock_t, self.clock.host.now()))
            play(track, clock_t)
        self.channel.play = placing

    def frame(self, profile, i):
        row = super().frame(profile, i)
        if self.playing:
            self.rows.append((self.clock.host.now(), row, len(profile)))
        return row

    def arm(self, profile, name, lead):
        self.lead = lead
        super().arm(profile, name, lead)


def test_the_sound_starts_on_the_first_frame_and_the_frames_follow_its_clock(tmp_path):
    # The device's crystal runs 0.5 % fast: over 4 s the sound gets 20 ms (2 ticks) ahead of the tick count, so
    # frames counted by ticks would be off by 2; locked to the sound they stay within one tick.
    r = Rig(tmp_path, seconds=4.0, error=0.005)
    assert r.ctl.play(r.show.name)
    r.tick_until(lambda: r.ctl.state().playing != "")
    r.tick_until(lambda: r.ctl.state().playing == "")
    dt, lead = r.ctl.dt, r.sound.lead
    host_t, row, n = np.array(r.sound.rows).T
    heard = np.array([r.device.heard(h) for h in host_t])  # sample i + 1 of the sound, 0: silence
    assert row[-1] == n[-1] - 1  # to the last frame
    sounding = heard > 0
    first = int(np.argmax(sounding))
    # The sound starts from its first sample, not clipped by what the device had rendered before it was placed,
    # and on the first frame: the tick it is first heard commands the first frame (or the next).
    rendered = np.concatenate(r.device.blocks_out)
    assert rendered[rendered > 0][0] == 1
    assert heard[first] <= RATE * dt and row[first] - lead in (0, 1)
    assert np.all(row[:first] <= lead)  # the soft start, then the first frame held until its sound
    # Every show tick commands the frame of the sound the DAC plays, within one tick.
    commanded_s = (row[sounding] - lead) * dt
    playing_s = (heard[sounding] - 1) / RATE
    assert np.max(np.abs(commanded_s - playing_s)) <= dt
    counted_s = np.arange(sounding.sum()) * dt  # what one row a tick from the first frame would have commanded
    assert np.max(np.abs(counted_s - playing_s)) > 1.5 * dt  # so the lock is what keeps it within a tick
    r.ticks(1)
    assert not r.sound.playing and r.goes_silent()  # the show's end ends its sound


def _start_show(r):
    assert r.ctl.play(r.show.name)
    r.tick_until(lambda: r.sound.playing)
    r.ticks(20)
    assert r.playing_sample() > 0 and r.sound.playing


@pytest.mark.parametrize("interrupt", ["slider", "pose", "stop", "torque off", "desk closed", "close"])
def test_anything_that_interrupts_the_show_mutes_its_sound(tmp_path, interrupt):
    r = Rig(tmp_path)
    _start_show(r)
    do = {"slider": lambda: r.ctl.set_joint("shoulder", 10.0), "pose": lambda: r.ctl.set_pose({"shoulder": 5.0}),
          "stop": r.ctl.stop, "torque off": lambda: r.ctl.torque("elbow", False),
          "desk closed": lambda: r.ctl.hold_inputs("a desk page closed"), "close": r.ctl.close}[interrupt]
    do()
    if interrupt != "close":
        r.ticks(1)  # the next tick sees it (a stop and a close mute at once)
    assert not r.sound.playing
    assert r.goes_silent()
    if interrupt != "close":
        r.ctl.close()


def test_another_show_mutes_the_first_then_plays_its_own_sound(tmp_path):
    r = Rig(tmp_path, others=[("other", ramp(5.0, sign=-1))])
    _start_show(r)
    assert r.ctl.play("other")
    r.ticks(1)
    assert r.goes_silent()  # the first show's sound is gone during the soft start to the other's and its lead
    r.tick_until(lambda: r.playing_sample() != 0, most=50)
    assert r.playing_sample() < 0 and len(r.sound.placed) == 2  # the other show's own sound
    r.ctl.close()


def test_a_device_that_stops_leaves_the_show_going_on_silent(tmp_path):
    r = Rig(tmp_path, seconds=3.0)
    r.device.vanish_at = 1.5  # host s: no callback after it (an unplugged card)
    assert r.ctl.play(r.show.name)
    r.ticks(1)
    r.tick_until(lambda: r.ctl.state().playing == "", most=1000)  # the show still ends
    assert r.sound.lost and "stopped playing" in r.sound.lost
    assert r.host.now() > 3.5  # 3 s of show, and held with the sound until the device was given up (0.5 s)
    assert not r.sound.playing
    r.ctl.close()


def test_the_desk_show_button_plays_a_from_audio_show_with_its_sound(tmp_path):
    from controller.live.desk import Desk

    rig = load_rig(HEAD)
    host = SimHost()
    clock = AudioClock(16_000, host=host)
    device = FakeDevice(host, clock, rate=16_000, blocks=(160, 160), buffer=480)
    ctl = LiveController(rig, DryBackend(rig), clock=host, input_timeout_s=10.0)
    desk = Desk(ctl, show_path=TALK, load_show=load_show_for_cli, shell=False)
    desk._load_show_into_controller()  # a show with a jaw made from its sound: plain load_show refuses it
    show = ctl.shows["talk"]
    from controller.live.sound import load_tracks

    tracks = load_tracks(ctl.shows)
    channel, placed = Channel(16_000, 1), []
    play = channel.play
    channel.play = lambda track, clock_t: (placed.append(clock_t), play(track, clock_t))
    ctl.sound = LiveSound(clock, channel, tracks, rig.dt)
    buttons = {}
    desk.server = SimpleNamespace(gui=SimpleNamespace(add_button=lambda label, hint: buttons.setdefault(
        label, SimpleNamespace(on_click=lambda fn: setattr(buttons[label], "click", fn)))))
    desk._add_show_button("talk")
    device.start()
    ctl.open()
    buttons["play talk"].click(None)
    assert desk._message == "playing talk"
    for _ in range(1000):
        if ctl.sound.playing:
            break
        host.sleep_until(host.now() + rig.dt)
        ctl.tick()
    assert ctl.sound.playing and ctl.sound.started == 1
    t0, = placed  # the clock time of the show's time 0
    for _ in range(150):  # 1.5 s: past the sound's start at show time 0.5 s
        host.sleep_until(host.now() + rig.dt)
        ctl.tick()
    frame = int(device.played(host.now()))
    heard = channel.render(frame, 160)[:, 0]
    sound = tracks["talk"].samples[:, 0]
    at = frame - (round(t0 * 16_000) + round(0.5 * 16_000))  # the file sample due now, by the show's placement
    assert np.array_equal(heard, sound[at:at + 160]) and np.abs(heard).max() > 0
    assert show.duration > 1.5
    ctl.close()
    assert not channel.render(frame, 160).any()


# --- the CLI ----------------------------------------------------------------------------------------
def _args(**kw):
    return SimpleNamespace(**{"no_audio": False, "audio_device": None, **kw})


def test_no_sound_device_warns_once_and_the_shows_play_silent(monkeypatch, capsys):
    import controller.audio.device as device
    from controller.cli.live import live_sound

    def no_card(*a, **k):
        raise ConfigError(["no sound device to play the shows' sound on (miniaudio: no backend)"])

    monkeypatch.setattr(device, "Playback", no_card)
    rig = load_rig(ARM3)
    assert live_sound(_args(), {"talk": ramp(1.0)}, rig) == (None, None)
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no sound device" in err[0] and "the shows play silent" in err[0]
    with pytest.raises(ConfigError):  # an output asked for by name that is not there is an error
        live_sound(_args(audio_device="Scarlett"), {"talk": ramp(1.0)}, rig)


@pytest.mark.slow
def test_live_cli_plays_a_from_audio_show_cued_by_osc_with_its_sound_on_the_null_device():
    from pythonosc.udp_client import SimpleUDPClient

    proc = subprocess.Popen([str(EXE), "live", str(HEAD), "--show", str(TALK), "--no-desk", "--osc-port", "0",
                             "--audio-device", "null"], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, cwd=ROOT)
    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in proc.stdout], daemon=True).start()
    seen = []

    def wait_for(text: str) -> str:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                line = lines.get(timeout=1)
            except queue.Empty:
                continue
            seen.append(line)
            if text in line:
                return line
        raise AssertionError(f"no {text!r} in {seen}")

    try:
        assert "shows play their sound on null" in wait_for("shows play their sound")
        port = int(re.search(r"OSC on 127\.0\.0\.1:(\d+)", wait_for("OSC on")).group(1))
        SimpleUDPClient("127.0.0.1", port).send_message("/puppetrig/play", "talk")
        wait_for("playing talk with sound")
    finally:
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode == 130, err


def test_teach_opens_a_show_with_sound_but_refuses_to_save_it_without_its_sound(tmp_path):
    from controller.live.teach import TeachBook
    from controller.show import load_show

    with pytest.raises(ConfigError, match="from_audio"):  # the plain loader cannot make the jaw
        TeachBook.from_show(TALK, load=load_show)
    book = TeachBook.from_show(TALK, load=load_show_for_cli)
    assert book.sound
    out = tmp_path / "talk.yaml"
    with pytest.raises(ConfigError, match="audio: teach cannot save a show with sound"):
        book.save(out)
    assert not out.exists()
