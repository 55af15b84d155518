"""The dynamixel-sdk port shim: a `QuietPort` (the serial port) and a `PacketHandler` (Protocol 2.0).

Data form: a `QuietPort` is a ``dynamixel_sdk.PortHandler`` on one serial device (a U2D2's
``/dev/ttyUSB0``, or the virtual bus's pseudo-terminal); what it reads and writes are whole packets
as ``bytes``. Its packet timeout is in milliseconds on the monotonic clock. `latency_timer_ms` reads
the USB adapter's latency timer from sysfs. The SDK is imported only inside ``controller/dynamixel/``:
here, in `controller.dynamixel.bus` (the backend), `controller.dynamixel.group_io` (the tick's group
transactions) and `controller.dynamixel.scan` (scan, reboot).

dynamixel-sdk traps this module defends against (4.1.0):
- ``port.is_using`` stays set after an exception inside a transaction: `QuietPort.transaction` runs
  every one of ours and clears it in ``finally``; a port that fails in one is `ConnectionLost`;
- ``rxPacket`` busy-waits on a non-blocking port at 100 % CPU holding the GIL: `QuietPort.readPort`
  waits in ``select`` until bytes arrive or the packet times out;
- its packet timeout assumes a 16 ms USB latency timer and ``time.time``: `QuietPort` uses the
  adapter's real latency timer and a monotonic clock;
- its CRC is a Python loop a byte at a time and its stuffing pass (whose result ``txPacket`` throws
  away) copies every packet into a 1024-entry list: `PacketHandler` computes the CRC with
  `protocol.crc16` and skips that pass (the packets it sends are the same);
- ``rxPacket`` gathers a reply in byte lists over several ``readPort`` calls, and pyserial's write
  converts a list byte by byte and selects after every write: `QuietPort.send` writes a finished
  packet in one ``os.write`` and `QuietPort.read_packets` reads a reply whole (a select a chunk);
  bytes it read but cannot use go back with `QuietPort.unread`, the first the SDK's parser reads next.
"""

from __future__ import annotations

import errno
import os
import select
import stat
import termios
import time
from pathlib import Path

import dynamixel_sdk as sdk
import serial

from controller.backend import BackendError
from controller.dynamixel import protocol
from controller.dynamixel.errors import ConnectionLost

__all__ = ["DEFAULT_LATENCY_MS", "PacketHandler", "QuietPort", "latency_timer_ms", "open_port", "why_not_a_port"]

DEFAULT_LATENCY_MS = 16.0    # FTDI's default USB latency timer, what the SDK assumes
NO_ADAPTER_LATENCY_MS = 1.0  # no USB adapter between us and the bus (a pty, a native UART)


def latency_timer_ms(port_path: str) -> float | None:
    """The USB serial adapter's latency timer (ms) from sysfs, or None where there is none (a pty)."""
    tty = Path(os.path.realpath(port_path)).name
    path = Path("/sys/bus/usb-serial/devices") / tty / "latency_timer"
    try:
        return float(path.read_text().strip())
    except (OSError, ValueError):
        return None


_STATUS_OVERHEAD = 11  # header (4), ID, LEN (2), INST, ERR, CRC (2): a status packet without parameters
_PING_PARAMS = 3  # model number (2), firmware version


