"""The live desk end to end: a real headless Chromium on the page, the mock backend (dynamixel-sdk on
the virtual Protocol 2.0 bus) behind it; and the desk's gate (token, Host, Origin) without a browser."""

from __future__ import annotations

import math
import threading
import time
import urllib.error
import urllib.request

import numpy as np
import pytest
import yaml

from controller.cli import main
from controller.live.desk import Desk, joint_branches
from controller.dynamixel.tables import Item
from controller.live.controller import LiveController
from controller.clock import MonotonicClock
from controller.safety import check_commands, limits_of
from controller.show import load_show
from kinematics import load_rig
from sim.mock_backend import MockBackend

from ..kinematics.rigs import CONFIGS

ARM3 = CONFIGS / "rigs" / "arm3.yaml"
# --- a desk on the mock backend ------------------------------------------------------------------
class RecordingMock(MockBackend):
    """Remembers every goal the host sent, to check the whole stream against the limits."""

    def open(self):
        self.sent = []
        super().open()

    def write_goals(self, angles):
        self.sent.append(np.array(angles))
        super().write_goals(angles)


class BusGoalWatch:
    """Polls each virtual servo's Goal Position register (what the bus received) in a thread."""

    def __init__(self, bus, ids):
        self.bus, self.ids, self.samples = bus, ids, []
        self._halt = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._halt.is_set():
            self.samples.append([self.bus.servo(i).read(Item.GOAL_POSITION) for i in self.ids])
            time.sleep(0.01)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._halt.set()
        self._thread.join(2)


def ticks_to_deg(rig, j, ticks):
    """Goal ticks to joint degrees from the rig's servo fields, written out here (not ServoMap)."""
    servo = rig.joints[j].servo
    per_rev = servo.model.resolution_ticks
    return (np.asarray(ticks, float) - servo.zero_ticks) * 360.0 / per_rev / servo.direction / servo.gear_ratio


@pytest.fixture
def desk_on_mock(tmp_path):
    made = []

    def make(show=None, token=None, timeout=10.0):
        rig = load_rig(ARM3)
        backend = RecordingMock(rig, physics=False)
        ctl = LiveController(rig, backend, clock=MonotonicClock(), input_timeout_s=timeout)
        ctl.open()
        ctl.start()
        desk = Desk(ctl, host="127.0.0.1", port=0, token=token, show_path=show).start()
        made.append((desk, ctl))
        return desk, ctl, backend

    yield make
    for desk, ctl in made:
        desk.close()
        ctl.close()


def open_page(browser, desk):
    page = browser.new_page(viewport={"width": 1280, "height": 900})
    page.goto(desk.url)
    page.get_by_role("slider").first.wait_for(timeout=30000)
    assert _poll(lambda: desk._clients > 0)  # the page's websocket is in: its inputs will arrive
    return page


def press_on_slider(page, desk, j, key, expect_deg):
    """Focus joint j's slider and press `key` until the desk has the value (a re-render can drop focus)."""
    for _ in range(3):
        page.get_by_role("slider").nth(j).focus()
        page.keyboard.press(key)
        if _poll(lambda: abs(desk._sliders[j].value - expect_deg) < 0.05, timeout_s=5):
            return
    raise AssertionError(f"the slider of joint {j} did not reach {expect_deg} (at {desk._sliders[j].value})")


def _shows_the_shell(page, shot) -> bool:
    page.screenshot(path=str(shot))
    from PIL import Image

    pixels = np.asarray(Image.open(shot).convert("RGB"), dtype=int)[:, :700]  # the 3-D view, left of the panel
    background = np.median(pixels.reshape(-1, 3), axis=0)
    drawn = np.abs(pixels - background).sum(axis=2) > 40
    skin = (pixels[..., 0] - pixels[..., 2] > 30) & (pixels[..., 0] > 120)
    return drawn.mean() > 0.005 and skin.sum() > 200


def _poll(predicate, timeout_s=10.0):
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(0.02)
    return predicate()


