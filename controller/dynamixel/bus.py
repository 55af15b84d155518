"""The ``dynamixel`` backend: real X-series servos through ROBOTIS's dynamixel-sdk (Protocol 2.0).

The only module that imports `dynamixel_sdk`. Joint radians in rig joint order, arrays (J,).

Open: ping every servo of the rig and check its model (a missing ID or a wrong model is one error
naming the joint); with torque off write Return Delay Time 0, Operating Mode position, Drive Mode
velocity-based profile, the joint range as Min/Max Position Limit, Profile Velocity a little above
the rig's speed limit (a second net under the host's limiter) with Profile Acceleration 0,
and the Bus Watchdog (the servo stops by itself when the host goes silent); read the present pose
(the player's soft start starts there), set the goals to it, then torque on.

Each tick: one GroupSyncWrite of all goal positions; one read of all present positions (Fast Sync
Read, falling back to Sync Read for good after `FAST_READ_FAILURES` failures); and one more item per
tick in rotation (present velocity, current / load, input voltage, temperature, hardware error
status) so no tick pays for all of them.

Faults: a failed read is retried within the tick; a servo silent for `LOST_AFTER_TICKS` ticks, a
hardware error bit, or a temperature over the rig's `bus.max_temperature_c` is a fault reported by
joint name. The rig's ``on_fault`` decides: ``stop`` raises `ServoFault` (the player then applies
``on_stop`` and exits 4), ``continue`` reports it in `ServoState.errors` and keeps the rest going.

dynamixel-sdk traps this module defends against (4.1.0):
- ``rxPacket`` busy-waits on a non-blocking port at 100 % CPU holding the GIL: `_QuietPort.readPort`
  waits in ``select`` until bytes arrive or the packet times out;
- its packet timeout assumes a 16 ms USB latency timer and ``time.time``: `_QuietPort` uses the
  adapter's real latency timer and a monotonic clock;
- ``port.is_using`` stays set after an exception inside a transaction: every transaction here
  clears it in ``finally``;
- ``fastSyncRead`` raises IndexError on a short or late status packet: caught and counted as a failed
  read;
- it never byte-stuffs what it sends: goals and limits never contain ``FF FF FD`` (positions are
  below 4096), and the emulator accepts unstuffed packets as servos do;
- its CRC is a Python loop a byte at a time and its stuffing pass (whose result ``txPacket`` throws
  away) copies every packet into a 1024-entry list: `_PacketHandler` computes the CRC with
  `protocol.crc16` and skips that pass, which together take a third of the host's time per tick.
"""

from __future__ import annotations

import logging
import math
import os
import select
import time
from dataclasses import dataclass
from pathlib import Path

import dynamixel_sdk as sdk
import numpy as np

from kinematics import Rig

from ..backend import Backend, BackendError, ServoState, joint_mask
from ..servo_map import ServoMap
from . import protocol, tables
from .tables import CONTROL_TABLES, HardwareError, Item, OperatingMode

log = logging.getLogger(__name__)

PROTOCOL = 2.0
TRIES = 3                    # attempts of one transaction within a tick
FAST_READ_FAILURES = 3       # consecutive Fast Sync Read failures before using plain Sync Read for good
LOST_AFTER_TICKS = 5         # a servo silent this many ticks in a row is lost
WATCHDOG_MS = 100            # the servo stops by itself this long after the host's last packet
PROFILE_MARGIN = 1.25        # servo-side profile limits, as a multiple of the rig's
DEFAULT_LATENCY_MS = 16.0    # FTDI's default USB latency timer, what the SDK assumes

#: Items read one per tick in rotation: (item, bytes).
SLOW_ITEMS = (Item.PRESENT_VELOCITY, Item.PRESENT_CURRENT, Item.PRESENT_INPUT_VOLTAGE,
              Item.PRESENT_TEMPERATURE, Item.HARDWARE_ERROR_STATUS)


class ServoFault(BackendError):
    """A servo stopped answering, reported a hardware error or overheated, and on_fault is `stop`."""


