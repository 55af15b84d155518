"""Preview render costs: one 640x480 frame of the shipped shells (MuJoCo offscreen; EGL/llvmpipe on a CPU), with
the studio's shadow and without, and the one-off cost of framing a whole show.

The renderers are interleaved frame by frame so a noisy machine slows every variant alike; medians.
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from .timing import fmt, median_seconds

SHOWS = ("wave", "bow")  # arm3 (a thin tube) and hero (the biggest shipped shell)
FRAMES = 60


def _frame_times(rig, shell, vertices, world, variants: dict) -> dict[str, float]:
    from skin_preview.render import ShellRenderer

    renderers = {name: ShellRenderer(rig, shell, options) for name, options in variants.items()}
    samples = {name: [] for name in renderers}
    try:
        for r in renderers.values():
            for _ in range(3):
                r.render(vertices, world)
        for _ in range(FRAMES):
            for name, r in renderers.items():
                start = time.perf_counter()
                r.render(vertices, world)
                samples[name].append(time.perf_counter() - start)
    finally:
        for r in renderers.values():
            r.close()
    return {name: statistics.median(s) for name, s in samples.items()}


def run() -> list[tuple[str, str]]:
    from controller.show import load_show
    from skin_preview.camera import framing_points, look_at_points
    from skin_preview.render import RenderOptions, puppet_forward
    from skin_preview.shell import deform, shell_for

    from tests.kinematics.rigs import CONFIGS

    rows = []
    for name in SHOWS:
        show = load_show(CONFIGS / "shows" / f"{name}.yaml")
        rig, shell = show.rig, shell_for(show.rig)
        angles = show.sample(np.array([0.5 * show.duration]))[0]
        vertices, world = deform(shell, rig, angles, "dqs"), rig.forward(angles)
        try:
            times = _frame_times(rig, shell, vertices, world, {
                "studio (key shadow)": RenderOptions(), "--no-shadows": RenderOptions(shadows=False)})
        except RuntimeError as exc:  # no offscreen GL here
            return [("render", f"skipped: {exc}")]
        label = f"{rig.name} ({shell.n_vertices} vertices) 640x480 frame"
        rows += [(f"{label}, {variant}: median", fmt(t)) for variant, t in times.items()]
        show_angles = show.sample(np.arange(0.0, show.duration, 0.05))
        framing = median_seconds(lambda: look_at_points(framing_points(rig, shell, show_angles), puppet_forward(rig),
                                                        4 / 3), repeat=5, warmup=1)
        rows.append((f"{rig.name}: framing the whole show ({len(show_angles)} frames), once per run", fmt(framing)))
    return rows
