"""Inputs for live puppeteering: OSC over UDP and MIDI control change, both feeding a `LiveController`.

OSC addresses (arguments after the token, when one is set):

    /puppetrig/joint/<name> <deg>    a joint's target in degrees (float or int)
    /puppetrig/pose <name>           move to a pose of the --show file (soft start)
    /puppetrig/stop                  the rig's on_stop now; inputs ignored until /puppetrig/resume
    /puppetrig/resume                accept inputs again from the present pose
    /puppetrig/play <show>           play a show of the --show file by its name (soft start first)

Token rule: when a token is set, EVERY message must carry it as its first argument, a string equal
to the token; it is stripped before the address's own arguments are read. A message without it, or
with another first argument, is refused (counted in ``refused``, logged once per sender) and does
nothing, /puppetrig/stop included. Messages are handled one at a time, in arrival order, on one
server thread (python-osc's BlockingOSCUDPServer in a thread rather than ThreadingOSCUDPServer,
whose thread per datagram could apply an older slider value after a newer one).

MIDI map (YAML, degrees; channels 1..16 as printed on controllers, mido's 0..15 inside)::

    controls:
      - {channel: 1, cc: 1, joint: shoulder, min_deg: -45, max_deg: 45}
      - {channel: 1, cc: 2, joint: elbow}          # min/max default to the joint's range

A control's value 0..127 maps linearly onto [min_deg, max_deg] (min_deg > max_deg reverses the knob);
both must lie within the joint's range.
"""

from __future__ import annotations

import difflib
import hmac
import logging
import threading
from dataclasses import dataclass
from pathlib import Path

from pydantic import BaseModel, ConfigDict, Field, ValidationError

from kinematics import ConfigError
from kinematics.config import load_yaml, pydantic_problems

log = logging.getLogger(__name__)

PREFIX = "/puppetrig/"
LOOPBACK_HOSTS = ("127.0.0.1", "localhost", "::1")
CC_MAX = 127


