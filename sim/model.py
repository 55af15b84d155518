"""The MuJoCo model of a rig: one body per bone, one hinge per joint, one position actuator per servo.

Form: `build_spec(rig) -> mujoco.MjSpec`, `build_model(rig) -> mujoco.MjModel`, `to_mjcf(rig) -> str`, each
each taking an optional shell (see "Shell" below).
The tree is walked with MjSpec (``add_body``, ``add_joint``, ``add_geom``, ``add_actuator``, ``compile``;
mujoco ``python/mujoco/specs_test.py``), and every element's ``info`` names the bone and the rig file,
so a compile error points at the rig.

Conventions (DESIGN.md, ``kinematics/rig.py``):
- A body's frame is its bone's ``offset`` = ``T(attach) · R_rest`` in the parent body (the world for the
  root, which is fixed to the world: no free joint). MuJoCo quaternions are (w, x, y, z).
- A hinge sits at the body origin, ``axis = joint.axis`` (bone-local), ``range = [lower, upper]``
  radians, limited. So ``data.xpos[body]`` / ``data.xmat[body]`` are ``rig.forward(q)[bone, :3, 3]`` /
  ``[bone, :3, :3]`` with ``q`` the hinge angles in rig joint order.
- Bodies are added parents first (the rig file may list a child before its parent), so body and joint
  ids are *not* rig indices: resolve them by name (``model.body(bone.name).id``). Actuator ``i`` is rig
  joint ``i``.
- Gravity −z world, 9.81 m/s²; timestep `TIMESTEP_S`; `implicitfast` integrator (joint damping is
  integrated implicitly, as Menagerie recommends). Contacts are off (``contype = conaffinity = 0``): the
  sim checks torque, speed and timing of a show, not collisions of the shell.

Mass (per bone body):
- a capsule from (0, 0, 0) to (length, 0, 0), radius `bone_radius` (a sphere of `MIN_RADIUS_M` for a
  zero-length bone), mass ``bone.mass_kg`` when the rig gives it, else its volume times
  `DEFAULT_DENSITY_KG_M3`;
- plus, for a jointed bone, the servo that drives the joint: a box of ``servo.model.mass_kg`` at the
  joint origin (on the joint axis, so it loads the joints above it, not its own).

Servo model: see `servo_params`.

Shell (a ``shell`` given): the puppet's skin as a MuJoCo ``<skin>`` named `SHELL_SKIN`, so ``puppetrig sim
export`` shows it in MuJoCo's viewer. The shell comes in as arrays (`ShellArrays`: vertices, faces and bone
weights in the rest pose, world coordinates; the CLI passes `skin_preview.shell.shell_for(rig)`, so `sim`
never imports `skin_preview`, as DESIGN.md's arrows say); bone ``b``'s binding is its
body at rest (``bindpos`` / ``bindquat`` = ``rig.rest()[b]``), and MuJoCo deforms it by linear blend skinning
(the preview's DQS is not MuJoCo's). A skin is visual only: it has no mass and never collides (it has no
contype / conaffinity to set), so bodies, joints, actuators and the physics are those of the model
without it. Without a shell nothing is added.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from kinematics import ConfigError, Rig
from kinematics.rotation_matrix import quat_from_matrix
from kinematics.servos import ServoModel

#: Physics step, seconds (500 Hz). A 100 Hz control tick is 5 steps.
TIMESTEP_S = 0.002
GRAVITY_M_S2 = 9.81
WORLD_BODY = "world"  # MuJoCo's body 0; no bone may take its name

#: Capsule radius = length × RADIUS_PER_LENGTH, clipped to [MIN_RADIUS_M, MAX_RADIUS_M]: a printed
#: link about 1/4 as thick as it is long, never thinner than 12 mm nor thicker than 80 mm.
RADIUS_PER_LENGTH = 0.12
MIN_RADIUS_M = 0.006
MAX_RADIUS_M = 0.04

#: Default bone density when the rig gives no ``mass_kg``: a 3D-printed PLA link (PLA is 1240 kg/m³)
#: at about 20 % infill with its walls, under a foam skin, averaged over the solid capsule.
DEFAULT_DENSITY_KG_M3 = 300.0

# --- the reference servo -----------------------------------------------------------------
# MuJoCo Menagerie, robotis_op3/op3.xml (XM430-W350 servos, identified on the real robot):
#   <joint damping="1.084" armature="0.045" frictionloss="0.03"/>
#   <position kp="21.1" forcerange="-5 5"/>
# https://github.com/google-deepmind/mujoco_menagerie/blob/main/robotis_op3/op3.xml
# The XM430-W350 datasheet gives 4.1 N·m stall torque and 46 rpm no-load speed at 12 V
# (https://emanual.robotis.com/docs/en/dxl/x/xm430-w350/); Menagerie's 5 / 1.084 = 4.6 rad/s is that
# no-load speed (4.8 rad/s), i.e. its damping is the motor's torque-speed slope.
REF_KP_NM_RAD = 21.1
REF_DAMPING_NMS_RAD = 1.084
REF_ARMATURE_KG_M2 = 0.045
REF_FRICTIONLOSS_NM = 0.03
REF_STALL_NM = 4.1
REF_NO_LOAD_RAD_S = 46.0 * 2.0 * math.pi / 60.0

#: Box half sizes of the reference XM430 case (28.5 × 46.5 × 34 mm), scaled by (mass / 82 g)^(1/3).
REF_SERVO_HALF_SIZE_M = (0.01425, 0.02325, 0.017)
REF_SERVO_MASS_KG = 0.082

#: The shell skin's name, colour (a translucent foam, so the bones show through) and viewer group.
SHELL_SKIN = "shell"
SHELL_RGBA = (0.93, 0.72, 0.55, 0.55)
SHELL_GROUP = 1


@dataclass(frozen=True)
class ServoParams:
    """MuJoCo parameters of one servo at its joint (after the gear). Units: N·m, rad, s, kg·m²."""

    kp: float
    damping: float
    armature: float
    frictionloss: float
    force_limit: float


def servo_params(model: ServoModel, gear_ratio: float = 1.0) -> ServoParams:
    """The simulated servo, scaled from Menagerie's OP3 XM430-W350 (see the constants above).

    With ``s = stall / 4.1 N·m`` and ``r = (stall / no_load_speed) / (4.1 N·m / 4.82 rad/s)`` (the
    model's torque-speed slope relative to the XM430-W350's), and ``g`` the rig's gear ratio (joint
    torque = g × servo torque, joint speed = servo speed / g):

    - ``kp = 21.1 · s · g²`` N·m/rad: the same error angle saturates every model;
    - ``force_limit = stall · g`` N·m (the datasheet's, not Menagerie's 5);
    - ``damping = 1.084 · r · g²`` N·m·s/rad: the motor's back-EMF slope. This is the speed limit: with
      the force saturated at stall an unloaded joint turns at most ``stall / damping`` = 0.79 × the
      datasheet no-load speed (Menagerie fit 1.084 with a 5 N·m limit, 5 / 1.084 = 0.96 × no-load;
      with the datasheet's 4.1 N·m the same slope gives 0.79), slower under load, as a real servo;
    - ``armature = 0.045 · r · g²`` kg·m²: reflected rotor inertia grows as the square of the gear, as
      damping does; it keeps OP3's mechanical time constant armature / damping = 42 ms;
    - ``frictionloss = 0.03 · s · g`` N·m: gear friction in proportion to the torque it carries.

    For the XM430-W350 at ``g = 1`` this is Menagerie's model, with the force limit at 4.1 N·m.
    Scaling damping and armature by stall torque alone would slow the fast XL330-M077 (383 rpm) to
    36 rpm; the slope rule keeps every model's no-load speed.
    """
    s = model.stall_torque_nm / REF_STALL_NM
    r = (model.stall_torque_nm / model.no_load_speed_rad_s) / (REF_STALL_NM / REF_NO_LOAD_RAD_S)
    g = float(gear_ratio)
    return ServoParams(kp=REF_KP_NM_RAD * s * g * g,
                       damping=REF_DAMPING_NMS_RAD * r * g * g,
                       armature=REF_ARMATURE_KG_M2 * r * g * g,
                       frictionloss=REF_FRICTIONLOSS_NM * s * g,
                       force_limit=model.stall_torque_nm * g)


def bone_radius(length_m: float) -> float:
    """Capsule radius of a bone, metres: ``clip(RADIUS_PER_LENGTH · length, MIN_RADIUS_M, MAX_RADIUS_M)``."""
    return float(np.clip(RADIUS_PER_LENGTH * length_m, MIN_RADIUS_M, MAX_RADIUS_M))


def bone_mass(length_m: float, mass_kg: float | None = None) -> float:
    """The bone's own mass, kg: `mass_kg` when given, else the capsule's volume × `DEFAULT_DENSITY_KG_M3`."""
    if mass_kg is not None:
        return float(mass_kg)
    r = bone_radius(length_m) if length_m > 0 else MIN_RADIUS_M
    volume = math.pi * r * r * length_m + 4.0 / 3.0 * math.pi * r ** 3
    return volume * DEFAULT_DENSITY_KG_M3


def ensure_headless_gl() -> None:
    """Use EGL for offscreen rendering when no display is there and MUJOCO_GL is unset.

    Call it before the first ``import mujoco`` (every function here does).
    """
    if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
        os.environ["MUJOCO_GL"] = "egl"


def _import_mujoco():
    ensure_headless_gl()
    import mujoco

    return mujoco


class ShellArrays(Protocol):
    """A skinned shell as plain arrays, rest pose, world coordinates (`skin_preview.shell.ShellMesh` is one).

    vertices : (V, 3) float. faces : (F, 3) int. bone_indices : (V, K) int. bone_weights : (V, K) float,
    each row summing to 1.
    """

    vertices: np.ndarray
    faces: np.ndarray
    bone_indices: np.ndarray
    bone_weights: np.ndarray


def build_spec(rig: Rig, shell: ShellArrays | None = None):
    """The rig as an uncompiled `mujoco.MjSpec` (see the module docstring for its form).

    shell : the rig's shell, added as a visual skin; None for none.

    Raises `ConfigError` (one line) for a bone named ``world``, MuJoCo's name for the world body.
    """
    for bone in rig.bones:
        if bone.name == WORLD_BODY:
            raise ConfigError([f"{rig.path.name}: bones[{bone.index}].name: {WORLD_BODY!r} is MuJoCo's name "
                               f"for the world body; rename the bone"])
    mujoco = _import_mujoco()
    spec = mujoco.MjSpec()
    spec.modelname = rig.name
    spec.compiler.degree = False  # every angle below is radians
    spec.option.timestep = TIMESTEP_S
    spec.option.gravity = [0.0, 0.0, -GRAVITY_M_S2]
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_IMPLICITFAST

    where = str(rig.path)
    bodies = {-1: spec.worldbody}
    for i in rig.parents_first:
        bone = rig.bones[i]
        tag = f"bone {bone.name!r} (bones[{bone.index}]) of rig {where}"
        body = bodies[bone.parent].add_body(name=bone.name, pos=bone.offset[:3, 3],
                                            quat=quat_from_matrix(bone.offset[:3, :3]))
        body.info = tag
        bodies[i] = body
        _add_bone_geom(mujoco, body, bone, tag)
        if bone.joint >= 0:
            joint = rig.joints[bone.joint]
            params = servo_params(joint.servo.model, joint.servo.gear_ratio)
            hinge = body.add_joint(name=joint.name, type=mujoco.mjtJoint.mjJNT_HINGE, pos=[0.0, 0.0, 0.0],
                                   axis=joint.axis, range=[joint.lower, joint.upper],
                                   damping=params.damping, armature=params.armature,
                                   frictionloss=params.frictionloss)
            hinge.limited = mujoco.mjtLimited.mjLIMITED_TRUE
            hinge.info = f"joint {joint.name!r} of {tag}"
            _add_servo_geom(mujoco, body, joint.servo.model, f"servo {joint.servo.id} of {tag}")

    for joint in rig.joints:  # actuator i drives rig joint i
        _add_actuator(mujoco, spec, joint, where)
    if shell is not None:
        _add_shell_skin(spec, rig, shell)
    return spec


def _add_shell_skin(spec, rig: Rig, shell: ShellArrays) -> None:
    """The shell as a skin bound to the bone bodies with its skin weights (module docstring)."""
    V, K = shell.bone_indices.shape
    # (bone, vertex, weight) of every nonzero influence, summed per pair and sorted by bone then vertex.
    used = shell.bone_weights.ravel() > 0.0
    pair = shell.bone_indices.ravel()[used] * V + np.repeat(np.arange(V), K)[used]
    pairs, inverse = np.unique(pair, return_inverse=True)
    weights = np.bincount(inverse, weights=shell.bone_weights.ravel()[used])
    bones, cuts = np.unique(pairs // V, return_index=True)  # MuJoCo refuses a skin bone without vertices
    rest = rig.rest()[bones]  # (n, 4, 4): each body's world frame at bind time
    vertid = [part.tolist() for part in np.split(pairs % V, cuts[1:])]
    vertweight = [part.tolist() for part in np.split(weights, cuts[1:])]
    names = [rig.bones[b].name for b in bones]
    bindpos = rest[:, :3, 3].ravel().tolist()
    bindquat = quat_from_matrix(rest[:, :3, :3]).ravel().tolist()  # (w, x, y, z), as MuJoCo
    skin = spec.add_skin(name=SHELL_SKIN, vert=shell.vertices.astype(np.float32).ravel().tolist(),
                         face=shell.faces.astype(np.int32).ravel().tolist(), bodyname=names,
                         bindpos=bindpos, bindquat=bindquat, vertid=vertid, vertweight=vertweight,
                         rgba=list(SHELL_RGBA), group=SHELL_GROUP)
    skin.info = f"shell of rig {rig.path}"


def _add_bone_geom(mujoco, body, bone, tag: str) -> None:
    mass = bone_mass(bone.length, bone.mass_kg)
    common = dict(contype=0, conaffinity=0, mass=mass, rgba=[0.85, 0.75, 0.55, 1.0])
    if bone.length > 0:
        r = bone_radius(bone.length)
        # A capsule's axis is its local z; turn z onto the bone's x (+90° about y).
        geom = body.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, size=[r, bone.length / 2.0, 0.0],
                             pos=[bone.length / 2.0, 0.0, 0.0],
                             quat=[math.sqrt(0.5), 0.0, math.sqrt(0.5), 0.0], **common)
    else:
        geom = body.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[MIN_RADIUS_M, 0.0, 0.0], **common)
    geom.name = bone.name
    geom.info = f"shape of {tag}"


def _add_servo_geom(mujoco, body, model: ServoModel, tag: str) -> None:
    scale = (model.mass_kg / REF_SERVO_MASS_KG) ** (1.0 / 3.0)
    geom = body.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[h * scale for h in REF_SERVO_HALF_SIZE_M],
                         mass=model.mass_kg, contype=0, conaffinity=0, group=2,
                         rgba=[0.1, 0.1, 0.12, 1.0])
    geom.info = f"{model.name} {tag}"


def _add_actuator(mujoco, spec, joint, where: str) -> None:
    params = servo_params(joint.servo.model, joint.servo.gear_ratio)
    act = spec.add_actuator(name=joint.name, target=joint.name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
    # A position servo, as MJCF <position kp=...>: force = kp · (ctrl − q), clipped to forcerange.
    act.gaintype = mujoco.mjtGain.mjGAIN_FIXED
    act.biastype = mujoco.mjtBias.mjBIAS_AFFINE
    gain = np.zeros(len(act.gainprm))
    bias = np.zeros(len(act.biasprm))
    gain[0], bias[1] = params.kp, -params.kp
    act.gainprm, act.biasprm = gain, bias
    act.ctrlrange = [joint.lower, joint.upper]
    act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.forcerange = [-params.force_limit, params.force_limit]
    act.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
    act.info = (f"servo {joint.servo.id} ({joint.servo.model.name}) of joint {joint.name!r} "
                f"of rig {where}")


def _compile(spec, rig: Rig):
    try:
        return spec.compile()
    except ValueError as exc:
        message = " ".join(str(exc).split())
        raise ConfigError([f"{rig.path.name}: MuJoCo cannot build the model: {message}"]) from None


def build_model(rig: Rig, shell: ShellArrays | None = None):
    """The compiled `mujoco.MjModel` of a rig (with `shell` as a visual skin when given).

    Raises `ConfigError` (one line) when MuJoCo refuses it.
    """
    return _compile(build_spec(rig, shell), rig)


def to_mjcf(rig: Rig, shell: ShellArrays | None = None) -> str:
    """The rig's model as MJCF XML text (``MjSpec.to_xml`` of the compiled spec), with `shell` when given."""
    spec = build_spec(rig, shell)
    _compile(spec, rig)
    return spec.to_xml()