def latency_timer_ms(port_path: str) -> float | None:
    """The USB serial adapter's latency timer (ms) from sysfs, or None where there is none (a pty)."""
    tty = Path(os.path.realpath(port_path)).name
    path = Path("/sys/bus/usb-serial/devices") / tty / "latency_timer"
    try:
        return float(path.read_text().strip())
    except (OSError, ValueError):
        return None


class _PacketHandler(sdk.Protocol2PacketHandler):
    """Protocol2PacketHandler with `protocol.crc16` (two bytes a step) and without the stuffing pass
    whose result its txPacket discards (so the packets it sends are the same)."""

    def updateCRC(self, crc_accum, data_blk_ptr, data_blk_size):  # noqa: N802 (SDK name)
        return protocol.crc16(bytes(data_blk_ptr[:data_blk_size]), crc_accum)

    def addStuffing(self, packet):  # noqa: N802
        return packet


class _QuietPort(sdk.PortHandler):
    """PortHandler that sleeps in select() instead of spinning, on a monotonic clock."""

    latency_ms = DEFAULT_LATENCY_MS

    def getCurrentTime(self):  # noqa: N802 (SDK name); ms, monotonic so clock jumps cannot cut a read
        return time.monotonic() * 1000.0

    def setPacketTimeout(self, packet_length):  # noqa: N802
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * packet_length + self.latency_ms * 2.0 + 2.0

    def readPort(self, length):  # noqa: N802
        data = self.ser.read(length)
        if data:
            return data
        remaining_s = (self.packet_start_time + self.packet_timeout - self.getCurrentTime()) / 1000.0
        if remaining_s > 0:
            select.select([self.ser.fileno()], [], [], min(remaining_s, 0.05))
            return self.ser.read(length)
        return data


@dataclass
class _Joint:
    """Per-servo bookkeeping, by rig joint index."""

    name: str
    id: int
    silent_ticks: int = 0
    fault: str = ""


