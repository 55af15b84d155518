"""A shell mesh and an armature of bones built in Blender (bpy), for the Blender-side benchmark scripts.

Imported by blender_skin.py and blender_heat.py, which run in the bpy venv (``.bench/bpy-venv``) as scripts:
no project imports (bpy pins numpy < 2).
"""

from __future__ import annotations

import bpy
import numpy as np


def shell_and_armature(vertices, faces, heads, tails, parents=None):
    """A fresh scene with the mesh ``vertices (V, 3)``, ``faces (F, n)`` (triangles or quads) and an armature
    of bones ``heads``/``tails (B, 3)`` (armature space, roll 0, ``parents (B,)`` -1 for none; unparented when
    None). Returns (shell object, armature object, bone names)."""
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene

    mesh = bpy.data.meshes.new("shell")
    mesh.vertices.add(len(vertices))
    mesh.vertices.foreach_set("co", vertices.astype(np.float32).ravel())
    mesh.loops.add(faces.size)
    mesh.loops.foreach_set("vertex_index", faces.astype(np.int32).ravel())
    mesh.polygons.add(len(faces))
    mesh.polygons.foreach_set("loop_start", np.arange(len(faces), dtype=np.int32) * faces.shape[1])
    mesh.update()
    shell = bpy.data.objects.new("shell", mesh)
    scene.collection.objects.link(shell)

    armature = bpy.data.armatures.new("rig")
    rig = bpy.data.objects.new("rig", armature)
    scene.collection.objects.link(rig)
    bpy.context.view_layer.objects.active = rig
    bpy.ops.object.mode_set(mode="EDIT")
    names = [f"b{j:03d}" for j in range(len(heads))]
    bones = []
    for name, head, tail in zip(names, heads, tails):
        eb = armature.edit_bones.new(name)
        eb.head, eb.tail, eb.roll = head.tolist(), tail.tolist(), 0.0
        bones.append(eb)
    for eb, parent in zip(bones, [] if parents is None else parents):
        if parent >= 0:
            eb.parent, eb.use_connect = bones[parent], False
    bpy.ops.object.mode_set(mode="OBJECT")
    return shell, rig, names
