"""Wire protocol v1 (docs/protocol.md): COBS framing, CRC-16/CCITT-FALSE and message layouts.

Pure functions and small classes over bytes; the same framing as firmware/core/protocol.cpp,
checked against the shared vectors in firmware/test/protocol_vectors.txt.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from enum import IntEnum

PROTOCOL_VERSION = 1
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


class Fault(IntEnum):
    HEARTBEAT = 1
    ON_TIME_LEFT = 2
    ON_TIME_RIGHT = 4
    ESTOP = 8
    RESET = 16


def describe_faults(flags: int) -> list[str]:
    return [f.name.lower() for f in Fault if flags & f]


#: payload layouts (little-endian struct formats)
LAYOUT = {
    Msg.SET_GAIT: "<IIIIIHb",
    Msg.START: "<H",
    Msg.SET_LIMITS: "<HIIH",
    Msg.ACK: "<BB",
    Msg.HELLO_ACK: "<BBBIH",
    Msg.STATUS_REPLY: "<BHHIH",
    Msg.TELEMETRY: "<IHIHHBH",
    Msg.LED_EDGE: "<IBB",
}


@dataclass(frozen=True)
class GaitCommand:
    """The board's trapezoid as SET_GAIT carries it (docs/protocol.md): integer ms, permille."""

    rise_ms: int = 2000
    on_ms: int = 4000
    fall_ms: int = 0
    phase_ms: int = 2000
    period_ms: int = 12000
    duty_permille: int = 750
    direction: int = 1

    def valid(self) -> bool:
        """The constraints the board enforces (it answers BAD_VALUE otherwise)."""
        return (0 < self.rise_ms <= self.on_ms and self.period_ms > 0
                and self.duty_permille <= 1000 and self.direction in (1, -1)
                and self.phase_ms + self.on_ms + self.fall_ms <= self.period_ms)

    def values(self) -> tuple:
        return (self.rise_ms, self.on_ms, self.fall_ms, self.phase_ms, self.period_ms,
                self.duty_permille, self.direction)

    @classmethod
    def from_trapezoid(cls, trap, duty_permille: int) -> GaitCommand:
        """From a model Trapezoid (seconds) at a given duty."""
        def ms(s: float) -> int:
            return int(round(s * 1000))
        return cls(ms(trap.rise_time_s), ms(trap.actuation_time_s), ms(trap.fall_time_s),
                   ms(trap.phase_shift_s), ms(trap.period_s), duty_permille, trap.direction)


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
    fmt = LAYOUT.get(msg)
    return Packet(int(msg), seq & 0xFF, struct.pack(fmt, *values) if fmt else b"")


def encode(p: Packet) -> bytes:
    """Packet -> wire bytes, with the trailing 0x00."""
    if len(p.payload) > MAX_PAYLOAD:
        raise ValueError(f"payload of {len(p.payload)} bytes exceeds {MAX_PAYLOAD}")
    raw = bytes([p.type & 0xFF, p.seq & 0xFF]) + p.payload
    raw += struct.pack("<H", crc16(raw))
    return cobs_encode(raw) + b"\x00"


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
