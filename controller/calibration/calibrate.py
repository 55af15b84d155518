"""Joint calibration from hand-moved servos: raw ticks in, rig-file values out.

Data form: raw Present Position ticks (the servo's own frame, before the rig's `ServoMap`), floats;
one rest reading, one reading after a move the positive way, and a sweep (N,) end to end. Out comes
a frozen `JointCalibration` (zero_ticks, direction, range_deg, reached_deg) and an edit of the rig
YAML text that changes only that joint's ``servo.zero_ticks``, ``servo.direction`` and ``range_deg``
scalars, byte for byte everything else (comments, flow or block style, key order) kept.

Raw ticks are read through the backend's public API: ``read_state()`` gives the map's angles, and the
map is affine, so ``zero_ticks + angle · ticks_per_rad`` is the Present Position exactly
(`read_raw_ticks`). No second port, no private SDK calls.

The slow dry run (`dry_run`) checks a new calibration with torque on before the puppeteer trusts it:
on a backend opened with the calibrated rig, one joint goes from where it is to rest (0 deg), to its
range's min, to its max and back to rest, at a fraction of its speed and acceleration limits, every
goal through `controller.safety` (a minimum-jerk `soft_start` per leg, each command through a
`Limiter` with the scaled limits); the other joints hold where they are. Ticks run on an injected
`Clock`: `SimulatedClock` for backends that follow the goals at once, a real (or fast-forwarded) clock
for servos, emulated or not, which move in real time.
"""

from __future__ import annotations

import difflib
import logging
import math
import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from kinematics import ConfigError
from kinematics.files import write_atomic
from kinematics.servos import ServoModel

log = logging.getLogger(__name__)

#: A move the positive way must turn the joint at least this far, so noise and backlash (a few
#: ticks, well under a degree) cannot flip the direction.
MIN_POSITIVE_MOVE_DEG = 5.0

#: The proposed range stays this far inside what the sweep reached: the hand-found ends are hard
#: stops or cable limits, and the servo should never drive into them.
RANGE_MARGIN_DEG = 3.0

#: Narrowest range worth proposing; less means the sweep did not really go end to end.
MIN_RANGE_DEG = 2.0


@dataclass(frozen=True)
class JointCalibration:
    """What a calibration found for one joint.

    zero_ticks : raw ticks at the rest pose (joint angle 0).
    direction : +1 when positive joint angles raise the servo's ticks, -1 when they lower them.
    range_deg : (min, max) whole degrees, ``RANGE_MARGIN_DEG`` inside the reach, within the servo's travel.
    reached_deg : (min, max) joint degrees the sweep actually reached.
    """

    zero_ticks: int
    direction: int
    range_deg: tuple[int, int]
    reached_deg: tuple[float, float]


