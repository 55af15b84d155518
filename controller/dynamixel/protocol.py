"""Dynamixel Protocol 2.0 codec: bytes in, bytes out, no I/O and no clock of its own.

Data form: a packet on the wire is ``bytes``::

    FF FF FD 00 | ID | LEN_L LEN_H | INST | [ERR] | PARAMS... | CRC_L CRC_H

LEN counts INST, ERR (status packets only), the parameters after byte stuffing, and the
two CRC bytes. The CRC-16 (polynomial 0x8005, initial value 0, no reflection) covers every
byte from the header to the last parameter, stuffing included. Byte stuffing turns each
``FF FF FD`` inside INST..PARAMS into ``FF FF FD FD`` so no header appears inside a packet;
decoding removes it. Multi-byte fields are little-endian. Fast Sync Read and Fast Bulk Read
status packets are *not* stuffed and carry a running CRC after each servo's block.

Decoded packets are `InstructionPacket` and `StatusPacket`, with unstuffed ``params``.
Used by the bus's tests and by the servo emulator (``sim/virtual_bus.py``): builders make
instruction packets, ``parse_*`` read their parameters (raising `ParamError` with the
status error a servo would answer), ``encode_status`` and the fast-read encoders make the
replies, and `PacketParser` cuts a byte stream into packets. The bus's tick uses the
fixed-layout codecs: `SyncWritePacker` packs a Sync Write, `FastSyncReadStatus` and
`SyncReadStatuses` check and cut the replies to a (Fast) Sync Read, `FixedLengthCRC` is
their CRC.

Spec: https://emanual.robotis.com/docs/en/dxl/protocol2/ (CRC: https://emanual.robotis.com/docs/en/dxl/crc/).
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

__all__ = [
    "ALERT_BIT",
    "BACKUP_RESTORE",
    "BACKUP_STORE",
    "BROADCAST_ID",
    "CLEAR_MULTI_TURN_PARAMS",
    "ERROR_NUMBER_MASK",
    "HEADER",
    "INTER_BYTE_TIMEOUT_S",
    "MAX_ID",
    "MAX_LENGTH_FIELD",
    "MIN_INSTRUCTION_LENGTH",
    "MIN_STATUS_LENGTH",
    "PARAM_PARSERS",
    "FactoryResetOption",
    "FastReadReply",
    "FastSyncReadStatus",
    "FixedLengthCRC",
    "FrameError",
    "Instruction",
    "InstructionPacket",
    "PacketParser",
    "ParamError",
    "ProtocolError",
    "RejectReason",
    "Rejected",
    "StatusError",
    "StatusPacket",
    "SyncReadStatuses",
    "SyncWritePacker",
    "action",
    "bulk_read",
    "bulk_write",
    "clear_multi_turn",
    "control_table_backup",
    "crc16",
    "decode_fast_bulk_read_status",
    "decode_fast_sync_read_status",
    "decode_packet",
    "encode_fast_bulk_read_status",
    "encode_fast_read_status_blocks",
    "encode_fast_sync_read_status",
    "encode_instruction",
    "encode_status",
    "factory_reset",
    "fast_bulk_read",
    "fast_sync_read",
    "parse_bulk_read",
    "parse_bulk_write",
    "parse_clear",
    "parse_control_table_backup",
    "parse_factory_reset",
    "parse_fast_bulk_read",
    "parse_fast_sync_read",
    "parse_params",
    "parse_ping",
    "parse_ping_status",
    "parse_read",
    "parse_reg_write",
    "parse_sync_read",
    "parse_sync_write",
    "parse_write",
    "ping",
    "read",
    "reboot",
    "reg_write",
    "stuff",
    "sync_read",
    "sync_write",
    "unstuff",
    "warm_up",
    "write",
]

HEADER = b"\xff\xff\xfd\x00"
BROADCAST_ID = 0xFE
MAX_ID = 0xFC  # 0xFD and 0xFF are never IDs: they would look like header bytes.
ALERT_BIT = 0x80  # in a status packet's ERR: the servo has a hardware error (read item 70)
ERROR_NUMBER_MASK = 0x7F

_PREFIX_LEN = 7  # FF FF FD 00 ID LEN_L LEN_H
_CRC_LEN = 2
MIN_INSTRUCTION_LENGTH = 3  # LEN of a packet with no parameters: INST + CRC
MIN_STATUS_LENGTH = 4  # INST + ERR + CRC
# Largest LEN field accepted. dynamixel_sdk's Protocol2PacketHandler keeps packets in
# 1024-byte buffers (TXPACKET_MAX_LEN, RXPACKET_MAX_LEN) and drops any status whose LEN
# exceeds RXPACKET_MAX_LEN; nothing it sends is longer. A header announcing more is line
# noise, and the parser rejects it at once instead of waiting for bytes that never come.
MAX_LENGTH_FIELD = 1024
# A servo drops a half-received instruction packet when the gap between two of its bytes
# exceeds 1.5 ms (e-manual, Protocol 2.0 "Byte to Byte Time").
INTER_BYTE_TIMEOUT_S = 1.5e-3


class Instruction(enum.IntEnum):
    PING = 0x01
    READ = 0x02
    WRITE = 0x03
    REG_WRITE = 0x04
    ACTION = 0x05
    FACTORY_RESET = 0x06
    REBOOT = 0x08
    CLEAR = 0x10
    CONTROL_TABLE_BACKUP = 0x20
    STATUS = 0x55
    SYNC_READ = 0x82
    SYNC_WRITE = 0x83
    FAST_SYNC_READ = 0x8A
    BULK_READ = 0x92
    BULK_WRITE = 0x93
    FAST_BULK_READ = 0x9A


class StatusError(enum.IntEnum):
    """Error number in bits 0-6 of a status packet's ERR byte (bit 7 is ALERT_BIT)."""

    NONE = 0
    RESULT_FAIL = 1
    INSTRUCTION = 2
    CRC = 3
    DATA_RANGE = 4
    DATA_LENGTH = 5
    DATA_LIMIT = 6
    ACCESS = 7


class FactoryResetOption(enum.IntEnum):
    ALL = 0xFF  # ignored by X-series firmware >= 42 when sent to the broadcast ID
    EXCEPT_ID = 0x01
    EXCEPT_ID_AND_BAUD = 0x02