# --- OSC -----------------------------------------------------------------------------------------
class OscInput:
    """Routes OSC messages to a LiveController; `start()` serves them on UDP `host:port` (0: any free port).

    `handle(address, *args) -> bool` is the whole routing, callable without a socket. Counters:
    ``handled``, ``refused`` (token), ``bad`` (unknown address, wrong arguments, unknown joint/pose),
    and ``not_yet`` (kept for callers that read it; always 0 now that /puppetrig/play is served).
    """

    def __init__(self, controller, host: str = "127.0.0.1", port: int = 9000, token: str | None = None):
        self.controller = controller
        self.host, self._port = host, int(port)
        self.token = token or None
        self.counts = {"handled": 0, "refused": 0, "bad": 0, "not_yet": 0}
        self._count_lock = threading.Lock()
        self._server = None
        self._thread: threading.Thread | None = None

    def _count(self, key: str) -> bool:
        with self._count_lock:
            self.counts[key] += 1
        return key == "handled"

    def handle(self, address: str, *args) -> bool:
        """Apply one message; True when it was acted on."""
        if self.token is not None:
            if not args or not isinstance(args[0], str) or not hmac.compare_digest(args[0], self.token):
                if self.counts["refused"] == 0:
                    log.warning("osc: refused %s: no token (the first argument must be the token)", address)
                return self._count("refused")
            args = args[1:]
        if not address.startswith(PREFIX):
            return self._bad(address, "not a /puppetrig/ address")
        what = address[len(PREFIX):]
        c = self.controller
        try:
            if what.startswith("joint/") and len(args) == 1 and _is_number(args[0]):
                c.set_joint(what[len("joint/"):], float(args[0]))
            elif what == "pose" and len(args) == 1 and isinstance(args[0], str):
                c.set_pose(args[0])
            elif what == "stop" and not args:
                c.stop()
            elif what == "resume" and not args:
                c.resume()
            elif what == "play" and len(args) == 1 and isinstance(args[0], str):
                c.play(args[0])
            else:
                return self._bad(address, f"unknown address or arguments {args!r}")
        except KeyError as exc:  # unknown joint or pose: the message is wrong, the server goes on
            return self._bad(address, str(exc.args[0]) if exc.args else str(exc))
        return self._count("handled")

    def _bad(self, address: str, why: str) -> bool:
        log.warning("osc: %s: %s", address, why)
        return self._count("bad")

    @property
    def port(self) -> int:
        """The bound UDP port (the real one after `start()` with port 0)."""
        return self._server.server_address[1] if self._server is not None else self._port

    def start(self) -> None:
        from pythonosc.dispatcher import Dispatcher
        from pythonosc.osc_server import BlockingOSCUDPServer

        dispatcher = Dispatcher()
        # python-osc sends a handler's return value back to the client as a reply message; the
        # desk's handler answers nobody, so it is wrapped to return None.
        def no_reply(address: str, *args) -> None:
            self.handle(address, *args)

        dispatcher.set_default_handler(no_reply)
        try:
            self._server = BlockingOSCUDPServer((self.host, self._port), dispatcher)
        except OSError as exc:
            raise ConfigError([f"--osc-port {self._port}: cannot listen on {self.host}: {exc.strerror}; "
                               "choose another port or host"]) from None
        self._thread = threading.Thread(target=self._server.serve_forever, kwargs={"poll_interval": 0.05},
                                        name="puppetrig-osc", daemon=True)
        self._thread.start()

    def close(self) -> None:
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
            self._server = None
        if self._thread is not None:
            self._thread.join(2.0)
            self._thread = None

    def __enter__(self):
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _is_number(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


# --- MIDI ----------------------------------------------------------------------------------------
class _Spec(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)


class ControlSpec(_Spec):
    channel: int = Field(default=1, ge=1, le=16)
    cc: int = Field(ge=0, le=127)
    joint: str = Field(min_length=1)
    min_deg: float | None = None
    max_deg: float | None = None


class MidiMapSpec(_Spec):
    controls: list[ControlSpec] = Field(min_length=1)


@dataclass(frozen=True)
class MidiControl:
    """One knob: channel 0..15 (mido's), cc 0..127, the joint's name, and the degrees of cc 0 and 127."""

    channel: int
    cc: int
    joint: str
    min_deg: float
    max_deg: float

    def degrees(self, value: int) -> float:
        return self.min_deg + (self.max_deg - self.min_deg) * min(max(value, 0), CC_MAX) / CC_MAX


@dataclass(frozen=True)
class MidiMap:
    controls: dict[tuple[int, int], MidiControl]  # (channel 0..15, cc) -> control


def load_midi_map(path: str | Path, rig) -> MidiMap:
    """Read and check a MIDI map against `rig`; every problem is one `ConfigError` line naming the field."""
    path = Path(path)
    data = load_yaml(path)
    try:
        spec = MidiMapSpec.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(pydantic_problems(path.name, exc, MidiMapSpec)) from None
    return midi_map_from_spec(spec, rig, path.name)


def midi_map_from_spec(spec: MidiMapSpec, rig, name: str = "midi map") -> MidiMap:
    import math

    problems, controls = [], {}
    for i, ctl in enumerate(spec.controls):
        where = f"{name}: controls[{i}]"
        if ctl.joint not in rig.joint_names:
            near = difflib.get_close_matches(ctl.joint, rig.joint_names, n=1)
            hint = f"; did you mean {near[0]!r}?" if near else f" (joints: {', '.join(rig.joint_names)})"
            problems.append(f"{where}.joint: no joint {ctl.joint!r} in rig {rig.name}{hint}")
            continue
        joint = rig.joints[rig.joint_names.index(ctl.joint)]
        lo, hi = math.degrees(joint.lower), math.degrees(joint.upper)
        lo_deg = lo if ctl.min_deg is None else ctl.min_deg
        hi_deg = hi if ctl.max_deg is None else ctl.max_deg
        for key, deg in (("min_deg", lo_deg), ("max_deg", hi_deg)):
            if not lo - 1e-9 <= deg <= hi + 1e-9:
                problems.append(f"{where}.{key}: {deg:g} is outside joint {ctl.joint}'s range {lo:g}..{hi:g}; "
                                "give a value inside it")
        if lo_deg == hi_deg:
            problems.append(f"{where}: min_deg and max_deg are both {lo_deg:g}; the knob would do nothing")
        key = (ctl.channel - 1, ctl.cc)
        if key in controls:
            problems.append(f"{where}: channel {ctl.channel} cc {ctl.cc} is mapped twice; keep one")
        controls[key] = MidiControl(ctl.channel - 1, ctl.cc, ctl.joint, lo_deg, hi_deg)
    if problems:
        raise ConfigError(problems)
    return MidiMap(controls)


def apply_midi(message, controller, midi_map: MidiMap) -> bool:
    """Apply one mido Message: a mapped control_change sets its joint; anything else is ignored (False)."""
    if getattr(message, "type", None) != "control_change":
        return False
    ctl = midi_map.controls.get((message.channel, message.control))
    if ctl is None:
        return False
    return controller.set_joint(ctl.joint, ctl.degrees(message.value))


def open_midi_input(port_name: str, controller, midi_map: MidiMap):
    """Open the MIDI input `port_name` and apply its messages from mido's callback thread.

    Needs a mido backend for real ports (python-rtmidi). Returns the port; close it when done.
    """
    import mido

    try:
        return mido.open_input(port_name, callback=lambda msg: apply_midi(msg, controller, midi_map))
    except (OSError, ImportError, ModuleNotFoundError) as exc:
        try:
            names = ", ".join(mido.get_input_names()) or "none"
        except Exception:  # noqa: BLE001 (no backend at all: say so rather than fail again)
            names = "unknown: no MIDI backend (pip install python-rtmidi)"
        raise ConfigError([f"--midi-in {port_name!r}: cannot open: {exc}; inputs: {names}"]) from None