def test_branches_group_the_joints_by_limb():
    hero = load_rig(CONFIGS / "rigs" / "hero.yaml")
    groups = joint_branches(hero)
    assert sorted(j for js in groups.values() for j in js) == list(range(hero.n_joints))
    assert len(groups) >= 3  # a trunk and several limbs
    arm3 = load_rig(ARM3)
    assert list(joint_branches(arm3).values()) == [[0, 1, 2]]  # one chain: one group


# --- browser end to end --------------------------------------------------------------------------
def test_a_slider_moves_the_servo_within_its_limits_and_the_page_shows_the_shell(browser, desk_on_mock, tmp_path):
    # The CLI's input timeout: the open page keeps the move going after the key is let go.
    desk, ctl, backend = desk_on_mock(timeout=0.5)
    rig = ctl.rig
    ids = [j.servo.id for j in rig.joints]
    page = open_page(browser, desk)
    with BusGoalWatch(backend.bus, ids) as watch:
        press_on_slider(page, desk, 1, "End", 135.0)  # the slider jumps to the elbow's top, 135 degrees
        assert _poll(lambda: math.degrees(ctl.state().present[1]) > 134.0, timeout_s=30), ctl.state()
        n = len(watch.samples)
        assert _poll(lambda: len(watch.samples) > n + 2)  # the watch has read the bus since: the top goal is in
    goals_deg = ticks_to_deg(rig, 1, np.array(watch.samples)[:, 1])
    assert goals_deg.max() == pytest.approx(135.0, abs=0.1)
    lo, hi = math.degrees(rig.joints[1].lower), math.degrees(rig.joints[1].upper)
    assert ((goals_deg >= lo - 0.1) & (goals_deg <= hi + 0.1)).all()
    # What the host sent, tick by tick, kept the range, speed and acceleration limits.
    assert check_commands(np.array(backend.sent), limits_of(rig), rig.dt, np.zeros(3), names=rig.joint_names) == []
    # The page shows the shell: the 3-D view is not blank, and has the shell's skin colour in it (polled:
    # the page draws the shell when its mesh has arrived).
    shot = tmp_path / "desk.png"
    assert _poll(lambda: _shows_the_shell(page, shot), timeout_s=30), "no shell drawn in the 3-D view"
    page.close()


def test_teach_in_the_browser_capture_a_key_then_play_reproduces_it(browser, desk_on_mock, tmp_path):
    show = tmp_path / "taught.yaml"
    desk, ctl, backend = desk_on_mock(show=show)
    rig = ctl.rig
    page = open_page(browser, desk)
    page.get_by_text("all joints limp").click()
    assert _poll(lambda: not backend.torque_mask.any())
    # The test is the puppeteer's hand: it turns the virtual servos' horns.
    by_hand = [20.0, 45.0, -30.0]
    for j, deg in enumerate(by_hand):
        servo = rig.joints[j].servo
        ticks = servo.zero_ticks + deg / 360.0 * servo.model.resolution_ticks * servo.direction * servo.gear_ratio
        backend.bus.move_by_hand(servo.id, ticks)
    assert _poll(lambda: np.allclose(np.degrees(ctl.state().present), by_hand, atol=0.2))
    page.get_by_role("button", name="capture key").click()
    assert _poll(lambda: len(desk.book.keys("elbow")) == 1)
    page.get_by_role("button", name="save show").click()
    assert _poll(show.exists)
    taught = load_show(show, rig=rig)
    np.testing.assert_allclose(np.degrees(taught.sample([0.0])[0]), by_hand, atol=0.2)
    assert main(["play", str(show), "--backend", "mock", "--quiet"]) == 0
    page.close()