# Fixed parameter bytes that guard two instructions against line noise.
CLEAR_MULTI_TURN_PARAMS = b"\x01\x44\x58\x4c\x22"  # Clear option 1 + "DXL\""
_BACKUP_MAGIC = b"\x43\x54\x52\x4c"  # "CTRL"
BACKUP_STORE = 0x01
BACKUP_RESTORE = 0x02


# --- Errors -----------------------------------------------------------------------------------
class ProtocolError(ValueError):
    """Bytes that do not make a valid Protocol 2.0 packet or parameter block."""


class ParamError(ProtocolError):
    """An instruction's parameters are malformed; `status_error` is what a servo answers."""

    def __init__(self, message: str, status_error: StatusError):
        super().__init__(message)
        self.status_error = status_error


class FrameError(ProtocolError):
    """A frame is broken (header, length, CRC); `reason` says how."""

    def __init__(self, message: str, reason: RejectReason):
        super().__init__(message)
        self.reason = reason


# --- Packets ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class InstructionPacket:
    """id : 0..252 or BROADCAST_ID. instruction : an `Instruction` value, or the raw int of
    an unknown one (the servo answers it with an instruction error). params : unstuffed.
    raw : the packet as it was on the wire."""

    id: int
    instruction: int
    params: bytes
    raw: bytes = b""


@dataclass(frozen=True)
class StatusPacket:
    """id : the answering servo (BROADCAST_ID for a Fast Sync/Bulk Read reply).
    error : the ERR byte. params : unstuffed (Fast Read replies are never stuffed).
    raw : the packet as it was on the wire."""

    id: int
    error: int
    params: bytes
    raw: bytes = b""

    @property
    def alert(self) -> bool:
        return bool(self.error & ALERT_BIT)

    @property
    def error_number(self) -> int:
        return self.error & ERROR_NUMBER_MASK


class RejectReason(enum.StrEnum):
    CRC = "crc"  # a whole frame arrived and its CRC did not match
    LENGTH = "length"  # LEN below the minimum or above MAX_LENGTH_FIELD
    TIMEOUT = "timeout"  # a partial frame timed out or was reset away
    HEADER = "header"  # (decode_packet only) not a frame start
    TRUNCATED = "truncated"  # (decode_packet only) fewer bytes than LEN says


@dataclass(frozen=True)
class Rejected:
    """PacketParser event: a candidate frame was thrown away. raw : its bytes so far."""

    reason: RejectReason
    raw: bytes


# --- CRC and byte stuffing --------------------------------------------------------------------
def _make_crc_table() -> tuple[int, ...]:
    # The e-manual's 256-entry table for CRC-16/BUYPASS: polynomial 0x8005, MSB first.
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


_CRC_TABLE = _make_crc_table()
_CRC_TABLE16: tuple[int, ...] | None = None  # built on first use, see `_crc_table16`


def _crc_table16() -> tuple[int, ...]:
    """CRC of every 16-bit word fed from state 0 (65536 entries, ~2 MB, built in ~10 ms on first use).

    The register is 16 bits wide, so feeding a big-endian word ``w`` to state ``c`` gives
    ``table16[c ^ w]``: `crc16` takes two bytes per Python step instead of one.
    """
    global _CRC_TABLE16
    if _CRC_TABLE16 is None:
        t = _CRC_TABLE
        _CRC_TABLE16 = tuple(((t[h] << 8) & 0xFFFF) ^ t[(t[h] >> 8) ^ lo] for h in range(256) for lo in range(256))
    return _CRC_TABLE16


_WORDS: dict[int, struct.Struct] = {}  # n -> Struct of n big-endian words


def warm_up() -> None:
    """Build `crc16`'s word table now rather than on the first long packet (about 10 ms):
    for a servo emulator, whose first reply should not be late."""
    _crc_table16()


