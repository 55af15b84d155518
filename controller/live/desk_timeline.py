"""The desk's timeline: the show file's curves and keys, a playhead to scrub and play from, and key editing.

Data form: a `controller.live.timeline_model.Timeline` (keys per joint index, degrees and seconds) and, on the page,
one uPlot chart per bone branch (`controller.live.desk.joint_branches`, folded as the sliders' folders are) with
x = show seconds and, per keyed joint, its curve (degrees, sampled at `CURVE_SAMPLES` points and at every key),
its keys as points, the selected key as a ring and the playhead as a vertical line.

What the puppeteer does with it (each action's outcome on the desk's status line, an error as one line):
- scrub: the playhead slider; the puppet follows through the controller (`LiveController.set_joint` per keyed
  joint, so the range, speed and acceleration limits, the soft start, torque and STOP apply as to a slider move;
  the desk never writes to the backend). Moves are taken in arrival order on one worker, the latest one wins;
- play from the playhead: the rest of the show through `LiveController.play` (soft start to the playhead's frame);
- select a key (joint, key number, or the key nearest the playhead), edit its time, angle and interpolation,
  nudge it by ±10 ms / ±1°, delete it; insert a key at the playhead on the selected joint or every keyed joint, from
  the measured pose (what the servos read: a heavy limb's gravity sag is baked in) or the commanded one;
- undo / redo (`timeline_model.UNDO_STEPS` steps), save (in place, comments and anchors kept, `FILE.bak` kept,
  written only when it loads back as shown).
The rules of an edit (which keys may change, what a relative key after it does) are `timeline_model`'s.
"""

from __future__ import annotations

import logging
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from controller.live.timeline_model import INTERP_CHOICES, Timeline

log = logging.getLogger(__name__)

CURVE_SAMPLES = 400
PLAYHEAD_EPS_S = 1e-6  # the playhead's line runs between two x values this close: a vertical stroke
NUDGES = {"−10 ms": (-0.01, 0.0), "+10 ms": (0.01, 0.0), "−1°": (0.0, -1.0), "+1°": (0.0, 1.0)}
SOURCES = ("measured", "commanded")
SCOPES = ("selected joint", "all keyed joints")
COLORS = ("#e6194b", "#3cb44b", "#4363d8", "#f58231", "#911eb4", "#42d4f4", "#f032e6", "#9a6324", "#469990",
          "#808000", "#000075", "#a9a9a9")


def _locked(method):
    """One edit at a time: viser runs button callbacks on a thread pool, and two quick clicks may overlap."""
    def run(self, *args, **kwargs):
        with self._lock:
            return method(self, *args, **kwargs)
    run.__name__, run.__doc__ = method.__name__, method.__doc__
    return run


class _FromPlayhead:
    """The show from time `t0` on, as `LiveController.play` takes a show: name, rig, duration, sample."""

    def __init__(self, show, t0: float):
        self.name, self.rig, self._show, self._t0 = f"{show.name} from {t0:g} s", show.rig, show, t0
        self.duration = max(0.0, show.duration - t0)

    def sample(self, times) -> np.ndarray:
        return self._show.sample(np.asarray(times, dtype=float) + self._t0)


