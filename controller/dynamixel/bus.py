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
  `protocol.crc16` and skips that pass (for what still goes the SDK's way: configuration, single
  reads, the fallbacks below);
- in the tick it is the SDK's Python that costs (32 servos: 0.37 ms of host time a cycle, near half
  the 4 Mbit/s bus's 2.2 ms): ``rxPacket`` gathers a reply in byte lists over several ``readPort``
  calls, searches them for the header and copies them through ``removeStuffing``; GroupSyncRead
  parses a reply servo by servo; pyserial's write converts a list byte by byte and selects after
  every write. So the tick's transactions bypass the SDK's packet and group code, keeping its rules
  (``clearPort`` before each write, its packet timeout, the same bytes): the goals' Sync Write is
  packed by `protocol.SyncWritePacker` and written in one ``os.write``; a (Fast) Sync Read's request
  is built once (it never changes) and its reply read whole (`_QuietPort.read_packets`, a select a
  chunk) and checked in one struct call by `protocol.FastSyncReadStatus` / `SyncReadStatuses`
  (headers, IDs in order, LEN, CRC). A reply of any other shape (short, late, corrupt, a stranger's,
  noise before it, stuffed) is handed back unread to the SDK's parser, so it comes to what it always
  came to; ``fast_path = False`` takes the SDK's route throughout. As in the SDK's group reads, the
  servos' ERR bytes are not looked at (Hardware Error Status, read in rotation, reports faults);
- GroupSyncRead keeps the last read's data: a Fast Sync Read reply that names a servo twice leaves
  another with its data of the tick before, and a read whose write fails leaves the last read
  available: both are emptied first, so that servo counts as silent and is asked on its own.
"""

from __future__ import annotations

import logging
import math
import os
import select
import struct
import termios
import time
from dataclasses import dataclass
from pathlib import Path

import dynamixel_sdk as sdk
import numpy as np
import serial

from kinematics import Rig

from controller.backend import Backend, BackendError, PerJointTorque, ServoState, joint_mask
from controller.dynamixel.servo_map import ServoMap
from controller.dynamixel import protocol, tables
from controller.dynamixel.tables import CONTROL_TABLES, HardwareError, Item, OperatingMode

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
    """PortHandler that sleeps in select() instead of spinning, on a monotonic clock, writes a packet in
    one os.write, and reads a whole packet in one go (`read_packets`); bytes given back with `unread`
    are the first that the SDK's own parser reads next."""

    latency_ms = DEFAULT_LATENCY_MS
    _unread = b""

    def getCurrentTime(self):  # noqa: N802 (SDK name); ms, monotonic so clock jumps cannot cut a read
        return time.monotonic() * 1000.0

    def setPacketTimeout(self, packet_length):  # noqa: N802
        self.packet_start_time = self.getCurrentTime()
        self.packet_timeout = self.tx_time_per_byte * packet_length + self.latency_ms * 2.0 + 2.0

    def clearPort(self):  # noqa: N802
        if not self.ser.is_open:
            raise serial.PortNotOpenError()
        self._unread = b""
        try:
            termios.tcflush(self.ser.fd, termios.TCIFLUSH)  # pyserial's reset_input_buffer, two calls fewer
        except termios.error as exc:  # an unplugged adapter: a serial error, so the tick reports it by joint
            raise serial.SerialException(f"could not flush {self.port_name}: {exc}") from None

    def readPort(self, length):  # noqa: N802
        if self._unread:
            data, self._unread = self._unread[:length], self._unread[length:]
            return data
        data = self.ser.read(length)
        if data:
            return data
        remaining_s = (self.packet_start_time + self.packet_timeout - self.getCurrentTime()) / 1000.0
        if remaining_s > 0:
            select.select([self.ser.fileno()], [], [], min(remaining_s, 0.05))
            return self.ser.read(length)
        return data

    def writePort(self, packet):  # noqa: N802
        # pyserial's write converts a list byte by byte and selects for room after every write; the fd
        # is non-blocking, so a full output buffer (EAGAIN) waits in select here as it does there.
        if not self.ser.is_open:
            raise serial.PortNotOpenError()
        data, fd, written = memoryview(bytes(packet)), self.ser.fd, 0
        while written < len(data):
            try:
                written += os.write(fd, data[written:])
            except (BlockingIOError, InterruptedError):
                select.select([], [fd], [])
        return written

    def read_packets(self, size: int, heads) -> bytes:
        """Up to `size` bytes, waiting until the packet timeout (`setPacketTimeout`) at most, and no more
        once a head is not where `heads` (offset, bytes) says: replies of another shape are the SDK's
        to judge, as they come.

        pyserial's read, with the packet's deadline as select's timeout: one wake-up a chunk.
        """
        if not self.ser.is_open:
            raise serial.PortNotOpenError()
        fd, deadline_ms, data, checked = self.ser.fd, self.packet_start_time + self.packet_timeout, b"", 0
        while len(data) < size:
            wait_s = max(deadline_ms - self.getCurrentTime(), 0.0) / 1000.0
            if not select.select([fd], [], [], wait_s)[0]:
                break
            chunk = os.read(fd, size - len(data))
            if not chunk:  # ready but empty: what pyserial reports as a vanished device
                raise serial.SerialException("device reports readiness to read but returned no data")
            data += chunk
            while checked < len(heads) and heads[checked][0] + len(heads[checked][1]) <= len(data):
                offset, head = heads[checked]
                if data[offset:offset + len(head)] != head:
                    return data
                checked += 1
        return data

    def unread(self, data: bytes) -> None:
        self._unread = bytes(data) + self._unread


