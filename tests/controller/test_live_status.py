"""Live inputs clamped or rejected are counted and told (issue 15), and `live`'s status line fits a terminal.

Before: OSC's 1000 degrees were clamped silently and NaN dropped silently, and the hero's status line was
~1,100 characters. The counts are by joint and reason (`controller.live.tally`), on the status line and in
the desk; warnings come through the command's own output, at a bounded rate.
"""

from __future__ import annotations

import logging
import math
import re

import pytest

from controller.backend import DryBackend
from controller.cli.live import STATUS_LEGEND, CliLog, status_line
from controller.clock import SimulatedClock
from controller.live.controller import LiveController
from controller.live.tally import NOT_A_NUMBER, OUT_OF_RANGE, InputTally, problems_summary
from kinematics import load_rig

from ..kinematics.rigs import CONFIGS


def _live(rig_name: str) -> LiveController:
    rig = load_rig(CONFIGS / "rigs" / f"{rig_name}.yaml")
    ctl = LiveController(rig, DryBackend(rig), clock=SimulatedClock(), input_timeout_s=10.0)
    ctl.open()
    return ctl


def test_clamped_and_rejected_inputs_are_counted_by_joint_and_reason():
    ctl = _live("arm3")
    assert ctl.set_joint("elbow", 1000.0)  # taken, at the range's end
    assert ctl.set_joint("elbow", -1000.0)
    assert ctl.set_joint("wrist", 10.0)  # inside: not counted
    assert not ctl.set_joint("wrist", math.nan)
    assert not ctl.set_joint("wrist", "loud")
    s = ctl.state()
    hi = math.degrees(ctl.limits.upper[ctl.joint_index("elbow")])
    lo = math.degrees(ctl.limits.lower[ctl.joint_index("elbow")])
    assert math.degrees(s.target[ctl.joint_index("elbow")]) == pytest.approx(lo)
    assert (s.clamped, s.rejected) == (2, 2)
    assert s.input_problems == {"elbow": {OUT_OF_RANGE: 2}, "wrist": {NOT_A_NUMBER: 2}}
    assert problems_summary(s.input_problems) == "rejected 2 (wrist 2), clamped 2 (elbow 2)"
    assert s.as_degrees(ctl.rig.joint_names)["clamped"] == 2 and hi > 0


def test_warnings_come_at_once_then_at_most_one_per_period_with_the_count_between(caplog):
    t = [0.0]
    tally = InputTally(warn_every_s=2.0, now=lambda: t[0])
    with caplog.at_level(logging.WARNING, logger="controller.live.tally"):
        for k in range(100):  # a 100 Hz stream of bad values for 1 s, then one more 2 s later
            t[0] = k / 100
            tally.note("elbow", NOT_A_NUMBER, "input nan is not a number: ignored")
        t[0] = 3.0
        tally.note("elbow", NOT_A_NUMBER, "input nan is not a number: ignored")
    messages = [r.getMessage() for r in caplog.records]
    assert messages == ["joint elbow: input nan is not a number: ignored",
                        "joint elbow: input nan is not a number: ignored (99 more like it since the last warning, "
                        "101 in all)"]


def test_the_library_warnings_print_as_the_commands_own_lines(capsys):
    with CliLog("live arm3"):
        logging.getLogger("controller.live.tally").warning("joint %s: clamped", "elbow")
    err = capsys.readouterr().err
    assert err == "live arm3: joint elbow: clamped\n"
    assert logging.getLogger("controller").propagate and not logging.getLogger("controller").handlers


@pytest.mark.parametrize("width", [80, 100, 160])
def test_the_heros_status_line_fits_the_terminal_and_leads_with_the_joints_furthest_off(width):
    ctl = _live("hero")
    names = ctl.rig.joint_names
    ctl.set_joint(names[5], 30.0)  # the target moves; the dry backend's present stays until a tick
    ctl.set_joint(names[2], -1000.0)
    line = status_line(ctl, width=width)
    assert len(line) <= width, line
    assert re.search(r"in 2/0/0/1 \|", line), line  # taken / ignored / rejected / clamped
    lo = math.degrees(ctl.limits.lower[2])
    first = line.split("|")[1].split()
    assert first[:2] == [names[2], f"0.0>{lo:.1f}"], line  # furthest from its target first
    assert re.search(r" \+\d+$", line), line  # the joints that did not fit, counted
    assert "present>target" in STATUS_LEGEND


def test_an_alarm_is_shortened_to_fit_not_dropped():
    ctl = _live("arm3")
    ctl._alarms["elbow"] = "servo 2 stopped answering (5 ticks) " * 10
    line = status_line(ctl, width=100)
    assert len(line) <= 100 and "ALARM 1: elbow: servo 2 stopped" in line and line.endswith("…")


def test_live_on_a_port_that_is_not_there_says_so_in_one_line(capsys):
    """A bus that cannot open: one line naming the port, exit 4 (a bus fault), no traceback, no claim about
    the servos' state (nothing was sent)."""
    from controller.cli import main

    argv = ["live", str(CONFIGS / "rigs" / "arm3.yaml"), "--backend", "dynamixel", "--port", "/dev/nonexistent",
            "--no-desk", "--no-audio"]
    assert main(argv) == 4
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["live arm3: not started: cannot open /dev/nonexistent: no such file or directory; is the U2D2 "
                   "plugged in? (`puppetrig scan` looks for servos)"]
