"""`puppetrig calibrate RIG`: find each joint's zero_ticks, direction and range by hand, then check them.

Per joint, torque off: rest pose (zero_ticks), a move the positive way (direction), a sweep end to end
(range_deg, inside what was reached). Then the proposed values and the rig-file diff, then the slow dry
run: the servos are opened again with the NEW calibration (not written yet), torque on, and each
calibrated joint goes from where it is to rest, to its new min, to its new max and back to rest at 20 %
of its speed and acceleration limits, through the safety layer, the other joints holding. The puppeteer
confirms each joint first (Enter = run, s = skip, q = stop the dry run). Only then is the rig written
(on "y"; with --yes when the dry run found nothing wrong), atomically, the old one kept as RIG.yaml.bak.

Why the dry run comes before the write: it is the check that the numbers are right, so the puppeteer
sees the joint go to rest and to both ends of its new range, in the right direction, before the rig file
trusts them; a calibration that lands wrong (a joint that misses a pose or meets a hard stop) is not
written by --yes, and on "n" the file is left as it was. The dry run uses the proposed values exactly as
they will be written: the rig it runs is built from the new text (`controller.calibration.rig_text.rig_from_text`).

Ctrl-C (or SIGTERM) during the dry run brakes every joint to rest inside its acceleration limit and leaves
the servos in the rig's on_stop state (hold: torque on where they stopped; relax: torque off); the rig
file is unchanged and the exit status is 130 (143). After a dry run that ran to the end the servos are
left in on_stop too, as after `puppetrig play`. The steps' order, the math, the YAML edit and the dry run's
motion are in `controller.calibration` (its `wizard.CalibrationWizard`, which the desk's calibrate panel drives
too); this module only prompts and samples.
"""

from __future__ import annotations

import contextlib
import sys
import threading
import time
from dataclasses import dataclass, field

SAMPLE_HZ = 50.0
EXIT_NOT_WRITTEN = 1
EXIT_INTERRUPTED = 130


def add_calibrate_parser(sub) -> None:
    cal = sub.add_parser(
        "calibrate", help="find each joint's zero, direction and range by hand, torque off; then a slow dry run",
        description="Walk through each joint with torque off: put it at its rest pose (sets servo.zero_ticks), "
                    "move it the positive way (sets servo.direction), sweep it end to end (proposes range_deg "
                    "inside what was reached). Shows the diff, then a slow dry run with torque on and the new "
                    "values (not yet written): each calibrated joint goes to rest, to its new min, to its new "
                    "max and back to rest at 20% of its speed limits, the other joints holding; Enter runs a "
                    "joint, s skips it, q stops the dry run (the rig's on_stop applies, as on Ctrl-C). Then it "
                    "writes the rig file back, keeping comments and a RIG.yaml.bak backup.")
    cal.add_argument("rig", help="the rig YAML file (rewritten in place)")
    cal.add_argument("--joint", action="append", metavar="NAME",
                     help="calibrate only this joint (repeatable; default: every joint)")
    cal.add_argument("--backend", choices=("dynamixel", "mock"), default="dynamixel",
                     help="dynamixel: real servos (default); mock: emulated servos, for a rehearsal")
    cal.add_argument("--port", help="with --backend dynamixel: the serial port (default: the rig's bus.port)")
    cal.add_argument("--yes", action="store_true",
                     help="ask nothing after the hand steps: run the dry run of every calibrated joint without "
                          "waiting for Enter (Ctrl-C still stops it), and write the rig when the dry run reached "
                          "every pose; one that misses a pose or meets something leaves the rig unwritten (exit 1)")
    cal.add_argument("--no-dry-run", action="store_true",
                     help="skip the slow dry run with torque on (servos stay torque off); check the calibration "
                          "later with a slow show (`puppetrig play --speed 0.2`)")
    cal.set_defaults(func=cmd_calibrate)