class PacketHandler(sdk.Protocol2PacketHandler):
    """Protocol2PacketHandler with `protocol.crc16` (two bytes a step), without the stuffing pass whose
    result its txPacket discards (so the packets it sends are the same), and with every reply checked
    against its request.

    The SDK takes any status packet from the asked ID for the answer, whatever its length: a late
    reply to an earlier request (a Present Position's 4 bytes while a 1-byte Temperature is asked)
    then gives the wrong register's bytes as the value. Here a status from the asked servo must carry
    the parameters the request asks for (a Read's length, a Ping's 3, none for a Write), or be a
    refusal (an error number and no data): one that does not fit is skipped and counted in
    `bad_replies`, the right one may still follow within the packet timeout, and a transaction that
    saw only misfits ends as ``COMM_RX_CORRUPT`` (a `BadReply`, retried), never as a value.
    """

    bad_replies = 0  # status packets skipped because they did not fit their request

    def updateCRC(self, crc_accum, data_blk_ptr, data_blk_size):  # noqa: N802 (SDK name)
        return protocol.crc16(bytes(data_blk_ptr[:data_blk_size]), crc_accum)

    def addStuffing(self, packet):  # noqa: N802
        return packet

    def txRxPacket(self, port, txpacket):  # noqa: N802 (SDK name): the reply checked (ping, read, write)
        result = self.txPacket(port, txpacket)
        if result != sdk.COMM_SUCCESS:
            return None, result, 0
        instruction, servo_id = txpacket[sdk.PKT_INSTRUCTION], txpacket[sdk.PKT_ID]
        if instruction in (sdk.INST_BULK_READ, sdk.INST_SYNC_READ):
            result = sdk.COMM_NOT_AVAILABLE
        if servo_id == sdk.BROADCAST_ID or instruction == sdk.INST_ACTION:
            port.is_using = False
            return None, result, 0
        if instruction == sdk.INST_READ:
            params = sdk.DXL_MAKEWORD(txpacket[sdk.PKT_PARAMETER0 + 2], txpacket[sdk.PKT_PARAMETER0 + 3])
            port.setPacketTimeout(params + _STATUS_OVERHEAD)
        else:
            params = _PING_PARAMS if instruction == sdk.INST_PING else 0
            port.setPacketTimeout(_STATUS_OVERHEAD)
        return self._status(port, servo_id, params)

    def readRx(self, port, dxl_id, length):  # noqa: N802 (SDK name): one servo's reply, checked
        rxpacket, result, error = self._status(port, dxl_id, length)
        data = list(rxpacket[sdk.PKT_PARAMETER0 + 1:sdk.PKT_PARAMETER0 + 1 + length]) if result == sdk.COMM_SUCCESS else []
        return data, result, error

    def fastSyncReadRx(self, port, dxl_id, length):  # noqa: N802 (SDK name): a Fast Sync Read's reply, checked
        rxpacket, result = self.rxPacket(port, True)
        if result != sdk.COMM_SUCCESS:
            return [], result, 0
        # LEN: INST, then ERR ID DATA CRC per servo (`length` bytes in all, the last CRC the packet's)
        if rxpacket[sdk.PKT_ID] != dxl_id or self._length_field(rxpacket) != length + 1:
            self.bad_replies += 1
            return [], sdk.COMM_RX_CORRUPT, 0
        return list(rxpacket[sdk.PKT_PARAMETER0:sdk.PKT_PARAMETER0 + length]), result, rxpacket[sdk.PKT_ERROR]

    def _status(self, port, servo_id: int, params: int):
        """(packet, result, error) of the first status from `servo_id` carrying `params` parameters (or a
        refusal); another servo's is skipped as the SDK skips it, a misfit is skipped and counted."""
        misfit = False
        while True:
            rxpacket, result = self.rxPacket(port, False)
            if result != sdk.COMM_SUCCESS:
                break
            if rxpacket[sdk.PKT_ID] != servo_id:
                continue
            carried = len(rxpacket) - _STATUS_OVERHEAD  # unstuffed parameters
            error = rxpacket[sdk.PKT_ERROR]
            if carried == params or (carried == 0 and error & protocol.ERROR_NUMBER_MASK):
                return rxpacket, result, error
            misfit = True
            self.bad_replies += 1
        if misfit and result == sdk.COMM_RX_TIMEOUT:
            result = sdk.COMM_RX_CORRUPT  # a reply came, but not one to this request
        return None, result, 0

    @staticmethod
    def _length_field(rxpacket) -> int:
        return sdk.DXL_MAKEWORD(rxpacket[sdk.PKT_LENGTH_L], rxpacket[sdk.PKT_LENGTH_H])