def calibrate_joint(raw_ticks_rest: float, raw_ticks_positive: float, raw_ticks_sweep, servo_model: ServoModel,
                    gear_ratio: float = 1.0, joint_name: str = "joint",
                    margin_deg: float = RANGE_MARGIN_DEG) -> JointCalibration:
    """Zero, direction and a proposed range from raw ticks.

    raw_ticks_sweep : (N,) float, N >= 1, Present Position samples while the joint was swept end to end.
    Raises `ConfigError` (one line, naming `joint_name` and a next step) on a move too small to trust,
    a rest pose outside the servo's position-mode travel, or a sweep too narrow for a range.
    """
    sweep = np.asarray(raw_ticks_sweep, dtype=float)
    if sweep.ndim != 1 or sweep.size == 0:
        raise ValueError(f"raw_ticks_sweep: expected (N,) with N >= 1, got shape {sweep.shape}")
    if not gear_ratio > 0:
        raise ValueError(f"gear_ratio: {gear_ratio} must be positive")
    ticks_per_deg = servo_model.resolution_ticks / 360.0 * gear_ratio
    zero = int(round(float(raw_ticks_rest)))
    if not servo_model.position_min_ticks <= zero <= servo_model.position_max_ticks:
        raise ConfigError([f"{joint_name}: the rest pose reads tick {zero}, outside the {servo_model.name}'s "
                           f"{servo_model.position_min_ticks}..{servo_model.position_max_ticks} in position mode; "
                           "re-seat the horn nearer the middle of its turn and calibrate again"])
    moved_deg = (float(raw_ticks_positive) - float(raw_ticks_rest)) / ticks_per_deg
    if abs(moved_deg) < MIN_POSITIVE_MOVE_DEG:
        raise ConfigError([f"{joint_name}: the positive move turned it only {abs(moved_deg):.1f} deg "
                           f"(needs {MIN_POSITIVE_MOVE_DEG:g} or more); move it further the positive way, "
                           "a good 20 deg"])
    direction = 1 if moved_deg > 0 else -1
    samples = np.concatenate([sweep, [float(raw_ticks_rest), float(raw_ticks_positive)]])
    angles = (samples - zero) / (direction * ticks_per_deg)
    reached = (float(angles.min()), float(angles.max()))
    # The servo's position-mode travel, in joint degrees: load_rig refuses a range beyond it.
    ends = (np.array([servo_model.position_min_ticks, servo_model.position_max_ticks]) - zero) / (direction * ticks_per_deg)
    lo = max(math.ceil(reached[0] + margin_deg - 1e-9), math.ceil(ends.min() - 1e-9))
    hi = min(math.floor(reached[1] - margin_deg + 1e-9), math.floor(ends.max() + 1e-9))
    if hi - lo < MIN_RANGE_DEG:
        raise ConfigError([f"{joint_name}: the sweep reached only {reached[0]:.1f}..{reached[1]:.1f} deg, too "
                           f"little for a range {margin_deg:g} deg inside it; sweep it from one end to the other"])
    return JointCalibration(zero_ticks=zero, direction=direction, range_deg=(int(lo), int(hi)), reached_deg=reached)


def read_raw_ticks(backend) -> np.ndarray:
    """Present Position (J,) float raw ticks of an open `DynamixelBackend` (or `MockBackend`), rig joint order.

    Inverts the backend's affine map on ``read_state().position``; exact to float rounding.
    """
    state = backend.read_state()
    return backend.map.zero_ticks + np.asarray(state.position, dtype=float) * backend.map.ticks_per_rad


# --- editing the rig text ---------------------------------------------------------------------------

def _get(mapping: yaml.MappingNode, key: str):
    for k, v in mapping.value:
        if isinstance(k, yaml.ScalarNode) and k.value == key:
            return k, v
    return None, None


