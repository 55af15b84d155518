"""Art-Net ArtDmx packets (Art-Net 4, Artistic Licence, "ArtDmx"), written here: an 18-byte header and the data.

Layout: ``"Art-Net\\0"`` (8 bytes), OpCode 0x5000 little-endian, protocol version 14 (hi, lo), Sequence (1..255,
wrapping past 0, which would switch resequencing off), Physical (0), SubUni and Net (the 15-bit Port-Address
little-endian: Net in bits 8..14, Sub-Net in 4..7, Universe in 0..3), Length hi/lo (even, 2..512), then the slots.

Why not a library: stupidArtnet 1.6 writes its sequence into the header once, so every packet goes out with
sequence 0, clamps universes above 255 and reports socket errors by printing; pyartnet 2.0 runs on asyncio,
which a synchronous control tick would need a loop and a thread for.
"""

from __future__ import annotations

import struct

from controller.dmx.udp import UdpSender

ARTNET_PORT = 6454
ARTNET_ID = b"Art-Net\x00"
OP_DMX = 0x5000
PROTOCOL_VERSION = 14
PORT_ADDRESS_MAX = 32767


def artdmx_packet(universe: int, sequence: int, data: bytes, physical: int = 0) -> bytes:
    """One ArtDmx packet: `universe` the 15-bit Port-Address, `data` 2..512 slots (an even count)."""
    if not 0 <= universe <= PORT_ADDRESS_MAX:
        raise ValueError(f"Art-Net universe {universe}: the Port-Address is 0..{PORT_ADDRESS_MAX}")
    if not (2 <= len(data) <= 512 and len(data) % 2 == 0):
        raise ValueError(f"ArtDmx data: {len(data)} slots; an even count in 2..512")
    return (struct.pack("<8sH", ARTNET_ID, OP_DMX) + struct.pack(">HBB", PROTOCOL_VERSION, sequence, physical)
            + struct.pack("<H", universe) + struct.pack(">H", len(data)) + bytes(data))


class ArtNetSender:
    """ArtDmx to one node (or a broadcast address), a sequence counter per universe."""

    def __init__(self, host: str, port: int = ARTNET_PORT):
        self._udp = UdpSender(host, port, broadcast=True)  # a broadcast address is allowed (Art-Net 3 style)
        self._sequence: dict[int, int] = {}
        self.target = f"artnet {host}:{port}"

    def send(self, frames: dict[int, bytes]) -> None:
        for universe, data in frames.items():
            seq = self._sequence.get(universe, 0) % 255 + 1
            self._sequence[universe] = seq
            self._udp.sendto(artdmx_packet(universe, seq, data))

    def terminate(self) -> None:
        """Art-Net has no end of stream: the last frame stands until a node's own timeout."""

    def close(self) -> None:
        self._udp.close()
