"""The bytes on the wire: Art-Net and sACN frames sent on loopback, decoded by `packets`' independent parsers,
against hand-worked values of the tracks (a linear ramp is ``v0 + (v1 - v0) s``, a step holds)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.dmx.artnet import ArtNetSender
from controller.dmx.e131 import SacnSender, multicast_group
from controller.dmx.output import FINAL_REPEATS, DmxOutput
from controller.player import PlayReport
from controller.show import load_show

from .conftest import receive, write_show
from .packets import parse_artdmx, parse_e131

LIGHTS = """
tracks:
  jaw: {keys: [[0, 0], [1, 10]]}
  ramp: {keys: [[0, 0, linear], [1, 255]]}
  glow: {keys: [[0, 0, linear], [1, 1]]}
  fine: {keys: [[0, 0, linear], [1, 65535]]}
  strobe: {keys: [[0, 10, step], [0.5, 200]]}
channels:
  ramp: {universe: 0, address: 1}
  glow: {universe: 0, address: 2, range: unit}
  fine: {universe: 0, address: 3, width: 2}
  strobe: {universe: 300, address: 512, on_stop: 40}
"""
#: Sample times off the rounding ties of 255 t and 65535 t.
TIMES = (0.0, 0.125, 0.25, 0.375, 0.625, 0.75, 1.0, 1.5)


def _expected(t: float) -> dict[str, int]:
    s = min(t, 1.0)
    fine = math.floor(65535 * s + 0.5)
    return {"ramp": math.floor(255 * s + 0.5), "glow": math.floor(255 * s + 0.5), "coarse": fine >> 8,
            "fine_lo": fine & 0xFF, "strobe": 10 if t < 0.5 else 200}


class _Ticks:
    """The player's side of `on_tick`: a report counting ticks, as `Player._account` does."""

    def __init__(self, output: DmxOutput):
        self.output, self.report = output, PlayReport()

    def tick(self, show_t: float, skipped: int = 0) -> None:
        self.report.ticks += 1
        self.report.skipped_ticks += skipped
        self.output.on_tick(self.report, show_t)


@pytest.fixture
def show(tmp_path):
    return load_show(write_show(tmp_path, LIGHTS))


def test_artdmx_carries_each_channels_sampled_value(show, receiver):
    host, port = receiver.getsockname()
    with DmxOutput(show, ArtNetSender(host, port), rate_hz=1000) as out:  # above the control rate: every tick
        ticks = _Ticks(out)
        for t in TIMES:
            ticks.tick(t)
        packets = [parse_artdmx(p) for p in receive(receiver, 2 * len(TIMES))]
    by_universe = {u: [p for p in packets if p.port_address == u] for u in (0, 300)}
    assert [len(v) for v in by_universe.values()] == [len(TIMES)] * 2
    for t, zero, three in zip(TIMES, by_universe[0], by_universe[300]):
        want = _expected(t)
        assert (zero.net, zero.subnet, zero.universe) == (0, 0, 0)
        assert (three.net, three.subnet, three.universe) == (1, 2, 12)  # 300 = 0x12C
        assert len(zero.data) == len(three.data) == 512 and zero.physical == 0
        assert list(zero.data[:4]) == [want["ramp"], want["glow"], want["coarse"], want["fine_lo"]], t
        assert not any(zero.data[4:])
        assert three.data[511] == want["strobe"] and not any(three.data[:511])
    assert [p.sequence for p in by_universe[0]] == list(range(1, len(TIMES) + 1))
    assert [p.sequence for p in by_universe[300]] == list(range(1, len(TIMES) + 1))
    final = [parse_artdmx(p) for p in receive(receiver, 2 * FINAL_REPEATS)]  # on leaving the block
    for p in final:
        assert p.data[511] == (40 if p.port_address == 300 else 0) and sum(p.data) == p.data[511]
    assert [p.sequence for p in final if p.port_address == 0] == [9, 10, 11]


def test_artdmx_sequence_runs_1_to_255_and_skips_0(show, receiver):
    out = DmxOutput(show, ArtNetSender(*receiver.getsockname()))
    for _ in range(260):
        out.send_values(np.zeros(4))
    seqs = [parse_artdmx(p).sequence for p in receive(receiver, 520)[::2]]
    assert seqs == list(range(1, 256)) + [1, 2, 3, 4, 5]
    out.sender.close()


