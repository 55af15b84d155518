"""What can go wrong on a Dynamixel bus, as exception classes: one per kind, each handled on purpose.

Every kind is a `controller.backend.BackendError`, so the player, the live controller and the
calibration stop cleanly on any of them (apply ``on_stop``, close the port, report the message). On
top of that, a lost port, no reply and a bad reply are ``ConnectionError``s and a servo's own error
is a ``RuntimeError`` only, as the house style has it. A message names what it is about: the joint
and servo ID, or the port.

- `ConnectionLost`: the port or the adapter is gone (``OSError``, ``termios.error``, pyserial's
  errors inside a transaction). No retry helps: the bus stops at once, whatever ``on_fault`` says.
- `ServoSilent`: a servo sent no status packet in time (one from another ID is skipped by the SDK's
  parser, so it reads as none). Retried within the tick; a servo silent for ``LOST_AFTER_TICKS``
  ticks in a row and ``LOST_AFTER_S`` since its last answer is lost, and the rig's ``on_fault`` decides.
- `BadReply`: a status packet came but is malformed (bad CRC, cut short, the wrong length). Retried
  within the tick like silence: line noise passes, a servo that never answers right is lost.
- `ServoFault`: a servo answered, with an error: an error number in its status packet (a refused write or
  read), a Hardware Error Status bit, a temperature over the rig's limit.

Anything else, a ValueError or IndexError from our own decoding, is a bug and propagates as one. The
one SDK trap that raises IndexError for a reply cut short (``fastSyncRead``) is caught at that call.
"""

from __future__ import annotations

from controller.backend import BackendError
from controller.dynamixel.tables import HardwareError

__all__ = ["BadReply", "ConnectionLost", "ServoFault", "ServoSilent", "describe_hardware_error"]


class ConnectionLost(BackendError, ConnectionError):
    """The serial port or USB adapter stopped working (unplugged, powered off, the device gone)."""


class ServoSilent(BackendError, ConnectionError):
    """A servo sent no reply within the packet timeout."""


class BadReply(BackendError, ConnectionError):
    """A reply arrived but is not a valid status packet for the request (CRC, length, cut short)."""


class ServoFault(BackendError):
    """A servo reported an error: a status packet with an error, a hardware error bit, overheating."""


def describe_hardware_error(bits: int) -> str:
    """'overload, overheating' for Hardware Error Status bits."""
    names = [flag.name.lower().replace("_", " ") for flag in HardwareError if bits & flag]
    return ", ".join(names) or f"0x{bits:02x}"
