"""Preflight: play a show on the MuJoCo puppet (fast) and say what the real one will do differently.

Per joint: the peak tracking error (simulated angle against the goal it is chasing), the peak
actuator torque against the servo's stall torque, the time spent at the torque limit, and how
far past a range end the joint swung; per pair of bones, any self-collision. Thresholds come
from the rig's `preflight:` block (`kinematics.rig.Preflight`).

Data form: ``times (T,)`` seconds of show time, ``goals``, ``present``, ``torque`` ``(T, J)`` in
radians and newton metres, one row per control tick as the player ran it.

A preflight stopped by SIGINT / SIGTERM (the player's stop request) has measured only part of the show:
its result says so (``stopped_by``, ``stopped_at_s``) and never passes, so a CI timeout cannot turn a
failing show green.
"""

from __future__ import annotations

import math
import signal
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from controller.clock import SimulatedClock

from controller.player import Player, PlayOptions
from controller.show import Show
from kinematics.files import atomic_path

from sim.backend import SimBackend
from sim.model import bone_radius

SATURATION_FRACTION = 0.99  # an actuator this close to its force limit counts as saturated
CONTACT_SLACK_M = 1e-4      # capsules closer than r1 + r2 - this touch (ignores grazing rounding)


class _RecordingSim(SimBackend):
    """The sim backend, remembering every state read and goal written for the report."""

    def open(self) -> None:
        super().open()
        self.states, self.goals = [], []
        self._last_goal = self.start.copy()

    def read_state(self):
        state = super().read_state()
        # Pair each reading with the goal the servo was chasing when it was taken.
        self.states.append((state.position, state.torque, self._last_goal.copy()))
        return state

    def write_goals(self, angles) -> None:
        super().write_goals(angles)
        self._last_goal = np.array(angles, dtype=float)


@dataclass
class JointPreflight:
    joint: str
    peak_error_deg: float
    peak_error_t: float
    peak_torque_nm: float
    stall_nm: float
    saturated_s: float
    past_range_deg: float  # the farthest the joint swung past a range end (0 inside)
    failures: list[str] = field(default_factory=list)

    @property
    def torque_fraction(self) -> float:
        return self.peak_torque_nm / self.stall_nm


@dataclass
class Collision:
    bone_a: str
    bone_b: str
    first_t: float
    ticks: int
    depth_m: float


@dataclass
class PreflightResult:
    show: Show
    times: np.ndarray
    goals: np.ndarray
    present: np.ndarray
    torque: np.ndarray
    joints: list[JointPreflight]
    collisions: list[Collision]
    stopped_by: int | None = None  # the signal that stopped the run part way (None: it ran to the show's end)
    stopped_at_s: float = 0.0      # show time of the last tick measured when stopped

    @property
    def failures(self) -> list[str]:
        out = [f for j in self.joints for f in j.failures]
        if self.show.rig.preflight.self_collisions == "fail":
            out += [_collision_line(c) for c in self.collisions]
        return out

    @property
    def passed(self) -> bool:
        """Every threshold held over the whole show: an interrupted run never passes."""
        return self.stopped_by is None and not self.failures

    @property
    def verdict(self) -> str:
        """The report's last line: PASSED, FAILED, or INTERRUPTED (interrupted at t=... s, never passed)."""
        if self.stopped_by is not None:
            found = f"; {len(self.failures)} problem(s) found before it" if self.failures else ""
            return (f"INTERRUPTED: preflight interrupted at t={self.stopped_at_s:.2f} s of {self.show.duration:g} s "
                    f"by {signal.Signals(self.stopped_by).name}; not checked to the end, so neither passed nor "
                    f"failed{found}")
        if self.passed:
            return "PASSED: the simulated puppet can perform this show"
        return f"FAILED: {len(self.failures)} problem(s)"


def _collision_line(c: Collision) -> str:
    return (f"bones {c.bone_a} and {c.bone_b} collide from t={c.first_t:.2f} s "
            f"({c.ticks} ticks, up to {c.depth_m * 1000:.0f} mm deep)")


def run_preflight(show: Show, options: PlayOptions = PlayOptions(),
                  on_tick: Callable[[float], None] | None = None) -> PreflightResult:
    """Play `show` on the simulated puppet as fast as the CPU allows and measure it.

    `on_tick(show_time_s)` after every tick (the player's stop request is in place from the first). A SIGINT or
    SIGTERM stops the run (the player brakes); the result measures the ticks before it and says so.
    """
    backend = _RecordingSim(show.rig, start=show.start_pose)
    times: list[float] = []

    def tick(report, t: float) -> None:
        times.append(t)
        if on_tick is not None:
            on_tick(t)

    report = Player(show, backend, clock=SimulatedClock(), options=options, on_tick=tick).run()
    n = len(times)  # braking ticks after a stop are not show ticks
    J = show.rig.n_joints
    position, torque, goal = ((np.array(a)[:n] for a in zip(*backend.states)) if n else
                              (np.zeros((0, J)) for _ in range(3)))
    result = PreflightResult(show=show, times=np.array(times), goals=goal, present=position, torque=torque,
                             joints=[], collisions=[], stopped_by=report.stopped_by,
                             stopped_at_s=max(report.show_time_s, 0.0))
    result.joints = _judge_joints(result)
    result.collisions = find_collisions(show.rig, position, result.times)
    return result


