"""Safety limits on joint commands: range, speed, acceleration, and the soft start.

Every command path (player, live sliders, OSC, MIDI) passes its targets through a
`controller.limiter.Limiter` before anything reaches a servo. Data form: one value per joint, ``(J,)``
float64 arrays in radians, rad/s and rad/s^2; command sequences are ``(T, J)``.

Conventions (the discrete time model every function here uses)
---------------------------------------------------------------
Commands are sent once a tick of ``dt`` seconds. Tick k sends ``cmd_k``; its velocity
and acceleration are the difference quotients of the commands themselves::

    v_k = (cmd_k - cmd_{k-1}) / dt          a_k = (v_k - v_{k-1}) / dt

and the limits hold for every tick, all at once::

    lower <= cmd_k <= upper,   |v_k| <= max_speed,   |a_k| <= max_accel

so the velocity may change by at most ``h = max_accel * dt`` from one tick to the next.

Exact discrete stopping distance. From velocity ``v >= 0`` the fastest stop sends the
velocities ``v - h, v - 2h, ...`` clipped at 0, so the joint travels a further::

    D(v) = dt * sum_{i>=1} max(v - i*h, 0) = dt * (n*v - h*n*(n+1)/2),   n = floor(v / h)

A velocity ``v`` for the coming tick is safe toward ``upper`` iff
``cmd + v*dt + D(v) <= upper``. ``F(v) = v*dt + D(v)`` is continuous, increasing, convex
and piecewise linear (slope ``(n+1)*dt`` on ``[n*h, (n+1)*h)``), so the largest safe
velocity for a free distance ``d >= 0`` is its inverse, in closed form::

    x = d / (h*dt),   m = floor((1 + sqrt(1 + 8x)) / 2),   v_max(d) = h * (x/m + (m - 1)/2)

(``m`` is the number of ticks of that stop, this tick included). Because ``F`` is the
maximum of its linear pieces, a rounding error that picks a neighbouring ``m`` changes
``v_max`` only by rounding: the bound is exact, not a continuous-time approximation.
Feasible shows therefore play unchanged however close they come to the limits, up to
a rounding margin of a few ulps per tick of a stop (`Limiter`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "FAR_OUTSIDE_RAD",
    "Limits",
    "StartRefused",
    "check_start_pose",
    "limits_of",
    "check_commands",
    "max_stoppable_speed",
    "soft_start",
    "stopping_distance",
]

# Minimum-jerk profile s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5 over a duration T moving Delta:
# peak speed 15/8 * Delta / T (at tau = 1/2), peak |accel| 10/sqrt(3) * Delta / T^2
# (at tau = 1/2 -+ sqrt(3)/6). Flash & Hogan (1985), J. Neurosci. 5(7).
MIN_JERK_PEAK_SPEED = 15.0 / 8.0
MIN_JERK_PEAK_ACCEL = 10.0 / math.sqrt(3.0)


def _as_vector(value, n_joints: int | None, name: str) -> np.ndarray:
    """Coerce ``value`` to a finite (n_joints,) float64 copy, or raise ValueError."""
    arr = np.array(value, dtype=np.float64)
    if arr.ndim == 0 and n_joints is not None:
        arr = np.full(n_joints, float(arr))
    if arr.ndim != 1 or (n_joints is not None and arr.shape[0] != n_joints):
        expected = f"({n_joints},)" if n_joints is not None else "(J,)"
        raise ValueError(f"{name}: expected shape {expected}, got {arr.shape}")
    if not np.isfinite(arr).all():
        bad = np.flatnonzero(~np.isfinite(arr)).tolist()
        raise ValueError(f"{name}: non-finite values at joints {bad}; give a number for every joint")
    return arr


def _readonly(arr: np.ndarray) -> np.ndarray:
    arr.flags.writeable = False
    return arr


@dataclass(frozen=True, eq=False)
class Limits:
    """Per-joint limits, all (J,) float64, read-only.

    lower, upper : (J,) rad, the joint range, ``lower <= upper``.
    max_speed : (J,) rad/s, > 0.
    max_accel : (J,) rad/s^2, > 0.
    """

    lower: np.ndarray
    upper: np.ndarray
    max_speed: np.ndarray
    max_accel: np.ndarray

    def __post_init__(self) -> None:
        lower = _as_vector(self.lower, None, "Limits.lower")
        n = lower.shape[0]
        if n == 0:
            raise ValueError("Limits: no joints; give at least one")
        fields = {"lower": lower}
        for name in ("upper", "max_speed", "max_accel"):
            fields[name] = _as_vector(getattr(self, name), n, f"Limits.{name}")
        if (fields["lower"] > fields["upper"]).any():
            bad = np.flatnonzero(fields["lower"] > fields["upper"]).tolist()
            raise ValueError(f"Limits: lower > upper at joints {bad}; swap them")
        for name in ("max_speed", "max_accel"):
            if (fields[name] <= 0).any():
                bad = np.flatnonzero(fields[name] <= 0).tolist()
                raise ValueError(f"Limits.{name}: must be > 0, not at joints {bad}")
        for name, arr in fields.items():
            object.__setattr__(self, name, _readonly(arr))

    @property
    def n_joints(self) -> int:
        return self.lower.shape[0]


def stopping_distance(velocity, max_accel, dt: float) -> np.ndarray:
    """Exact discrete distance travelled after a tick at ``velocity`` by the fastest stop.

    velocity : (J,) rad/s (either sign); max_accel : (J,) rad/s^2; returns (J,) rad >= 0,
    measured along the direction of motion: ``dt * (n*|v| - h*n*(n+1)/2)``,
    ``n = floor(|v|/h)``, ``h = max_accel*dt``.
    """
    speed = np.abs(np.asarray(velocity, dtype=np.float64))
    h = np.asarray(max_accel, dtype=np.float64) * dt
    n = np.floor(speed / h)
    return dt * (n * speed - h * n * (n + 1.0) * 0.5)


def max_stoppable_speed(distance, max_accel, dt: float) -> np.ndarray:
    """Largest speed v for the coming tick with ``v*dt + stopping_distance(v) <= distance``.

    distance : (...) rad >= 0 (free room ahead); max_accel : broadcastable rad/s^2.
    Returns (...) rad/s, the exact inverse of ``F(v) = v*dt + D(v)`` (module docstring).
    """
    h = np.asarray(max_accel, dtype=np.float64) * dt
    return _inverse_braking(np.asarray(distance, dtype=np.float64) / (h * dt)) * h


def _inverse_braking(x: np.ndarray) -> np.ndarray:
    """v/h for a free distance of x*h*dt (x >= 0): x/m + (m-1)/2, m = floor((1+sqrt(1+8x))/2)."""
    m = np.floor((np.sqrt(8.0 * x + 1.0) + 1.0) * 0.5)
    return x / m + (m - 1.0) * 0.5


def soft_start(present, target, limits: Limits, dt: float, speed_fraction: float = 0.5) -> np.ndarray:
    """Synchronized minimum-jerk path from ``present`` to ``target``, to run before t = 0.

    present : (J,) rad, the pose read from the servos. target : (J,) rad, the show's first
    frame (clamped into the range, so the path never leaves it). Every joint follows
    ``s(tau) = 10 tau^3 - 15 tau^4 + 6 tau^5`` over the same N ticks, N the smallest whole
    number with peak speed ``15/8 * Delta / T <= speed_fraction * max_speed`` and peak
    acceleration ``10/sqrt(3) * Delta / T^2 <= speed_fraction * max_accel``, T = N*dt.

    Returns (N, J) rad: the commands after the start up to and including the target
    (last row exactly ``target``); N == 1 when already there. Started from rest at
    ``present`` it passes `check_commands`.
    """
    if not isinstance(limits, Limits):
        raise TypeError(f"soft_start: limits must be a Limits, not {type(limits).__name__}")
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"soft_start: dt must be a finite number of seconds > 0, not {dt}")
    f = float(speed_fraction)
    if not (0.0 < f <= 1.0):
        raise ValueError(f"soft_start: speed_fraction must be in (0, 1], not {speed_fraction}")
    n = limits.n_joints
    start = _as_vector(present, n, "soft_start present")
    goal = np.clip(_as_vector(target, n, "soft_start target"), limits.lower, limits.upper)
    delta = goal - start
    dist = np.abs(delta)
    t_speed = MIN_JERK_PEAK_SPEED * dist / (f * limits.max_speed)
    t_accel = np.sqrt(MIN_JERK_PEAK_ACCEL * dist / (f * limits.max_accel))
    duration = float(max(t_speed.max(), t_accel.max()))
    n_ticks = max(1, math.ceil(duration / dt))
    tau = np.arange(1, n_ticks + 1, dtype=np.float64) / n_ticks
    s = tau**3 * (10.0 + tau * (-15.0 + 6.0 * tau))
    path = start + s[:, None] * delta
    path[-1] = goal
    return path


def check_commands(
    commands,
    limits: Limits,
    dt: float,
    start_position,
    start_velocity=0.0,
    tol: float = 1e-9,
    names=None,
) -> list[str]:
    """Describe every limit the command sequence breaks; an empty list when it breaks none.

    commands : (T, J) rad, the commands of ticks 1..T after the start.
    start_position : (J,) rad and start_velocity : (J,) rad/s (or a scalar), the state at tick 0.
    tol : relative tolerance on max_speed and max_accel, absolute (rad) on the range, each
      plus the rounding of float64 positions (a difference quotient of positions of size x
      carries about 2·ulp(x)/dt, a second difference 4·ulp(x)/dt^2).
    names : optional (J,) joint names for the messages.

    Range rule: a command outside [lower, upper] is a violation unless it is no further out
    than the command before it (a start outside the range may come back, never go further).
    One message per joint and kind: range, speed, accel, non-finite.
    """
    n = limits.n_joints
    c = np.array(commands, dtype=np.float64)
    if c.ndim != 2 or c.shape[1] != n:
        raise ValueError(f"check_commands: expected commands of shape (T, {n}), got {c.shape}")
    p0 = _as_vector(start_position, n, "check_commands start_position")
    v0 = _as_vector(start_velocity, n, "check_commands start_velocity")
    dt = float(dt)
    if not (math.isfinite(dt) and dt > 0):
        raise ValueError(f"check_commands: dt must be a finite number of seconds > 0, not {dt}")
    if names is None:
        names = [f"joint {j}" for j in range(n)]
    elif len(names) != n:
        raise ValueError(f"check_commands: expected {n} joint names, got {len(names)}")
    else:
        names = [f"joint {j} ({name})" for j, name in enumerate(names)]
    if c.shape[0] == 0:
        return []

    prev = np.vstack([p0[None], c[:-1]])
    v = (c - prev) / dt
    a = (v - np.vstack([v0[None], v[:-1]])) / dt
    finite_c = np.where(np.isfinite(c), c, 0.0)
    scale = max(1.0, float(np.abs(finite_c).max()), float(np.abs(p0).max()),
                float(np.abs(limits.lower).max()), float(np.abs(limits.upper).max()))
    ulp = np.finfo(np.float64).eps * scale
    lo = np.minimum(limits.lower, prev)
    hi = np.maximum(limits.upper, prev)

    kinds = [
        ("non-finite", ~np.isfinite(c), c, None, ""),
        ("range", (c < lo - tol - ulp) | (c > hi + tol + ulp), c, None, "rad"),
        ("speed", np.abs(v) > limits.max_speed * (1 + tol) + 2 * ulp / dt, v, limits.max_speed, "rad/s"),
        ("accel", np.abs(a) > limits.max_accel * (1 + tol) + 4 * ulp / dt**2, a, limits.max_accel, "rad/s^2"),
    ]
    problems: list[str] = []
    for kind, bad, values, bound, unit in kinds:
        for j in np.flatnonzero(bad.any(axis=0)):
            ticks = np.flatnonzero(bad[:, j])
            first = int(ticks[0])
            value = values[first, j]
            if kind == "non-finite":
                what = f"{value}"
            elif kind == "range":
                what = f"{value:.6g} {unit} outside [{limits.lower[j]:.6g}, {limits.upper[j]:.6g}]"
            else:
                what = f"{abs(value):.6g} {unit} > max {bound[j]:.6g}"
            message = f"{names[j]}: {kind} {what} at command {first} (t = {(first + 1) * dt:.6g} s)"
            if len(ticks) > 1:
                message += f"; {len(ticks)} commands in all"
                if bound is not None:
                    worst = int(ticks[np.argmax(np.abs(values[ticks, j]))])
                    message += f", worst {abs(values[worst, j]):.6g} at command {worst}"
            problems.append(message)
    return problems


# --- the start: limits from the rig, and the pose a stream may start from -------------------------------

#: A present angle this far outside the range refuses the start: a wrongly mounted or uncalibrated servo,
#: not a servo that settled a little past its end.
FAR_OUTSIDE_RAD = math.radians(10.0)


class StartRefused(RuntimeError):
    """The present pose is not one a command stream may start from (a wrongly mounted or uncalibrated servo)."""


def limits_of(rig) -> Limits:
    """The rig's joint limits: ranges, max speeds and accelerations, (J,) each in rig joint order."""
    return Limits(lower=rig.lower, upper=rig.upper, max_speed=rig.max_speed, max_accel=rig.max_accel)


def check_start_pose(rig, present: np.ndarray) -> None:
    """Refuse (`StartRefused`) a start from a pose far outside the joint ranges, naming the joint and the fix."""
    for j, joint in enumerate(rig.joints):
        p = present[j]
        if not np.isfinite(p) or p < joint.lower - FAR_OUTSIDE_RAD or p > joint.upper + FAR_OUTSIDE_RAD:
            raise StartRefused(
                f"{rig.path.name}: joint {joint.name} (servo {joint.servo.id}) reads {math.degrees(p):.1f} deg, "
                f"far outside its range {math.degrees(joint.lower):g}..{math.degrees(joint.upper):g}; "
                "check how the servo is mounted and its zero_ticks / direction (puppetrig calibrate)")
