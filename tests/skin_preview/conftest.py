"""Fixtures the preview tests share: offscreen OpenGL or a skip saying why, and a show whose every frame differs."""

from __future__ import annotations

import os

import pytest
import yaml

from kinematics import load_rig
from skin_preview.shell import shell_for

from ..kinematics.rigs import CONFIGS

ARM3 = CONFIGS / "rigs" / "arm3.yaml"


@pytest.fixture(scope="module")
def gl():
    """Skip rendering tests, with the reason, where offscreen OpenGL is missing."""
    from skin_preview.render import RenderOptions, ShellRenderer

    rig = load_rig(ARM3)
    try:
        ShellRenderer(rig, shell_for(rig), RenderOptions(width=16, height=16)).close()
    except RuntimeError as exc:
        pytest.skip(f"no offscreen OpenGL (MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}): {exc}")


@pytest.fixture
def sweep(tmp_path):
    """A 0.5 s show on arm3 in which every frame differs: elbow and wrist sweep all the way."""
    show = {"name": "sweep", "rig": str(ARM3), "tracks": {
        "elbow": {"interp": "linear", "keys": [[0, 0], [0.5, 120]]},
        "wrist": {"interp": "linear", "keys": [[0, 0], [0.5, 150]]}}}
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(show))
    return path
