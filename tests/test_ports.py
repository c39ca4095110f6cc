"""`--port auto` (inchworm_lab/board/ports.py): the XIAO found by USB VID/PID in pyserial's
port list (list_ports.comports patched), with one-line errors naming what was seen."""

import pytest
from serial.tools import list_ports
from serial.tools.list_ports_common import ListPortInfo

from inchworm_lab.board import ports
from inchworm_lab.board.ports import PortError, find_xiao, resolve_port
from inchworm_lab.cli import main


def usb(device, vid, pid, serial_number=None, description="n/a"):
    p = ListPortInfo(device, skip_link_detection=True)
    p.vid, p.pid, p.serial_number, p.description = vid, pid, serial_number, description
    return p


XIAO = usb("/dev/ttyACM0", 0x2886, 0x802F, "A1B2C3", "Seeed XIAO M0")
XIAO_2 = usb("/dev/ttyACM3", 0x2886, 0x802F, "D4E5F6", "Seeed XIAO M0")
XIAO_BOOT = usb("/dev/ttyACM1", 0x2886, 0x002F, None, "Seeeduino XIAO")
FTDI = usb("/dev/ttyUSB0", 0x0403, 0x6001, "FT1", "FT232R USB UART")
ZERO = usb("/dev/ttyACM2", 0x2341, 0x804D, None, "Arduino Zero")  # another SAMD21 board
LEGACY = usb("/dev/ttyS0", None, None)


@pytest.fixture
def bus(monkeypatch):
    """The port list pyserial returns, set by each test."""
    listed: list = []
    monkeypatch.setattr(list_ports, "comports", lambda *a, **k: list(listed))
    return listed


def test_one_xiao_among_other_devices_is_found(bus):
    bus[:] = [FTDI, LEGACY, XIAO, ZERO]
    assert resolve_port("auto") == "/dev/ttyACM0"
    found = find_xiao()
    assert (found.vid, found.pid, found.serial_number) == (0x2886, 0x802F, "A1B2C3")
    assert found.describe() == "/dev/ttyACM0 (2886:802F, firmware, serial A1B2C3)"


def test_none_at_all_says_how_to_fix_it(bus):
    with pytest.raises(PortError) as err:
        resolve_port("auto")
    msg = str(err.value)
    assert "no Seeed XIAO SAMD21 found on USB (2886:802F" in msg
    assert "no serial ports at all" in msg and "udev rule" in msg and "\n" not in msg


def test_other_devices_only_are_named(bus):
    bus[:] = [ZERO, FTDI, LEGACY]
    with pytest.raises(PortError) as err:
        resolve_port("auto")
    msg = str(err.value)
    assert "no Seeed XIAO SAMD21 found" in msg
    for needle in ("/dev/ttyUSB0 (0403:6001, FT232R USB UART, serial FT1)",
                   "/dev/ttyACM2 (2341:804D, Arduino Zero)", "/dev/ttyS0 (not USB)"):
        assert needle in msg


def test_several_are_named_and_none_is_chosen(bus):
    bus[:] = [XIAO_2, FTDI, XIAO]
    with pytest.raises(PortError) as err:
        resolve_port("auto")
    msg = str(err.value)
    assert msg.startswith("2 XIAOs found: /dev/ttyACM0 (2886:802F, firmware, serial A1B2C3), "
                          "/dev/ttyACM3 (2886:802F, firmware, serial D4E5F6)")
    assert "--port" in msg and "ttyUSB0" not in msg


def test_a_xiao_in_its_bootloader_is_not_the_firmware(bus):
    """boards.txt's second identity (2886:002F, the UF2 bootloader): found for flashing, but a
    command that talks to the firmware is told to flash or reset."""
    bus[:] = [XIAO_BOOT]
    with pytest.raises(PortError, match=r"ttyACM1 \(2886:002F, bootloader\) is in its "
                                        r"bootloader.*board flash"):
        resolve_port("auto")
    assert find_xiao(bootloader=True).device == "/dev/ttyACM1"
    bus[:] = [XIAO_BOOT, XIAO]  # one running the firmware: that one
    assert resolve_port("auto") == "/dev/ttyACM0"
    with pytest.raises(PortError, match="2 XIAOs"):
        find_xiao(bootloader=True)


def test_other_urls_pass_unchanged_without_listing_ports(monkeypatch):
    def refuse():
        raise AssertionError("listed the ports for a port that was given")
    monkeypatch.setattr(list_ports, "comports", refuse)
    for url in ("sim://", "sim://?drop=0.1", "/dev/ttyACM5", "COM5", "loop://", "AUTO"):
        assert resolve_port(url) == url


def test_a_symlinked_port_is_looked_up_by_its_target(tmp_path, bus):
    dev = tmp_path / "ttyACM0"
    dev.write_text("")
    link = tmp_path / "usb-Seeed_XIAO-if00"
    link.symlink_to(dev)
    bus[:] = [usb(str(dev), 0x2886, 0x802F)]
    assert ports.lookup(str(link)).device == str(dev)
    assert ports.lookup(str(tmp_path / "other")) is None


@pytest.mark.parametrize("argv", [
    ["board", "status", "--port", "auto"],
    ["board", "info", "--port", "auto", "--json"],
    ["run", "--port", "auto", "--camera", "0", "--camera-calibration", "camera.toml",
     "--quiet"],
])
def test_the_cli_resolves_auto_before_it_opens_the_port(bus, capsys, monkeypatch, tmp_path,
                                                        argv):
    from inchworm_lab.camera.calibration import CameraCalibration
    from inchworm_lab.experiment import rig as rigs
    monkeypatch.setenv("INCHWORM_LAB_HOME", str(tmp_path))
    from inchworm_lab.errors import InchwormError

    def rig(port, *a, **k):  # the real rig would open the port first
        raise InchwormError(f"{port}: cannot open the port")
    monkeypatch.setattr(rigs, "RealRig", rig)
    monkeypatch.setattr(CameraCalibration, "from_toml", staticmethod(lambda path: None))
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "no Seeed XIAO SAMD21 found on USB" in err
    bus[:] = [FTDI, usb("/dev/inchworm-no-such-xiao", 0x2886, 0x802F)]
    code = main(argv)
    err = capsys.readouterr().err
    # resolved to the XIAO's device, which the driver then tries (and fails) to open
    assert code == 2 and "/dev/inchworm-no-such-xiao" in err and "ttyUSB0" not in err, err
