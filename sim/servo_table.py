"""The emulated servos' control tables as data: layout, codecs and what a write may change.

Data form: per model name (a `controller.dynamixel.tables.CONTROL_TABLES` key), `layout` gives for
every address of the table the `Slot` (start, register, item) covering it, None in gaps, and the
Indirect Address defaults; `codecs` a ``struct.Struct`` per item (little-endian, signed items in two's
complement); `gather` / `scatter` one struct call for several items; `write_plan` what a write of
``length`` bytes at ``address`` covers, or the status error that refuses it. `VALUE_RANGES` and
`value_range` are the raw ranges a write must lie in (e-manual "Range" column). All of it is worked
out once per model (``lru_cache``); nothing here holds a servo's state (`sim.emulated_servo` does).
"""

from __future__ import annotations

import operator
import struct
from collections.abc import Callable
from dataclasses import dataclass
from functools import lru_cache

from controller.dynamixel.protocol import MAX_ID, StatusError
from controller.dynamixel.tables import CONTROL_TABLES, DEFAULTS, INDIRECT_BLOCKS, MAX_BAUD_CODE, Item, Register

__all__ = [
    "BOUNDS", "FIRMWARE_VERSION", "FORMATS", "IDENTITY_ITEMS", "LIMIT_INPUTS", "MODEL_INFORMATION", "PUBLISHED",
    "PUBLISHED_ITEMS", "PUBLISH_INPUTS", "ROOM_TEMPERATURE_C", "VALUE_RANGES", "Refused", "Slot",
    "cached_value_range", "clamp", "codecs", "encode", "gather", "layout", "packers", "scatter", "value_range",
    "write_plan",
]

FIRMWARE_VERSION = 52  # what Firmware Version(6) reads; >= 42, so a broadcast Factory Reset 0xFF is ignored
MODEL_INFORMATION = 0
ROOM_TEMPERATURE_C = 25
_GAIN = (0, 16383)

# Raw value ranges of writable items (e-manual "Range" column): a write outside is a DATA_RANGE
# error. Model-dependent ranges come from `value_range`; items absent here take any value that fits.
VALUE_RANGES: dict[Item, tuple[int, int]] = {
    Item.ID: (0, MAX_ID),
    Item.RETURN_DELAY_TIME: (0, 254),
    Item.DRIVE_MODE: (0, 0x0F),
    Item.SECONDARY_ID: (0, 255),
    Item.PROTOCOL_TYPE: (1, 2),
    Item.HOMING_OFFSET: (-1_044_479, 1_044_479),
    Item.MOVING_THRESHOLD: (0, 1023),
    Item.TEMPERATURE_LIMIT: (0, 100),
    Item.PWM_LIMIT: (0, 885),
    Item.MAX_POSITION_LIMIT: (0, 4095),
    Item.MIN_POSITION_LIMIT: (0, 4095),
    Item.EXTERNAL_PORT_MODE_1: (0, 3),
    Item.EXTERNAL_PORT_MODE_2: (0, 3),
    Item.EXTERNAL_PORT_MODE_3: (0, 3),
    Item.STARTUP_CONFIGURATION: (0, 3),
    Item.PWM_SLOPE: (1, 255),
    Item.TORQUE_ENABLE: (0, 1),
    Item.LED: (0, 1),
    Item.STATUS_RETURN_LEVEL: (0, 2),
    Item.VELOCITY_I_GAIN: _GAIN,
    Item.VELOCITY_P_GAIN: _GAIN,
    Item.POSITION_D_GAIN: _GAIN,
    Item.POSITION_I_GAIN: _GAIN,
    Item.POSITION_P_GAIN: _GAIN,
    Item.FEEDFORWARD_2ND_GAIN: _GAIN,
    Item.FEEDFORWARD_1ST_GAIN: _GAIN,
    Item.BUS_WATCHDOG: (0, 127),
    Item.PROFILE_ACCELERATION: (0, 32767),
    Item.PROFILE_VELOCITY: (0, 32767),
}


