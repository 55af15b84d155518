"""A show as the commands load it: its keyed tracks checked, then the tracks it makes from its sound.

`controller.show.load_show` checks a show's ``tracks: {jaw: {from_audio: {...}}}`` but cannot make them (the
core does not import `controller.audio`); the CLI, which wires the packages together, hands it the maker:
`controller.audio.jaw_show.fill_from_audio`, led by each joint's servo lag (`sim.model`'s servo, which the
audio package may not import either). Every command that plays, checks or previews a show loads it here, so a
show re-makes its jaw whenever its sound changes.
"""

from __future__ import annotations

from pathlib import Path


def servo_lag_s(joint) -> float:
    """How far a joint's servo trails a moving goal, s: the simulated position servo (`sim.model.servo_params`,
    force ``kp (goal - angle) - damping * speed``) follows a ramp ``damping / kp`` seconds behind it."""
    from sim.model import servo_params

    params = servo_params(joint.servo.model, joint.servo.gear_ratio)
    return params.damping / params.kp


def make_generated(show):
    """`show` with its ``from_audio`` tracks made (the `generate` of `load_show`)."""
    from controller.audio.jaw_show import fill_from_audio

    return fill_from_audio(show, servo_lag_s)


def load_show_for_cli(path: str | Path, rig_path=None, rig=None):
    """`controller.show.load_show` with the tracks made from the show's sound."""
    from controller.show import load_show

    return load_show(path, rig_path=rig_path, rig=rig, generate=make_generated)