class DynamixelBackend(Backend):
    """Real servos on a serial port. `port` / `baudrate` override the rig's `bus:`."""

    name = "dynamixel"

    def __init__(self, rig: Rig, port: str | None = None, baudrate: int | None = None):
        super().__init__(rig)
        self.port_path = port or rig.bus_port
        self.baudrate = baudrate or rig.bus_baudrate
        self.map = ServoMap.from_rig(rig)
        self.joints = [_Joint(j.name, j.servo.id) for j in rig.joints]
        self.ids = [j.servo.id for j in rig.joints]
        self.port = None
        self.packets = _PacketHandler()
        self._use_fast_read = True
        self._fast_failures = 0
        self._slow_index = 0
        self._present_ticks = np.zeros(rig.n_joints)
        self._slow: dict[Item, np.ndarray] = {}
        self._torque = np.zeros(rig.n_joints, dtype=bool)
        self._goal_lo = self._goal_hi = None  # the Min/Max Position Limits written at open, ticks (J,)

    @property
    def torque_on(self) -> bool:
        return bool(self._torque.all())

    @property
    def torque_mask(self) -> np.ndarray:
        return self._torque.copy()

    # --- transactions ---------------------------------------------------------------
    def _call(self, fn, *args):
        """One SDK transaction; the port never stays marked busy after an exception."""
        try:
            return fn(*args)
        except (OSError, IndexError, ValueError) as exc:  # serial errors; fastSyncRead's IndexError
            log.debug("transaction %s failed: %s", getattr(fn, "__name__", fn), exc)
            return None
        finally:
            self.port.is_using = False

    def _write(self, joint: int, item: Item, value: int) -> None:
        """Acknowledged write of one item, retried; for configuration, not the tick loop."""
        servo = self.rig.joints[joint].servo
        reg = CONTROL_TABLES[servo.model.name][item]
        data = int(value).to_bytes(reg.size_bytes, "little", signed=reg.signed)
        for attempt in range(TRIES):
            out = self._call(self.packets.writeTxRx, self.port, servo.id, reg.address, reg.size_bytes, list(data))
            if out is not None and out[0] == sdk.COMM_SUCCESS and out[1] == 0:
                return
        comm, err = (out if out is not None else (sdk.COMM_RX_FAIL, 0))
        raise BackendError(f"joint {self.rig.joints[joint].name}: servo {servo.id} refused {item} = {value} "
                           f"after {TRIES} tries ({self._describe(comm, err)}); check its wiring and power")

    def _describe(self, comm: int, error: int) -> str:
        if comm != sdk.COMM_SUCCESS:
            return self.packets.getTxRxResult(comm).strip()
        return self.packets.getRxPacketError(error).strip()

    def _sync_write(self, item: Item, values) -> None:
        reg = self._register(item)
        param = []  # what GroupSyncWrite would build: ID then the value's bytes, per servo
        for servo_id, value in zip(self.ids, values):
            param.append(servo_id)
            param += int(value).to_bytes(reg.size_bytes, "little", signed=reg.signed)
        for attempt in range(TRIES):
            if self._call(self.packets.syncWriteTxOnly, self.port, reg.address, reg.size_bytes, param,
                          len(param)) == sdk.COMM_SUCCESS:
                return
        raise BackendError(f"sync write of {item} failed {TRIES} times on {self.port_path}; the bus is down?")

    def _register(self, item: Item):
        """The item's register; every supported model keeps the tick-loop items at one address.

        Present Current (126) is Present Load on the XL430: the same two bytes, another unit.
        """
        table = CONTROL_TABLES[self.rig.joints[0].servo.model.name]
        if item == Item.PRESENT_CURRENT and item not in table:
            item = Item.PRESENT_LOAD
        return table[item]

    # --- lifecycle -------------------------------------------------------------------
    def open(self) -> None:
        self._read_groups: dict[Item, sdk.GroupSyncRead] = {}
        self.port = _QuietPort(self.port_path)
        latency = latency_timer_ms(self.port_path)
        if latency is not None:
            self.port.latency_ms = latency
            if latency > 1:
                log.warning("%s: USB latency timer is %g ms; every read waits for it (up to %g ms a tick). "
                            "Set it to 1 ms: echo 1 | sudo tee /sys/bus/usb-serial/devices/%s/latency_timer",
                            self.port_path, latency, 2 * latency, Path(os.path.realpath(self.port_path)).name)
        else:
            self.port.latency_ms = 1.0  # no USB adapter between us and the bus (a pty, a native UART)
        try:
            opened = self.port.openPort() and self.port.setBaudRate(self.baudrate)
        except (OSError, ValueError) as exc:  # serial.SerialException is an OSError
            self.port = None
            raise BackendError(f"cannot open {self.port_path}: {exc}; is the U2D2 plugged in? "
                               "(`puppetrig scan` looks for servos)") from None
        if not opened:
            raise BackendError(f"cannot open {self.port_path} at {self.baudrate} baud")
        self._check_servos()
        self._present_ticks = self._read_positions(strict=True)
        self._configure(self._present_ticks)
        self._sync_write(Item.GOAL_POSITION, np.rint(self._present_ticks).astype(int))
        self._sync_write(Item.TORQUE_ENABLE, [1] * len(self.ids))
        self._torque[:] = True

    def _check_servos(self) -> None:
        problems = []
        for j, joint in enumerate(self.rig.joints):
            out = None
            for attempt in range(TRIES):
                out = self._call(self.packets.ping, self.port, joint.servo.id)
                if out is not None and out[1] == sdk.COMM_SUCCESS:
                    break
            if out is None or out[1] != sdk.COMM_SUCCESS:
                problems.append(f"joint {joint.name}: servo {joint.servo.id} does not answer on {self.port_path} "
                                f"at {self.baudrate} baud (check power, wiring, ID and baud; `puppetrig scan`)")
                continue
            model_number, expected = out[0], joint.servo.model.model_number
            if model_number != expected:
                from kinematics.servos import MODEL_BY_NUMBER

                found = MODEL_BY_NUMBER.get(model_number)
                problems.append(f"joint {joint.name}: servo {joint.servo.id} is "
                                f"{found.name if found else 'an unknown model'} (model number {model_number}), "
                                f"the rig says {joint.servo.model.name} ({expected})")
        if problems:
            raise BackendError("; ".join(problems))

    def _configure(self, present_ticks: np.ndarray) -> None:
        """Torque off, then the EEPROM items (writable only without torque), then profiles and watchdog.

        The position limits are the joint range widened, where needed, to take in where the servo is
        now: a servo found a little outside its range (the player refuses more than 10 degrees) would
        otherwise refuse every goal until one fell inside the limit, and then jump there at full speed.
        With the limits around it, torque comes on holding it where it is and the soft start brings it
        into the range along its profile; the host's limiter never sends it outside again.
        """
        lo, hi = self.map.position_limits(self.rig)
        lo = np.minimum(lo, np.floor(present_ticks)).astype(np.int64)
        hi = np.maximum(hi, np.ceil(present_ticks)).astype(np.int64)
        # Goals are clipped to the limits as written: a goal at a range end rounds to the nearest
        # tick, which can be half a tick past the inward-rounded limit, and the servo drops it.
        self._goal_lo, self._goal_hi = lo.copy(), hi.copy()
        for j, joint in enumerate(self.rig.joints):
            servo = joint.servo
            self._write(j, Item.TORQUE_ENABLE, 0)
            self._write(j, Item.RETURN_DELAY_TIME, 0)
            self._write(j, Item.OPERATING_MODE, int(OperatingMode.POSITION))
            self._write(j, Item.DRIVE_MODE, 0)  # velocity-based profile; direction is the host's job
            self._write(j, Item.MIN_POSITION_LIMIT, int(lo[j]))
            self._write(j, Item.MAX_POSITION_LIMIT, int(hi[j]))
            # Profile Velocity caps the servo's speed a little above the rig's: a net under the host's
            # limiter that never bites a feasible show. Profile Acceleration stays 0 (unlimited): a
            # velocity-based profile plans to stop at every new goal, so with streamed goals it would
            # lag a ramp at speed v by v^2 / 2a (13 deg on arm3's waving wrist in the MuJoCo mock).
            speed_rpm = joint.max_speed * servo.gear_ratio * PROFILE_MARGIN * 60 / (2 * math.pi)
            self._write(j, Item.PROFILE_VELOCITY, max(1, math.ceil(speed_rpm / tables.VELOCITY_UNIT_RPM)))
            self._write(j, Item.PROFILE_ACCELERATION, 0)
            self._write(j, Item.BUS_WATCHDOG, max(1, round(WATCHDOG_MS / tables.BUS_WATCHDOG_UNIT_MS)))

    def close(self) -> None:
        if self.port is not None:
            try:
                self.port.closePort()
            except OSError:
                pass
            self.port = None

    # --- the tick ---------------------------------------------------------------------
    def _read_item(self, item: Item, fast: bool) -> tuple[np.ndarray, np.ndarray]:
        """Values (J,) and a mask (J,) of the servos that answered."""
        reg = self._register(item)
        group = self._read_groups.get(item)
        if group is None:
            group = self._read_groups[item] = sdk.GroupSyncRead(self.port, self.packets, reg.address, reg.size_bytes)
            for servo_id in self.ids:
                group.addParam(servo_id)
        result = self._call(group.fastSyncRead if fast else group.txRxPacket)
        if fast and result == sdk.COMM_SUCCESS:  # every servo's block came: decode them at once
            raw = b"".join(bytes(group.data_dict[servo_id]) for servo_id in self.ids)
            if len(raw) == len(self.ids) * reg.size_bytes:
                kind = f"<{'i' if reg.signed else 'u'}{reg.size_bytes}"
                return np.frombuffer(raw, dtype=kind).astype(float), np.ones(len(self.ids), dtype=bool)
        values = np.zeros(len(self.ids))
        ok = np.zeros(len(self.ids), dtype=bool)
        for j, servo_id in enumerate(self.ids):
            # A failed fast read leaves no trustworthy data; a plain one keeps the servos read before the failure.
            if not group.isAvailable(servo_id, reg.address, reg.size_bytes) or (fast and result != sdk.COMM_SUCCESS):
                continue
            try:  # the SDK keeps a short reply's data as it came: getData then indexes past its end
                raw = int(group.getData(servo_id, reg.address, reg.size_bytes))
            except IndexError:
                continue
            if reg.signed and raw >= 1 << (8 * reg.size_bytes - 1):
                raw -= 1 << (8 * reg.size_bytes)
            values[j], ok[j] = raw, True
        return values, ok

    def _read_one(self, j: int, item: Item) -> float | None:
        """One servo's item by a plain read: finds out who is silent when a group read fails."""
        reg = self._register(item)
        out = self._call(self.packets.readTxRx, self.port, self.ids[j], reg.address, reg.size_bytes)
        if out is None or out[1] != sdk.COMM_SUCCESS or len(out[0]) != reg.size_bytes:
            return None
        return float(int.from_bytes(bytes(out[0]), "little", signed=reg.signed))

    def _read_positions(self, strict: bool = False) -> np.ndarray:
        ticks = self._present_ticks.copy()
        fast = self._use_fast_read
        values, ok = self._read_item(Item.PRESENT_POSITION, fast)
        group_ok = bool(ok.all())
        ticks[ok] = values[ok]
        for j in np.flatnonzero(~ok):  # a group read failed: ask the silent ones one by one
            for attempt in range(TRIES):
                value = self._read_one(j, Item.PRESENT_POSITION)
                if value is not None:
                    ticks[j], ok[j] = value, True
                    break
        if fast and group_ok:
            self._fast_failures = 0
        elif fast and ok.all():
            # Every servo answered on its own, so the failure was Fast Sync Read's (late packets, old firmware).
            self._fast_failures += 1
            if self._fast_failures >= FAST_READ_FAILURES:
                log.info("%s: Fast Sync Read failed %d times; using Sync Read from now on",
                         self.port_path, FAST_READ_FAILURES)
                self._use_fast_read = False
        if strict and not ok.all():
            missing = [self.joints[j].name for j in np.flatnonzero(~ok)]
            raise BackendError(f"no present position from joint(s) {', '.join(missing)} on {self.port_path}")
        self._track_silence(ok)
        return ticks

    def _track_silence(self, ok: np.ndarray) -> None:
        for j, joint in enumerate(self.joints):
            joint.silent_ticks = 0 if ok[j] else joint.silent_ticks + 1
            if joint.silent_ticks >= LOST_AFTER_TICKS and not joint.fault:
                self._fault(j, f"servo {joint.id} stopped answering ({joint.silent_ticks} ticks)")

    def _fault(self, j: int, what: str) -> None:
        joint = self.joints[j]
        joint.fault = what
        message = f"joint {joint.name}: {what}"
        log.error(message)
        if self.rig.on_fault == "stop":
            raise ServoFault(message)

    def _read_slow_item(self) -> None:
        item = SLOW_ITEMS[self._slow_index % len(SLOW_ITEMS)]
        self._slow_index += 1
        values, ok = self._read_item(item, fast=False)
        previous = self._slow.get(item, np.full(len(self.ids), np.nan))
        self._slow[item] = np.where(ok, values, previous)
        if item == Item.HARDWARE_ERROR_STATUS:
            for j in np.flatnonzero(ok & (values != 0)):
                if not self.joints[j].fault:
                    self._fault(j, f"hardware error {describe_hardware_error(int(values[j]))}; "
                                   f"`puppetrig reboot RIG --joint {self.joints[j].name}` clears it")
        elif item == Item.PRESENT_TEMPERATURE:
            for j in np.flatnonzero(ok & (values > self.rig.max_temperature_c)):
                if not self.joints[j].fault:
                    self._fault(j, f"servo {self.joints[j].id} at {values[j]:.0f} C, over the rig's "
                                   f"{self.rig.max_temperature_c:g} C")

    def read_state(self) -> ServoState:
        self._present_ticks = self._read_positions()
        self._read_slow_item()
        raw_velocity = self._slow.get(Item.PRESENT_VELOCITY)
        velocity = None if raw_velocity is None else self.map.velocity_to_rad_s(raw_velocity, tables.VELOCITY_UNIT_RPM)
        return ServoState(position=self.map.to_angles(self._present_ticks), velocity=velocity,
                          temperature_c=self._slow.get(Item.PRESENT_TEMPERATURE),
                          errors=tuple(j.fault for j in self.joints))

    def write_goals(self, angles) -> None:
        ticks = self.map.to_ticks(angles)
        if self._goal_lo is not None:
            ticks = np.clip(ticks, self._goal_lo, self._goal_hi)
        self._sync_write(Item.GOAL_POSITION, ticks)

    def hold(self) -> None:
        if self.port is None:
            return
        self._sync_write(Item.GOAL_POSITION, np.rint(self._present_ticks).astype(int))
        self._sync_write(Item.TORQUE_ENABLE, [1] * len(self.ids))
        self._torque[:] = True

    def relax(self) -> None:
        if self.port is None:
            return
        self._sync_write(Item.TORQUE_ENABLE, [0] * len(self.ids))
        self._torque[:] = False

    def torque(self, joints, on: bool) -> None:
        """Torque on/off per servo, acknowledged; torque on first sets the goal to the present position,
        so a servo moved by hand holds there instead of driving back to its last goal."""
        if self.port is None:
            return
        mask = joint_mask(joints, self.rig.n_joints)
        for j in np.flatnonzero(mask):
            if on:  # read now: the hand may have moved it since the last tick
                present = self._read_one(j, Item.PRESENT_POSITION)
                if present is None:
                    raise BackendError(f"joint {self.rig.joints[j].name}: servo {self.ids[j]} did not report "
                                       "its position; torque stays off")
                self._present_ticks[j] = present
                self._write(j, Item.GOAL_POSITION, int(np.rint(present)))
            self._write(j, Item.TORQUE_ENABLE, int(bool(on)))
            self._torque[j] = bool(on)