def value_range(model: str, item: Item) -> tuple[int, int] | None:
    """Raw (min, max) a write of ``item`` on ``model`` must lie in; None: anything that fits."""
    defaults = DEFAULTS[model]
    if item is Item.BAUD_RATE:
        return 0, MAX_BAUD_CODE[model]
    if item in (Item.MAX_VOLTAGE_LIMIT, Item.MIN_VOLTAGE_LIMIT):
        # Both limits share the model's supply range, e.g. 95..160 (9.5..16 V) on an XM430.
        return defaults[Item.MIN_VOLTAGE_LIMIT], defaults[Item.MAX_VOLTAGE_LIMIT]
    if item is Item.CURRENT_LIMIT:
        return 0, defaults[Item.CURRENT_LIMIT]  # the default is the maximum
    if item is Item.VELOCITY_LIMIT:
        return 0, max(1023, defaults[Item.VELOCITY_LIMIT])
    return VALUE_RANGES.get(item)


cached_value_range = lru_cache(maxsize=None)(value_range)


class Refused(Exception):
    """A servo refuses an instruction; ``error`` is the status error number it answers."""

    def __init__(self, message: str, error: StatusError):
        super().__init__(message)
        self.error = error

    def __reduce__(self):  # picklable, so it crosses the virtual bus's control pipe
        return type(self), (str(self), self.error)


# --- Control table layout ----------------------------------------------------------------------------
@dataclass(frozen=True)
class Slot:
    start: int
    register: Register
    item: Item | None  # None: an Indirect Address / Indirect Data byte pair


@lru_cache(maxsize=None)
def layout(model: str) -> tuple[tuple[Slot | None, ...], dict[int, int]]:
    """Per address of the model's table: the slot covering it (None in gaps); and the
    Indirect Address defaults {address: value} (each points at its own Indirect Data)."""
    slots: list[Slot] = []
    for item, reg in CONTROL_TABLES[model].items():
        slots.append(Slot(reg.address, reg, item))
    indirect_defaults: dict[int, int] = {}
    for addr0, data0, count in INDIRECT_BLOCKS[model]:
        for k in range(count):
            slots.append(Slot(addr0 + 2 * k, Register(addr0 + 2 * k, 2, "RW", "EEPROM"), None))
            slots.append(Slot(data0 + k, Register(data0 + k, 1, "RW", "RAM"), None))
            indirect_defaults[addr0 + 2 * k] = data0 + k
    size = max(s.start + s.register.size_bytes for s in slots)
    owner: list[Slot | None] = [None] * size
    for slot in slots:
        for a in range(slot.start, slot.start + slot.register.size_bytes):
            assert owner[a] is None, f"{model}: address {a} is in two items"
            owner[a] = slot
    return tuple(owner), indirect_defaults


FORMATS = {(1, False): "<B", (2, False): "<H", (4, False): "<I", (1, True): "<b", (2, True): "<h", (4, True): "<i"}
BOUNDS = {f: ((-(1 << (8 * n - 1)), (1 << (8 * n - 1)) - 1) if signed else (0, (1 << (8 * n)) - 1))
          for (n, signed), f in FORMATS.items()}


@lru_cache(maxsize=None)
def codecs(model: str) -> dict[Item, tuple[int, struct.Struct]]:
    """{item: (address, struct codec)} of the model's table, for fast reads and writes."""
    return {item: (reg.address, struct.Struct(FORMATS[reg.size_bytes, reg.signed]))
            for item, reg in CONTROL_TABLES[model].items()}


# What `EmulatedServo._materialise` writes from the shaft state (Realtime Tick apart, written on every
# publish), in the order of its values, and the table items it reads to do it.
PUBLISHED = (Item.MOVING, Item.MOVING_STATUS, Item.PRESENT_CURRENT, Item.PRESENT_LOAD, Item.PRESENT_VELOCITY,
             Item.PRESENT_POSITION, Item.VELOCITY_TRAJECTORY, Item.POSITION_TRAJECTORY,
             Item.PRESENT_INPUT_VOLTAGE, Item.PRESENT_TEMPERATURE)
PUBLISHED_ITEMS = frozenset(PUBLISHED) | {Item.REALTIME_TICK}
PUBLISH_INPUTS = (Item.TORQUE_ENABLE, Item.GOAL_POSITION, Item.OPERATING_MODE, Item.PROFILE_VELOCITY,
                  Item.PROFILE_ACCELERATION, Item.MOVING_THRESHOLD, Item.DRIVE_MODE)
# What `EmulatedServo.limits` depends on, besides the time-based plan.
LIMIT_INPUTS = (Item.VELOCITY_LIMIT, Item.DRIVE_MODE, Item.PROFILE_VELOCITY, Item.PROFILE_ACCELERATION)
# Items that decide who hears a packet (`ServoBank._listening`).
IDENTITY_ITEMS = frozenset({Item.ID, Item.BAUD_RATE, Item.PROTOCOL_TYPE})