def _judge_joints(r: PreflightResult) -> list[JointPreflight]:
    rig, limits = r.show.rig, r.show.rig.preflight
    dt = rig.dt
    out = []
    for j, joint in enumerate(rig.joints):
        err = np.degrees(np.abs(r.present[:, j] - r.goals[:, j]))
        k = int(np.argmax(err)) if err.size else 0
        stall = joint.servo.model.stall_torque_nm * joint.servo.gear_ratio
        tq = np.abs(r.torque[:, j])
        past = np.degrees(np.maximum(joint.lower - r.present[:, j], r.present[:, j] - joint.upper).max(initial=0.0))
        jp = JointPreflight(joint=joint.name, peak_error_deg=float(err.max(initial=0.0)),
                            peak_error_t=float(r.times[k]) if err.size else 0.0,
                            peak_torque_nm=float(tq.max(initial=0.0)), stall_nm=stall,
                            saturated_s=float(np.count_nonzero(tq >= SATURATION_FRACTION * stall) * dt),
                            past_range_deg=max(float(past), 0.0))
        if jp.peak_error_deg > limits.max_tracking_error_deg:
            jp.failures.append(f"{joint.name}: lags its goal by {jp.peak_error_deg:.1f} deg at t={jp.peak_error_t:.2f} s "
                               f"(limit {limits.max_tracking_error_deg:g}); slow the show there or use a stronger servo")
        if jp.torque_fraction > limits.max_torque_fraction:
            jp.failures.append(f"{joint.name}: needs {jp.peak_torque_nm:.2f} N m, {jp.torque_fraction:.0%} of the "
                               f"{joint.servo.model.name}'s {stall:.2f} N m stall torque "
                               f"(limit {limits.max_torque_fraction:.0%})")
        if jp.saturated_s > limits.max_saturated_s:
            jp.failures.append(f"{joint.name}: at its torque limit for {jp.saturated_s:.2f} s "
                               f"(limit {limits.max_saturated_s:g} s)")
        if jp.past_range_deg > limits.range_margin_deg:
            jp.failures.append(f"{joint.name}: swings {jp.past_range_deg:.1f} deg past its range end "
                               f"(margin {limits.range_margin_deg:g} deg)")
        out.append(jp)
    return out


# --- self-collision: capsules around the bones, as the MuJoCo model builds them ----------

def bone_capsules(rig, angles) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Segment ends (..., B, 3) twice and radii (B,) of every bone's capsule for angles (..., J)."""
    world = rig.forward(angles)
    lengths = np.array([b.length for b in rig.bones])
    start = world[..., :3, 3]
    end = start + world[..., :3, 0] * lengths[:, None]
    radii = np.array([bone_radius(b.length) for b in rig.bones])
    return start, end, radii


