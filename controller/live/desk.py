"""The live desk: a web page (viser) to puppeteer a rig by hand, find poses and record them as keys.

The page is one `Desk` over one `LiveController`; the desk never talks to the backend itself, so
every slider, pose, show and torque change passes the controller's safety rules (range, speed and
acceleration limits, the soft start, the watchdog; see `controller.live.controller`). On it:

- STOP (the rig's ``on_stop`` at once) and Resume; the mode, the watchdog and the bus's alarms
  (hardware errors, temperature, lost servos) as they happen;
- per bone branch, one slider per joint (degrees, the joint's range) with its present angle beside
  it and a torque switch;
- the shell, skinned with DQS from the present angles, and a translucent ghost of the commanded pose;
- the show's poses (click: go there through the soft start) and the show itself (play);
- the show's timeline: curves, keys, a playhead to scrub, key edits saved in place (`controller.live.desk_timeline`);
- teach: capture the measured pose as a named pose or as keys at a time, record a take at the
  control rate (thinned to keys within a tolerance in degrees), save to the show file (atomically,
  the previous file kept as a backup);
- calibrate: one joint by hand, then its slow dry run (`controller.live.desk_calibrate`).

Threads: viser calls the callbacks on its own threads; `_refresh` runs in a thread of its own at
`REFRESH_HZ`, reading `controller.state()` and pushing what changed. The sliders take a move's value
on viser's event loop as it arrives and the desk's own slider updates never undo a move in flight
(`controller.live.desk_sliders`); a slider value set by the desk comes back as an update with no
client, which is ignored, so only the puppeteer's hand moves a target. An open page is an attached input (`LiveController.attach_input`):
a slider let go at its target is still reached, however long the joint takes and however busy the
machine; the silence watchdog is for inputs that can fall silent. When the last page closes the
puppet holds at once.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import threading
import time
from pathlib import Path

import numpy as np

from controller.live.desk_calibrate import CalibratePanel
from controller.live.desk_sliders import SliderPanel
from controller.live.desk_timeline import TimelinePanel
from controller.live.tally import problems_summary

log = logging.getLogger(__name__)

REFRESH_HZ = 20.0
PRESENT_EVERY_S = 0.1    # the present-angle readouts
SHELL_MOVE_RAD = 1e-4    # re-skin the shell when some joint moved more than this
WARM_MARGIN_C = 10.0    # a servo this close to the rig's max temperature is shown as warm
FOLD_ABOVE_JOINTS = 12  # rigs with more joints show their branch folders folded
SHELL_COLOR = (224, 158, 117)  # skin_preview.studio.SHELL_RGB, as the preview draws the foam
GHOST_COLOR = (90, 160, 255)


def joint_branches(rig) -> dict[str, list[int]]:
    """Joints grouped by bone branch: {branch bone name: [joint indices]} in rig order.

    The trunk is the chain from the root down to the first bone with several children; each child
    of that bone heads a branch (a limb, the head). Joints on the trunk go in a group of its own.
    """
    children: dict[int, list[int]] = {b.index: [] for b in rig.bones}
    for b in rig.bones:
        if b.parent >= 0:
            children[b.parent].append(b.index)
    root = next(b.index for b in rig.bones if b.parent < 0)
    trunk, fork = [root], root
    while len(children[fork]) == 1:
        fork = children[fork][0]
        trunk.append(fork)
    head_of: dict[int, int] = {i: root for i in trunk}
    for bone in rig.parents_first:
        if bone not in head_of:
            parent = rig.bones[bone].parent
            head_of[bone] = bone if parent == fork else head_of[parent]
    groups: dict[str, list[int]] = {}
    for joint in rig.joints:
        head = head_of[joint.bone]
        name = "body" if head == root and len(trunk) < len(rig.bones) else rig.bones[head].name
        groups.setdefault(name, []).append(joint.index)
    return groups


class Desk(CalibratePanel, SliderPanel):
    """The desk page of one live controller, served on host:port (0: any free port).

    controller : an opened `LiveController`.
    show_path : the show file whose poses and show the page offers and where teach saves
        (created on the first save when it does not exist yet).
    token : required on every page load and websocket when set (see `controller.live.desk_gate`).
    load_show : how the show file is read (default `controller.show.load_show`; the CLI's makes its
        ``from_audio`` tracks, `controller.cli.shows.load_show_for_cli`). A show with `audio:` plays its sound
        from its button when the controller has a `sound` (`controller.live.sound`).
    """

    def __init__(self, controller, host: str = "127.0.0.1", port: int = 8080, token: str | None = None,
                 show_path: str | Path | None = None, shell: bool = True, load_show=None):
        self.controller = controller
        self._load_show = load_show
        self.rig = controller.rig
        self.host, self._port, self.token = host, int(port), token
        self.show_path = Path(show_path) if show_path else None
        self._want_shell = shell
        self.server = None
        self._thread: threading.Thread | None = None
        self._halt = threading.Event()
        self._present: dict[int, object] = {}
        self._torque: dict[int, object] = {}
        self._pose_buttons: dict[str, object] = {}
        self._clients = 0
        self._message = ""
        self.book = None
        self.timeline = None
        self.counts = {"refreshes": 0}
        self._init_sliders()
        self._init_calibrate()

    # --- life cycle ------------------------------------------------------------------
    def start(self) -> Desk:
        from controller.live.desk_gate import start_viser
        from controller.live.teach import TeachBook

        self.book = self._open_book(TeachBook)
        self.timeline = TimelinePanel(self, joint_branches(self.rig), fold=self.rig.n_joints > FOLD_ABOVE_JOINTS,
                                      on_saved=lambda: setattr(self, "book", self._open_book(TeachBook)))
        self.server = start_viser(self.host, self._port, self.token)
        self.server.gui.configure_theme(control_width="large", show_logo=False)
        self.server.scene.set_up_direction("+z")
        self.server.on_client_connect(self._client_connected)
        self.server.on_client_disconnect(self._client_disconnected)
        self._build_gui()
        if self._want_shell:
            self._build_scene()
        self._halt.clear()
        self._thread = threading.Thread(target=self._refresh_loop, name="puppetrig-desk", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        self._halt.set()
        if self._thread is not None:
            self._thread.join(2.0)
        if self.server is not None:
            with contextlib.redirect_stdout(io.StringIO()):  # viser announces its stop; the CLI says its own
                self.server.stop()
            self.server = None
        self._close_sliders()
        if self.timeline is not None:
            self.timeline.close()

    @property
    def port(self) -> int:
        return self.server.get_port() if self.server is not None else self._port

    @property
    def url(self) -> str:
        host = f"[{self.host}]" if ":" in self.host else self.host
        if host == "0.0.0.0":
            host = "127.0.0.1"
        return f"http://{host}:{self.port}/" + (f"?token={self.token}" if self.token else "")

    def _open_book(self, teach_book):
        if self.show_path is not None and self.show_path.exists():
            book = teach_book.from_show(self.show_path, self.rig, load=self._loader())
            self._load_show_into_controller()
            return book
        return teach_book.new(self.rig, name=self.show_path.stem if self.show_path else "taught")

    def _loader(self):
        from controller.show import load_show

        return self._load_show or load_show

    def _load_show_into_controller(self) -> None:
        if self.show_path is None or not self.show_path.exists():
            return
        show = self._loader()(self.show_path, rig=self.rig)
        self.controller.shows[show.name] = show
        self.controller.poses.update(show.poses)

    # --- connections: no browser, no puppeteer: hold --------------------------------------
    def _client_connected(self, client) -> None:
        self._clients += 1
        self.controller.attach_input()
        self._sync_sliders(force=True)

    def _client_disconnected(self, client) -> None:
        self._clients = max(0, self._clients - 1)
        self.controller.detach_input("a desk page closed")

    # --- GUI -------------------------------------------------------------------------
    def _build_gui(self) -> None:
        gui = self.server.gui
        gui.add_markdown(f"## puppetrig · {self.rig.name}")
        stop = gui.add_button("STOP", color="red", icon=None, hint=f"apply on_stop ({self.rig.on_stop}) now")
        stop.on_click(lambda _: self._do(self._stop, None))
        resume = gui.add_button("Resume", color="green", hint="torque on, restart from the present pose")
        resume.on_click(lambda _: self._do(self.controller.resume, "resumed"))
        self._status = gui.add_markdown("starting…")
        self._alarms = gui.add_markdown("")
        # A big puppet's sliders would fill pages: its branches start folded but the first.
        fold = self.rig.n_joints > FOLD_ABOVE_JOINTS
        for k, (branch, joints) in enumerate(joint_branches(self.rig).items()):
            with gui.add_folder(branch, expand_by_default=not fold or k == 0):
                for j in joints:
                    self._add_joint(j)
        self._poses_folder = gui.add_folder("Poses")
        for name in self.controller.poses:
            self._add_pose_button(name)
        with gui.add_folder("Shows"):
            for name in self.controller.shows:
                self._add_show_button(name)
        with gui.add_folder("Timeline"):
            self.timeline.build(gui)
        with gui.add_folder("Teach"):
            self._build_teach(gui)
        with gui.add_folder("Calibrate", expand_by_default=False):
            self._build_calibrate(gui)

    def _stop(self) -> str:
        if self._dry_thread is not None and self._dry_thread.is_alive():
            self._dry_stop.signum = 2  # as Ctrl-C: the dry run brakes and applies on_stop
            return "stopping the dry run: braking, then on_stop"
        self.controller.stop()
        return "stopped: inputs ignored until Resume"

    def _add_joint(self, j: int) -> None:
        gui, joint = self.server.gui, self.rig.joints[j]
        lo, hi = math.degrees(joint.lower), math.degrees(joint.upper)
        start = float(np.clip(math.degrees(self.controller.state().target[j]), lo, hi))
        slider = gui.add_slider(joint.name, min=round(lo, 2), max=round(hi, 2), step=0.1,
                                initial_value=round(start, 1), hint=f"servo {joint.servo.id}, degrees")
        present = gui.add_number(f"{joint.name} now °", initial_value=round(start, 1), disabled=True)
        torque = gui.add_checkbox(f"{joint.name} torque", initial_value=True)
        self._watch_slider(slider, j)
        torque.on_update(lambda event, j=j: self._torque_switched(event, j))
        self._present[j], self._torque[j] = present, torque

    def _torque_switched(self, event, j: int) -> None:
        if event.client is None:
            return
        name = self.rig.joints[j].name
        on = bool(event.target.value)
        self._do(lambda: self.controller.torque(name, on), f"{name}: torque {'on' if on else 'off'}")

    def _add_pose_button(self, name: str) -> None:
        with self._poses_folder:
            button = self.server.gui.add_button(name, hint="go there through the soft start")
        button.on_click(lambda _, name=name: self._do(lambda: self.controller.set_pose(name), f"pose {name}"))
        self._pose_buttons[name] = button

    def _add_show_button(self, name: str) -> None:
        button = self.server.gui.add_button(f"play {name}", hint="soft start to its first frame, then play")
        button.on_click(lambda _, name=name: self._do(lambda: self.controller.play(name), f"playing {name}"))

    def _build_teach(self, gui) -> None:
        gui.add_markdown("Torque off the joints to move by hand (their switches above), then capture.")
        limp_all = gui.add_button("all joints limp")
        limp_all.on_click(lambda _: self._set_all_torque(False))
        hold_all = gui.add_button("all joints torque on")
        hold_all.on_click(lambda _: self._set_all_torque(True))
        self._capture_from = gui.add_dropdown("capture from", ("measured", "commanded"), initial_value="measured",
                                              hint="measured: what the servos read (gravity sag baked in)")
        self._pose_name = gui.add_text("pose name", initial_value="pose1")
        gui.add_button("capture pose").on_click(lambda _: self._do(self._capture_pose, None))
        self._key_time = gui.add_number("key time s", initial_value=0.0, min=0.0, step=0.1)
        gui.add_button("capture key").on_click(lambda _: self._do(self._capture_key, None))
        self._tolerance = gui.add_number("take tolerance °", initial_value=0.5, min=0.01, max=10.0, step=0.05)
        self._record = gui.add_button("record take", color="orange")
        self._record.on_click(lambda _: self._do(self._toggle_take, None))
        self._book_md = gui.add_markdown(self._book_summary())
        target = str(self.show_path) if self.show_path else "(no --show file: cannot save)"
        save = gui.add_button("save show", color="blue", hint=f"write {target}, keeping a .bak")
        save.on_click(lambda _: self._do(self._save, None))

    def _set_all_torque(self, on: bool) -> None:
        self._do(lambda: self.controller.torque(None, on), f"every joint torque {'on' if on else 'off'}")
        for box in self._torque.values():
            box.value = on

    # --- teach -------------------------------------------------------------------------
    def _moved_joints(self) -> list[str]:
        """The limp joints (moved by hand), or every joint when none is limp."""
        limp = self.controller.limp
        names = [n for n, off in zip(self.rig.joint_names, limp) if off]
        return names or list(self.rig.joint_names)

    def _in_range(self, angles: np.ndarray, joints: list[str]) -> tuple[np.ndarray, str]:
        """Angles clipped into the joints' ranges (a hand can push a limp joint past them), and a note."""
        lim = self.controller.limits
        clipped = np.clip(angles, lim.lower, lim.upper)
        over = np.degrees(np.abs(angles - clipped).max(axis=0) if angles.ndim == 2 else np.abs(angles - clipped))
        past = [f"{n} {over[self.rig.joint_index(n)]:.1f}°" for n in joints if over[self.rig.joint_index(n)] > 0.05]
        return clipped, (f" (held at the range end: {', '.join(past)} past it)" if past else "")

    def _capture_pose(self) -> str:
        name = self._pose_name.value.strip()
        if not name:
            raise ValueError("give the pose a name")
        joints = self._moved_joints()
        present, note = self._in_range(self._captured(), joints)
        self.book.capture_pose(name, present, joints=joints)
        pose = np.full(self.rig.n_joints, np.nan)
        for joint, deg in self.book.poses[name].items():
            pose[self.rig.joint_index(joint)] = math.radians(deg)
        self.controller.poses[name] = pose
        if name not in self._pose_buttons:
            self._add_pose_button(name)
        return f"captured pose {name}{note}"

    def _capture_key(self) -> str:
        t = float(self._key_time.value)
        joints = self._moved_joints()
        present, note = self._in_range(self._captured(), joints)
        self.book.capture_key(t, present, joints=joints)
        self._key_time.value = round(t + 1.0, 3)
        return f"key at {t:g} s for {', '.join(joints)}{note}"

    def _captured(self) -> np.ndarray:
        state = self.controller.state()
        return state.command if self._capture_from.value == "commanded" else state.present

    def _toggle_take(self) -> str:
        if not self.controller.recording:
            self.controller.start_take()
            self._record.label = "stop recording"
            return "recording…"
        t, angles = self.controller.end_take()
        self._record.label = "record take"
        if len(t) < 2:
            return "take too short"
        start = float(self._key_time.value)
        joints = self._moved_joints()
        angles, note = self._in_range(angles, joints)
        keys = self.book.add_take(t + start, angles, joints=joints, tol_deg=float(self._tolerance.value))
        self._key_time.value = round(start + float(t[-1]), 3)
        return (f"take of {t[-1]:.1f} s at {start:g} s, {len(t)} samples: "
                + ", ".join(f"{joint} {n} keys" for joint, n in keys.items()) + note)

    def _save(self) -> str:
        if self.show_path is None:
            raise ValueError("no show file: start the desk with --show FILE to save")
        self.book.save(self.show_path)
        self._load_show_into_controller()
        self.timeline.reload()
        return f"saved {self.show_path} (previous kept as {self.show_path.name}.bak)"

    def _book_summary(self) -> str:
        """What the show being taught holds: its poses and each track's key count."""
        if self.book is None:
            return ""
        tracks = {name: len(self.book.keys(name)) for name in self.rig.joint_names}
        keyed = ", ".join(f"{n} {k}" for n, k in tracks.items() if k) or "none"
        poses = ", ".join(self.book.poses) or "none"
        return f"poses: {poses}  \nkeys: {keyed}"

    def _do(self, action, message) -> None:
        """Run a page action; its outcome (or its error, on one line) goes to the status line."""
        try:
            out = action()
            self._message = out if isinstance(out, str) else (message or "")
        except Exception as exc:  # a page button must not kill the desk; the puppeteer reads why
            log.warning("desk: %s", exc)
            self._message = f"**not done:** {exc}"
        if self.book is not None and getattr(self, "_book_md", None) is not None:
            self._book_md.content = self._book_summary()

    # --- 3-D scene -----------------------------------------------------------------------
    def _build_scene(self) -> None:
        from skin_preview.shell import shell_for

        from controller.live.desk_scene import add_studio

        self.shell = shell_for(self.rig)
        faces = np.asarray(self.shell.faces, dtype=np.uint32)
        rest = np.asarray(self.shell.vertices, dtype=np.float32)
        scene = self.server.scene
        self._shell_mesh = scene.add_mesh_simple("/shell", rest, faces, color=SHELL_COLOR, cast_shadow=True,
                                                 receive_shadow=True)
        self._ghost_mesh = scene.add_mesh_simple("/ghost", rest, faces, color=GHOST_COLOR, opacity=0.3,
                                                 cast_shadow=False, receive_shadow=False)
        self._shown = {"present": None, "command": None}
        self._reach = self._reach_points()
        add_studio(scene, self.rig, self._reach)
        frame = self.server.gui.add_button("frame puppet", hint="point every page's camera at the puppet")
        frame.on_click(lambda _: self._do(self._frame_puppet, None))
        self._frame_puppet()

    def _reach_points(self) -> np.ndarray:
        """Points (N, 3) the camera frames: the shell at rest and in each of the desk's poses, so a button's
        pose (an arm raised "up") stays in the picture."""
        from skin_preview.camera import framing_points

        poses = [np.zeros(self.rig.n_joints)] + [np.nan_to_num(np.asarray(p, dtype=float))  # NaN: left at rest
                                                 for p in self.controller.poses.values()]
        return framing_points(self.rig, self.shell, np.array(poses))

    def _frame_puppet(self) -> str:
        from controller.live.desk_scene import frame_cameras

        present = getattr(self._shell_mesh, "vertices", None)
        points = self._reach if present is None else np.concatenate([self._reach, np.asarray(present, float)])
        frame_cameras(self.server, self.rig, points)
        return "framed the puppet"

    def _update_mesh(self, key: str, mesh, angles: np.ndarray) -> None:
        last = self._shown[key]
        if last is not None and np.abs(angles - last).max() <= SHELL_MOVE_RAD:
            return
        from skin_preview.shell import deform

        mesh.vertices = deform(self.shell, self.rig, angles, "dqs").astype(np.float32)
        self._shown[key] = angles.copy()

    # --- refresh -------------------------------------------------------------------------
    def _refresh_loop(self) -> None:
        period, next_present = 1.0 / REFRESH_HZ, 0.0
        while not self._halt.wait(period):
            try:
                state = self.controller.state()
                now = time.monotonic()
                if now >= next_present:
                    next_present = now + PRESENT_EVERY_S
                    self._refresh_readouts(state)
                if self._want_shell:
                    self._update_mesh("present", self._shell_mesh, np.asarray(state.present, dtype=float))
                    self._update_mesh("command", self._ghost_mesh, np.asarray(state.command, dtype=float))
                self._sync_sliders()
                self.counts["refreshes"] += 1
            except Exception:  # keep the page alive; the log says what went wrong
                log.exception("desk: refresh failed")

    def _refresh_readouts(self, state) -> None:
        for j, number in self._present.items():
            value = round(math.degrees(float(state.present[j])), 1)
            if number.value != value:
                number.value = value
        limp = state.limp if state.limp is not None else np.zeros(self.rig.n_joints, dtype=bool)
        for j, box in self._torque.items():
            if box.value == bool(limp[j]):  # someone else (OSC, STOP, resume) changed it
                box.value = not bool(limp[j])
        mode = state.mode + (" · holding (no input)" if state.watchdog and state.mode == "live" else "")
        extra = f" · playing {state.playing}" if state.playing else ""
        extra += " · **recording**" if state.recording else ""
        status = f"**{mode}**{extra} · t {state.t_s:.1f} s · late ticks {state.late_ticks}"
        problems = problems_summary(state.input_problems)  # OSC / MIDI inputs turned away or clamped
        if problems:
            status += f"\n\ninputs {problems}"
        if self._message:
            status += f"\n\n{self._message}"
        if self._status.content != status:
            self._status.content = status
        lines = alarm_lines(self.rig, state.alarms) + ([f"- fault: {state.fault}"] if state.fault else [])
        lines += self._warm_lines(state)
        alarms = "### ⚠ alarms\n" + "\n".join(lines) if lines else ""
        if self._alarms.content != alarms:
            self._alarms.content = alarms

    def _warm_lines(self, state) -> list[str]:
        """Servos within WARM_MARGIN_C of the rig's fault temperature: a warning before the fault."""
        temps = state.temperature_c
        if temps is None:
            return []
        limit = self.rig.max_temperature_c
        warm = [(n, t) for n, t in zip(self.rig.joint_names, temps) if np.isfinite(t) and t >= limit - WARM_MARGIN_C]
        return [f"- {n}: warm, {t:.0f} °C (faults at {limit:g} °C)" for n, t in warm if n not in state.alarms]


def alarm_lines(rig, alarms: dict[str, str]) -> list[str]:
    """The alarms (joint name -> latched error) as markdown lines, joint order; under a heading per bus where the
    rig has several, so a bus that went (every joint on it at once) reads as one block."""
    order = [name for name in rig.joint_names if name in alarms] + [n for n in alarms if n not in rig.joint_names]
    if len(rig.bus_names) == 1:
        return [f"- **{name}**: {alarms[name]}" for name in order]
    bus_of = {j.name: j.servo.bus for j in rig.joints}
    lines = []
    for bus in rig.bus_names + ("",):
        names = [name for name in order if bus_of.get(name, "") == bus]
        if names:
            lines.append(f"**bus {bus}**" if bus else "**other**")
            lines += [f"- **{name}**: {alarms[name]}" for name in names]
    return lines
