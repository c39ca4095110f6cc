"""Flashing the firmware onto a XIAO SAMD21: `inchworm-lab board flash`.

    result = flash_xiao()            # the checkout's firmware/build/xiao/inchworm.uf2, --port auto

The image is a UF2 file (`make -C firmware uf2`), checked for the XIAO before anything touches
the board (`uf2.check_xiao`). Then, each step reported through `progress.note`:

1. The board: the one XIAO on USB (`ports`), running the firmware (2886:802F) or already in
   its bootloader (2886:002F; a double-tap on the reset pads puts it there).
2. Into the bootloader: the 1200-baud touch (open the port at 1200 baud, drop DTR, close: the
   core's CDC driver resets into the bootloader, as the IDE's `upload.use_1200bps_touch`).
3. The write, by bossac where one is found (on PATH, else the Arduino IDE's tool folders),
   with the arguments of the vendored core's platform.txt for the bossac it is
   (`tools.bossac` for 1.7 and older, which adds the bootloader's 0x2000 itself;
   `tools.bossac18` with `--offset=0x2000` for the later ones), on the bootloader's serial
   port; else the UF2 copied onto the bootloader's drive ("Arduino", found by its
   INFO_UF2.TXT under /media, /run/media or /Volumes, or given as `drive`).
4. The firmware back on USB (2886:802F).

Every failure is a one-line `FlashError` that says what to do. During reset and in the
bootloader the XIAO's pins are inputs, so the bridge's pull-downs hold the coils off.
"""

from __future__ import annotations

import glob
import os
import re
import shlex
import shutil
import subprocess
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TypeVar

import serial

from ..errors import InchwormError
from ..progress import SILENT, Progress
from .ports import AUTO, UDEV_HINT, UsbPort, lookup, usb_ports, xiao_ports
from .uf2 import FAMILY_SAMD21, XIAO_APP_START, family_name, load_xiao_uf2

#: where `make -C firmware uf2` puts the image (in a checkout, as the editable install has it)
DEFAULT_UF2 = Path(__file__).resolve().parents[2] / "firmware" / "build" / "xiao" / "inchworm.uf2"
#: where desktop Linux (udisks) and macOS mount a USB drive
MOUNT_ROOTS = ("/media/*", "/media/*/*", "/run/media/*/*", "/Volumes/*")
#: Board-ID in the bootloader's INFO_UF2.TXT (uf2-samdx1 boards/XIAO_m0: SAMD21G18A-XIAO-v0)
XIAO_BOARD_ID = "SAMD21G18A-XIAO"
#: the bootloader's drive label (uf2-samdx1 boards/XIAO_m0 VOLUME_LABEL)
XIAO_VOLUME = "Arduino"
ARDUINO_BOSSAC = ("~/.arduino15/packages/*/tools/bossac/*/bossac",
                  "~/Library/Arduino15/packages/*/tools/bossac/*/bossac")
BOSSAC_TIMEOUT_S = 120.0
SETTLE_S = 0.5

T = TypeVar("T")


class FlashError(InchwormError, RuntimeError):
    """Flashing cannot start or did not finish; the message says what to do."""


@dataclass(frozen=True)
class FlashResult:
    """What was flashed, how, and where the firmware is now."""

    image: str                 # the UF2 file
    image_bytes: int
    start_addr: int
    end_addr: int
    method: str                # "bossac" or "drive"
    board: str                 # the XIAO's serial port before ("" when only its drive was seen)
    bootloader: str            # the bootloader's serial port (bossac) or drive folder
    touched: bool              # whether the 1200-baud touch was sent
    command: tuple[str, ...]   # bossac's arguments (empty for a drive copy)
    bossac_version: str
    port_after: str            # the firmware's serial port after the flash
    steps: tuple[str, ...]


