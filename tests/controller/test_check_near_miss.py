"""`check --sim`'s near misses: a preflight figure within 10 % of its threshold, not over it."""

from types import SimpleNamespace

from controller.cli.check import near_misses
from kinematics import load_rig

from ..kinematics.rigs import CONFIGS

ARM3 = load_rig(CONFIGS / "rigs" / "arm3.yaml")  # the default thresholds: 10 deg, 90 %, 0.1 s, 0.5 deg


def joint(name, error=0.0, torque=0.0, saturated=0.0, past=0.0):
    return SimpleNamespace(joint=name, peak_error_deg=error, peak_error_t=1.25, torque_fraction=torque,
                           saturated_s=saturated, past_range_deg=past)


def result(*joints):
    return SimpleNamespace(show=SimpleNamespace(rig=ARM3), joints=list(joints))


def test_figures_within_ten_percent_of_a_threshold_are_near_misses():
    lim = ARM3.preflight
    assert (lim.max_tracking_error_deg, lim.max_torque_fraction, lim.max_saturated_s, lim.range_margin_deg) == (
        10.0, 0.9, 0.1, 0.5)
    lines = near_misses(result(joint("shoulder", error=9.0, torque=0.80), joint("elbow", torque=0.85, past=0.45),
                               joint("wrist", error=8.99, saturated=0.1, past=0.0)))
    assert lines == [
        "shoulder: lags its goal by 9.00 deg at t=1.25 s, within 10 % of its limit 10 deg: a near miss",
        "elbow: needs 85.0% of its stall torque, within 10 % of its limit 90%: a near miss",
        "elbow: swings 0.45 deg past its range end, within 10 % of its limit 0.5 deg: a near miss",
        "wrist: is at its torque limit for 0.10 s, within 10 % of its limit 0.1 s: a near miss"]


def test_a_figure_over_its_threshold_is_a_failure_not_a_near_miss():
    assert near_misses(result(joint("shoulder", error=10.5, torque=0.95, saturated=0.2, past=0.6))) == []
