"""The desk's 3-D studio (controller.live.desk_scene): the preview's lights and floor in viser, and a camera that
frames the puppet, checked on a recording stand-in for viser's scene and server."""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np

from controller.live.desk_scene import add_studio, frame_cameras
from kinematics import load_rig
from skin_preview import studio

from ..kinematics.rigs import CONFIGS


class Recorder:
    """Any method call is recorded as (name, args, kwargs)."""

    def __init__(self):
        self.calls = []

    def __getattr__(self, name):
        return lambda *args, **kwargs: self.calls.append((name, args, kwargs))

    def named(self, name):
        return [c for c in self.calls if c[0] == name]


def test_studio_has_the_previews_lights_and_a_floor_under_the_lowest_point():
    rig = load_rig(CONFIGS / "rigs" / "arm3.yaml")
    points = np.array([[0.0, 0.0, -0.04], [0.3, 0.1, 0.5]])
    scene = Recorder()
    add_studio(scene, rig, points)
    lights = scene.named("add_light_directional")
    assert [c[1][0] for c in lights] == [f"/studio/{n}" for n in studio.LIGHTS]
    assert [c[2]["cast_shadow"] for c in lights] == [casts for *_, casts in studio.LIGHTS.values()]
    key = np.array(lights[0][2]["position"])
    assert key[2] > 0 and key @ rig.rest()[0, :3, 1] > 0  # above, on the puppet's front side
    assert scene.named("configure_default_lights")[0][2] == {"enabled": False}
    (grid,) = scene.named("add_grid")
    assert grid[2]["position"][2] < -0.04 < grid[2]["position"][2] + 1e-3  # on the floor under the puppet
    assert grid[2]["width"] > 2 * np.linalg.norm(points[1] - points[0])
    (backdrop,) = scene.named("set_background_image")
    image = backdrop[1][0]
    assert image[0].mean() < image[-1].mean() and image.min() > 60  # a grey gradient, lighter toward the floor


def test_frame_cameras_points_every_page_at_the_puppet():
    rig = load_rig(CONFIGS / "rigs" / "arm3.yaml")
    points = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 0.5], [0.3, 0.1, 0.25]])
    pages = [SimpleNamespace(camera=SimpleNamespace(aspect=16 / 9, fov=math.radians(50))) for _ in range(2)]
    server = SimpleNamespace(initial_camera=SimpleNamespace(), get_clients=lambda: dict(enumerate(pages)))
    frame_cameras(server, rig, points)
    for camera in [server.initial_camera] + [p.camera for p in pages]:
        target, position = np.array(camera.look_at), np.array(camera.position)
        assert np.all(target >= points.min(axis=0) - 1e-9) and np.all(target <= points.max(axis=0) + 1e-9)
        toward = (position - target) / np.linalg.norm(position - target)
        assert toward[2] > 0.1 and toward @ rig.rest()[0, :3, 1] > 0.5  # in front, slightly above
        assert np.linalg.norm(position - target) > 0.5  # back far enough to see the 0.5 m puppet whole