# -- the pieces, each usable alone ------------------------------------------------------------
def touch_1200bps(device: str) -> None:
    """Open `device` at 1200 baud, drop DTR and close: the XIAO's core resets into the
    bootloader (CDC.cpp: line coding 1200 with DTR low)."""
    try:
        port = serial.Serial(device, 1200)
        try:
            port.dtr = False
        finally:
            port.close()
    except (serial.SerialException, OSError) as exc:
        raise FlashError(f"{device}: cannot open it for the 1200-baud touch ({exc}); on Linux "
                         "add yourself to the dialout group or install the udev rule of "
                         "firmware/README.md") from None


def find_bossac(explicit: str | None = None) -> str | None:
    """bossac on PATH (or `explicit`), else the newest in the Arduino IDE's tool folders."""
    if explicit:
        found = shutil.which(explicit)
        if found is None:
            raise FlashError(f"bossac {explicit!r}: no such program")
        return found
    found = shutil.which("bossac")
    if found:
        return found
    tools = sorted(p for pattern in ARDUINO_BOSSAC for p in glob.glob(os.path.expanduser(pattern))
                   if os.access(p, os.X_OK))
    return tools[-1] if tools else None


def bossac_version(exe: str) -> str:
    """The version bossac prints in its --help ("... (BOSSA) Version 1.9.1")."""
    try:
        proc = subprocess.run([exe, "--help"], capture_output=True, text=True, timeout=10)
    except (OSError, subprocess.SubprocessError) as exc:
        raise FlashError(f"{exe}: cannot run it ({exc})") from None
    m = re.search(r"Version\s+(\S+)", proc.stdout + proc.stderr)
    if m is None:
        raise FlashError(f"{exe} --help names no version: cannot tell where it writes the image "
                         "(install BOSSA 1.9, or flash through the drive with --drive)")
    return m.group(1)


def bossac_args(exe: str, version: str, port: str, binary: str, offset: int) -> list[str]:
    """bossac's command line for the XIAO, as the vendored core's platform.txt gives it for
    this bossac. BOSSA before 1.8 writes SAMD21 flash from 0x2000 itself (`tools.bossac`, the
    XIAO's upload.tool); from 1.8-26 on (1.9, and the IDE's 1.8.0-48-gb176eee) the offset is
    given (`tools.bossac18`); plain 1.8 is refused (an offset there is added to 0x2000)."""
    m = re.match(r"(\d+)\.(\d+)(?:\.\d+)?(?:-(\d+)-g[0-9a-f]+)?", version)
    if m is None:
        raise FlashError(f"bossac version {version!r}: not one this knows (BOSSA 1.7 or 1.9 "
                         "expected); flash through the drive with --drive")
    major, minor = int(m.group(1)), int(m.group(2))
    after = int(m.group(3) or 0)
    if (major, minor) < (1, 8):
        if offset != XIAO_APP_START:
            raise FlashError(f"bossac {version} writes at 0x{XIAO_APP_START:X}, the image starts "
                             f"at 0x{offset:X}")
        return [exe, "-i", "-d", f"--port={port}", "-U", "true", "-i", "-e", "-w", "-v", binary,
                "-R"]
    if (major, minor) == (1, 8) and after < 26:
        raise FlashError(f"bossac {version} adds its own 0x2000 to any offset: use BOSSA 1.9 "
                         "(apt install bossa-cli) or the IDE's bossac, or flash through the "
                         "drive with --drive")
    return [exe, "-i", "-d", f"--port={port}", "-U", "-i", f"--offset=0x{offset:x}", "-w", "-v",
            binary, "-R"]


def read_info_uf2(folder: Path) -> dict[str, str] | None:
    """The bootloader's INFO_UF2.TXT in `folder` as {key: value} ("Board-ID", "Model", and
    "Bootloader" for its first line), or None when there is none."""
    for name in ("INFO_UF2.TXT", "info_uf2.txt"):
        try:
            text = (folder / name).read_text(errors="replace")
        except OSError:
            continue
        info: dict[str, str] = {}
        for i, line in enumerate(text.splitlines()):
            key, sep, value = line.partition(":")
            if sep:
                info[key.strip()] = value.strip()
            elif i == 0 and line.strip():
                info["Bootloader"] = line.strip()
        return info
    return None


