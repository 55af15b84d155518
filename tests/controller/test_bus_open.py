"""What the dynamixel backend's open says when it cannot start (issue 15): the port, the servos, their errors.

Each is one line: the port and why (the errno once), the missing servos as ID ranges and a few joints, the
wrong models grouped, every latched hardware error with the reboot that clears it. And an alert bit alone
(Protocol 2.0: a hardware error is latched; the instruction was carried out) refuses nothing.
"""

import errno
import os
import pty

import dynamixel_sdk as sdk
import pytest
import serial

from controller.backend import BackendError
from controller.dynamixel import protocol, roll_call
from controller.dynamixel.bus import DynamixelBackend
from controller.dynamixel.errors import ServoFault
from controller.dynamixel.port import open_port
from controller.dynamixel.tables import HardwareError, Item
from kinematics import load_rig
from sim.virtual_bus import VirtualBus

from ..kinematics.rigs import CONFIGS
from .test_dynamixel_bus import rig_with

SCAN = " (`puppetrig scan` looks for servos)"


# --- the port ------------------------------------------------------------------------------------------------
def test_a_missing_port_is_named_with_its_errno_once():
    with pytest.raises(BackendError) as info:
        open_port("/dev/nonexistent", 1_000_000, hint=SCAN)
    assert str(info.value) == ("cannot open /dev/nonexistent: no such file or directory; is the U2D2 plugged in? "
                               "(`puppetrig scan` looks for servos)")


@pytest.mark.parametrize("kind", ["file", "folder"])
def test_a_port_that_is_a_file_or_folder_is_no_serial_port(tmp_path, kind):
    path = tmp_path / "ttyUSB0"
    path.mkdir() if kind == "folder" else path.write_text("")
    with pytest.raises(BackendError) as info:
        open_port(str(path), 1_000_000, hint=SCAN)
    assert str(info.value) == (f"cannot open {path}: a {kind}, not a serial port; give the U2D2's device "
                               "(/dev/ttyUSB0, /dev/serial/by-id/...)")


def test_a_port_without_permission_says_how_to_get_it(monkeypatch):
    """pyserial's own exception for EACCES (tests run as root here, so a chmod would not refuse)."""
    leader, follower = pty.openpty()
    path = os.ttyname(follower)

    def refuse(self):
        raise serial.SerialException(errno.EACCES, f"could not open port {path}: [Errno 13] Permission denied: "
                                                   f"'{path}'")

    monkeypatch.setattr(serial.Serial, "open", refuse)
    try:
        with pytest.raises(BackendError) as info:
            open_port(path, 1_000_000, hint=SCAN)
    finally:
        os.close(leader), os.close(follower)
    assert str(info.value) == (f"cannot open {path}: permission denied; add yourself to the dialout group "
                               "(`sudo usermod -aG dialout $USER`, then log in again)")


# --- the servos ------------------------------------------------------------------------------------------------
def test_id_ranges_and_joint_lists_by_hand():
    assert roll_call.id_ranges([9, 4, 5, 6, 1]) == "1, 4-6, 9"
    assert roll_call.id_ranges(range(4, 25)) == "4-24"
    assert roll_call.some_of(["a", "b", "c", "d", "e"]) == "a, b, c, +2 more"
    assert roll_call.some_of(["a", "b"]) == "a, b"
    found = [roll_call.Absent("torso", 1, "XL430-W250 (1060)"), roll_call.Absent("neck", 2, "XL430-W250 (1060)"),
             roll_call.Absent("jaw", 5, "XM430-W350 (1020)")]
    expected = {"torso": "XM540-W270 (1120)", "neck": "XM430-W210 (1030)", "jaw": "XL330-M288 (1200)"}
    assert roll_call.wrong_models(found, expected) == (
        "wrong servo model: IDs 1-2 (torso, neck) are XL430-W250 (1060), the rig says XM540-W270 (1120), "
        "XM430-W210 (1030); ID 5 (jaw) is XM430-W350 (1020), the rig says XL330-M288 (1200)")


def _open_refused(rig, bus) -> tuple[str, str]:
    backend = DynamixelBackend(rig, port=bus.port)
    backend.open_deadline_s = 0.0  # TRIES pings each: these servos are not there at all
    try:
        with pytest.raises(BackendError) as info:
            backend.open()
    finally:
        backend.close()
    return str(info.value), bus.port


