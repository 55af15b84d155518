"""The rig: a frozen tree of bones, their hinge joints, and forward kinematics.

Conventions (the lecture notes' and DESIGN.md's):
- Each bone has a local frame: x = tangent (along the bone), y = normal, z = binormal =
  tangent x normal. A bone runs from local (0, 0, 0) to (length, 0, 0).
- World matrices (4, 4) map bone-local coordinates to world coordinates (column vectors,
  pre-multiplied), metres and radians.
- Forward kinematics ``M = T1 R1 T2 R2 ... Tk Rk``::

      root:  M_root = T(origin) · [tangent | normal | binormal] · Rot(axis, θ)
      child: M_k    = M_parent · T(attach_k) · R_rest_k · Rot(axis_k, θ_k)

  θ = 0 is the rest pose; a positive θ turns counter-clockwise about the axis (right hand).

A `Rig` is built by `kinematics.load_rig(path)` (``rig_file.py``); it holds no per-tick
state. Poses are plain arrays of joint angles ``(..., n_joints)`` in file order.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from functools import cached_property
from pathlib import Path

import numpy as np

from .arrays import readonly
from .servos import ServoModel

AXIS_NAMES: dict[str, tuple[float, float, float]] = {
    "tangent": (1.0, 0.0, 0.0),
    "normal": (0.0, 1.0, 0.0),
    "binormal": (0.0, 0.0, 1.0),
}


def rotation_about(axis, angle) -> np.ndarray:
    """Rodrigues: rotation matrices about a unit `axis` (3,) by `angle` (...) radians -> (..., 3, 3)."""
    u = np.asarray(axis, dtype=float)
    angle = np.asarray(angle, dtype=float)
    k = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    c, s = np.cos(angle)[..., None, None], np.sin(angle)[..., None, None]
    return c * np.eye(3) + s * k + (1.0 - c) * np.outer(u, u)


#: The name of a rig's one bus when the file gives `bus:` (not `buses:`).
DEFAULT_BUS = "bus"


@dataclass(frozen=True)
class Bus:
    """One serial bus of the rig (a U2D2 and the servos on its cable); `name` keys `buses:` in the file."""

    name: str
    port: str
    baudrate: int
    max_temperature_c: float = 70.0


@dataclass(frozen=True)
class Servo:
    """The servo that drives a joint. ticks = zero_ticks + direction · gear_ratio · θ / rad_per_tick.
    `id` is unique on its `bus`, not across the rig's buses."""

    id: int
    model: ServoModel
    direction: int
    zero_ticks: int
    gear_ratio: float
    bus: str = DEFAULT_BUS


@dataclass(frozen=True)
class Joint:
    """A hinge. Angles in radians; `axis` (3,) unit vector in the bone's rest frame."""

    name: str
    index: int
    bone: int
    axis: np.ndarray = field(repr=False)
    lower: float
    upper: float
    max_speed: float  # rad/s
    max_accel: float  # rad/s^2
    servo: Servo

    def __post_init__(self):
        object.__setattr__(self, "axis", readonly(self.axis))


@dataclass(frozen=True)
class Bone:
    """A bone: `offset` (4, 4) is `T(attach) · R_rest` in the parent frame (the world frame for the root)."""

    name: str
    index: int
    parent: int  # -1 for the root
    length: float
    offset: np.ndarray = field(repr=False)
    joint: int  # index into Rig.joints, -1 when the bone is fixed to its parent
    mass_kg: float | None = None

    def __post_init__(self):
        object.__setattr__(self, "offset", readonly(self.offset))


@dataclass(frozen=True)
class ShellPart:
    """One primitive of a sculpted shell, in its bone's rest frame (kinematics/shell_file.py has the shapes)."""

    bone: str
    shape: str                         # "sphere" | "ellipsoid" | "capsule" | "cone"
    offset_m: tuple[float, float, float] = (0.0, 0.0, 0.0)
    radius_m: float | None = None      # sphere, capsule; a cone's at offset_m
    radii_m: tuple[float, float, float] | None = None  # ellipsoid semi-axes along tangent, normal, binormal
    end_radius_m: float | None = None  # a cone's at to_m
    to_m: tuple[float, float, float] | None = None     # capsule and cone end point
    carve: bool = False                # subtracted, not added
    blend_m: float | None = None       # this part's smooth-union radius (None: the shell's blend_m)


