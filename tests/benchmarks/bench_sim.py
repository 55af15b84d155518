"""The MuJoCo puppet: what building the hero's model costs (with and without its shell skin), how much
faster than real time the hero plays the bow on the sim backend in --fast mode, what mj_step alone
allows, and what one emulator step costs the mock backend's servos (MuJoCo against the plain profile)."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from controller.dynamixel.tables import Item
from controller.clock import SimulatedClock
from controller.player import Player
from controller.dynamixel.servo_map import ServoMap
from controller.show import load_show
from sim.backend import SimBackend
from sim.model import build_model, ensure_headless_gl
from skin_preview.shell import shell_for
from sim.mujoco_motion import MujocoMotion
from sim.servo_emulator import bank_from_models

from .timing import fmt, median_seconds

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
BOW = CONFIGS / "shows" / "bow.yaml"
PLAYS = 3              # --fast plays of the bow, median
MJ_STEPS = 5000        # 10 s of physics at 2 ms
EMULATOR_STEP_S = 1e-3  # the virtual bus's motion step
EMULATOR_STEPS = 1000


def run() -> list[tuple[str, str]]:
    show = load_show(BOW)
    rig = show.rig
    shell = shell_for(rig)
    with_shell = median_seconds(lambda: build_model(rig, shell), repeat=7, warmup=1)
    without = median_seconds(lambda: build_model(rig), repeat=7, warmup=1)
    rows = [(f"build_model, hero ({rig.n_bones} bones, {rig.n_joints} joints), with the shell skin", fmt(with_shell)),
            ("build_model, hero, no shell", fmt(without))]
    rows += _fast_play(show)
    rows += _mj_step(rig)
    rows += _emulator_step(rig)
    return rows


def _fast_play(show) -> list[tuple[str, str]]:
    """`puppetrig play bow --backend sim --fast`: Player on SimulatedClock, model build included; and what
    the player, stream and limiter cost a tick beyond the physics (the build and mj_step taken out, each
    measured on its own in the same run)."""
    walls, report = [], None
    for _ in range(PLAYS):
        start = time.perf_counter()
        report = Player(show, SimBackend(show.rig), clock=SimulatedClock()).run()
        walls.append(time.perf_counter() - start)
    wall = float(np.median(walls))
    build = median_seconds(lambda: SimBackend(show.rig).open(), repeat=PLAYS, warmup=1)
    backend = SimBackend(show.rig)
    backend.open()
    backend.data.ctrl[:] = 0.5 * (show.rig.lower + show.rig.upper)  # moving and loaded, as in _mj_step
    ensure_headless_gl()
    import mujoco

    steps = median_seconds(lambda: mujoco.mj_step(backend.model, backend.data, 5), repeat=15, number=200)
    show_s = report.ticks * show.rig.dt  # the soft start and the show
    beyond = (wall - build) / report.ticks - steps
    return [(f"sim --fast, hero bow ({show_s:.2f} s, {report.ticks} ticks): wall", fmt(wall)),
            ("  real-time factor (show s / wall s)", f"{show_s / wall:.1f}x"),
            ("  per 100 Hz tick (5 physics steps, player, safety)", fmt(wall / report.ticks)),
            ("  of which the model build, once", fmt(build)),
            ("  player + stream + limiter a tick, beyond 5 mj_steps and the build", fmt(beyond))]


def _mj_step(rig) -> list[tuple[str, str]]:
    ensure_headless_gl()
    import mujoco

    model = build_model(rig)
    data = mujoco.MjData(model)
    data.ctrl[:] = 0.5 * (rig.lower + rig.upper)  # every joint moving and loaded
    t = median_seconds(lambda: mujoco.mj_step(model, data, MJ_STEPS), repeat=5, warmup=1)
    return [(f"mj_step alone, hero: {MJ_STEPS} steps of {model.opt.timestep * 1e3:g} ms", fmt(t)),
            ("  real-time factor", f"{MJ_STEPS * model.opt.timestep / t:.0f}x"),
            ("  per step", fmt(t / MJ_STEPS))]


def _emulator_step(rig) -> list[tuple[str, str]]:
    """One 1 ms step of the hero's 24 emulated servos, all chasing moving goals (written at 100 Hz)."""
    servo_map = ServoMap.from_rig(rig)
    rows = []
    for label, physics in (("ProfileMotion", False), ("MujocoMotion", True)):
        bank = bank_from_models({j.servo.id: j.servo.model.name for j in rig.joints},
                                {j.servo.id: float(j.servo.zero_ticks) for j in rig.joints})
        if physics:
            bank.motion = MujocoMotion(rig)(bank)
        servos = [bank.servo(j.servo.id) for j in rig.joints]
        for s in servos:
            s.write(Item.PROFILE_VELOCITY, 50)
            s.write(Item.PROFILE_ACCELERATION, 20)
            s.write(Item.TORQUE_ENABLE, 1)
        middle, half = 0.5 * (rig.lower + rig.upper), 0.3 * (rig.upper - rig.lower)
        start = time.perf_counter()
        for k in range(EMULATOR_STEPS):
            if k % 10 == 0:
                for s, goal in zip(servos, servo_map.to_ticks(middle + half * math.sin(k / 300.0))):
                    s.write(Item.GOAL_POSITION, int(goal))
            bank.step(EMULATOR_STEP_S)
        per_step = (time.perf_counter() - start) / EMULATOR_STEPS
        rows.append((f"emulator step ({EMULATOR_STEP_S * 1e3:g} ms), hero's {len(servos)} servos, {label}",
                     f"{fmt(per_step)} ({per_step / EMULATOR_STEP_S:.0%} of a core)"))
    return rows