def _sample_until_enter(backend, j: int, prompt: str, ask=input) -> list[float]:
    """Raw ticks of joint `j` at ~SAMPLE_HZ in a thread until the puppeteer presses Enter."""
    from controller.calibration.joint import read_raw_ticks

    samples: list[float] = []
    stop = threading.Event()
    errors: list[BaseException] = []

    def run():
        period = 1.0 / SAMPLE_HZ
        next_t = time.monotonic()
        while not stop.is_set():
            try:
                samples.append(float(read_raw_ticks(backend)[j]))
            except BaseException as exc:  # noqa: BLE001 (reported in the main thread)
                errors.append(exc)
                return
            next_t += period
            stop.wait(max(0.0, next_t - time.monotonic()))

    thread = threading.Thread(target=run, name="calibrate-sampler", daemon=True)
    thread.start()
    try:
        ask(prompt)
    finally:
        stop.set()
        thread.join()
    if errors:
        raise errors[0]
    return samples


def calibrate_interactive(rig, backend, joint_names, ask=input, say=print, wizard=None) -> dict:
    """Prompt through each named joint on an open backend; {joint name: JointCalibration}.

    wizard : the `CalibrationWizard` the hand steps go into (default: a new one on `rig`).
    """
    from controller.calibration.joint import read_raw_ticks
    from controller.calibration.wizard import CalibrationWizard

    wizard = wizard if wizard is not None else CalibrationWizard(rig)
    backend.relax()
    for name in joint_names:
        steps = wizard.begin(name)  # its torque is off: every servo was relaxed above
        j, servo = steps.index, steps.joint.servo
        say(f"\n== {name} (servo {servo.id}, torque off)")
        ask(f"Put {name} at its rest pose (joint angle 0) and press Enter ")
        steps.rest(read_raw_ticks(backend)[j])
        ask(f"Move {name} the positive way (as the rig's axis defines) a good 20 deg or more and press Enter ")
        positive = steps.positive(read_raw_ticks(backend)[j])
        sweep = _sample_until_enter(backend, j, f"Sweep {name} slowly from one end to the other; Enter when done ",
                                    ask)
        steps.sweep(sweep or [positive])
        cal = steps.propose()
        say(f"{name}: zero_ticks {cal.zero_ticks} (was {servo.zero_ticks}), direction {cal.direction:+d} "
            f"(was {servo.direction:+d}), reached {cal.reached_deg[0]:.1f}..{cal.reached_deg[1]:.1f} deg, "
            f"range_deg [{cal.range_deg[0]}, {cal.range_deg[1]}]")
    return {name: steps.calibration for name, steps in wizard.joints.items()}


@dataclass
class DryRunOutcome:
    """What `dry_run_interactive` did: reports by joint name, the joints skipped, and why it ended early.

    stopped_by : a signal number (Ctrl-C: 2) when a stop request ended it; quit : True after "q".
    problems : one line per joint that missed a pose, lagged its command or could not start.
    """

    reports: dict = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    problems: list[str] = field(default_factory=list)
    stopped_by: int | None = None
    quit: bool = False


def _ask_dry_run(name: str, rig, ask) -> str:
    """'run', 'skip' or 'quit' from the puppeteer's answer; asks again on anything else."""
    import math

    joint = rig.joints[rig.joint_index(name)]
    prompt = (f"Dry run {name}, torque on: rest -> min {math.degrees(joint.lower):g} -> max "
              f"{math.degrees(joint.upper):g} -> rest. Enter = run, s = skip, q = stop ")
    while True:
        answer = ask(prompt).strip().lower()
        if answer in ("", "y", "yes", "run"):
            return "run"
        if answer in ("s", "skip"):
            return "skip"
        if answer in ("q", "quit", "stop"):
            return "quit"
        prompt = f"Dry run {name}: Enter = run, s = skip, q = stop "


