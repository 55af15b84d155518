"""The desk's calibrate panel: one joint calibrated by hand on the page, as `puppetrig calibrate` does.

Data form: the panel's buttons drive one `controller.calibration.wizard.CalibrationWizard` (its order:
write first, then dry-run what was written), fed raw Present Position ticks computed from the live
controller's present angles (`ServoMap.raw_ticks` of the rig as it is). The steps: 0 torque off the
joint, 1 rest, 2 positive, 3 sweep (a take of the present angles between two presses), then the
proposal and its diff on the page, 4 write the rig (``RIG.yaml.bak`` kept), 5 the slow dry run in a
thread of its own: the live loop paused and the backend to itself (`LiveController.run_paused`), the
servos re-opened with the new calibration, the joint to rest, min, max and rest; the controller then
drives the new rig and the sliders take its ranges.

`CalibratePanel` is mixed into `controller.live.desk.Desk`: it uses the desk's ``controller``, ``rig``,
``server``, ``_sliders``, ``_message`` and ``_do``.
"""

from __future__ import annotations

import logging
import math
import threading
import types

import numpy as np

log = logging.getLogger(__name__)

#: The panel's words for a step pressed too early (its buttons are numbered 0 to 5).
CAL_HINTS = {"write": "no calibration proposed yet: steps 0 to 3 first",
             "dry_run": "write the calibration first (step 4)"}


class CalibratePanel:
    """The calibrate panel's state and buttons, for `Desk`."""

    def _init_calibrate(self) -> None:
        self._wizard = self._new_wizard()
        self._cal_steps = None  # the one joint's steps, after 0
        self._dry_thread: threading.Thread | None = None
        self._dry_stop = types.SimpleNamespace(signum=None)  # signum 2 (as Ctrl-C) from STOP ends a dry run

    def _build_calibrate(self, gui) -> None:
        gui.add_markdown("One joint, torque off: 1 put it at rest, 2 move it the positive way, "
                         "3 sweep it end to end, 4 write the rig (a .bak is kept), 5 watch it go slowly to "
                         "rest, min, max and rest with the new numbers (the desk then drives with them).")
        self._cal_joint = gui.add_dropdown("joint", options=list(self.rig.joint_names))
        gui.add_button("0 · torque off").on_click(lambda _: self._do(self._cal_begin, None))
        gui.add_button("1 · it is at rest").on_click(lambda _: self._do(lambda: self._cal_mark("rest"), None))
        gui.add_button("2 · moved positive").on_click(lambda _: self._do(lambda: self._cal_mark("positive"), None))
        self._cal_sweep = gui.add_button("3 · start sweep")
        self._cal_sweep.on_click(lambda _: self._do(self._cal_toggle_sweep, None))
        gui.add_button("4 · write rig", color="blue").on_click(lambda _: self._do(self._cal_write, None))
        gui.add_button("5 · slow dry run").on_click(lambda _: self._do(self._cal_dry_run, None))
        self._cal_md = gui.add_markdown("")

    def _raw_ticks(self, angles) -> np.ndarray:
        """Raw Present Position ticks from joint angles under the rig's present calibration (affine, exact)."""
        from controller.dynamixel.servo_map import ServoMap

        return ServoMap.from_rig(self.rig).raw_ticks(angles)

    def _new_wizard(self):
        """The panel's order: write first, then dry-run what was written."""
        from controller.calibration.wizard import CalibrationWizard

        return CalibrationWizard(self.rig, write_first=True, hints=CAL_HINTS)

    def _cal_begin(self) -> str:
        name = self._cal_joint.value
        self._wizard, self._cal_steps = self._new_wizard(), None  # afresh, as soon as 0 is pressed
        self._cal_steps = self._wizard.begin(name, torque_off=lambda: self.controller.torque(name, False))
        return f"calibrating {name}: torque off; put it at its rest pose, then press 1"

    def _cal_j(self) -> int:
        if self._cal_steps is None or self._cal_steps.name != self._cal_joint.value:
            raise ValueError("press 0 first for this joint")
        return self._cal_steps.index

    def _cal_mark(self, what: str) -> str:
        j = self._cal_j()
        tick = self._cal_steps.mark(what, self._raw_ticks(self.controller.state().present)[j])
        return f"{self._cal_steps.name}: {what} at tick {tick:.0f}"

    def _cal_toggle_sweep(self) -> str:
        j = self._cal_j()
        if not self.controller.recording:
            self.controller.start_take()
            self._cal_sweep.label = "3 · end sweep"
            return "sweeping: move it from one end of its travel to the other, then press 3 again"
        _, angles = self.controller.end_take()
        self._cal_sweep.label = "3 · start sweep"
        self._cal_steps.sweep(self._raw_ticks(angles)[:, j] if len(angles) else np.zeros(0))
        return self._cal_propose()

    def _cal_propose(self) -> str:
        self._cal_j()
        cal = self._wizard.propose()[self._cal_steps.name]
        self._cal_md.content = "```diff\n" + (self._wizard.diff or "no change") + "\n```"
        return (f"{self._cal_steps.name}: zero_ticks {cal.zero_ticks}, direction {cal.direction:+d}, range_deg "
                f"{list(cal.range_deg)} (reached {cal.reached_deg[0]:.1f}..{cal.reached_deg[1]:.1f}); press 4 to write")

    def _cal_write(self) -> str:
        self._wizard.write()
        return f"wrote {self.rig.path} (previous kept as .bak); press 5 for the slow dry run"

    def _cal_dry_run(self) -> str:
        """The new calibration, driven: the servos re-opened with it, then the wizard's dry run on the joint."""
        new_rig = self._wizard.checked_rig  # raises "write ... first" before step 4
        if self._dry_thread is not None and self._dry_thread.is_alive():
            raise ValueError("a dry run is running; STOP ends it")
        self._dry_stop.signum = None
        # Its own thread: page callbacks (STOP above all) must still run while the joint moves.
        self._dry_thread = threading.Thread(target=self._run_dry, args=(self._wizard, self._cal_steps.name, new_rig),
                                            name="puppetrig-dry-run", daemon=True)
        self._dry_thread.start()
        return f"{self._cal_steps.name}: slow dry run with the new calibration… (STOP brakes it and applies on_stop)"

    def _run_dry(self, wizard, name: str, new_rig) -> None:
        """The dry run with the live loop paused and the backend to itself; then the desk drives the new rig."""
        ctl = self.controller
        try:
            report = ctl.run_paused(lambda backend: wizard.dry_run(backend, name, reopen=True, stop=self._dry_stop),
                                    adopt=new_rig, stop_if=lambda report: report.on_stop is not None)
            self._wizard, self._cal_steps = self._new_wizard(), None
            if report.ok:
                legs = ", ".join(f"{leg.pose} {leg.reached_deg:.1f}°" for leg in report.legs)
                self._message = f"{name}: dry run reached {legs}; the desk drives with the new calibration"
            else:
                self._message = f"**{name}: dry run problems:** " + "; ".join(report.problems())
        except Exception as exc:  # the page shows why; the servos are in on_stop (dry_run saw to it)
            log.warning("desk: dry run: %s", exc)
            self._message = f"**dry run not done:** {exc}"
        finally:  # the servos may speak the new calibration even when the dry run failed: so do the sliders
            if ctl.rig is not self.rig:
                self.rig = ctl.rig
                self._rerange_sliders()

    def _rerange_sliders(self) -> None:
        for j, slider in self._sliders.items():
            joint = self.rig.joints[j]
            slider.min, slider.max = round(math.degrees(joint.lower), 2), round(math.degrees(joint.upper), 2)
