"""glTF animation clips as joint-angle curves, and joint-angle curves as show keys.

Data form
---------
- A :class:`Channel` is one glTF animation channel with its sampler: ``times (K,)`` float64
  seconds, strictly increasing, ``>= 0``; ``values (K, W)`` float64 with ``W = 4`` for a
  ``rotation`` (unit quaternions in glTF's order **(x, y, z, w)**) and ``W = 3`` for a
  ``translation`` (metres) or a ``scale``; a ``CUBICSPLINE`` channel also has
  ``in_tangents (K, W)`` and ``out_tangents (K, W)`` (per second). A :class:`Clip` is one glTF
  animation: its channels, nothing else.
- :func:`sample_channel`: values ``(T, W)`` at sample times ``t (T,)``.
- :func:`local_matrices` ``(T, n, 4, 4)`` of some nodes over time, :func:`world_over_time` down
  their hierarchy, with an optional ``(4, 4)`` at its roots (the import's +Y up -> +Z up turn).
- :func:`joint_rotations`: per rig bone its rotation relative to its rest ``(T, M, 4)``, in its glTF
  joint's local frame; and
  :func:`joint_curves`: its angle ``(T, M)`` radians about its axis and the angle the projection
  lost ``(T, M)`` radians. Quaternions here are ours, **(w, x, y, z)** (:mod:`kinematics.quat`).
- :func:`track_keys`: a joint's curve on a sample grid -> a :class:`ShowTrack` of show keys, rounded
  and fitted as linear or cubic keys (:mod:`controller.gltf.tidy`) where the clip's own keys do not
  fit, or a fit needs half as many.

Conventions
-----------
- Interpolation as the glTF 2.0 specification, Appendix C ("Interpolation"), says, with
  ``t_d = t_{k+1} - t_k`` and ``s = (t - t_k) / t_d``:
  STEP holds ``v_k`` until the next key's time (at ``t_{k+1}`` it is ``v_{k+1}``); LINEAR is
  ``(1 - s) v_k + s v_{k+1}`` for translation and scale and the shortest-path slerp for
  rotation; CUBICSPLINE is the cubic Hermite spline
  ``(2s^3 - 3s^2 + 1) v_k + t_d (s^3 - 2s^2 + s) b_k + (-2s^3 + 3s^2) v_{k+1} + t_d (s^3 - s^2) a_{k+1}``
  (``b_k`` the out-tangent of key k, ``a_{k+1}`` the in-tangent of key k+1), and a rotation's
  result is normalized. Outside the keys the output is clamped to the first / last key's value.
- A joint's local rotation relative to its rest is ``Q = R_rest^T · P^T · F`` (``F``, ``P`` the
  rotation parts of the joint's and its parent bone's glTF world matrices, ``R_rest`` the joint's rest
  rotation in its parent joint's frame, axis in the joint's own local frame: all in the glTF
  joints' frames, as the file animates them), so the rig's ``Rot(axis, θ)`` is ``Q`` when ``Q``
  turns about the axis alone. Otherwise ``Q = swing · twist`` (swing-twist decomposition): the twist
  about the axis is the joint's angle, and the swing's angle is what the hinge cannot do (the lost
  angle).
- The rig's bone frames are the joints' frames relabelled, ``F · A`` with ``A`` a signed permutation
  per bone (:func:`controller.gltf.frames.tangent_axes`: the tangent along the bone). The relabelling
  cancels: the rig's ``Q`` is ``A^T Q A`` and its axis ``A^T a``, and the twist of ``A^T Q A`` about
  ``A^T a`` is the twist of ``Q`` about ``a`` (the same rotation about the same physical axis). So the
  targets here stay in the joints' own frames, and :func:`main_axis` names an axis in them, as the
  mapping file's ``axis: x | y | z`` does.
- A turn ``R`` of the whole world cancels in ``Q``: ``F -> R F`` and ``P -> R P``, or for a root
  bone (``P`` the identity) ``R_rest -> R R_rest``. So the angles do not depend on which way the
  world's up is, as long as the rest frames and the animated world matrices turn together.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from kinematics.quat import quat_slerp_impl
from kinematics.rotation_matrix import matrix_from_quat_impl, quat_from_matrix_impl

from controller.thinning import thin

__all__ = [
    "EXACT_TOLERANCE_DEG",
    "INTERPOLATIONS",
    "PATH_WIDTH",
    "Channel",
    "Clip",
    "JointTarget",
    "ShowTrack",
    "clip_grid",
    "joint_curves",
    "joint_rotations",
    "local_matrices",
    "main_axis",
    "rotation_part",
    "sample_channel",
    "track_keys",
    "trs_matrices",
    "twist_swing",
    "world_over_time",
]

#: Values per key of each animated node property.
PATH_WIDTH = {"translation": 3, "rotation": 4, "scale": 3}
INTERPOLATIONS = ("STEP", "LINEAR", "CUBICSPLINE")

#: A joint's angle counts as exactly representable by the clip's own keys when their step or linear
#: in-betweening is within this of it at every sample, degrees. glTF stores quaternions as float32
#: (rounding ~6e-8), which puts ~1e-5 deg of noise on an angle; a servo tick is 0.088 deg.
EXACT_TOLERANCE_DEG = 1e-4
#: Of it, what rounding the clip's own keys' times may cost (controller.gltf.tidy.exact_keys_rounded).
EXACT_BUDGET_DEG = 0.25 * EXACT_TOLERANCE_DEG
#: Frames whose ``RᵀR`` is this close to the identity are taken as rotations without a polar
#: decomposition: a rotation built from a float64-normalized quaternion is orthonormal to ~1e-16.
ORTHONORMAL_SKIP = 1e-10


@dataclass(frozen=True, eq=False)
class Channel:
    """One animated node property (shapes in the module docstring)."""

    node: int
    path: str  # "translation" | "rotation" | "scale"
    interpolation: str  # "STEP" | "LINEAR" | "CUBICSPLINE"
    times: np.ndarray
    values: np.ndarray
    in_tangents: np.ndarray | None = None
    out_tangents: np.ndarray | None = None
    where: str = ""  # "animations[0].channels[1]", for messages


@dataclass(frozen=True, eq=False)
class Clip:
    """One glTF animation."""

    name: str
    index: int
    channels: tuple[Channel, ...]

    @property
    def end(self) -> float:
        """The clip's last key time, s (0 for a clip without keys)."""
        return max((float(c.times[-1]) for c in self.channels), default=0.0)

    def channel(self, node: int, path: str) -> Channel | None:
        return next((c for c in self.channels if c.node == node and c.path == path), None)