# --- teach on the mock backend without a browser -----------------------------------------------------
def test_a_recorded_take_saves_a_show_within_the_tolerance(desk_on_mock, tmp_path):
    show = tmp_path / "take.yaml"
    desk, ctl, backend = desk_on_mock(show=show)
    rig = ctl.rig
    ctl.torque("wrist", False)
    wrist = rig.joints[2].servo
    desk._tolerance.value = 0.5
    desk._toggle_take()
    t0 = time.monotonic()
    while (t := time.monotonic() - t0) < 1.5:  # the hand waves the wrist: 40 degrees at 1 Hz
        deg = 40.0 * math.sin(2 * math.pi * t)
        backend.bus.move_by_hand(wrist.id, wrist.zero_ticks + deg / 360.0 * wrist.model.resolution_ticks * wrist.direction)
        time.sleep(0.005)
    message = desk._toggle_take()
    assert "wrist" in message and "keys" in message
    desk._save()
    taught = load_show(show, rig=rig)
    keys = desk.book.keys("wrist")
    assert 4 <= len(keys) < 100  # thinned: a 1.5 s take at 100 Hz is 150 samples
    track = taught.sample(np.linspace(0, 1.4, 141))[:, 2]
    assert np.degrees(np.abs(track)).max() == pytest.approx(40.0, abs=3.0)


def test_saving_keeps_the_previous_show_as_a_backup(desk_on_mock, tmp_path):
    show = tmp_path / "wave.yaml"
    text = (CONFIGS / "shows" / "wave.yaml").read_text().replace("../rigs/arm3.yaml", str(ARM3))
    show.write_text(text)
    desk, ctl, backend = desk_on_mock(show=show)
    assert "wave" in ctl.shows and {"rest", "up"} <= set(ctl.poses)
    desk._pose_name.value = "reach"
    desk._capture_pose()
    desk._save()
    assert (tmp_path / "wave.yaml.bak").read_text() == text
    saved = yaml.safe_load(show.read_text())
    assert "reach" in saved["poses"] and "up" in saved["poses"]
    assert "reach" in ctl.poses  # offered at once, as a pose button and to OSC


# --- the gate ------------------------------------------------------------------------------------
def _get(url, headers=None):
    try:
        with urllib.request.urlopen(urllib.request.Request(url, headers=headers or {}), timeout=5) as r:
            return r.status, dict(r.headers)
    except urllib.error.HTTPError as e:
        return e.code, dict(e.headers)


def test_a_token_desk_refuses_page_loads_and_websockets_without_it(desk_on_mock):
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    desk, ctl, backend = desk_on_mock(token="s3cret")
    base = f"http://127.0.0.1:{desk.port}/"
    assert _get(base)[0] == 401
    assert _get(base + "?token=wrong")[0] == 401
    status, headers = _get(base + "?token=s3cret")
    assert status == 200 and "puppetrig_token=s3cret" in headers["Set-Cookie"]
    assert _get(base, {"Cookie": "puppetrig_token=s3cret"})[0] == 200
    ws = f"ws://127.0.0.1:{desk.port}/"
    with pytest.raises(InvalidStatus) as refused:
        connect(ws, subprotocols=["viser-v1"], open_timeout=5)
    assert refused.value.response.status_code == 401
    with connect(ws + "?token=s3cret", subprotocols=["viser-v1"], open_timeout=5):
        pass


def test_a_loopback_desk_refuses_other_hosts_and_other_sites(desk_on_mock):
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    desk, ctl, backend = desk_on_mock()
    base = f"http://127.0.0.1:{desk.port}/"
    assert _get(base)[0] == 200
    assert _get(base, {"Host": f"evil.example:{desk.port}"})[0] == 403  # DNS rebinding
    with pytest.raises(InvalidStatus) as refused:  # a page elsewhere opening a websocket to the desk
        connect(f"ws://127.0.0.1:{desk.port}/", origin="http://evil.example", open_timeout=5)
    assert refused.value.response.status_code == 403
    with connect(f"ws://127.0.0.1:{desk.port}/", origin=f"http://127.0.0.1:{desk.port}", open_timeout=5):
        pass


def test_closing_the_last_page_holds_the_puppet(desk_on_mock):
    desk, ctl, backend = desk_on_mock(timeout=60.0)
    desk._client_connected(None)
    ctl.set_joint("wrist", 150.0)
    desk._client_disconnected(None)
    assert _poll(lambda: ctl.state().watchdog)
    ticks = ctl.state().ticks
    assert _poll(lambda: ctl.state().ticks > ticks + 30)  # control ticks, not wall-clock time, since the hold
    held = ctl.state().target[2]
    assert math.degrees(held) < 150.0 - 1.0  # braked to rest where it could, not carried on


