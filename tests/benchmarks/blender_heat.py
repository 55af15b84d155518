"""Blender's automatic weights (bone heat) on a shell: run with the bpy venv's python.

    .bench/bpy-venv/bin/python tests/benchmarks/blender_heat.py DATA_DIR [--scale S]

Reads from DATA_DIR (written by bench_heat_blender.py): ``vertices.npy (V, 3)`` metres, ``faces.npy (F, 3)``
triangles, ``heads.npy (B, 3)`` and ``tails.npy (B, 3)`` (the rest bones, world = armature space; a bone of
zero length comes with a tail 0.1 mm along its tangent, as Blender deletes bones of no length), and
``parents.npy (B,)`` int64 (-1 for a root). Builds the mesh and the armature (connected as ours: each bone
parented, not connected, so heads stay where ours are), selects the mesh, makes the armature active and runs
``bpy.ops.object.parent_set(type='ARMATURE_AUTO')``: Blender's "With Automatic Weights", Baran & Popovic's bone
heat. Writes ``blender_weights.npy (V, B)`` float32, the vertex groups' weights as Blender leaves them (not
renormalised: Blender drops weights under 0.025 and fades those under 0.05), and prints one JSON line with the
seconds parent_set took and Blender's version.

``--scale S`` builds everything S times larger (the weights do not depend on the units; Blender's heat has a
1e-4 distance floor and ray epsilons in Blender units that a metre-scale puppet head can come near).
This script uses no project code: bpy pins numpy < 2.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import bpy
import numpy as np
from blender_scene import shell_and_armature  # beside this script


def build(data: Path, scale: float):
    vertices = np.load(data / "vertices.npy") * scale
    faces = np.load(data / "faces.npy")
    heads, tails = np.load(data / "heads.npy") * scale, np.load(data / "tails.npy") * scale
    parents = np.load(data / "parents.npy")
    shell, rig, names = shell_and_armature(vertices, faces, heads, tails, parents)
    return shell, rig, names, len(vertices)


def auto_weights(shell, rig) -> float:
    """Parent the shell to the rig with automatic weights; the seconds it took."""
    bpy.ops.object.select_all(action="DESELECT")
    shell.select_set(True)
    rig.select_set(True)
    bpy.context.view_layer.objects.active = rig
    start = time.perf_counter()
    bpy.ops.object.parent_set(type="ARMATURE_AUTO")
    return time.perf_counter() - start


def read_weights(shell, names, V: int) -> np.ndarray:
    column = {shell.vertex_groups[name].index: j for j, name in enumerate(names) if name in shell.vertex_groups}
    W = np.zeros((V, len(names)), dtype=np.float32)
    for v in shell.data.vertices:
        for g in v.groups:
            if g.group in column:
                W[v.index, column[g.group]] = g.weight
    return W


def main(argv: list[str]) -> int:
    data = Path(argv[0])
    scale = float(argv[argv.index("--scale") + 1]) if "--scale" in argv else 1.0
    shell, rig, names, V = build(data, scale)
    seconds = auto_weights(shell, rig)
    W = read_weights(shell, names, V)
    np.save(data / "blender_weights.npy", W)
    print(json.dumps({"V": V, "heat_s": seconds, "scale": scale, "version": bpy.app.version_string,
                      "unweighted": int((W.sum(axis=1) == 0).sum())}))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
