"""The stateful limiter: each tick's command toward a target, inside range, speed and acceleration.

One `Limiter` per command stream (`controller.stream.CommandStream` owns it). Data form: (J,) float64
arrays, radians, rad/s, rad/s^2. The discrete time model and the exact braking bound it relies on are in
`controller.safety`'s module docstring; the proof that it never breaks a limit is in the class docstring.

Speed: a tick's arithmetic is a few dozen operations per joint, and as numpy ufuncs on (J,) arrays each
costs its call overhead (~0.4 us), ~19 us a tick for 24 joints: more than a third of what a `--fast` sim
tick costs beside the physics. `_step_joints` therefore runs joint by joint, compiled by numba when it is
there (~1.7 us a tick), plain Python otherwise (the same code: slower, never different). It performs the
same IEEE operations in the same order as the vectorized formulation it replaced, which the tests keep
(tests/controller/limiter_reference.py) and compare with it command for command.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from controller.safety import Limits, _as_vector, _readonly

logger = logging.getLogger("controller.safety")  # the safety layer's log name, which users filter on

# A target velocity that changes by more than h per tick is a jump, not a motion to follow;
# this slack keeps rounding in the difference quotients from calling a feasible motion a jump.
_CREDIBLE_SLACK = 1e-6

# Ulps of the position scale kept as braking margin per tick of a stop (see Limiter.__init__).
_ROUNDING_ULPS = 8.0

class Limiter:
    """Stateful limiter, one per command stream: each ``step(target)`` returns the next command.

    limits : Limits for J joints.  dt : tick in seconds.
    position : (J,) rad, where the stream starts (the present servo pose).
    velocity : (J,) rad/s, its velocity (default 0: at rest).

    After each step, ``position`` (J,) is the last command and ``velocity`` (J,) its
    velocity ``(cmd - prev_cmd)/dt``; both read-only.

    Each tick, per joint, the new velocity v is chosen inside the intersection of
      W = [v_prev - h, v_prev + h]                    (acceleration, h = max_accel*dt)
      S = [-max_speed, max_speed] ∩ [v_lo, v_up]      (speed; braking room to both range ends)
    with ``v_up = v_max(upper - cmd)`` and ``v_lo = -v_max(cmd - lower)`` (module docstring),
    as the point of W∩S nearest a desired velocity:
    - the target's velocity vt = (target - prev_target)/dt is followed while it changes by
      at most h per tick (a feasible motion); a bigger change is a jump, and vt = 0;
    - desired = vt + sign(r)*v_max(|r|*dt), r = (target - cmd)/dt - vt: the discrete
      time-optimal approach in the target's frame, the fastest that can still match the
      target without overshoot. For |r| <= h this is exactly (target - cmd)/dt: it lands on
      the target this tick, so a feasible target trajectory comes out unchanged.

    Why W∩S is never empty for a state the limiter reached itself: the last tick chose
    v_prev in S, so ``cmd + D(v_prev) <= upper``, ``cmd - D(-v_prev) >= lower`` and
    ``|v_prev| <= max_speed``. Take v* = v_prev moved toward 0 by at most h, which is in W.
    Then ``|v*| <= |v_prev|`` (speed). For v_prev >= h, ``v*·dt + D(v*) = D(v_prev)``
    (the fastest stop from v_prev is one tick at v* and then the fastest stop from v*), and
    for 0 <= v_prev < h, v* = 0 costs 0 <= D(v_prev); so v* <= v_up. Toward the other end
    v* >= 0 needs only cmd >= lower, which holds. v_prev < 0 is the mirror image. Under
    float rounding the same induction holds with the margin described in ``__init__``.

    Start states the limiter did not reach itself (a fresh ``reset``):
    - Outside [lower, upper] (a slightly mis-read servo): the end it is beyond is taken at
      the present position (``max(upper, cmd)``), so the commands never move further out
      and come back toward the range at allowed speed and acceleration.
    - A velocity too high to stop in range, or above max_speed: W and S do not meet, and the
      acceleration limit wins (a servo cannot change speed faster anyway): the joint
      decelerates at max_accel (the point of W nearest S). It may pass the range end by the
      overshoot this cannot avoid; the rule above then turns it back once it has stopped.
    NaN/inf in a target: that joint holds its last finite target (or its present command if
    it never had one) and counts as a jump; a warning is logged once per limiter. A target
    outside the range aims at the clamped target. The commands are never NaN or inf.
    """

    def __init__(self, limits: Limits, dt: float, position, velocity=None) -> None:
        if not isinstance(limits, Limits):
            raise TypeError(f"Limiter: limits must be a Limits, not {type(limits).__name__}")
        dt = float(dt)
        if not (math.isfinite(dt) and dt > 0):
            raise ValueError(f"Limiter: dt must be a finite number of seconds > 0, not {dt}")
        self.limits = limits
        self.dt = dt
        n = limits.n_joints
        self._n = n
        self._shape = (n,)
        self._inv_dt = 1.0 / dt
        # Internally velocities are kept as steps per tick, s = v*dt (rad), which saves the
        # multiplications by dt on the hot path: |s - s_prev| <= hs = max_accel*dt^2,
        # |s| <= max_speed*dt, and the braking bound becomes s_max(d) = d/m + hs*(m - 1)/2.
        hs = limits.max_accel * dt * dt
        # The kernel's constants are private writable copies: one array type for its one compiled signature.
        self._lo, self._hi = limits.lower.copy(), limits.upper.copy()
        self._hs = hs.copy()  # the acceleration window about s_prev is [s_prev - hs, s_prev + hs]
        self._hs_credible = hs * (1.0 + _CREDIBLE_SLACK)
        self._smax = limits.max_speed * dt
        # The braking problems (room to upper, room to lower, gap to target) each solve
        # m = floor(sqrt(2*d/hs + 1/4) + 1/2), the same m as in the module docstring.
        self._k2 = 2.0 / hs
        # Rounding margin: a command is a float64, so each tick's step is realised only to
        # about one ulp of the position, and a step's error u moves F by up to m*u. The
        # braking bound is therefore taken as d/m + (m - 1)*(hs/2 - kappa), which leaves a
        # margin of kappa*m*(m - 1) in distance (none when m = 1, so landing stays exact);
        # it grows by 2*kappa*(m - 1) >= m*u per tick of a stop, which keeps the induction
        # of the class docstring true under rounding. kappa is some ulps of the scale.
        scale = max(1.0, float(np.abs(limits.lower).max()), float(np.abs(limits.upper).max()))
        kappa = _ROUNDING_ULPS * np.finfo(np.float64).eps * (scale + limits.max_speed * dt)
        kappa = np.minimum(kappa, 0.25 * hs)
        self._brake_slope = 0.5 * hs - kappa
        self._ulp_slack = float(_ROUNDING_ULPS * np.finfo(np.float64).eps * (scale + float(limits.max_speed.max()) * dt))
        self._kernel = _compiled_step()
        self._warned = False
        self._held = None  # joints whose target was a stand-in this tick
        self.reset(position, velocity)

    def reset(self, position, velocity=None) -> None:
        """Restart the stream at ``position`` (J,) rad with ``velocity`` (J,) rad/s (default 0)."""
        n = self._n
        pos = _as_vector(position, n, "Limiter position")
        vel = np.zeros(n) if velocity is None else _as_vector(velocity, n, "Limiter velocity")
        self._p = pos
        self._s = vel * self.dt
        # The last target used (clamped, finite) and its step: the target counts as moving
        # with that velocity while its step changes by at most hs per tick.
        self._tgt = pos.copy()
        self._st = self._s.copy()
        self._seen = np.zeros(n, dtype=bool)  # joints that have had a finite target
        self._seen_all = False

    def reset_joints(self, joints, position) -> None:
        """Restart only the masked joints (J,) bool at ``position`` (J,) rad, at rest; the others go on.

        For a joint whose torque was off (moved by hand): its stream restarts where the hand left it.
        """
        mask = np.asarray(joints, dtype=bool)
        pos = _as_vector(position, self._n, "Limiter position")
        self._p = np.where(mask, pos, self._p)
        self._s = np.where(mask, 0.0, self._s)
        self._tgt = np.where(mask, pos, self._tgt)
        self._st = np.where(mask, 0.0, self._st)

    @property
    def position(self) -> np.ndarray:
        """(J,) rad, the last command (read-only)."""
        return _readonly(self._p.view())

    @property
    def velocity(self) -> np.ndarray:
        """(J,) rad/s, the last command's velocity (cmd - prev_cmd)/dt."""
        return _readonly(self._s * self._inv_dt)

    def _fill_nonfinite(self, target: np.ndarray) -> np.ndarray:
        finite = np.isfinite(target)
        if finite.all():  # only an overflow in the fast check
            self._held = None
            return target
        if not self._warned:
            self._warned = True
            logger.warning(
                "safety: non-finite target for joints %s; holding the last finite target "
                "(logged once per Limiter)",
                np.flatnonzero(~finite).tolist(),
            )
        hold = np.where(self._seen, self._tgt, self._p)
        self._seen |= finite
        self._seen_all = bool(self._seen.all())
        # A stand-in target has no motion to follow, this tick or the next (NaN compares false).
        self._st = np.where(finite, self._st, np.nan)
        self._held = ~finite
        return np.where(finite, target, hold)

    def step(self, target) -> np.ndarray:
        """Next command (J,) rad toward ``target`` (J,) rad; never NaN or inf."""
        t = np.array(target, dtype=np.float64)  # a private contiguous copy: the kernel's one array type
        if t.shape != self._shape:
            raise ValueError(f"Limiter.step: expected target shape {self._shape}, got {t.shape}")
        self._held = None
        if not math.isfinite(t.dot(t)):  # one reduction catches NaN and inf
            t = self._fill_nonfinite(t)
        elif not self._seen_all:
            self._seen[:] = True
            self._seen_all = True
        cmd = np.empty(self._n)
        s = np.empty(self._n)
        self._kernel(t, self._lo, self._hi, self._hs, self._hs_credible, self._smax, self._k2,
                     self._brake_slope, self._ulp_slack, self._p, self._s, self._tgt, self._st, cmd, s)
        if self._held is not None:  # a stand-in target has no motion to follow next tick (NaN compares false)
            self._st[self._held] = np.nan
        self._p, self._s = cmd, s  # new arrays: a `position` handed out earlier stays what it was
        return cmd.copy()


