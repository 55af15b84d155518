"""Bus tools: find the servos on a bus (`scan`) and reboot one (`reboot`), without a rig.

Data form: `scan` returns `FoundServo` records (ID, model number, firmware, the baud rate it answered
at), lowest ID first within each baud rate, in the order the rates were given. Both open the port
with `controller.dynamixel.port.open_port` and close it before they return. `puppetrig scan` and
`puppetrig reboot` (``controller/cli/bus.py``) print what they find.
"""

from __future__ import annotations

from dataclasses import dataclass

import dynamixel_sdk as sdk

from controller.backend import BackendError
from controller.dynamixel.port import open_port

__all__ = ["PROTOCOL", "FoundServo", "reboot", "scan"]

PROTOCOL = 2.0


@dataclass(frozen=True)
class FoundServo:
    id: int
    model_number: int
    firmware: int
    baudrate: int

    @property
    def model_name(self) -> str:
        from kinematics.servos import MODEL_BY_NUMBER

        model = MODEL_BY_NUMBER.get(self.model_number)
        return model.name if model else f"unknown model {self.model_number}"


def scan(path: str, baudrates) -> list[FoundServo]:
    """Broadcast-ping the bus at each baud rate; every servo that answers, with its firmware."""
    packets = sdk.PacketHandler(PROTOCOL)
    found = []
    for baud in baudrates:
        port = open_port(path, baud)
        try:
            try:
                answers, result = packets.broadcastPing(port)
            finally:
                port.is_using = False
            if result != sdk.COMM_SUCCESS:
                continue
            for servo_id, (model_number, firmware) in sorted(answers.items()):
                found.append(FoundServo(servo_id, model_number, firmware, baud))
        finally:
            port.closePort()
    return found


def reboot(path: str, baudrate: int, servo_id: int) -> None:
    """Reboot one servo (clears a latched hardware error; torque comes back off)."""
    port = open_port(path, baudrate)
    packets = sdk.PacketHandler(PROTOCOL)
    try:
        try:
            result, error = packets.reboot(port, servo_id)
        finally:
            port.is_using = False
        if result != sdk.COMM_SUCCESS:
            raise BackendError(f"servo {servo_id} did not acknowledge the reboot on {path} at {baudrate} baud: "
                               f"{packets.getTxRxResult(result).strip()}")
    finally:
        port.closePort()