def dry_run_interactive(wizard, backend, joint_names, ask=input, say=print, clock=None, confirm: bool = True,
                        speed_fraction: float | None = None) -> DryRunOutcome:
    """The slow dry run of each named joint: `wizard`'s dry_run step on `backend` (built on its `checked_rig`,
    the new calibration, not open yet).

    Opens it (torque on, every servo holding where it is), asks before each joint when `confirm`, runs
    `CalibrationWizard.dry_run` under `StopSignals` (Ctrl-C brakes and stops), and on every way out
    (done, "q", a stop request, Ctrl-C at a prompt, an error) applies the rig's on_stop and closes it.
    """
    from controller.backend import BackendError
    from controller.calibration.dry_run import DRY_RUN_SPEED_FRACTION, REACH_TOLERANCE_DEG, DryRunRefused
    from controller.player import StopSignals

    rig = wizard.checked_rig
    fraction = DRY_RUN_SPEED_FRACTION if speed_fraction is None else speed_fraction
    outcome = DryRunOutcome()
    say(f"\n== slow dry run, torque on, the new calibration, {fraction:.0%} of each joint's speed limits "
        f"(Ctrl-C stops and leaves the servos in on_stop: {rig.on_stop})")
    opened = False
    try:
        backend.open()
        opened = True
        for name in joint_names:
            choice = _ask_dry_run(name, rig, ask) if confirm else "run"
            if choice == "quit":
                outcome.quit = True
                say(f"calibrate: dry run stopped; servos left in on_stop ({rig.on_stop})")
                break
            if choice == "skip":
                outcome.skipped.append(name)
                say(f"{name}: dry run skipped")
                continue
            try:
                with StopSignals() as signals:
                    report = wizard.dry_run(backend, name, speed_fraction=fraction, clock=clock, stop=signals)
            except DryRunRefused as exc:
                outcome.problems.append(f"{name}: {exc}")
                say(f"{name}: {exc}", file=sys.stderr)
                continue
            outcome.reports[name] = report
            outcome.problems += report.problems()
            path = " -> ".join(f"{leg.pose} {leg.reached_deg:.1f}" for leg in report.legs)
            if report.ok:
                say(f"{name}: {path} deg, each within {REACH_TOLERANCE_DEG:g} deg; peak {report.peak_speed_dps:.0f} "
                    "deg/s")
            else:
                for line in report.problems():
                    say(line, file=sys.stderr)
            if report.stopped_by is not None:
                outcome.stopped_by = report.stopped_by
                break
            if report.fault is not None:
                say(f"calibrate: dry run stopped; servos left in on_stop ({rig.on_stop})", file=sys.stderr)
                break
    finally:
        try:
            if opened:
                backend.stop(rig.on_stop)
        except BackendError as exc:
            say(f"calibrate: could not apply on_stop ({rig.on_stop}): {exc}", file=sys.stderr)
        finally:
            backend.close()
    return outcome


@contextlib.contextmanager
def _backends(args, rig):
    """A factory `make(rig) -> Backend` on one bus: the calibration runs on the old rig, the dry run on the new.

    With --backend mock the emulated servos (`sim.virtual_bus.VirtualBus`) live across both, as a real
    puppet's servos do, and the same dynamixel backend code talks to them.
    """
    from controller.dynamixel.bus import DynamixelBackend

    if args.backend == "mock":
        from sim.virtual_bus import VirtualBus

        with VirtualBus.from_rig(rig) as bus:
            yield lambda r: DynamixelBackend(r, port=bus.port)
    else:
        yield lambda r: DynamixelBackend(r, port=args.port)


def cmd_calibrate(args) -> int:
    return run_calibrate(args)


