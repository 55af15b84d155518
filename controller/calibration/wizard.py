"""The hand calibration as one state machine: readings in; the new rig text, its write and the dry run out.

Data form: raw Present Position ticks (floats, the servo's own frame, `ServoMap.raw_ticks`) for the hand
steps, a (N,) float sweep; a `JointCalibration` per joint; the rig YAML text before and after.

The steps (`STEPS`), each arrow from what it needs done first::

    torque_off ─► rest, positive, sweep ─► propose ─┬─► write ──► dry_run    (write_first: the desk)
                  (in any order; each may          └─► dry_run ─► write      (the terminal; write needs
                   be taken again)                                           no dry run: --no-dry-run)

`CalibrationWizard` holds one `JointWizard` per joint begun (``begin``: its torque off), each with its
readings; ``propose`` turns every begun joint's readings into a `JointCalibration` and the rig file's
new text and diff; ``write`` writes that text (``RIG.yaml.bak`` kept); ``dry_run`` drives one joint
slowly through the calibration being checked. Both front ends drive it: the terminal wizard
(`controller.cli.calibrate`) dry-runs the proposal before it writes it, and the desk's calibrate panel
(`controller.live.desk`) writes first and dry-runs what it wrote (``write_first=True``). A step asked for
too early raises `StepOrderError` naming the missing steps; the front end's own words for it can be given
as ``hints``. The machine does no I/O of its own except the write and the dry run: the front ends read
the ticks and say what happened.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path

import numpy as np

from controller.calibration.dry_run import DryRunReport, dry_run, reopen_with
from controller.calibration.joint import JointCalibration, calibrate_joint
from controller.calibration.rig_text import rig_diff, rig_from_text, update_rig_text, write_rig

#: The hand readings: taken in any order once torque is off, each may be taken again.
READINGS = ("rest", "positive", "sweep")

#: Every step, in the diagram's order.
STEPS = ("torque_off", *READINGS, "propose", "write", "dry_run")


class StepOrderError(ValueError):
    """A calibration step asked for before the steps it needs. step : the one asked for; missing : those needed."""

    def __init__(self, message: str, step: str, missing):
        super().__init__(message)
        self.step, self.missing = step, tuple(missing)


class JointWizard:
    """One joint's hand steps, its torque already off: rest, positive and sweep readings, then its proposal.

    rig : the rig as it is (the calibration being replaced). readings : {"rest": float, "positive": float,
    "sweep": (N,) float} raw ticks, the steps taken so far (an empty sweep counts as not taken).
    calibration : the last proposal, None before `propose`.
    """

    def __init__(self, rig, joint: str):
        self.rig = rig
        self.index = rig.joint_index(joint)
        self.joint = rig.joints[self.index]
        self.name = self.joint.name
        self.readings: dict[str, float | np.ndarray] = {}
        self.calibration: JointCalibration | None = None

    def rest(self, raw_ticks: float) -> float:
        """Step rest: the joint at its rest pose (joint angle 0), raw ticks; returns the reading."""
        self.readings["rest"] = float(raw_ticks)
        return self.readings["rest"]

    def positive(self, raw_ticks: float) -> float:
        """Step positive: the joint moved the positive way (as the rig's axis defines), raw ticks."""
        self.readings["positive"] = float(raw_ticks)
        return self.readings["positive"]

    def sweep(self, raw_ticks) -> np.ndarray:
        """Step sweep: (N,) raw ticks sampled while the joint went from one end to the other."""
        self.readings["sweep"] = np.asarray(raw_ticks, dtype=float).reshape(-1)
        return self.readings["sweep"]

    def mark(self, step: str, raw_ticks) -> float | np.ndarray:
        """One of `READINGS` by name (a front end's button)."""
        if step not in READINGS:
            raise ValueError(f"{step!r} is not a calibration reading ({', '.join(READINGS)})")
        return getattr(self, step)(raw_ticks)

    def missing(self) -> list[str]:
        """The readings `propose` still needs, in step order."""
        return [k for k in READINGS if k not in self.readings or not np.size(self.readings[k])]

    def propose(self) -> JointCalibration:
        """Step propose: zero, direction and range from the readings (`calibrate_joint`).

        Raises `StepOrderError` naming the readings not taken, `ConfigError` on readings it cannot trust.
        """
        missing = self.missing()
        if missing:
            raise StepOrderError(f"calibration of {self.name} needs step(s) {', '.join(missing)} first",
                                 "propose", missing)
        servo = self.joint.servo
        self.calibration = calibrate_joint(self.readings["rest"], self.readings["positive"], self.readings["sweep"],
                                           servo.model, gear_ratio=servo.gear_ratio, joint_name=self.name)
        return self.calibration


class CalibrationWizard:
    """The calibration of some joints of one rig, step by step (see the module's diagram).

    rig : the loaded rig (its file, ``rig.path``, is the one rewritten). write_first : the dry run checks
    what was written (the desk) rather than the proposal before the write (the terminal). hints : {step:
    message}, the front end's own words for a step asked for too early (default: one naming the missing
    steps).

    After `propose`: found ({joint: JointCalibration}, in the order begun), old_text, new_text and diff.
    After `write`: written_text. reports : {joint: DryRunReport} of the dry runs run.
    """

    def __init__(self, rig, *, write_first: bool = False, hints: Mapping[str, str] | None = None):
        self.rig = rig
        self.path = Path(rig.path)
        self.write_first = bool(write_first)
        self.hints = dict(hints or {})
        self.joints: dict[str, JointWizard] = {}
        self.found: dict[str, JointCalibration] = {}
        self.old_text: str | None = None
        self.new_text: str | None = None
        self.diff: str | None = None
        self.written_text: str | None = None
        self.reports: dict[str, DryRunReport] = {}
        self._unwritten = False  # a proposal not written yet
        self._rigs: dict[str, object] = {}  # text -> its Rig, built once (a backend and a dry run share it)

    # --- the order ------------------------------------------------------------------------------
    def missing(self, step: str) -> list[str]:
        """The steps `step` still needs, [] when it may run now.

        propose: a joint begun (torque_off) and its readings; write: a proposal not written yet (each is
        written once); dry_run: a proposal, or with write_first a write.
        """
        if step not in STEPS:
            raise ValueError(f"{step!r} is not a calibration step ({', '.join(STEPS)})")
        if step in ("torque_off", *READINGS):
            return [] if step == "torque_off" or self.joints else ["torque_off"]
        if step == "propose":
            if not self.joints:
                return ["torque_off"]
            return next((j.missing() for j in self.joints.values() if j.missing()), [])
        if step == "write":
            return [] if self._unwritten else ["propose"]
        if self.write_first:
            return [] if self.written_text is not None else ["write"]
        return [] if self.new_text is not None else ["propose"]

    def check(self, step: str) -> None:
        """Raise `StepOrderError` when `step` may not run yet."""
        missing = self.missing(step)
        if missing:
            raise StepOrderError(self.hints.get(step) or f"calibration of {self.path.name} needs step(s) "
                                 f"{', '.join(missing)} first", step, missing)

    # --- the steps ------------------------------------------------------------------------------
    def begin(self, joint: str, torque_off: Callable[[], object] | None = None) -> JointWizard:
        """Step torque_off for `joint`: `torque_off()` takes it off (None: the front end already did), then
        its `JointWizard` takes the readings. Beginning a joint again starts its readings afresh."""
        steps = JointWizard(self.rig, joint)
        if torque_off is not None:
            torque_off()
        self.joints[steps.name] = steps
        return steps

    def propose(self) -> dict[str, JointCalibration]:
        """Step propose: every begun joint's `JointCalibration`, and the rig file's new text and its diff.

        Reads the rig file as it is now. Raises `StepOrderError` (a joint's readings not all taken) or
        `ConfigError` (readings it cannot trust, a rig file it cannot edit); the last proposal then stays.
        """
        if not self.joints:
            self.check("propose")
        found = {name: steps.propose() for name, steps in self.joints.items()}  # a missing reading raises
        old = self.path.read_text(encoding="utf-8")
        new = old
        for name, cal in found.items():
            new = update_rig_text(new, name, cal, name=self.path.name)
        self.found, self.old_text, self.new_text = found, old, new
        self.diff = rig_diff(old, new, self.path)
        self._unwritten = True
        return found

    def write(self) -> str:
        """Step write: the proposal into the rig file (checked, ``RIG.yaml.bak`` kept, atomic); the diff.

        A proposal is written once; raises `StepOrderError` before a (new) proposal, `ConfigError` (nothing
        written) when the text is not a valid rig.
        """
        self.check("write")
        diff = write_rig(self.path, self.new_text)
        self.written_text, self._unwritten = self.new_text, False
        return diff

    @property
    def checked_rig(self):
        """The `Rig` of the calibration the dry run checks: the written text with write_first, else the proposal."""
        self.check("dry_run")
        text = self.written_text if self.write_first else self.new_text
        if text not in self._rigs:
            self._rigs[text] = rig_from_text(text, self.path)
        return self._rigs[text]

    def dry_run(self, backend, joint: str, *, reopen: bool = False, **kwargs) -> DryRunReport:
        """Step dry_run: `controller.calibration.dry_run.dry_run` of `joint` on `checked_rig`; its report.

        backend : open, built on `checked_rig`; or, with ``reopen``, an open dynamixel (or mock) backend on
        the old calibration, switched first (`reopen_with`). kwargs : `dry_run`'s (speed_fraction, clock,
        stop, ...). Raises as `dry_run` does (`DryRunRefused`: nothing moved).
        """
        rig = self.checked_rig
        if reopen:
            reopen_with(backend, rig)
        report = dry_run(rig, backend, joint, **kwargs)
        self.reports[report.joint] = report
        return report
