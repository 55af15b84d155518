"""Shared helpers of the DMX tests: a loopback UDP receiver, and shows written on the head rig."""

from __future__ import annotations

import socket
import textwrap
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
HEAD_RIG = ROOT / "configs" / "rigs" / "head.yaml"
DEADLINE_S = 10.0  # a datagram on loopback arrives at once; only a real fault misses this


@pytest.fixture
def receiver():
    """A UDP socket on 127.0.0.1, some free port: point a sender at ``receiver.getsockname()``."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(DEADLINE_S)
    yield sock
    sock.close()


def receive(sock, n: int) -> list[bytes]:
    """`n` datagrams, each waited for up to DEADLINE_S."""
    return [sock.recv(2048) for _ in range(n)]


def receive_all(sock) -> list[bytes]:
    """Every datagram already queued (a sender that has exited has queued all of its own on loopback)."""
    sock.setblocking(False)
    out = []
    try:
        while True:
            out.append(sock.recv(2048))
    except BlockingIOError:
        return out
    finally:
        sock.settimeout(DEADLINE_S)


def write_show(tmp_path: Path, body: str, name: str = "lights") -> Path:
    """A show on the head rig: `body` is the YAML after `name` and `rig`."""
    path = tmp_path / f"{name}.yaml"
    path.write_text(f"name: {name}\nrig: {HEAD_RIG}\n" + textwrap.dedent(body))
    return path
