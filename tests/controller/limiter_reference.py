"""The reference limiter for the tests: the vectorized numpy tick the Limiter had before it was compiled (issue 12).

controller/limiter.py runs the same arithmetic joint by joint in a numba kernel (`_step_joints`); this
numpy route, on the same Limiter state, is the independent check that the compiled one gives the same
commands, bit for bit, on every input (tests/controller/test_limiter.py).
"""

from __future__ import annotations

import math

import numpy as np

from controller.limiter import _CREDIBLE_SLACK, _ROUNDING_ULPS, Limiter
from controller.safety import _readonly


class NumpyLimiter(Limiter):
    """`Limiter` with its tick as (2, J) and (3, J) numpy array operations, as it was written first."""

    def __init__(self, limits, dt, position, velocity=None) -> None:
        super().__init__(limits, dt, position, velocity)
        dt, n = self.dt, self._n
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
