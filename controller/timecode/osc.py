"""OSC over UDP (python-osc): a master's time in, to a `Chaser`; the show's time out, from an `OscMaster`.

Messages heard (each stamped with the player's clock as it arrives):

- ``/puppetrig/time <seconds>``: the master's timecode now (a float or an int);
- ``/puppetrig/stop``: the master stopped;
- ``/cue/<n>/start`` (QLab's form): cue n started: the show jumps to the time the cue map gives it
  (``--cue n=SECONDS``) and runs on from there; ``/cue/<n>/stop``: stop. A cue not in the map is logged and
  ignored; any other address is ignored.
"""

from __future__ import annotations

import logging
import socket
import struct
import sys
import threading
import time

from controller.timecode.chase import Chaser

log = logging.getLogger(__name__)

TIME_ADDRESS = "/puppetrig/time"
STOP_ADDRESS = "/puppetrig/stop"
SO_TIMESTAMPNS = 35      # Linux's socket option (Python's socket module does not name it): arrival stamps
POLL_S = 0.05            # the receive thread looks for its stop this often
MAX_DATAGRAM = 65536
MAX_AGE_S = 1.0          # an arrival stamp older than this is a wall-clock step, not a message that old


def handle(chaser: Chaser, clock_t: float, address: str, args: tuple, cues: dict[str, float]) -> None:
    """One OSC message heard at `clock_t` (pure: the server thread calls it; tests may too)."""
    if address == TIME_ADDRESS:
        if args and isinstance(args[0], (int, float)) and not isinstance(args[0], bool):
            chaser.heard(clock_t, float(args[0]))
        else:
            log.warning("%s needs one number (seconds), got %r: ignored", TIME_ADDRESS, args)
    elif address == STOP_ADDRESS:
        chaser.stop(f"the master sent {STOP_ADDRESS}")
    elif address.startswith("/cue/") and address.count("/") == 3:
        number, action = address[len("/cue/"):].split("/")
        if number not in cues:
            log.warning("%s: cue %s is not in the cue map (--cue %s=SECONDS): ignored", address, number, number)
        elif action == "start":
            chaser.cue(clock_t, cues[number])
        elif action == "stop":
            chaser.stop(f"the master sent {address}")


class OscChase:
    """A UDP port that feeds a `Chaser`, read by one thread from `__enter__` to `__exit__`.

    host, port : where to listen (port 0: a free port; `address` says which). clock : the player's clock (a
    `MonotonicClock`). On Linux each datagram is stamped by the kernel as it arrives (SO_TIMESTAMPNS), so a busy
    process that reads it late still knows when it came; elsewhere it is stamped when read.
    """

    def __init__(self, chaser: Chaser, clock, host: str = "0.0.0.0", port: int = 9000,
                 cues: dict[str, float] | None = None):
        self.chaser, self.clock, self.cues = chaser, clock, dict(cues or {})
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((host, port))  # OSError: the port is taken, or no such address
        except OSError:
            self._sock.close()
            raise
        self._sock.settimeout(POLL_S)
        self._kernel_stamps = sys.platform == "linux"
        if self._kernel_stamps:
            self._sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
        self._running = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="osc-chase", daemon=True)

    @property
    def address(self) -> tuple[str, int]:
        return self._sock.getsockname()[:2]

    def _serve(self) -> None:
        from pythonosc.osc_packet import OscPacket, ParseError

        while self._running.is_set():
            try:
                data, ancillary, _, _ = self._sock.recvmsg(MAX_DATAGRAM, 64)
            except TimeoutError:
                continue
            except OSError:  # the socket closed under us: the end
                return
            clock_t = self._arrival(ancillary)
            try:
                messages = OscPacket(data).messages
            except ParseError as exc:
                log.warning("not an OSC packet (%s): ignored", exc)
                continue
            for m in messages:
                handle(self.chaser, clock_t, m.message.address, tuple(m.message.params), self.cues)

    def _arrival(self, ancillary) -> float:
        """The clock time the datagram arrived: now, less its age by the kernel's wall-clock stamp.

        The wall clock is read before ours: a thread paused between the two readings then makes the message look
        later than it was (which the chaser's least-delayed rule discards), never earlier (which it would follow).
        """
        wall = time.time()
        now = self.clock.now()
        for level, kind, data in ancillary:
            if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS and len(data) >= 16:
                sec, nsec = struct.unpack("qq", data[:16])
                age = wall - (sec + nsec * 1e-9)  # a difference of two wall readings: only a clock step upsets it
                return now - min(max(age, 0.0), MAX_AGE_S)
        return now

    def __enter__(self):
        self._running.set()
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._running.clear()
        self._thread.join(timeout=5)
        self._sock.close()
        return False


class OscSender:
    """``send(address, value)`` to HOST:PORT over UDP (an `OscMaster`'s output)."""

    def __init__(self, host: str, port: int):
        from pythonosc.udp_client import SimpleUDPClient

        self._client = SimpleUDPClient(host, port)

    def __call__(self, address: str, value: float) -> None:
        try:
            self._client.send_message(address, value)
        except OSError as exc:  # nobody listening yet (ICMP refused): a master never stops the show for it
            log.debug("OSC send to %s failed: %s", address, exc)
