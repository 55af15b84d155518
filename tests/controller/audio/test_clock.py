"""The audio-locked clock on a fake sound device, all on simulated time: a crystal 0.1 % fast or slow, one 50 ms
stall, callbacks in jittered blocks, a device that vanishes. The motion must stay on the sound's timeline
(issue 13, "Playback locked to the sound")."""

import numpy as np
import pytest

from controller.audio.clock import AudioClock
from controller.player import EXIT_FAULT

from ..test_player import ROOT
from .fake_device import FakeDevice, SimHost, play_locked, show_of_length

ARM3 = ROOT / "configs" / "rigs" / "arm3.yaml"
DT = 0.01  # arm3's control tick (100 Hz)
TEN_MINUTES = 600.0


@pytest.fixture(scope="module")
def ten_minutes(tmp_path_factory):
    return show_of_length(tmp_path_factory.mktemp("long"), TEN_MINUTES, ARM3)


@pytest.mark.slow  # 60,000 ticks through the real player: a few seconds each
@pytest.mark.parametrize("error,stall_at", [(+0.001, 100.0), (-0.001, 420.0)], ids=["fast", "slow"])
def test_motion_stays_within_one_tick_of_the_sound_for_ten_minutes(ten_minutes, error, stall_at):
    report, offsets, clock, device = play_locked(ten_minutes, error=error, stall_at=stall_at, seed=7)
    assert report.fault is None and report.stopped_by is None
    assert report.show_time_s == pytest.approx(TEN_MINUTES)
    # The device really drifted and stalled: on the host clock the show would end this far off the sound.
    host_end = device.last_callback_s
    assert abs(device.played(host_end) / device.rate - host_end) > 0.5
    assert clock.resyncs >= 1
    assert np.abs(offsets).max() <= DT
    assert abs(offsets[-1]) <= DT


def test_a_vanished_device_stops_the_show_by_on_fault_with_a_named_error(tmp_path):
    show = show_of_length(tmp_path, 20.0, ARM3)
    report, offsets, clock, _ = play_locked(show, error=0.0, stall_at=None, vanish_at=5.0)
    assert report.exit_code == EXIT_FAULT
    assert "stopped playing" in report.fault and "the sound device" in report.fault
    # Host time 5 s is show time ~4.9 s (the 0.1 s lead): stopped once the buffer ran out and no callback came
    # for the clock's lost_after_s (0.5 s), the motion held meanwhile where the sound ended.
    assert 4.8 < report.show_time_s < 5.5
    assert np.abs(offsets).max() <= DT


def test_on_fault_continue_plays_the_show_out_on_the_host_clock(tmp_path):
    show = show_of_length(tmp_path, 10.0, ARM3)
    report, _, clock, _ = play_locked(show, error=0.0, stall_at=None, vanish_at=3.0, on_fault="continue")
    assert report.fault is None
    assert report.show_time_s == pytest.approx(10.0)
    assert "stopped playing" in clock.lost


def test_now_never_runs_backwards_nor_past_the_sound_given():
    host = SimHost()
    clock = AudioClock(48_000, host=host)
    device = FakeDevice(host, clock, error=0.001, blocks=(128, 1024), buffer=2048, jitter_s=0.006, stall_at=3.0,
                        seed=3)
    device.start()
    rng = np.random.default_rng(5)
    last = -np.inf
    for h in np.cumsum(rng.uniform(0, 0.004, 3000)):
        host.sleep_until(h)
        t = clock.now()
        assert t >= last
        assert t <= device.delivered / device.rate + 1e-12  # never ahead of the frames the DAC was given
        last = t
    assert clock.ratio == pytest.approx(1.001, abs=2e-4)