@dataclass(frozen=True)
class Shell:
    """Where the puppet's skin comes from: a mesh file, a generated tube, or a sculpt of primitives."""

    mesh: Path | None
    generate: str | None               # None (mesh) | "tube" | "sculpt"
    weights: str
    radius_m: float = 0.02             # of a generated tube, for bones not in radius_by_bone
    radius_by_bone: tuple[tuple[str, float], ...] = ()
    taper: float = 0.0                 # a tube bone's radius at its tip is (1 - taper) of its joint's
    parts: tuple[ShellPart, ...] = ()  # of a sculpt
    blend_m: float = 0.01              # the sculpt's smooth-union radius
    cell_m: float = 0.004              # the sculpt's meshing cell
    max_stretch: float = 1.3           # check SHOW --strain fails past it (or below 1 / it)


@dataclass(frozen=True)
class Preflight:
    """Thresholds of `puppetrig check SHOW --sim`: crossing one fails the preflight."""

    max_tracking_error_deg: float = 10.0  # simulated angle vs the goal it is chasing
    max_torque_fraction: float = 0.9      # of the servo's stall torque (times gear ratio)
    max_saturated_s: float = 0.1          # total time a servo may spend at its torque limit
    range_margin_deg: float = 0.5         # how far past a range end the simulated joint may swing
    self_collisions: str = "fail"         # "fail" | "warn" when bones that were apart at rest touch