def segment_distance(p1, q1, p2, q2) -> np.ndarray:
    """Closest distance between segments p1-q1 and p2-q2, all (..., 3) -> (...).

    Ericson, "Real-Time Collision Detection" (2005) 5.1.9, vectorized; degenerate (point)
    segments handled by the clamps.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("...i,...i", d1, d1)
    e = np.einsum("...i,...i", d2, d2)
    f = np.einsum("...i,...i", d2, r)
    c = np.einsum("...i,...i", d1, r)
    b = np.einsum("...i,...i", d1, d2)
    eps = 1e-18
    seg1, seg2 = a > eps, e > eps
    safe_a, safe_e = np.where(seg1, a, 1.0), np.where(seg2, e, 1.0)
    denom = a * e - b * b
    # General case: s from the infinite lines (0 when parallel), clamped to segment 1.
    s = np.where(denom > eps * np.maximum(a * e, eps), np.clip((b * f - c * e) / np.where(denom > 0, denom, 1.0), 0, 1), 0.0)
    t = (b * s + f) / safe_e
    # t outside [0, 1]: clamp it and recompute s for that end of segment 2.
    t_c = np.clip(t, 0, 1)
    s = np.where(t != t_c, np.clip((b * t_c - c) / safe_a, 0, 1), s)
    # Degenerate segments: a point against a segment, or two points.
    s = np.where(seg2, s, np.clip(-c / safe_a, 0, 1))
    t_c = np.where(seg2, t_c, 0.0)
    s = np.where(seg1, s, 0.0)
    t_c = np.where(seg1, t_c, np.where(seg2, np.clip(f / safe_e, 0, 1), 0.0))
    closest = (p1 + d1 * s[..., None]) - (p2 + d2 * t_c[..., None])
    return np.linalg.norm(closest, axis=-1)


def find_collisions(rig, angles: np.ndarray, times: np.ndarray) -> list[Collision]:
    """Pairs of bones apart at rest whose capsules touch at some tick of `angles` (T, J)."""
    start0, end0, radii = bone_capsules(rig, np.zeros(rig.n_joints))
    ia, ib = np.triu_indices(rig.n_bones, k=1)
    reach = radii[ia] + radii[ib] - CONTACT_SLACK_M
    # Bones touching at rest are jointed neighbours (parent, child, siblings at one joint).
    apart = segment_distance(start0[ia], end0[ia], start0[ib], end0[ib]) > reach
    ia, ib, reach = ia[apart], ib[apart], reach[apart]
    if len(ia) == 0 or len(angles) == 0:
        return []
    start, end, _ = bone_capsules(rig, angles)
    dist = segment_distance(start[:, ia], end[:, ia], start[:, ib], end[:, ib])  # (T, P)
    hits = dist < reach
    out = []
    for p in np.flatnonzero(hits.any(axis=0)):
        ticks = np.flatnonzero(hits[:, p])
        out.append(Collision(rig.bones[ia[p]].name, rig.bones[ib[p]].name, float(times[ticks[0]]),
                             len(ticks), float((reach[p] - dist[ticks, p]).max())))
    return out


# --- output ------------------------------------------------------------------------------

def preflight_report(result: PreflightResult):
    """A rich renderable: the per-joint table, then one line per failure or warning."""
    from rich.console import Group
    from rich.table import Table
    from rich.text import Text

    lim = result.show.rig.preflight
    table = Table(title=f"preflight of {result.show.name} on the simulated {result.show.rig.name}",
                  title_justify="left")
    for col in ("joint", "peak error deg", "peak torque N m", "of stall", "saturated s", "past range deg"):
        table.add_column(col, justify="left" if col == "joint" else "right")
    for j in result.joints:
        table.add_row(j.joint, _mark(f"{j.peak_error_deg:.2f}", j.peak_error_deg > lim.max_tracking_error_deg),
                      f"{j.peak_torque_nm:.3f}", _mark(f"{j.torque_fraction:.0%}", j.torque_fraction > lim.max_torque_fraction),
                      _mark(f"{j.saturated_s:.2f}", j.saturated_s > lim.max_saturated_s),
                      _mark(f"{j.past_range_deg:.2f}", j.past_range_deg > lim.range_margin_deg))
    lines = [Text(f) for f in result.failures]
    if lim.self_collisions == "warn":
        lines += [Text("warning: " + _collision_line(c)) for c in result.collisions]
    style = "bold green" if result.passed else "bold yellow" if result.stopped_by is not None else "bold red"
    return Group(table, *lines, Text(result.verdict, style=style))


def _mark(text: str, bad: bool) -> str:
    return f"[bold red]{text} ![/]" if bad else text


def plot_title(result: PreflightResult) -> str:
    """``preflight: wave on arm3 (passed)``, ``(FAILED)`` or ``(interrupted at t=2.31 s)``."""
    how = (f"interrupted at t={result.stopped_at_s:.2f} s" if result.stopped_by is not None else
           "passed" if result.passed else "FAILED")
    return f"preflight: {result.show.name} on {result.show.rig.name} ({how})"


#: A joint's angle axis spans at least this (deg), centred on its curves: a joint that barely moves shows
#: a flat line, not its simulation noise blown up to the axis' full height.
MIN_ANGLE_SPAN_DEG = 4.0


def plot_preflight(result: PreflightResult, path, waveform=None, notes=()) -> None:
    """Goal against simulated angle, and torque as a fraction of stall, per moving joint (PNG).

    notes : lines drawn under the title (`check`'s near misses): the first three, then how many more.

    waveform : (times (M,) show s, low (M,), high (M,)) the soundtrack's envelope in [-1, 1], drawn in a strip
    under the joint curves on the same time axis; None for a silent show.
    """
    import matplotlib.pyplot as plt

    fig = preflight_figure(result, waveform, notes)
    with atomic_path(path) as tmp:
        # The title in the file's metadata too, where the format has it (PNG's tEXt, PDF's Info).
        metadata = {"Title": plot_title(result)} if tmp.suffix.lower() in (".png", ".pdf", ".svg") else None
        fig.savefig(tmp, dpi=110, metadata=metadata)
    plt.close(fig)


def preflight_figure(result: PreflightResult, waveform=None, notes=()):
    """The matplotlib figure :func:`plot_preflight` saves (the caller closes it): one axis per moving joint,
    two columns past three joints, each column with its own show-time labels."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rig = result.show.rig
    moving = [j for j in range(rig.n_joints) if np.ptp(result.goals[:, j]) > 1e-9] or list(range(rig.n_joints))
    cols = 2 if len(moving) > 3 else 1
    rows = math.ceil(len(moving) / cols)
    strip = waveform is not None
    fig = plt.figure(figsize=(7 * cols, 2.1 * rows + 1.2 * strip))
    grid = fig.add_gridspec(rows + strip, cols, height_ratios=[1.0] * rows + [0.55] * strip)
    first = fig.add_subplot(grid[0, 0])
    axes = np.array([[first if (r, c) == (0, 0) else fig.add_subplot(grid[r, c], sharex=first)
                      for c in range(cols)] for r in range(rows)])
    torque_axes = [_plot_joint(ax, result, j) for ax, j in zip(axes.flat, moving)]
    for ax in axes.flat[len(moving):]:
        ax.axis("off")
    lines = axes.flat[0].get_lines() + torque_axes[0].get_lines()  # goal, simulated, torque
    axes.flat[0].legend(lines, [line.get_label() for line in lines], fontsize=7, loc="upper right")
    if strip:
        _plot_sound(fig.add_subplot(grid[rows, :], sharex=first), waveform)
    _label_time_axes(fig, axes, len(moving), strip)
    shown = list(notes[:3]) + ([f"and {len(notes) - 3} more"] if len(notes) > 3 else [])
    fig.suptitle("\n".join([plot_title(result), *shown]), fontsize=10)
    fig.tight_layout()
    return fig


def _plot_joint(ax, result: PreflightResult, j: int):
    """Goal and simulated angle on ``ax``, torque on a twin axis (returned)."""
    joint = result.show.rig.joints[j]
    goal, present = np.degrees(result.goals[:, j]), np.degrees(result.present[:, j])
    ax.plot(result.times, goal, color="0.3", lw=1.2, label="goal")
    ax.plot(result.times, present, color="tab:blue", lw=1.2, label="simulated")
    ax.set_ylim(*angle_limits(np.concatenate([goal, present])))
    ax.set_ylabel(f"{joint.name}\ndeg", fontsize=8)
    tw = ax.twinx()
    stall = joint.servo.model.stall_torque_nm * joint.servo.gear_ratio
    tw.plot(result.times, result.torque[:, j] / stall * 100, color="tab:red", lw=0.8, alpha=0.7, label="torque % stall")
    tw.set_ylim(-105, 105)
    tw.set_ylabel("% stall", fontsize=7, color="tab:red")
    tw.tick_params(labelsize=7)
    ax.tick_params(labelsize=7)
    return tw


def angle_limits(degrees: np.ndarray) -> tuple[float, float]:
    """A joint axis' y limits (deg): the curves' range with a 5 % margin, widened about its middle to at least
    :data:`MIN_ANGLE_SPAN_DEG` (a joint held still shows a flat line, not its noise at full height)."""
    finite = degrees[np.isfinite(degrees)]
    lo, hi = (float(finite.min()), float(finite.max())) if finite.size else (0.0, 0.0)
    middle, half = 0.5 * (lo + hi), max(0.55 * (hi - lo), 0.5 * MIN_ANGLE_SPAN_DEG)
    return middle - half, middle + half


def _plot_sound(sound, waveform) -> None:
    times, low, high = waveform
    sound.fill_between(times, low, high, color="tab:purple", lw=0.4, alpha=0.8)
    sound.set_ylim(-1.05, 1.05)
    sound.set_ylabel("audio", fontsize=8)
    sound.tick_params(labelsize=7)


def _label_time_axes(fig, axes: np.ndarray, n_moving: int, strip: bool) -> None:
    """Show-time tick labels under the lowest used axis of every column (sharex hides them elsewhere), and the
    axis title there; a sound strip spans the columns and carries them itself."""
    if strip:
        for ax in axes.flat[:n_moving]:
            ax.tick_params(labelbottom=False)
        fig.axes[-1].set_xlabel("show time s", fontsize=8)
        return
    rows, cols = axes.shape
    for c in range(cols):
        used = [r for r in range(rows) if r * cols + c < n_moving]
        for r in used:
            axes[r, c].tick_params(labelbottom=r == used[-1])
        if used:
            axes[used[-1], c].set_xlabel("show time s", fontsize=8)
