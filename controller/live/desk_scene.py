"""The desk's 3-D studio: the preview's lights, backdrop and floor (skin_preview.studio) in viser, and a camera
that frames the puppet as the preview does (skin_preview.camera), left of the control panel."""

from __future__ import annotations

import math

import numpy as np

#: The share of the page's width the 3-D view has beside the control panel, roughly: the puppet is framed in it.
DESK_VIEW_WIDTH = 0.7
#: viser's lights are three.js physical lights: these turn MuJoCo's diffuse levels into the same look.
AMBIENT_GAIN, LIGHT_GAIN = 2.0, 3.0


def _rgb(c) -> tuple[int, int, int]:
    return tuple(int(round(255 * x)) for x in c)


def add_studio(scene, rig, points: np.ndarray) -> None:
    """The preview's key, fill and rim lights, ambient and gradient backdrop, and a floor grid under the lowest of
    ``points (N, 3)`` (the puppet's reach, metres), into a viser scene."""
    from skin_preview import studio
    from skin_preview.render import puppet_forward

    scene.configure_default_lights(enabled=False)
    scene.configure_environment_map(None)
    scene.add_light_ambient("/studio/ambient", intensity=AMBIENT_GAIN * studio.AMBIENT)
    forward = puppet_forward(rig)
    for name, (az, el, diffuse, _, casts) in studio.LIGHTS.items():
        toward = studio.light_direction(forward, az, el)  # a directional light shines from its position to 0
        scene.add_light_directional(f"/studio/{name}", intensity=LIGHT_GAIN * diffuse, cast_shadow=casts,
                                    position=tuple(float(c) for c in 5.0 * toward))
    ramp = np.linspace(0.0, 1.0, 64)[:, None, None]
    top, bottom = np.array(studio.BACKGROUND_TOP_RGB), np.array(studio.BACKGROUND_BOTTOM_RGB)
    backdrop = np.broadcast_to((255 * ((1 - ramp) * top + ramp * bottom)).astype(np.uint8), (64, 4, 3))
    scene.set_background_image(np.ascontiguousarray(backdrop), format="png")
    lo, hi = points.min(axis=0), points.max(axis=0)
    size = float(np.linalg.norm(hi - lo)) or 1.0
    cell = 10.0 ** math.floor(math.log10(size / 4.0))  # round cells, as the preview's floor
    centre = 0.5 * (lo + hi)
    scene.add_grid("/studio/floor", width=8 * size, height=8 * size, cell_size=cell, section_size=10 * cell,
                   plane_color=_rgb(studio.FLOOR_RGB), plane_opacity=1.0, cell_color=_rgb(studio.FLOOR_LINE_RGB),
                   section_color=_rgb(0.85 * np.array(studio.FLOOR_LINE_RGB)), shadow_opacity=0.3,
                   position=(float(centre[0]), float(centre[1]), float(lo[2]) - 1e-4))


def frame_cameras(server, rig, points: np.ndarray) -> None:
    """Point the initial camera and every open page's camera at ``points (N, 3)`` from the preview's three-quarter
    view, the puppet ~70 % of the 3-D view's height."""
    from skin_preview.camera import View, look_at_points
    from skin_preview.render import puppet_forward

    cameras = [server.initial_camera] + [client.camera for client in server.get_clients().values()]
    for camera in cameras:
        aspect = getattr(camera, "aspect", None) or 16 / 9
        fov = getattr(camera, "fov", None)
        view = View(fovy_deg=math.degrees(fov)) if fov and 5.0 <= math.degrees(fov) <= 120.0 else View()
        pose = look_at_points(points, puppet_forward(rig), DESK_VIEW_WIDTH * aspect, view)
        camera.look_at = tuple(float(c) for c in pose.target)
        camera.position = tuple(float(c) for c in pose.pos)