def test_a_big_rig_on_a_small_bus_is_one_line_of_id_ranges():
    """hero (24 joints, 3 Mbit/s) on a bus holding its first three servos: 21 missing, one line."""
    rig = load_rig(CONFIGS / "rigs" / "hero.yaml")
    models = {j.servo.id: j.servo.model.name for j in rig.joints[:3]}
    with VirtualBus(models, baud=rig.bus_baudrate) as bus:
        message, port = _open_refused(rig, bus)
    names = [j.name for j in rig.joints[3:6]]
    assert message == (f"21 of 24 servos do not answer on {port} at 3000000 baud: IDs 4-24 "
                       f"({', '.join(names)}, +18 more); check power, wiring, ID and baud "
                       f"(`puppetrig scan --port {port}` lists what answers)")


def test_a_bus_at_another_baud_is_none_answering():
    rig = load_rig(CONFIGS / "rigs" / "hero.yaml")
    with VirtualBus.from_rig(load_rig(CONFIGS / "rigs" / "arm3.yaml")) as bus:  # arm3's servos, at 1 Mbit/s
        message, port = _open_refused(rig, bus)
    assert message == (f"none of the rig's 24 servos answers on {port} at 3000000 baud (IDs 1-24); check the "
                       f"power and the baud rate (`puppetrig scan --port {port}` tries every baud and lists "
                       "what answers)")


def test_wrong_models_are_grouped_by_what_was_found():
    rig = rig_with()  # arm3: three XL430-W250
    with VirtualBus({1: "XM430-W350", 2: "XM430-W350", 3: "XL430-W250"}) as bus:
        message, _ = _open_refused(rig, bus)
    assert message == ("wrong servo model: IDs 1-2 (shoulder, elbow) are XM430-W350 (1020), "
                       "the rig says XL430-W250 (1060)")


# --- latched hardware errors -------------------------------------------------------------------------------
def test_a_latched_hardware_error_refuses_open_naming_every_such_joint_and_writes_nothing():
    rig = rig_with()
    with VirtualBus.from_rig(rig) as bus:
        bus.heat(1, 90)  # over the Temperature Limit: overheating, latched until a reboot
        bus.heat(3, 90)
        before = [bus.servo(i).read(Item.MIN_POSITION_LIMIT) for i in (1, 2, 3)]
        with pytest.raises(ServoFault) as info:
            DynamixelBackend(rig, port=bus.port).open()
        assert str(info.value) == (
            "joint shoulder: servo 1 has a latched hardware error (overheating); "
            "`puppetrig reboot arm3.yaml --joint shoulder` clears it; "
            "joint wrist: servo 3 has a latched hardware error (overheating); "
            "`puppetrig reboot arm3.yaml --joint wrist` clears it")
        assert [bus.servo(i).read(Item.MIN_POSITION_LIMIT) for i in (1, 2, 3)] == before
        for i in (1, 3):  # cooled and rebooted, as `puppetrig reboot` does: it opens
            bus.heat(i, 40)
            bus.servo(i).reboot()
        backend = DynamixelBackend(rig, port=bus.port)
        backend.open()
        backend.close()


def test_an_alert_bit_alone_refuses_nothing_as_in_the_sdk():
    """The real SDK's reply to a write under a latched error (not one that shuts torque down): error 0x80,
    the value written. Our verdict on it is success; an error number besides it is still a refusal."""
    rig = rig_with()
    with VirtualBus.from_rig(rig) as bus:
        backend = DynamixelBackend(rig, port=bus.port)
        backend.open()
        try:
            bus.raise_hardware_error(2, int(HardwareError.INPUT_VOLTAGE))  # not in Shutdown: torque stays on
            reg = backend._register(Item.PROFILE_ACCELERATION)
            comm, error = backend.port.transaction(sdk.PacketHandler(2.0).write4ByteTxRx, backend.port, 2,
                                                   reg.address, 7)
            assert (comm, error) == (sdk.COMM_SUCCESS, protocol.ALERT_BIT)
            assert bus.servo(2).read(Item.PROFILE_ACCELERATION) == 7  # carried out
            assert backend._failure(comm, error) is None
            assert backend._failure(sdk.COMM_SUCCESS, protocol.ALERT_BIT | 0x02) is ServoFault
            backend._write(1, Item.PROFILE_ACCELERATION, 9)  # ours, the same
            assert bus.servo(2).read(Item.PROFILE_ACCELERATION) == 9
            assert backend._read_one(1, Item.PROFILE_ACCELERATION) == 9
        finally:
            backend.close()
