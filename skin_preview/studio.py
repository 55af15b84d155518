"""The preview's studio: a floor, a key, a fill and a rim light, a soft shadow and a gradient backdrop.

Shared by the offscreen preview (:mod:`skin_preview.render`, MuJoCo lights in the ``MjSpec``) and the
desk's 3-D view (``controller.live.desk_scene``, viser lights), so a puppet looks the same in both.

Lights are placed round the puppet (:data:`LIGHTS`: azimuth from its front toward its right, elevation
up from the horizontal, as :data:`skin_preview.camera.CAMERA_PRESETS`), not round the camera, so a
side view shows the rim light's edge where a front view shows the key's modelling.

Costs (MuJoCo's classic renderer on llvmpipe, a CPU): the backdrop is MuJoCo's gradient skybox and the
three directional lights a few multiplies per vertex; the key's soft shadow is drawn in numpy into a
floor texture (:mod:`skin_preview.shadow`, re-uploaded each frame), not by MuJoCo's shadow mapping,
which draws the scene twice more (about 2x the frame time). The README's preview section has the
measured frame times.
"""

from __future__ import annotations

import math

import numpy as np

from skin_preview.shadow import FloorShadow

__all__ = ["BACKGROUND_BOTTOM_RGB", "BACKGROUND_TOP_RGB", "FLOOR_RGB", "LIGHTS", "SHELL_RGB", "add_studio",
           "light_direction"]

#: Foam latex, unpainted.
SHELL_RGB = (0.88, 0.62, 0.46)
#: A neutral grey backdrop, lighter near the floor as a studio cove.
BACKGROUND_TOP_RGB = (0.30, 0.32, 0.35)
BACKGROUND_BOTTOM_RGB = (0.72, 0.73, 0.75)
FLOOR_RGB = (0.62, 0.63, 0.65)
FLOOR_LINE_RGB = (0.58, 0.59, 0.61)  # the desk's grid lines
#: name: (azimuth deg, elevation deg, diffuse, specular, casts the shadow).
LIGHTS = {
    "key": (-60.0, 50.0, 0.62, 0.08, True),
    "fill": (45.0, 15.0, 0.28, 0.0, False),
    "rim": (170.0, 35.0, 0.45, 0.10, False),
}
AMBIENT = 0.22
#: How far out (x the puppet's size) the lights stand (directional lights: only for MuJoCo's bookkeeping).
KEY_DISTANCE = 2.5
#: The shadow's blur (x the show's size: 1.5 cm on arm3, 3 cm on the hero), and how far above the floor its
#: plane lies (x the size; clear of the floor in the depth buffer, far below a pixel).
SHADOW_SOFTNESS = 0.015
SHADOW_LIFT = 1e-3

WORLD_UP = np.array([0.0, 0.0, 1.0])


def light_direction(forward: np.ndarray, azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit vector (3,) from the puppet toward a light at that azimuth / elevation round its ``forward``."""
    fwd = np.asarray(forward, dtype=np.float64) - (np.asarray(forward) @ WORLD_UP) * WORLD_UP
    fwd = fwd / np.linalg.norm(fwd) if np.linalg.norm(fwd) > 1e-6 else np.array([1.0, 0.0, 0.0])
    az, el = math.radians(azimuth_deg), math.radians(elevation_deg)
    horizontal = math.cos(az) * fwd + math.sin(az) * np.cross(WORLD_UP, fwd)
    return math.cos(el) * horizontal + math.sin(el) * WORLD_UP


def add_studio(spec, points: np.ndarray, forward: np.ndarray, shadows: bool, mujoco,
               texel_m: float = 0.01, n_vertices: int = 0) -> FloorShadow | None:
    """Floor, lights and backdrop of a preview into ``spec`` around ``points (N, 3)`` (the framed show).

    Returns the key light's :class:`~skin_preview.shadow.FloorShadow` (its texture is the ``"shadow"``
    texture on the ``"shadow"`` plane, to be redrawn each frame), or None without ``shadows``.
    ``texel_m``: the shadow texture's texel, about the shell's vertex spacing; ``n_vertices``: the shell's.
    """
    lo, hi = points.min(axis=0), points.max(axis=0)
    centre, size = 0.5 * (lo + hi), float(np.linalg.norm(hi - lo)) or 1.0
    vis = spec.visual
    vis.headlight.ambient = [AMBIENT] * 3
    vis.headlight.diffuse = [0.0] * 3
    vis.headlight.specular = [0.0] * 3
    spec.add_texture(name="backdrop", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
                     builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT, rgb1=list(BACKGROUND_TOP_RGB),
                     rgb2=list(BACKGROUND_BOTTOM_RGB), width=64, height=64)
    # The floor goes through the same texture path as the shadow's plane, so the two are one colour.
    spec.add_texture(name="floor", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
                     rgb1=list(FLOOR_RGB), rgb2=list(FLOOR_RGB), width=8, height=8)
    spec.add_material(name="floor", textures=["", "floor"], reflectance=0.0, specular=0.0, shininess=0.0)
    spec.worldbody.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[4 * size, 4 * size, size],
                            pos=[centre[0], centre[1], lo[2]], material="floor", contype=0, conaffinity=0)
    world = spec.worldbody
    for name, (az, el, diffuse, specular, _) in LIGHTS.items():
        toward = light_direction(forward, az, el)
        world.add_light(name=name, type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
                        pos=centre + KEY_DISTANCE * size * toward, dir=-toward, diffuse=[diffuse] * 3,
                        specular=[specular] * 3, castshadow=False)
    if not shadows:
        return None
    az, el, *_ = LIGHTS["key"]
    shadow = FloorShadow(points, light_direction(forward, az, el), float(lo[2]), FLOOR_RGB, texel_m,
                         SHADOW_SOFTNESS * size, n_vertices)
    spec.add_texture(name="shadow", type=mujoco.mjtTexture.mjTEXTURE_2D, builtin=mujoco.mjtBuiltin.mjBUILTIN_FLAT,
                     rgb1=list(FLOOR_RGB), rgb2=list(FLOOR_RGB), width=shadow.cols, height=shadow.rows)
    spec.add_material(name="shadow", textures=["", "shadow"], texrepeat=[1.0, 1.0], texuniform=False,
                      reflectance=0.0, specular=0.0, shininess=0.0)
    spec.worldbody.add_geom(name="shadow", type=mujoco.mjtGeom.mjGEOM_PLANE,
                            size=[*shadow.half, size], pos=[*shadow.centre, lo[2] + SHADOW_LIFT * size],
                            material="shadow", contype=0, conaffinity=0)
    return shadow
