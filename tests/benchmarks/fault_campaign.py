"""Fault campaign: the virtual bus's seven faults, each injected many times at random moments into a looping show.

    python -m tests.benchmarks.fault_campaign            # 100 of each (about 10 minutes)
    python -m tests.benchmarks.fault_campaign --n 5      # a quick look

Not part of `make bench` (it measures reliability, not speed). The mock backend as `puppetrig play --backend
mock` runs it: the real dynamixel backend on the real clock, against the emulator process serving Protocol 2.0
bytes on a pseudo-terminal. The faults and what must follow:

- transient (a corrupted CRC, a dropped reply, a reply delayed within the timeout, a reply that comes after its
  request timed out): the backend retries within the tick; the show plays on, no fault is reported, nothing
  is misread (every present position within the emulator's range of the goal);
- lasting (a servo that vanishes, a hardware error bit, a temperature over the rig's limit): reported naming
  the joint within 100 ms of the injection; with the rig's ``on_fault: stop`` the show stops with exit code 4
  and the rig's ``on_stop`` applied to the servos that still answer.

Every run's goals are checked with `controller.safety.check_commands` against the rig's limits.
"""

from __future__ import annotations

import argparse
import logging
import random
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SHOW = ROOT / "configs" / "shows" / "wave.yaml"
TRANSIENT = ("crc", "drop", "delay", "late")
LASTING = ("vanish", "hardware error", "overheat")
NAMED_WITHIN_S = 0.100


@dataclass
class Outcome:
    kind: str
    injected: int = 0
    named_s: list[float] = field(default_factory=list)   # injection -> fault naming the joint
    unnamed: int = 0        # a lasting fault never reported by joint
    wrong_exit: list[str] = field(default_factory=list)
    unsafe: list[str] = field(default_factory=list)
    misread: int = 0        # a present position far from every goal the servo was sent
    spurious: list[str] = field(default_factory=list)  # a transient fault that stopped the show


class _FaultLog(logging.Handler):
    """The backend logs each fault as it finds it ("joint NAME: ..."): when, and what."""

    def __init__(self):
        super().__init__(logging.ERROR)
        self.records: list[tuple[float, str]] = []

    def emit(self, record):
        self.records.append((time.monotonic(), record.getMessage()))


def _recording_backend(rig, port):
    from controller.dynamixel.bus import DynamixelBackend

    class Recording(DynamixelBackend):
        """The real backend, keeping every goal it sends and every position it reads."""

        goals: list[np.ndarray]
        present: list[np.ndarray]

        def write_goals(self, angles):
            self.goals.append(np.array(angles, dtype=float))
            super().write_goals(angles)

        def read_state(self):
            state = super().read_state()
            self.present.append(np.array(state.position, dtype=float))
            return state

    backend = Recording(rig, port=port)
    backend.goals, backend.present = [], []
    return backend


def _inject(bus, kind: str, servo_id: int, rig) -> None:
    if kind == "crc":
        bus.corrupt_next_crc(id=servo_id)
    elif kind == "drop":
        bus.drop_replies(id=servo_id)
    elif kind == "delay":
        bus.delay_replies(0.002, id=servo_id)   # late, inside the packet timeout
    elif kind == "late":
        bus.delay_replies(0.012, id=servo_id, count=3)  # after the request timed out: a train of late replies
    elif kind == "vanish":
        bus.vanish(servo_id)
    elif kind == "hardware error":
        bus.raise_hardware_error(servo_id, 0x04)  # overheating bit
    elif kind == "overheat":
        bus.heat(servo_id, rig.max_temperature_c + 5)


def _restore(bus, servo_ids, rig) -> None:
    """Every servo plugged in, cool and rebooted (a latched hardware error is cleared only by a reboot)."""
    bus.clear_faults()
    for servo_id in servo_ids:
        bus.reappear(servo_id)
        bus.heat(servo_id, rig.max_temperature_c - 30)
        bus.servo(servo_id).reboot()


def _check(outcome: Outcome, backend, rig) -> None:
    from controller.safety import check_commands, limits_of

    goals = np.array(backend.goals)
    if len(goals) > 1:
        outcome.unsafe += check_commands(goals[1:], limits_of(rig), rig.dt, goals[0], tol=1e-6,
                                         names=rig.joint_names)
    if backend.present and len(goals):
        # A misread register shows as a position outside everything the servo was ever asked for.
        present = np.array(backend.present)
        lo, hi = goals.min(axis=0) - 0.2, goals.max(axis=0) + 0.2
        start = present[0]
        lo, hi = np.minimum(lo, start - 0.2), np.maximum(hi, start + 0.2)
        outcome.misread += int(np.count_nonzero((present < lo) | (present > hi)))


def _play(show, bus, on_first_tick, loops: int = 1000):
    from controller.clock import MonotonicClock
    from controller.player import Player, PlayOptions

    backend = _recording_backend(show.rig, bus.port)
    started = threading.Event()

    def on_tick(report, show_t):
        if report.ticks > report.soft_start_ticks and not started.is_set():
            started.set()
            on_first_tick()

    player = Player(show, backend, clock=MonotonicClock(), options=PlayOptions(loops=loops), on_tick=on_tick)
    return player, backend


