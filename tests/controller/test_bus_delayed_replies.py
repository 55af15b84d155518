"""Late replies from the real emulator process (`VirtualBus.delay_replies`, wire timing on): issue 15.

The scripted bus of `test_bus_late_replies` places late replies exactly; this drives the emulator as the
issue reproduced it (12 ms late for the next 8 replies, and one servo's reply held back so that its train
comes reordered) on every reading path: open's pings and acknowledged writes, Fast Sync Read, Sync Read,
the rotating slow reads, and plain reads (torque on). The servos hold still at known, distinct positions
and temperatures, so every value a read may give is known: a late reply is a bad reply (retried, counted)
or a timeout, never another register's value, and no fault is made of one.
"""

from __future__ import annotations

import numpy as np
import pytest

from controller.dynamixel.bus import SLOW_READS, TRIES, DynamixelBackend
from controller.dynamixel.tables import Item
from sim.virtual_bus import VirtualBus

from .test_bus_fast_path import _rig

N = 3
POSITIONS = {i + 1: 1000.0 + 211 * i for i in range(N)}  # low bytes 0xE8, 0xBB, 0x8E: no temperature
TEMPERATURES = {1: 31.0, 2: 42.0, 3: 53.0}
VOLTS_X10 = 120.0  # the XM430's 12 V


@pytest.fixture
def bus():
    with VirtualBus({i: "XM430-W350" for i in POSITIONS}, positions_ticks=POSITIONS, wire_timing=True) as bus:
        for servo_id, temperature in TEMPERATURES.items():
            bus.heat(servo_id, temperature)
        yield bus


def _assert_truth(backend: DynamixelBackend, state) -> None:
    """Positions, temperatures, voltages as the servos hold them (or not read yet), and no fault."""
    ids = backend.ids
    np.testing.assert_array_equal(np.rint(backend._present_ticks), [POSITIONS[i] for i in ids])
    truth = {Item.PRESENT_TEMPERATURE: [TEMPERATURES[i] for i in ids], Item.PRESENT_INPUT_VOLTAGE: [VOLTS_X10] * N,
             Item.HARDWARE_ERROR_STATUS: [0.0] * N}
    for item, values in truth.items():
        seen = np.isfinite(backend._slow.get(item, np.full(N, np.nan)))
        np.testing.assert_array_equal(backend._slow[item][seen] if seen.any() else [], np.array(values)[seen],
                                      err_msg=str(item))
    assert state.errors == ("",) * N


def _ticks(backend, count: int) -> None:
    for _ in range(count):
        state = backend.read_state()
        _assert_truth(backend, state)
        backend.write_goals(state.position)


def _open(bus) -> DynamixelBackend:
    backend = DynamixelBackend(_rig(N), port=bus.port)
    backend.open()
    return backend


@pytest.mark.slow
@pytest.mark.parametrize("fast", [True, False], ids=["fast sync read", "sync read"])
@pytest.mark.parametrize("late", ["train late", "one servo reordered"])
def test_delayed_replies_on_the_tick_reads_are_never_values_of_another_register(bus, fast, late):
    backend = _open(bus)
    try:
        backend._use_fast_read = fast
        _ticks(backend, 2 * len(SLOW_READS))  # every slow run read once
        for start in range(len(SLOW_READS)):  # the delay begins on each slow run in turn
            _ticks(backend, 1)
            if late == "train late":
                bus.delay_replies(0.012, count=8)
            else:
                bus.delay_replies(0.012, id=1 + start % N, count=2)
            _ticks(backend, 3 * len(SLOW_READS))
        _ticks(backend, len(SLOW_READS))  # and afterwards all is read afresh
        assert all(np.isfinite(backend._slow[item]).all() for run in SLOW_READS for item in run)
    finally:
        backend.close()


@pytest.mark.slow
@pytest.mark.parametrize("count", [1, 4])
def test_delayed_ping_and_write_replies_at_open_still_configure_every_servo(bus, count):
    """Late pings land in the next ping or in the configuration writes' acknowledgements; the model check
    and the writes are retried and the servos configured all the same."""
    bus.delay_replies(0.012, id=N, count=count)
    backend = _open(bus)
    try:
        _ticks(backend, len(SLOW_READS))  # a read's reply: every packet before it has been handled
        for servo_id in POSITIONS:
            snapshot = bus.servo(servo_id).snapshot()
            assert snapshot["torque_on"] and bus.servo(servo_id).read(Item.RETURN_DELAY_TIME) == 0
    finally:
        backend.close()


@pytest.mark.slow
def test_delayed_replies_to_plain_reads_and_writes_are_retried_not_taken(bus):
    """Torque on reads each servo's position alone and writes its goal and torque, acknowledged."""
    backend = _open(bus)
    try:
        backend.relax()
        bus.delay_replies(0.012, count=TRIES - 1)  # the last try gets through
        backend.torque(np.ones(N, dtype=bool), True)
        _ticks(backend, len(SLOW_READS))
        np.testing.assert_array_equal([bus.servo(i).read(Item.GOAL_POSITION) for i in backend.ids],
                                      [POSITIONS[i] for i in backend.ids])
        assert all(bus.servo(i).snapshot()["torque_on"] for i in backend.ids)
    finally:
        backend.close()


@pytest.mark.slow
def test_open_asks_a_bus_that_starts_slowly_again_within_its_deadline(bus):
    """A bus silent for its first replies (servos booting, an emulator not yet scheduled on a busy host) is
    asked again until `open_deadline_s`, not given up on after `TRIES`: the mock backend's start race."""
    silent = 6 * TRIES  # every ping of servo 1 and more: what TRIES alone would give up on
    bus.drop_replies(count=silent)
    backend = DynamixelBackend(_rig(N), port=bus.port)
    backend.open_deadline_s = 60.0  # generous: only a real fault misses it
    backend.open()
    try:
        _ticks(backend, len(SLOW_READS))
        assert bus.stats()["packets"] > silent
    finally:
        backend.close()


@pytest.mark.slow
def test_open_still_names_a_servo_that_never_answers_once_its_deadline_passed(bus):
    from controller.backend import BackendError

    bus.vanish(2)
    backend = DynamixelBackend(_rig(N), port=bus.port)
    backend.open_deadline_s = 0.0  # TRIES pings, as before
    try:
        with pytest.raises(BackendError, match=r"1 of \d+ servos does not answer on .*: IDs 2 \(j1\)"):
            backend.open()
    finally:
        backend.close()


def test_the_mock_backend_waits_longer_for_its_emulator_than_hardware_for_its_servos():
    from controller.dynamixel.bus import OPEN_DEADLINE_S
    from sim.mock_backend import MockBackend

    assert MockBackend.open_deadline_s >= 10.0 > DynamixelBackend.open_deadline_s == OPEN_DEADLINE_S
