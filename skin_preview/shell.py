"""A rig's skinned shell: its rest-pose mesh and skin weights, ready for :func:`skin_preview.skin`.

Data form
---------
:class:`ShellMesh` holds read-only arrays: ``vertices (V, 3)`` float64 world coordinates in the
rig's rest pose, metres; ``faces (F, 3)`` int64, counter-clockwise seen from outside;
``normals (V, 3)`` float64 unit vertex normals; ``bone_indices (V, K)`` int64 into the rig's bones
(file order) and ``bone_weights (V, K)`` float64, rows summing to 1.

Where it comes from (:func:`shell_for`), after the rig file's ``shell:`` block:

- ``mesh: <file>`` is read with :func:`skin_preview.load_mesh` (checked against the rig's size);
  ``generate: tube`` is :func:`skin_preview.tube` with the shell's ``radius_m`` (one number or per bone,
  default 2 cm) and ``taper``; ``generate: sculpt`` is :func:`skin_preview.sculpt.sculpt` of the shell's
  ``parts``; a rig with no ``shell:`` block gets a plain 2 cm tube with blend weights.
- ``weights: nearest | blend`` are computed from the rest pose (:mod:`skin_preview.weights`);
  ``weights: parts`` (a sculpt's default) are the sculpt's own: each part's share of the surface;
  ``weights: heat`` is bone heat (:mod:`skin_preview.heat`): heat diffused over the surface from the bones;
  ``weights: from-file`` reads :func:`weights_path`: ``<mesh stem>.weights.npz`` beside the mesh
  file (``shells/arm3.obj`` -> ``shells/arm3.weights.npz``), or, for a generated tube,
  ``<rig stem>.weights.npz`` beside the rig file (``rigs/arm3.yaml`` -> ``rigs/arm3.weights.npz``).
  ``puppetrig weights RIG`` writes that file by default. Its vertex count must match the mesh's.

Mesh files and weights files are read afresh on every call; a sculpt is kept by everything it is made from
(:mod:`skin_preview.sculpt`), so an edited rig is meshed again.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from kinematics import ConfigError, Rig
from kinematics.arrays import readonly

from skin_preview.meshes import load_mesh, tube
from skin_preview.sculpt import sculpt
from skin_preview.skinning import skin
from skin_preview.weights import blend_weights, load_weights, nearest_weights

#: The rig file's tube: rings crowded toward the joints, where a twist or a bend turns the skin (few rings there
#: shear into ridges under a 150 deg wrist twist); a few thousand vertices, still far under a sculpt's.
RIG_TUBE = dict(ring_segments=24, rings_per_bone=24, joint_grading=0.5)

__all__ = ["INFLUENCES", "WEIGHT_METHODS", "ShellMesh", "deform", "pose", "shell_for", "weights_path"]

#: Bone influences per vertex (K) of computed weights: four is the common GPU skinning limit
#: and more than any puppet joint needs (a vertex rarely sits near more than two bones).
INFLUENCES = 4

WEIGHT_METHODS = ("nearest", "blend", "from-file", "parts", "heat")


@dataclass(frozen=True, eq=False)
class ShellMesh:
    """A shell in its rest pose with its skin weights (shapes in the module docstring)."""

    vertices: np.ndarray
    faces: np.ndarray
    normals: np.ndarray
    bone_indices: np.ndarray
    bone_weights: np.ndarray
    cages: tuple = ()  # skin_preview.cage_part.CagePart rows: the rig's soft parts, applied by pose()

    def __post_init__(self):
        for name, dtype in (("vertices", np.float64), ("faces", np.int64), ("normals", np.float64),
                            ("bone_indices", np.int64), ("bone_weights", np.float64)):
            object.__setattr__(self, name, readonly(getattr(self, name), dtype))
        V = len(self.vertices)
        if self.vertices.shape != (V, 3) or self.normals.shape != (V, 3):
            raise ValueError(f"vertices and normals: expected shape (V, 3), got {self.vertices.shape} "
                             f"and {self.normals.shape}")
        if self.faces.ndim != 2 or self.faces.shape[1:] != (3,):
            raise ValueError(f"faces: expected shape (F, 3), got {self.faces.shape}")
        if self.bone_indices.shape != self.bone_weights.shape or self.bone_indices.shape[:1] != (V,):
            raise ValueError(f"bone_indices {self.bone_indices.shape} and bone_weights {self.bone_weights.shape}: "
                             f"expected both (V, K) with V = {V}")

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)


def weights_path(rig: Rig) -> Path:
    """Where ``weights: from-file`` looks: beside the mesh, or beside the rig file for a tube."""
    shell = rig.shell
    if shell is not None and shell.mesh is not None:
        return Path(shell.mesh).with_suffix(".weights.npz")
    return Path(rig.path).with_suffix(".weights.npz")


def _mesh(rig: Rig):
    """(vertices, faces, normals, parts weights or None) of the rig's shell."""
    shell = rig.shell
    if shell is None:
        return (*tube(rig), None)
    if shell.generate == "sculpt":
        v, f, n, idx, w = sculpt(rig, shell.parts, shell.blend_m, shell.cell_m)
        return v, f, n, (idx, w)
    if shell.mesh is None:
        return (*tube(rig, radius=shell.radius_m, taper=shell.taper, bone_radius=dict(shell.radius_by_bone),
                      **RIG_TUBE), None)
    try:
        return (*load_mesh(shell.mesh, rig=rig), None)
    except (FileNotFoundError, ValueError) as exc:
        raise ConfigError([f"{Path(rig.path).name}: shell.mesh: {exc}"]) from None


