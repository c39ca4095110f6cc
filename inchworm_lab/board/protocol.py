"""Wire protocol v3 (docs/protocol.md): COBS framing, CRC-16/CCITT-FALSE and message layouts.

Pure functions and small classes over bytes; the same framing as firmware/core/protocol.cpp,
checked against the shared vectors in firmware/test/protocol_vectors.txt.
"""

from __future__ import annotations

import hashlib
import struct
from dataclasses import dataclass
from enum import IntEnum
from pathlib import Path

from ..model.command import GaitCommand, SideGait

PROTOCOL_VERSION = 3
MAX_PAYLOAD = 64
MAX_PACKET = MAX_PAYLOAD + 4
MAX_WIRE = MAX_PACKET + MAX_PACKET // 254 + 2


class Msg(IntEnum):
    HELLO = 0x01
    SET_GAIT = 0x02
    START = 0x03
    STOP = 0x04
    STATUS = 0x05
    SET_LIMITS = 0x06
    HEARTBEAT = 0x07
    ESTOP = 0x08
    CLEAR_FAULTS = 0x09
    SET_NEXT_GAIT = 0x0A    # the gait of the next cycle, while a gait runs
    ACK = 0x80
    HELLO_ACK = 0x81
    STATUS_REPLY = 0x85
    TELEMETRY = 0x90
    LED_EDGE = 0x91


class AckError(IntEnum):
    OK = 0
    BAD_LENGTH = 1
    BAD_VALUE = 2
    BUSY = 3
    FAULT_ACTIVE = 4
    UNKNOWN_TYPE = 5
    NOT_CONFIRMED = 6      # SET_LIMITS looser than the defaults without ALLOW_HOTTER
    TOO_HOT = 7            # SET_NEXT_GAIT: a side's mean duty over a cycle > the heat budget
    TOO_LONG = 8           # SET_NEXT_GAIT: a side's pulse longer than the on-time limit


class Fault(IntEnum):
    HEARTBEAT = 1
    ON_TIME_LEFT = 2
    ON_TIME_RIGHT = 4
    ESTOP = 8
    RESET = 16
    HEAT_LEFT = 32
    HEAT_RIGHT = 64
    WATCHDOG = 128
    #: a warm reset while a gait ran: cleared only by a CLEAR_FAULTS that names it
    RESET_IN_RUN = 256


class ResetCause(IntEnum):
    """Why the board last reset (the SAMD21's PM->RCAUSE), as STATUS_REPLY reports it."""

    POWER_ON = 0
    BROWN_OUT = 1
    WATCHDOG = 2
    SOFTWARE = 3
    EXTERNAL = 4
    UNKNOWN = 5


def reset_cause_name(cause: int) -> str:
    """'power-on', 'brown-out', 'watchdog', 'software', 'external' (else 'unknown')."""
    c = ResetCause(cause) if cause in ResetCause._value2member_map_ else ResetCause.UNKNOWN
    return c.name.lower().replace("_", "-")


class Capability(IntEnum):
    TELEMETRY = 1
    LED_EDGES = 2
    FALL_TIME = 4
    LIMITS = 8
    PER_SIDE_GAIT = 16
    HEAT_BUDGET = 32
    SEQUENCE_COUNTERS = 64
    WATCHDOG = 128
    RESET_CAUSE = 256      # reset cause, heat kept over warm resets, reset-in-run fault
    NEXT_GAIT = 512        # SET_NEXT_GAIT: per-cycle gait updates


#: what this host needs of a board (firmware 0.3 and later)
REQUIRED_CAPABILITIES = 0x03FF


#: the firmware's sources in this checkout (absent from an installed wheel)
FIRMWARE_DIR = Path(__file__).resolve().parents[2] / "firmware"