def run_calibrate(args, make_backend=None, ask=input, say=print, clock=None) -> int:
    """The whole `puppetrig calibrate`, with its prompts, backends and clock injectable (tests).

    make_backend : ``make(rig) -> Backend``, a backend not yet open on the bus for that rig (default: from
    --backend / --port). clock : the dry run's `Clock` (default `MonotonicClock`). Exit status: 0 written
    (or nothing to write), 1 not written (declined, input ended, or --yes after a dry run that found a
    problem), 4 a bus fault, 130 / 143 stopped by Ctrl-C / SIGTERM (the rig file unchanged).
    """
    from pathlib import Path

    from kinematics import ConfigError, load_rig

    from controller.backend import BackendError
    from controller.calibration.wizard import CalibrationWizard
    from controller.player import EXIT_FAULT

    rig = load_rig(args.rig)
    names = [j.name for j in rig.joints]
    if not names:
        raise ConfigError([f"{rig.path.name}: bones: the rig has no joints, so there is nothing to calibrate"])
    if len(rig.bus_names) > 1:  # the wizard and its dry run drive one bus
        raise ConfigError([f"{rig.path.name}: buses: calibrate drives one bus, and rig {rig.name} has "
                           f"{len(rig.bus_names)} ({', '.join(rig.bus_names)}); calibrate a one-bus copy of the rig"])
    chosen = args.joint or names
    for name in chosen:
        if name not in names:
            raise ConfigError([f"--joint: no joint named {name!r} in {rig.path.name} (joints: {', '.join(names)})"])
    path = Path(args.rig)
    wizard = CalibrationWizard(rig)  # the terminal's order: dry run the proposal, then write it
    left = "torque off"  # the servos' state if Ctrl-C comes now
    with contextlib.ExitStack() as stack:
        if make_backend is None:
            make_backend = stack.enter_context(_backends(args, rig))
        try:
            backend = make_backend(rig)
            try:
                backend.open()  # configures the servos; torque comes on holding where they are
                calibrate_interactive(rig, backend, chosen, ask=ask, say=say, wizard=wizard)
            finally:
                try:
                    backend.relax()
                finally:
                    backend.close()
            found = wizard.propose()
            diff = wizard.diff
            say(diff if diff else "calibrate: the rig file already has these values", end="" if diff else "\n")
            outcome = None
            if not args.no_dry_run:
                new_rig = wizard.checked_rig
                left = f"in on_stop ({new_rig.on_stop})"
                outcome = dry_run_interactive(wizard, make_backend(new_rig), list(found), ask=ask, say=say,
                                              clock=clock, confirm=not args.yes)
        except KeyboardInterrupt:
            say(f"\ncalibrate: stopped; servos left {left}; the rig file is unchanged", file=sys.stderr)
            return EXIT_INTERRUPTED
        except EOFError:
            say("\ncalibrate: the input ended before the last question; the rig file is unchanged", file=sys.stderr)
            return EXIT_NOT_WRITTEN
        except BackendError as exc:
            say(f"calibrate: {exc}; the rig file is unchanged", file=sys.stderr)
            return EXIT_FAULT
    if outcome is not None and outcome.stopped_by is not None:
        say(f"calibrate: stopped by signal {outcome.stopped_by}; servos left {left}; the rig file is unchanged",
            file=sys.stderr)
        return 128 + outcome.stopped_by
    problems = outcome.problems if outcome is not None else []
    if not diff:
        return EXIT_NOT_WRITTEN if problems else 0
    if args.yes:
        if problems:
            say("calibrate: not written: the dry run found a problem (above); move the joint by hand to check, "
                "calibrate it again, or run without --yes to write anyway", file=sys.stderr)
            return EXIT_NOT_WRITTEN
    else:
        warn = " The dry run found a problem (above)." if problems else ""
        try:
            answer = ask(f"Write {path} (old one kept as {path.name}.bak)?{warn} [y/N] ")
        except (EOFError, KeyboardInterrupt):
            answer = ""
        if answer.strip().lower() != "y":
            say("calibrate: not written")
            return EXIT_NOT_WRITTEN
    wizard.write()
    check = "play a slow show (`puppetrig play --speed 0.2`) to check"
    if outcome is None:
        done = f"no dry run (--no-dry-run): {check}"
    elif problems:
        done = "written although the dry run found a problem"
    elif unchecked := [n for n in found if n not in outcome.reports]:
        done = f"not dry-run: {', '.join(unchecked)}; {check}"
    else:
        done = "the dry run reached every pose"
    say(f"calibrate: wrote {path}; backup {path.name}.bak; {done}")
    return 0
