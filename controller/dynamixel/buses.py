"""Several buses in one rig: one one-bus backend a bus, their I/O side by side, one tick for them all.

Data form: `BusesBackend(rig, per_bus)`, `per_bus` mapping each of the rig's bus names (`Rig.bus_names`, file
order) to a one-bus backend for the rig's share on that bus (`Rig.on_bus`: a `DynamixelBackend`, or the mock's).
Arrays (J,) are in the rig's joint order, as on one bus; the joints on bus b are `Rig.joints_on(b)` (indices,
rig order), which bus b's backend sees as its own (k,) arrays, in the same order. `dynamixel_backend` picks:
a one-bus rig gets the plain `DynamixelBackend`, the path it always took, with no thread and no cost.

Each bus but the first has a worker thread of its own (its calls in order, one after the other); the caller's
thread does the first bus's share itself. Serial I/O (select, read, write) releases the GIL, so the buses' Sync
Writes and reads are on their wires at the same time; a tick completes when every bus has answered, and the
slowest sets the cycle. The reads (and open, torque, hold, relax) go to the workers; `write_goals` writes each
bus's Sync Write from the calling thread, one after the other, since a Sync Write only hands its bytes to the
port (no reply to wait for): that costs less than waking the workers, and the wires carry them at the same time.
Every call waits for all the buses' work before it returns or raises: no bus is left mid-transaction.

Faults are each bus's backend's (`controller.dynamixel.bus`), named "bus NAME: joint ...", and the rig's
``on_fault`` decides for the whole rig. ``stop``: a fault on any bus is raised (the gravest kind where several
buses fail in one call, every bus's message in it), and the player's ``on_stop`` then goes to every bus that
still answers (`hold` / `relax` try them all before they raise). ``continue``: a faulty joint is in ``errors``
as on one bus, and a bus whose adapter is gone (`ConnectionLost`) is dropped: its joints hold their last
reading and report "bus NAME lost: ..." in ``errors``, while the other buses play on. (On a one-bus rig a lost
adapter stops the show whatever ``on_fault`` says: there is nothing left to play on.)
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable, Mapping

import numpy as np

from kinematics import Rig

from controller.backend import Backend, BackendError, ServoState, joint_mask
from controller.dynamixel.errors import BadReply, ConnectionLost, ServoFault, ServoSilent

__all__ = ["BusesBackend", "dynamixel_backend"]

log = logging.getLogger(__name__)

#: Where several buses fail in one call, the kind raised: the gravest first.
GRAVITY = (ConnectionLost, ServoSilent, ServoFault, BadReply, BackendError)


def dynamixel_backend(rig: Rig, make: Callable[..., Backend], ports: Mapping[str, str] | None = None,
                      baudrate: int | None = None) -> Backend:
    """The rig's backend: ``make(rig, port=..., baudrate=...)`` itself for a one-bus rig, else a `BusesBackend`
    of ``make(rig.on_bus(name), port=ports.get(name))`` a bus. `ports` override buses' ports by name."""
    ports = dict(ports or {})
    if len(rig.bus_names) == 1:
        return make(rig, port=ports.get(rig.bus_names[0]), baudrate=baudrate)
    per_bus = {}
    for name in rig.bus_names:
        backend = make(rig.on_bus(name), port=ports.get(name), baudrate=baudrate)
        backend.bus_label = f"bus {name}: "
        per_bus[name] = backend
    return BusesBackend(rig, per_bus)


class _Ticket:
    """One call's outcome: `result()` waits for it (a lock held until the call is done), then returns or raises."""

    __slots__ = ("_done", "_error", "_value")

    def __init__(self):
        self._value, self._error = None, None
        self._done = threading.Lock()
        self._done.acquire()

    def run(self, fn: Callable[[], object]) -> _Ticket:
        try:
            self._value = fn()
        except BaseException as exc:  # handed to the caller's thread, which judges it with the other buses'
            self._error = exc
        self._done.release()
        return self

    def result(self):
        self._done.acquire()
        self._done.release()  # result() may be asked again
        if self._error is not None:
            raise self._error
        return self._value


