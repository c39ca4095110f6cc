"""Finding the XIAO on USB: `--port auto`.

The vendored core's boards.txt (`seeed_XIAO_m0`) lists the two USB identities of the board:
`vid.0/pid.0 = 0x2886/0x802F`, the sketch (the firmware running, its USB serial port), and
`vid.1/pid.1 = 0x2886/0x002F`, the UF2 bootloader (Seeed's uf2-samdx1,
`boards/XIAO_m0/board_config.h`: its USB serial port for bossac beside its drive). A command
that talks to the firmware takes only the first; `board flash` takes either.
"""

from __future__ import annotations

import os
from collections.abc import Iterable
from dataclasses import dataclass

from serial.tools import list_ports

from ..errors import InchwormError

XIAO_VID = 0x2886
XIAO_PID = 0x802F
XIAO_BOOTLOADER_PID = 0x002F
AUTO = "auto"
UDEV_HINT = "on Linux see firmware/README.md, 'Flashing', for the udev rule"


class PortError(InchwormError, LookupError):
    """No XIAO, several, or a port that is not one."""


@dataclass(frozen=True)
class UsbPort:
    """A serial port and its USB identity (vid/pid None for a port that is not USB)."""

    device: str
    vid: int | None
    pid: int | None
    serial_number: str | None = None
    description: str = ""

    @property
    def is_xiao(self) -> bool:
        return self.vid == XIAO_VID and self.pid in (XIAO_PID, XIAO_BOOTLOADER_PID)

    @property
    def in_bootloader(self) -> bool:
        return self.vid == XIAO_VID and self.pid == XIAO_BOOTLOADER_PID

    def describe(self) -> str:
        usb = "not USB" if self.vid is None or self.pid is None else (
            f"{self.vid:04X}:{self.pid:04X}")
        what = (", bootloader" if self.in_bootloader else ", firmware" if self.is_xiao else
                f", {self.description}" if self.description and self.description != "n/a"
                else "")
        serial = f", serial {self.serial_number}" if self.serial_number else ""
        return f"{self.device} ({usb}{what}{serial})"


def usb_ports() -> list[UsbPort]:
    """Every serial port pyserial lists, sorted by device name."""
    found = [UsbPort(p.device, p.vid, p.pid, p.serial_number, p.description or "")
             for p in list_ports.comports()]
    return sorted(found, key=lambda p: p.device)


def xiao_ports(bootloader: bool = True, ports: Iterable[UsbPort] | None = None) -> list[UsbPort]:
    """The XIAOs on USB: running the firmware, and (with `bootloader`) in their bootloader."""
    return [p for p in (usb_ports() if ports is None else ports)
            if p.is_xiao and (bootloader or not p.in_bootloader)]


def _names(ports: Iterable[UsbPort]) -> str:
    return ", ".join(p.describe() for p in ports)


def find_xiao(bootloader: bool = False) -> UsbPort:
    """The one XIAO on USB, or a one-line `PortError` that names what was seen and the fix."""
    ports = usb_ports()
    xiaos = xiao_ports(bootloader, ports)
    if len(xiaos) == 1:
        return xiaos[0]
    if len(xiaos) > 1:
        raise PortError(f"{len(xiaos)} XIAOs found: {_names(xiaos)}; give the one to use with "
                        "--port")
    booting = xiao_ports(True, ports)
    if booting:  # only in the bootloader, and this command needs the firmware
        raise PortError(f"the XIAO at {_names(booting)} is in its bootloader, not running the "
                        "firmware: flash it (inchworm-lab board flash) or press its reset once")
    others = f" (serial ports seen: {_names(ports)})" if ports else " (no serial ports at all)"
    raise PortError(f"no Seeed XIAO SAMD21 found on USB (2886:802F, or 2886:002F in its "
                    f"bootloader){others}: plug it in with a data USB-C cable, or give --port; "
                    + UDEV_HINT)


def resolve_port(url: str) -> str:
    """`auto` as the one XIAO's device (running the firmware); any other URL unchanged."""
    return find_xiao().device if url == AUTO else url


def lookup(device: str, ports: Iterable[UsbPort] | None = None) -> UsbPort | None:
    """The listed port that is `device` (symlinks such as /dev/serial/by-id/... followed)."""
    real = os.path.realpath(device) if os.path.isabs(device) else device
    for p in usb_ports() if ports is None else ports:
        if p.device == device or (os.path.isabs(p.device) and os.path.realpath(p.device) == real):
            return p
    return None
