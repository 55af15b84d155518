"""The UDP socket both DMX senders write through: one datagram a universe a frame, from the caller's thread."""

from __future__ import annotations

import socket


class UdpSender:
    """A UDP socket aimed at `host` (an IPv4 address, resolved by the caller) and `port`; `broadcast` allows a
    broadcast address, `multicast_ttl` sets the hops a multicast datagram may take."""

    def __init__(self, host: str | None, port: int, broadcast: bool = False, multicast_ttl: int | None = None):
        self.host, self.port = host, port
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        if broadcast:
            self._sock.setsockopt(socket.SOL_SOCKET, socket.SO_BROADCAST, 1)
        if multicast_ttl is not None:
            self._sock.setsockopt(socket.IPPROTO_IP, socket.IP_MULTICAST_TTL, multicast_ttl)

    def sendto(self, packet: bytes, host: str | None = None) -> None:
        """Raises OSError where the network refuses (no route, interface down)."""
        self._sock.sendto(packet, (host or self.host, self.port))

    def close(self) -> None:
        self._sock.close()