def _step_joints(t, lower, upper, hs, hs_credible, smax, k2, slope, ulp_slack, p, s_prev, tgt, st, cmd, s):
    """One tick of every joint: the command `cmd` (J,) and its step `s` (J,) (out); `tgt`, `st` updated in place.

    t : (J,) finite targets. p, s_prev : (J,) the last command and its step (rad a tick). tgt, st : (J,) the
    last clamped target and its step. Per joint j (the class docstring's rule, in steps s = v*dt):
    the target is clamped into the range; its step is followed while it changes by at most hs (a motion,
    not a jump); the braking bound d/m + (m - 1)*slope to the upper end, to the lower end (each taken at
    the present position when it is beyond it) and to the target gives the speed window S and the
    time-optimal approach; the acceleration window W = s_prev -+ hs is applied last, in position space;
    within rounding's size of a range end the range wins. Each line is the IEEE operation, in the order,
    of the vectorized formulation (tests/controller/limiter_reference.py).
    """
    for j in range(t.shape[0]):
        pj, lo, hi, smax_j, k2_j, slope_j = p[j], lower[j], upper[j], smax[j], k2[j], slope[j]
        x = t[j]
        x = lo if x < lo else x
        x = hi if x > hi else x
        st_j = x - tgt[j]  # the target's own step this tick
        land = x - pj  # the step that lands on the target this tick
        vt = st_j * (1.0 if abs(st_j - st[j]) <= hs_credible[j] else 0.0)
        rel = land - vt
        # [max(upper, p), -min(lower, p)]: a start outside the range takes the present
        # position as the end it is beyond, so the commands never move further out.
        end_hi = hi if hi > pj else pj
        end_lo = -lo if -lo > -pj else -pj
        q0, q1, q2 = end_hi - pj, end_lo - (-pj), abs(rel)
        m0 = math.floor(math.sqrt(q0 * k2_j + 0.25) + 0.5)
        m1 = math.floor(math.sqrt(q1 * k2_j + 0.25) + 0.5)
        m2 = math.floor(math.sqrt(q2 * k2_j + 0.25) + 0.5)
        sb0 = q0 / m0 + (m0 - 1.0) * slope_j  # largest steps that can still stop at upper,
        sb1 = q1 / m1 + (m1 - 1.0) * slope_j  # at lower,
        sb2 = q2 / m2 + (m2 - 1.0) * slope_j  # and at the target
        # Desired: land on the target if its motion can be matched next tick (|rel| <= hs
        # gives sb2 == |rel|), else the time-optimal approach in the target's frame.
        v = math.copysign(sb2, rel) + vt
        # clip(clip(desired, S), W): the point of W∩S nearest desired; where W and S do not
        # meet (start states only) the point of W nearest S, i.e. full deceleration.
        up = sb0 if sb0 < smax_j else smax_j
        down = -(sb1 if sb1 < smax_j else smax_j)
        v = down if v < down else v
        v = up if v > up else v
        c = pj + v
        c = -end_lo if c < -end_lo else c
        c = end_hi if c > end_hi else c
        coast = pj + s_prev[j]  # where the joint goes at its present velocity
        w_lo, w_hi = -hs[j] + coast, hs[j] + coast
        c = w_lo if c < w_lo else c
        c = w_hi if c > w_hi else c
        # W can put a command some ulps past a range end (its bounds are sums that round); only
        # there, and only by rounding's size, does the range win: a command is never outside it.
        if c > hi and c - hi <= ulp_slack:
            c = hi
        if c < lo and lo - c <= ulp_slack:
            c = lo
        cmd[j] = c
        s[j] = c - pj
        tgt[j] = x
        st[j] = st_j


_KERNEL = None


def _compiled_step():
    """`_step_joints` compiled by numba (imported here, on the first Limiter: `puppetrig check` never pays),
    cached on disk; the plain function where numba cannot be imported."""
    global _KERNEL
    if _KERNEL is None:
        try:
            import numba
        except ImportError:  # numba is a dependency, but a platform without its wheels still plays safely
            logger.warning("safety: numba is not available; the limiter runs as plain Python (slower)")
            _KERNEL = _step_joints
        else:
            # One explicit signature, compiled (or loaded from the disk cache) now, at the first Limiter:
            # before a stream's schedule starts, so the first tick is not late by a compile.
            # error_model="numpy": IEEE results for the divisions (m >= 1, so none is by zero anyway).
            vec = numba.float64[::1]
            signature = numba.void(*([vec] * 8), numba.float64, *([vec] * 6))
            _KERNEL = numba.njit(signature, cache=True, nogil=True, error_model="numpy")(_step_joints)
    return _KERNEL
