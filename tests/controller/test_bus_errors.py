"""The dynamixel backend's error kinds (issue 12), each driven through the virtual bus's fault injectors.

A lost connection, a silent servo, a bad reply and a servo fault are distinct classes, all BackendErrors
(the player stops cleanly on any of them); an exception of our own decoding is none of them.
"""

import numpy as np
import pytest

from controller.backend import BackendError
from controller.dynamixel import protocol
from controller.clock import SimulatedClock
from controller.dynamixel.bus import LOST_AFTER_TICKS, TRIES, DynamixelBackend
from controller.dynamixel.errors import BadReply, ConnectionLost, ServoFault, ServoSilent
from controller.dynamixel.tables import HardwareError, Item
from sim.virtual_bus import VirtualBus

from .test_dynamixel_bus import play, rig_with

ELBOW = np.array([False, True, False])  # joint 1 of arm3: servo 2


@pytest.fixture
def opened():
    """(virtual bus, open backend) of arm3 with on_fault stop."""
    rig = rig_with(on_fault="stop")
    with VirtualBus.from_rig(rig) as bus:
        backend = DynamixelBackend(rig, port=bus.port)
        backend.open()
        try:
            yield bus, backend
        finally:
            backend.close()


def test_the_kinds_are_backend_errors_of_the_style_guides_families():
    for kind in (ConnectionLost, ServoSilent, BadReply):
        assert issubclass(kind, BackendError) and issubclass(kind, ConnectionError)
    assert issubclass(ServoFault, BackendError) and not issubclass(ServoFault, ConnectionError)
    assert len({ConnectionLost, ServoSilent, BadReply, ServoFault}) == 4


def test_a_servo_that_never_answers_is_silent(opened):
    bus, backend = opened
    bus.drop_replies(id=2, count=None)
    with pytest.raises(ServoSilent, match="joint elbow: servo 2 did not report its position"):
        backend.torque(ELBOW, True)


def _on_sim_clock(backend, step_s: float) -> SimulatedClock:
    """The backend's silence clock simulated: one whole tick at t = 0, then each tick `step_s` later."""
    clock = SimulatedClock()
    backend.now = clock.now
    assert backend.read_state().errors == ("", "", "")
    real_read_state = backend.read_state

    def read_state():
        clock.t += step_s
        return real_read_state()

    backend.read_state = read_state
    return clock


def test_a_silent_servo_is_lost_after_lost_after_s_of_silence(opened):
    """At 1/64 s a tick (exact in binary): 3 silent ticks are 46.9 ms, under LOST_AFTER_S = 50 ms; the
    4th (62.5 ms) names it. Time, not a count of ticks, since a vanished servo's ticks run late."""
    bus, backend = opened
    _on_sim_clock(backend, 1 / 64)
    bus.drop_replies(id=2, count=None)
    for _ in range(3):
        assert backend.read_state().errors == ("", "", "")  # silent, not lost yet
    with pytest.raises(ServoSilent, match=r"joint elbow: servo 2 stopped answering \(silent 62 ms, 4 ticks\)"):
        backend.read_state()


def test_one_slow_tick_is_no_lost_servo(opened):
    """A host that pauses (a second between ticks) still needs LOST_AFTER_TICKS silent ticks in a row."""
    bus, backend = opened
    _on_sim_clock(backend, 1.0)
    bus.drop_replies(id=2, count=None)
    for _ in range(LOST_AFTER_TICKS - 1):
        assert backend.read_state().errors == ("", "", "")
    with pytest.raises(ServoSilent, match=f"joint elbow: servo 2 stopped answering .*{LOST_AFTER_TICKS} ticks"):
        backend.read_state()


@pytest.mark.parametrize("noise", ["drop", "crc"])
def test_line_noise_every_tick_is_never_a_lost_servo(opened, noise):
    """One dropped reply or one bad CRC a tick is cured by the tick's retry, however far apart the ticks."""
    bus, backend = opened
    _on_sim_clock(backend, 1.0)
    for _ in range(2 * LOST_AFTER_TICKS):
        (bus.drop_replies if noise == "drop" else bus.corrupt_next_crc)(id=2, count=1)
        assert backend.read_state().errors == ("", "", "")
    assert all(joint.silent_ticks == 0 for joint in backend.joints)