# --------------------------------------------------------------------------- sampling


def sample_channel(channel: Channel, t) -> np.ndarray:
    """The channel's values at times ``t (T,)`` s -> ``(T, W)`` float64 (glTF order for rotations)."""
    t = np.asarray(t, dtype=np.float64)
    times, v = channel.times, channel.values
    if len(times) == 1:
        out = np.broadcast_to(v[0], t.shape + v.shape[1:]).copy()
    else:
        tc = np.clip(t, times[0], times[-1])  # clamped outside the keys (spec)
        after = np.searchsorted(times, tc, side="right") - 1
        if channel.interpolation == "STEP":
            out = v[after]
        else:
            k = np.minimum(after, len(times) - 2)
            dt = times[k + 1] - times[k]
            s = (tc - times[k]) / dt
            if channel.interpolation == "LINEAR":
                out = _linear(channel.path, v[k], v[k + 1], s)
            else:
                out = _hermite(v[k], dt[:, None] * channel.out_tangents[k], v[k + 1],
                               dt[:, None] * channel.in_tangents[k + 1], s)
    if channel.path == "rotation":
        out = out / np.linalg.norm(out, axis=-1, keepdims=True)
    return out


def _linear(path: str, v0: np.ndarray, v1: np.ndarray, s: np.ndarray) -> np.ndarray:
    if path == "rotation":
        # Slerp only takes dot products and a combination of the two quaternions, so it is the same
        # in glTF's (x, y, z, w) order as in ours; shortest path, as the specification's.
        return quat_slerp_impl(v0, v1, s)
    return v0 + (v1 - v0) * s[:, None]