def is_xiao_drive(info: dict[str, str]) -> bool:
    return info.get("Board-ID", "").upper().startswith(XIAO_BOARD_ID.upper())


def uf2_drives(roots: Sequence[str] = MOUNT_ROOTS) -> list[tuple[Path, dict[str, str]]]:
    """Mounted UF2 bootloader drives (folders holding an INFO_UF2.TXT) under `roots`."""
    seen: dict[str, tuple[Path, dict[str, str]]] = {}
    for pattern in roots:
        for folder in sorted(glob.glob(pattern)):
            path = Path(folder)
            info = read_info_uf2(path) if path.is_dir() else None
            if info is not None:
                seen.setdefault(os.path.realpath(path), (path, info))
    return list(seen.values())


def _describe_drive(path: Path, info: dict[str, str]) -> str:
    return f"{path} (Board-ID {info.get('Board-ID', 'not given')})"


# -- the whole job ------------------------------------------------------------------------------
@dataclass
class _Job:
    progress: Progress
    timeout_s: float
    poll_s: float
    sleep: Callable[[float], None]
    clock: Callable[[], float]

    def __post_init__(self) -> None:
        self.steps: list[str] = []

    def step(self, text: str) -> None:
        self.steps.append(text)
        self.progress.note(text)

    def wait(self, probe: Callable[[], T | None]) -> T | None:
        """`probe()` until it gives something, or None after timeout_s."""
        deadline = self.clock() + self.timeout_s
        while True:
            found = probe()
            if found is not None or self.clock() >= deadline:
                return found
            self.sleep(self.poll_s)


def _the_board(port: str, method: str, roots: Sequence[str], drive: Path | None,
               ) -> UsbPort | None:
    """The XIAO to flash (None: no serial port, but a bootloader drive to copy to)."""
    if port == AUTO:
        xiaos = xiao_ports()
        if len(xiaos) > 1:
            raise FlashError(f"{len(xiaos)} XIAOs found: "
                             + ", ".join(p.describe() for p in xiaos)
                             + "; give the one to flash with --port (and unplug the others)")
        if xiaos:
            return xiaos[0]
        if method == "drive":  # already in the bootloader with no serial port listed
            info = read_info_uf2(drive) if drive is not None else None
            if (info is not None and is_xiao_drive(info)) or (drive is None and any(
                    is_xiao_drive(i) for _, i in uf2_drives(roots))):
                return None
        seen = usb_ports()
        others = (" (serial ports seen: " + ", ".join(p.describe() for p in seen) + ")"
                  if seen else "")
        raise FlashError("no Seeed XIAO SAMD21 on USB (2886:802F, or 2886:002F in its "
                         f"bootloader){others}: plug it in with a data USB-C cable, or "
                         "double-tap its reset pads to start the bootloader; " + UDEV_HINT)
    found = lookup(port)
    if found is None:
        return UsbPort(port, None, None)
    if not found.is_xiao:
        raise FlashError(f"{found.describe()} is not a Seeed XIAO SAMD21 (2886:802F or "
                         "2886:002F): give the XIAO's port, or --port auto")
    return found


def _bootloader_port() -> Callable[[], UsbPort | None]:
    def probe() -> UsbPort | None:
        boot = [p for p in xiao_ports() if p.in_bootloader]
        if len(boot) > 1:
            raise FlashError("several XIAO bootloaders on USB: "
                             + ", ".join(p.describe() for p in boot)
                             + "; unplug the others and run again")
        return boot[0] if boot else None
    return probe


def _xiao_drive(drive: Path | None, roots: Sequence[str]) -> Callable[[], Path | None]:
    def probe() -> Path | None:
        if drive is not None:
            info = read_info_uf2(drive)
            if info is None:
                return None
            if not is_xiao_drive(info):
                raise FlashError(f"{_describe_drive(drive, info)} is a UF2 drive but not a Seeed "
                                 f"XIAO SAMD21's ({XIAO_BOARD_ID}-...): give the XIAO's drive")
            return drive
        found = [(p, i) for p, i in uf2_drives(roots) if is_xiao_drive(i)]
        if len(found) > 1:
            raise FlashError("several XIAO bootloader drives: "
                             + ", ".join(_describe_drive(p, i) for p, i in found)
                             + "; give the one to use with --drive")
        return found[0][0] if found else None
    return probe


