"""A virtual Dynamixel bus: emulated servos behind a pseudo-terminal that dynamixel_sdk opens like a U2D2.

Data form: a `VirtualBus` owns one emulator process. ``bus.port`` is the slave side of a
pseudo-terminal (``/dev/pts/N``, raw mode); the process reads the master side, cuts the
bytes into packets with `protocol.PacketParser` (a partial packet is dropped after the
inter-byte timeout), answers with a `sim.servo_emulator.ServoBank` and steps the servos'
motion in real time, every ``step_s`` (1 ms). The test or CLI in this process talks to it
over a pipe: ``bus.servo(1).read(Item.GOAL_POSITION)``,
``bus.move_by_hand(1, 2100)``, ``bus.drop_replies(1)``, ``bus.inject("heat", 1, 90)``.

Why a process, and how it starts: dynamixel_sdk's ``rxPacket`` busy-waits, so an emulator
thread would fight it for the GIL and answer late. The process is a fresh interpreter
(``sys.executable -c ...``, spawn semantics) started with `subprocess`, its end of a
socketpair passed as the only inherited fd and wrapped in a
`multiprocessing.connection.Connection`. Not "fork": a forked child inherits every fd of
the parent (other buses' pseudo-terminals, open serial ports: an inherited copy keeps a
port open after its owner closed it) and forking a process with threads is unsafe. Not
multiprocessing's "spawn" start method either: it re-runs the parent's ``__main__`` script
in the child, so a script without an ``if __name__ == "__main__":`` guard would start
buses without end. The child creates the pseudo-terminal itself, so the parent holds no fd
of it, and keeps the slave side open too, so the master never reads EIO while the host
closes and reopens the port. It ignores SIGINT (Ctrl-C is the parent's to handle) and
exits when the pipe closes, so it cannot outlive its parent.

Wire timing (``wire_timing=True``): the bus is one half-duplex wire, busy with one packet at
a time. The host's bytes take the wire when they arrive or when it is next free (a Sync Write
the host sent just before a read still holds it: 10 bits a byte at the host's baud rate); a
reply follows the instruction's last byte after the servo's Return Delay Time, takes its own
bytes' time (each servo of a sync read after the one before), and is visible to the host
``latency_ms`` after its last byte (the USB adapter's latency timer, once per reply; 0 by
default, 16 on an unconfigured FTDI). So a cycle of Sync Write + Fast Sync Read takes
(write + read + reply bytes) x 10 / baud + latency, the limit ``tests/benchmarks/bench_bus.py``
measures against. A delay fault holds its reply back without keeping the wire busy for the
next instruction. Without wire timing replies are written as soon as they exist (plus
``latency_ms``). The host's baud rate is read from the pseudo-terminal's termios: servos set
to another rate do not hear, as on a real bus.

The loop spends little time on its own: the servos' present values are worked out only when
read (`sim.servo_emulator`), a motion step is put off while a reply is about to be due (its
time is made up on the next step), and the last ``SPIN_S`` before a reply's due time is
spent polling rather than in a timed sleep that would wake up late (only before the last reply
of a Sync Read's train: the host is still reading the ones before).

Start one with ``with VirtualBus({1: "XM430-W350"}) as bus:`` or
``VirtualBus.from_rig(rig)``; close it with the ``with`` block or `close` (never
``__del__``). `main` is ``puppetrig emulate RIG``.
"""

from __future__ import annotations

import gc
import heapq
import logging
import os
import pickle
import selectors
import signal
import socket
import subprocess
import sys
import termios
import threading
import time
import traceback
import tty
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

from controller.dynamixel import protocol
from controller.dynamixel.protocol import INTER_BYTE_TIMEOUT_S
from controller.dynamixel.tables import Item

from sim.servo_emulator import Command, ServoBank, bank_from_models

__all__ = [
    "FAULTS",
    "ServoHandle",
    "VirtualBus",
    "VirtualBusError",
]

log = logging.getLogger(__name__)

DEFAULT_BAUD = 1_000_000
DEFAULT_STEP_S = 1e-3
BITS_PER_BYTE = 10  # start bit, 8 data bits, stop bit
START_TIMEOUT_S = 30.0  # a spawned interpreter on a loaded CI machine
CALL_TIMEOUT_S = 10.0
# Waking from a timed sleep is late by 15-30 us with the timer slack at 1 us (70-100 us at Linux's
# default 50 us), more on a busy machine; the last SPIN_S before a reply's due time is spent
# polling instead, so wire timing is not longer than asked.
SPIN_S = 0.15e-3
PR_SET_TIMERSLACK, TIMER_SLACK_NS = 29, 1000
# A motion step (Python, all servos) is not started this close to a reply's due time, on top of
# its own measured cost, so that it cannot make the reply late; it runs just after the reply.
STEP_GUARD_S = 0.1e-3
MAX_STEP_DEFER_S = 5e-3  # ... but a step never waits longer than this past its time
MAX_STEP_COST_S = 1e-3  # a step that took longer was preempted, not slow: the guard does not grow past it
CLOSE_TIMEOUT_S = 2.0
EMULATOR_NICE = -10
_MAX_PENDING_BYTES = 1 << 16  # replies nobody reads are dropped past this

