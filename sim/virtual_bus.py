"""A virtual Dynamixel bus: emulated servos behind a pseudo-terminal that dynamixel_sdk opens like a U2D2.

Data form: a `VirtualBus` owns one emulator process (`sim.emulator_process`). ``bus.port`` is the
slave side of a pseudo-terminal (``/dev/pts/N``, raw mode); the process reads the master side,
answers with a `sim.servo_emulator.ServoBank` and steps the servos' motion in real time, every
``step_s`` (1 ms), with the wire's timing if asked (``wire_timing``, ``latency_ms``: see
`sim.emulator_process`). The test or CLI in this process talks to it over a pipe:
``bus.servo(1).read(Item.GOAL_POSITION)``, ``bus.move_by_hand(1, 2100)``, ``bus.drop_replies(1)``,
``bus.inject("heat", 1, 90)``.

Why a process, and how it starts: dynamixel_sdk's ``rxPacket`` busy-waits, so an emulator
thread would fight it for the GIL and answer late. The process is a fresh interpreter
(``sys.executable -c ...``, spawn semantics) started with `subprocess`, its end of a
socketpair passed as the only inherited fd and wrapped in a
`multiprocessing.connection.Connection`. Not "fork": a forked child inherits every fd of
the parent (other buses' pseudo-terminals, open serial ports: an inherited copy keeps a
port open after its owner closed it) and forking a process with threads is unsafe. Not
multiprocessing's "spawn" start method either: it re-runs the parent's ``__main__`` script
in the child, so a script without an ``if __name__ == "__main__":`` guard would start
buses without end. The child makes the pseudo-terminal itself, so the parent holds no fd of
it, and exits when the pipe closes (`sim.emulator_process`). It runs in a session (and process
group) of its own: a SIGTERM or Ctrl-C to the parent's group (``timeout``, systemd, a terminal)
reaches only the parent, whose stop (brake, the rig's on_stop) still has servos to talk to; the
emulator goes when the parent closes the pipe, or dies.

Start one with ``with VirtualBus({1: "XM430-W350"}) as bus:`` or
``VirtualBus.from_rig(rig)``; close it with the ``with`` block or `close` (never
``__del__``). ``puppetrig emulate RIG`` (``controller/cli/emulate.py``) serves one until Ctrl-C.
"""

from __future__ import annotations

import logging
import os
import pickle
import socket
import subprocess
import sys
import threading
from collections.abc import Callable, Mapping
from multiprocessing.connection import Connection
from typing import Any

from controller.dynamixel.tables import Item

from sim.emulator_process import FAULTS, EmulatorConfig, VirtualBusError
from sim.servo_emulator import ServoBank, bank_from_models
from sim.servo_profile import Command

__all__ = [
    "FAULTS",
    "ServoHandle",
    "VirtualBus",
    "VirtualBusError",
]

log = logging.getLogger(__name__)

DEFAULT_BAUD = 1_000_000
DEFAULT_STEP_S = 1e-3
START_TIMEOUT_S = 30.0  # a spawned interpreter on a loaded CI machine
CALL_TIMEOUT_S = 10.0
CLOSE_TIMEOUT_S = 2.0


def _one_bus(rig, bus: str | None):
    """The rig's share on `bus` (`Rig.on_bus`); a ConfigError (one line) where it names none of the rig's buses."""
    from kinematics import ConfigError

    if bus not in rig.bus_names:
        which = "name the one to serve" if bus is None else f"{bus!r} is not one of them"
        raise ConfigError([f"{rig.path.name}: buses: rig {rig.name} has {len(rig.bus_names)} buses "
                           f"({', '.join(rig.bus_names)}), and a virtual bus serves one bus: {which} "
                           "(`--backend mock` serves each on its own)"])
    return rig.on_bus(bus) if len(rig.bus_names) > 1 else rig


# --- The parent's handle ------------------------------------------------------------------------------------
class ServoHandle:
    """One emulated servo seen from the parent: its table, directly (no bus traffic)."""

    def __init__(self, bus: VirtualBus, id: int):
        self._bus, self.id = bus, id

    def __repr__(self) -> str:
        return f"ServoHandle(id={self.id})"

    def _call(self, name: str, *args, **kwargs):
        return self._bus._call(self.id, name, *args, **kwargs)

    def read(self, item: Item) -> int:
        """Raw value of ``item`` (signed items decoded)."""
        return self._call("read", Item(item))

    def write(self, item: Item, value: int) -> None:
        """Set ``item`` directly: no access or limit checks, same side effects as a bus write."""
        self._call("write", Item(item), int(value))

    def read_bytes(self, address: int, length: int) -> bytes:
        return self._call("read_bytes", address, length)

    def write_bytes(self, address: int, data: bytes) -> None:
        """Write as a Write instruction would (raises sim.servo_table.Refused as the servo refuses)."""
        self._call("write_bytes", address, bytes(data))

    def reboot(self) -> None:
        self._call("reboot")

    def factory_reset(self, option: int) -> None:
        self._call("factory_reset", option)

    def set_present_position_ticks(self, ticks: float) -> None:
        self._call("set_present_position_ticks", ticks)

    def raise_hardware_error(self, bits: int) -> None:
        self._call("raise_hardware_error", int(bits))

    def heat(self, temperature_c: float) -> None:
        self._call("heat", temperature_c)

    def command(self) -> Command:
        return self._call("command")

    def snapshot(self) -> dict[str, Any]:
        """id, model, connected, position_ticks, velocity_ticks_s, torque_on, hardware_error, ..."""
        return self._call("snapshot")


