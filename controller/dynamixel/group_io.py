"""The tick's group transactions with the rig's servos: Sync Write, and (Fast) Sync Read.

Data form: `GroupIO(port, packets, ids, fast_path)` for the servos `ids` (rig joint order) on an open
`controller.dynamixel.port.QuietPort`. `sync_write(item, reg, values)` is one try of a Sync Write of
values (J,) ints, as a function returning the SDK's result (the caller retries it); `read(key, reg,
fast)` reads one register from every servo: values (J,) float and a (J,) bool mask of the servos that
answered, the mask None when all of them did in one read. A register of another length than 1, 2 or
4 bytes is a run of adjacent items read at once: its values are the bytes, (J, size) uint8. Every transaction runs through
`QuietPort.transaction` (a failing port is `ConnectionLost`); which servo is silent the caller asks.

dynamixel-sdk traps this module defends against (4.1.0):
- in the tick it is the SDK's Python that costs (32 servos: 0.37 ms of host time a cycle, near half
  the 4 Mbit/s bus's 2.2 ms): ``rxPacket`` gathers a reply in byte lists over several ``readPort``
  calls, searches them for the header and copies them through ``removeStuffing``; GroupSyncRead
  parses a reply servo by servo. So these transactions bypass the SDK's packet and group code,
  keeping its rules (``clearPort`` before each write, its packet timeout, the same bytes): the Sync
  Write is packed by `protocol.SyncWritePacker` and written in one ``os.write``; a (Fast) Sync Read's
  request is built once (it never changes) and its reply read whole (`QuietPort.read_packets`) and
  checked in one struct call by `protocol.FastSyncReadStatus` / `SyncReadStatuses` (headers, IDs in
  order, LEN, CRC). A reply of any other shape (short, late, corrupt, a stranger's, noise before it,
  stuffed) is handed back unread to the SDK's parser, so it comes to what it always came to;
  ``fast_path = False`` takes the SDK's route throughout. As in the SDK's group reads, the servos' ERR
  bytes are not looked at (Hardware Error Status, read in rotation, reports faults);
- ``fastSyncRead`` raises IndexError on a short or late status packet: caught at that call alone
  (`_fast_sync_read`) and counted as a failed read;
- it never byte-stuffs what it sends: goals and limits never contain ``FF FF FD`` (positions are
  below 4096), and the emulator accepts unstuffed packets as servos do;
- GroupSyncRead keeps the last read's data: a Fast Sync Read reply that names a servo twice leaves
  another with its data of the tick before, and a read whose write fails leaves the last read
  available: both are emptied first, so that servo counts as silent and is asked on its own.
"""

from __future__ import annotations

import struct
from collections.abc import Callable
from dataclasses import dataclass

import dynamixel_sdk as sdk
import numpy as np

from controller.dynamixel import protocol, tables
from controller.dynamixel.port import PacketHandler, QuietPort
from controller.dynamixel.tables import Item

__all__ = ["GroupIO"]


@dataclass(frozen=True)
class _GroupRead:
    """One (Fast) Sync Read of one item from the rig's servos, laid out once."""

    fast: bool
    request: bytes  # what GroupSyncRead sends: it never changes, nor its CRC
    reply: protocol.FastSyncReadStatus | protocol.SyncReadStatuses  # the reply when every servo answers
    timeout_bytes: int  # syncReadTx's packet timeout: (11 + data bytes) per servo


