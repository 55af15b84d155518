"""Blender's Armature modifier on the skinning benchmark's shell: run with the bpy venv's python.

    .bench/bpy-venv/bin/python tests/benchmarks/blender_skin.py DATA_DIR [--repeat N]

Reads from DATA_DIR (written by bench_skinning.py): ``vertices.npy (V, 3)``, ``faces.npy (F, 4)``
quads, ``bone_indices.npy (V, K)``, ``bone_weights.npy (V, K)``, ``heads.npy (B, 3)``,
``tails.npy (B, 3)`` (the rest bones, armature space, metres) and ``skinning.npy (B, 4, 4)``
(``S_j = M~_j M_j^-1``, the pose to show). Builds the mesh, an armature of B unparented bones
and an Armature modifier (vertex groups only, no envelopes), poses the bones, and for
``use_deform_preserve_volume`` False (LBS) and True (DQS) times one evaluation: re-tag the
pose, ``depsgraph.update()``, read the evaluated mesh's ``position`` attribute (float32). Writes
``blender_lbs.npy`` / ``blender_dqs.npy`` (V, 3) float32 and prints one JSON line of medians.

Blender's conventions: a bone's rest matrix ``L_j = bone.matrix_local`` (armature space) has
its y axis along the bone, and the Armature modifier moves a vertex by
``pose_bone.matrix @ L_j^-1``. For an unparented bone ``pose_bone.matrix = L_j @ matrix_basis``,
so the pose that gives our skinning transform ``S_j`` is ``matrix_basis = L_j^-1 S_j L_j``
(objects at the origin, unscaled). This script uses no project code: bpy pins numpy < 2.
"""

from __future__ import annotations

import json
import statistics
import sys
import time
from pathlib import Path

import bpy
import numpy as np
from blender_scene import shell_and_armature  # beside this script
from mathutils import Matrix


def build(data: Path):
    vertices = np.load(data / "vertices.npy")
    faces = np.load(data / "faces.npy")
    idx = np.load(data / "bone_indices.npy")
    w = np.load(data / "bone_weights.npy")
    heads, tails = np.load(data / "heads.npy"), np.load(data / "tails.npy")
    S = np.load(data / "skinning.npy")
    shell, rig, names = shell_and_armature(vertices, faces, heads, tails)

    # Vertex groups, added per (bone, weight) value: one call for all vertices that share it.
    for j, name in enumerate(names):
        group = shell.vertex_groups.new(name=name)
        rows, cols = np.nonzero(idx == j)
        weights = w[rows, cols]
        for value in np.unique(weights):
            group.add(rows[weights == value].tolist(), float(value), "REPLACE")

    modifier = shell.modifiers.new("Armature", "ARMATURE")
    modifier.object = rig
    modifier.use_vertex_groups = True
    modifier.use_bone_envelopes = False

    basis = []
    for j, name in enumerate(names):
        L = np.array(rig.data.bones[name].matrix_local)
        B = np.linalg.inv(L) @ S[j] @ L
        basis.append(Matrix(B.tolist()))
        rig.pose.bones[name].matrix_basis = basis[-1]
    return shell, rig, modifier, names, basis, len(vertices)


def main(argv: list[str]) -> int:
    data = Path(argv[0])
    repeat = int(argv[argv.index("--repeat") + 1]) if "--repeat" in argv else 15
    t0 = time.perf_counter()
    shell, rig, modifier, names, basis, V = build(data)
    setup_s = time.perf_counter() - t0
    depsgraph = bpy.context.evaluated_depsgraph_get()
    buf = np.empty(V * 3, dtype=np.float32)
    first = rig.pose.bones[names[0]]

    def evaluate():
        first.matrix_basis = basis[0]  # re-tags the pose: the modifier runs again
        depsgraph.update()
        read(buf)

    def read(out):
        # The position attribute reads as one float32 block; mesh.vertices' "co" goes vertex by
        # vertex (~6 ms at 100k vertices, more than the modifier itself).
        shell.evaluated_get(depsgraph).data.attributes["position"].data.foreach_get("vector", out)

    result = {"V": V, "setup_s": setup_s, "version": bpy.app.version_string}
    for label, preserve in (("lbs", False), ("dqs", True)):
        modifier.use_deform_preserve_volume = preserve
        evaluate()
        evaluate()
        np.save(data / f"blender_{label}.npy", buf.reshape(V, 3).copy())
        samples = []
        for _ in range(repeat):
            start = time.perf_counter()
            evaluate()
            samples.append(time.perf_counter() - start)
        result[f"{label}_s"] = statistics.median(samples)
        result[f"{label}_best_s"] = min(samples)
        # The same evaluation without re-tagging: what a depsgraph update and read cost alone.
        samples = []
        for _ in range(repeat):
            start = time.perf_counter()
            depsgraph.update()
            read(buf)
            samples.append(time.perf_counter() - start)
        result[f"{label}_read_only_s"] = statistics.median(samples)
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
