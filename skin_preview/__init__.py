"""Skinned shell preview: shell meshes, skin weights, nearest / LBS / DQS skinning.

Plain numpy arrays throughout (see each module's data form). Imports stay light: trimesh is
imported only by :func:`load_mesh` when a mesh file is read.
"""

from skin_preview.compare import largest_difference_time
from skin_preview.meshes import load_mesh, tube
from skin_preview.skinning import skin
from skin_preview.weights import blend_weights, load_weights, nearest_weights, save_weights

__all__ = ["blend_weights", "largest_difference_time", "load_mesh", "load_weights", "nearest_weights", "save_weights",
           "skin", "tube"]
