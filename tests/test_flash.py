"""`inchworm-lab board flash` (inchworm_lab/board/flash.py) against a fake XIAO: pyserial's port
list patched, the 1200-baud touch replaced, a fake bossac on PATH that records its arguments
and the image it was given, and a fake bootloader drive (a folder with an INFO_UF2.TXT)."""

import errno
import json
import os
from pathlib import Path

import pytest
import serial
from serial.tools import list_ports
from serial.tools.list_ports_common import ListPortInfo

from inchworm_lab.board import flash as flash_mod
from inchworm_lab.board.flash import FlashError, bossac_args, flash_xiao, touch_1200bps
from inchworm_lab.board.uf2 import Uf2Error, encode, read_xiao_image
from inchworm_lab.cli import main

XIAO_INFO = "UF2 Bootloader v3.7.0-33-g90ff611-dirty SFHWRO\r\nModel: Seeeduino XIAO\r\n" \
            "Board-ID: SAMD21G18A-XIAO-v0\r\n"
ZERO_INFO = "UF2 Bootloader v1.1.3 SFA\r\nModel: Arduino Zero\r\nBoard-ID: SAMD21G18A-Zero-v0\r\n"


def usb(device, vid, pid, serial_number=None):
    p = ListPortInfo(device, skip_link_detection=True)
    p.vid, p.pid, p.serial_number = vid, pid, serial_number
    return p


class Clock:
    """Time that passes only when the code under test sleeps."""

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.t += s


class Notes:
    def __init__(self):
        self.lines = []

    def note(self, text):
        self.lines.append(text)

    def task(self, *a, **k):
        raise AssertionError("flashing reports steps, not tasks")


class FakeXiao:
    """One XIAO on a fake USB bus. The touch resets it into its bootloader (its serial port as
    2886:002F, under the same name as Linux often gives it, and, with `mount_drive`, its drive
    mounted at media/lab/Arduino); a good bossac run or the UF2 landing on the drive brings the
    firmware back (2886:802F)."""

    def __init__(self, tmp: Path, monkeypatch):
        self.tmp = tmp
        self.record = tmp / "bossac-record"
        self.record.mkdir()
        self.media = tmp / "media"
        self.drive = self.media / "lab" / "Arduino"
        self.state = "firmware"
        self.mount_drive = True
        self.enters_bootloader = True
        self.comes_back = True
        self.others: list = []
        self.device = "/dev/ttyACM0"
        self.touches: list[str] = []
        self.bin = tmp / "bin"
        self.bin.mkdir()
        monkeypatch.setattr(list_ports, "comports", self.comports)
        monkeypatch.setenv("PATH", f"{self.bin}{os.pathsep}/usr/bin{os.pathsep}/bin")
        monkeypatch.setenv("HOME", str(tmp / "home"))  # no Arduino IDE bossac either
        self.data = bytes(range(256)) * 5 + b"the last, short row"
        self.uf2 = tmp / "fw.uf2"
        self.uf2.write_bytes(encode(self.data))
        self.clock = Clock()
        self.notes = Notes()

    def install_bossac(self, version="1.9.1", exit_code=0, say="Verify successful"):
        script = self.bin / "bossac"
        script.write_text(f"""#!/bin/sh
if [ "$1" = "--help" ]; then
  echo "Usage: bossac [OPTION...] [FILE]"
  echo "Basic Open Source SAM-BA Application (BOSSA) Version {version}"
  exit 0
fi
printf '%s\\n' "$@" > "{self.record}/args"
for a in "$@"; do case "$a" in *.bin) cp "$a" "{self.record}/image.bin";; esac; done
echo "{say}"
[ {exit_code} -eq 0 ] && touch "{self.record}/done"
exit {exit_code}
""")
        script.chmod(0o755)
        return str(script)

    def bossac_argv(self):
        return (self.record / "args").read_text().splitlines()

    def mount(self, folder: Path, info: str):
        folder.mkdir(parents=True, exist_ok=True)
        (folder / "INFO_UF2.TXT").write_text(info)

    def touch(self, device):
        self.touches.append(device)
        if self.enters_bootloader:
            self.state = "bootloader"
            if self.mount_drive:
                self.mount(self.drive, XIAO_INFO)

    def comports(self, *a, **k):
        if self.state == "bootloader" and self.comes_back and (
                (self.record / "done").exists() or (self.drive / "inchworm.uf2").exists()):
            self.state = "firmware"
        me = (usb(self.device, 0x2886, 0x802F, "A1B2C3") if self.state == "firmware"
              else usb(self.device, 0x2886, 0x002F))
        return [*self.others, me]

    def flash(self, **kw):
        kw.setdefault("touch", self.touch)
        kw.setdefault("mount_roots", [str(self.media / "*" / "*")])
        return flash_xiao(kw.pop("uf2", self.uf2), kw.pop("port", "auto"), kw.pop("drive", None),
                          sleep=self.clock.sleep, clock=self.clock, timeout_s=5.0,
                          progress=self.notes, **kw)


