"""MTC labels, messages and the quarter-frame assembler, against frames worked by hand (MMA RP-004, SMPTE 12M)."""

from __future__ import annotations

import numpy as np
import pytest

from controller.timecode.master import MtcMaster
from controller.timecode.mtc import (
    RATES,
    Frame,
    QuarterFrameAssembler,
    frame_count,
    full_frame,
    label_of,
    parse_full_frame,
    quarter_frames,
    seconds_of,
)

DF = RATES["29.97df"]


@pytest.mark.parametrize("rate, label, count", [
    ("24", Frame(0, 0, 1, 0), 24),
    ("24", Frame(0, 0, 0, 23), 23),
    ("25", Frame(1, 2, 3, 4), (3600 + 120 + 3) * 25 + 4),   # 93079
    ("30", Frame(0, 1, 0, 0), 1800),
    # Drop-frame: labels ;00 and ;01 are skipped at each minute but every tenth.
    ("29.97df", Frame(0, 0, 59, 29), 1799),
    ("29.97df", Frame(0, 1, 0, 2), 1800),                   # 00:01:00;00 and ;01 do not exist
    ("29.97df", Frame(0, 2, 0, 2), 3598),                   # two minutes, two labels dropped once
    ("29.97df", Frame(0, 9, 59, 29), 17981),
    ("29.97df", Frame(0, 10, 0, 0), 17982),                 # minute 10 keeps its ;00
    ("29.97df", Frame(0, 11, 0, 2), 17982 + 1800),
    ("29.97df", Frame(1, 0, 0, 0), 6 * 17982),              # 107892 frames in a drop-frame hour
])
def test_frame_numbers_worked_by_hand(rate, label, count):
    assert frame_count(label, RATES[rate]) == count
    assert label_of(count, RATES[rate]) == label


def test_a_drop_frame_hour_is_an_hour_within_four_milliseconds():
    assert seconds_of(Frame(1, 0, 0, 0), DF) == pytest.approx(107892 * 1001 / 30000)
    assert abs(seconds_of(Frame(1, 0, 0, 0), DF) - 3600) < 0.004


def test_drop_frame_labels_are_every_label_but_the_dropped_ones_in_order():
    labels = [label_of(n, DF) for n in range(2 * 17982 + 5)]
    assert len(set(labels)) == len(labels)
    assert all(frame_count(lab, DF) == n for n, lab in enumerate(labels))
    dropped = [lab for lab in labels if lab.seconds == 0 and lab.frames < 2 and lab.minutes % 10]
    assert dropped == []
    assert Frame(0, 1, 0, 2) in labels and Frame(0, 10, 0, 0) in labels and Frame(0, 10, 0, 1) in labels


def test_full_frame_bytes_worked_by_hand():
    assert full_frame(Frame(1, 2, 3, 4), RATES["25"]) == bytes.fromhex("f07f7f0101 21 02 03 04 f7".replace(" ", ""))
    assert full_frame(Frame(23, 59, 59, 29), DF) == bytes.fromhex("f07f7f0101573b3b1df7")  # 0x57 = 0b010_10111
    assert parse_full_frame(bytes.fromhex("f07f7f0101 61 00 00 00 f7".replace(" ", ""))) == (Frame(1, 0, 0, 0),
                                                                                            RATES["30"])
    assert parse_full_frame(bytes.fromhex("f07f7f0101400100 00f7".replace(" ", ""))) is None  # 00:01:00;00 dropped
    assert parse_full_frame(bytes.fromhex("f07f7f0102 21 02 03 04 f7".replace(" ", ""))) is None  # user bits


def test_quarter_frame_pieces_worked_by_hand():
    assert [m.hex() for m in quarter_frames(Frame(1, 2, 3, 4), RATES["25"])] == \
        ["f104", "f110", "f123", "f130", "f142", "f150", "f161", "f172"]
    # 23:59:59;29 at 29.97 drop: frames 29 = 0x1D, s 59 = 0x3B, m 59 = 0x3B, h 23 = 0x17, rate code 2 -> 0b0101
    assert [m.hex() for m in quarter_frames(Frame(23, 59, 59, 29), DF)] == \
        ["f10d", "f111", "f12b", "f133", "f14b", "f153", "f167", "f175"]


