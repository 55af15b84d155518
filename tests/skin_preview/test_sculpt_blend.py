"""A sculpt part's own ``blend_m``: it melts into the parts before it over its own radius, not the shell's."""

from __future__ import annotations

import math

import numpy as np

from kinematics import load_rig
from kinematics.rig import ShellPart
from skin_preview.sculpt import sculpt

from .test_preview_cli import ARM3


def waist(blend_m=None) -> float:
    """The radius of two 3 cm spheres 5 cm apart on arm3's base (its axis is world z) at their midplane."""
    rig = load_rig(ARM3)
    parts = (ShellPart(bone="base", shape="sphere", radius_m=0.03),
             ShellPart(bone="base", shape="sphere", radius_m=0.03, offset_m=(0.05, 0.0, 0.0), blend_m=blend_m))
    v, *_ = sculpt(rig, parts, blend_m=0.02, cell_m=0.002)
    mid = np.abs(v[:, 2] - 0.025) < 0.0015
    return float(np.median(np.hypot(v[mid, 0], v[mid, 1])))


def test_a_crisp_part_keeps_the_crease_a_soft_blend_fills():
    sharp = math.sqrt(0.03**2 - 0.025**2)  # the plain union's crease, hand-worked: 16.6 mm
    crisp, soft = waist(blend_m=0.001), waist()
    assert abs(crisp - sharp) < 0.002  # within a cell of the sharp crease
    assert soft > sharp + 0.005  # k = 2 cm fills the crease by more than 5 mm


def test_a_sculpt_kept_in_the_process_is_keyed_by_what_it_is_made_of_and_handed_out_as_copies():
    """The same rig and parts mesh once and come back equal but not shared; a part moved is meshed anew."""
    rig = load_rig(ARM3)
    parts = (ShellPart(bone="base", shape="sphere", radius_m=0.03),)
    first = sculpt(rig, parts, blend_m=0.01, cell_m=0.004)
    first[0][:] = 0.0  # a caller scribbling on its vertices ...
    again = sculpt(rig, parts, blend_m=0.01, cell_m=0.004)
    assert np.abs(again[0]).max() > 0.02  # ... does not reach the next caller
    moved = sculpt(rig, (ShellPart(bone="base", shape="sphere", radius_m=0.03, offset_m=(0.01, 0.0, 0.0)),),
                   blend_m=0.01, cell_m=0.004)
    assert np.allclose(moved[0].mean(axis=0) - again[0].mean(axis=0), rig.rest()[0, :3, 0] * 0.01, atol=1e-3)