class TimelinePanel:
    """The timeline folder of one desk. `desk` gives ``controller``, ``rig``, ``show_path``, ``_loader()`` and
    ``_do``; `branches` is ``joint_branches(rig)``; `on_saved` runs after a save (the desk reloads its show)."""

    def __init__(self, desk, branches: dict[str, list[int]], fold: bool = False, on_saved=None):
        self.desk, self.controller, self.rig = desk, desk.controller, desk.rig
        self.branches, self.fold, self.on_saved = branches, fold, on_saved
        self.timeline: Timeline | None = None
        self.why = ""
        self.playhead = 0.0
        self.selected: tuple[int, int] | None = None  # (joint index, key number in `visible` order)
        self._lock = threading.RLock()
        self._show = None
        self._charts: dict[str, tuple[object, list[int]]] = {}
        self._scrub_t: float | None = None  # the latest scrub not yet sent; None: none waiting
        self._scrub_lock = threading.Lock()
        self._scrubs = ThreadPoolExecutor(max_workers=1, thread_name_prefix="puppetrig-desk-scrub")
        self.counts = {"scrubs": 0}
        self.reload()

    # --- the show --------------------------------------------------------------------------------------
    def reload(self) -> str:
        """Read the show file again (after teach saved it); the undo history starts anew."""
        path = self.desk.show_path
        with self._lock:
            self.timeline, self._show, self.selected = None, None, None
            if path is None or not path.exists():
                self.why = "no show file yet (start the desk with --show FILE, or save a taught show)"
                return self.why
            try:
                self.timeline = Timeline.open(path, self.rig, self.desk._loader())
                self.why = ""
            except Exception as exc:  # the timeline stays empty; the page says why
                self.why = f"the timeline cannot edit {path.name}: {exc}"
                return self.why
        if getattr(self, "_built", False):
            self._rebuild_charts()
        self._refresh()
        return f"timeline: {path.name} read"

    def show(self):
        with self._lock:
            if self._show is None and self.timeline is not None:
                self._show = self.timeline.show()
            return self._show

    # --- playhead ----------------------------------------------------------------------------------------
    def scrub(self, t: float) -> None:
        """Move the playhead to show time t; the puppet follows (queued: the latest time wins)."""
        self.playhead = float(np.clip(t, 0.0, self._duration()))
        with self._scrub_lock:
            first = self._scrub_t is None
            self._scrub_t = self.playhead
        if first:
            try:
                self._scrubs.submit(self._apply_scrub)
            except RuntimeError:  # the desk is closing
                self._scrub_t = None
        if getattr(self, "_built", False) and abs(self._time.value - self.playhead) > 1e-9:
            self._time.value = self.playhead  # comes back as an update with no client: not a second scrub
        self._refresh_charts()

    def _apply_scrub(self) -> None:
        with self._scrub_lock:
            t, self._scrub_t = self._scrub_t, None
        show = self.show()
        if show is None or t is None:
            return
        angles = np.degrees(show.sample([t])[0])
        for j in self.timeline.keyed_joints():
            try:
                self.controller.set_joint(self.rig.joint_names[j], float(angles[j]))
            except Exception:  # a move must not kill the worker; the log says why
                log.exception("desk: timeline scrub of %s failed", self.rig.joint_names[j])
        self.counts["scrubs"] += 1

    def wait_scrubbed(self, timeout_s: float = 10.0) -> bool:
        """True once the scrubs queued so far reached the controller (for tests and the CLI)."""
        return self._scrubs.submit(lambda: None).exception(timeout_s) is None

    def play_from_playhead(self) -> str:
        show = self._need_show()
        t0 = self.playhead
        self.wait_scrubbed()  # a scrub still queued would land after the show starts, and cancel it
        if not self.controller.play(_FromPlayhead(show, t0)):
            return "not playing: the controller takes no input now (stopped, or every joint limp)"
        return f"playing {show.name} from {t0:g} s"

    # --- keys --------------------------------------------------------------------------------------------
    @_locked
    def select(self, joint: str | int, index: int | None = None) -> str:
        """Select joint's key `index` (None: the one nearest the playhead)."""
        tl = self._need_timeline()
        j = joint if isinstance(joint, int) else self.rig.joint_index(joint)
        keys = tl.visible(j)
        if not keys:
            raise ValueError(f"{self.rig.joint_names[j]} has no keys")
        index = tl.nearest(j, self.playhead) if index is None else int(np.clip(index, 0, len(keys) - 1))
        self.selected = (j, index)
        self._refresh()
        key = keys[index]
        return f"selected {self.rig.joint_names[j]} key {index} at {key.t:g} s, {key.deg:g}° ({key.origin})"

    def selected_key(self):
        if self.selected is None or self.timeline is None:
            return None
        j, index = self.selected
        keys = self.timeline.visible(j)
        return keys[index] if index < len(keys) else None

    @_locked
    def edit(self, t: float | None = None, deg: float | None = None, choice: str | None = None) -> str:
        j, index = self._need_selected()
        return self._changed(self.timeline.set_key(j, index, t=t, deg=deg, choice=choice), keep=True)

    @_locked
    def nudge(self, label: str) -> str:
        j, index = self._need_selected()
        dt, ddeg = NUDGES[label]
        return self._changed(self.timeline.nudge(j, index, dt=dt, ddeg=ddeg), keep=True)

    @_locked
    def delete(self) -> str:
        j, index = self._need_selected()
        out = self.timeline.delete_key(j, index)
        self.selected = (j, max(0, index - 1)) if self.timeline.visible(j) else None
        return self._changed(out, keep=False)

    @_locked
    def insert(self, source: str = "measured", scope: str = "selected joint") -> str:
        """Keys at the playhead from the measured (present) or the commanded pose, clipped into the joints' ranges."""
        tl = self._need_timeline()
        if source not in SOURCES or scope not in SCOPES:
            raise ValueError(f"insert from {source!r} on {scope!r}: choose from {SOURCES} and {SCOPES}")
        if scope == "selected joint":
            joints = [self._need_selected()[0]]
        else:
            joints = [j for j in tl.keyed_joints() if j not in tl.generated]
        state = self.controller.state()
        angles = np.asarray(state.present if source == "measured" else state.command, dtype=float)
        lim = self.controller.limits
        degs = np.degrees(np.clip(angles, lim.lower, lim.upper))[joints]
        out = tl.insert_key(joints, self.playhead, [float(d) for d in degs])
        j = joints[0]
        self.selected = (j, int(np.argmin([abs(k.t - self.playhead) for k in tl.visible(j)])))
        return self._changed(f"{out}, {source}", keep=True)

    @_locked
    def undo(self) -> str:
        return self._changed(self._need_timeline().undo(), keep=False)

    @_locked
    def redo(self) -> str:
        return self._changed(self._need_timeline().redo(), keep=False)

    @_locked
    def save(self) -> str:
        tl = self._need_timeline()
        tl.save(self.desk._loader())
        if self.on_saved is not None:
            self.on_saved()
        return f"saved {tl.path} (previous kept as {tl.path.name}.bak)"

    # --- inside --------------------------------------------------------------------------------------------
    def _need_timeline(self) -> Timeline:
        if self.timeline is None:
            raise ValueError(self.why or "no timeline")
        return self.timeline

    def _need_show(self):
        self._need_timeline()
        return self.show()

    def _need_selected(self) -> tuple[int, int]:
        self._need_timeline()
        if self.selected is None:
            raise ValueError("select a key first (a joint, then its key number or the nearest key)")
        return self.selected

    def _changed(self, message: str, keep: bool) -> str:
        with self._lock:
            self._show = None
            if self.selected is not None and not keep:
                j, index = self.selected
                n = len(self.timeline.visible(j))
                self.selected = (j, min(index, n - 1)) if n else None
        self._refresh()
        return message

    def _duration(self) -> float:
        show = self.show()
        return max(show.duration, 0.0) if show is not None else 0.0

    # --- the page --------------------------------------------------------------------------------------
    def build(self, gui) -> None:
        """The folder's controls (called inside the desk's "Timeline" folder)."""
        self._info = gui.add_markdown("")
        self._time = gui.add_slider("playhead s", min=0.0, max=max(self._duration(), 0.1), step=0.01,
                                    initial_value=0.0, hint="scrub: the puppet follows within its limits")

        async def scrubbed(event) -> None:  # a coroutine: the value read is the one the page sent
            if event.client is not None:
                self.scrub(float(event.target.value))

        self._time.on_update(scrubbed)
        self._button(gui, "play from playhead", self.play_from_playhead, color="green")
        self._gui = gui
        keyed = set(self.timeline.keyed_joints()) if self.timeline is not None else set()
        first = next((b for b, js in self.branches.items() if keyed & set(js)), None)
        self._folders = {branch: gui.add_folder(f"{branch} curves", expand_by_default=not self.fold or branch == first)
                         for branch in self.branches}  # folded as the sliders are, the first with keys open
        names = [self.rig.joint_names[j] for j in (self.timeline.keyed_joints() if self.timeline else [])]
        self._joint = gui.add_dropdown("key joint", names or ["(none)"], disabled=not names)
        self._index = gui.add_number("key number", initial_value=0, min=0, step=1)
        self._joint.on_update(lambda e: e.client and self.desk._do(lambda: self.select(str(self._joint.value)), None))
        self._index.on_update(lambda e: e.client and self.desk._do(
            lambda: self.select(str(self._joint.value), int(self._index.value)), None))
        row = gui.add_button_group("select", ("nearest key", "previous", "next"))
        row.on_click(lambda event: self.desk._do(lambda: self._select_by(event.target.value), None))
        self._key_t = gui.add_number("key time s", initial_value=0.0, min=0.0, step=0.01)
        self._key_deg = gui.add_number("key °", initial_value=0.0, step=0.1)
        self._interp = gui.add_dropdown("key interp", tuple(INTERP_CHOICES), initial_value="track default")
        self._button(gui, "apply to key", lambda: self.edit(float(self._key_t.value), float(self._key_deg.value),
                                                            str(self._interp.value)))
        nudge = gui.add_button_group("nudge key", tuple(NUDGES))
        nudge.on_click(lambda event: self.desk._do(lambda: self.nudge(event.target.value), None))
        self._button(gui, "delete key", self.delete, color="red")
        self._source = gui.add_dropdown("insert from", SOURCES, initial_value="measured",
                                        hint="measured: what the servos read (gravity sag included); commanded: "
                                             "what was sent")
        self._scope = gui.add_dropdown("insert on", SCOPES, initial_value="selected joint")
        self._button(gui, "insert key at playhead", lambda: self.insert(str(self._source.value),
                                                                        str(self._scope.value)))
        history = gui.add_button_group("history", ("undo", "redo"))
        history.on_click(lambda event: self.desk._do(self.undo if event.target.value == "undo" else self.redo, None))
        self._button(gui, "save timeline", self.save, color="blue")
        self._built = True
        self._rebuild_charts()
        self._refresh()

    def _rebuild_charts(self) -> None:
        """One chart per branch with keys, in its folder (again after a reload: the keyed joints may differ)."""
        keyed = set(self.timeline.keyed_joints()) if self.timeline is not None else set()
        with self._lock:
            for chart, _ in self._charts.values():
                chart.remove()
            self._charts.clear()
            for branch, joints in self.branches.items():
                mine = [j for j in joints if j in keyed]
                self._folders[branch].visible = bool(mine)
                if mine:
                    with self._folders[branch]:
                        self._add_chart(self._gui, branch, mine)

    def _button(self, gui, label: str, action, color: str | None = None) -> None:
        gui.add_button(label, color=color).on_click(lambda _: self.desk._do(action, None))

    def _select_by(self, how: str) -> str:
        joint = str(self._joint.value)
        if how == "nearest key":
            return self.select(joint)
        index = int(self._index.value) + (1 if how == "next" else -1)
        if self.selected is not None and self.rig.joint_names[self.selected[0]] == joint:
            index = self.selected[1] + (1 if how == "next" else -1)
        return self.select(joint, max(0, index))

    def _add_chart(self, gui, branch: str, keyed: list[int]) -> None:
        series = [{"label": "t s"}]
        for n, j in enumerate(keyed):
            color = COLORS[n % len(COLORS)]
            name = self.rig.joint_names[j]
            series += [{"label": f"{name} °", "stroke": color, "width": 1.5, "points": {"show": False}},
                       {"label": f"{name} keys", "stroke": color, "width": 0,
                        "points": {"show": True, "size": 7, "fill": color}}]
        series += [{"label": "selected", "stroke": "#000", "width": 0, "points": {"show": True, "size": 13,
                                                                                 "width": 2, "fill": "#fff0"}},
                   {"label": "playhead", "stroke": "#d00", "width": 2, "points": {"show": False}}]
        data = self._chart_data(keyed)
        # A fixed y range: uPlot's auto range reads the NaN that mark "no key here" as no range at all.
        chart = gui.add_uplot(data, tuple(series), title=f"{branch}", aspect=1.4,
                              scales={"x": {"time": False}, "y": {"auto": False, "range": self._y_range(data)}},
                              legend={"live": False}, cursor={"drag": {"x": False, "y": False}})
        self._charts[branch] = (chart, keyed)

    def _chart_data(self, joints: list[int]) -> tuple[np.ndarray, ...]:
        show, tl = self.show(), self.timeline
        duration = max(show.duration, 0.1)
        keys = {j: tl.visible(j) for j in joints}
        x = np.unique(np.concatenate([np.linspace(0.0, duration, CURVE_SAMPLES),
                                      [k.t for j in joints for k in keys[j]],
                                      [self.playhead, self.playhead + PLAYHEAD_EPS_S]]))
        curves = np.degrees(show.sample(x))
        out = [x]
        for j in joints:
            points = np.full(x.shape, np.nan)
            points[np.searchsorted(x, [k.t for k in keys[j]])] = [k.deg for k in keys[j]]
            out += [curves[:, j], points]
        ring = np.full(x.shape, np.nan)
        key = self.selected_key()
        if key is not None and self.selected[0] in joints:
            ring[np.searchsorted(x, key.t)] = key.deg
        lo, hi = float(curves[:, joints].min()), float(curves[:, joints].max())
        pad = max(1.0, 0.05 * (hi - lo))
        line = np.full(x.shape, np.nan)
        line[np.searchsorted(x, [self.playhead, self.playhead + PLAYHEAD_EPS_S])] = [lo - pad, hi + pad]
        return tuple(out + [ring, line])

    @staticmethod
    def _y_range(data: tuple[np.ndarray, ...]) -> tuple[float, float]:
        values = np.concatenate(data[1:])
        lo, hi = float(np.nanmin(values)), float(np.nanmax(values))
        pad = max(2.0, 0.05 * (hi - lo))
        return lo - pad, hi + pad

    def _refresh(self) -> None:
        if not getattr(self, "_built", False):
            return
        self._refresh_charts()
        key, tl = self.selected_key(), self.timeline
        names = [self.rig.joint_names[j] for j in tl.keyed_joints()] if tl is not None else []
        if names and tuple(self._joint.options) != tuple(names):
            self._joint.options, self._joint.disabled = tuple(names), False
        if key is not None:
            j, index = self.selected
            self._joint.value = self.rig.joint_names[j]
            self._index.value = index
            self._key_t.value = round(key.t, 6)
            self._key_deg.value = round(key.deg, 2)
            self._interp.value = key.choice if key.choice in INTERP_CHOICES else "track default"
        self._time.max = max(self._duration(), 0.1)
        if tl is None:
            self._info.content = self.why
            return
        sel = "none" if key is None else f"{self.rig.joint_names[self.selected[0]]} key {self.selected[1]} at " \
              f"{key.t:g} s, {key.deg:g}°, {key.choice} ({key.origin})"
        self._info.content = (f"**{tl.path.name}**{' · *unsaved*' if tl.dirty else ''} · {self._duration():g} s · "
                              f"undo {tl.can_undo} · redo {tl.can_redo}  \nselected: {sel}")

    def _refresh_charts(self) -> None:
        if not getattr(self, "_built", False) or self.timeline is None:
            return
        with self._lock:
            for chart, joints in self._charts.values():
                data = self._chart_data(joints)
                chart.data = data
                y_range = self._y_range(data)
                if tuple(chart.scales["y"]["range"]) != y_range:
                    chart.scales = {"x": {"time": False}, "y": {"auto": False, "range": y_range}}

    def close(self) -> None:
        self._scrubs.shutdown(wait=True, cancel_futures=False)