@lru_cache(maxsize=None)
def gather(model: str, items: tuple[Item, ...]) -> tuple[int, struct.Struct, Callable]:
    """Read ``items`` of the model's table with one unpack: (address, codec, reorder), where
    ``reorder(codec.unpack_from(table, address))`` are their values in ``items`` order."""
    regs = CONTROL_TABLES[model]
    by_address = sorted((regs[item].address, k) for k, item in enumerate(items))
    fmt, at = "<", by_address[0][0]
    for address, k in by_address:
        reg = regs[items[k]]
        fmt += (f"{address - at}x" if address > at else "") + FORMATS[reg.size_bytes, reg.signed][1]
        at = address + reg.size_bytes
    unpacked = [k for _, k in by_address]
    return by_address[0][0], struct.Struct(fmt), operator.itemgetter(*(unpacked.index(k) for k in range(len(items))))


@lru_cache(maxsize=None)
def scatter(model: str, items: tuple[Item, ...]) -> tuple[tuple[int, struct.Struct, tuple[int, ...]], ...]:
    """Write ``items`` (those the model has) in runs of adjacent items, one pack a run:
    (address, codec, indices into ``items`` of the run's values). Bytes between runs are left alone."""
    regs = CONTROL_TABLES[model]
    runs: list[list] = []
    for address, k in sorted((regs[item].address, k) for k, item in enumerate(items) if item in regs):
        reg = regs[items[k]]
        code = FORMATS[reg.size_bytes, reg.signed][1]
        if runs and runs[-1][3] == address:
            runs[-1][1] += code
            runs[-1][2].append(k)
            runs[-1][3] = address + reg.size_bytes
        else:
            runs.append([address, "<" + code, [k], address + reg.size_bytes])
    return tuple((address, struct.Struct(fmt), tuple(ks)) for address, fmt, ks, _ in runs)


def packers(runs) -> tuple[tuple[Callable, int, Callable], ...]:
    """`scatter` runs as (pack_into, address, values -> the run's values as a tuple)."""
    return tuple((codec.pack_into, address,
                  operator.itemgetter(*ks) if len(ks) > 1 else (lambda values, k=ks[0]: (values[k],)))
                 for address, codec, ks in runs)


@lru_cache(maxsize=4096)  # bounded: line noise can ask for any range
def write_plan(model: str, address: int, length: int) -> tuple[tuple, tuple[str, StatusError] | None]:
    """What a write of ``length`` bytes at ``address`` covers, worked out once per model and range:
    ((slot, offset in the data, size, signed) per item, in order), and the (message, error) of the
    first structural refusal (past the end, a gap, part of an item), None if there is none."""
    owner, _ = layout(model)
    end = address + length
    if not length:
        return (), ("write of no bytes", StatusError.DATA_LENGTH)
    if end > len(owner):
        return (), (f"write of {address}..{end - 1} runs past the end of the {model} table", StatusError.ACCESS)
    covered = []
    a = address
    while a < end:
        slot = owner[a]
        if slot is None:
            return (), (f"address {a} of the {model} table holds no item", StatusError.ACCESS)
        reg = slot.register
        if slot.start != a or slot.start + reg.size_bytes > end:
            return (), (f"write of {address}..{end - 1} covers part of "
                        f"{slot.item.value if slot.item else 'an indirect item'} "
                        f"({slot.start}..{slot.start + reg.size_bytes - 1})", StatusError.DATA_LENGTH)
        covered.append((slot, a - address, reg.size_bytes, reg.signed))
        a += reg.size_bytes
    return tuple(covered), None


def clamp(value: int, code: str) -> int:
    """`value` clamped to what a struct code (``"B"``, ``"h"``, ...) holds."""
    lo, hi = BOUNDS["<" + code]
    return min(max(value, lo), hi)


def encode(reg: Register, value: int, item: Item) -> bytes:
    """`value` as the register's bytes; ValueError naming the item where it does not fit."""
    try:
        return value.to_bytes(reg.size_bytes, "little", signed=reg.signed)
    except OverflowError:
        kind = "signed" if reg.signed else "unsigned"
        raise ValueError(f"{item.value} = {value} does not fit its {reg.size_bytes}-byte {kind} register") from None