class QuietPort(sdk.PortHandler):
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
        except termios.error as exc:  # an unplugged adapter: a serial error, as pyserial raises it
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

    def transaction(self, fn, *args):
        """``fn(*args)``, one SDK transaction on this port, which never stays marked busy after it. A port
        that fails (pyserial's errors and an unplugged adapter's EIO are OSErrors; termios.error) is
        ConnectionLost, naming it: no retry brings it back."""
        try:
            return fn(*args)
        except BackendError:  # ours, already of its kind
            raise
        except (OSError, termios.error) as exc:
            raise ConnectionLost(f"lost the connection to {self.port_name} ({exc}); "
                                 "is the U2D2 plugged in and the bus powered?") from exc
        finally:
            self.is_using = False

    def send(self, packet: bytes) -> int:
        """What the SDK's txPacket does with a finished packet: refuse a busy port, drop stale input,
        write; an SDK result (``COMM_SUCCESS``, ``COMM_PORT_BUSY``, ``COMM_TX_FAIL``)."""
        if self.is_using:
            return sdk.COMM_PORT_BUSY
        self.is_using = True
        self.clearPort()
        return sdk.COMM_SUCCESS if self.writePort(packet) == len(packet) else sdk.COMM_TX_FAIL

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


def open_port(path: str, baudrate: int, hint: str = "") -> QuietPort:
    """A `QuietPort` open on `path` at `baudrate`, timed with the adapter's latency timer (1 ms where
    there is none); BackendError naming the port and why in a few words (`why_not_a_port`) where it
    cannot open, with `hint` (the next step) where the adapter may be missing."""
    reason = why_not_a_port(path)
    if reason is not None:
        raise BackendError(f"cannot open {path}: {_hinted(reason, hint)}")
    port = QuietPort(path)
    latency = latency_timer_ms(path)
    port.latency_ms = latency if latency is not None else NO_ADAPTER_LATENCY_MS
    try:
        opened = port.openPort() and port.setBaudRate(baudrate)
    except (OSError, ValueError) as exc:  # serial.SerialException is an OSError; a bad baud a ValueError
        raise BackendError(f"cannot open {path}: {_hinted(_open_error(exc), hint)}") from None
    if not opened:
        raise BackendError(f"cannot open {path} at {baudrate} baud")
    return port


_PLUGGED_IN = "; is the U2D2 plugged in?"


def _hinted(reason: str, hint: str) -> str:
    """The caller's next step (`puppetrig scan`) follows the question whether the adapter is there."""
    return reason + hint if reason.endswith(_PLUGGED_IN) else reason


def why_not_a_port(path: str) -> str | None:
    """Why `path` cannot be a serial port, before opening it (None: it may be one): missing, a folder,
    a regular file. Said in our words: pyserial's repeat the errno and the path twice."""
    try:
        mode = os.stat(path).st_mode
    except OSError as exc:
        return _strerror(exc) + (_PLUGGED_IN if exc.errno == errno.ENOENT else "")
    if stat.S_ISDIR(mode):
        return "a folder, not a serial port; give the U2D2's device (/dev/ttyUSB0, /dev/serial/by-id/...)"
    if not stat.S_ISCHR(mode):
        return "a file, not a serial port; give the U2D2's device (/dev/ttyUSB0, /dev/serial/by-id/...)"
    return None


def _open_error(exc: Exception) -> str:
    """pyserial's or the SDK's exception at open, in a few words, the errno once."""
    if isinstance(exc, ValueError):
        return str(exc)
    code = getattr(exc, "errno", None)
    if code == errno.EACCES:
        return ("permission denied; add yourself to the dialout group (`sudo usermod -aG dialout $USER`, "
                "then log in again)")
    if code is not None:
        return _strerror(exc) + _PLUGGED_IN
    if isinstance(exc.__context__, termios.error):  # a character device that is no terminal (/dev/null)
        return "not a serial port (it takes no serial settings)"
    return f"{exc}{_PLUGGED_IN}"


def _strerror(exc: OSError) -> str:
    return (os.strerror(exc.errno) if exc.errno else str(exc)).lower()
