"""The virtual bus's emulator process: a `ServoBank` served on a pseudo-terminal, in real time.

Data form: `child_main(fd)` is the process's entry point (``python -c "...; child_main(FD)"``, FD its
end of a socketpair from `sim.virtual_bus.VirtualBus`). It receives an `EmulatorConfig` as a dict,
makes the pseudo-terminal, reports ``("ready", path)``, and runs an `EmulatorServer`: it reads the
master side, cuts the bytes into packets with `protocol.PacketParser` (a partial packet is dropped
after the inter-byte timeout), answers with a `sim.servo_emulator.ServoBank`, and steps the servos'
motion every ``step_s`` (1 ms). Control messages on the pipe are ``("call", servo id or None, name,
args, kwargs)``, answered ``("ok", result)`` or ``("error", exception)``, and ``("close",)``. Only
the names in `FAULTS`, `BANK_CALLS` and `SERVO_CALLS` may be called.

The child creates the pseudo-terminal itself, so the parent holds no fd of it, and keeps the slave
side open too, so the master never reads EIO while the host closes and reopens the port. It ignores
SIGINT (Ctrl-C is the parent's to handle) and exits when the pipe closes, so it cannot outlive its
parent.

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
read (`sim.emulated_servo`), a motion step is put off while a reply is about to be due (its
time is made up on the next step), and the last ``SPIN_S`` before a reply's due time is
spent polling rather than in a timed sleep that would wake up late (only before the last reply
of a Sync Read's train: the host is still reading the ones before).
"""

from __future__ import annotations

import collections
import gc
import heapq
import os
import selectors
import signal
import sys
import termios
import time
import traceback
import tty
from collections.abc import Callable
from dataclasses import dataclass, field
from multiprocessing.connection import Connection
from typing import Any

from controller.dynamixel import protocol
from controller.dynamixel.protocol import INTER_BYTE_TIMEOUT_S

from sim.servo_emulator import ServoBank, bank_from_models

__all__ = ["BITS_PER_BYTE", "FAULTS", "EmulatorConfig", "EmulatorServer", "VirtualBusError", "child_main"]

BITS_PER_BYTE = 10  # start bit, 8 data bits, stop bit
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
EMULATOR_NICE = -10
_MAX_PENDING_BYTES = 1 << 16  # replies nobody reads are dropped past this

# Bank methods the parent may call (inject and friends), and servo methods.
FAULTS = ("drop_replies", "corrupt_next_crc", "delay_replies", "clear_faults", "vanish", "reappear",
          "raise_hardware_error", "heat")
BANK_CALLS = frozenset(FAULTS) | {"set_present_position_ticks", "set_state", "commands", "stats", "wire_log"}
WIRE_LOG_CHUNKS = 100_000  # record_wire keeps this many chunks, the oldest dropped
SERVO_CALLS = frozenset({"read", "write", "read_bytes", "write_bytes", "reboot", "factory_reset",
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
class EmulatorConfig:
    """What the emulator serves: {id: model name}, {id: ticks} where each horn starts, the servos' baud
    (bps), wire timing on or off, the adapter latency (s), the motion step (s) and a picklable motion
    factory (None: each servo's profile). It crosses the pipe as a plain dict (``vars``)."""

    models: dict[int, str]
    positions_ticks: dict[int, float]
    baud: int
    wire_timing: bool
    latency_s: float
    step_s: float
    motion: Callable[[ServoBank], Any] | None
    record_wire: bool = False  # keep the bytes in and out with their times (`EmulatorServer.wire_log`)


# --- The emulator process ---------------------------------------------------------------------------------
def child_main(fd: int) -> None:
    """Entry point of the emulator process: ``python -c "...; child_main(FD)"``, FD its end of the pipe."""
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
        config = EmulatorConfig(**conn.recv())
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


def _serve(conn, config: EmulatorConfig) -> None:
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
        EmulatorServer(conn, master, bank, config).run(ready=path)
    finally:
        os.close(master)
        os.close(slave)
        conn.close()


@dataclass(order=True)
class _Pending:
    due_s: float
    seq: int
    data: bytes = field(compare=False)


class EmulatorServer:
    """The emulator's loop: bytes from the host, replies at their due times, motion steps, control calls."""

    def __init__(self, conn, master: int, bank: ServoBank, config: EmulatorConfig):
        self.conn, self.master, self.bank, self.config = conn, master, bank, config
        self.pending: list[_Pending] = []
        self.seq = 0
        self.last_rx_s = 0.0
        self.wire_free_s = 0.0  # wire timing: when the last packet on the wire ends
        self.step_cost_s = 0.0  # a motion step's recent cost (the largest, decaying)
        self.counters = {"bytes_in": 0, "bytes_out": 0, "replies": 0, "steps": 0, "dropped_bytes": 0,
                         "max_step_gap_s": 0.0, "late_s_total": 0.0}
        # record_wire: (monotonic s, "in" | "out", bytes) as read from the host and written to it; the clock
        # is the machine's monotonic one, so several buses' logs (and the host's) share a time line.
        self._wire = collections.deque(maxlen=WIRE_LOG_CHUNKS) if config.record_wire else None

    def run(self, ready: str | None = None) -> None:
        """Serve until told to stop; ``ready``: the port's path, reported on the pipe once the loop is about to
        serve (the parent opens the port on it, so nothing it sends waits on our start-up)."""
        # select(2) sleeps to the microsecond; epoll and poll round their timeout up to a whole millisecond.
        selector = selectors.SelectSelector()
        selector.register(self.master, selectors.EVENT_READ, "bus")
        selector.register(self.conn, selectors.EVENT_READ, "control")
        if ready is not None:
            self.conn.send(("ready", ready))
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
        if self._wire is not None:
            self._wire.append((now, "in", data))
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
            if self._wire is not None and n:
                self._wire.append((now, "out", item.data[:n]))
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
                if name not in BANK_CALLS:
                    raise AttributeError(f"the virtual bus has no call {name!r}")
                own = name in ("stats", "wire_log")  # the server's, not the bank's
                result = self._own_call(name) if own else getattr(self.bank, name)(*args, **kwargs)
            else:
                if name not in SERVO_CALLS:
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

    def _own_call(self, name: str):
        return self.stats() if name == "stats" else self.wire_log()

    def wire_log(self) -> list[tuple[float, str, bytes]]:
        """The chunks recorded since the last call (record_wire; [] without it), oldest first; then forgotten."""
        if self._wire is None:
            return []
        chunks = list(self._wire)
        self._wire.clear()
        return chunks

    def stats(self) -> dict[str, Any]:
        return {**self.counters, "packets": self.bank.packets, "rejected": self.bank.rejected,
                "bytes_discarded": self.bank.parser.bytes_discarded}


def _snapshot(servo) -> dict[str, Any]:
    return {"id": servo.id, "model": servo.model_name, "connected": servo.connected,
            "position_ticks": servo.position_ticks, "velocity_ticks_s": servo.velocity_ticks_s,
            "torque_on": servo.torque_on, "hardware_error": servo.hardware_error,
            "temperature_c": servo.temperature_c, "registered": servo.registered}