@pytest.fixture
def xiao(tmp_path, monkeypatch):
    return FakeXiao(tmp_path, monkeypatch)


# -- bossac ---------------------------------------------------------------------------------------
def test_bossac_1_9_touch_then_the_platform_txt_command_then_the_firmware_back(xiao):
    exe = xiao.install_bossac("1.9.1")
    res = xiao.flash()
    assert xiao.touches == ["/dev/ttyACM0"]
    argv = xiao.bossac_argv()
    # platform.txt tools.bossac18.upload.pattern, with the XIAO's offset
    assert argv[:8] == ["-i", "-d", "--port=/dev/ttyACM0", "-U", "-i", "--offset=0x2000", "-w",
                        "-v"] and argv[9:] == ["-R"] and argv[8].endswith(".bin")
    assert not Path(argv[8]).exists()  # the temporary binary is gone
    image = read_xiao_image(xiao.uf2)
    written = (xiao.record / "image.bin").read_bytes()
    assert written == image.contiguous() and written[:len(xiao.data)] == xiao.data
    assert (res.method, res.board, res.bootloader, res.port_after) == (
        "bossac", "/dev/ttyACM0", "/dev/ttyACM0", "/dev/ttyACM0")
    assert res.touched and res.bossac_version == "1.9.1" and res.command[0] == exe
    assert res.image_bytes == 6 * 256 and (res.start_addr, res.end_addr) == (0x2000, 0x2600)
    assert xiao.notes.lines == list(res.steps)  # each step printed as it happens
    for needle in ("image ", "bossac 1.9.1: ", "board: /dev/ttyACM0 (2886:802F, firmware",
                   "1200-baud touch on /dev/ttyACM0", "bootloader: /dev/ttyACM0 (2886:002F",
                   "bossac: ", "firmware running: /dev/ttyACM0 (2886:802F"):
        assert sum(s.startswith(needle) for s in res.steps) == 1, (needle, res.steps)


@pytest.mark.parametrize("version,expect", [
    ("1.7.0-arduino3", ["-i", "-d", "--port=P", "-U", "true", "-i", "-e", "-w", "-v", "IMG",
                        "-R"]),
    ("1.7.0", ["-i", "-d", "--port=P", "-U", "true", "-i", "-e", "-w", "-v", "IMG", "-R"]),
    ("1.6.1-arduino", ["-i", "-d", "--port=P", "-U", "true", "-i", "-e", "-w", "-v", "IMG",
                       "-R"]),
    ("1.8.0-48-gb176eee", ["-i", "-d", "--port=P", "-U", "-i", "--offset=0x2000", "-w", "-v",
                           "IMG", "-R"]),
    ("1.9", ["-i", "-d", "--port=P", "-U", "-i", "--offset=0x2000", "-w", "-v", "IMG", "-R"]),
    ("1.9.1", ["-i", "-d", "--port=P", "-U", "-i", "--offset=0x2000", "-w", "-v", "IMG", "-R"]),
])
def test_bossac_arguments_follow_the_vendored_platform_txt(version, expect):
    """tools.bossac (the XIAO's upload.tool, 1.7: 0x2000 is built in) and tools.bossac18
    (--offset={upload.offset})."""
    assert bossac_args("bossac", version, "P", "IMG", 0x2000) == ["bossac", *expect]
    text = (Path(__file__).resolve().parents[2] / "shared" / "vendor" / "seeed-xiao-samd21"
            / "platform.txt")
    if text.exists():
        lines = dict(ln.split("=", 1) for ln in text.read_text().splitlines()
                     if ln.startswith("tools.bossac"))
        key = "tools.bossac.upload.pattern" if "-e" in expect else "tools.bossac18.upload.pattern"
        pattern = (lines[key].replace('"{path}/{cmd}" {upload.verbose}', "-i -d")
                   .replace("{serial.port.file}", "P").replace("{upload.native_usb}", "true")
                   .replace("{upload.offset}", "0x2000")
                   .replace('"{build.path}/{build.project_name}.bin"', "IMG"))
        assert pattern.split() == expect