def describe_hardware_error(bits: int) -> str:
    """'overload, overheating' for Hardware Error Status bits."""
    names = [flag.name.lower().replace("_", " ") for flag in HardwareError if bits & flag]
    return ", ".join(names) or f"0x{bits:02x}"


# --- bus tools: scan and reboot ---------------------------------------------------------

@dataclass(frozen=True)
class FoundServo:
    id: int
    model_number: int
    firmware: int
    baudrate: int

    @property
    def model_name(self) -> str:
        from kinematics.servos import MODEL_BY_NUMBER

        model = MODEL_BY_NUMBER.get(self.model_number)
        return model.name if model else f"unknown model {self.model_number}"


def _open_port(path: str, baudrate: int) -> _QuietPort:
    port = _QuietPort(path)
    latency = latency_timer_ms(path)
    port.latency_ms = latency if latency is not None else 1.0
    try:
        if not (port.openPort() and port.setBaudRate(baudrate)):
            raise BackendError(f"cannot open {path} at {baudrate} baud")
    except (OSError, ValueError) as exc:
        raise BackendError(f"cannot open {path}: {exc}; is the U2D2 plugged in?") from None
    return port


def scan(path: str, baudrates) -> list[FoundServo]:
    """Broadcast-ping the bus at each baud rate; every servo that answers, with its firmware."""
    packets = sdk.PacketHandler(PROTOCOL)
    found = []
    for baud in baudrates:
        port = _open_port(path, baud)
        try:
            try:
                answers, result = packets.broadcastPing(port)
            finally:
                port.is_using = False
            if result != sdk.COMM_SUCCESS:
                continue
            for servo_id, (model_number, firmware) in sorted(answers.items()):
                found.append(FoundServo(servo_id, model_number, firmware, baud))
        finally:
            port.closePort()
    return found


def reboot(path: str, baudrate: int, servo_id: int) -> None:
    """Reboot one servo (clears a latched hardware error; torque comes back off)."""
    port = _open_port(path, baudrate)
    packets = sdk.PacketHandler(PROTOCOL)
    try:
        try:
            result, error = packets.reboot(port, servo_id)
        finally:
            port.is_using = False
        if result != sdk.COMM_SUCCESS:
            raise BackendError(f"servo {servo_id} did not acknowledge the reboot on {path} at {baudrate} baud: "
                               f"{packets.getTxRxResult(result).strip()}")
    finally:
        port.closePort()