def default_uf2() -> Path:
    if not DEFAULT_UF2.is_file():
        raise FlashError(f"no firmware image at {DEFAULT_UF2}: build it with `make -C firmware "
                         "uf2` in the checkout, or give --uf2 FILE")
    return DEFAULT_UF2


def flash_xiao(uf2: Path | None = None, port: str = AUTO, drive: Path | None = None, *,
               bossac: str | None = None, progress: Progress = SILENT,
               touch: Callable[[str], None] | None = None, timeout_s: float = 20.0,
               poll_s: float = 0.25, mount_roots: Sequence[str] | None = None,
               sleep: Callable[[float], None] = time.sleep,
               clock: Callable[[], float] = time.monotonic) -> FlashResult:
    """Flash the UF2 image `uf2` (default: the checkout's build) onto the XIAO at `port`
    (`auto`: the one on USB). With `drive`, the UF2 is copied to that bootloader drive;
    otherwise bossac is used when found, else a mounted XIAO drive. `touch`, `sleep`, `clock`
    and `mount_roots` (default: touch_1200bps, MOUNT_ROOTS) are for tests."""
    if "://" in port:
        raise FlashError(f"{port}: flashing needs the XIAO's USB serial port (--port auto, "
                         "/dev/ttyACM0, COM5)")
    touch = touch or touch_1200bps
    mount_roots = MOUNT_ROOTS if mount_roots is None else mount_roots
    job = _Job(progress, timeout_s, poll_s, sleep, clock)
    path = Path(uf2) if uf2 is not None else default_uf2()
    if drive is not None and drive.exists() and not drive.is_dir():
        raise FlashError(f"--drive {drive}: is a file; give the bootloader drive's folder")
    raw, image = load_xiao_uf2(path)
    job.step(f"image {path}: {image.size:,} bytes at 0x{image.start_addr:05X}..0x"
             f"{image.end_addr:05X} in {image.num_blocks} UF2 blocks, family "
             f"{family_name(FAMILY_SAMD21)}")

    exe = None if drive is not None else find_bossac(bossac)
    method = "bossac" if exe is not None else "drive"
    version = ""
    if exe is not None:
        version = bossac_version(exe)
        bossac_args(exe, version, "PORT", "IMAGE", image.start_addr)  # refuse before the reset
        job.step(f"bossac {version}: {exe}")
    elif drive is None:
        job.step("no bossac found (PATH, the Arduino IDE's tools): copying to the bootloader "
                 f"drive \"{XIAO_VOLUME}\"")

    board = _the_board(port, method, mount_roots, drive)
    # the firmware's ports that are other boards: not taken for this one coming back (a port
    # not in the list, e.g. macOS's /dev/tty.* for the listed /dev/cu.*, cannot be told apart)
    others = ({p.device for p in xiao_ports(bootloader=False)} - {board.device}
              if board is not None and board.vid is not None else set())
    touched = False
    if board is None:
        job.step("no XIAO serial port, but its bootloader drive is mounted: no reset needed")
    elif board.in_bootloader:
        job.step(f"board: {board.describe()}, already in its bootloader")
    else:
        job.step(f"board: {board.describe()}" if board.vid is not None else
                 f"board: {board.device} (not in the system's list of USB serial ports: taken "
                 "as given)")
        job.step(f"1200-baud touch on {board.device}: the XIAO resets into its bootloader")
        touch(board.device)
        touched = True

    command: tuple[str, ...] = ()
    if exe is not None:
        boot = job.wait(_bootloader_port())
        if boot is None:
            raise FlashError(f"no XIAO bootloader (2886:002F) on USB within {timeout_s:g} s"
                             + (" of the 1200-baud touch" if touched else "")
                             + ": double-tap the reset pads and run again")
        job.step(f"bootloader: {boot.describe()}")
        if touched:  # a port just enumerated: let udev apply its rule (permissions) first
            job.sleep(SETTLE_S)
        bootloader = boot.device
        with tempfile.TemporaryDirectory(prefix="inchworm-flash-") as tmp:
            binary = os.path.join(tmp, "inchworm.bin")
            Path(binary).write_bytes(image.contiguous())
            argv = bossac_args(exe, version, boot.device, binary, image.start_addr)
            job.step("bossac: " + shlex.join(argv))
            try:
                proc = subprocess.run(argv, capture_output=True, text=True,
                                      timeout=BOSSAC_TIMEOUT_S)
            except (OSError, subprocess.SubprocessError) as exc:
                raise FlashError(f"bossac did not run to the end ({exc}); the XIAO stays in "
                                 "its bootloader: run again") from None
        if proc.returncode != 0:
            said = [ln.strip() for ln in (proc.stdout + proc.stderr).splitlines() if ln.strip()]
            raise FlashError(f"bossac failed (exit {proc.returncode}): "
                             + (said[-1] if said else "no output")
                             + "; the XIAO stays in its bootloader: run again")
        job.step("bossac wrote and verified the image, and reset the board")
        command = tuple(argv)
    else:
        where = drive if drive is not None else Path(XIAO_VOLUME)
        found = job.wait(_xiao_drive(drive, mount_roots))
        if found is None:
            if drive is not None:
                raise FlashError(f"no INFO_UF2.TXT in {drive} within {timeout_s:g} s: mount the "
                                 f"XIAO's bootloader drive \"{XIAO_VOLUME}\" there (double-tap "
                                 "the reset pads to start the bootloader)")
            foreign = [_describe_drive(p, i) for p, i in uf2_drives(mount_roots)]
            if foreign:
                raise FlashError("the UF2 drives mounted are not a Seeed XIAO SAMD21's: "
                                 + ", ".join(foreign) + f" ({XIAO_BOARD_ID}-... expected)")
            raise FlashError(f"no bossac and no XIAO bootloader drive (\"{where}\", with an "
                             f"INFO_UF2.TXT) under {', '.join(mount_roots)} within "
                             f"{timeout_s:g} s: install bossac (apt install bossa-cli), or "
                             "mount the drive and give --drive FOLDER")
        info = read_info_uf2(found) or {}
        job.step(f"bootloader drive: {_describe_drive(found, info)}")
        bootloader = str(found)
        dest = found / "inchworm.uf2"
        job.step(f"copy {path.name} ({len(raw):,} bytes) to {dest}")
        _copy_to_drive(raw, dest, job)

    back = job.wait(lambda: next((p for p in xiao_ports(bootloader=False)
                                  if p.device not in others), None))
    if back is None:
        raise FlashError(f"the image was written, but the firmware did not come back on USB "
                         f"(2886:802F) within {timeout_s:g} s: press the XIAO's reset once, "
                         "then `inchworm-lab board info --port auto`")
    job.step(f"firmware running: {back.describe()}")
    return FlashResult(str(path), image.size, image.start_addr, image.end_addr, method,
                       board.device if board is not None else "", bootloader, touched, command,
                       version, back.device, tuple(job.steps))


def _copy_to_drive(raw: bytes, dest: Path, job: _Job) -> None:
    """Write the UF2 file and sync it. The bootloader resets once it has every block, so the
    drive may vanish during the sync: that is the end of a good copy, not an error."""
    written = False
    try:
        with open(dest, "wb", buffering=0) as f:
            view = memoryview(raw)
            while view:
                n = f.write(view)
                if not n:
                    raise OSError(f"the drive took no more bytes after {len(raw) - len(view)}")
                view = view[n:]
            written = True
            os.fsync(f.fileno())
    except OSError as exc:
        if not written:
            raise FlashError(f"cannot write {dest}: {exc.strerror or exc}") from None
        job.step(f"the drive went away during the sync ({exc.strerror or exc}): the bootloader "
                 "resets once it has every block")