@pytest.mark.parametrize("version,needle", [
    ("1.8", "adds its own 0x2000"), ("1.8-12-g0123abc", "adds its own 0x2000"),
    ("2.x-beta", "not one this knows")])
def test_a_bossac_of_unclear_offset_is_refused_before_the_board_is_touched(xiao, version,
                                                                           needle):
    xiao.install_bossac(version)
    with pytest.raises(FlashError, match=needle):
        xiao.flash()
    assert xiao.touches == [] and not (xiao.record / "args").exists()


def test_bossac_failing_is_one_line_with_its_last_words(xiao):
    xiao.install_bossac(exit_code=1, say="SAM-BA operation failed")
    with pytest.raises(FlashError) as err:
        xiao.flash()
    assert str(err.value) == ("bossac failed (exit 1): SAM-BA operation failed; the XIAO stays "
                              "in its bootloader: run again")


def test_no_bootloader_after_the_touch(xiao):
    xiao.install_bossac()
    xiao.enters_bootloader = False
    with pytest.raises(FlashError, match=r"no XIAO bootloader \(2886:002F\) on USB within 5 s "
                                         "of the 1200-baud touch: double-tap"):
        xiao.flash()
    assert xiao.clock.t >= 5.0 and not (xiao.record / "args").exists()


def test_a_board_already_in_its_bootloader_is_not_touched(xiao):
    xiao.install_bossac()
    xiao.state = "bootloader"
    res = xiao.flash()
    assert xiao.touches == [] and not res.touched and res.port_after == "/dev/ttyACM0"
    assert any("already in its bootloader" in s for s in res.steps)


def test_the_firmware_not_coming_back_is_an_error(xiao):
    xiao.install_bossac()
    xiao.comes_back = False
    with pytest.raises(FlashError, match="did not come back on USB"):
        xiao.flash()


# -- the bootloader's drive -----------------------------------------------------------------------
def test_without_bossac_the_uf2_goes_to_the_drive_found_by_its_info_uf2(xiao):
    res = xiao.flash()
    assert xiao.touches == ["/dev/ttyACM0"]
    assert (xiao.drive / "inchworm.uf2").read_bytes() == xiao.uf2.read_bytes()
    assert (res.method, res.bootloader, res.port_after, res.command) == (
        "drive", str(xiao.drive), "/dev/ttyACM0", ())
    assert any(s.startswith("no bossac found") for s in res.steps)
    assert f"bootloader drive: {xiao.drive} (Board-ID SAMD21G18A-XIAO-v0)" in res.steps


def test_a_drive_given_is_used_even_with_bossac(xiao):
    xiao.install_bossac()
    res = xiao.flash(drive=xiao.drive)
    assert res.method == "drive" and not (xiao.record / "args").exists()
    assert (xiao.drive / "inchworm.uf2").read_bytes() == xiao.uf2.read_bytes()


def test_a_drive_that_vanishes_during_the_sync_is_the_bootloader_resetting(xiao, monkeypatch):
    def eio(fd):
        raise OSError(errno.EIO, "Input/output error")
    monkeypatch.setattr(flash_mod.os, "fsync", eio)
    res = xiao.flash()
    assert any("went away during the sync" in s for s in res.steps)
    assert res.port_after == "/dev/ttyACM0"


def test_a_drive_that_is_not_a_xiao(xiao):
    xiao.mount_drive = False
    zero = xiao.tmp / "ZEROBOOT"
    xiao.mount(zero, ZERO_INFO)
    with pytest.raises(FlashError, match=r"ZEROBOOT \(Board-ID SAMD21G18A-Zero-v0\) is a UF2 "
                                         "drive but not a Seeed XIAO SAMD21's"):
        xiao.flash(drive=zero)
    # found by the search: named, not written to
    xiao.state = "firmware"
    xiao.mount(xiao.media / "lab" / "ZEROBOOT", ZERO_INFO)
    with pytest.raises(FlashError, match="not a Seeed XIAO SAMD21's: .*ZEROBOOT "
                                         r"\(Board-ID SAMD21G18A-Zero-v0\)"):
        xiao.flash()
    assert not list(xiao.tmp.rglob("inchworm.uf2"))


def test_no_bossac_and_no_drive(xiao):
    xiao.mount_drive = False
    with pytest.raises(FlashError) as err:
        xiao.flash()
    msg = str(err.value)
    assert msg.startswith('no bossac and no XIAO bootloader drive ("Arduino", with an '
                          "INFO_UF2.TXT) under ")
    assert "apt install bossa-cli" in msg and "--drive" in msg and "\n" not in msg


