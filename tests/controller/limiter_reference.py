"""The reference limiter for the tests: the vectorized numpy Limiter as it was before it was compiled (issue 12).

controller/limiter.py runs the same arithmetic joint by joint in a numba kernel; this numpy route is the
independent check that the compiled one gives the same commands, bit for bit, on every input.

(Original docstring:) The stateful limiter: each tick's command toward a target, inside range, speed and acceleration.

One `Limiter` per command stream (`controller.stream.CommandStream` owns it). Data form: (J,) float64
arrays, radians, rad/s, rad/s^2. The discrete time model and the exact braking bound it relies on are in
`controller.safety`'s module docstring; the proof that it never breaks a limit is in the class docstring.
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

class NumpyLimiter:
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
        self._lower = limits.lower
        self._upper = limits.upper
        self._hs_credible = _readonly(hs * (1.0 + _CREDIBLE_SLACK))
        self._hh = _readonly(np.stack([-hs, hs]))  # (2, J): the acceleration window about s_prev
        self._smax2 = _readonly(np.stack([limits.max_speed * dt] * 2))  # (2, J)
        self._ul = _readonly(np.stack([limits.upper, -limits.lower]))  # (2, J)
        self._sign = _readonly(np.array([[1.0], [-1.0]]))  # (2, 1)
        # Stacked braking problem (3, J): rows = room to upper, room to lower, gap to target.
        # m = floor(sqrt(2*d/hs + 1/4) + 1/2), the same m as in the module docstring.
        self._k2 = _readonly(np.broadcast_to(2.0 / hs, (3, n)).copy())
        self._quarter = _readonly(np.full((3, n), 0.25))
        self._half = _readonly(np.full((3, n), 0.5))
        self._one = _readonly(np.ones((3, n)))
        # Rounding margin: a command is a float64, so each tick's step is realised only to
        # about one ulp of the position, and a step's error u moves F by up to m*u. The
        # braking bound is therefore taken as d/m + (m - 1)*(hs/2 - kappa), which leaves a
        # margin of kappa*m*(m - 1) in distance (none when m = 1, so landing stays exact);
        # it grows by 2*kappa*(m - 1) >= m*u per tick of a stop, which keeps the induction
        # of the class docstring true under rounding. kappa is some ulps of the scale.
        scale = max(1.0, float(np.abs(limits.lower).max()), float(np.abs(limits.upper).max()))
        kappa = _ROUNDING_ULPS * np.finfo(np.float64).eps * (scale + limits.max_speed * dt)
        kappa = np.minimum(kappa, 0.25 * hs)
        self._brake_slope = _readonly(np.broadcast_to(0.5 * hs - kappa, (3, n)).copy())
        self._ulp_slack = float(_ROUNDING_ULPS * np.finfo(np.float64).eps * (scale + float(limits.max_speed.max()) * dt))
        # Scratch buffers and their row views, made once: the per-tick code allocates little.
        self._pp = np.empty((2, n))
        self._ends = np.empty((2, n))
        self._ends_rows = (self._ends[0], self._ends[1])
        self._q = np.empty((3, n))
        self._q_rows = (self._q[:2], self._q[2])
        self._m = np.empty((3, n))
        self._sb = np.empty((3, n))
        self._sb_rows = (self._sb[:2], self._sb[2])
        self._sl = np.empty((2, n))
        self._sl_rows = (self._sl[0], self._sl[1])
        self._w = np.empty((2, n))
        self._w_rows = (self._w[0], self._w[1])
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
        t = np.asarray(target, dtype=np.float64)
        if t.shape != self._shape:
            raise ValueError(f"Limiter.step: expected target shape {self._shape}, got {t.shape}")
        self._held = None
        if not math.isfinite(t.dot(t)):  # one reduction catches NaN and inf
            t = self._fill_nonfinite(t)
        elif not self._seen_all:
            self._seen[:] = True
            self._seen_all = True
        p = self._p

        tgt = np.minimum(np.maximum(t, self._lower), self._upper)
        st = tgt - self._tgt  # the target's own step this tick
        land = tgt - p  # the step that lands on the target this tick
        # Follow the target's motion while it is one (its step changes by <= hs), else hold it.
        vt = st * (np.abs(st - self._st) <= self._hs_credible)
        rel = land - vt

        pp, ends, q, m, sb, sl, w = self._pp, self._ends, self._q, self._m, self._sb, self._sl, self._w
        np.multiply(p, self._sign, out=pp)  # (2, J): [p, -p]
        # [max(upper, p), -min(lower, p)]: a start outside the range takes the present
        # position as the end it is beyond, so the commands never move further out.
        np.maximum(self._ul, pp, out=ends)
        q01, q2 = self._q_rows
        np.subtract(ends, pp, out=q01)
        np.abs(rel, out=q2)
        np.multiply(q, self._k2, out=m)
        m += self._quarter
        np.sqrt(m, out=m)
        m += self._half
        np.floor(m, out=m)
        np.divide(q, m, out=sb)
        m -= self._one
        m *= self._brake_slope
        sb += m  # (3, J): largest steps that can still stop at upper, at lower, at the target
        sb01, sb2 = self._sb_rows

        # Desired: land on the target if its motion can be matched next tick (|rel| <= hs
        # gives sb2 == |rel|), else the time-optimal approach in the target's frame.
        v = np.copysign(sb2, rel)
        v += vt
        # clip(clip(desired, S), W): the point of W∩S nearest desired; where W and S do not
        # meet (start states only) the point of W nearest S, i.e. full deceleration. S is
        # applied in step space, W last and in position space, so that the clamp to the
        # range (which only removes rounding) can never cut a forced deceleration.
        np.minimum(sb01, self._smax2, out=sl)
        sl0, sl1 = self._sl_rows
        np.negative(sl1, out=sl1)
        np.maximum(v, sl1, out=v)
        np.minimum(v, sl0, out=v)
        cmd = p + v
        e0, e1 = self._ends_rows
        np.negative(e1, out=e1)
        np.maximum(cmd, e1, out=cmd)
        np.minimum(cmd, e0, out=cmd)
        coast = p + self._s  # where the joint goes at its present velocity
        np.add(self._hh, coast, out=w)
        w0, w1 = self._w_rows
        np.maximum(cmd, w0, out=cmd)
        np.minimum(cmd, w1, out=cmd)
        # W can put a command some ulps past a range end (its bounds are sums that round); only
        # there, and only by rounding's size, does the range win: a command is never outside it.
        np.minimum(cmd, np.where(cmd - self._upper <= self._ulp_slack, self._upper, cmd), out=cmd)
        np.maximum(cmd, np.where(self._lower - cmd <= self._ulp_slack, self._lower, cmd), out=cmd)
        self._s = cmd - p
        self._p = cmd
        self._tgt = tgt
        self._st = st if self._held is None else np.where(self._held, np.nan, st)
        return cmd.copy()