def transient(kind: str, n: int, bus, show, rng: random.Random) -> Outcome:
    """One looping run, `n` injections of `kind` at random moments; the show must play on untouched."""
    outcome = Outcome(kind)
    rig = show.rig
    holder = {}

    def inject_all():
        for _ in range(n):
            time.sleep(rng.uniform(0.03, 0.15))  # the injector's schedule (this is a campaign, not a test)
            if holder["player"].report.fault:
                return
            _inject(bus, kind, rng.choice(bus.ids), rig)
            outcome.injected += 1
        time.sleep(0.2)
        holder["player"].stop_request.signum = 2  # as Ctrl-C: brake, on_stop, exit 130

    player, backend = _play(show, bus, lambda: threading.Thread(target=inject_all, daemon=True).start())
    holder["player"] = player
    report = player.run()
    if report.fault or report.faults:
        outcome.spurious.append(report.fault or "; ".join(report.faults))
    if report.exit_code != 130:
        outcome.wrong_exit.append(f"exit {report.exit_code}")
    _check(outcome, backend, rig)
    return outcome


def lasting(kind: str, n: int, bus, show, rng: random.Random, faults: _FaultLog) -> Outcome:
    """`n` runs, each with one `kind` fault at a random moment: named by joint at once, exit 4, on_stop."""
    from controller.dynamixel.tables import Item

    outcome = Outcome(kind)
    rig = show.rig
    by_id = {j.servo.id: j.name for j in rig.joints}
    for _ in range(n):
        _restore(bus, bus.ids, rig)
        servo_id = rng.choice(bus.ids)
        injected_at = []

        def inject(servo_id=servo_id):
            def later():
                time.sleep(rng.uniform(0.05, 0.5))
                injected_at.append(time.monotonic())
                _inject(bus, kind, servo_id, rig)
            threading.Thread(target=later, daemon=True).start()

        faults.records.clear()
        player, backend = _play(show, bus, inject)
        report = player.run()
        outcome.injected += 1
        named = [t for t, msg in faults.records if f"joint {by_id[servo_id]}:" in msg]
        if injected_at and named:
            outcome.named_s.append(named[0] - injected_at[0])
        else:
            outcome.unnamed += 1
            outcome.wrong_exit.append(f"servo {servo_id} ({by_id[servo_id]}) not named; {report.fault}")
        if report.exit_code != 4:
            outcome.wrong_exit.append(f"exit {report.exit_code} ({report.fault or 'no fault'})")
        if rig.on_stop == "hold":
            others = [i for i in bus.ids if i != servo_id]
            off = [i for i in others if bus.servo(i).read(Item.TORQUE_ENABLE) != 1]
            if off:
                outcome.wrong_exit.append(f"on_stop hold not applied to servos {off} (fault on {servo_id}: "
                                          f"{report.fault})")
        _check(outcome, backend, rig)
    _restore(bus, bus.ids, rig)
    return outcome


def _row(o: Outcome) -> str:
    named = np.array(o.named_s) * 1000
    timing = (f"named in median {np.median(named):.0f} ms, max {named.max():.0f} ms; "
              f"{int(np.count_nonzero(named > NAMED_WITHIN_S * 1000))} over {NAMED_WITHIN_S * 1000:.0f} ms; "
              if named.size else "")
    return (f"{o.injected} injected; {timing}{o.unnamed} not named; {len(o.spurious)} stopped the show; "
            f"{len(o.wrong_exit)} wrong exits/on_stop; {len(o.unsafe)} unsafe; {o.misread} misread positions")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--n", type=int, default=100, help="injections of each fault (default 100)")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--only", nargs="*", choices=TRANSIENT + LASTING)
    args = parser.parse_args(argv)

    from controller.show import load_show
    from sim.virtual_bus import VirtualBus

    show = load_show(SHOW)
    rng = random.Random(args.seed)
    faults = _FaultLog()
    logging.getLogger("controller").addHandler(faults)
    logging.getLogger("controller").propagate = False  # the campaign prints its own table
    ok = True
    print(f"## fault campaign: {show.name} on {show.rig.name} (mock backend), {args.n} of each fault", flush=True)
    with VirtualBus.from_rig(show.rig) as bus:
        for kind in args.only or TRANSIENT + LASTING:
            start = time.monotonic()
            outcome = (transient(kind, args.n, bus, show, rng) if kind in TRANSIENT
                       else lasting(kind, args.n, bus, show, rng, faults))
            print(f"  {kind:<15} {_row(outcome)}  ({time.monotonic() - start:.0f} s)", flush=True)
            for problem in (outcome.spurious + outcome.wrong_exit + outcome.unsafe)[:3]:
                print(f"      {problem[:300]}", flush=True)
            late = [s for s in outcome.named_s if s > NAMED_WITHIN_S]
            ok &= not (outcome.unnamed or outcome.spurious or outcome.wrong_exit or outcome.unsafe
                       or outcome.misread or late)
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
