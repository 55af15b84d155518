"""The ``dynamixel`` backend: real X-series servos through ROBOTIS's dynamixel-sdk (Protocol 2.0).

Joint radians in rig joint order, arrays (J,). The module reads as the backend runs: open, the tick,
the end (hold / relax / torque, close), then the transactions they are made of. The SDK's port and
packet handler are `controller.dynamixel.port`'s, scan and reboot `controller.dynamixel.scan`'s; the
SDK is imported only inside ``controller/dynamixel/``.

Open: ping every servo of the rig and check its model (the missing IDs one line, the wrong models
another: `controller.dynamixel.roll_call`), refuse latched hardware errors (every such joint named,
with the reboot that clears it); with torque off write Return Delay Time 0, Operating Mode position,
Drive Mode velocity-based profile, the joint range as Min/Max Position Limit, Profile Velocity a little above
the rig's speed limit (a second net under the host's limiter) with Profile Acceleration 0,
and the Bus Watchdog (the servo stops by itself when the host goes silent); read the present pose
(the player's soft start starts there), set the goals to it, then torque on.

Each tick: one GroupSyncWrite of all goal positions; one read of all present positions (Fast Sync
Read, falling back to Sync Read for good after `FAST_READ_FAILURES` failures); and one more read per
tick in rotation (`controller.dynamixel.slow_reads`: present current / load with velocity, input voltage
with temperature, hardware error status) so no tick pays for all of them.

One backend drives one bus; a rig with several (`buses:`) runs one of these per bus, each on the rig's share
on its bus (`Rig.on_bus`), side by side (`controller.dynamixel.buses`), and `bus_label` then names the bus in
every fault.

Every reply is checked against its request (`controller.dynamixel.port.PacketHandler`: the asked ID,
a status, the parameters asked for, the CRC), and the tick's reads are each of a length no other has
(positions 4 bytes, the slow runs 6, 3 and 1): a reply that comes late, after its request timed out,
is taken neither for another servo's nor for another register's; it is a bad reply, or the same
register's value a moment older. Stale bytes are dropped before every request (``clearPort``).

Faults, by kind (`controller.dynamixel.errors`, all BackendErrors): the port or adapter gone is
`ConnectionLost`, raised at once and naming the port; no reply (`ServoSilent`) or a malformed one
(`BadReply`) is retried within the tick (once, for a servo silent the tick before); a servo silent
`LOST_AFTER_TICKS` ticks in a row and `LOST_AFTER_S` since its last answer, a servo
that answers a read with an error, a hardware error bit, or a temperature over the rig's
`bus.max_temperature_c` is a fault reported by joint name. The rig's ``on_fault`` decides: ``stop``
raises it (`ServoSilent` for a lost servo, else `ServoFault`; the player then applies ``on_stop`` and
exits 4), ``continue`` reports it in `ServoState.errors` and keeps the rest going. Any other exception
(a ValueError from our own decoding) is a bug, and propagates as one.

The SDK's traps, and how the tick gets round its Python (one Sync Write, one (Fast) Sync Read, each
read and checked whole), are the port's (`controller.dynamixel.port`) and the group transactions'
(`controller.dynamixel.group_io`); ``fast_path = False`` takes the SDK's own route throughout.
"""

from __future__ import annotations

import logging
import math
import os
import time
from dataclasses import dataclass
from pathlib import Path

import dynamixel_sdk as sdk
import numpy as np

from kinematics import Rig

from controller.backend import Backend, BackendError, PerJointTorque, ServoState, joint_mask
from controller.dynamixel import protocol, roll_call, tables
from controller.dynamixel.errors import BadReply, ConnectionLost, ServoFault, ServoSilent, describe_hardware_error
from controller.dynamixel.group_io import GroupIO
from controller.dynamixel.port import PacketHandler, QuietPort, open_port
from controller.dynamixel.servo_map import ServoMap
from controller.dynamixel.slow_reads import SLOW_ITEMS, SLOW_READS, SlowReads
from controller.dynamixel.tables import CONTROL_TABLES, Item, OperatingMode

