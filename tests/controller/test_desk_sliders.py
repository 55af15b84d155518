"""The desk's sliders against a page that speaks viser's websocket protocol (no browser): a move held up
past the desk's sync periods is not undone (issue 15), and quick moves apply in the order sent."""

from __future__ import annotations

import contextlib
import math
import threading
import time

import pytest

from controller.backend import DryBackend
from controller.clock import MonotonicClock
from controller.live import desk_sliders
from controller.live.controller import LiveController
from controller.live.desk import Desk
from kinematics import load_rig

from ..kinematics.rigs import CONFIGS

ARM3 = CONFIGS / "rigs" / "arm3.yaml"
ELBOW = 1


class FakePage:
    """A desk page without a browser: it connects as the page's script does and sends slider values."""

    def __init__(self, desk):
        import msgspec
        import viser
        from viser._messages import ViewerCameraMessage
        from websockets.sync.client import connect

        self._encode = lambda message: msgspec.msgpack.encode(message.as_serializable_dict())
        self.ws = connect(f"ws://127.0.0.1:{desk.port}/", subprotocols=[f"viser-v{viser.__version__}"],
                          open_timeout=30)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        # viser counts a page as connected at its first camera message.
        self.ws.send(self._encode(ViewerCameraMessage((1.0, 0.0, 0.0, 0.0), (0.0, -1.0, 0.5), 1.0, 0.01, 100.0,
                                                      480, 640, (0.0, 0.0, 0.0), (0.0, 0.0, 1.0))))

    def _read(self) -> None:  # the server's messages are read and dropped, as a page that keeps up
        with contextlib.suppress(Exception):
            while True:
                self.ws.recv()

    def move(self, slider, deg: float) -> None:
        from viser._messages import GuiUpdateMessage

        self.ws.send(self._encode(GuiUpdateMessage(slider._impl.uuid, {"value": float(deg)})))

    def close(self) -> None:
        self.ws.close()
        self._reader.join(10)


def _poll(predicate, timeout_s=30.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.01)
    return predicate()


@pytest.fixture
def desk_and_page():
    rig = load_rig(ARM3)
    ctl = LiveController(rig, DryBackend(rig), clock=MonotonicClock(), input_timeout_s=60.0)
    ctl.open()
    ctl.start()
    desk = Desk(ctl, host="127.0.0.1", port=0, shell=False).start()
    page = FakePage(desk)
    try:
        assert _poll(lambda: desk._clients == 1)
        yield ctl, desk, page
    finally:
        page.close()
        desk.close()
        ctl.close()


def _syncs_pass(desk, n: int) -> bool:
    """Wait until the desk has synced its sliders `n` more times (each with the state of its moment)."""
    start = desk.counts["slider_syncs"]
    return _poll(lambda: desk.counts["slider_syncs"] >= start + n)


def test_a_move_held_up_past_sync_periods_is_not_undone_by_the_desk(desk_and_page, monkeypatch):
    ctl, desk, page = desk_and_page
    # No quiet period: only the rule for a move in flight may keep the sync off this slider.
    monkeypatch.setattr(desk_sliders, "SLIDER_QUIET_S", 0.0)
    entered, release = threading.Event(), threading.Event()
    set_joint = ctl.set_joint

    def held_up(name, deg):  # the controller is slow to take the move: the old target stays meanwhile
        entered.set()
        assert release.wait(60)
        return set_joint(name, deg)

    slider = desk._sliders[ELBOW]
    assert slider.value == 0.0 and ctl.state().target[ELBOW] == 0.0
    ctl.set_joint = held_up
    try:
        page.move(slider, 42.0)
        assert entered.wait(30)
        assert _syncs_pass(desk, 3)  # three syncs ran, each seeing the old target of 0 degrees
        assert ctl.state().target[ELBOW] == 0.0
        assert slider.value == 42.0  # not written back to 0: the page's slider does not jump back
        slider.value = 5.0  # even a write to the slider now (as the old sync did) cannot change the move
    finally:
        release.set()
    assert _poll(lambda: math.degrees(ctl.state().target[ELBOW]) == pytest.approx(42.0))
    assert _syncs_pass(desk, 3)
    assert slider.value == pytest.approx(42.0)  # the sync puts the slider at the target the move set
    assert math.degrees(ctl.state().target[ELBOW]) == pytest.approx(42.0)


def test_quick_moves_apply_in_the_order_the_page_sent_them(desk_and_page):
    ctl, desk, page = desk_and_page
    applied = []
    set_joint = ctl.set_joint

    def traced(name, deg):
        applied.append(deg)
        return set_joint(name, deg)

    ctl.set_joint = traced
    values = [10.0 + k for k in range(40)]
    slider = desk._sliders[ELBOW]
    for deg in values:
        page.move(slider, deg)
    assert _poll(lambda: len(applied) == len(values))
    assert applied == values
    assert math.degrees(ctl.state().target[ELBOW]) == pytest.approx(values[-1])
    assert desk.counts["slider_moves"] == len(values)


def test_inputs_clamped_or_rejected_are_told_on_the_desk(desk_and_page):
    """An OSC fader's 1000 degrees and a broken patch's NaN (issue 15): counted, and shown on the page."""
    ctl, desk, _ = desk_and_page
    ctl.set_joint("elbow", 1000.0)
    ctl.set_joint("wrist", math.nan)
    assert _poll(lambda: "inputs rejected 1 (wrist 1), clamped 1 (elbow 1)" in desk._status.content)