class GroupIO:
    """Sync Write and (Fast) Sync Read with the servos `ids` on `port`; `fast_path` False: the SDK's route."""

    def __init__(self, port: QuietPort, packets: PacketHandler, ids: list[int], fast_path: bool = True):
        self.port, self.packets, self.ids, self.fast_path = port, packets, list(ids), bool(fast_path)
        self._read_groups: dict[Item, sdk.GroupSyncRead] = {}
        self._group_reads: dict[tuple[Item, bool], _GroupRead | None] = {}
        self._packers: dict[Item, protocol.SyncWritePacker | None] = {}

    # --- Sync Write -------------------------------------------------------------------------
    def sync_write(self, item: Item, reg: tables.Register, values) -> Callable[[], int]:
        """One try of the Sync Write: the packet packed by `protocol.SyncWritePacker`, or for values it
        does not take (floats, out of range) the SDK's route, which raises what it always raised."""
        packet = self._pack(item, reg, values)
        if packet is not None:
            return lambda: self.port.transaction(self.port.send, packet)
        param = []  # what GroupSyncWrite would build: ID then the value's bytes, per servo
        for servo_id, value in zip(self.ids, values):
            param.append(servo_id)
            param += int(value).to_bytes(reg.size_bytes, "little", signed=reg.signed)
        return lambda: self.port.transaction(self.packets.syncWriteTxOnly, self.port, reg.address, reg.size_bytes,
                                             param, len(param))

    def _pack(self, item: Item, reg: tables.Register, values) -> bytes | None:
        if item not in self._packers:
            self._packers[item] = self._packer(reg)
        packer = self._packers[item]
        if packer is None or not self.fast_path:
            return None
        try:
            return packer.pack(np.asarray(values).tolist())
        except (TypeError, ValueError, struct.error):  # not the packer's to take: the SDK's route judges them
            return None

    def _packer(self, reg: tables.Register) -> protocol.SyncWritePacker | None:
        """None where the SDK would refuse the packet (over its 1024-byte buffer): its route then fails as it did."""
        try:
            packer = protocol.SyncWritePacker(reg.address, reg.size_bytes, self.ids, reg.signed)
        except ValueError:
            return None
        return packer if packer.size <= sdk.TXPACKET_MAX_LEN else None

    # --- (Fast) Sync Read ---------------------------------------------------------------------
    def read(self, item: Item | tuple[Item, ...], reg: tables.Register, fast: bool
             ) -> tuple[np.ndarray, np.ndarray | None]:
        """Values (J,) (a run's: (J, size) bytes) and a mask (J,) of the servos that answered; None: all of
        them, in one read. `item` keys the read's laid-out packets: an Item, or a run's items."""
        group = self._group(item, reg)
        # A read that fails before the SDK's rxPacket runs (a write error) would leave the last read's
        # data available: not this tick's.
        group.last_result = False
        plan = self._group_read_plan(item, reg, fast) if self.fast_path else None
        if plan is not None:
            result = self.port.transaction(self._group_read, plan, group)
            if isinstance(result, np.ndarray):
                return result, None
        elif fast:
            self._forget(group)
            result = self.port.transaction(self._fast_sync_read, group.fastSyncRead)
        else:
            result = self.port.transaction(group.txRxPacket)
        return self._sdk_values(group, reg, fast, result)

    def _group(self, item: Item, reg: tables.Register) -> sdk.GroupSyncRead:
        group = self._read_groups.get(item)
        if group is None:
            group = self._read_groups[item] = sdk.GroupSyncRead(self.port, self.packets, reg.address, reg.size_bytes)
            for servo_id in self.ids:
                group.addParam(servo_id)
        return group

    def _sdk_values(self, group: sdk.GroupSyncRead, reg: tables.Register, fast: bool, result
                    ) -> tuple[np.ndarray, np.ndarray | None]:
        """`read`'s answer from what the SDK's group read left in `group`."""
        run = reg.size_bytes not in (1, 2, 4)  # a run of items: their bytes, as they came
        if fast and result == sdk.COMM_SUCCESS:  # every servo's block came: decode them at once
            raw = b"".join(bytes(group.data_dict[servo_id]) for servo_id in self.ids)
            if len(raw) == len(self.ids) * reg.size_bytes:
                if run:
                    return np.frombuffer(raw, dtype=np.uint8).reshape(len(self.ids), -1), None
                kind = f"<{'i' if reg.signed else 'u'}{reg.size_bytes}"
                return np.frombuffer(raw, dtype=kind).astype(float), None
        values = np.zeros((len(self.ids), reg.size_bytes), dtype=np.uint8) if run else np.zeros(len(self.ids))
        ok = np.zeros(len(self.ids), dtype=bool)
        for j, servo_id in enumerate(self.ids):
            # A failed fast read leaves no trustworthy data; a failed plain one none available (last_result).
            if not group.isAvailable(servo_id, reg.address, reg.size_bytes) or (fast and result != sdk.COMM_SUCCESS):
                continue
            if run:
                data = bytes(group.data_dict[servo_id])
                if len(data) == reg.size_bytes:
                    values[j], ok[j] = np.frombuffer(data, dtype=np.uint8), True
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

    @staticmethod
    def _fast_sync_read(step: Callable[[], int]) -> int:
        """GroupSyncRead's fastSyncRead or fastSyncReadRxPacket: both index the reply's blocks past its
        end when the status packet is short or late (IndexError), which is a failed read like a corrupt one."""
        try:
            return step()
        except IndexError:
            return sdk.COMM_RX_CORRUPT

    def _group_read_plan(self, item: Item, reg: tables.Register, fast: bool) -> _GroupRead | None:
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
            except ValueError:  # more servos than one packet holds
                return None
            length_field = reply.size - 7  # all but header, ID and LEN: what rxPacket holds to its maximum
            if len(request) <= sdk.TXPACKET_MAX_LEN and (not fast or length_field <= sdk.RXPACKET_MAX_LEN):
                self._group_reads[key] = _GroupRead(fast, request, reply, (11 + reg.size_bytes) * len(self.ids))
        return self._group_reads[key]

    def _group_read(self, plan: _GroupRead, group: sdk.GroupSyncRead):
        """GroupSyncRead's fastSyncRead or txRxPacket, reading the reply in one go: values (J,) float when it
        came whole and right, else the SDK's result for the same bytes (its parser reads them again)."""
        result = self.port.send(plan.request)
        if result != sdk.COMM_SUCCESS:
            return result
        self.port.setPacketTimeout(plan.timeout_bytes)  # as syncReadTx: from the end of the write
        raw = self.port.read_packets(plan.reply.size, plan.reply.heads)
        try:
            return _values(plan.reply.unpack(raw)[1])  # ERR bytes ignored, as the SDK does
        except protocol.ProtocolError:  # not the whole, right reply: the SDK's parser judges it
            self.port.unread(raw)
        if plan.fast:
            self._forget(group)
            return self._fast_sync_read(group.fastSyncReadRxPacket)
        return group.rxPacket()


def _values(values: tuple) -> np.ndarray:
    """A reply layout's values as `GroupIO.read` gives them: (J,) float, or a run's bytes (J, size) uint8."""
    if values and isinstance(values[0], bytes):
        return np.frombuffer(b"".join(values), dtype=np.uint8).reshape(len(values), -1)
    return np.array(values, dtype=float)