def test_several_xiao_drives_are_named(xiao):
    xiao.mount(xiao.media / "lab" / "Arduino1", XIAO_INFO)
    with pytest.raises(FlashError, match=r"several XIAO bootloader drives: .*Arduino .*"
                                         r"Arduino1 .*give the one to use with --drive"):
        xiao.flash()


def test_a_drive_already_mounted_without_a_serial_port(xiao, monkeypatch):
    """Double-tapped into the bootloader on a system that lists no serial port for it."""
    xiao.mount(xiao.drive, XIAO_INFO)
    xiao.state = "none"
    orig = xiao.comports

    def ports(*a, **k):
        if (xiao.drive / "inchworm.uf2").exists():
            xiao.state = "firmware"
        return orig() if xiao.state == "firmware" else []
    monkeypatch.setattr(list_ports, "comports", ports)
    res = xiao.flash()
    assert xiao.touches == [] and res.board == "" and res.port_after == "/dev/ttyACM0"


# -- which board --------------------------------------------------------------------------------
def test_no_board_several_boards_and_not_a_xiao_are_refused_untouched(xiao, monkeypatch):
    xiao.install_bossac()
    monkeypatch.setattr(list_ports, "comports", lambda: [usb("/dev/ttyUSB0", 0x0403, 0x6001)])
    with pytest.raises(FlashError, match=r"no Seeed XIAO SAMD21 on USB .*ttyUSB0 \(0403:6001"):
        xiao.flash()
    monkeypatch.setattr(list_ports, "comports", lambda: [
        usb("/dev/ttyACM0", 0x2886, 0x802F, "A"), usb("/dev/ttyACM1", 0x2886, 0x002F)])
    with pytest.raises(FlashError, match=r"2 XIAOs found: /dev/ttyACM0 \(2886:802F, firmware, "
                                         r"serial A\), /dev/ttyACM1 \(2886:002F, bootloader\); "
                                         "give the one to flash with --port"):
        xiao.flash()
    monkeypatch.setattr(list_ports, "comports", lambda: [usb("/dev/ttyACM2", 0x2341, 0x804D)])
    with pytest.raises(FlashError, match=r"/dev/ttyACM2 \(2341:804D\) is not a Seeed XIAO"):
        xiao.flash(port="/dev/ttyACM2")
    with pytest.raises(FlashError, match="needs the XIAO's USB serial port"):
        xiao.flash(port="sim://")
    assert xiao.touches == []


def test_a_port_given_among_several_xiaos_and_the_other_board_is_not_taken_for_it(xiao):
    """Two XIAOs, the one given flashed; the other one's firmware port is no proof that ours
    came back."""
    xiao.install_bossac()
    xiao.others = [usb("/dev/ttyACM5", 0x2886, 0x802F, "OTHER")]
    res = xiao.flash(port="/dev/ttyACM0")
    assert xiao.touches == ["/dev/ttyACM0"] and res.port_after == "/dev/ttyACM0"
    xiao.comes_back = False
    xiao.state = "firmware"
    (xiao.record / "done").unlink()
    with pytest.raises(FlashError, match="did not come back"):
        xiao.flash(port="/dev/ttyACM0")


def test_a_port_given_by_its_stable_link_is_the_listed_device(xiao):
    """/dev/serial/by-id/... links to /dev/ttyACMn, which is what pyserial lists."""
    xiao.install_bossac()
    dev = xiao.tmp / "ttyACM0"
    dev.write_text("")
    link = xiao.tmp / "usb-Seeed_XIAO_M0_A1B2C3-if00"
    link.symlink_to(dev)
    xiao.device = str(dev)
    xiao.others = [usb("/dev/ttyACM5", 0x2886, 0x802F, "OTHER")]
    res = xiao.flash(port=str(link))
    assert xiao.touches == [str(dev)] and res.port_after == str(dev)
    assert f"board: {dev} (2886:802F, firmware, serial A1B2C3)" in res.steps


def test_a_port_not_in_the_list_is_taken_as_given(xiao):
    xiao.install_bossac()
    xiao.device = "/dev/ttyACM7"  # what the firmware and bootloader are listed as
    res = xiao.flash(port="/dev/ttyXIAO")
    assert xiao.touches == ["/dev/ttyXIAO"]
    assert "board: /dev/ttyXIAO (not in the system's list of USB serial ports: taken as " \
           "given)" in res.steps
    assert xiao.bossac_argv()[2] == "--port=/dev/ttyACM7"  # the bootloader's port, as listed