def crc16(data: bytes, crc: int = 0) -> int:
    """CRC-16 of ``data`` as Protocol 2.0 computes it (update_crc in the e-manual).

    crc : running value to continue from (0 starts afresh); ``crc16(b, crc16(a)) == crc16(a + b)``.
    data : bytes-like (or an iterable of byte values).
    """
    n = len(data)
    if n < 4:
        table = _CRC_TABLE
        for byte in data:
            crc = ((crc << 8) ^ table[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
        return crc
    words = _WORDS.get(n >> 1)
    if words is None:
        words = _WORDS.setdefault(n >> 1, struct.Struct(f">{n >> 1}H"))
    try:
        values = words.unpack_from(data)
    except TypeError:  # a list of byte values
        data = bytes(data)
        values = words.unpack_from(data)
    table16 = _CRC_TABLE16 or _crc_table16()
    for word in values:
        crc = table16[crc ^ word]
    if n & 1:
        crc = ((crc << 8) ^ _CRC_TABLE[((crc >> 8) ^ data[n - 1]) & 0xFF]) & 0xFFFF
    return crc


class FixedLengthCRC:
    """`crc16` of messages of one length, from init 0, in 16 popcounts instead of a step a word.

    The CRC is linear over GF(2) in the message's bits (init 0, no final XOR), so each of its 16 bits
    is the parity of the message's bits under a mask: ``(int.from_bytes(msg, "big") & mask).bit_count()``.
    For the fixed-size packets of a control loop: a 262-byte Fast Sync Read reply in 6 us, not 9.
    """

    def __init__(self, length: int):
        if length < 1:
            raise ValueError(f"message length {length}; must be at least 1")
        self.length = length
        # col[b]: CRC of a message whose only set bit is bit b of byte i, for i from the last byte back:
        # one byte more of zeros after it each step. mask_bytes[k][i] gathers bit k of the 8 columns.
        mask_bytes = [bytearray(length) for _ in range(16)]
        col = [_CRC_TABLE[1 << b] for b in range(8)]
        for i in range(length - 1, -1, -1):
            for k in range(16):
                mask_bytes[k][i] = sum(((c >> k) & 1) << b for b, c in enumerate(col))
            col = [((c << 8) ^ _CRC_TABLE[c >> 8]) & 0xFFFF for c in col]
        self._masks = tuple((int.from_bytes(m, "big"), 1 << k) for k, m in enumerate(mask_bytes))

    def __call__(self, data: bytes) -> int:
        if len(data) != self.length:
            raise ValueError(f"message of {len(data)} bytes; this CRC takes {self.length}")
        bits = int.from_bytes(data, "big")
        crc = 0
        for mask, bit in self._masks:
            if (bits & mask).bit_count() & 1:
                crc |= bit
        return crc


def stuff(body: bytes) -> bytes:
    """Byte-stuff INST..PARAMS: after each ``FF FF FD`` of the input insert one ``FD``."""
    if b"\xff\xff\xfd" not in body:
        return bytes(body)
    out = bytearray()
    for i, byte in enumerate(body):
        out.append(byte)
        if byte == 0xFD and i >= 2 and body[i - 1] == 0xFF and body[i - 2] == 0xFF:
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    """Undo `stuff`: drop the ``FD`` that follows each ``FF FF FD``."""
    if b"\xff\xff\xfd\xfd" not in body:
        return bytes(body)
    out = bytearray()
    i, n = 0, len(body)
    while i < n:
        byte = body[i]
        out.append(byte)
        if (
            byte == 0xFD
            and i >= 2
            and body[i - 1] == 0xFF
            and body[i - 2] == 0xFF
            and i + 1 < n
            and body[i + 1] == 0xFD
        ):
            i += 2
        else:
            i += 1
    return bytes(out)


# --- Encoding ---------------------------------------------------------------------------------
_U16 = struct.Struct("<H")


def _u16(value: int) -> bytes:
    return _U16.pack(value)


def _check_id(id: int, *, broadcast_ok: bool) -> None:
    if not (0 <= id <= MAX_ID or (broadcast_ok and id == BROADCAST_ID)):
        allowed = f"0..{MAX_ID}" + (f" or {BROADCAST_ID} (broadcast)" if broadcast_ok else "")
        raise ValueError(f"servo id {id} is out of range; use {allowed}")


def _check_u16(name: str, value: int) -> None:
    if not 0 <= value <= 0xFFFF:
        raise ValueError(f"{name} {value} does not fit in 16 bits (0..65535)")


def _frame(id: int, body: bytes) -> bytes:
    # body: INST [ERR] PARAMS, already stuffed (or deliberately not).
    length = len(body) + _CRC_LEN
    if length > MAX_LENGTH_FIELD:
        raise ValueError(
            f"packet too long: LEN {length} > {MAX_LENGTH_FIELD}; split the transfer into smaller reads/writes"
        )
    packet = HEADER + bytes([id]) + _u16(length) + body
    return packet + _u16(crc16(packet))


def encode_instruction(id: int, instruction: int, params: bytes = b"") -> bytes:
    """Instruction packet for servo ``id`` (0..252 or BROADCAST_ID), params unstuffed."""
    _check_id(id, broadcast_ok=True)
    if not 0 <= instruction <= 0xFF:
        raise ValueError(f"instruction {instruction} is not a byte")
    return _frame(id, stuff(bytes([instruction]) + bytes(params)))


def encode_status(id: int, error: int = 0, params: bytes = b"") -> bytes:
    """Status packet from servo ``id`` (0..252); error : the ERR byte (error number | ALERT_BIT)."""
    _check_id(id, broadcast_ok=False)
    if not 0 <= error <= 0xFF:
        raise ValueError(f"status error byte {error} is not a byte")
    return _frame(id, stuff(bytes([Instruction.STATUS, error]) + bytes(params)))


def ping(id: int) -> bytes:
    return encode_instruction(id, Instruction.PING)


def read(id: int, address: int, length: int) -> bytes:
    """Read ``length`` bytes from ``address`` of servo ``id`` (not broadcast)."""
    _check_id(id, broadcast_ok=False)
    _check_u16("address", address)
    _check_u16("length", length)
    return encode_instruction(id, Instruction.READ, _u16(address) + _u16(length))


def write(id: int, address: int, data: bytes) -> bytes:
    _check_u16("address", address)
    if not data:
        raise ValueError("write needs at least one data byte")
    return encode_instruction(id, Instruction.WRITE, _u16(address) + bytes(data))


def reg_write(id: int, address: int, data: bytes) -> bytes:
    """Like `write`, but the servo holds the data until an `action`."""
    _check_u16("address", address)
    if not data:
        raise ValueError("reg_write needs at least one data byte")
    return encode_instruction(id, Instruction.REG_WRITE, _u16(address) + bytes(data))


def action(id: int = BROADCAST_ID) -> bytes:
    return encode_instruction(id, Instruction.ACTION)


def reboot(id: int) -> bytes:
    return encode_instruction(id, Instruction.REBOOT)


def factory_reset(id: int, option: FactoryResetOption | int) -> bytes:
    """option : FactoryResetOption; which items survive is tables.FACTORY_RESET_KEEPS."""
    option = FactoryResetOption(option)
    return encode_instruction(id, Instruction.FACTORY_RESET, bytes([option]))


def clear_multi_turn(id: int) -> bytes:
    """Clear (0x10) option 1: bring Present Position back within one turn (servo stopped)."""
    return encode_instruction(id, Instruction.CLEAR, CLEAR_MULTI_TURN_PARAMS)


def control_table_backup(id: int, option: int = BACKUP_STORE) -> bytes:
    """option : BACKUP_STORE (1) saves the control table, BACKUP_RESTORE (2) restores EEPROM."""
    if option not in (BACKUP_STORE, BACKUP_RESTORE):
        raise ValueError(f"control table backup option {option}; use 1 (store) or 2 (restore)")
    return encode_instruction(id, Instruction.CONTROL_TABLE_BACKUP, bytes([option]) + _BACKUP_MAGIC)


def _check_ids(ids: Sequence[int]) -> None:
    if not ids:
        raise ValueError("no servo ids given")
    for id in ids:
        _check_id(id, broadcast_ok=False)
    if len(set(ids)) != len(ids):
        raise ValueError(f"servo ids repeat in {list(ids)}; each servo may appear once")


def _sync_read(instruction: Instruction, address: int, length: int, ids: Sequence[int]) -> bytes:
    _check_u16("address", address)
    _check_u16("length", length)
    ids = list(ids)
    _check_ids(ids)
    return encode_instruction(BROADCAST_ID, instruction, _u16(address) + _u16(length) + bytes(ids))


def sync_read(address: int, length: int, ids: Sequence[int]) -> bytes:
    """Read the same ``length`` bytes at ``address`` from each servo; each answers in turn."""
    return _sync_read(Instruction.SYNC_READ, address, length, ids)


def fast_sync_read(address: int, length: int, ids: Sequence[int]) -> bytes:
    """Sync read answered by one combined status packet (`decode_fast_sync_read_status`)."""
    return _sync_read(Instruction.FAST_SYNC_READ, address, length, ids)


def sync_write(address: int, length: int, data_by_id: Mapping[int, bytes]) -> bytes:
    """Write ``length`` bytes at ``address`` of each servo; data_by_id : {id: exactly length bytes}."""
    _check_u16("address", address)
    _check_u16("length", length)
    _check_ids(list(data_by_id))
    params = bytearray(_u16(address) + _u16(length))
    for id, data in data_by_id.items():
        if len(data) != length:
            raise ValueError(f"sync_write data for servo {id} is {len(data)} bytes; expected {length}")
        params.append(id)
        params += data
    return encode_instruction(BROADCAST_ID, Instruction.SYNC_WRITE, bytes(params))


def _bulk_read(instruction: Instruction, requests: Iterable[tuple[int, int, int]]) -> bytes:
    requests = list(requests)
    _check_ids([id for id, _, _ in requests])
    params = bytearray()
    for id, address, length in requests:
        _check_u16("address", address)
        _check_u16("length", length)
        params += bytes([id]) + _u16(address) + _u16(length)
    return encode_instruction(BROADCAST_ID, instruction, bytes(params))


def bulk_read(requests: Iterable[tuple[int, int, int]]) -> bytes:
    """requests : (id, address, length) per servo; each answers in turn."""
    return _bulk_read(Instruction.BULK_READ, requests)


def fast_bulk_read(requests: Iterable[tuple[int, int, int]]) -> bytes:
    """Bulk read answered by one combined status packet (`decode_fast_bulk_read_status`)."""
    return _bulk_read(Instruction.FAST_BULK_READ, requests)


def bulk_write(writes: Iterable[tuple[int, int, bytes]]) -> bytes:
    """writes : (id, address, data) per servo."""
    writes = list(writes)
    _check_ids([id for id, _, _ in writes])
    params = bytearray()
    for id, address, data in writes:
        _check_u16("address", address)
        if not data:
            raise ValueError(f"bulk_write data for servo {id} is empty")
        params += bytes([id]) + _u16(address) + _u16(len(data)) + bytes(data)
    return encode_instruction(BROADCAST_ID, Instruction.BULK_WRITE, bytes(params))


# --- Fast Sync Read / Fast Bulk Read status -----------------------------------------------------
@dataclass(frozen=True)
class FastReadReply:
    """One servo's block of a Fast Sync/Bulk Read status packet."""

    id: int
    error: int
    data: bytes


def encode_fast_read_status_blocks(replies: Sequence[FastReadReply | tuple[int, int, bytes]]) -> list[bytes]:
    """The pieces each servo puts on the wire for a Fast Sync/Bulk Read, in reply order.

    The first servo sends the header (ID 0xFE, LEN of the whole packet, INST 0x55), its ERR
    in the status ERR field, its ID, data and CRC; each next servo sends ERR, ID, data, CRC.
    Every CRC is the running CRC-16 of all bytes before it, earlier CRCs included, so the
    last one is the packet's CRC (checked against the e-manual's example). No byte stuffing.
    ``b"".join(blocks)`` is the whole status packet.
    """
    # The emulator answers every tick with this: plain tuples, and one crc16 call per block.
    replies = [(r.id, r.error, r.data) if isinstance(r, FastReadReply) else tuple(r) for r in replies]
    if not replies:
        raise ValueError("a fast read status needs at least one reply")
    _check_ids([r[0] for r in replies])
    length = 1 + sum(4 + len(r[2]) for r in replies)  # INST + (ERR ID DATA CRC) per servo
    if length > MAX_LENGTH_FIELD:
        raise ValueError(f"fast read status too long: LEN {length} > {MAX_LENGTH_FIELD}; read fewer servos or bytes")
    blocks = []
    crc = 0
    pack_crc = _U16.pack
    table16 = _CRC_TABLE16 or _crc_table16()
    head = HEADER + bytes([BROADCAST_ID]) + _u16(length) + bytes([Instruction.STATUS])
    for id, error, data in replies:
        if not 0 <= error <= 0xFF:
            raise ValueError(f"status error byte {error} of servo {id} is not a byte")
        block = head + bytes((error, id)) + bytes(data)
        head = b""
        crc = crc16(block, crc)
        crc_bytes = pack_crc(crc)
        # The CRC's own two bytes (low first) enter the running CRC as one big-endian word.
        crc = table16[crc ^ (((crc & 0xFF) << 8) | (crc >> 8))]
        blocks.append(block + crc_bytes)
    return blocks


def encode_fast_sync_read_status(replies: Sequence[FastReadReply | tuple[int, int, bytes]]) -> bytes:
    """Fast Sync Read status packet; replies : (id, error, data) in the instruction's ID order,
    all data the same length."""
    replies = [r if isinstance(r, FastReadReply) else FastReadReply(*r) for r in replies]
    lengths = {len(r.data) for r in replies}
    if len(lengths) > 1:
        raise ValueError(f"fast sync read replies differ in length {sorted(lengths)}; use encode_fast_bulk_read_status")
    return b"".join(encode_fast_read_status_blocks(replies))


def encode_fast_bulk_read_status(replies: Sequence[FastReadReply | tuple[int, int, bytes]]) -> bytes:
    """Fast Bulk Read status packet; replies : (id, error, data) in the instruction's order."""
    return b"".join(encode_fast_read_status_blocks(replies))


def _decode_fast_read(packet: StatusPacket | bytes, lengths: Sequence[int] | None, data_length: int | None,
                      verify_block_crcs: bool) -> list[FastReadReply]:
    if not isinstance(packet, StatusPacket):
        decoded = decode_packet(packet)
        if not isinstance(decoded, StatusPacket):
            raise ProtocolError("expected a status packet (INST 0x55), got an instruction packet")
        packet = decoded
    raw = packet.raw
    if not raw:
        raise ProtocolError("decoding a fast read status needs the packet's raw bytes (StatusPacket.raw)")
    if packet.id != BROADCAST_ID:
        raise ProtocolError(f"a fast read status comes from ID {BROADCAST_ID:#04x}, this one from {packet.id}")
    body = raw[_PREFIX_LEN + 1 : -_CRC_LEN]  # ERR1 ID1 DATA1 CRC1 ... ERRn IDn DATAn (no last CRC)
    if data_length is not None:
        per_block = data_length + 4
        if data_length < 0 or (len(body) + _CRC_LEN) % per_block:
            raise ProtocolError(
                f"fast sync read status of {len(body) + _CRC_LEN} block bytes is not a whole number of "
                f"{data_length}-byte replies"
            )
        lengths = [data_length] * ((len(body) + _CRC_LEN) // per_block)
    assert lengths is not None
    expected = sum(4 + n for n in lengths) - _CRC_LEN
    if expected != len(body):
        raise ProtocolError(
            f"fast read status carries {len(body) + _CRC_LEN} block bytes; the requested lengths "
            f"{list(lengths)} need {expected + _CRC_LEN}"
        )
    replies = []
    pos = 0
    for k, n in enumerate(lengths):
        error, id = body[pos], body[pos + 1]
        data = body[pos + 2 : pos + 2 + n]
        end = pos + 2 + n
        if k < len(lengths) - 1:
            if verify_block_crcs:
                absolute = _PREFIX_LEN + 1 + end
                got = struct.unpack_from("<H", raw, absolute)[0]
                want = crc16(raw[:absolute])
                if got != want:
                    raise FrameError(
                        f"fast read block of servo {id}: CRC {got:#06x}, expected {want:#06x}", RejectReason.CRC
                    )
            end += _CRC_LEN
        replies.append(FastReadReply(id, error, bytes(data)))
        pos = end
    return replies


def decode_fast_sync_read_status(packet: StatusPacket | bytes, data_length: int, *,
                                 verify_block_crcs: bool = True) -> list[FastReadReply]:
    """Split a Fast Sync Read status packet (decoded, or raw bytes) into its servos' replies.

    data_length : the instruction's length. The packet CRC is checked (by the parser, or here
    for raw bytes); verify_block_crcs also checks each servo's running CRC, which the
    e-manual says a controller may skip.
    """
    return _decode_fast_read(packet, None, data_length, verify_block_crcs)


def decode_fast_bulk_read_status(packet: StatusPacket | bytes, data_lengths: Sequence[int], *,
                                 verify_block_crcs: bool = True) -> list[FastReadReply]:
    """As `decode_fast_sync_read_status`; data_lengths : each request's length, in order."""
    return _decode_fast_read(packet, list(data_lengths), None, verify_block_crcs)


# --- Fixed-layout packets of a control loop -----------------------------------------------------
# A control loop sends the same Sync Write and (Fast) Sync Reads to the same servos every tick: their
# layout is worked out once, and a tick costs a struct call and the CRCs, not a packet build or parse.
_VALUE_FORMATS = {(1, False): "B", (1, True): "b", (2, False): "H", (2, True): "h", (4, False): "I", (4, True): "i"}


def _value_format(length: int, signed: bool, raw_ok: bool = False) -> str:
    """The struct code of a `length`-byte value; with `raw_ok`, other lengths are bytes (a run of items)."""
    try:
        return _VALUE_FORMATS[length, bool(signed)]
    except KeyError:
        if raw_ok and 0 < length <= MAX_LENGTH_FIELD:
            return f"{length}s"
        raise ValueError(f"a fixed-layout packet carries 1, 2 or 4-byte values, not {length}") from None


class SyncWritePacker:
    """Sync Write packets of one register to fixed servos (ids : in packet order), ``size`` bytes each.

    ``pack(values)`` (ints, in ids order) is ``sync_write(address, length, {id: value bytes})`` with
    ``value.to_bytes(length, "little", signed=signed)``, never byte-stuffed: dynamixel-sdk sends it so,
    and registers whose values cannot hold ``FF FF FD`` (positions, flags) need none. Raises
    struct.error for a value that is not an int or does not fit, ValueError for a wrong count.
    """

    def __init__(self, address: int, length: int, ids: Sequence[int], signed: bool = False):
        ids = list(ids)
        _check_ids(ids)
        _check_u16("address", address)
        fmt = _value_format(length, signed)
        packet_length = 7 + len(ids) * (1 + length)  # INST, address, length, (ID + data) per servo, CRC
        if packet_length > MAX_LENGTH_FIELD:
            raise ValueError(f"sync write too long: LEN {packet_length} > {MAX_LENGTH_FIELD}")
        self.ids = tuple(ids)
        self.head = (HEADER + bytes([BROADCAST_ID]) + _u16(packet_length) + bytes([Instruction.SYNC_WRITE])
                     + _u16(address) + _u16(length))
        self._blocks = struct.Struct("<" + ("B" + fmt) * len(ids))
        self.size = len(self.head) + self._blocks.size + _CRC_LEN
        # Linearity: CRC(head + blocks) = CRC(head + zeros) ^ CRC(blocks), the zeros as long as the blocks.
        self._head_crc = crc16(self.head + bytes(self._blocks.size))
        self._blocks_crc = FixedLengthCRC(self._blocks.size)
        self._args = [0] * (2 * len(ids))  # ID, value, ID, value ...: the IDs set once
        self._args[0::2] = ids

    def pack(self, values: Sequence[int]) -> bytes:
        args = self._args.copy()
        args[1::2] = values
        blocks = self._blocks.pack(*args)
        return self.head + blocks + _U16.pack(self._head_crc ^ self._blocks_crc(blocks))


class FastSyncReadStatus:
    """The status packet that answers ``fast_sync_read(address, length, ids)`` when every servo answers.

    ``size`` bytes starting with ``head`` (header, ID 0xFE, LEN, INST 0x55); then per servo, in ids
    order, ERR, ID, ``length`` data bytes and a running CRC, the last one the packet's CRC (see
    `encode_fast_read_status_blocks`). ``unpack(raw)`` checks and cuts such a packet in one struct call.
    Values of 1, 2 or 4 bytes are ints; of another length (a run of items), bytes.
    """

    def __init__(self, length: int, ids: Sequence[int], signed: bool = False):
        ids = list(ids)
        _check_ids(ids)
        fmt = _value_format(length, signed, raw_ok=True)
        packet_length = 1 + len(ids) * (length + 4)  # INST, then (ERR ID DATA CRC) per servo
        if packet_length > MAX_LENGTH_FIELD:
            raise ValueError(f"fast sync read status too long: LEN {packet_length} > {MAX_LENGTH_FIELD}")
        self.ids = tuple(ids)
        self.size = _PREFIX_LEN + packet_length
        self.head = HEADER + bytes([BROADCAST_ID]) + _u16(packet_length) + bytes([Instruction.STATUS])
        self.heads = ((0, self.head),)  # (offset, bytes) as `SyncReadStatuses.heads`
        self._fields = struct.Struct(f"<{len(self.head)}x" + ("BB" + fmt + "H") * len(ids))
        self._crc = FixedLengthCRC(self.size - _CRC_LEN)

    def unpack(self, raw: bytes) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """(ERR bytes, values) in ids order, values as the register's ints.

        Raises FrameError for anything but this packet whole with its CRC right (reason HEADER: it
        starts otherwise, TRUNCATED: shorter, CRC), ProtocolError when its blocks carry other IDs.
        """
        if not raw.startswith(self.head):
            raise FrameError(f"not this fast sync read status: starts {bytes(raw[:8]).hex(' ')}", RejectReason.HEADER)
        if len(raw) != self.size:
            raise FrameError(f"fast sync read status of {len(raw)} bytes, expected {self.size}",
                             RejectReason.TRUNCATED if len(raw) < self.size else RejectReason.LENGTH)
        fields = self._fields.unpack(raw)
        want = self._crc(raw[:-_CRC_LEN])
        if fields[-1] != want:
            raise FrameError(f"CRC {fields[-1]:#06x}, expected {want:#06x}", RejectReason.CRC)
        if fields[1::4] != self.ids:
            raise ProtocolError(f"fast sync read status from servos {list(fields[1::4])}, asked {list(self.ids)}")
        return fields[0::4], fields[2::4]


class SyncReadStatuses:
    """The status packets that answer ``sync_read(address, length, ids)`` when every servo answers with
    its data: one per servo in ids order, each ``encode_status(id, ERR, data)``, 11 + length bytes.

    ``size`` bytes in all; ``heads`` : (offset, first 8 bytes: header, ID, LEN, INST) of each packet.
    A packet that needed byte stuffing is longer, so not of this train. ``unpack(raw)`` checks and
    cuts a train in one struct call and a CRC a packet. Values of 1, 2 or 4 bytes are ints; of another
    length (a run of items), bytes.
    """

    def __init__(self, length: int, ids: Sequence[int], signed: bool = False):
        ids = list(ids)
        _check_ids(ids)
        fmt = _value_format(length, signed, raw_ok=True)
        self.ids = tuple(ids)
        self._packet = _PREFIX_LEN + MIN_STATUS_LENGTH + length
        self.size = self._packet * len(ids)
        self.heads = tuple((k * self._packet, HEADER + bytes([id]) + _u16(MIN_STATUS_LENGTH + length)
                            + bytes([Instruction.STATUS])) for k, id in enumerate(ids))
        self._head_bytes = tuple(head for _, head in self.heads)
        self._head_crcs = tuple(crc16(head) for head in self._head_bytes)  # each CRC runs on from here
        self._fields = struct.Struct("<" + ("8sB" + fmt + "H") * len(ids))  # head, ERR, value, CRC

    def unpack(self, raw: bytes) -> tuple[tuple[int, ...], tuple[int, ...]]:
        """(ERR bytes, values) in ids order, values as the register's ints.

        Raises FrameError for anything but this train whole with every CRC right (reason TRUNCATED:
        shorter, LENGTH: longer, HEADER: a packet from another servo or of another length, CRC).
        """
        if len(raw) != self.size:
            raise FrameError(f"sync read replies of {len(raw)} bytes, expected {self.size}",
                             RejectReason.TRUNCATED if len(raw) < self.size else RejectReason.LENGTH)
        fields = self._fields.unpack(raw)
        if fields[0::4] != self._head_bytes:
            k = next(k for k, head in enumerate(fields[0::4]) if head != self._head_bytes[k])
            raise FrameError(f"reply {k} starts {fields[4 * k].hex(' ')}, expected {self._head_bytes[k].hex(' ')}",
                             RejectReason.HEADER)
        step, table = self._packet, _CRC_TABLE
        for k, (got, crc) in enumerate(zip(fields[3::4], self._head_crcs)):
            for byte in raw[k * step + 8:(k + 1) * step - _CRC_LEN]:  # ERR and data: crc16's loop, inline
                crc = ((crc << 8) ^ table[((crc >> 8) ^ byte) & 0xFF]) & 0xFFFF
            if got != crc:
                raise FrameError(f"reply of servo {self.ids[k]}: CRC {got:#06x}, expected {crc:#06x}",
                                 RejectReason.CRC)
        return fields[1::4], fields[2::4]


# --- Decoding one frame -------------------------------------------------------------------------
def _packet_from_frame(frame: bytes) -> InstructionPacket | StatusPacket:
    # frame: a complete frame whose header, LEN and CRC are already checked.
    id, instruction = frame[4], frame[7]
    body = frame[_PREFIX_LEN:-_CRC_LEN]
    if instruction == Instruction.STATUS:
        # Fast Sync/Bulk Read replies (the only status packets from ID 0xFE) are not stuffed.
        params = body[2:] if id == BROADCAST_ID else unstuff(body)[2:]
        return StatusPacket(id, body[1], bytes(params), bytes(frame))
    return InstructionPacket(id, instruction, unstuff(body)[1:], bytes(frame))


def _check_length_field(id: int, instruction: int | None, length: int) -> str | None:
    minimum = MIN_INSTRUCTION_LENGTH
    if instruction == Instruction.STATUS:
        minimum = MIN_STATUS_LENGTH
    if length < minimum:
        return f"LEN {length} is below the minimum {minimum}"
    if length > MAX_LENGTH_FIELD:
        return f"LEN {length} exceeds MAX_LENGTH_FIELD {MAX_LENGTH_FIELD}"
    return None


def _valid_packet_id(id: int) -> bool:
    return id <= MAX_ID or id == BROADCAST_ID


def decode_packet(frame: bytes) -> InstructionPacket | StatusPacket:
    """Decode exactly one complete packet; raises FrameError naming what is wrong."""
    frame = bytes(frame)
    if len(frame) < _PREFIX_LEN + MIN_INSTRUCTION_LENGTH or not frame.startswith(HEADER):
        raise FrameError(f"not a Protocol 2.0 packet (must start {HEADER.hex(' ')}): {frame[:8].hex(' ')}",
                         RejectReason.HEADER)
    if not _valid_packet_id(frame[4]):
        raise FrameError(f"packet id {frame[4]:#04x} is not a servo id", RejectReason.HEADER)
    length = struct.unpack_from("<H", frame, 5)[0]
    problem = _check_length_field(frame[4], frame[7], length)
    if problem:
        raise FrameError(problem, RejectReason.LENGTH)
    if len(frame) != _PREFIX_LEN + length:
        reason = RejectReason.TRUNCATED if len(frame) < _PREFIX_LEN + length else RejectReason.LENGTH
        raise FrameError(f"LEN {length} says {_PREFIX_LEN + length} bytes, got {len(frame)}", reason)
    got, want = struct.unpack_from("<H", frame, len(frame) - 2)[0], crc16(frame[:-2])
    if got != want:
        raise FrameError(f"CRC {got:#06x}, expected {want:#06x}", RejectReason.CRC)
    return _packet_from_frame(frame)


# --- Incremental parser ---------------------------------------------------------------------------
class PacketParser:
    """Cut a byte stream into packets; resynchronise on garbage.

    ``feed(data, now_s)`` returns the events completed by ``data``, in order:
    `InstructionPacket`, `StatusPacket`, or `Rejected` (bad CRC, absurd LEN, timed out).
    Garbage between frames is skipped and counted in ``bytes_discarded``.

    A rejected candidate frame gives up only its first header byte and the bytes after it
    are searched again, so a false header inside line noise cannot swallow the real packets
    that follow it. A candidate whose LEN is out of range is rejected at once.

    Time is the caller's: pass ``now_s`` (any monotonic clock, seconds) to `feed`, and call
    `poll(now_s)` when idle; a partial frame older than ``inter_byte_timeout_s`` since its
    last byte is dropped (`Rejected(TIMEOUT)`). `reset()` drops everything buffered.
    """

    def __init__(self, inter_byte_timeout_s: float | None = INTER_BYTE_TIMEOUT_S):
        self.inter_byte_timeout_s = inter_byte_timeout_s
        self.bytes_discarded = 0
        self._buffer = bytearray()
        self._last_byte_s: float | None = None

    @property
    def pending(self) -> int:
        """Bytes buffered towards an incomplete frame."""
        return len(self._buffer)

    def reset(self) -> bytes:
        """Drop everything buffered (e.g. after the caller's own timeout); return it."""
        dropped = bytes(self._buffer)
        self._buffer.clear()
        self._last_byte_s = None
        return dropped

    def feed(self, data: bytes, now_s: float | None = None) -> list[InstructionPacket | StatusPacket | Rejected]:
        events: list[InstructionPacket | StatusPacket | Rejected] = []
        if now_s is not None:
            events += self.poll(now_s)
            if data:
                self._last_byte_s = now_s
        self._buffer += data
        events += self._drain()
        return events

    def poll(self, now_s: float) -> list[InstructionPacket | StatusPacket | Rejected]:
        """Drop a partial frame whose last byte came more than inter_byte_timeout_s ago."""
        events: list[InstructionPacket | StatusPacket | Rejected] = []
        if (
            self.inter_byte_timeout_s is None
            or not self._buffer
            or self._last_byte_s is None
            or now_s - self._last_byte_s <= self.inter_byte_timeout_s
        ):
            return events
        while self._buffer:
            if self._buffer.startswith(HEADER):
                events.append(Rejected(RejectReason.TIMEOUT, bytes(self._buffer)))
                del self._buffer[0]
                events += self._drain()
            else:  # a header's first 1-3 bytes, never completed
                self.bytes_discarded += len(self._buffer)
                self._buffer.clear()
        self._last_byte_s = None
        return events

    def _drain(self) -> list[InstructionPacket | StatusPacket | Rejected]:
        events: list[InstructionPacket | StatusPacket | Rejected] = []
        buf = self._buffer
        while buf:
            start = buf.find(HEADER)
            if start < 0:
                # Keep a tail that may begin a header split across feeds.
                keep = next((k for k in (3, 2, 1) if buf.endswith(HEADER[:k])), 0)
                self.bytes_discarded += len(buf) - keep
                del buf[: len(buf) - keep]
                break
            if start:
                self.bytes_discarded += start
                del buf[:start]
            if len(buf) < _PREFIX_LEN + 1:
                break  # need ID, LEN and INST to judge the candidate
            id = buf[4]
            length = buf[5] | (buf[6] << 8)
            if not _valid_packet_id(id):
                self.bytes_discarded += 1
                del buf[0]
                continue
            if _check_length_field(id, buf[7], length):
                events.append(Rejected(RejectReason.LENGTH, bytes(buf[:_PREFIX_LEN])))
                del buf[0]
                continue
            total = _PREFIX_LEN + length
            if len(buf) < total:
                break
            frame = bytes(buf[:total])
            if struct.unpack_from("<H", frame, total - 2)[0] != crc16(frame[:-2]):
                events.append(Rejected(RejectReason.CRC, frame))
                del buf[0]
                continue
            events.append(_packet_from_frame(frame))
            del buf[:total]
        if not buf:
            self._last_byte_s = None
        return events


# --- Parameter parsers (servo side) ----------------------------------------------------------------
def _need(params: bytes, condition: bool, what: str) -> None:
    if not condition:
        raise ParamError(f"{what}; got {len(params)} parameter bytes: {params[:16].hex(' ')}",
                         StatusError.DATA_LENGTH)


def parse_ping(params: bytes) -> None:
    _need(params, len(params) == 0, "ping takes no parameters")


def parse_read(params: bytes) -> tuple[int, int]:
    """READ params -> (address, length)."""
    _need(params, len(params) == 4, "read takes 4 parameter bytes (address, length)")
    return struct.unpack("<HH", params)


def parse_write(params: bytes) -> tuple[int, bytes]:
    """WRITE params -> (address, data)."""
    _need(params, len(params) >= 3, "write takes an address and at least one data byte")
    return struct.unpack_from("<H", params)[0], bytes(params[2:])


parse_reg_write = parse_write


def parse_factory_reset(params: bytes) -> FactoryResetOption:
    _need(params, len(params) == 1, "factory reset takes one option byte")
    try:
        return FactoryResetOption(params[0])
    except ValueError:
        raise ParamError(f"factory reset option {params[0]:#04x}; valid: 0x01, 0x02, 0xFF",
                         StatusError.DATA_RANGE) from None


def parse_clear(params: bytes) -> int:
    """CLEAR params -> option (only 1, multi-turn clear, is defined)."""
    _need(params, len(params) == len(CLEAR_MULTI_TURN_PARAMS), "clear takes 5 parameter bytes")
    if bytes(params) != CLEAR_MULTI_TURN_PARAMS:
        raise ParamError(f"clear parameters {params.hex(' ')}; expected {CLEAR_MULTI_TURN_PARAMS.hex(' ')}",
                         StatusError.DATA_RANGE)
    return params[0]


def parse_control_table_backup(params: bytes) -> int:
    """CONTROL_TABLE_BACKUP params -> BACKUP_STORE or BACKUP_RESTORE."""
    _need(params, len(params) == 5, "control table backup takes 5 parameter bytes")
    if params[0] not in (BACKUP_STORE, BACKUP_RESTORE) or bytes(params[1:]) != _BACKUP_MAGIC:
        raise ParamError(f"control table backup parameters {params.hex(' ')}", StatusError.DATA_RANGE)
    return params[0]


def _unique_ids(ids: Sequence[int]) -> None:
    # Uncertain which error a servo gives; a repeated ID is outside the instruction's range.
    if len(set(ids)) != len(ids):
        raise ParamError(f"servo ids repeat in {list(ids)}", StatusError.DATA_RANGE)


def parse_sync_read(params: bytes) -> tuple[int, int, list[int]]:
    """SYNC_READ / FAST_SYNC_READ params -> (address, length, ids in reply order)."""
    _need(params, len(params) >= 5, "sync read takes address, length and at least one id")
    address, length = struct.unpack_from("<HH", params)
    ids = list(params[4:])
    _unique_ids(ids)
    return address, length, ids


parse_fast_sync_read = parse_sync_read


def parse_sync_write(params: bytes) -> tuple[int, int, dict[int, bytes]]:
    """SYNC_WRITE params -> (address, length, {id: data})."""
    _need(params, len(params) >= 4, "sync write takes address and length")
    address, length = struct.unpack_from("<HH", params)
    rest = params[4:]
    _need(params, length > 0 and rest and len(rest) % (1 + length) == 0,
          f"sync write of {length}-byte items needs whole (id + {length} bytes) blocks")
    blocks = list(struct.iter_unpack(f"<B{length}s", rest))  # [(id, data)], cut in C
    data_by_id = dict(blocks)
    if len(data_by_id) != len(blocks):
        _unique_ids([id for id, _ in blocks])
    return address, length, data_by_id


def parse_bulk_read(params: bytes) -> list[tuple[int, int, int]]:
    """BULK_READ / FAST_BULK_READ params -> [(id, address, length)] in reply order."""
    _need(params, params and len(params) % 5 == 0, "bulk read takes whole (id, address, length) blocks of 5 bytes")
    requests = [(params[i], *struct.unpack_from("<HH", params, i + 1)) for i in range(0, len(params), 5)]
    _unique_ids([id for id, _, _ in requests])
    return requests


parse_fast_bulk_read = parse_bulk_read


def parse_bulk_write(params: bytes) -> list[tuple[int, int, bytes]]:
    """BULK_WRITE params -> [(id, address, data)]."""
    writes = []
    i = 0
    while i < len(params):
        _need(params, len(params) - i >= 6, f"bulk write block at byte {i} is cut short")
        id = params[i]
        address, length = struct.unpack_from("<HH", params, i + 1)
        data = params[i + 5 : i + 5 + length]
        _need(params, length > 0 and len(data) == length, f"bulk write block for servo {id} wants {length} bytes")
        writes.append((id, address, bytes(data)))
        i += 5 + length
    _need(params, bool(writes), "bulk write takes at least one block")
    _unique_ids([id for id, _, _ in writes])
    return writes


def _no_params(params: bytes) -> None:
    _need(params, len(params) == 0, "this instruction takes no parameters")


PARAM_PARSERS = {
    Instruction.PING: parse_ping,
    Instruction.READ: parse_read,
    Instruction.WRITE: parse_write,
    Instruction.REG_WRITE: parse_reg_write,
    Instruction.ACTION: _no_params,
    Instruction.FACTORY_RESET: parse_factory_reset,
    Instruction.REBOOT: _no_params,
    Instruction.CLEAR: parse_clear,
    Instruction.CONTROL_TABLE_BACKUP: parse_control_table_backup,
    Instruction.SYNC_READ: parse_sync_read,
    Instruction.SYNC_WRITE: parse_sync_write,
    Instruction.FAST_SYNC_READ: parse_fast_sync_read,
    Instruction.BULK_READ: parse_bulk_read,
    Instruction.BULK_WRITE: parse_bulk_write,
    Instruction.FAST_BULK_READ: parse_fast_bulk_read,
}


def parse_params(instruction: int, params: bytes):
    """Parse an instruction's parameters with its PARAM_PARSERS entry.

    Raises ParamError(INSTRUCTION) for an instruction a servo does not know (STATUS included).
    """
    try:
        parser = PARAM_PARSERS[Instruction(instruction)]
    except (ValueError, KeyError):
        raise ParamError(f"undefined instruction {instruction:#04x}", StatusError.INSTRUCTION) from None
    return parser(params)


# --- Status parameter parsers (controller side) -------------------------------------------------
def parse_ping_status(params: bytes) -> tuple[int, int]:
    """Ping status params -> (model_number, firmware_version)."""
    if len(params) != 3:
        raise ProtocolError(f"ping status carries 3 parameter bytes, got {len(params)}: {params.hex(' ')}")
    return struct.unpack_from("<H", params)[0], params[2]
