"""The tick's slow reads: one run of adjacent items a tick, in rotation, so no tick pays for all of them.

Data form: `SLOW_READS` are the runs (present current / load with velocity, input voltage with temperature,
hardware error status); `SlowReads` is the part of the ``dynamixel`` backend (`controller.dynamixel.bus`)
that reads them: ``_read_slow_item()`` reads the next run from every servo of the bus and keeps each item's
values (J,) float in ``_slow`` (a servo that did not answer keeps its last value, NaN before its first),
and names as faults (`DynamixelBackend._fault`) a hardware error bit and a temperature over the rig's
``max_temperature_c``. Each run's length (6, 3, 1 bytes) is unlike every other read of the tick
(Present Position's 4), so a late reply to one never fits another.
"""

from __future__ import annotations

import numpy as np

from controller.dynamixel import roll_call, tables
from controller.dynamixel.errors import describe_hardware_error
from controller.dynamixel.tables import Item

__all__ = ["SLOW_ITEMS", "SLOW_READS", "SlowReads"]

#: Runs of adjacent items, one run read per tick in rotation; each run's length (6, 3, 1 bytes) is
#: unlike every other read of the tick (Present Position's 4), so a late reply to one never fits another.
SLOW_READS = ((Item.PRESENT_CURRENT, Item.PRESENT_VELOCITY),            # 126..131
              (Item.PRESENT_INPUT_VOLTAGE, Item.PRESENT_TEMPERATURE),   # 144..146
              (Item.HARDWARE_ERROR_STATUS,))                            # 70
SLOW_ITEMS = tuple(item for run in SLOW_READS for item in run)


class SlowReads:
    """The backend's slow reads (a mixin of `DynamixelBackend`: it reads through the backend's group I/O and
    registers, and reports through its `_fault`)."""

    def _read_slow_item(self) -> None:
        run = SLOW_READS[self._slow_index % len(SLOW_READS)]
        self._slow_index += 1
        if len(run) == 1:
            values, ok = self._read_item(run[0], fast=False)
            parts = {run[0]: values}
        else:
            first, reg = self._register(run[0]), self._run_register(run)
            rows, ok = self._group_io.read(run, reg, fast=False)
            parts = {item: _field(rows, self._register(item), self._register(item).address - first.address)
                     for item in run}
        ok = self._all_answered if ok is None else ok
        for item, values in parts.items():
            previous = self._slow.get(item, np.full(len(self.ids), np.nan))
            self._slow[item] = np.where(ok, values, previous)
        values = parts.get(Item.HARDWARE_ERROR_STATUS)
        if values is not None:
            for j in np.flatnonzero(ok & (values != 0)):
                if not self.joints[j].fault:
                    reboot = f"puppetrig reboot {roll_call.rig_file(self.rig.path)} --joint {self.joints[j].name}"
                    self._fault(j, f"hardware error {describe_hardware_error(int(values[j]))}; `{reboot}` clears it")
        values = parts.get(Item.PRESENT_TEMPERATURE)
        if values is not None:
            for j in np.flatnonzero(ok & (values > self.rig.max_temperature_c)):
                if not self.joints[j].fault:
                    self._fault(j, f"servo {self.joints[j].id} at {values[j]:.0f} C, over the rig's "
                                   f"{self.rig.max_temperature_c:g} C")

    def _run_register(self, run: tuple[Item, ...]) -> tables.Register:
        """One register spanning a run of adjacent items (read at once), laid out once."""
        reg = self._registers.get(run)
        if reg is None:
            regs = [self._register(item) for item in run]
            for a, b in zip(regs, regs[1:]):
                if a.address + a.size_bytes != b.address:
                    raise ValueError(f"{run} are not adjacent in the control table")
            size = regs[-1].address + regs[-1].size_bytes - regs[0].address
            reg = self._registers[run] = tables.Register(regs[0].address, size, "R", "RAM")
        return reg


def _field(rows: np.ndarray, reg: tables.Register, offset: int) -> np.ndarray:
    """One item's values (J,) float from a run's bytes (J, size) uint8, the item `offset` bytes in."""
    part = np.ascontiguousarray(rows[:, offset:offset + reg.size_bytes])
    return part.view(f"<{'i' if reg.signed else 'u'}{reg.size_bytes}")[:, 0].astype(float)
