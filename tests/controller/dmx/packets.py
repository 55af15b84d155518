"""Decoders of the two DMX-over-IP packets, written from the protocol documents' layouts, not from our encoders.

Art-Net 4 (Artistic Licence, "Art-Net 4", the ArtDmx packet): ID "Art-Net\\0" (8 bytes); OpCode 0x5000, low byte
first; ProtVerHi, ProtVerLo (14); Sequence; Physical; SubUni (Sub-Net in the high nibble, Universe in the low);
Net (7 bits); LengthHi, Length (an even count 2..512); Data.

ANSI E1.31-2018 (sACN), Table 4-1, the E1.31 Data Packet, big-endian throughout:
root layer    0 Preamble Size 0x0010 | 2 Post-amble Size 0 | 4 ACN Packet Identifier "ASC-E1.17\\0\\0\\0" |
              16 Flags and Length (0x7 << 12 | PDU length) | 18 Vector 0x00000004 | 22 CID (16)
framing layer 38 Flags and Length | 40 Vector 0x00000002 | 44 Source Name (64, UTF-8, NUL padded) | 108 Priority |
              109 Synchronization Address | 111 Sequence Number | 112 Options (bit 7 preview, 6 stream terminated,
              5 force sync) | 113 Universe
DMP layer     115 Flags and Length | 117 Vector 0x02 | 118 Address Type and Data Type 0xA1 | 119 First Property
              Address 0 | 121 Address Increment 1 | 123 Property value count (1 + slots) | 125 START Code | 126 slots
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class ArtDmx:
    sequence: int
    physical: int
    net: int
    subnet: int
    universe: int        # the low nibble
    data: bytes

    @property
    def port_address(self) -> int:
        return self.net << 8 | self.subnet << 4 | self.universe


def parse_artdmx(packet: bytes) -> ArtDmx:
    assert packet[0:8] == b"Art-Net\x00", packet[:8]
    assert packet[8] | packet[9] << 8 == 0x5000, "OpCode: OpDmx, low byte first"
    assert packet[10] << 8 | packet[11] == 14, "protocol version 14"
    length = packet[16] << 8 | packet[17]
    assert 2 <= length <= 512 and length % 2 == 0, length
    assert len(packet) == 18 + length, (len(packet), length)
    assert packet[15] & 0x80 == 0, "Net is 7 bits"
    return ArtDmx(sequence=packet[12], physical=packet[13], net=packet[15], subnet=packet[14] >> 4,
                  universe=packet[14] & 0x0F, data=bytes(packet[18:]))


@dataclass(frozen=True)
class E131Data:
    cid: bytes
    source_name: str
    priority: int
    sync_address: int
    sequence: int
    preview: bool
    terminated: bool
    universe: int
    start_code: int
    data: bytes


def _u16(b: bytes, at: int) -> int:
    return b[at] << 8 | b[at + 1]


def _flags_length(b: bytes, at: int) -> int:
    word = _u16(b, at)
    assert word >> 12 == 0x7, f"flags at {at}: {word >> 12:#x}"
    return word & 0x0FFF


def parse_e131(packet: bytes) -> E131Data:
    n = len(packet)
    assert _u16(packet, 0) == 0x0010 and _u16(packet, 2) == 0
    assert packet[4:16] == b"ASC-E1.17\x00\x00\x00"
    assert _flags_length(packet, 16) == n - 16
    assert packet[18:22] == b"\x00\x00\x00\x04", "VECTOR_ROOT_E131_DATA"
    assert _flags_length(packet, 38) == n - 38
    assert packet[40:44] == b"\x00\x00\x00\x02", "VECTOR_E131_DATA_PACKET"
    name = packet[44:108]
    assert 0 in name, "the source name is NUL-terminated"
    assert _flags_length(packet, 115) == n - 115
    assert packet[117] == 0x02, "VECTOR_DMP_SET_PROPERTY"
    assert packet[118] == 0xA1 and _u16(packet, 119) == 0 and _u16(packet, 121) == 1
    count = _u16(packet, 123)
    assert count == n - 125 and 1 <= count <= 513, (count, n)
    return E131Data(cid=bytes(packet[22:38]), source_name=name.split(b"\x00")[0].decode("utf-8"),
                    priority=packet[108], sync_address=_u16(packet, 109), sequence=packet[111],
                    preview=bool(packet[112] & 0x80), terminated=bool(packet[112] & 0x40),
                    universe=_u16(packet, 113), start_code=packet[125], data=bytes(packet[126:]))
