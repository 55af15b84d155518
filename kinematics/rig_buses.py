"""The rig file's buses: one `bus:`, or several under `buses:` that each joint's servo names.

Form: ``bus: {port, baudrate, max_temperature_c}`` is one bus, named `kinematics.rig.DEFAULT_BUS`;
``buses: {left: {port: /dev/ttyUSB0, ...}, right: {...}}`` several, in file order, and each servo says
which it is on (``servo: {bus: left, id: 3, ...}``); with a single entry under `buses:` the servos may
leave `bus` out. Servo IDs are unique per bus, not across buses. The checks return problem lines
(``<file>: <field path>: <what is wrong and what is allowed>``), never raise; `rig_file` calls them.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

from .rig import DEFAULT_BUS, Bus


@dataclass(frozen=True)
class ServoOnBus:
    """What the bus checks read of one joint's servo (None: not given, or not usable)."""

    bone: int  # the bone's index in `bones`
    bus: str | None
    id: int | None


def bus_names(bus, buses) -> tuple[str, ...]:
    """The rig's bus names from its `bus:` / `buses:` entries (either may be None)."""
    if isinstance(buses, Mapping) and buses:
        return tuple(str(name) for name in buses)
    return (DEFAULT_BUS,)


def both_given(name: str) -> list[str]:
    return [f"{name}: buses: give `bus:` (one bus) or `buses:` (several, each servo naming its own), not both"]


def check_buses(servos: Iterable[ServoOnBus], names: tuple[str, ...], several: bool, name: str) -> list[str]:
    """Every servo on a bus the rig lists (`several`: the file gave `buses:`), no ID twice on one bus, and no
    bus of `buses:` without a servo."""
    servos = list(servos)
    problems, first_at, used, misplaced = [], {}, set(), False
    for servo in servos:
        where = f"{name}: bones[{servo.bone}].joint.servo"
        bus = on_bus(servo.bus, names)
        if servo.bus is not None and servo.bus not in names:
            problems.append(f"{where}.bus: {_no_bus(servo.bus, names, several)}")
            misplaced = True
            continue
        if bus is None:
            problems.append(f"{where}.bus: missing: the rig has {len(names)} buses ({', '.join(names)}); "
                            "name the one this servo is on")
            misplaced = True
            continue
        used.add(bus)
        if servo.id is None:
            continue
        key = (bus, servo.id)
        if key in first_at:
            problems.append(f"{where}.id: duplicate servo id {servo.id} on bus {bus!r} (already used at "
                            f"{first_at[key]}); IDs are unique per bus")
        else:
            first_at[key] = f"bones[{servo.bone}].joint.servo.id"
    if several and used and not misplaced:
        # (not while a servo is on no bus: it may be meant for the empty one)
        problems += [f"{name}: buses.{bus}: no servo is on this bus; put servos on it (`servo: {{bus: {bus}, ...}}`) "
                     "or remove it" for bus in names if bus not in used]
    return problems


def on_bus(bus: str | None, names: tuple[str, ...]) -> str | None:
    """The bus a servo is on: the one it names, else the rig's only bus; None when it must name one."""
    if bus is not None:
        return bus
    return names[0] if len(names) == 1 else None


def _no_bus(bus: str, names: tuple[str, ...], several: bool) -> str:
    if not several:
        return (f"no bus named {bus!r}: the rig has one bus, `bus:`; list several under `buses:` "
                f"(`buses: {{{bus}: {{port: ...}}}}`) to put servos on them")
    near = difflib.get_close_matches(bus, names, n=1)
    hint = f"; did you mean {near[0]!r}?" if near else ""
    return f"no bus named {bus!r}{hint} (buses: {', '.join(names)})"


def build_buses(bus, buses) -> tuple[Bus, ...]:
    """The rig's `Bus` records, file order, from the validated `bus:` spec (its defaults where the file has
    none) and `buses:` specs (None where the file has none)."""
    if buses:
        return tuple(Bus(str(n), b.port, b.baudrate, b.max_temperature_c) for n, b in buses.items())
    return (Bus(DEFAULT_BUS, bus.port, bus.baudrate, bus.max_temperature_c),)
