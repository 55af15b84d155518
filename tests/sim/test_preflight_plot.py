"""The preflight plot's layout: time labels under every column, torque in the legend, no noise at full height."""

import numpy as np

from controller.show import load_show
from sim.preflight import MIN_ANGLE_SPAN_DEG, PreflightResult, angle_limits, preflight_figure

from ..kinematics.rigs import CONFIGS


def _result(still: int):
    """A made-up preflight of glance.yaml on the head rig: every joint swings 30 deg, except joint ``still``,
    whose goal moves by 0.01 deg and whose simulated angle jitters by 0.005 deg about it."""
    show = load_show(CONFIGS / "shows" / "glance.yaml")
    J = show.rig.n_joints
    times = np.linspace(0.0, 2.0, 201)
    goals = np.radians(30.0) * np.sin(np.pi * times)[:, None] * np.ones(J)
    goals[:, still] = np.radians(10.0 + 0.01 * times)
    present = goals.copy()
    present[:, still] += np.radians(0.005) * np.random.default_rng(1).standard_normal(len(times))
    torque = np.zeros_like(goals)
    return PreflightResult(show, times, goals, present, torque, joints=[], collisions=[])


def test_every_column_has_time_labels_and_the_torque_line_is_in_the_legend():
    import matplotlib.pyplot as plt

    result = _result(still=2)
    fig = preflight_figure(result)
    try:
        fig.canvas.draw()
        joint_axes = [ax for ax in fig.axes if ax.get_ylabel().endswith("deg")]
        assert len(joint_axes) == result.show.rig.n_joints > 3  # two columns
        columns = {round(ax.get_position().x0, 3): [] for ax in joint_axes}
        for ax in joint_axes:
            columns[round(ax.get_position().x0, 3)].append(ax)
        assert len(columns) == 2
        for axes in columns.values():
            lowest = min(axes, key=lambda ax: ax.get_position().y0)
            labels = [t.get_text() for t in lowest.get_xticklabels() if t.get_visible() and t.get_text()]
            assert labels and lowest.get_xlabel() == "show time s"
        legend = [t.get_text() for t in joint_axes[0].get_legend().get_texts()]
        assert any("torque" in text for text in legend) and "goal" in legend and "simulated" in legend
        still = next(ax for ax in joint_axes if ax.get_ylabel().startswith(result.show.rig.joints[2].name))
        lo, hi = still.get_ylim()
        assert hi - lo >= MIN_ANGLE_SPAN_DEG - 1e-9 and lo < 10.0 < hi
    finally:
        plt.close(fig)


def test_angle_limits_keep_a_real_swing_and_widen_a_still_joint():
    lo, hi = angle_limits(np.array([0.0, 90.0]))
    assert lo < 0.0 and hi > 90.0 and hi - lo < 100.0
    lo, hi = angle_limits(np.array([5.0, 5.001]))
    np.testing.assert_allclose([lo, hi], [5.0005 - MIN_ANGLE_SPAN_DEG / 2, 5.0005 + MIN_ANGLE_SPAN_DEG / 2])
