"""The simulated board: the firmware's behaviour in Python, plus the SMA coils' thermal lag.

`SimBoardCore` mirrors firmware/core/board.cpp command for command (the same driver test suite
runs against both, and against the firmware-in-the-loop build of the C++ core). The coils'
thermal response is the model's (`model.sma.SmaModel`); `protocol_sim` drives it from the duty.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass, field

from .protocol import (
    PROTOCOL_VERSION,
    AckError,
    Fault,
    FrameDecoder,
    GaitCommand,
    Msg,
    Packet,
    encode,
)

FW_VERSION = (0, 1)
CAPABILITIES = 0x000F


@dataclass
class Limits:
    duty_cap_permille: int = 800
    max_on_ms: int = 6000
    min_cool_ms: int = 2000
    heartbeat_ms: int = 200


def trapezoid_duty(g: GaitCommand, t: int) -> int:
    """One side's duty (permille) t ms after it starts, integer-rounded as the firmware."""
    a = g.duty_permille
    if t < g.rise_ms:
        return (a * t + g.rise_ms // 2) // g.rise_ms
    if t < g.on_ms:
        return a
    if t < g.on_ms + g.fall_ms:
        return (a * (g.on_ms + g.fall_ms - t) + g.fall_ms // 2) // g.fall_ms
    return 0


def gait_duty(g: GaitCommand, t_ms: int, side: int) -> int:
    """Duty of `side` (0 left, 1 right) t_ms into the cycle; direction -1 leads right."""
    leads = (side == 0) == (g.direction == 1)
    if leads:
        return trapezoid_duty(g, t_ms)
    return 0 if t_ms < g.phase_ms else trapezoid_duty(g, t_ms - g.phase_ms)


IDLE, RUNNING, FAULTED = 0, 1, 2


@dataclass
class SimBoardCore:
    """Command handling, board-timed gait and safety supervisor (as the firmware)."""

    board_id: int = 0x53494D  # "SIM"
    out: bytearray = field(default_factory=bytearray)

    def __post_init__(self) -> None:
        self.reader = FrameDecoder()
        self.begin(0)

    def begin(self, now_us: int) -> None:
        self.gait, self.limits = GaitCommand(), Limits()
        self.state, self.faults = IDLE, int(Fault.RESET)
        self.duty, self.led = [0, 0], [False, False]
        self.on_since, self.off_since, self.ever_on = [0, 0], [0, 0], [False, False]
        self.start_us = self.last_host_us = 0
        self.last_tel_us = now_us
        self.cycles_total = self.cycle = 0

    @property
    def rx_errors(self) -> int:
        return self.reader.errors

    # -- bytes in and out ------------------------------------------------------------------
    def on_bytes(self, data: bytes, now_us: int) -> None:
        for p in self.reader.feed(data):
            self.handle(p, now_us)

    def send(self, msg: Msg, seq: int, payload: bytes = b"") -> None:
        self.out += encode(Packet(int(msg), seq, payload))

    def ack(self, p: Packet, err: AckError) -> None:
        self.send(Msg.ACK, p.seq, bytes([p.type, int(err)]))

    # -- outputs ---------------------------------------------------------------------------
    def set_output(self, side: int, duty: int, now_us: int) -> None:
        if duty == self.duty[side]:
            return
        was_on, on = self.duty[side] > 0, duty > 0
        if on and not was_on:
            self.on_since[side] = now_us
        if was_on and not on:
            self.off_since[side] = now_us
        if on:
            self.ever_on[side] = True
        self.duty[side] = duty
        if on != self.led[side]:
            self.led[side] = on
            self.send(Msg.LED_EDGE, 0, struct.pack("<IBB", now_us & 0xFFFFFFFF, side, int(on)))

    def all_off(self, now_us: int) -> None:
        self.set_output(0, 0, now_us)
        self.set_output(1, 0, now_us)

    def raise_fault(self, flag: Fault, now_us: int) -> None:
        self.all_off(now_us)
        self.faults |= int(flag)
        self.state = FAULTED

    # -- commands ----------------------------------------------------------------------------
    def handle(self, p: Packet, now_us: int) -> None:  # noqa: C901 - a dispatch table
        self.last_host_us = now_us
        n = len(p.payload)
        t = p.type
        if t == Msg.HELLO:
            if n:
                return self.ack(p, AckError.BAD_LENGTH)
            return self.send(Msg.HELLO_ACK, p.seq, struct.pack(
                "<BBBIH", PROTOCOL_VERSION, *FW_VERSION, self.board_id, CAPABILITIES))
        if t == Msg.SET_GAIT:
            if n != 23:
                return self.ack(p, AckError.BAD_LENGTH)
            if self.state == RUNNING:
                return self.ack(p, AckError.BUSY)
            g = GaitCommand(*struct.unpack("<IIIIIHb", p.payload))
            if not g.valid():
                return self.ack(p, AckError.BAD_VALUE)
            self.gait = g
            return self.ack(p, AckError.OK)
        if t == Msg.START:
            if n != 2:
                return self.ack(p, AckError.BAD_LENGTH)
            (cycles,) = struct.unpack("<H", p.payload)
            if not 1 <= cycles <= 10000:
                return self.ack(p, AckError.BAD_VALUE)
            if self.state == RUNNING:
                return self.ack(p, AckError.BUSY)
            if self.faults:
                return self.ack(p, AckError.FAULT_ACTIVE)
            self.cycles_total, self.cycle, self.start_us = cycles, 0, now_us
            self.state = RUNNING
            return self.ack(p, AckError.OK)
        if t == Msg.STOP:
            if n:
                return self.ack(p, AckError.BAD_LENGTH)
            self.all_off(now_us)
            if self.state == RUNNING:
                self.state = IDLE
            return self.ack(p, AckError.OK)
        if t == Msg.STATUS:
            if n:
                return self.ack(p, AckError.BAD_LENGTH)
            return self.send(Msg.STATUS_REPLY, p.seq, struct.pack(
                "<BHHIH", self.state, self.faults, self.cycle, now_us & 0xFFFFFFFF,
                min(self.rx_errors, 0xFFFF)))
        if t == Msg.SET_LIMITS:
            if n != 12:
                return self.ack(p, AckError.BAD_LENGTH)
            if self.state == RUNNING:
                return self.ack(p, AckError.BUSY)
            lim = Limits(*struct.unpack("<HIIH", p.payload))
            if (lim.duty_cap_permille > 1000 or not 100 <= lim.max_on_ms <= 60000
                    or not 10 <= lim.heartbeat_ms <= 240):
                return self.ack(p, AckError.BAD_VALUE)
            self.limits = lim
            return self.ack(p, AckError.OK)
        if t == Msg.HEARTBEAT:
            return self.ack(p, AckError.BAD_LENGTH if n else AckError.OK)
        if t == Msg.ESTOP:
            self.raise_fault(Fault.ESTOP, now_us)
            return self.ack(p, AckError.OK)
        if t == Msg.CLEAR_FAULTS:
            if n:
                return self.ack(p, AckError.BAD_LENGTH)
            self.faults = 0
            if self.state == FAULTED:
                self.state = IDLE
            return self.ack(p, AckError.OK)
        return self.ack(p, AckError.UNKNOWN_TYPE)

    # -- the 1 kHz tick ----------------------------------------------------------------------
    def tick(self, now_us: int) -> None:
        phase_ms = 0
        lim = self.limits
        if self.state == RUNNING:
            if now_us - self.last_host_us > lim.heartbeat_ms * 1000:
                self.raise_fault(Fault.HEARTBEAT, now_us)
            else:
                elapsed_ms = (now_us - self.start_us) // 1000
                cyc = elapsed_ms // self.gait.period_ms
                if cyc >= self.cycles_total:
                    self.all_off(now_us)
                    self.state, self.cycle = IDLE, self.cycles_total
                else:
                    self.cycle = cyc
                    phase_ms = elapsed_ms % self.gait.period_ms
                    for s in (0, 1):
                        want = min(gait_duty(self.gait, phase_ms, s), lim.duty_cap_permille)
                        cooling = (self.duty[s] == 0 and self.ever_on[s]
                                   and now_us - self.off_since[s] < lim.min_cool_ms * 1000)
                        self.set_output(s, 0 if cooling else want, now_us)
                        if self.duty[s] > 0 and now_us - self.on_since[s] > lim.max_on_ms * 1000:
                            self.raise_fault(Fault.ON_TIME_RIGHT if s else Fault.ON_TIME_LEFT,
                                             now_us)
                            break
        else:
            self.all_off(now_us)
        every = 20_000 if self.state == RUNNING else 500_000
        if now_us - self.last_tel_us >= every:
            leds = int(self.led[0]) | (int(self.led[1]) << 1)
            self.send(Msg.TELEMETRY, 0, struct.pack(
                "<IHIHHBH", now_us & 0xFFFFFFFF, self.cycle, phase_ms, self.duty[0],
                self.duty[1], leds, self.faults))
            self.last_tel_us = now_us
