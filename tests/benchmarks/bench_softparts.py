"""Soft parts: bone-heat weights of the hero shell (goal: <= 2 s), mean-value cage coordinates, skin strain."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import trimesh

from kinematics import load_rig
from skin_preview.cage import cage_deform, mean_value_coordinates
from skin_preview.green import green_coordinates
from skin_preview.heat import _solve, heat_sources, heat_weights
from skin_preview.shell import shell_for
from skin_preview.strain import (
    RestTriangles,
    principal_stretches,
    strain_by_bone,
    vertex_strain,
)

from .timing import fmt, median_seconds

CONFIGS = Path(__file__).resolve().parents[2] / "configs"


def _cpu_seconds(fn, repeat: int = 3) -> float:
    """Median process CPU time of one call: on a shared machine, what the call itself costs."""
    samples = []
    for _ in range(repeat):
        start = time.process_time()
        fn()
        samples.append(time.process_time() - start)
    return float(np.median(samples))


def _heat(rig, shell) -> list[tuple[str, str]]:
    v, f = shell.vertices, shell.faces
    heat_weights(v, f, rig)  # numba's compile of the visibility loop (cached on disk) is not the bench
    t_all = median_seconds(lambda: heat_weights(v, f, rig), repeat=5, warmup=0)
    cpu = _cpu_seconds(lambda: heat_weights(v, f, rig))
    t_src = median_seconds(lambda: heat_sources(v, f, rig), repeat=5, warmup=0)
    H, P = heat_sources(v, f, rig)
    t_solve = median_seconds(lambda: _solve(v, f, H, P), repeat=3, warmup=0)
    t_blind = median_seconds(lambda: heat_weights(v, f, rig, visibility=False), repeat=3, warmup=0)
    return [
        (f"heat weights, hero shell ({len(v)} vertices, {len(f)} triangles), goal <= 2 s",
         f"{fmt(t_all)}  (CPU {fmt(cpu)})"),
        ("  of which: heat sources with the visibility test", fmt(t_src)),
        ("  of which: Laplacian, one LU, 27 bones' solves", fmt(t_solve)),
        ("  without the visibility test (nearest bone)", fmt(t_blind)),
    ]


def _cage() -> list[tuple[str, str]]:
    cage = trimesh.creation.icosphere(subdivisions=2, radius=0.05)  # 162 vertices, 320 triangles: a lips cage
    points = np.random.default_rng(0).normal(size=(10_000, 3))
    points *= 0.045 * np.random.default_rng(1).uniform(0, 1, (10_000, 1)) ** (1 / 3) / np.linalg.norm(
        points, axis=1, keepdims=True)
    t_phi = median_seconds(lambda: mean_value_coordinates(points, cage.vertices, cage.faces), repeat=3, warmup=1)
    phi = mean_value_coordinates(points, cage.vertices, cage.faces)
    posed = cage.vertices * 1.1
    t_def = median_seconds(lambda: cage_deform(cage.vertices, posed, phi), repeat=15, warmup=2)
    t_green = median_seconds(lambda: green_coordinates(points, cage.vertices, cage.faces), repeat=3, warmup=0)
    return [
        (f"mean-value coordinates, {len(points)} points x {len(cage.faces)}-triangle cage (at rest, once)",
         fmt(t_phi)),
        ("Green coordinates, the same points and cage (at rest, once)", fmt(t_green)),
        ("cage deform, one frame (phi @ posed cage)", fmt(t_def)),
    ]


def _strain(rig, shell) -> list[tuple[str, str]]:
    from controller.show import load_show

    rest = RestTriangles.of(shell.vertices, shell.faces)
    posed = shell.vertices * [1.1, 1.0, 0.95]
    t_frame = median_seconds(lambda: vertex_strain(rest, principal_stretches(rest, posed)), repeat=9, warmup=1)
    show = load_show(CONFIGS / "shows" / "bow.yaml")
    times = np.arange(0, show.duration, 1 / 30)
    angles = show.sample(times)
    t_show = median_seconds(lambda: strain_by_bone(rig, shell, times, angles), repeat=3, warmup=1)
    return [
        (f"strain of one frame, hero shell ({len(shell.faces)} triangles, per triangle and vertex)", fmt(t_frame)),
        (f"check --strain: bow on hero, {len(times)} frames at 30 fps (DQS, per bone)", fmt(t_show)),
    ]


def _head_cages() -> list[tuple[str, str]]:
    """The head's two lip cages (head.yaml `cages:`): set up once per shell, then each frame."""
    from skin_preview.cage_part import apply_cages, cage_parts
    from skin_preview.skinning import skin
    from skin_preview.strain_paint import StrainPaint

    rig = load_rig(CONFIGS / "rigs" / "head.yaml")
    shell = shell_for(rig)
    v, idx, w = shell.vertices, shell.bone_indices, shell.bone_weights
    t_setup = median_seconds(lambda: cage_parts(rig, v, idx, w), repeat=3, warmup=1)
    angles = np.zeros(rig.n_joints)
    angles[rig.joint_index("jaw")] = np.radians(30)
    rest, posed = rig.rest(), rig.forward(angles)
    skinned = skin(v, idx, w, rest, posed, "dqs")
    t_frame = median_seconds(lambda: apply_cages(shell.cages, skinned, rest, posed), repeat=15, warmup=2)
    paint = StrainPaint(v, shell.faces, 1.3)
    t_paint = median_seconds(lambda: paint.texels(skinned), repeat=9, warmup=1)
    carried = sum(len(c.carried) for c in shell.cages)
    return [
        (f"head lip cages at rest: mask + mean-value coordinates of {carried} of {len(v)} vertices (once per shell)",
         fmt(t_setup)),
        ("head lip cages, one frame (pose the cages, phi @ cage, blend)", fmt(t_frame)),
        (f"preview --strain texture of one frame, head shell ({len(shell.faces)} triangles)", fmt(t_paint)),
    ]


def run() -> list[tuple[str, str]]:
    rig = load_rig(CONFIGS / "rigs" / "hero.yaml")
    shell = shell_for(rig, "nearest")
    return _heat(rig, shell) + _cage() + _strain(rig, shell) + _head_cages()
