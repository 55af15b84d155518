"""The backend contract: what the player needs from real servos, a simulation or a dry run.

A backend speaks joint radians in rig joint order, arrays of shape (J,). It never decides what is
safe: every goal it receives has already passed `controller/safety.py`. Backends:

- ``dry``: servos reach each goal at once (this module); for checking a show's timing and logs;
- ``sim``: MuJoCo position actuators (``sim/``);
- ``dynamixel``: real servos through dynamixel-sdk (``controller/dynamixel/bus.py``);
- ``mock``: the dynamixel backend on the virtual Protocol 2.0 bus (``sim/virtual_bus.py``).

Lifecycle: ``open()`` once (connect, configure, torque on), then per tick ``advance(t_s)``,
``read_state()``, ``write_goals(angles)``; at the end ``hold()`` or ``relax()`` (the rig's
``on_stop``), then ``close()``. Use it as a context manager so ``close()`` runs on every exit path.

Per-joint torque (the live desk's teach mode): ``torque(joints, on)`` with a (J,) bool mask.
Torque on a joint means: goal = its present angle first, then torque on, so it holds where the
hand left it rather than jumping back to a stale goal. ``torque_mask`` is (J,) bool, True where
torque is on. Goals written to a torque-off joint are stored, as a real Dynamixel stores them;
the caller keeps them at the present angle (the live controller does).
"""

from __future__ import annotations

import abc
from dataclasses import dataclass, field

import numpy as np

from kinematics import Rig


class BackendError(RuntimeError):
    """A backend could not do what was asked (lost servo, bus failure). The message names the joint."""


@dataclass
class ServoState:
    """One reading of every servo. Arrays (J,) in rig joint order; None where a backend has no such sensor.

    position : present joint angles, radians.
    velocity : present joint speeds, radians per second.
    torque : output torque, newton metres (simulation) or estimated from current/load (servos).
    temperature_c : servo temperature, degrees Celsius.
    errors : per joint, a short description of a latched hardware error, or "" when none.
    """

    position: np.ndarray
    velocity: np.ndarray | None = None
    torque: np.ndarray | None = None
    temperature_c: np.ndarray | None = None
    errors: tuple[str, ...] = field(default=())


class Backend(abc.ABC):
    """Base class of every backend; subclasses implement the abstract methods."""

    name: str = "backend"

    def __init__(self, rig: Rig):
        self.rig = rig

    @abc.abstractmethod
    def open(self) -> None:
        """Connect and prepare the servos (torque on where the backend has torque)."""

    @abc.abstractmethod
    def read_state(self) -> ServoState:
        """The present state of every joint."""

    @abc.abstractmethod
    def write_goals(self, angles: np.ndarray) -> None:
        """Send goal angles (J,) radians, already limited by the safety layer."""

    @abc.abstractmethod
    def hold(self) -> None:
        """Stay at the present position with torque on."""

    @abc.abstractmethod
    def relax(self) -> None:
        """Torque off: the puppet goes limp."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the port / model. Safe to call twice."""

    def advance(self, t_s: float) -> None:
        """The player's clock now reads `t_s` seconds; a simulation steps its physics up to it.

        Hardware ignores it: real time passes by itself.
        """

    stopped_with: str | None = None  # "hold" / "relax" once `stop` has applied it

    def torque(self, joints, on: bool) -> None:
        """Torque on/off for the joints where the (J,) bool mask `joints` is True; the others keep theirs.

        The default serves backends without per-servo torque: a mask of every joint is
        `hold()` / `relax()`; any other mask raises BackendError.
        """
        mask = joint_mask(joints, self.rig.n_joints)
        if not mask.any():
            return
        if not mask.all():
            raise BackendError(f"the {self.name} backend has no per-joint torque; "
                               f"turn every joint's torque {'on' if on else 'off'} at once")
        self.hold() if on else self.relax()

    @property
    def torque_mask(self) -> np.ndarray:
        """(J,) bool, True where torque is on (all or nothing for backends without per-joint torque)."""
        return np.full(self.rig.n_joints, bool(getattr(self, "torque_on", False)))

    def stop(self, on_stop: str) -> None:
        """Apply the rig's `on_stop` state: "hold" or "relax"."""
        if on_stop == "relax":
            self.relax()
        else:
            self.hold()
        self.stopped_with = on_stop

    def __enter__(self):
        self.open()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class PerJointTorque:
    """``torque_on`` / ``torque_mask`` for a backend that keeps ``_torque``, (J,) bool, itself."""

    _torque: np.ndarray

    @property
    def torque_on(self) -> bool:
        return bool(self._torque.all())

    @property
    def torque_mask(self) -> np.ndarray:
        return self._torque.copy()


def joint_mask(joints, n_joints: int) -> np.ndarray:
    """A (J,) bool mask from a mask or from joint indices; ValueError on a wrong shape or index."""
    arr = np.asarray(joints)
    if arr.dtype == bool:
        if arr.shape != (n_joints,):
            raise ValueError(f"a joint mask must have shape ({n_joints},), got {arr.shape}")
        return arr.copy()
    idx = arr.astype(int).ravel()
    if ((idx < 0) | (idx >= n_joints)).any():
        raise ValueError(f"joint indices must be 0..{n_joints - 1}, got {idx.tolist()}")
    mask = np.zeros(n_joints, dtype=bool)
    mask[idx] = True
    return mask


class DryBackend(PerJointTorque, Backend):
    """No hardware: every goal is reached at once. Records what it was told, for tests and logs."""

    name = "dry"

    def __init__(self, rig: Rig, start=None):
        super().__init__(rig)
        self.position = np.zeros(rig.n_joints) if start is None else np.array(start, dtype=float)
        self._torque = np.zeros(rig.n_joints, dtype=bool)
        self.events: list[str] = []
        self.goals_written = 0

    def open(self) -> None:
        self._torque[:] = True
        self.events.append("open")

    def read_state(self) -> ServoState:
        return ServoState(position=self.position.copy(), velocity=None)

    def write_goals(self, angles) -> None:
        # A torque-off joint stays where it is (the hand holds it), as a limp servo does.
        angles = np.array(angles, dtype=float)
        self.position = np.where(self._torque, angles, self.position)
        self.goals_written += 1

    def hold(self) -> None:
        self._torque[:] = True
        self.events.append("hold")

    def relax(self) -> None:
        self._torque[:] = False
        self.events.append("relax")

    def torque(self, joints, on: bool) -> None:
        mask = joint_mask(joints, self.rig.n_joints)
        self._torque[mask] = bool(on)
        self.events.append(f"torque {'on' if on else 'off'} " +
                           ",".join(self.rig.joint_names[j] for j in np.flatnonzero(mask)))

    def close(self) -> None:
        if "close" not in self.events:
            self.events.append("close")