class VirtualBus:
    """Emulated X-series servos on a pseudo-terminal, served by a child process.

    servos : {id: model name}. positions_ticks : {id: ticks} where each horn starts
    (default mid-turn). baud : the servos' Baud Rate, in bps (default 1 Mbit/s).
    wire_timing : replies take as long as on a real bus (bytes at the baud rate, Return
    Delay Time). latency_ms : added to every reply (a USB adapter's latency timer).
    step_s : motion step. motion : a picklable callable ``motion(bank) -> Motion``, run in
    the child (e.g. a MuJoCo model driving the servos); default the trapezoidal profile.
    record_wire : keep every chunk of bytes in and out with its time, for `wire_log` (tests).
    """

    def __init__(self, servos: Mapping[int, str], *, positions_ticks: Mapping[int, float] | None = None,
                 baud: int = DEFAULT_BAUD, wire_timing: bool = False, latency_ms: float = 0.0,
                 step_s: float = DEFAULT_STEP_S, motion: Callable[[ServoBank], Any] | None = None,
                 start_timeout_s: float = START_TIMEOUT_S, record_wire: bool = False):
        if not servos:
            raise ValueError("a virtual bus needs at least one servo: {id: model name}")
        if latency_ms < 0 or step_s <= 0:
            raise ValueError(f"latency_ms {latency_ms} must be >= 0 and step_s {step_s} > 0")
        unknown = set(positions_ticks or {}) - set(servos)
        if unknown:
            raise ValueError(f"positions_ticks names servo ids {sorted(unknown)} that are not on the bus")
        # Refuse bad input here, with a plain ValueError, rather than in the child.
        bank_from_models(dict(servos), dict(positions_ticks or {}), baud_bps=baud)
        if motion is not None:
            try:
                pickle.dumps(motion)
            except Exception as exc:
                raise ValueError(f"motion {motion!r} must be picklable to reach the emulator process "
                                 f"(a module-level function or class): {exc}") from None
        self._config = EmulatorConfig(dict(servos), dict(positions_ticks or {}), int(baud), bool(wire_timing),
                               latency_ms / 1000.0, float(step_s), motion, bool(record_wire))
        self._start_timeout_s = start_timeout_s
        self._process = None
        self._conn = None
        self._port: str | None = None
        self._lock = threading.Lock()

    @classmethod
    def from_rig(cls, rig, bus: str | None = None, **kwargs) -> VirtualBus:
        """The rig's servos (ids and models from its joints), each horn at its joint's zero_ticks
        (the puppet at rest), at the rig's bus baud rate unless ``baud`` is given. A rig of several
        buses (IDs are unique per bus only) names the `bus` to serve; the others need a VirtualBus each."""
        if bus is not None or len(rig.bus_names) > 1:
            rig = _one_bus(rig, bus)
        servos = {j.servo.id: j.servo.model.name for j in rig.joints}
        positions = {j.servo.id: float(j.servo.zero_ticks) for j in rig.joints}
        kwargs.setdefault("baud", rig.bus_baudrate)
        kwargs.setdefault("positions_ticks", positions)
        return cls(servos, **kwargs)

    # --- life cycle -----------------------------------------------------------------------------------
    def start(self) -> VirtualBus:
        if self._process is not None:
            raise VirtualBusError("this virtual bus is already started; use one VirtualBus per `with` block")
        parent_sock, child_sock = socket.socketpair()
        child_fd = child_sock.fileno()
        env = dict(os.environ)
        env["PYTHONPATH"] = os.pathsep.join(p for p in sys.path if p)
        try:
            process = subprocess.Popen(
                [sys.executable, "-c", f"import sim.emulator_process as m; m.child_main({child_fd})"],
                pass_fds=(child_fd,), env=env, cwd=os.getcwd(), stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL, start_new_session=True)
        except BaseException:
            parent_sock.close()
            raise
        finally:
            child_sock.close()
        self._process = process
        self._conn = conn = Connection(parent_sock.detach())
        try:
            # A plain dict, not EmulatorConfig: a class pickles by its module's name, which is __main__
            # where that module runs as a script (``python -m``), and would not unpickle in the child.
            conn.send(vars(self._config).copy())
            if not conn.poll(self._start_timeout_s):
                raise VirtualBusError(f"it did not report within {self._start_timeout_s:g} s")
            kind, value = conn.recv()
        except BaseException as exc:
            self.close()
            if isinstance(exc, (EOFError, OSError, VirtualBusError)):
                raise VirtualBusError(f"the emulator process failed to start ({exc or type(exc).__name__})") from None
            raise
        if kind != "ready":
            self.close()
            raise VirtualBusError(f"the emulator process failed to start:\n{value}")
        self._port = value
        log.info("virtual bus on %s: servos %s", value, sorted(self._config.models))
        return self

    def close(self) -> None:
        """Stop the emulator process and release its pipe; safe to call twice."""
        process, conn = self._process, self._conn
        if process is None:
            return
        try:
            if conn is not None and process.poll() is None:
                try:
                    with self._lock:
                        conn.send(("close",))
                        if conn.poll(CLOSE_TIMEOUT_S):
                            conn.recv()
                except (EOFError, OSError):
                    pass
            try:
                process.wait(CLOSE_TIMEOUT_S)
            except subprocess.TimeoutExpired:
                process.terminate()
                try:
                    process.wait(CLOSE_TIMEOUT_S)
                except subprocess.TimeoutExpired:
                    process.kill()
                    process.wait()
        finally:
            if conn is not None:
                conn.close()
            self._process = self._conn = None
            self._port = None

    def __enter__(self) -> VirtualBus:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @property
    def port(self) -> str:
        """The pseudo-terminal's path, to open with dynamixel_sdk.PortHandler."""
        if self._port is None:
            raise VirtualBusError("the virtual bus is not started; use `with VirtualBus(...) as bus:`")
        return self._port

    @property
    def pid(self) -> int | None:
        """The emulator process's id while it runs."""
        return None if self._process is None else self._process.pid

    @property
    def alive(self) -> bool:
        return self._process is not None and self._process.poll() is None

    @property
    def ids(self) -> list[int]:
        return sorted(self._config.models)

    # --- control ----------------------------------------------------------------------------------------
    def _call(self, target: int | None, name: str, *args, **kwargs):
        if self._conn is None:
            raise VirtualBusError("the virtual bus is not started")
        with self._lock:
            try:
                self._conn.send(("call", target, name, args, kwargs))
                if not self._conn.poll(CALL_TIMEOUT_S):
                    raise VirtualBusError(f"the emulator process did not answer {name} within {CALL_TIMEOUT_S:g} s")
                kind, value = self._conn.recv()
            except (EOFError, OSError) as exc:
                raise VirtualBusError(f"the emulator process is gone ({exc or type(exc).__name__})") from None
        if kind == "error":
            raise value
        return value

    def servo(self, id: int) -> ServoHandle:
        """Servo ``id``'s table, reached directly: ``bus.servo(1).read(Item.GOAL_POSITION)``."""
        return ServoHandle(self, id)

    def inject(self, fault: str, *args, **kwargs) -> None:
        """Inject a fault by name (one of FAULTS), e.g. ``inject("drop_replies", id=1, count=2)``."""
        if fault not in FAULTS:
            raise ValueError(f"unknown fault {fault!r}; use one of {', '.join(FAULTS)}")
        self._call(None, fault, *args, **kwargs)

    def drop_replies(self, id: int | None = None, count: int | None = 1) -> None:
        """The next ``count`` replies (of servo ``id``, or any) are not sent (None: until clear_faults)."""
        self._call(None, "drop_replies", id, count)

    def corrupt_next_crc(self, id: int | None = None, count: int | None = 1) -> None:
        self._call(None, "corrupt_next_crc", id, count)

    def delay_replies(self, delay_s: float, id: int | None = None, count: int | None = 1) -> None:
        self._call(None, "delay_replies", delay_s, id, count)

    def clear_faults(self) -> None:
        self._call(None, "clear_faults")

    def vanish(self, id: int) -> None:
        """Unplug servo ``id``."""
        self._call(None, "vanish", id)

    def reappear(self, id: int) -> None:
        """Plug servo ``id`` back in (it boots: torque off, errors cleared)."""
        self._call(None, "reappear", id)

    def raise_hardware_error(self, id: int, bits: int) -> None:
        self._call(None, "raise_hardware_error", id, int(bits))

    def heat(self, id: int, temperature_c: float) -> None:
        self._call(None, "heat", id, temperature_c)

    def move_by_hand(self, id: int, ticks: float) -> None:
        """A person turns servo ``id``'s horn to ``ticks`` (Present Position's frame)."""
        self._call(None, "set_present_position_ticks", id, ticks)

    def commands(self) -> dict[int, Command]:
        return self._call(None, "commands")

    def wire_log(self) -> list[tuple[float, str, bytes]]:
        """With ``record_wire``: the chunks the emulator read from the host ("in") and wrote to it ("out") since
        the last call, as (time.monotonic() s, direction, bytes), oldest first. The clock is the machine's
        monotonic clock, the same in every process, so two buses' logs share one time line."""
        return self._call(None, "wire_log")

    def stats(self) -> dict[str, Any]:
        """Counters: packets, rejected, bytes_in, bytes_out, replies, steps, max_step_gap_s, ..."""
        return self._call(None, "stats")