@pytest.mark.parametrize("rate", list(RATES))
def test_quarter_frames_assemble_to_their_time_stamped_at_piece_0(rate):
    r = RATES[rate]
    label = Frame(0, 10, 0, 0) if r.drop_frame else Frame(0, 0, 2, 2)
    decoder = QuarterFrameAssembler()
    qf_s = 0.25 / r.fps
    heard = [decoder.feed(100.0 + k * qf_s, m) for k, m in enumerate(quarter_frames(label, r))]
    assert heard[:7] == [None] * 7
    assert heard[7].clock_t == 100.0 and heard[7].forward and not heard[7].locate
    assert heard[7].t_s == pytest.approx(frame_count(label, r) / r.fps)
    assert heard[7].rate == r


def test_pieces_in_reverse_order_are_a_source_running_backwards():
    decoder = QuarterFrameAssembler()
    pieces = quarter_frames(Frame(0, 0, 5, 10), RATES["25"])
    heard = [decoder.feed(k * 0.01, m) for k, m in enumerate(reversed(pieces))]
    assert heard[7].forward is False and heard[7].t_s == pytest.approx(5 + 10 / 25) and heard[7].clock_t == 0.0


def test_a_dropped_piece_never_makes_a_time_and_the_next_cycle_does():
    decoder = QuarterFrameAssembler()
    first, second = quarter_frames(Frame(0, 0, 1, 0), RATES["30"]), quarter_frames(Frame(0, 0, 1, 2), RATES["30"])
    fed = first[:3] + first[4:] + second  # piece 3 of the first cycle lost
    heard = [h for h in (decoder.feed(0.0, m) for m in fed) if h is not None]
    assert [h.t_s for h in heard] == [pytest.approx(1 + 2 / 30)]


def test_a_full_frame_is_a_locate_at_once():
    decoder = QuarterFrameAssembler()
    heard = decoder.feed(7.0, full_frame(Frame(0, 0, 3, 12), RATES["24"]))
    assert heard.locate and heard.clock_t == 7.0 and heard.t_s == pytest.approx(3.5)


@pytest.mark.parametrize("rate", list(RATES))
def test_the_master_s_quarter_frames_tell_the_show_time_they_were_sent_at(rate):
    """The master, driven at 100 Hz from show time 1.003 s: each assembled time is a frame start no later than
    the show time of the tick that sent its piece 0, and within one tick of it; one full frame leads."""
    sent: list[tuple[float, bytes]] = []
    master = MtcMaster(lambda data: sent.append((show_t, data)), rate=rate)
    for i in range(300):
        show_t = 1.003 + i * 0.01
        master.on_tick(None, show_t)
    assert len(sent[0][1]) == 10 and parse_full_frame(sent[0][1]) is not None
    decoder = QuarterFrameAssembler()
    heard = [h for h in (decoder.feed(t, data) for t, data in sent) if h is not None and not h.locate]
    assert len(heard) >= 35   # ~3 s at 2 frames a cycle
    for h in heard:
        assert h.clock_t - 0.01 - 1e-9 <= h.t_s <= h.clock_t + 1e-9
    steps = {round((b.t_s - a.t_s) * RATES[rate].fps, 6) for a, b in zip(heard, heard[1:])}
    assert steps == {2.0}
    full = [parse_full_frame(data) for _, data in sent if len(data) == 10]
    assert 3 <= len(full) <= 4   # the first, then one a second


@pytest.mark.parametrize("rate", list(RATES))
def test_mtc_from_the_master_locks_a_chaser_through_the_midi_input_s_decoder(rate):
    """No MIDI port: the master's bytes fed to the input's decoder as they would arrive, each 0..2 ms late; the
    chaser locks within a few cycles and plays the master's time, give or take the one-tick sending grain."""
    from controller.timecode.chase import Chaser
    from controller.timecode.midi import MtcChase

    r = RATES[rate]
    rng = np.random.default_rng(3)
    chaser = Chaser(lock_frames=3, offset_s=3600.0)
    midi_in, sent = MtcChase(chaser, clock=None), []

    def send(data):
        sent.append(data)
        midi_in.feed(clock_t + rng.uniform(0, 0.002), data)

    master = MtcMaster(send, rate=rate, offset_s=3600.0)  # timecode 01:00:12:00 and on
    for i in range(100):                                  # 1 s of 100 Hz ticks, show time 12.0 s at clock 50.0
        clock_t = 50.0 + i * 0.01
        master.on_tick(None, 12.0 + i * 0.01)
    show_t = chaser.at(clock_t).show_t
    assert show_t is not None and -0.015 <= show_t - 12.99 <= 0.002
    master.close()                                        # a last full frame: where it stopped, to the frame
    assert sent[-1] == full_frame(label_of(int((3600 + 12.99) * r.fps), r), r)