def test_a_bad_image_is_refused_before_the_board_is_touched(xiao, monkeypatch):
    xiao.install_bossac()
    bad = bytearray(xiao.uf2.read_bytes())
    bad[512 + 20] ^= 1  # block 1 says it is block 0
    xiao.uf2.write_bytes(bytes(bad))
    with pytest.raises(Uf2Error, match=r"fw\.uf2: UF2 block 1 .*says it is block 0"):
        xiao.flash()
    (xiao.tmp / "at0.uf2").write_bytes(encode(b"\0" * 300, base_addr=0))
    with pytest.raises(Uf2Error, match="a XIAO sketch starts at 0x02000"):
        xiao.flash(uf2=xiao.tmp / "at0.uf2")
    monkeypatch.setattr(flash_mod, "DEFAULT_UF2", xiao.tmp / "build" / "inchworm.uf2")
    with pytest.raises(FlashError, match=r"no firmware image at .*: build it with `make -C "
                                         "firmware uf2`"):
        flash_xiao(None, touch=xiao.touch)
    assert xiao.touches == []


# -- the 1200-baud touch ---------------------------------------------------------------------------
def test_the_touch_opens_at_1200_baud_drops_dtr_and_closes(monkeypatch):
    seen = []

    class Port:
        def __init__(self, device, baud):
            seen.append(("open", device, baud))

        @property
        def dtr(self):
            raise AssertionError

        @dtr.setter
        def dtr(self, level):
            seen.append(("dtr", level))

        def close(self):
            seen.append(("close",))
    monkeypatch.setattr(serial, "Serial", Port)
    touch_1200bps("/dev/ttyACM0")
    assert seen == [("open", "/dev/ttyACM0", 1200), ("dtr", False), ("close",)]

    def busy(*a, **k):
        raise serial.SerialException("[Errno 13] Permission denied: '/dev/ttyACM0'")
    monkeypatch.setattr(serial, "Serial", busy)
    with pytest.raises(FlashError, match="Permission denied.*dialout group"):
        touch_1200bps("/dev/ttyACM0")


# -- the command line ---------------------------------------------------------------------------
def test_board_flash_on_the_command_line(xiao, monkeypatch, capsys):
    monkeypatch.setattr(flash_mod, "touch_1200bps", xiao.touch)
    monkeypatch.setattr(flash_mod, "MOUNT_ROOTS", (str(xiao.media / "*" / "*"),))
    assert main(["board", "flash", "--uf2", str(xiao.uf2)]) == 0
    out, err = capsys.readouterr()
    assert out.strip() == (f"flashed {xiao.uf2} (1,536 bytes at 0x02000) by drive: the "
                           "firmware runs on /dev/ttyACM0")
    steps = err.splitlines()
    assert steps[0].startswith("image ") and steps[-1].startswith("firmware running: ")
    assert "1200-baud touch on /dev/ttyACM0: the XIAO resets into its bootloader" in steps

    xiao.state = "firmware"
    (xiao.drive / "inchworm.uf2").unlink()
    assert main(["board", "flash", "--uf2", str(xiao.uf2), "--drive", str(xiao.drive),
                 "--port", "auto", "--json"]) == 0
    out, err = capsys.readouterr()
    d = json.loads(out, parse_constant=lambda c: pytest.fail(c))
    assert d["method"] == "drive" and d["port_after"] == "/dev/ttyACM0" and d["touched"]
    assert err == ""  # --json: no progress on stderr


@pytest.mark.parametrize("argv,needle", [
    (["board", "flash", "--port", "sim://"], "needs the XIAO's USB serial port"),
    (["board", "status", "--uf2", "{uf2}"], "--uf2 and --drive are options of `board flash`"),
    (["board", "ping", "--drive", "{tmp}"], "--uf2 and --drive are options of `board flash`"),
    (["board", "flash", "--uf2", "{tmp}/missing.uf2"], "no such file"),
    (["board", "flash", "--drive", "{uf2}"], "is a file; give the bootloader drive's folder"),
])
def test_board_flash_errors_are_one_line(xiao, capsys, argv, needle):
    code = main([a.format(uf2=xiao.uf2, tmp=xiao.tmp) for a in argv]
                + ([] if "--uf2" in argv or argv[1] != "flash" else ["--uf2", str(xiao.uf2)]))
    lines = capsys.readouterr().err.splitlines()
    assert code == 2 and needle in lines[-1] and lines[-1].startswith("inchworm-lab board: error")
    assert sum("error" in ln for ln in lines) == 1, lines