def firmware_source_hash(root: Path = FIRMWARE_DIR) -> int | None:
    """The build hash a board flashed from `root` reports in HELLO_ACK: the first 32 bits of
    the SHA-256 of core/*.cpp, core/*.h and inchworm/inchworm.ino in name order (as
    firmware/Makefile computes it); None when the sources are not there."""
    files = sorted([*root.glob("core/*.cpp"), *root.glob("core/*.h")],
                   key=lambda p: p.relative_to(root).as_posix())
    files.append(root / "inchworm" / "inchworm.ino")
    if not all(f.is_file() for f in files):
        return None
    h = hashlib.sha256()
    for f in files:
        h.update(f.read_bytes())
    return int(h.hexdigest()[:8], 16)


def describe_faults(flags: int) -> list[str]:
    return [f.name.lower() for f in Fault if flags & f]


#: payload layouts (little-endian struct formats)
LAYOUT = {
    Msg.SET_GAIT: "<I" + "IIIIH" * 2,     # period, then per side start, rise, on, fall, duty
    Msg.SET_NEXT_GAIT: "<I" + "IIIIH" * 2,
    Msg.START: "<H",
    Msg.SET_LIMITS: "<HIIHHB",            # duty cap, max on, min cool, heartbeat, heat,
                                           # flags (ALLOW_HOTTER)
    Msg.CLEAR_FAULTS: "<H",                # optional: the faults to clear (a mask)
    Msg.ACK: "<BB",
    Msg.HELLO_ACK: "<BBBIHHIIIHI",         # protocol, fw, id, caps, the ceilings, build hash
    Msg.STATUS_REPLY: "<BHHIHHHHBBHH",     # ..., telemetry and LED edges numbered so far,
                                           # seq-0 frames dropped for want of link room,
                                           # reset cause, flags (1 heat history kept over
                                           # it, 2 limits hotter than the defaults, 4 a
                                           # next-cycle gait pending), hotter limit sets
                                           # accepted and next-cycle gaits swapped in
    Msg.TELEMETRY: "<IHIHHBHHHH",          # ..., heat left, heat right, count
    Msg.LED_EDGE: "<IBBH",                 # ..., count
}


def _ramp_energy(a: int, c: int, length: int) -> int:
    if length == 0 or a == 0:
        return 0
    if a <= c:
        return (a * length + 1) // 2
    t_cap = length * c // a
    return (c * t_cap + 1) // 2 + c * (length - t_cap) + 1


def side_energy(s: SideGait, cap: int) -> int:
    """Permille x ms one cycle of `s` puts into its coil with its duty capped at `cap` (the
    capped trapezoid's area, rounded up as firmware/core/board.cpp `side_energy`)."""
    a = s.duty_permille
    return (_ramp_energy(a, cap, s.rise_ms) + min(a, cap) * (s.on_ms - s.rise_ms)
            + _ramp_energy(a, cap, s.fall_ms))


def check_next_gait(g: GaitCommand, duty_cap_permille: int, max_on_ms: int,
                    heat_permille: int) -> AckError:
    """What the board answers a valid SET_NEXT_GAIT under these limits: TOO_LONG when a
    side's pulse outlasts the on-time limit, TOO_HOT when its mean duty over a cycle (capped
    as it will run) exceeds the heat budget, else OK."""
    for s in g.sides:
        if s.duty_permille == 0:
            continue
        if s.on_ms + s.fall_ms > max_on_ms:
            return AckError.TOO_LONG
        if side_energy(s, duty_cap_permille) > heat_permille * g.period_ms:
            return AckError.TOO_HOT
    return AckError.OK


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF); crc16(b'123456789') == 0x29B1."""
    crc = 0xFFFF
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def cobs_encode(data: bytes) -> bytes:
    out = bytearray([0])
    code_at, code = 0, 1
    for byte in data:
        if byte == 0:
            out[code_at] = code
            code_at, code = len(out), 1
            out.append(0)
        else:
            out.append(byte)
            code += 1
            if code == 0xFF:
                out[code_at] = code
                code_at, code = len(out), 1
                out.append(0)
    out[code_at] = code
    return bytes(out)


class FrameError(ValueError):
    """A frame that is not valid COBS, has a bad length or fails its CRC."""


def cobs_decode(data: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(data):
        code = data[i]
        i += 1
        if code == 0:
            raise FrameError("0x00 inside a COBS frame")
        block = data[i:i + code - 1]
        if len(block) != code - 1 or 0 in block:
            raise FrameError("truncated COBS block")
        out += block
        i += code - 1
        if code != 0xFF and i < len(data):
            out.append(0)
    return bytes(out)


@dataclass(frozen=True)
class Packet:
    type: int
    seq: int = 0
    payload: bytes = b""

    def fields(self) -> tuple:
        """The payload unpacked by the message's layout."""
        fmt = LAYOUT.get(Msg(self.type)) if self.type in Msg._value2member_map_ else None
        if fmt is None:
            return ()
        return struct.unpack(fmt, self.payload)


