"""sACN (ANSI E1.31) data packets, encoded by the `sacn` package's `DataPacket`, sent from the caller's thread.

Unicast to a host, or multicast to each universe's group 239.255.hi.lo (E1.31 §9.3.1), UDP 5568. Each universe
keeps its own sequence number (E1.31 §6.2.5, wrapping 255 -> 0). `terminate` sends three packets with
Stream_Terminated set (§6.2.6) after the caller's last frame, so a receiver lets go at once instead of waiting out
its 2.5 s data-loss timeout.

Why the codec only: `sacn.sACNsender` sends from its own thread at its own fps, always to port 5568
(`SenderSocketUDP.send_packet`), and its manual `flush()` adds a sync packet to every frame; the player's tick
already keeps time, so the frames go out from it.
"""

from __future__ import annotations

import socket
import uuid

from controller.dmx.udp import UdpSender

SACN_PORT = 5568
MULTICAST_TTL = 8        # hops; the sacn package's default, enough for a show's routed lighting network
PRIORITY = 100           # E1.31's default priority
TERMINATE_PACKETS = 3    # E1.31 §6.2.6
SLOTS = 512
SEQUENCE_AT, SLOTS_AT = 111, 126  # E1.31 Table 4-1: the framing layer's Sequence Number, the DMP layer's slots


def multicast_group(universe: int) -> str:
    """E1.31 §9.3.1: universe u's group is 239.255.(u >> 8).(u & 0xFF)."""
    return f"239.255.{universe >> 8}.{universe & 0xFF}"


def source_cid(source_name: str) -> bytes:
    """16 bytes, the same for one show on one machine run after run (a CID is a source's lasting identity,
    E1.31 §5.6), and different for two shows played side by side."""
    return uuid.uuid5(uuid.NAMESPACE_DNS, f"{socket.gethostname()}.puppetrig.{source_name}").bytes


class SacnSender:
    """E1.31 data packets to `host` (unicast) or, with `host` None, to each universe's multicast group.

    The `sacn` package encodes each universe's packet once (its encoder checks and copies every slot, 0.3 ms a
    frame); each frame then writes its sequence number and slots into a copy at their fixed offsets.
    """

    def __init__(self, host: str | None, port: int = SACN_PORT, source_name: str = "puppetrig",
                 priority: int = PRIORITY):
        self._udp = UdpSender(host, port, multicast_ttl=MULTICAST_TTL)
        self._host = host
        self._source_name = source_name.encode("utf-8")[:63].decode("utf-8", "ignore")
        self._cid = tuple(source_cid(source_name))
        self._priority = priority
        self._templates: dict[int, bytes] = {}
        self._sequence: dict[int, int] = {}
        self._last: dict[int, bytes] = {}
        self.target = f"sacn {host}:{port}" if host else f"sacn multicast 239.255.x.y:{port}"

    def _template(self, universe: int, terminated: bool = False) -> bytes:
        from sacn.messages.data_packet import DataPacket

        packet = DataPacket(cid=self._cid, sourceName=self._source_name, universe=universe, dmxData=(0,) * SLOTS,
                            priority=self._priority, streamTerminated=terminated)
        return bytes(packet.getBytes())

    def send(self, frames: dict[int, bytes]) -> None:
        for universe, data in frames.items():
            if universe not in self._templates:
                self._templates[universe] = self._template(universe)
            self._send(universe, self._templates[universe], data)

    def _send(self, universe: int, template: bytes, data: bytes) -> None:
        if len(data) != SLOTS:
            raise ValueError(f"sACN data: {len(data)} slots; a frame here is a whole universe of {SLOTS}")
        packet = bytearray(template)
        sequence = self._sequence.get(universe, 0)
        packet[SEQUENCE_AT] = sequence
        packet[SLOTS_AT:] = data
        self._last[universe] = data
        try:
            self._udp.sendto(bytes(packet), self._host or multicast_group(universe))
        finally:
            self._sequence[universe] = (sequence + 1) & 0xFF

    def terminate(self) -> None:
        for universe in self._templates:
            ended = self._template(universe, terminated=True)
            for _ in range(TERMINATE_PACKETS):
                self._send(universe, ended, self._last[universe])

    def close(self) -> None:
        self._udp.close()