def _find_joint(root, joint_name: str, name: str):
    _, bones = _get(root, "bones") if isinstance(root, yaml.MappingNode) else (None, None)
    names = []
    if isinstance(bones, yaml.SequenceNode):
        for bone in bones.value:
            if not isinstance(bone, yaml.MappingNode):
                continue
            _, joint = _get(bone, "joint")
            if isinstance(joint, yaml.MappingNode):
                _, jname = _get(joint, "name")
                if isinstance(jname, yaml.ScalarNode):
                    if jname.value == joint_name:
                        return joint
                    names.append(jname.value)
    near = difflib.get_close_matches(joint_name, names, n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    raise ConfigError([f"{name}: no joint named {joint_name!r}{hint} (joints: {', '.join(names) or 'none'})"])


def _insert_key(text: str, mapping: yaml.MappingNode, key: str, value: str) -> tuple[int, int, str]:
    """An edit (start, end, replacement) adding ``key: value`` at the end of `mapping`."""
    if mapping.flow_style:
        close = text.rindex("}", 0, mapping.end_mark.index)
        sep = ", " if mapping.value else ""
        return close, close, f"{sep}{key}: {value}"
    first_key = mapping.value[0][0]
    indent = " " * first_key.start_mark.column
    at = mapping.value[-1][1].end_mark.index
    if at > 0 and text[at - 1] == "\n":
        return at, at, f"{indent}{key}: {value}\n"
    eol = text.find("\n", at)
    eol = len(text) if eol < 0 else eol
    return eol, eol, f"\n{indent}{key}: {value}"


def update_rig_text(yaml_text: str, joint_name: str, calibration: JointCalibration, name: str = "<rig>") -> str:
    """The rig YAML with `joint_name`'s servo.zero_ticks, servo.direction and range_deg set from `calibration`.

    Only those scalars change (a missing zero_ticks or direction is added to the servo mapping); comments,
    flow and block styles and every other byte stay. Raises `ConfigError` (one line) when the joint,
    its servo or a two-number range_deg is missing.
    """
    try:
        root = yaml.compose(yaml_text, Loader=yaml.SafeLoader)
    except yaml.YAMLError as exc:
        raise ConfigError([f"{name}: YAML syntax: {str(exc).splitlines()[0]}"]) from None
    joint = _find_joint(root, joint_name, name)
    where = f"{name}: joint {joint_name!r}"
    _, servo = _get(joint, "servo")
    _, rng = _get(joint, "range_deg")
    if not isinstance(servo, yaml.MappingNode) or not servo.value:
        raise ConfigError([f"{where}: has no `servo:` mapping to calibrate"])
    if not (isinstance(rng, yaml.SequenceNode) and len(rng.value) == 2
            and all(isinstance(v, yaml.ScalarNode) for v in rng.value)):
        raise ConfigError([f"{where}.range_deg: expected [min, max] to replace"])
    edits = []
    for node, value in zip(rng.value, calibration.range_deg):
        edits.append((node.start_mark.index, node.end_mark.index, str(int(value))))
    for key, value in (("zero_ticks", calibration.zero_ticks), ("direction", calibration.direction)):
        _, node = _get(servo, key)
        if node is None:
            edits.append(_insert_key(yaml_text, servo, key, str(int(value))))
        elif isinstance(node, yaml.ScalarNode) and node.style is None:
            edits.append((node.start_mark.index, node.end_mark.index, str(int(value))))
        else:
            raise ConfigError([f"{where}.servo.{key}: expected a plain number to replace"])
    out = yaml_text
    for start, end, new in sorted(edits, key=lambda e: e[0], reverse=True):
        out = out[:start] + new + out[end:]
    return out


def backup_path(path: str | Path) -> Path:
    """Where `write_rig` keeps the previous rig: ``arm3.yaml`` -> ``arm3.yaml.bak``."""
    path = Path(path)
    return path.with_name(path.name + ".bak")


def rig_diff(old_text: str, new_text: str, path: str | Path) -> str:
    """A unified diff of the rig file, '' when nothing changed."""
    name = Path(path).name
    return "".join(difflib.unified_diff(old_text.splitlines(keepends=True), new_text.splitlines(keepends=True),
                                        fromfile=f"{name} (before)", tofile=f"{name} (calibrated)"))


def rig_from_text(text: str, path: str | Path):
    """The `Rig` that `text` describes, as if it were the file at `path` (relative paths resolve there).

    For the dry run of a calibration that is not written yet. Raises `ConfigError` (the rig loader's lines).
    """
    from kinematics.rig_file import rig_from_dict

    path = Path(path)
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError([f"{path.name}: the calibrated text is not YAML ({str(exc).splitlines()[0]}); "
                           "nothing written"]) from None
    return rig_from_dict(data, path)


def write_rig(path: str | Path, new_text: str) -> str:
    """Check `new_text` loads as a rig, copy the old file to ``RIG.yaml.bak``, write atomically; return the diff.

    Raises `ConfigError` (the rig loader's lines) and writes nothing when the new text is not a valid rig.
    """
    path = Path(path)
    old_text = path.read_text(encoding="utf-8")
    rig_from_text(new_text, path)  # raises ConfigError before anything is touched
    try:
        shutil.copy2(path, backup_path(path))
    except OSError as exc:
        raise ConfigError([f"{path}: cannot back up to {backup_path(path).name}: {exc.strerror}; nothing written"]) from None
    write_atomic(path, new_text)
    return rig_diff(old_text, new_text, path)


# --- the slow dry run, torque on ---------------------------------------------------------------------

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
    max_accel_dps2. clock : a `controller.player.Clock` (default `MonotonicClock`). stop : an object whose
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