log = logging.getLogger(__name__)

__all__ = ["DynamixelBackend", "SLOW_ITEMS", "SLOW_READS"]

TRIES = 3                    # attempts of one transaction within a tick
FAST_READ_FAILURES = 3       # consecutive Fast Sync Read failures before using plain Sync Read for good
LOST_AFTER_TICKS = 3         # a servo silent this many ticks in a row, and
LOST_AFTER_S = 0.05          # for this long since its last answer, is lost (named well within 100 ms)
WATCHDOG_MS = 100            # the servo stops by itself this long after the host's last packet
PROFILE_MARGIN = 1.25        # servo-side profile limits, as a multiple of the rig's
OPEN_DEADLINE_S = 1.0        # open waits this long for a servo's first answer (a bus still starting up)
#: What another try within the tick may cure: line noise, a late servo.
RETRIED = (ServoSilent, BadReply)


@dataclass
class _Joint:
    """Per-servo bookkeeping, by rig joint index."""

    name: str
    id: int
    silent_ticks: int = 0
    answered_s: float = 0.0  # monotonic s of its last answer, while others were silent (see `_whole_s`)
    fault: str = ""


class DynamixelBackend(SlowReads, PerJointTorque, Backend):
    """Real servos on a serial port. `port` / `baudrate` override the rig's `bus:`."""

    name = "dynamixel"
    #: False: the tick's transactions go through dynamixel-sdk's own group classes and parser, as they
    #: did before the fast path; the tests' reference for it, and a way round it should a bus need one.
    fast_path = True
    #: Open pings each servo at least `TRIES` times, and a silent one again until this long after open began.
    open_deadline_s = OPEN_DEADLINE_S
    #: Before each fault's message: "" for a rig's one bus; "bus NAME: " where the rig has several.
    bus_label = ""

    def __init__(self, rig: Rig, port: str | None = None, baudrate: int | None = None):
        super().__init__(rig)
        self.port_path = port or rig.bus_port
        self.baudrate = baudrate or rig.bus_baudrate
        self.map = ServoMap.from_rig(rig)
        self.joints = [_Joint(j.name, j.servo.id) for j in rig.joints]
        self.ids = [j.servo.id for j in rig.joints]
        self.port: QuietPort | None = None
        self.packets = PacketHandler()
        self._group_io: GroupIO | None = None  # the tick's Sync Write and (Fast) Sync Read, from open on
        self._use_fast_read = True
        self._fast_failures = 0
        self._any_silent = False  # a joint's silent_ticks is above 0
        self._whole_s = 0.0  # monotonic s of the last position read every servo answered
        self.now = time.monotonic  # the silence clock (s); a test's simulated clock replaces it
        self._all_answered = np.ones(rig.n_joints, dtype=bool)  # read-only: the mask when every servo answered
        self._all_answered.setflags(write=False)
        self._registers: dict[Item | tuple[Item, ...], tables.Register] = {}
        self._slow_index = 0
        self._present_ticks = np.zeros(rig.n_joints)
        self._slow: dict[Item, np.ndarray] = {}
        self._torque = np.zeros(rig.n_joints, dtype=bool)
        self._goal_lo = self._goal_hi = None  # the Min/Max Position Limits written at open, ticks (J,)
        self._open_deadline = 0.0  # monotonic s: while open runs, silent servos are asked again until then

    # --- open ----------------------------------------------------------------------------
    def open(self) -> None:
        self.port = open_port(self.port_path, self.baudrate, hint=" (`puppetrig scan` looks for servos)")
        self._group_io = GroupIO(self.port, self.packets, self.ids, self.fast_path)
        latency = self.port.latency_ms
        if latency > 1:
            log.warning("%s: USB latency timer is %g ms; every read waits for it (up to %g ms a tick). "
                        "Set it to 1 ms: echo 1 | sudo tee /sys/bus/usb-serial/devices/%s/latency_timer",
                        self.port_path, latency, 2 * latency, Path(os.path.realpath(self.port_path)).name)
        # A bus that starts slowly (servos still booting after power-on, an emulator not yet scheduled on a
        # busy host) answers within `open_deadline_s`: until then open asks again rather than give up.
        self._open_deadline = time.monotonic() + self.open_deadline_s
        try:
            self._check_servos()
            self._check_latched_errors()
            self._present_ticks = self._first_positions()
            self._configure(self._present_ticks)
        finally:
            self._open_deadline = 0.0
        self._sync_write(Item.GOAL_POSITION, np.rint(self._present_ticks).astype(int))
        self._sync_write(Item.TORQUE_ENABLE, [1] * len(self.ids))
        self._torque[:] = True

    def _check_servos(self) -> None:
        """Every servo answers a ping and is the rig's model: else one line for all the missing, one for all
        the wrong models (`controller.dynamixel.roll_call`)."""
        from kinematics.servos import MODEL_BY_NUMBER

        silent, wrong = [], []
        for joint in self.rig.joints:
            attempt = 0
            while True:
                # The ping's ERR byte is not looked at: a latched hardware error is `_check_latched_errors`'s.
                model_number, comm, _ = self.port.transaction(self.packets.ping, self.port, joint.servo.id)
                kind = self._failure(comm)
                attempt += 1
                if kind is None or not self._try_again(attempt):
                    break
            if kind is not None:  # silent, or garbled, every time
                silent.append(roll_call.Absent(joint.name, joint.servo.id))
            elif model_number != joint.servo.model.model_number:
                found = MODEL_BY_NUMBER.get(model_number)
                wrong.append(roll_call.Absent(joint.name, joint.servo.id,
                                              f"{found.name if found else 'an unknown model'} ({model_number})"))
        problems = []
        if silent:
            problems.append(roll_call.not_answering(silent, self.rig.n_joints, self.port_path, self.baudrate))
        if wrong:
            expected = {j.name: f"{j.servo.model.name} ({j.servo.model.model_number})" for j in self.rig.joints}
            problems.append(roll_call.wrong_models(wrong, expected))
        if problems:
            raise BackendError("; ".join(problems))

    def _check_latched_errors(self) -> None:
        """A servo holding a hardware error (it latches until a reboot, torque stays off): named, all at once,
        before anything is written. Its status packets carry only the alert bit, which refuses nothing."""
        latched = []
        for j, joint in enumerate(self.joints):
            bits = int(self._read_one_retried(j, Item.HARDWARE_ERROR_STATUS, "hardware error status",
                                              "nothing was written"))
            if bits:
                latched.append(roll_call.Absent(joint.name, joint.id, describe_hardware_error(bits)))
        if latched:
            raise ServoFault(roll_call.latched_errors(latched, roll_call.rig_file(self.rig.path)))

    def _try_again(self, attempts: int) -> bool:
        """Another try after `attempts` failed ones: up to `TRIES`, and while open is within its deadline."""
        return attempts < TRIES or time.monotonic() < self._open_deadline

    def _first_positions(self) -> np.ndarray:
        """Every servo's present position at open (the soft start's start), asked again until the deadline."""
        while True:
            try:
                return self._read_positions(strict=True)
            except ServoSilent:
                if time.monotonic() >= self._open_deadline:
                    raise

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

    # --- the tick -------------------------------------------------------------------------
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

    def _read_positions(self, strict: bool = False) -> np.ndarray:
        fast = self._use_fast_read
        values, ok = self._read_item(Item.PRESENT_POSITION, fast)
        if ok is None or ok.all():  # the group read came whole: the usual tick
            if fast:
                self._fast_failures = 0
            self._whole_s = self.now()
            if self._any_silent:
                self._track_silence(self._all_answered)
            return values
        ticks = self._present_ticks.copy()
        ticks[ok] = values[ok]
        for j in np.flatnonzero(~ok):  # a group read failed: ask the silent ones one by one
            failure = None
            # Each try of a servo that is gone costs a packet timeout: one that was silent last tick too is
            # asked once, so the ticks of a vanished servo stay near their period and it is named in time.
            for attempt in range(1 if self.joints[j].silent_ticks else TRIES):
                try:
                    ticks[j] = self._read_one(j, Item.PRESENT_POSITION)
                except (*RETRIED, ServoFault) as exc:  # noise, late, or refused (a garbled request): ask again
                    failure = exc
                    continue
                ok[j] = True
                break
            if isinstance(failure, ServoFault) and not ok[j] and not self.joints[j].fault:
                self._fault(j, f"servo {self.ids[j]} answered a read of its position with an error ({failure})")
        if fast and ok.all():
            # Every servo answered on its own, so the failure was Fast Sync Read's (late packets, old firmware).
            self._fast_failures += 1
            if self._fast_failures >= FAST_READ_FAILURES:
                log.info("%s: Fast Sync Read failed %d times; using Sync Read from now on",
                         self.port_path, FAST_READ_FAILURES)
                self._use_fast_read = False
        if strict and not ok.all():
            missing = [self.joints[j].name for j in np.flatnonzero(~ok)]
            raise ServoSilent(f"no present position from joint(s) {', '.join(missing)} on {self.port_path}")
        self._track_silence(ok)
        return ticks

    def _track_silence(self, ok: np.ndarray) -> None:
        """Lost: silent `LOST_AFTER_TICKS` ticks in a row and `LOST_AFTER_S` since its last answer (its ticks
        run late, each try a timeout; by ticks too, so one slow tick of a paused host is no loss). Line noise
        is cured by the tick's retries and never counts."""
        if not self._any_silent and ok.all():
            return  # nobody was silent and nobody is: every count stays 0
        self._any_silent = True  # until counted again below (a fault may raise on the way)
        now = self.now()
        for j, joint in enumerate(self.joints):
            if ok[j]:
                joint.silent_ticks, joint.answered_s = 0, now
                continue
            joint.silent_ticks += 1
            quiet_s = now - max(joint.answered_s, self._whole_s)
            if joint.silent_ticks >= LOST_AFTER_TICKS and quiet_s >= LOST_AFTER_S and not joint.fault:
                self._fault(j, f"servo {joint.id} stopped answering (silent {quiet_s * 1000:.0f} ms, "
                               f"{joint.silent_ticks} ticks)", ServoSilent)
        self._any_silent = any(joint.silent_ticks for joint in self.joints)

    def _fault(self, j: int, what: str, kind: type[BackendError] = ServoFault) -> None:
        """Joint j is lost (`ServoSilent`) or faulty (`ServoFault`): remembered for `ServoState.errors`,
        logged, and raised when the rig's on_fault is `stop`."""
        joint = self.joints[j]
        joint.fault = what
        message = f"{self.bus_label}joint {joint.name}: {what}"
        log.error(message)
        if self.rig.on_fault == "stop":
            raise kind(message)

    def _read_item(self, item: Item, fast: bool) -> tuple[np.ndarray, np.ndarray | None]:
        """Values (J,) and a mask (J,) of the servos that answered; None: all of them, in one read."""
        return self._group_io.read(item, self._register(item), fast)

    def _read_one(self, j: int, item: Item) -> float:
        """One servo's item by a plain read: finds out who is silent when a group read fails. Raises
        ServoSilent, BadReply (corrupt, or the wrong length) or ServoFault (an error number in the
        status), in the SDK's words; the caller names the joint."""
        reg = self._register(item)
        data, comm, error = self.port.transaction(self.packets.readTxRx, self.port, self.ids[j], reg.address,
                                                  reg.size_bytes)
        kind = self._failure(comm, error)
        if kind is not None:
            raise kind(self._describe(comm, error))
        if len(data) != reg.size_bytes:
            raise BadReply(f"{len(data)} bytes of {item}, not {reg.size_bytes}")
        return float(int.from_bytes(bytes(data), "little", signed=reg.signed))

    def _read_one_retried(self, j: int, item: Item, what: str, consequence: str) -> float:
        """`_read_one`, tried `TRIES` times (noise, a late reply, a refused garbled request)."""
        for attempt in range(TRIES):
            try:
                return self._read_one(j, item)
            except (*RETRIED, ServoFault) as exc:
                failure = exc
        raise type(failure)(f"joint {self.rig.joints[j].name}: servo {self.ids[j]} did not report its "
                            f"{what} after {TRIES} tries ({failure}); {consequence}") from None

    # --- the end --------------------------------------------------------------------------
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
                present = self._read_one_retried(j, Item.PRESENT_POSITION, "position", "torque stays off")
                self._present_ticks[j] = present
                self._write(j, Item.GOAL_POSITION, int(np.rint(present)))
            self._write(j, Item.TORQUE_ENABLE, int(bool(on)))
            self._torque[j] = bool(on)

    def close(self) -> None:
        if self.packets.bad_replies:  # told once, at the end: each was retried within its tick
            log.warning("%s%s: %d replies did not fit their request (late, or of another shape) and were retried; "
                        "none was taken as a value", self.bus_label, self.port_path, self.packets.bad_replies)
            self.packets.bad_replies = 0
        if self.port is not None:
            try:
                self.port.closePort()
            except OSError:
                pass
            self.port = None

    # --- transactions -----------------------------------------------------------------------
    def _failure(self, comm: int, error: int = 0) -> type[BackendError] | None:
        """What an SDK transaction's result and status error came to: None (success), ServoSilent (no
        status packet; one from another ID is skipped by the SDK, so it reads as none), BadReply (a
        corrupt or cut-short one) or ServoFault (an error number in it). A result no servo causes raises
        here: the port took part of a packet (ConnectionLost), or the SDK refused the packet (BackendError).

        The alert bit (0x80) alone is no failure: in Protocol 2.0 it says a hardware error is latched, and
        the instruction was carried out (its error number, bits 0-6, is 0). The SDK leaves the judging to
        its caller (its getRxPacketError names the alert before any error number); its group reads, and
        ours, never look at it. Hardware Error Status says which error it is: read at open
        (`_check_latched_errors`) and in rotation."""
        if comm == sdk.COMM_SUCCESS:
            return ServoFault if error & protocol.ERROR_NUMBER_MASK else None
        if comm == sdk.COMM_RX_TIMEOUT:
            return ServoSilent
        if comm == sdk.COMM_RX_CORRUPT:
            return BadReply
        kind = ConnectionLost if comm == sdk.COMM_TX_FAIL else BackendError
        raise kind(f"{self.port_path}: {self._describe(comm, error)}")

    def _describe(self, comm: int, error: int) -> str:
        if comm != sdk.COMM_SUCCESS:
            return self.packets.getTxRxResult(comm).strip()
        return self.packets.getRxPacketError(error & protocol.ERROR_NUMBER_MASK).strip()  # the error, not the alert

    def _write(self, joint: int, item: Item, value: int) -> None:
        """Acknowledged write of one item, retried; for configuration, not the tick loop. An error number in
        the status is a refusal; the alert bit is not (open has refused a latched hardware error already)."""
        servo = self.rig.joints[joint].servo
        reg = CONTROL_TABLES[servo.model.name][item]
        data = int(value).to_bytes(reg.size_bytes, "little", signed=reg.signed)
        attempt = 0
        while True:
            comm, error = self.port.transaction(self.packets.writeTxRx, self.port, servo.id, reg.address,
                                                reg.size_bytes, list(data))
            kind = self._failure(comm, error)
            attempt += 1
            if kind is None:
                return
            if not self._try_again(attempt) or (kind is ServoFault and attempt >= TRIES):  # waiting cures no refusal
                break
        raise kind(f"joint {self.rig.joints[joint].name}: servo {servo.id} refused {item} = {value} "
                   f"after {attempt} tries ({self._describe(comm, error)}); check its wiring and power")

    def _sync_write(self, item: Item, values) -> None:
        send = self._group_io.sync_write(item, self._register(item), values)
        for attempt in range(TRIES):
            if send() == sdk.COMM_SUCCESS:
                return
        raise ConnectionLost(f"sync write of {item} failed {TRIES} times on {self.port_path}; the bus is down?")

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