class _Worker:
    """One bus's thread: its calls one after the other, in the order given. A queue and a lock a call, no more
    (a ThreadPoolExecutor's Future and condition double the cost of a tick's hand-offs)."""

    def __init__(self, name: str):
        self._calls: queue.SimpleQueue = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._serve, name=f"bus-{name}", daemon=True)
        self._thread.start()

    def submit(self, fn: Callable[[], object]) -> _Ticket:
        ticket = _Ticket()
        self._calls.put((fn, ticket))
        return ticket

    def _serve(self) -> None:
        while (call := self._calls.get()) is not None:
            fn, ticket = call
            ticket.run(fn)

    def shutdown(self) -> None:
        self._calls.put(None)
        self._thread.join()


class BusesBackend(Backend):
    """The rig's buses as one backend (see the module docstring). ``buses``: name -> that bus's backend."""

    name = "dynamixel"

    def __init__(self, rig: Rig, per_bus: Mapping[str, Backend]):
        super().__init__(rig)
        if tuple(per_bus) != rig.bus_names:
            raise ValueError(f"per_bus must give the rig's buses {rig.bus_names} in order, not {tuple(per_bus)}")
        self.buses = dict(per_bus)
        self.name = next(iter(self.buses.values())).name
        self.joints_of = {name: rig.joints_on(name) for name in self.buses}
        self.lost: dict[str, str] = {}  # bus -> why it was dropped (on_fault continue)
        self._workers: dict[str, _Worker] = {}
        self._position = np.zeros(rig.n_joints)  # the last reading, kept for a lost bus's joints

    # --- the buses' work, side by side -----------------------------------------------------------
    def _dispatch(self, calls: Mapping[str, Callable[[], object]]) -> list[tuple[str, _Ticket]]:
        """Start each bus's call on its worker; the first bus's runs here, while the others' are under way."""
        tickets, here = [], None
        for name, fn in calls.items():
            worker = self._workers.get(name)
            if worker is None:
                here = (name, fn)
            else:
                tickets.append((name, worker.submit(fn)))
        if here is not None:
            tickets.append((here[0], _Ticket().run(here[1])))
        return tickets

    def _gather(self, tickets, may_drop: bool = True) -> dict[str, object]:
        """Every bus's result, after every bus is done; failures by the rig's on_fault (module docstring).
        `may_drop` False (open): a lost bus is raised whatever on_fault says."""
        results, failures = {}, {}
        for name, ticket in tickets:
            try:
                results[name] = ticket.result()
            except Exception as exc:  # judged below, once every bus is done
                failures[name] = exc
        if not failures:
            return results
        for exc in failures.values():
            if not isinstance(exc, BackendError):
                raise exc  # a bug of ours, not a bus's fault
        if may_drop and self.rig.on_fault == "continue":
            for name in [n for n, exc in failures.items() if isinstance(exc, ConnectionLost)]:
                self._drop(name, failures.pop(name))
            if not failures:
                return results
        failures = {name: failures[name] for name in self.buses if name in failures}  # told in the rig's order
        raise _combined({name: self._named(name, exc) for name, exc in failures.items()}, failures)

    def _run(self, call: Callable[[str, Backend], object], buses=None, may_drop: bool = True) -> dict[str, object]:
        """`call(name, backend)` on every bus still on (or those of `buses`), side by side."""
        names = [n for n in (buses if buses is not None else self.buses) if n not in self.lost]
        return self._gather(self._dispatch({n: (lambda n=n: call(n, self.buses[n])) for n in names}), may_drop)

    def _named(self, name: str, exc: BackendError) -> str:
        """The failure's message naming its bus (and, for a lost adapter, the joints on it)."""
        text = str(exc)
        if text.startswith(f"bus {name}: "):
            return text
        joints = ", ".join(self.rig.joint_names[j] for j in self.joints_of[name])
        return f"bus {name} (joints {joints}): {text}"

    def _drop(self, name: str, exc: BackendError) -> None:
        message = f"bus {name} lost: {exc}"
        log.error("%s; its joints (%s) hold their last reading, the other buses play on", message,
                  ", ".join(self.rig.joint_names[j] for j in self.joints_of[name]))
        self.lost[name] = message

    # --- open ------------------------------------------------------------------------------------
    def open(self) -> None:
        """Every bus opened side by side. Where one fails, those that opened get the rig's on_stop (they hold
        where they stand, or go limp) and the failure is raised: nothing moves on a rig half open."""
        names = list(self.buses)
        self._workers = {name: _Worker(name) for name in names[1:]}
        opened = []

        def open_one(name, backend):
            backend.open()
            opened.append(name)

        try:
            self._run(open_one, may_drop=False)
        except BackendError:
            try:
                self._run(lambda name, backend: backend.stop(self.rig.on_stop), opened)
            except BackendError as exc:
                log.error("could not apply on_stop %s to the buses that opened: %s", self.rig.on_stop, exc)
            raise
        self._position = self.read_state().position

    # --- the tick --------------------------------------------------------------------------------
    def write_goals(self, angles) -> None:
        """Each bus's Sync Write, from this thread: it only hands its bytes to the port (no reply to wait for), which
        costs less than waking the workers, and the wires then carry them at the same time."""
        angles = np.asarray(angles, dtype=float)
        self._gather([(name, _Ticket().run(lambda b=backend, a=angles[self.joints_of[name]]: b.write_goals(a)))
                      for name, backend in self.buses.items() if name not in self.lost])

    def read_state(self) -> ServoState:
        states = self._run(lambda name, backend: backend.read_state())
        return self._merge(states)

    def _merge(self, states: Mapping[str, ServoState]) -> ServoState:
        """One rig-order reading from the buses' (k,) readings; a lost bus's joints keep their last position."""
        n = self.rig.n_joints
        position = self._position.copy()
        errors = [""] * n
        fields = {"velocity": None, "torque": None, "temperature_c": None}
        for name, state in states.items():
            idx = self.joints_of[name]
            position[idx] = state.position
            if any(state.errors):  # the usual tick has none: no loop over the joints
                for j, text in zip(idx.tolist(), state.errors):
                    errors[j] = text
            for key in fields:
                value = getattr(state, key)
                if value is not None:
                    if fields[key] is None:
                        fields[key] = np.full(n, np.nan)
                    fields[key][idx] = value
        for name, why in self.lost.items():
            for j in self.joints_of[name]:
                errors[j] = why
        self._position = position
        return ServoState(position=position, errors=tuple(errors), **fields)

    def advance(self, t_s: float) -> None:
        for name, backend in self.buses.items():  # hardware ignores it: not worth a worker's round trip
            if name not in self.lost:
                backend.advance(t_s)

    # --- torque and the end -----------------------------------------------------------------------
    def torque(self, joints, on: bool) -> None:
        mask = joint_mask(joints, self.rig.n_joints)
        self._run(lambda name, backend: backend.torque(mask[self.joints_of[name]], on),
                  [n for n in self.buses if mask[self.joints_of[n]].any()])

    @property
    def torque_mask(self) -> np.ndarray:
        mask = np.zeros(self.rig.n_joints, dtype=bool)
        for name, backend in self.buses.items():
            mask[self.joints_of[name]] = backend.torque_mask
        return mask

    @property
    def torque_on(self) -> bool:
        return bool(self.torque_mask.all())

    def hold(self) -> None:
        self._run(lambda name, backend: backend.hold())

    def relax(self) -> None:
        self._run(lambda name, backend: backend.relax())

    def close(self) -> None:
        """Every bus closed, whatever any of them raises; the workers stopped. Safe to call twice."""
        try:
            for name, backend in self.buses.items():
                try:
                    backend.close()
                except Exception as exc:  # the other buses still close; said, not raised
                    log.error("bus %s: close failed: %s", name, exc)
        finally:
            for worker in self._workers.values():
                worker.shutdown()
            self._workers = {}


def _combined(messages: Mapping[str, str], failures: Mapping[str, BackendError]) -> BackendError:
    """One error for several buses' failures: of the gravest kind among them, every bus's message in it."""
    kind = next(k for k in GRAVITY if any(isinstance(exc, k) for exc in failures.values()))
    if len(failures) == 1:
        kind = type(next(iter(failures.values())))
    return kind("; ".join(messages.values()))