@dataclass(frozen=True)
class _GroupRead:
    """One (Fast) Sync Read of one item from the rig's servos, laid out once."""

    fast: bool
    request: bytes  # what GroupSyncRead sends: it never changes, nor its CRC
    reply: protocol.FastSyncReadStatus | protocol.SyncReadStatuses  # the reply when every servo answers
    timeout_bytes: int  # syncReadTx's packet timeout: (11 + data bytes) per servo


@dataclass
class _Joint:
    """Per-servo bookkeeping, by rig joint index."""

    name: str
    id: int
    silent_ticks: int = 0
    fault: str = ""


class DynamixelBackend(PerJointTorque, Backend):
    """Real servos on a serial port. `port` / `baudrate` override the rig's `bus:`."""

    name = "dynamixel"
    #: False: the tick's transactions go through dynamixel-sdk's own group classes and parser, as they
    #: did before the fast path; the tests' reference for it, and a way round it should a bus need one.
    fast_path = True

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
        self._any_silent = False  # a joint's silent_ticks is above 0
        self._all_answered = np.ones(rig.n_joints, dtype=bool)  # read-only: the mask when every servo answered
        self._all_answered.setflags(write=False)
        self._registers: dict[Item, tables.Register] = {}
        self._slow_index = 0
        self._present_ticks = np.zeros(rig.n_joints)
        self._slow: dict[Item, np.ndarray] = {}
        self._torque = np.zeros(rig.n_joints, dtype=bool)
        self._goal_lo = self._goal_hi = None  # the Min/Max Position Limits written at open, ticks (J,)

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
        send = self._sync_write_try(item, values)
        for attempt in range(TRIES):
            if send() == sdk.COMM_SUCCESS:
                return
        raise BackendError(f"sync write of {item} failed {TRIES} times on {self.port_path}; the bus is down?")

    def _sync_write_try(self, item: Item, values):
        """One try of the Sync Write: the packet packed by `protocol.SyncWritePacker`, or for values it
        does not take (floats, out of range) the SDK's route, which raises what it always raised."""
        reg = self._register(item)
        packet = self._pack(item, reg, values)
        if packet is not None:
            return lambda: self._call(self._send, packet)
        param = []  # what GroupSyncWrite would build: ID then the value's bytes, per servo
        for servo_id, value in zip(self.ids, values):
            param.append(servo_id)
            param += int(value).to_bytes(reg.size_bytes, "little", signed=reg.signed)
        return lambda: self._call(self.packets.syncWriteTxOnly, self.port, reg.address, reg.size_bytes,
                                  param, len(param))

    def _pack(self, item: Item, reg, values) -> bytes | None:
        if item not in self._packers:
            self._packers[item] = self._packer(reg)
        packer = self._packers[item]
        if packer is None or not self.fast_path:
            return None
        try:
            return packer.pack(np.asarray(values).tolist())
        except (TypeError, ValueError, struct.error):
            return None

    def _packer(self, reg) -> protocol.SyncWritePacker | None:
        """None where the SDK would refuse the packet (over its 1024-byte buffer): its route then fails as it did."""
        try:
            packer = protocol.SyncWritePacker(reg.address, reg.size_bytes, self.ids, reg.signed)
        except ValueError:
            return None
        return packer if packer.size <= sdk.TXPACKET_MAX_LEN else None

    def _send(self, packet: bytes) -> int:
        """What the SDK's txPacket does with a finished packet: refuse a busy port, drop stale input, write."""
        port = self.port
        if port.is_using:
            return sdk.COMM_PORT_BUSY
        port.is_using = True
        port.clearPort()
        return sdk.COMM_SUCCESS if port.writePort(packet) == len(packet) else sdk.COMM_TX_FAIL

    def _register(self, item: Item) -> tables.Register:
        """The item's register; every supported model keeps the tick-loop items at one address.

        Present Current (126) is Present Load on the XL430: the same two bytes, another unit.
        """
        reg = self._registers.get(item)
        if reg is None:
            table = CONTROL_TABLES[self.rig.joints[0].servo.model.name]
            reg = self._registers[item] = table[Item.PRESENT_LOAD if item == Item.PRESENT_CURRENT
                                                and item not in table else item]
        return reg

    # --- lifecycle -------------------------------------------------------------------
    def open(self) -> None:
        self._read_groups: dict[Item, sdk.GroupSyncRead] = {}
        self._group_reads: dict[tuple[Item, bool], _GroupRead | None] = {}
        self._packers: dict[Item, protocol.SyncWritePacker | None] = {}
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
    def _read_item(self, item: Item, fast: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Values (J,) and a mask (J,) of the servos that answered; None: all of them, in one read."""
        reg = self._register(item)
        group = self._group(item, reg)
        # A read that fails before the SDK's rxPacket runs (a write error) would leave the last read's
        # data available: not this tick's.
        group.last_result = False
        plan = self._group_read_plan(item, reg, fast) if self.fast_path else None
        if plan is not None:
            result = self._call(self._group_read, plan, group)
            if isinstance(result, np.ndarray):
                return result, None
        elif fast:
            self._forget(group)
            result = self._call(group.fastSyncRead)
        else:
            result = self._call(group.txRxPacket)
        return self._sdk_values(group, reg, fast, result)

    def _group(self, item: Item, reg) -> sdk.GroupSyncRead:
        group = self._read_groups.get(item)
        if group is None:
            group = self._read_groups[item] = sdk.GroupSyncRead(self.port, self.packets, reg.address, reg.size_bytes)
            for servo_id in self.ids:
                group.addParam(servo_id)
        return group

    def _sdk_values(self, group: sdk.GroupSyncRead, reg, fast: bool, result) -> tuple[np.ndarray, np.ndarray | None]:
        """`_read_item`'s answer from what the SDK's group read left in `group`."""
        if fast and result == sdk.COMM_SUCCESS:  # every servo's block came: decode them at once
            raw = b"".join(bytes(group.data_dict[servo_id]) for servo_id in self.ids)
            if len(raw) == len(self.ids) * reg.size_bytes:
                kind = f"<{'i' if reg.signed else 'u'}{reg.size_bytes}"
                return np.frombuffer(raw, dtype=kind).astype(float), None
        values = np.zeros(len(self.ids))
        ok = np.zeros(len(self.ids), dtype=bool)
        for j, servo_id in enumerate(self.ids):
            # A failed fast read leaves no trustworthy data; a failed plain one none available (last_result).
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

    def _forget(self, group: sdk.GroupSyncRead) -> None:
        # fastSyncRead fills data_dict by the IDs in the reply: one that named a servo twice would leave
        # another with the last tick's data, taken for new. Emptied, that servo is read on its own.
        for servo_id in self.ids:
            group.data_dict[servo_id] = []

    def _group_read_plan(self, item: Item, reg, fast: bool) -> _GroupRead | None:
        """The item's (Fast) Sync Read, laid out once; None where the SDK's buffers (1024 bytes) refuse
        it (its own route then fails as it always did)."""
        key = (item, fast)
        if key not in self._group_reads:
            self._group_reads[key] = None
            try:
                request = (protocol.fast_sync_read if fast else protocol.sync_read)(reg.address, reg.size_bytes,
                                                                                     self.ids)
                layout = protocol.FastSyncReadStatus if fast else protocol.SyncReadStatuses
                reply = layout(reg.size_bytes, self.ids, reg.signed)
            except ValueError:
                return None
            length_field = reply.size - 7  # all but header, ID and LEN: what rxPacket holds to its maximum
            if len(request) <= sdk.TXPACKET_MAX_LEN and (not fast or length_field <= sdk.RXPACKET_MAX_LEN):
                self._group_reads[key] = _GroupRead(fast, request, reply, (11 + reg.size_bytes) * len(self.ids))
        return self._group_reads[key]

    def _group_read(self, plan: _GroupRead, group: sdk.GroupSyncRead):
        """GroupSyncRead's fastSyncRead or txRxPacket, reading the reply in one go: values (J,) float when it
        came whole and right, else the SDK's result for the same bytes (its parser reads them again)."""
        result = self._send(plan.request)
        if result != sdk.COMM_SUCCESS:
            return result
        self.port.setPacketTimeout(plan.timeout_bytes)  # as syncReadTx: from the end of the write
        raw = self.port.read_packets(plan.reply.size, plan.reply.heads)
        try:
            return np.array(plan.reply.unpack(raw)[1], dtype=float)  # ERR bytes ignored, as the SDK does
        except protocol.ProtocolError:
            self.port.unread(raw)
        if plan.fast:
            self._forget(group)
            return group.fastSyncReadRxPacket()
        return group.rxPacket()

    def _read_one(self, j: int, item: Item) -> float | None:
        """One servo's item by a plain read: finds out who is silent when a group read fails."""
        reg = self._register(item)
        out = self._call(self.packets.readTxRx, self.port, self.ids[j], reg.address, reg.size_bytes)
        if out is None or out[1] != sdk.COMM_SUCCESS or len(out[0]) != reg.size_bytes:
            return None
        return float(int.from_bytes(bytes(out[0]), "little", signed=reg.signed))

    def _read_positions(self, strict: bool = False) -> np.ndarray:
        fast = self._use_fast_read
        values, ok = self._read_item(Item.PRESENT_POSITION, fast)
        if ok is None or ok.all():  # the group read came whole: the usual tick
            if fast:
                self._fast_failures = 0
            if self._any_silent:
                self._track_silence(self._all_answered)
            return values
        ticks = self._present_ticks.copy()
        ticks[ok] = values[ok]
        for j in np.flatnonzero(~ok):  # a group read failed: ask the silent ones one by one
            for attempt in range(TRIES):
                value = self._read_one(j, Item.PRESENT_POSITION)
                if value is not None:
                    ticks[j], ok[j] = value, True
                    break
        if fast and ok.all():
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
        if not self._any_silent and ok.all():
            return  # nobody was silent and nobody is: every count stays 0
        self._any_silent = True  # until counted again below (a fault may raise on the way)
        for j, joint in enumerate(self.joints):
            joint.silent_ticks = 0 if ok[j] else joint.silent_ticks + 1
            if joint.silent_ticks >= LOST_AFTER_TICKS and not joint.fault:
                self._fault(j, f"servo {joint.id} stopped answering ({joint.silent_ticks} ticks)")
        self._any_silent = any(joint.silent_ticks for joint in self.joints)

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
        ok = self._all_answered if ok is None else ok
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
            ticks = np.minimum(np.maximum(ticks, self._goal_lo), self._goal_hi)  # np.clip, at half its overhead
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
