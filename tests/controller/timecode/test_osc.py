"""OSC time over real UDP on loopback: the chase port (python-osc) heard by a Chaser, and the master's packets
read back by a parser written here from the OSC 1.0 spec (address, type tags, big-endian float32)."""

from __future__ import annotations

import socket
import struct
import time

import pytest

from controller.clock import MonotonicClock
from controller.timecode.chase import Chaser
from controller.timecode.master import OscMaster
from controller.timecode.osc import OscChase, OscSender

DEADLINE_S = 10.0  # only a real fault misses it


def wait_for(predicate, what):
    end = time.monotonic() + DEADLINE_S
    while time.monotonic() < end:
        if predicate():
            return
        time.sleep(0.005)  # polling a condition, with a deadline: not synchronisation by sleeping
    pytest.fail(f"not within {DEADLINE_S:g} s: {what}")


def osc_packet(address: str, *floats: float) -> bytes:
    """An OSC message, built by hand: the padded address, the padded type tags, big-endian float32s."""
    def padded(text: str) -> bytes:
        raw = text.encode() + b"\0"
        return raw + b"\0" * (-len(raw) % 4)
    return padded(address) + padded("," + "f" * len(floats)) + b"".join(struct.pack(">f", f) for f in floats)


def parse_osc(packet: bytes) -> tuple[str, list]:
    """(address, arguments) of an OSC message with f, i or no arguments (the spec's atomic types)."""
    def string_at(i):
        end = packet.index(b"\0", i)
        return packet[i:end].decode(), (end + 4) & ~3
    address, i = string_at(0)
    tags, i = string_at(i)
    assert tags.startswith(",")
    args = []
    for tag in tags[1:]:
        args.append(struct.unpack(">f" if tag == "f" else ">i", packet[i:i + 4])[0])
        i += 4
    return address, args


@pytest.fixture()
def chase_port():
    chaser = Chaser(lock_frames=3)
    with OscChase(chaser, MonotonicClock(), "127.0.0.1", 0, cues={"7": 120.0}) as port:
        sender = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        yield chaser, sender, port.address
        sender.close()


def test_puppetrig_time_over_udp_locks_the_chaser(chase_port):
    chaser, sender, address = chase_port
    clock = MonotonicClock()
    start = clock.now()
    for k in range(3):
        sender.sendto(osc_packet("/puppetrig/time", 30.0 + clock.now() - start), address)
    wait_for(lambda: chaser.at(clock.now()).show_t is not None, "a lock after three time messages")
    show_t = chaser.at(clock.now()).show_t
    assert 30.0 + (clock.now() - start) - 0.05 < show_t <= 30.0 + (clock.now() - start)


def test_a_qlab_cue_start_jumps_to_its_time_and_stop_stops(chase_port):
    chaser, sender, address = chase_port
    sender.sendto(osc_packet("/cue/3/start"), address)   # not in the cue map: ignored
    sender.sendto(osc_packet("/cue/7/start"), address)
    wait_for(lambda: chaser.at(time.monotonic()).state == "free", "cue 7 heard")
    assert chaser.at(time.monotonic()).show_t == pytest.approx(120.0, abs=0.5)
    sender.sendto(osc_packet("/cue/7/stop"), address)
    wait_for(lambda: chaser.at(time.monotonic()).stopped, "cue 7's stop heard")
    assert chaser.at(time.monotonic()).stopped == "the master sent /cue/7/stop"


def test_the_osc_master_sends_each_tick_s_time_then_stop():
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as listener:
        listener.bind(("127.0.0.1", 0))
        listener.settimeout(DEADLINE_S)
        master = OscMaster(OscSender(*listener.getsockname()), offset_s=10.0)
        for show_t in (-0.5, 0.0, 0.01, 0.02):
            master.on_tick(None, show_t)
        master.close()
        heard = [parse_osc(listener.recv(1024)) for _ in range(5)]
    assert heard[:4] == [("/puppetrig/time", [pytest.approx(t + 10.0, abs=1e-5)]) for t in (-0.5, 0.0, 0.01, 0.02)]
    assert heard[4][0] == "/puppetrig/stop"


def test_a_set_rate_sends_only_when_its_period_has_passed():
    sent = []
    master = OscMaster(lambda address, t: sent.append(t), rate_hz=20)
    for i in range(100):
        master.on_tick(None, i * 0.01)
    assert sent == pytest.approx([k * 0.05 for k in range(20)])