def shell_for(rig: Rig, method_weights: str | None = None) -> ShellMesh:
    """The rig's shell mesh and skin weights in the rest pose.

    Parameters
    ----------
    rig : kinematics.Rig
    method_weights : {"nearest", "blend", "from-file", "parts", "heat"}, optional
        Overrides the rig file's ``shell.weights`` (default: the rig's, or ``"blend"`` for a rig
        without a ``shell:`` block).

    Returns
    -------
    ShellMesh
        With K = :data:`INFLUENCES` for computed weights, the file's K for ``from-file``.

    Raises
    ------
    ConfigError
        One line naming the file and the fix: a mesh that cannot be read or is in other units,
        a missing or mismatched weights file.
    ValueError
        On an unknown ``method_weights``.
    """
    if method_weights is None:
        method_weights = rig.shell.weights if rig.shell is not None else "blend"
    if method_weights not in WEIGHT_METHODS:
        raise ValueError(f"method_weights: expected one of {', '.join(WEIGHT_METHODS)}, got {method_weights!r}")
    vertices, faces, normals, own = _mesh(rig)
    if len(vertices) == 0:
        raise ConfigError([f"{Path(rig.path).name}: shell: the shell has no vertices "
                           "(a rig of zero-length bones only); add bone lengths or a shell mesh"])
    if method_weights == "nearest":
        idx, w = nearest_weights(vertices, rig, k=INFLUENCES)
    elif method_weights == "blend":
        idx, w = blend_weights(vertices, rig, k=INFLUENCES)
    elif method_weights == "heat":  # bone heat: a sparse solve over the surface, ~1 s on the hero shell
        from skin_preview.heat import heat_weights

        idx, w = heat_weights(vertices, faces, rig, k=INFLUENCES)
    elif method_weights == "parts":
        if own is None:
            raise ConfigError([f"{Path(rig.path).name}: shell.weights: `parts` needs a `generate: sculpt` shell;"
                               " use nearest, blend, heat or from-file"])
        idx, w = own
    else:
        idx, w = _weights_from_file(rig, len(vertices))
    cages = ()
    if rig.cages:  # coordinates once per shell, at rest
        from skin_preview.cage_part import cage_parts

        cages = cage_parts(rig, vertices, idx, w)
    return ShellMesh(vertices, faces, normals, idx, w, cages)


def _weights_from_file(rig: Rig, n_vertices: int) -> tuple[np.ndarray, np.ndarray]:
    path = weights_path(rig)
    where = f"{Path(rig.path).name}: shell.weights: from-file"
    try:
        idx, w, _ = load_weights(path, rig=rig)
    except FileNotFoundError:
        raise ConfigError([f"{where}: {path} does not exist; write it with `puppetrig weights {rig.path}`"
                           " or set shell.weights to nearest or blend"]) from None
    except ValueError as exc:
        raise ConfigError([f"{where}: {exc}"]) from None
    if len(idx) != n_vertices:
        raise ConfigError([f"{where}: {path} has weights for {len(idx)} vertices but the shell has {n_vertices};"
                           f" recompute them with `puppetrig weights {rig.path}`"])
    return idx, w


def deform(shell: ShellMesh, rig: Rig, angles, method: str = "dqs") -> np.ndarray:
    """Deformed shell vertices for joint angles.

    angles : (J,) or (T, J) float, radians, rig joint order.
    returns : (V, 3) or (T, V, 3) float64, world coordinates, metres.
    """
    return pose(shell, rig.rest(), rig.forward(angles), method)


def pose(shell: ShellMesh, rest, posed, method: str = "dqs") -> np.ndarray:
    """The shell skinned from the rest bone matrices ``rest (B, 4, 4)`` to ``posed (B, 4, 4)`` or ``(T, B, 4, 4)``,
    with its cages (the rig's ``cages:``) carrying their parts: ``(V, 3)`` or ``(T, V, 3)`` float64."""
    skinned = skin(shell.vertices, shell.bone_indices, shell.bone_weights, rest, posed, method)
    if not shell.cages:
        return skinned
    from skin_preview.cage_part import apply_cages

    return apply_cages(shell.cages, skinned, rest, posed)