def test_the_desk_calibrates_a_reversed_offset_joint(tmp_path):
    """The desk's per-joint calibration finds a shoulder servo mounted reversed (-1) at tick 2400."""
    rig_path = tmp_path / "arm3.yaml"
    # arm3 with a shoulder four times as quick: the dry run (a fifth of the joint's limits, rest -> min -> max ->
    # rest) takes ~3 s of wall time instead of ~12; what is calibrated does not depend on the limits
    text = ARM3.read_text().replace("max_speed_dps: 180\n      max_accel_dps2: 900",
                                    "max_speed_dps: 720\n      max_accel_dps2: 3600", 1)
    assert text != ARM3.read_text()
    rig_path.write_text(text)
    rig = load_rig(rig_path)  # says direction +1, zero 2048: wrong for this shoulder
    true_ticks = lambda deg: 2400 - deg * 4096 / 360.0  # noqa: E731
    backend = MockBackend(rig, physics=False, positions_ticks={1: 2400, 2: 2048, 3: 2048})
    ctl = LiveController(rig, backend, clock=MonotonicClock(), input_timeout_s=10.0)
    with ctl:
        ctl.start()
        desk = Desk(ctl, port=0, shell=False).start()
        try:
            desk._cal_joint.value = "shoulder"
            desk._cal_begin()
            assert not backend.torque_mask[0]

            def hand(deg):
                backend.bus.move_by_hand(1, true_ticks(deg))
                raw = lambda: desk._raw_ticks(ctl.state().present)[0]  # noqa: E731
                assert _poll(lambda: abs(raw() - true_ticks(deg)) < 1.0)

            hand(0.0)
            desk._cal_mark("rest")
            hand(25.0)
            desk._cal_mark("positive")
            desk._cal_toggle_sweep()
            for deg in np.linspace(-80, 95, 12):
                hand(deg)
            message = desk._cal_toggle_sweep()
            assert "zero_ticks 2400, direction -1" in message
            desk._cal_write()
            hand(0.0)
            desk._cal_dry_run()  # in its own thread; the desk then drives with the new numbers
            desk._dry_thread.join(60)
            assert "dry run reached rest" in desk._message, desk._message
            assert ctl.rig.joints[0].servo.zero_ticks == 2400 and desk._sliders[0].min < -70
            assert ctl.set_joint("shoulder", 30.0)  # now in true degrees: the horn goes where it should
            assert _poll(lambda: abs(backend.bus.servo(1).read(Item.PRESENT_POSITION) - true_ticks(30.0)) < 3)
        finally:
            desk.close()
    calibrated = load_rig(rig_path)
    servo = calibrated.joints[0].servo
    assert (servo.zero_ticks, servo.direction) == (2400, -1)
    lo, hi = np.degrees([calibrated.joints[0].lower, calibrated.joints[0].upper])
    assert -77.5 <= lo <= -76 and 91 <= hi <= 92.5
    assert (tmp_path / "arm3.yaml.bak").read_text() == text


def test_alarms_show_a_warm_servo_then_the_fault_and_stop_applies_on_stop(desk_on_mock):
    desk, ctl, backend = desk_on_mock()
    rig = ctl.rig
    elbow = rig.joints[1].servo.id
    backend.bus.heat(elbow, rig.max_temperature_c - 5)  # warm, not yet a fault
    assert _poll(lambda: "elbow: warm" in desk._alarms.content)
    backend.bus.heat(elbow, rig.max_temperature_c + 5)  # on_fault stop: the loop stops on it
    assert _poll(lambda: "- fault: joint elbow" in desk._alarms.content)
    assert ctl.fault and "elbow" in ctl.fault
    desk._do(ctl.stop, "stopped")
    assert ctl.state().mode == "stopped" and backend.stopped_with == rig.on_stop
