"""The soundtrack on the device's frame counter: which file sample each device frame plays, worked by hand on
a 1 kHz toy file (file sample i plays at show time offset_s + i / rate)."""

import numpy as np
import pytest

from controller.audio.decode import Audio
from controller.audio.soundtrack import soundtrack_of

RATE = 1000
FILE = (np.arange(1, 11, dtype=np.float32) / 20)[:, None]  # 10 samples: 0.05, 0.10, ... 0.50


def toy(offset_s=0.0, gain_db=0.0, loop_s=None, samples=FILE):
    return soundtrack_of(Audio(samples=samples, rate=RATE, path=None), offset_s, gain_db, loop_s=loop_s)


def test_silent_until_placed_then_sample_exact_on_the_timeline():
    track = toy(offset_s=0.005)
    assert not track.render(0, 50).any()
    track.start_at(clock_t=2.0, show_t=0.0)  # device frame 2000 is show time 0; sample 0 plays at 0.005 s
    out = track.render(1995, 30)[:, 0]
    want = np.zeros(30, np.float32)
    want[10:20] = FILE[:, 0]  # frames 2005..2014
    np.testing.assert_array_equal(out, want)
    assert track.end_s == pytest.approx(0.015)


def test_a_negative_offset_trims_the_start_and_from_starts_mid_file():
    track = toy(offset_s=-0.003)
    track.start_at(clock_t=1.0, show_t=0.0)  # show time 0 is file sample 3
    np.testing.assert_array_equal(track.render(1000, 3)[:, 0], FILE[3:6, 0])
    track.start_at(clock_t=1.0, show_t=0.004)  # --from 0.004: show time 0.004 is file sample 7
    np.testing.assert_array_equal(track.render(1000, 4)[:, 0], np.r_[FILE[7:, 0], 0])


def test_gain_in_decibels_clipped_at_full_scale():
    track = toy(gain_db=20 * np.log10(2.0))
    track.start_at(0.0, 0.0)
    np.testing.assert_allclose(track.render(0, 10)[:, 0], np.minimum(2 * FILE[:, 0], 1.0), rtol=1e-6)
    assert track.render(0, 10).max() == 1.0


def test_mute_silences_the_next_block():
    track = toy()
    track.start_at(0.0, 0.0)
    assert track.render(0, 5).any()
    track.mute()
    assert not track.render(5, 5).any()


def test_played_n_times_the_sound_starts_again_with_each_pass():
    track = toy(offset_s=0.002, loop_s=0.02)  # a 20 ms show: sound from 2 ms to 12 ms of each pass
    track.start_at(0.0, 0.0)
    out = track.render(0, 60)[:, 0]
    for start in (0, 20, 40):
        np.testing.assert_array_equal(out[start + 2:start + 12], FILE[:, 0])
        assert not out[start:start + 2].any() and not out[start + 12:start + 20].any()


def test_stereo_frames_keep_their_channels():
    stereo = np.stack([FILE[:, 0], -FILE[:, 0]], axis=1)
    track = toy(samples=stereo)
    track.start_at(0.0, 0.0)
    block = track.render(0, 10)
    assert block.shape == (10, 2) and block.dtype == np.float32
    np.testing.assert_array_equal(block, stereo)
