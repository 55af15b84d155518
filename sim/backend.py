"""The ``sim`` backend: MuJoCo position actuators driven directly, the fastest way to preflight a show.

Form: joint radians in rig joint order, arrays (J,), as every backend (``controller/backend.py``).
The model is `sim.model.build_model(rig)`; the backend owns its `mujoco.MjModel` / `mujoco.MjData`
pair (``self.model``, ``self.data``) between ``open()`` and ``close()``.

Time: ``advance(t_s)`` steps the physics a whole number of `TIMESTEP_S` steps, the fewest that bring
``data.time`` to ``t_s`` (a 100 Hz tick is 5 steps at 500 Hz). Steps are counted, not summed, so a long
show does not drift.

Torque off, per joint (``torque(mask, on)``; ``relax()`` / ``hold()`` are every joint): the joint's
position actuator gets kp = 0 (no force) and its motor damping goes (the back-EMF slope, which an
open H-bridge does not apply); gear friction and rotor inertia stay. Torque on puts both back with
the goal at the present angle. ``write_goals`` to a torque-off joint only stores the goal, as a real
Dynamixel does with torque off.
"""

from __future__ import annotations

import math

import numpy as np

from controller.backend import Backend, BackendError, ServoState, joint_mask
from kinematics import Rig

from sim.model import build_model, ensure_headless_gl

#: A target time within this fraction of a step of a step boundary counts as that boundary
#: (``0.03 / 0.002`` is 15 steps, not 16 because of rounding).
STEP_TOLERANCE = 1e-6


class SimBackend(Backend):
    """MuJoCo physics behind the backend contract.

    rig : the rig to simulate.
    start : (J,) float, radians, the pose at ``open()`` (default zeros); the goals start there too.
    """

    name = "sim"

    def __init__(self, rig: Rig, start=None):
        super().__init__(rig)
        start = np.zeros(rig.n_joints) if start is None else np.array(start, dtype=float)
        if start.shape != (rig.n_joints,):
            raise ValueError(f"start pose must have shape ({rig.n_joints},) for rig {rig.name!r}, "
                             f"got {start.shape}")
        self.start = start
        self.model = None
        self.data = None
        self._torque = np.zeros(rig.n_joints, dtype=bool)
        self._steps = 0

    # --- lifecycle -------------------------------------------------------------------
    def open(self) -> None:
        ensure_headless_gl()
        import mujoco

        self._mujoco = mujoco
        self.model = build_model(self.rig)
        self.data = mujoco.MjData(self.model)
        # Rig joint index -> addresses, resolved once by name.
        joint_ids = np.array([self.model.joint(j.name).id for j in self.rig.joints], dtype=int)
        self._qpos_adr = self.model.jnt_qposadr[joint_ids].copy()
        self._dof_adr = self.model.jnt_dofadr[joint_ids].copy()
        self._act_ids = np.array([self.model.actuator(j.name).id for j in self.rig.joints], dtype=int)
        self._ctrl_lo = self.model.actuator_ctrlrange[self._act_ids, 0].copy()
        self._ctrl_hi = self.model.actuator_ctrlrange[self._act_ids, 1].copy()
        self._motor_damping = self.model.dof_damping[self._dof_adr].copy()
        self._kp = self.model.actuator_gainprm[self._act_ids, 0].copy()
        self._torque = np.ones(self.rig.n_joints, dtype=bool)  # as compiled
        # The per-tick reads and writes: slices where the addresses run in order (every rig sim/model.py
        # builds), which numpy copies several times faster than fancy indexing.
        self._qpos_at, self._dof_at, self._act_at = (_as_slice(a) for a in (self._qpos_adr, self._dof_adr,
                                                                          self._act_ids))
        self._steps = 0
        self.data.qpos[self._qpos_adr] = self.start
        self.data.ctrl[self._act_ids] = np.clip(self.start, self._ctrl_lo, self._ctrl_hi)
        mujoco.mj_forward(self.model, self.data)

    def close(self) -> None:
        self.model = None
        self.data = None
        self._torque = np.zeros(self.rig.n_joints, dtype=bool)

    @property
    def torque_on(self) -> bool:
        return bool(self.data is not None and self._torque.all())

    @property
    def torque_mask(self) -> np.ndarray:
        return self._torque.copy() if self.data is not None else np.zeros(self.rig.n_joints, dtype=bool)

    def _live(self):
        if self.data is None:
            raise BackendError(f"sim backend of rig {self.rig.name!r} is not open; call open() first")
        return self.model, self.data

    # --- per tick ----------------------------------------------------------------------
    def advance(self, t_s: float) -> None:
        """Step the physics until ``data.time`` reaches `t_s` seconds (no steps when it already has)."""
        model, data = self._live()
        target = math.ceil(t_s / model.opt.timestep - STEP_TOLERANCE)
        n = target - self._steps
        if n > 0:
            self._mujoco.mj_step(model, data, n)
            self._steps = target

    def read_state(self) -> ServoState:
        _, data = self._live()
        return ServoState(position=data.qpos[self._qpos_at].copy(),
                          velocity=data.qvel[self._dof_at].copy(),
                          torque=data.actuator_force[self._act_at].copy())

    def write_goals(self, angles) -> None:
        _, data = self._live()
        angles = np.asarray(angles, dtype=float)
        if angles.shape != (self.rig.n_joints,):
            raise ValueError(f"goals must have shape ({self.rig.n_joints},) for rig {self.rig.name!r} "
                             f"(joints {', '.join(self.rig.joint_names)}), got {angles.shape}")
        # np.minimum / np.maximum rather than np.clip: the same numbers for 1/3 of the per-tick cost.
        data.ctrl[self._act_at] = np.minimum(np.maximum(angles, self._ctrl_lo), self._ctrl_hi)

    # --- end states ----------------------------------------------------------------------
    def hold(self) -> None:
        """Torque on, goal = the present angles (clipped to the joint range)."""
        self.torque(np.ones(self.rig.n_joints, dtype=bool), True)

    def relax(self) -> None:
        """Torque off: no actuator force, no motor damping; the puppet sags under gravity."""
        self.torque(np.ones(self.rig.n_joints, dtype=bool), False)

    def torque(self, joints, on: bool) -> None:
        """Torque on/off for the masked joints; torque on holds each where it is now."""
        model, data = self._live()
        mask = joint_mask(joints, self.rig.n_joints)
        act, dof = self._act_ids[mask], self._dof_adr[mask]
        if on:
            data.ctrl[act] = np.clip(data.qpos[self._qpos_adr[mask]], self._ctrl_lo[mask], self._ctrl_hi[mask])
        kp = self._kp[mask] if on else 0.0
        model.actuator_gainprm[act, 0] = kp
        model.actuator_biasprm[act, 1] = -kp
        model.dof_damping[dof] = self._motor_damping[mask] if on else 0.0
        if not on:
            data.actuator_force[act] = 0.0  # until the next step recomputes it
        self._torque[mask] = bool(on)


def _as_slice(addresses: np.ndarray):
    """`addresses` (n,) int as the slice it equals when they run up by one, else unchanged."""
    if len(addresses) and np.array_equal(addresses, np.arange(addresses[0], addresses[0] + len(addresses))):
        return slice(int(addresses[0]), int(addresses[0]) + len(addresses))
    return addresses