@dataclass(frozen=True, eq=False)
class Rig:
    name: str
    path: Path
    control_rate_hz: float
    on_stop: str  # "hold" | "relax"
    on_fault: str  # "stop" | "continue"
    bus_port: str
    bus_baudrate: int
    bones: tuple[Bone, ...]
    joints: tuple[Joint, ...]
    shell: Shell | None = None
    preflight: Preflight = Preflight()
    max_temperature_c: float = 70.0  # a servo hotter than this is a fault (bus.max_temperature_c; the lowest bus's)
    buses: tuple[Bus, ...] = ()  # file order; () for a rig built without them: one bus of bus_port / bus_baudrate
    cages: tuple = ()  # kinematics.cage_file.Cage rows, file order: soft parts of the shell

    # --- names, resolved once ---------------------------------------------------------
    @cached_property
    def bone_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.bones)

    @cached_property
    def joint_names(self) -> tuple[str, ...]:
        return tuple(j.name for j in self.joints)

    def bone_index(self, name: str) -> int:
        return self.bone_names.index(name)

    def joint_index(self, name: str) -> int:
        return self.joint_names.index(name)

    # --- buses -------------------------------------------------------------------------
    @cached_property
    def bus_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.buses) or (DEFAULT_BUS,)

    def joints_on(self, bus: str) -> np.ndarray:
        """Indices (k,) int, rig order, of the joints whose servos are on `bus`."""
        return np.array([j.index for j in self.joints if j.servo.bus == bus], dtype=int)

    def on_bus(self, bus: str) -> Rig:
        """The rig's share on one bus, for that bus's backend: the same bones, only the joints on `bus`
        (re-indexed in rig order; the others fixed at rest), its port, baud rate and temperature limit."""
        spec = next(b for b in self.buses if b.name == bus)
        keep = [j for j in self.joints if j.servo.bus == bus]
        new_index = {j.index: k for k, j in enumerate(keep)}
        bones = tuple(replace(b, joint=new_index.get(b.joint, -1)) for b in self.bones)
        joints = tuple(replace(j, index=k) for k, j in enumerate(keep))
        return replace(self, bones=bones, joints=joints, bus_port=spec.port, bus_baudrate=spec.baudrate,
                                   max_temperature_c=spec.max_temperature_c, buses=(spec,))

    @property
    def n_bones(self) -> int:
        return len(self.bones)

    @property
    def n_joints(self) -> int:
        return len(self.joints)

    @property
    def dt(self) -> float:
        """One control tick, seconds."""
        return 1.0 / self.control_rate_hz

    # --- per-joint limit arrays (J,), radians ------------------------------------------
    @cached_property
    def lower(self) -> np.ndarray:
        return readonly([j.lower for j in self.joints])

    @cached_property
    def upper(self) -> np.ndarray:
        return readonly([j.upper for j in self.joints])

    @cached_property
    def max_speed(self) -> np.ndarray:
        return readonly([j.max_speed for j in self.joints])

    @cached_property
    def max_accel(self) -> np.ndarray:
        return readonly([j.max_accel for j in self.joints])

    # --- forward kinematics -------------------------------------------------------------
    @cached_property
    def parents_first(self) -> tuple[int, ...]:
        """Bone indices with every parent before its children: the root, then depth by depth."""
        roots = [b.index for b in self.bones if b.parent < 0]
        return tuple(roots + [int(i) for bones, _ in self._levels for i in bones])

    @cached_property
    def _levels(self) -> tuple[tuple[np.ndarray, np.ndarray], ...]:
        """(bones, their parents) index arrays per tree depth below the root, root's children first.

        The file may list bones in any order; depth order puts every parent before its children.
        """
        depth = {}
        def depth_of(i):
            if i not in depth:
                parent = self.bones[i].parent
                depth[i] = 0 if parent < 0 else depth_of(parent) + 1
            return depth[i]
        for b in self.bones:
            depth_of(b.index)
        levels = []
        for d in range(1, max(depth.values(), default=0) + 1):
            bones = [i for i in range(self.n_bones) if depth[i] == d]
            levels.append((np.array(bones), np.array([self.bones[i].parent for i in bones])))
        return tuple(levels)

    @cached_property
    def _joint_terms(self) -> tuple[np.ndarray, np.ndarray]:
        """Per joint, the skew matrix K and u uᵀ of its axis, for a batched Rodrigues."""
        ks, uus = [], []
        for j in self.joints:
            u = j.axis
            ks.append([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
            uus.append(np.outer(u, u))
        return readonly(np.reshape(ks, (-1, 3, 3))), readonly(np.reshape(uus, (-1, 3, 3)))

    def joint_rotations(self, angles) -> np.ndarray:
        """Rot(axis_j, θ_j) for every joint: angles (..., J) -> (..., J, 3, 3)."""
        k, uu = self._joint_terms
        c = np.cos(angles)[..., None, None]
        s = np.sin(angles)[..., None, None]
        return c * np.eye(3) + s * k + (1.0 - c) * uu

    def forward(self, angles) -> np.ndarray:
        """World matrices of every bone.

        angles : (..., n_joints) float, radians, any number of leading (frame) dimensions.
        returns : (..., n_bones, 4, 4) float64, bone-local -> world, bones in file order.
        """
        angles = np.asarray(angles, dtype=float)
        if angles.shape[-1:] != (self.n_joints,):
            raise ValueError(f"angles must have shape (..., {self.n_joints}) for rig {self.name!r} "
                             f"(joints {', '.join(self.joint_names)}), got {angles.shape}")
        lead = angles.shape[:-1]
        # Local transforms T(attach) R_rest Rot(θ) of every bone in one batched product,
        # then one matrix product per bone down the tree.
        local = np.broadcast_to(self._offsets, lead + self._offsets.shape).copy()
        jointed, joint_of = self._jointed
        local[..., jointed, :3, :3] = self._offsets[jointed, :3, :3] @ self.joint_rotations(angles)[..., joint_of, :, :]
        # Down the tree one depth at a time: every bone of a depth in one batched product.
        world = local
        for bones, parents in self._levels:
            world[..., bones, :, :] = world[..., parents, :, :] @ local[..., bones, :, :]
        return world

    @cached_property
    def _offsets(self) -> np.ndarray:
        return readonly([b.offset for b in self.bones])

    @cached_property
    def _jointed(self) -> tuple[np.ndarray, np.ndarray]:
        """Indices of bones that have a joint, and the joint index of each."""
        bones = [b for b in self.bones if b.joint >= 0]
        return np.array([b.index for b in bones], dtype=int), np.array([b.joint for b in bones], dtype=int)

    def rest(self) -> np.ndarray:
        """World matrices at zero angles: (n_bones, 4, 4)."""
        return self.forward(np.zeros(self.n_joints))

    def tips(self, world: np.ndarray) -> np.ndarray:
        """Bone end points (..., n_bones, 3) from world matrices (..., n_bones, 4, 4)."""
        lengths = np.array([b.length for b in self.bones])
        return world[..., :3, 3] + world[..., :3, 0] * lengths[:, None]