def make(msg: Msg, seq: int = 0, *values) -> Packet:
    """A packet of `msg` with `values` packed by its layout (no values: an empty payload)."""
    fmt = LAYOUT.get(msg)
    return Packet(int(msg), seq & 0xFF, struct.pack(fmt, *values) if fmt and values else b"")


def encode(p: Packet) -> bytes:
    """Packet -> wire bytes, with the trailing 0x00 (a host sends `HOST_LEAD` first)."""
    if len(p.payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(p.payload)} bytes exceeds {MAX_PAYLOAD}")
    raw = bytes([p.type & 0xFF, p.seq & 0xFF]) + p.payload
    raw += struct.pack("<H", crc16(raw))
    return cobs_encode(raw) + b"\x00"


#: SET_LIMITS flags: the host confirms limits looser than the board's defaults
ALLOW_HOTTER = 1

#: the board's default limits (firmware/core/board.h `Limits`), in SET_LIMITS order: a
#: SET_LIMITS looser than any of them needs ALLOW_HOTTER (the ceilings hold regardless)
DEFAULT_LIMITS = {"duty_cap_permille": 800, "max_on_ms": 6000, "min_cool_ms": 2000,
                  "heartbeat_ms": 200, "heat_permille": 500}


def hotter_than_defaults(limits: dict[str, int]) -> list[str]:
    """Each limit looser than its default, as 'name value > default' (the cool-down is
    looser when shorter)."""
    out = []
    for name, default in DEFAULT_LIMITS.items():
        v = limits[name]
        if name == "min_cool_ms" and v < default:
            out.append(f"{name} {v} < {default}")
        elif name != "min_cool_ms" and v > default:
            out.append(f"{name} {v} > {default}")
    return out

#: what the host sends before each frame: a delimiter, so that stray bytes on the line (a
#: modem manager's "AT\r\n") end as a frame of their own and cost the next frame nothing
HOST_LEAD = b"\x00"


def decode_frame(frame: bytes) -> Packet:
    """One frame (without its 0x00 delimiter) -> Packet; raises FrameError."""
    if len(frame) > MAX_WIRE:
        raise FrameError(f"frame of {len(frame)} bytes is longer than any valid frame")
    raw = cobs_decode(frame)
    if not 4 <= len(raw) <= MAX_PACKET:
        raise FrameError(f"packet length {len(raw)} outside 4..{MAX_PACKET}")
    if crc16(raw[:-2]) != struct.unpack("<H", raw[-2:])[0]:
        raise FrameError("CRC mismatch")
    return Packet(raw[0], raw[1], raw[2:-2])


class FrameDecoder:
    """Byte stream -> packets. Garbage, partial and corrupt frames are skipped and counted."""

    def __init__(self) -> None:
        self._buf = bytearray()
        self.errors = 0

    def feed(self, data: bytes) -> list[Packet]:
        out = []
        for byte in data:
            if byte != 0:
                if len(self._buf) <= MAX_WIRE:
                    self._buf.append(byte)
                continue
            frame, self._buf = bytes(self._buf), bytearray()
            if not frame:
                continue
            try:
                out.append(decode_frame(frame))
            except FrameError:
                self.errors += 1
        return out
