"""The slow dry run of a new calibration, torque on: one joint to rest, its range's min, its max, rest.

Data form: joint angles (J,) float radians in rig joint order; every goal written is kept, (T, J), in
the `DryRunReport`. It checks a new calibration before the puppeteer trusts it: on a backend opened
with the calibrated rig (`reopen_with` switches an open one), one joint goes from where it is to rest
(0 deg), to its range's min, to its max and back to rest, at a fraction of its speed and acceleration
limits, every goal through `controller.stream.CommandStream` (a minimum-jerk soft start per leg, each
command through its `Limiter` with the scaled limits); the other joints hold where they are. Ticks
run on an injected `Clock`: `SimulatedClock` for backends that follow the goals at once, a real (or
fast-forwarded) clock for servos, emulated or not, which move in real time.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

log = logging.getLogger(__name__)

#: The dry run moves at this fraction of the joint's max_speed_dps and max_accel_dps2.
DRY_RUN_SPEED_FRACTION = 0.2

#: A joint within this of a pose counts as having reached it: a loaded servo's holding error is well
#: under a degree, a wrong zero or direction is many degrees.
REACH_TOLERANCE_DEG = 1.5

#: How long (clock seconds) the dry run holds each pose waiting for the joint to settle on it, and on
#: how many reads in a row it must be within the tolerance.
SETTLE_TIMEOUT_S = 1.0
SETTLE_READS = 2

#: A joint this far behind its command has met something (a hard stop or a cable inside the proposed
#: range, a stalled servo): the dry run brakes and applies the rig's on_stop.
MAX_LAG_DEG = 10.0

#: ... on this many reads in a row: one garbled Present Position (a lost or short reply) is not a stall.
LAG_TICKS = 3

#: A joint further outside its new range than this when the dry run starts was moved after the sweep,
#: or the calibration read it wrong: the dry run refuses rather than drive it in from there.
FAR_OUTSIDE_DEG = 10.0

#: The poses of a dry run, in order: (name, joint degrees before clipping into the range).
DRY_RUN_POSES = ("rest", "min", "max", "rest")


class DryRunRefused(RuntimeError):
    """The dry run cannot start from the present pose; the message names the joint and what to do."""


@dataclass(frozen=True)
class DryRunLeg:
    """One move of a dry run.

    pose : "rest", "min" or "max". target_deg : the joint angle aimed at: rest is 0 deg (unless the range
    excludes it, then its nearer end), min and max are the range's ends half a servo tick inside, so
    the goal rounds to a tick inside the servo's position limits. reached_deg : the present angle when
    the leg ended.
    ok : ``|reached_deg - target_deg| <= tolerance`` within the settle time.
    """

    pose: str
    target_deg: float
    reached_deg: float
    ok: bool


@dataclass(frozen=True, eq=False)
class DryRunReport:
    """What `dry_run` did on one joint.

    joint : its name. legs : the legs run, in order (fewer than four when it stopped early).
    start_position : (J,) float rad, the pose read before the first command.
    commands : (T, J) float rad, every goal written, in order (T ticks).
    speed_fraction : of the rig's speed and acceleration limits. peak_speed_dps : the largest
    commanded speed of the joint, |Δcommand| / dt. stopped_by : the signal number of a stop request,
    else None. fault : why the dry run stopped on its own (the joint lagged its command), else None.
    on_stop : the state the servos were left in ("hold" / "relax") when it stopped early, else None.
    """

    joint: str
    legs: tuple[DryRunLeg, ...]
    start_position: np.ndarray = field(repr=False)
    commands: np.ndarray = field(repr=False)
    speed_fraction: float
    peak_speed_dps: float
    stopped_by: int | None = None
    fault: str | None = None
    on_stop: str | None = None

    @property
    def ok(self) -> bool:
        """Every pose reached, nothing stopped it."""
        return (self.stopped_by is None and self.fault is None and len(self.legs) == len(DRY_RUN_POSES)
                and all(leg.ok for leg in self.legs))

    def problems(self) -> list[str]:
        """One line per thing that went wrong, naming the joint; [] when `ok`."""
        out = [f"{self.joint}: {leg.pose} {leg.target_deg:g} deg not reached (got to {leg.reached_deg:.1f} deg)"
               for leg in self.legs if not leg.ok]
        if self.fault:
            out.append(f"{self.joint}: {self.fault}")
        if self.stopped_by is not None:
            out.append(f"{self.joint}: stopped by signal {self.stopped_by}")
        return out


def _apply_on_stop(rig, backend) -> str:
    from controller.backend import BackendError

    try:
        backend.stop(rig.on_stop)
    except BackendError as exc:  # a dead bus cannot take on_stop; say so, the caller still closes the port
        log.error("could not apply on_stop %s: %s", rig.on_stop, exc)
    return rig.on_stop


def dry_run(rig, backend, joint, speed_fraction: float = DRY_RUN_SPEED_FRACTION, clock=None, stop=None, *,
            tolerance_deg: float = REACH_TOLERANCE_DEG, settle_timeout_s: float = SETTLE_TIMEOUT_S,
            max_lag_deg: float | None = MAX_LAG_DEG) -> DryRunReport:
    """Move one joint slowly from where it is to rest (0 deg), its range's min, its max and rest again.

    rig : the rig with the calibration to check (not necessarily written yet, `rig_from_text`).
    backend : an open `Backend` built on `rig` (its servo map is the calibration being checked), torque on.
    joint : the joint's name (or index). speed_fraction : in (0, 1], of the joint's max_speed_dps and
    max_accel_dps2. clock : a `controller.clock.Clock` (default `MonotonicClock`). stop : an object whose
    ``signum`` becomes a signal number on a stop request (`controller.player.StopSignals`), checked every tick.

    Every command goes through a `Limiter` with the rig's range for the joint and the rig's speed and
    acceleration limits times `speed_fraction`; each leg is a minimum-jerk `soft_start` inside those, so
    it passes the limiter unchanged and peaks at ``speed_fraction · max_speed``. The other joints are
    commanded to hold where they were read at the start (their limits widened to take that pose in, so
    a joint not calibrated yet is never moved). After each leg the pose is held until the joint reads
    within `tolerance_deg` of it `SETTLE_READS` times in a row, at most `settle_timeout_s`; a miss is
    reported, and the run goes on.

    Returns a `DryRunReport`. A stop request brakes every joint to rest inside the acceleration limit;
    a joint more than `max_lag_deg` from its command on `LAG_TICKS` reads in a row (None: never) brakes
    too, reported as a fault; either way, or on an exception, the rig's on_stop is applied before
    returning (raising). After a complete run the servos hold the last pose, torque on. Raises
    `DryRunRefused` (nothing moved) when the joint is more than `FAR_OUTSIDE_DEG` outside its range at
    the start.
    """
    from controller.clock import MonotonicClock
    from controller.safety import Limits
    from controller.stream import CommandStream

    j = joint if isinstance(joint, (int, np.integer)) else rig.joint_index(joint)
    spec = rig.joints[j]
    fraction = float(speed_fraction)
    if not 0.0 < fraction <= 1.0:
        raise ValueError(f"speed_fraction: {speed_fraction} must be in (0, 1]")
    if backend.rig is not rig and backend.rig.joints[j].servo != spec.servo:
        raise ValueError(f"joint {spec.name}: the backend was opened with another calibration of its servo; "
                         "open it on the rig being checked")
    clock = clock if clock is not None else MonotonicClock()
    dt = rig.dt
    present = np.array(backend.read_state().position, dtype=float)
    lo, hi = spec.lower, spec.upper
    far = math.radians(FAR_OUTSIDE_DEG)
    if not (np.isfinite(present[j]) and lo - far <= present[j] <= hi + far):
        raise DryRunRefused(
            f"{rig.path.name}: joint {spec.name} (servo {spec.servo.id}) reads {math.degrees(present[j]):.1f} deg, "
            f"far outside its new range {math.degrees(lo):g}..{math.degrees(hi):g}; move it back into the range "
            "by hand (torque off) or calibrate it again")
    lower = np.minimum(rig.lower, present)
    upper = np.maximum(rig.upper, present)
    lower[j], upper[j] = lo, hi
    limits = Limits(lower=lower, upper=upper, max_speed=rig.max_speed * fraction,
                    max_accel=rig.max_accel * fraction)
    # A late tick moves the schedule back ("shift"): the plan gets slower than asked, never faster.
    stream = CommandStream(rig, backend, clock, limits, on_late="shift")
    stream.start(check=False, present=present)
    commands: list[np.ndarray] = []

    def tick(target: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The limited command toward `target`; the present position read just before it, and the previous
        command that present position is following."""
        previous = stream.limiter.position.copy()
        stream.wait()
        commands.append(stream.tick(target))
        return np.asarray(stream.state.position, dtype=float), previous
    hold = present.copy()
    lag_rad = None if max_lag_deg is None else math.radians(max_lag_deg)
    tol_rad = math.radians(tolerance_deg)
    legs: list[DryRunLeg] = []
    stopped_by = fault = on_stop = None
    lagging = 0  # reads in a row with the joint more than max_lag_deg from its command

    def interrupted(reading: np.ndarray, previous: np.ndarray) -> bool:
        nonlocal stopped_by, fault, lagging
        lagging = lagging + 1 if lag_rad is not None and not abs(reading[j] - previous[j]) <= lag_rad else 0
        if stop is not None and getattr(stop, "signum", None) is not None:
            stopped_by = stop.signum
        elif lagging >= LAG_TICKS:
            fault = (f"reads {math.degrees(reading[j]):.1f} deg, {math.degrees(abs(reading[j] - previous[j])):.1f} deg "
                     f"away from its command {math.degrees(previous[j]):.1f} deg (more than {max_lag_deg:g}): "
                     "something blocks it inside the new range, or the servo stalls; check it by hand")
        return stopped_by is not None or fault is not None

    # Aim half a tick inside the range ends: a goal rounded to the nearest tick then stays inside the
    # servo's Min/Max Position Limit, which the range sets rounded inward (`ServoMap.position_limits`).
    inset = min(math.pi / (spec.servo.model.resolution_ticks * spec.servo.gear_ratio), 0.25 * (hi - lo))
    aim = {"rest": 0.0, "min": lo + inset, "max": hi - inset}
    finished = False
    try:
        for pose in DRY_RUN_POSES:
            target = float(np.clip(aim[pose], lo + inset, hi - inset))
            goal = hold.copy()
            goal[j] = target
            reading = present
            for row in stream.soft_start(goal, speed_fraction=1.0):
                reading, previous = tick(row)
                if interrupted(reading, previous):
                    break
            else:
                near = 0
                for _ in range(max(SETTLE_READS, math.ceil(settle_timeout_s / dt))):
                    reading, previous = tick(goal)
                    near = near + 1 if abs(reading[j] - target) <= tol_rad else 0
                    if interrupted(reading, previous) or near >= SETTLE_READS:
                        break
            if stopped_by is not None or fault is not None:
                stream.brake(on_tick=lambda _, command: commands.append(command))
                on_stop = _apply_on_stop(rig, backend)
                break
            legs.append(DryRunLeg(pose, math.degrees(target), math.degrees(reading[j]),
                                  bool(abs(reading[j] - target) <= tol_rad)))
        finished = True
    finally:
        if not finished:  # an exception (a lost bus): leave the servos as the rig says
            _apply_on_stop(rig, backend)
    commands = np.array(commands).reshape(-1, rig.n_joints)
    path = np.concatenate([present[None, j], commands[:, j]])
    peak = float(np.abs(np.diff(path)).max() / dt) if len(commands) else 0.0
    return DryRunReport(joint=spec.name, legs=tuple(legs), start_position=present, commands=commands,
                        speed_fraction=fraction, peak_speed_dps=math.degrees(peak), stopped_by=stopped_by,
                        fault=fault, on_stop=on_stop)


def reopen_with(backend, rig) -> None:
    """Re-open an open dynamixel (or mock) backend on the same port with `rig`'s calibration.

    For the desk's dry run: after a calibration is written, the servos must be driven through the new
    map and position limits. The port is closed and the same backend object opened again (so a mock's
    virtual bus, which the object owns, keeps running and is stopped by its own close later); the
    open configures every servo afresh and turns torque on holding where each one is.
    """
    from controller.dynamixel.bus import DynamixelBackend

    if not isinstance(backend, DynamixelBackend):
        raise ValueError(f"the {backend.name} backend has no servos to calibrate; use --backend dynamixel or mock")
    port, baud = backend.port_path, backend.baudrate
    DynamixelBackend.close(backend)  # the port only; MockBackend.close would stop its virtual bus
    DynamixelBackend.__init__(backend, rig, port=port, baudrate=baud)
    DynamixelBackend.open(backend)