def _hermite(p0, m0, p1, m1, s):
    """Cubic Hermite with the tangents already scaled by the segment length: (T, W)."""
    s = s[:, None]
    s2, s3 = s * s, s * s * s
    return (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 + (s3 - s2) * m1


def trs_matrices(translation, rotation_xyzw, scale) -> np.ndarray:
    """``T · R · S`` (..., 4, 4) from translations (..., 3), glTF quaternions (..., 4) and scales (..., 3)."""
    rotation_xyzw = np.asarray(rotation_xyzw, dtype=np.float64)
    wxyz = np.concatenate([rotation_xyzw[..., 3:], rotation_xyzw[..., :3]], axis=-1)
    shape = np.broadcast_shapes(np.shape(translation)[:-1], wxyz.shape[:-1], np.shape(scale)[:-1])
    m = np.zeros(shape + (4, 4))
    m[..., :3, :3] = matrix_from_quat_impl(wxyz) * np.asarray(scale, dtype=np.float64)[..., None, :]
    m[..., :3, 3] = translation
    m[..., 3, 3] = 1.0
    return m


def local_matrices(static_local: np.ndarray, static_trs: dict, channels, t) -> np.ndarray:
    """Local matrices over time of the nodes ``static_local`` (n, 4, 4) holds, -> (T, n, 4, 4).

    ``static_trs`` maps an animated node's index in ``static_local`` to its own (translation,
    rotation, scale); ``channels`` are ``(index, Channel)`` pairs, the animated properties
    replacing the node's own.
    """
    t = np.asarray(t, dtype=np.float64)
    out = np.broadcast_to(static_local, t.shape + static_local.shape).copy()
    by_node: dict[int, dict[str, Channel]] = {}
    for i, ch in channels:
        by_node.setdefault(i, {})[ch.path] = ch
    for i, paths in by_node.items():
        trs = [sample_channel(paths[p], t) if p in paths else np.broadcast_to(v, t.shape + np.shape(v))
               for p, v in zip(("translation", "rotation", "scale"), static_trs[i])]
        out[:, i] = trs_matrices(*trs)
    return out


def world_over_time(local: np.ndarray, parents, root: np.ndarray | None = None) -> np.ndarray:
    """World matrices (T, n, 4, 4) from local ones (T, n, 4, 4); ``parents[i]`` an index or -1.

    root : (4, 4) float64, applied at the roots (``parents[i] == -1``), so every world is ``root · W``:
    the import's turn from glTF's +Y up to the rig's +Z up (:data:`controller.gltf.frames.Y_UP_TO_Z_UP`).
    """
    world = np.empty_like(local)
    for i in _parents_first(parents):
        p = parents[i]
        if p >= 0:
            world[:, i] = world[:, p] @ local[:, i]
        else:
            world[:, i] = local[:, i] if root is None else root @ local[:, i]
    return world


def _parents_first(parents) -> list[int]:
    children: dict[int, list[int]] = {}
    for i, p in enumerate(parents):
        children.setdefault(p, []).append(i)
    order, stack = [], list(reversed(children.get(-1, [])))
    while stack:
        i = stack.pop()
        order.append(i)
        stack.extend(reversed(children.get(i, [])))
    return order


def clip_grid(clip: Clip, rate_hz: float) -> tuple[np.ndarray, np.ndarray]:
    """Sample times (G,) of a clip and which of them are control ticks (G,) bool.

    The ticks ``k / rate_hz`` from 0 to the clip's end, the end itself, every key time (a STEP
    jumps there) and every key interval's middle (where slerp strays farthest from a line).
    """
    end = clip.end
    ticks = np.arange(int(np.floor(end * rate_hz + 1e-9)) + 1) / rate_hz
    keys = [c.times for c in clip.channels] + [0.5 * (c.times[1:] + c.times[:-1]) for c in clip.channels]
    grid = np.unique(np.concatenate([ticks, [end], *keys]))
    return grid, np.isin(grid, ticks)


# --------------------------------------------------------------------------- joint angles


@dataclass(frozen=True, eq=False)
class JointTarget:
    """Where a rig bone's angle comes from: its glTF node and its parent bone's node.

    rest : (3, 3) float64, the joint's rest rotation in its parent joint's frame (R_rest), both the
        glTF nodes' own frames (the world's for a root); the parent's frame is the one ``world``
        gives ``parent_node`` in :func:`joint_rotations`.
    axis : (3,) float64 unit hinge axis in the glTF joint's local frame (the rig's axis turned back by
        the bone's relabelling); None for a fixed bone (its whole rotation is then lost).
    """

    name: str
    node: int
    parent_node: int  # -1: the world (a root bone, or one under the synthetic root)
    rest: np.ndarray
    axis: np.ndarray | None


def rotation_part(m3: np.ndarray) -> np.ndarray:
    """Nearest rotations (..., 3, 3) to (..., 3, 3) (polar decomposition), right-handed."""
    out = np.array(m3, dtype=np.float64)
    gram = np.einsum("...ki,...kj->...ij", out, out) - np.eye(3)
    # Unscaled frames (nearly all) are rotations already; the SVD is for the scaled or mirrored ones.
    scaled = (np.max(np.abs(gram), axis=(-2, -1)) > ORTHONORMAL_SKIP) | (np.linalg.det(out) < 0)
    if np.any(scaled):
        u, _, vt = np.linalg.svd(out[scaled])
        u[..., :, -1] *= np.sign(np.linalg.det(u @ vt))[..., None]  # a mirrored frame stays right-handed
        out[scaled] = u @ vt
    return out


def twist_swing(q: np.ndarray, axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Swing-twist decomposition ``q = swing · twist`` of quaternions (..., 4) (w, x, y, z) about unit
    axes (..., 3): the twist angle (...) in (-pi, pi] and the swing's angle (...) in [0, pi], radians.

    With ``q = (w, v)`` the twist is ``(w, (v·a) a)`` normalized, so its angle is
    ``2 atan2(v·a, w)``; the swing's real part is ``sqrt(w^2 + (v·a)^2)`` and its vector part has the
    length ``|v - (v·a) a|``. A zero axis gives twist 0 and the whole rotation angle as swing.
    """
    w, v = q[..., 0], q[..., 1:]
    along = np.einsum("...i,...i->...", v, axis)
    perp = np.linalg.norm(v - along[..., None] * axis, axis=-1)
    sign = np.where(w < 0.0, -1.0, 1.0)  # q and -q are one rotation: take w >= 0
    return 2.0 * np.arctan2(sign * along, np.abs(w)), 2.0 * np.arctan2(perp, np.hypot(w, along))


def joint_rotations(world: np.ndarray, index: dict[int, int], targets) -> np.ndarray:
    """Each target's rotation relative to its parent bone and its rest, ``R_rest^T · P^T · F``, as
    quaternions (T, M, 4) (w, x, y, z), ``w >= 0``.

    world : (T, n, 4, 4) world matrices over time of the nodes; ``index`` maps a glTF node to its
    column in ``world``.
    """
    frame = rotation_part(world[:, [index[g.node] for g in targets], :3, :3])
    parent = np.broadcast_to(np.eye(3), frame.shape).copy()
    has_parent = [m for m, g in enumerate(targets) if g.parent_node >= 0]
    if has_parent:
        nodes = [index[targets[m].parent_node] for m in has_parent]
        parent[:, has_parent] = rotation_part(world[:, nodes, :3, :3])
    rest = np.array([g.rest for g in targets]).reshape(-1, 3, 3)
    return quat_from_matrix_impl(np.einsum("mji,tmkj,tmkl->tmil", rest, parent, frame))


def joint_curves(q: np.ndarray, targets) -> tuple[np.ndarray, np.ndarray]:
    """Angles (T, M) about each target's axis, unwrapped over time, and the lost angles (T, M), radians,
    of the targets' rotations ``q`` (T, M, 4) (w, x, y, z). A target without an axis loses all."""
    axes = np.array([g.axis if g.axis is not None else np.zeros(3) for g in targets]).reshape(-1, 3)
    twist, swing = twist_swing(q, axes)
    return (np.unwrap(twist, axis=0) if len(q) else twist), swing


def main_axis(q: np.ndarray) -> np.ndarray:
    """The axis (3,) a rotation sequence (T, 4) (w, x, y, z) turns about most: the principal direction
    of its rotation vectors (their largest singular vector), signed to turn mostly positive; in the
    frame the rotations are in (for :func:`joint_rotations`, the glTF joint's local frame)."""
    w, v = np.abs(q[:, 0]), q[:, 1:] * np.where(q[:, :1] < 0, -1.0, 1.0)
    norm = np.linalg.norm(v, axis=1)
    vectors = v * (2.0 * np.arctan2(norm, w) / np.where(norm > 0, norm, 1.0))[:, None]
    axis = np.linalg.svd(vectors, full_matrices=False)[2][0] if len(vectors) else np.zeros(3)
    return axis if np.sum(vectors @ axis) >= 0 else -axis


# --------------------------------------------------------------------------- show keys


@dataclass(frozen=True, eq=False)
class ShowTrack:
    """One joint's show keys: ``times (K,)`` s, ``degrees (K,)``, one interp for the whole track."""

    joint: str
    times: np.ndarray
    degrees: np.ndarray
    interp: str  # "step" | "linear" | "cubic"
    from_clip: bool  # True: the clip's own keys, exact; False: sampled and thinned
    clip_keys: int = 0  # keys of the joint's rotation channel (from_clip: of which `times` are kept)


def track_keys(joint: str, grid: np.ndarray, curve_deg: np.ndarray, clip_keys,
               tolerance_deg: float) -> ShowTrack | None:
    """Show keys of one joint's angle curve ``curve_deg (G,)`` on the sample times ``grid (G,)``, rounded
    as the show file writes them (:mod:`controller.gltf.tidy`).

    ``clip_keys`` is ``(times (K,), "STEP" | "LINEAR" | "CUBICSPLINE")`` of the joint's own rotation
    channel, or None. Its keys are kept as step / linear keys where those reproduce the curve within
    EXACT_TOLERANCE_DEG at every sample, less the keys that change nothing (a step to the same value,
    a linear key on the line through its neighbours, within half that); linear ones only while a fit
    within ``tolerance_deg`` (:func:`controller.gltf.tidy.fitted_keys`: linear or cubic keys) does not
    halve them (a show exported as a key every sample comes back as its few keys). Otherwise the
    curve becomes that fit. None when the joint does not move (it then holds its rest angle, 0).
    """
    from controller.gltf.tidy import exact_keys_rounded, fitted_keys

    if np.max(np.abs(curve_deg), initial=0.0) <= EXACT_TOLERANCE_DEG:
        return None
    key_times, kind = clip_keys if clip_keys is not None else (np.zeros(0), None)
    exact = _exact_keys(grid, curve_deg, key_times, kind) if kind in ("STEP", "LINEAR") else None
    if exact is not None and kind == "STEP":  # a jump: no fit between samples would keep it
        return ShowTrack(joint, *exact_keys_rounded(*exact, EXACT_BUDGET_DEG), "step", True, len(key_times))
    times, degrees, interp = fitted_keys(grid, curve_deg, tolerance_deg)
    if exact is not None and len(exact[0]) <= 2 * len(times):
        return ShowTrack(joint, *exact_keys_rounded(*exact, EXACT_BUDGET_DEG), "linear", True, len(key_times))
    return ShowTrack(joint, times, degrees, interp, False, len(key_times))


def _exact_keys(grid, curve_deg, key_times, kind):
    """The clip's keys (times, degrees) as step / linear keys when they follow the curve exactly, else None.

    Half of EXACT_TOLERANCE_DEG goes to the keys' fit, half to dropping the keys that change nothing.
    """
    budget = 0.5 * EXACT_TOLERANCE_DEG
    values = curve_deg[np.searchsorted(grid, key_times)]  # the grid holds every key time exactly
    if kind == "STEP":
        approx = values[np.clip(np.searchsorted(key_times, grid, side="right") - 1, 0, None)]
    else:
        approx = np.interp(grid, key_times, values)
    if np.max(np.abs(approx - curve_deg)) > budget:
        return None
    if kind == "STEP":
        keep = np.r_[True, np.diff(values) != 0]  # a repeated value: the same quaternion, bit for bit
        keep[-1] = True  # the last key marks where the clip ends
        keep = np.flatnonzero(keep)
    else:
        keep = thin(key_times, values, budget)
    times, values = key_times[keep], values[keep]
    if grid[-1] > times[-1]:  # hold to the clip's end, so the show lasts as long as the clip
        times, values = np.append(times, grid[-1]), np.append(values, values[-1])
    return times, values