# Bank methods the parent may call (inject and friends), and servo methods.
FAULTS = ("drop_replies", "corrupt_next_crc", "delay_replies", "clear_faults", "vanish", "reappear",
          "raise_hardware_error", "heat")
_BANK_CALLS = frozenset(FAULTS) | {"set_present_position_ticks", "set_state", "commands", "stats"}
_SERVO_CALLS = frozenset({"read", "write", "read_bytes", "write_bytes", "reboot", "factory_reset",
                          "set_present_position_ticks", "raise_hardware_error", "heat", "command", "snapshot"})

# termios speed constant -> bits per second, for the rates this platform has.
_SPEEDS: dict[int, int] = {
    getattr(termios, f"B{bps}"): bps
    for bps in (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000,
                1152000, 1500000, 2000000, 2500000, 3000000, 3500000, 4000000)
    if hasattr(termios, f"B{bps}")
}


class VirtualBusError(RuntimeError):
    """The emulator process failed to start, died, or stopped answering its control pipe."""


@dataclass(frozen=True)
class _Config:
    models: dict[int, str]
    positions_ticks: dict[int, float]
    baud: int
    wire_timing: bool
    latency_s: float
    step_s: float
    motion: Callable[[ServoBank], Any] | None


# --- The emulator process ---------------------------------------------------------------------------------
def _child_main(fd: int) -> None:
    """Entry point of the emulator process: ``python -c "...; _child_main(FD)"``, FD its end of the pipe."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's; it closes us over the pipe
    try:
        # Servos are hardware of their own: on a busy machine the emulator should still answer
        # within dynamixel_sdk's 34 ms. Only where allowed (root, CAP_SYS_NICE); else as is.
        os.setpriority(os.PRIO_PROCESS, 0, EMULATOR_NICE)
    except OSError:
        pass
    _tighten_timer_slack()
    conn = Connection(fd)
    code = 0
    try:
        config = _Config(**conn.recv())
    except (EOFError, OSError):
        os._exit(0)  # the parent went away before sending the configuration
    try:
        _serve(conn, config)
    except BaseException:
        traceback.print_exc()
        code = 1
    # Skip interpreter teardown (numpy, pydantic: ~0.1 s); every fd is closed already.
    sys.stderr.flush()
    os._exit(code)


def _tighten_timer_slack() -> None:
    """Linux: wake from timed sleeps within microseconds, not the default 50 us of slack (so the
    spin before a reply is due can be short). Elsewhere, or where it fails, nothing changes."""
    try:
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_TIMERSLACK, TIMER_SLACK_NS, 0, 0, 0)
    except (OSError, AttributeError):
        pass


def _serve(conn, config: _Config) -> None:
    """Make the pseudo-terminal, report its path, serve until told to stop (or the parent is gone)."""
    master = slave = -1
    try:
        master, slave = os.openpty()
        tty.setraw(slave)
        os.set_blocking(master, False)
        path = os.ttyname(slave)
        bank = bank_from_models(config.models, config.positions_ticks, baud_bps=config.baud)
        if config.motion is not None:
            bank.motion = config.motion(bank)
        protocol.warm_up()
        # The imports left ~40k objects for the cyclic collector; a full pass over them stalls the
        # loop ~10 ms (more on a busy machine). Freeze them: the loop's own garbage is acyclic.
        gc.collect()
        gc.freeze()
    except Exception:
        conn.send(("failed", traceback.format_exc()))
        for fd in (master, slave):
            if fd >= 0:
                os.close(fd)
        conn.close()
        return
    try:
        conn.send(("ready", path))
        _Server(conn, master, bank, config).run()
    finally:
        os.close(master)
        os.close(slave)
        conn.close()


@dataclass(order=True)
class _Pending:
    due_s: float
    seq: int
    data: bytes = field(compare=False)


class _Server:
    """The emulator's loop: bytes from the host, replies at their due times, motion steps, control calls."""

    def __init__(self, conn, master: int, bank: ServoBank, config: _Config):
        self.conn, self.master, self.bank, self.config = conn, master, bank, config
        self.pending: list[_Pending] = []
        self.seq = 0
        self.last_rx_s = 0.0
        self.wire_free_s = 0.0  # wire timing: when the last packet on the wire ends
        self.step_cost_s = 0.0  # a motion step's recent cost (the largest, decaying)
        self.counters = {"bytes_in": 0, "bytes_out": 0, "replies": 0, "steps": 0, "dropped_bytes": 0,
                         "max_step_gap_s": 0.0, "late_s_total": 0.0}

    def run(self) -> None:
        # select(2) sleeps to the microsecond; epoll and poll round their timeout up to a whole millisecond.
        selector = selectors.SelectSelector()
        selector.register(self.master, selectors.EVENT_READ, "bus")
        selector.register(self.conn, selectors.EVENT_READ, "control")
        step_s = self.config.step_s
        last_step = time.monotonic()
        next_step = last_step + step_s
        try:
            while True:
                now = time.monotonic()
                deadline = next_step
                if self.pending:
                    due = self.pending[0].due_s
                    if due <= next_step or self._reply_due_soon(now, now - next_step):
                        deadline = due  # the step waits for the reply
                if self.bank.parser.pending:
                    deadline = min(deadline, self.last_rx_s + INTER_BYTE_TIMEOUT_S + 1e-4)
                timeout = deadline - now
                if len(self.pending) > 1:
                    # A train of replies (a Sync Read's, one per servo): sleep to each, a wake-up late at
                    # most; the host reads on, and only the last, which it waits for, is polled for.
                    timeout = min(timeout, self.pending[0].due_s - now)
                elif self.pending and self.pending[0].due_s - now < SPIN_S:
                    timeout = 0.0  # a reply is due: poll, so it goes out on time rather than a wake-up late
                elif self.pending:
                    timeout = min(timeout, self.pending[0].due_s - now - SPIN_S)
                for key, _ in selector.select(max(timeout, 0.0)):
                    if key.data == "bus":
                        self._read_bus()
                    elif not self._control():
                        return
                now = time.monotonic()
                if self.bank.parser.pending and now - self.last_rx_s > INTER_BYTE_TIMEOUT_S:
                    self._schedule(self.bank.poll(now), now, 0)
                self._flush(now)
                if now >= next_step and not self._reply_due_soon(now, now - next_step):
                    gap = now - last_step
                    self.counters["max_step_gap_s"] = max(self.counters["max_step_gap_s"], gap)
                    self.bank.step(gap)
                    self.counters["steps"] += 1
                    cost = min(time.monotonic() - now, MAX_STEP_COST_S)  # a preemption is not the step's
                    self.step_cost_s = max(cost, 0.9 * self.step_cost_s)
                    last_step = now
                    next_step = now + step_s
        finally:
            selector.close()

    def _reply_due_soon(self, now: float, overdue_s: float) -> bool:
        # Put the motion step off: a reply is due before the step would be done.
        if not self.pending or overdue_s > MAX_STEP_DEFER_S:
            return False
        return self.pending[0].due_s - now < SPIN_S + STEP_GUARD_S + self.step_cost_s

    # --- the wire ---------------------------------------------------------------------------------------
    def _host_baud(self) -> int | None:
        try:
            return _SPEEDS.get(termios.tcgetattr(self.master)[5])
        except termios.error:
            return None

    def _read_bus(self) -> None:
        try:
            data = os.read(self.master, 65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:  # EIO: no slave open (cannot happen while we hold one); do not spin
            time.sleep(1e-3)
            return
        now = time.monotonic()
        self.last_rx_s = now
        self.counters["bytes_in"] += len(data)
        baud = self._host_baud()
        self._schedule(self.bank.receive(data, now, baud_bps=baud), now, len(data), baud)
        self._flush(time.monotonic())

    def _schedule(self, replies, now: float, instruction_bytes: int, baud: int | None = None) -> None:
        config = self.config
        byte_s = BITS_PER_BYTE / (baud or config.baud)
        if config.wire_timing:
            # The bytes just read were sent when we saw them, or queue behind what is on the wire.
            cursor = max(now, self.wire_free_s) + instruction_bytes * byte_s
            self.wire_free_s = cursor
        if not replies:
            return
        held = 0.0  # delay faults so far: they hold replies back, not the wire for what comes next
        for reply in replies:
            if config.wire_timing:
                start = cursor + reply.return_delay_s
                held += reply.extra_delay_s
                cursor = start + len(reply.data) * byte_s
                self.wire_free_s = cursor
                due = cursor + held + config.latency_s
            else:
                due = now + reply.extra_delay_s + config.latency_s
            self.seq += 1
            heapq.heappush(self.pending, _Pending(due, self.seq, reply.data))
            self.counters["replies"] += 1

    def _flush(self, now: float) -> None:
        while self.pending and self.pending[0].due_s <= now:
            item = self.pending[0]
            self.counters["late_s_total"] += now - item.due_s
            try:
                n = os.write(self.master, item.data)
            except BlockingIOError:
                n = 0
            except OSError:
                n = len(item.data)  # the host side is gone; nothing to deliver to
            self.counters["bytes_out"] += n
            if n < len(item.data):
                item.data = item.data[n:]
                if sum(len(p.data) for p in self.pending) > _MAX_PENDING_BYTES:
                    self.counters["dropped_bytes"] += len(heapq.heappop(self.pending).data)
                return  # the host's input queue is full; retry on the next turn
            heapq.heappop(self.pending)

    # --- the control pipe -------------------------------------------------------------------------------
    def _control(self) -> bool:
        try:
            message = self.conn.recv()
        except (EOFError, OSError):
            return False  # the parent is gone
        if message[0] == "close":
            self.conn.send(("closed", None))
            return False
        _, target, name, args, kwargs = message
        try:
            if target is None:
                if name not in _BANK_CALLS:
                    raise AttributeError(f"the virtual bus has no call {name!r}")
                result = self.stats() if name == "stats" else getattr(self.bank, name)(*args, **kwargs)
            else:
                if name not in _SERVO_CALLS:
                    raise AttributeError(f"a virtual servo has no call {name!r}")
                servo = self.bank.servo(target)
                result = _snapshot(servo) if name == "snapshot" else getattr(servo, name)(*args, **kwargs)
            reply = ("ok", result)
        except Exception as exc:  # the caller's mistake, reported back to it
            reply = ("error", exc)
        try:
            self.conn.send(reply)
        except Exception as exc:  # an unpicklable result or exception
            self.conn.send(("error", VirtualBusError(f"{name}: {type(exc).__name__}: {exc}")))
        return True

    def stats(self) -> dict[str, Any]:
        return {**self.counters, "packets": self.bank.packets, "rejected": self.bank.rejected,
                "bytes_discarded": self.bank.parser.bytes_discarded}


def _snapshot(servo) -> dict[str, Any]:
    return {"id": servo.id, "model": servo.model_name, "connected": servo.connected,
            "position_ticks": servo.position_ticks, "velocity_ticks_s": servo.velocity_ticks_s,
            "torque_on": servo.torque_on, "hardware_error": servo.hardware_error,
            "temperature_c": servo.temperature_c, "registered": servo.registered}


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
        """Write as a Write instruction would (raises sim.servo_emulator.Refused as the servo refuses)."""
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
    """

    def __init__(self, servos: Mapping[int, str], *, positions_ticks: Mapping[int, float] | None = None,
                 baud: int = DEFAULT_BAUD, wire_timing: bool = False, latency_ms: float = 0.0,
                 step_s: float = DEFAULT_STEP_S, motion: Callable[[ServoBank], Any] | None = None,
                 start_timeout_s: float = START_TIMEOUT_S):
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
        self._config = _Config(dict(servos), dict(positions_ticks or {}), int(baud), bool(wire_timing),
                               latency_ms / 1000.0, float(step_s), motion)
        self._start_timeout_s = start_timeout_s
        self._process = None
        self._conn = None
        self._port: str | None = None
        self._lock = threading.Lock()

    @classmethod
    def from_rig(cls, rig, **kwargs) -> VirtualBus:
        """The rig's servos (ids and models from its joints), each horn at its joint's zero_ticks
        (the puppet at rest), at the rig's bus baud rate unless ``baud`` is given."""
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
                [sys.executable, "-c", f"import sim.virtual_bus as m; m._child_main({child_fd})"],
                pass_fds=(child_fd,), env=env, cwd=os.getcwd(), stdin=subprocess.DEVNULL,
                stdout=subprocess.DEVNULL)
        except BaseException:
            parent_sock.close()
            raise
        finally:
            child_sock.close()
        self._process = process
        self._conn = conn = Connection(parent_sock.detach())
        try:
            # A plain dict, not _Config: run as ``python -m sim.virtual_bus`` this module is __main__,
            # and its classes would not unpickle in the child by that name.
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

    def stats(self) -> dict[str, Any]:
        """Counters: packets, rejected, bytes_in, bytes_out, replies, steps, max_step_gap_s, ..."""
        return self._call(None, "stats")
