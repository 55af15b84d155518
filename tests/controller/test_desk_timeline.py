"""The desk's timeline panel: scrubbing moves the puppet only through the controller's limits, play from the
playhead, inserts from the measured or the commanded pose; and in headless Chromium, a key edited and saved."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from controller.clock import MonotonicClock, SimulatedClock
from controller.live.controller import LiveController
from controller.live.desk import Desk
from controller.live.desk_timeline import TimelinePanel
from controller.safety import check_commands, limits_of
from controller.show import load_show
from kinematics import load_rig

from .test_desk import ARM3, RecordingMock, _poll, open_page

FAST_SHOW = """\
# keys far faster than the arm can go: a scrub across them must still keep every limit
name: fast
rig: {rig}
tracks:
  shoulder:
    keys: [[0, -80, linear], [0.2, 80, linear], [0.4, -80]]   # 800 deg/s asked, the arm does 180
  elbow:
    keys: [[0, 0], [0.1, 130, step], [0.5, -5]]
  wrist:
    keys:
      - [0, 140, linear]
      - [0.3, -140]
"""


class DeskStub:
    """What the panel takes from a desk: the controller, rig and show file, a loader, and the status line."""

    def __init__(self, controller, show_path):
        self.controller, self.rig, self.show_path = controller, controller.rig, show_path
        self.messages = []

    def _loader(self):
        return load_show

    def _do(self, action, message):
        self.messages.append(action())


@pytest.fixture
def fast_show(tmp_path):
    path = tmp_path / "fast.yaml"
    path.write_text(FAST_SHOW.format(rig=ARM3.as_posix()), encoding="utf-8")
    return path


@pytest.fixture
def on_mock():
    made = []

    def make():
        rig = load_rig(ARM3)
        backend = RecordingMock(rig, physics=False)
        ctl = LiveController(rig, backend, clock=SimulatedClock(), input_timeout_s=10.0)
        ctl.open()
        made.append(ctl)
        return ctl, backend

    yield make
    for ctl in made:
        ctl.close()


def test_a_scrub_never_sends_a_command_outside_the_limits_and_the_puppet_follows(fast_show, on_mock):
    ctl, backend = on_mock()
    rig = ctl.rig
    panel = TimelinePanel(DeskStub(ctl, fast_show), {"arm": [0, 1, 2]})
    show = load_show(fast_show, rig=rig)
    rng = np.random.default_rng(7)
    for t in rng.uniform(-0.1, 0.6, 40):  # a hand on the playhead: jumps both ways, some past the ends
        panel.scrub(float(t))
        assert panel.wait_scrubbed()
        ctl.run(max_ticks=int(rng.integers(1, 25)))
    panel.scrub(0.25)
    assert panel.wait_scrubbed()
    ctl.run(max_ticks=400)
    sent = np.array(backend.sent)
    assert len(sent) > 400
    assert check_commands(sent, limits_of(rig), rig.dt, np.zeros(3), names=rig.joint_names) == []
    lim = limits_of(rig)
    assert (sent >= lim.lower - 1e-9).all() and (sent <= lim.upper + 1e-9).all()
    # Hand-worked pose at 0.25 s: shoulder on its line 80 -> -80 over 0.2..0.4 s; elbow holds 130 (step);
    # wrist past its last key (0.3 s) only if later: on its cubic from 140 to -140, checked against the loader.
    np.testing.assert_allclose(np.degrees(sent[-1][:1]), [40.0], atol=1e-6)
    np.testing.assert_allclose(np.degrees(sent[-1][1]), 130.0, atol=1e-6)
    np.testing.assert_allclose(sent[-1], show.sample([0.25])[0], atol=1e-9)
    panel.close()


def test_play_from_the_playhead_soft_starts_there_and_ends_on_the_last_frame(fast_show, on_mock):
    ctl, backend = on_mock()
    rig = ctl.rig
    panel = TimelinePanel(DeskStub(ctl, fast_show), {"arm": [0, 1, 2]})
    panel.scrub(0.3)
    assert "from 0.3 s" in panel.play_from_playhead()
    ctl.run(max_ticks=600)
    sent = np.array(backend.sent)
    assert check_commands(sent, limits_of(rig), rig.dt, np.zeros(3), names=rig.joint_names) == []
    np.testing.assert_allclose(np.degrees(sent[-1]), [-80.0, -5.0, -140.0], atol=1e-6)
    panel.close()


def test_insert_takes_the_measured_or_the_commanded_pose(fast_show):
    rig = load_rig(ARM3)
    present, command = np.radians([10.0, 50.0, -20.0]), np.radians([12.0, 55.0, -20.0])  # 5 deg of sag on the elbow
    ctl = SimpleNamespace(rig=rig, limits=limits_of(rig),
                          state=lambda: SimpleNamespace(present=present, command=command))
    panel = TimelinePanel(DeskStub(ctl, fast_show), {"arm": [0, 1, 2]})
    panel.scrub(0.45)
    panel.select("elbow", 2)
    panel.insert("measured")
    elbow = panel.timeline.visible(1)
    assert [(k.t, k.deg) for k in elbow] == [(0.0, 0.0), (0.1, 130.0), (0.45, 50.0), (0.5, -5.0)]
    panel.undo()
    panel.insert("commanded", "all keyed joints")
    assert [k.deg for j in range(3) for k in panel.timeline.visible(j) if k.t == 0.45] == [12.0, 55.0, -20.0]
    panel.save()
    saved = load_show(fast_show, rig=rig)
    np.testing.assert_allclose(np.degrees(saved.sample([0.45])[0]), [12.0, 55.0, -20.0], atol=1e-9)
    panel.close()


# --- in the browser ------------------------------------------------------------------------------------
@pytest.fixture
def desk_without_shell(fast_show):
    """A desk on the mock with no 3-D shell: the timeline needs none, and software WebGL makes pages slow."""
    rig = load_rig(ARM3)
    ctl = LiveController(rig, RecordingMock(rig, physics=False), clock=MonotonicClock(), input_timeout_s=10.0)
    ctl.open()
    ctl.start()
    desk = Desk(ctl, host="127.0.0.1", port=0, show_path=fast_show, shell=False).start()
    yield desk, ctl
    desk.close()
    ctl.close()


@pytest.mark.slow
def test_in_the_browser_a_nudged_key_saves_and_reads_back_as_the_desk_showed(browser, desk_without_shell, fast_show):
    desk, ctl = desk_without_shell
    old = fast_show.read_text()
    page = open_page(browser, desk)
    page.get_by_role("button", name="nearest key").click()  # the playhead is at 0: shoulder's first key
    assert _poll(lambda: desk.timeline.selected == (0, 0))
    page.get_by_role("button", name="+1°").click()
    assert _poll(lambda: desk.timeline.timeline.dirty)
    assert desk.timeline.selected_key().deg == -79.0
    shown = desk.timeline.show()
    page.get_by_role("button", name="save timeline").click()
    assert _poll(lambda: fast_show.read_text() != old)
    assert fast_show.read_text() == old.replace("[[0, -80, linear]", "[[0, -79, linear]")
    saved = load_show(fast_show, rig=ctl.rig)
    t = np.linspace(0, 0.6, 601)
    np.testing.assert_allclose(saved.sample(t), shown.sample(t), atol=1e-9)
    assert math.degrees(saved.sample([0.0])[0, 0]) == pytest.approx(-79.0, abs=1e-9)
    assert (fast_show.parent / "fast.yaml.bak").read_text() == old
    page.close()