def test_sacn_unicast_packets_and_the_end_of_stream(tmp_path, receiver):
    show = load_show(write_show(tmp_path, LIGHTS.replace("universe: 0", "universe: 1")))
    host, port = receiver.getsockname()
    with DmxOutput(show, SacnSender(host, port, source_name="puppetrig lights"), rate_hz=1000) as out:
        ticks = _Ticks(out)
        for t in TIMES:
            ticks.tick(t)
        packets = [parse_e131(p) for p in receive(receiver, 2 * len(TIMES))]
    ones = [p for p in packets if p.universe == 1]
    assert len(ones) == len(TIMES) and {p.universe for p in packets} == {1, 300}
    for t, p in zip(TIMES, ones):
        want = _expected(t)
        assert list(p.data[:4]) == [want["ramp"], want["glow"], want["coarse"], want["fine_lo"]]
        assert p.start_code == 0 and len(p.data) == 512 and not p.terminated and not p.preview
        assert (p.priority, p.sync_address, p.source_name) == (100, 0, "puppetrig lights")
    assert [p.sequence for p in ones] == list(range(len(TIMES)))
    assert len({p.cid for p in packets}) == 1 and len(packets[0].cid) == 16
    tail = [parse_e131(p) for p in receive(receiver, 2 * FINAL_REPEATS + 2 * 3)]
    last_frames, ends = tail[:2 * FINAL_REPEATS], tail[2 * FINAL_REPEATS:]
    assert not any(p.terminated for p in last_frames) and all(p.terminated for p in ends)
    for p in last_frames:
        assert p.data[511] == (40 if p.universe == 300 else 0) and sum(p.data) == p.data[511]
    assert [p.sequence for p in tail if p.universe == 1] == list(range(len(TIMES), len(TIMES) + 6))


def test_multicast_groups_follow_the_universe():
    assert multicast_group(1) == "239.255.0.1"
    assert multicast_group(300) == "239.255.1.44"
    assert multicast_group(63999) == "239.255.249.255"


class _Recorder:
    target = "recorder"

    def __init__(self, refuse: bool = False):
        self.frames, self.refuse, self.closed, self.ended = [], refuse, False, False

    def send(self, frames):
        if self.refuse:
            raise OSError(101, "Network is unreachable")
        self.frames.append(frames)

    def terminate(self):
        self.ended = True

    def close(self):
        self.closed = True


def test_frames_go_out_at_the_dmx_rate_on_the_tick_schedule(show):
    sender = _Recorder()
    out = DmxOutput(show, sender, rate_hz=44)  # the head rig runs at 100 Hz
    ticks = _Ticks(out)
    sent_at = []
    for i in range(100):
        ticks.tick(i / 100)
        if len(sender.frames) > len(sent_at):
            sent_at.append(i)
    # frame k is due at k / 44 s: the first tick at or after it, tick i being at i / 100 s
    assert sent_at == [math.ceil(k * 100 / 44 - 1e-9) for k in range(44)]


def test_a_late_tick_sends_once_and_the_next_frame_is_due_a_period_later(show):
    sender = _Recorder()
    ticks = _Ticks(DmxOutput(show, sender, rate_hz=50))  # every other tick at 100 Hz
    for i in range(4):
        ticks.tick(i / 100)
    assert len(sender.frames) == 2
    ticks.tick(0.5, skipped=40)  # tick 44: 0.44 s, frames due at 0.04 .. 0.44 were missed
    assert len(sender.frames) == 3
    ticks.tick(0.51)  # tick 45: 0.45 s, before the next due time 0.46
    assert len(sender.frames) == 3
    ticks.tick(0.52)
    assert len(sender.frames) == 4


def test_stop_sends_on_stop_values_after_an_exception_and_once_only(show):
    sender = _Recorder()
    with pytest.raises(RuntimeError):
        with DmxOutput(show, sender) as out:
            _Ticks(out).tick(0.75)
            raise RuntimeError("the backend fell over")
    assert len(sender.frames) == 1 + FINAL_REPEATS and sender.ended and sender.closed
    for frames in sender.frames[1:]:
        assert frames[300][511] == 40 and not any(frames[0])
    out.stop()
    assert len(sender.frames) == 1 + FINAL_REPEATS


def test_a_refused_send_is_counted_and_the_show_goes_on(show):
    out = DmxOutput(show, _Recorder(refuse=True), rate_hz=1000)
    ticks = _Ticks(out)
    for i in range(3):
        ticks.tick(i / 100)
    out.stop()
    assert out.failed_sends == 3 + FINAL_REPEATS and "Network is unreachable" in out.error


def test_levels_clamp_to_the_channel_range(show):
    levels = DmxOutput(show, _Recorder()).patch.levels([[-5.0, 1.5, 70000.0, 300.0]])
    assert levels.tolist() == [[0, 255, 65535, 255]]


@pytest.mark.parametrize("speed", [1.0, 2.0])
def test_values_follow_the_players_show_time_its_wrap_and_soft_start(show, speed):
    out = DmxOutput(show, _Recorder(), start_s=0.5, loops=2, speed=speed)
    step = show.rig.dt * speed
    # the show times `Player._play` hands on_tick: the soft start below --from, then start + k * step
    times = [0.5 - 0.2, 0.5 - 0.1] + [0.5 + k * step for k in range(2000 if speed == 1 else 1000)]
    ramp = np.array([out.values_at(t)[0] for t in times])
    # two passes of a 1 s show from 0.5 s: the ramp is 255 t within a pass, held at its end after the last one
    expected = [255 * (0.5 if t < 0.5 else (t % 1.0 if t < 2.0 else 1.0)) for t in times]
    np.testing.assert_allclose(ramp, expected, atol=1e-9)