def test_a_servo_silent_the_tick_before_is_asked_once(opened, monkeypatch):
    """Every try of a vanished servo costs a packet timeout: TRIES on its first silent tick, then one a tick."""
    bus, backend = opened
    _on_sim_clock(backend, 0.001)  # LOST_AFTER_S is never reached: it stays silent, not lost
    asked = []
    real_read_one = backend._read_one

    def read_one(j, item):
        asked.append((j, item))
        return real_read_one(j, item)

    monkeypatch.setattr(backend, "_read_one", read_one)
    bus.vanish(2)
    per_tick = []
    for _ in range(4):
        asked.clear()
        backend.read_state()
        per_tick.append(asked.count((1, Item.PRESENT_POSITION)))
    assert per_tick == [TRIES, 1, 1, 1]


def test_a_garbled_reply_is_a_bad_reply_and_is_retried_within_the_tick(opened):
    bus, backend = opened
    bus.corrupt_next_crc(id=2, count=None)
    with pytest.raises(BadReply, match="joint elbow: servo 2 did not report its position"):
        backend.torque(ELBOW, True)
    bus.clear_faults()
    bus.corrupt_next_crc(id=2, count=2)  # the group read's reply and one plain read's: the next try gets through
    for _ in range(LOST_AFTER_TICKS + 1):
        assert backend.read_state().errors == ("", "", "")


def test_a_hardware_error_bit_is_a_servo_fault(opened):
    bus, backend = opened
    bus.raise_hardware_error(1, int(HardwareError.OVERLOAD))
    with pytest.raises(ServoFault, match="joint shoulder: hardware error overload"):
        for _ in range(10):  # Hardware Error Status is read in rotation, one item a tick
            backend.read_state()


def test_a_lost_connection_stops_at_once_naming_the_port(opened):
    bus, backend = opened
    port = bus.port
    bus.close()  # the emulator, and with it the far side of the port, is gone: an unplugged adapter
    with pytest.raises(ConnectionLost, match=f"lost the connection to {port}"):
        backend.read_state()
    assert all(joint.silent_ticks == 0 for joint in backend.joints)  # not taken for silent servos


def test_the_player_stops_cleanly_on_a_lost_connection():
    rig = rig_with(on_fault="continue")  # a lost connection stops whatever on_fault says
    with VirtualBus.from_rig(rig) as bus:
        port = bus.port
        report, _ = play(rig, bus, end_s=1.0, during=lambda n: n == 20 and bus.close())
    assert report.exit_code == 4 and report.fault.startswith(f"lost the connection to {port}")
    assert report.ticks < 25


def _broken(*args, **kwargs):
    raise ValueError("a bug in our decoding")


@pytest.mark.parametrize("codec", ["crc16", "FastSyncReadStatus.unpack"])
def test_a_decoder_bug_is_not_reported_as_a_silent_servo(opened, monkeypatch, codec):
    """Regression (issue 12): `_call` turned every ValueError into "servo silent", so a bug in our own
    decoding looked like a lost servo. It propagates now, as the bug it is."""
    bus, backend = opened
    if codec == "crc16":
        # The SDK's parser checks each reply's CRC with `protocol.crc16`; a lost group read makes the tick
        # ask every servo on its own, through that parser.
        monkeypatch.setattr(protocol, "crc16", _broken)
        bus.drop_replies(count=1)
    else:
        monkeypatch.setattr(protocol.FastSyncReadStatus, "unpack", _broken)
    with pytest.raises(ValueError, match="a bug in our decoding") as info:
        backend.read_state()
    assert not isinstance(info.value, BackendError)
    assert all(joint.silent_ticks == 0 and not joint.fault for joint in backend.joints)
