"""The rtmidi path: an MTC master on a virtual MIDI output, chased through a MIDI input (mido + python-rtmidi).

Needs a MIDI sequencer (ALSA's /dev/snd/seq on Linux, CoreMIDI on macOS); skips, saying why, elsewhere. The
decoding and locking themselves are tested without MIDI (test_mtc.py, test_chase.py)."""

from __future__ import annotations

import time

import pytest

from controller.clock import MonotonicClock
from controller.timecode.chase import Chaser
from controller.timecode.master import MtcMaster
from controller.timecode.midi import MidiPortError, MidiSender, MtcChase

DEADLINE_S = 10.0


@pytest.fixture()
def virtual_output():
    try:
        with MidiSender("virtual:puppetrig-test-mtc") as sender:
            yield sender
    except MidiPortError as exc:
        pytest.skip(f"no MIDI sequencer to make virtual ports on: {exc}")


def test_mtc_through_rtmidi_locks_a_chaser(virtual_output):
    clock = MonotonicClock()
    chaser = Chaser(lock_frames=3)
    master = MtcMaster(virtual_output, rate="25")
    with MtcChase(chaser, clock, port="puppetrig-test-mtc"):
        start = clock.now()
        end = start + DEADLINE_S
        while clock.now() < end and chaser.at(clock.now()).show_t is None:
            master.on_tick(None, 5.0 + clock.now() - start)   # the master's send loop: 100 Hz, on the clock
            time.sleep(0.01)
        show_t = chaser.at(clock.now()).show_t
    assert show_t is not None, f"no lock within {DEADLINE_S:g} s of MTC"
    assert abs(show_t - (5.0 + clock.now() - start)) < 0.1


def test_a_missing_port_is_one_clear_error():
    """With a sequencer: the ports there are, named; without: the system's complaint, one line."""
    with pytest.raises(MidiPortError, match="MIDI input") as raised:
        MtcChase(Chaser(), MonotonicClock(), port="no such port").__enter__()
    assert "\n" not in str(raised.value)
