"""The simulated board: the firmware's behaviour in Python.

`SimBoardCore` mirrors firmware/core/board.cpp command for command (the same driver test suite
runs against both, and against the firmware-in-the-loop build of the C++ core): the board-timed
gait, the compile-time ceilings the host can only tighten, the heat budget, latched faults,
retried commands answered without being redone, numbered telemetry and LED edges. Board time
is a Python int (the firmware's 64-bit µs); the wire carries its low 32 bits. The coils'
response to the duty (board/coils.py: a thermal wire with hysteresis by default, or the
model's first-order lag) is `protocol_sim`'s, which ticks them each board millisecond.
"""

from __future__ import annotations

import struct
from dataclasses import asdict, dataclass, field

from ..model.command import gait_duty
from .protocol import (
    ALLOW_HOTTER,
    PROTOCOL_VERSION,
    AckError,
    Fault,
    FrameDecoder,
    GaitCommand,
    Msg,
    Packet,
    ResetCause,
    check_next_gait,
    encode,
    firmware_source_hash,
    hotter_than_defaults,
)

FW_VERSION = (0, 3)
CAPABILITIES = 0x03FF

# the firmware's compile-time ceilings (firmware/core/board.h)
CEIL_DUTY_PERMILLE = 900
CEIL_ON_MS = 8000
FLOOR_COOL_MS = 1000
HEARTBEAT_MS_RANGE = (10, 240)
CEIL_HEAT_PERMILLE = 600
HEAT_WINDOW_MS = 20000
HEAT_BUCKET_MS = 250
HEAT_BUCKETS = HEAT_WINDOW_MS // HEAT_BUCKET_MS
MAX_CYCLES = 10000


@dataclass
class Limits:
    duty_cap_permille: int = 800
    max_on_ms: int = 6000
    min_cool_ms: int = 2000
    heartbeat_ms: int = 200
    heat_permille: int = 500

    def valid(self) -> bool:
        """No looser than the ceilings (the board answers BAD_VALUE otherwise)."""
        return (self.duty_cap_permille <= CEIL_DUTY_PERMILLE
                and 100 <= self.max_on_ms <= CEIL_ON_MS
                and FLOOR_COOL_MS <= self.min_cool_ms <= 600_000
                and HEARTBEAT_MS_RANGE[0] <= self.heartbeat_ms <= HEARTBEAT_MS_RANGE[1]
                and self.heat_permille <= CEIL_HEAT_PERMILLE)

    def hotter(self) -> bool:
        """Looser than the defaults in any limit (SET_LIMITS then needs ALLOW_HOTTER)."""
        return bool(hotter_than_defaults(asdict(self)))


IDLE, RUNNING, FAULTED = 0, 1, 2
ANSWERED_BY_ACK = {m for m in Msg if m < 0x80} - {Msg.HELLO, Msg.STATUS}
#: commands that change nothing: a retry of one is harmless, and it leaves the retry cache
IDEMPOTENT = {int(Msg.HEARTBEAT), int(Msg.STATUS), int(Msg.HELLO)}
#: always done, whatever their sequence number
ALWAYS_DONE = {int(Msg.STOP), int(Msg.ESTOP)}


@dataclass
class SimBoardCore:
    """Command handling, board-timed gait and safety supervisor (as the firmware)."""

    board_id: int = 0x53494D  # "SIM"
    out: bytearray = field(default_factory=bytearray)
    protocol: int = PROTOCOL_VERSION
    capabilities: int = CAPABILITIES
    #: the simulated board mirrors this checkout's firmware: its sources' build hash
    build_hash: int = field(default_factory=lambda: firmware_source_hash() or 0)

    def __post_init__(self) -> None:
        self.reader = FrameDecoder()
        self.tx_dropped = 0
        self.hotter_count = 0  # SET_LIMITS accepted hotter than the defaults, since boot
        # what begin() reads of the state before a reset
        self.duty, self.state, self.limits = [0, 0], IDLE, Limits()
        self.off_since, self.ever_on, self.cool_until = [0, 0], [False, False], [0, 0]
        self.heat = [[0] * HEAT_BUCKETS, [0] * HEAT_BUCKETS]
        self.heat_sum, self.heat_bucket, self.last_tick_us = [0, 0], 0, 0
        self.begin(0)
        # a simulated board was powered long before anyone connected: its coils are cold
        self.cool_until = [0, 0]

    def begin(self, now_us: int, cause: ResetCause = ResetCause.POWER_ON,
              ram_intact: bool = True) -> None:
        """Boot as the firmware: after a warm reset (any cause but power-on) with its
        retained RAM intact the heat window and the cool-downs go on (the time the reset took
        counted as none), and a reset while a gait ran is the RESET_IN_RUN fault; otherwise
        the heat starts at zero and both coils owe the default cool-down."""
        warm = cause != ResetCause.POWER_ON and ram_intact
        owed = [self._cool_owed_us(s, self.last_tick_us, self.limits) for s in (0, 1)]
        was_running = self.state == RUNNING
        self.gait, self.limits = GaitCommand(), Limits()
        self.state = IDLE
        self.reset_cause, self.restored = ResetCause(cause), warm
        self.faults = int(Fault.RESET) | (int(Fault.WATCHDOG) if cause == ResetCause.WATCHDOG
                                          else 0)
        if warm and was_running:
            self.faults |= int(Fault.RESET_IN_RUN)
        self.duty, self.led = [0, 0], [False, False]
        self.on_since, self.off_since, self.ever_on = [0, 0], [0, 0], [False, False]
        self.start_us = self.last_host_us = now_us
        self.last_tel_us = self.last_tick_us = now_us
        self.cycles_total = self.cycle = 0
        new_bucket = now_us // (HEAT_BUCKET_MS * 1000)
        if warm:  # the ring rotated onto the new clock's bucket
            shift = (new_bucket - self.heat_bucket) % HEAT_BUCKETS
            self.heat = [h[-shift:] + h[:-shift] if shift else h for h in self.heat]
        else:
            self.heat = [[0] * HEAT_BUCKETS, [0] * HEAT_BUCKETS]
            self.heat_sum = [0, 0]
            owed = [Limits().min_cool_ms * 1000] * 2
        self.heat_bucket = new_bucket
        self.cool_until = [now_us + o for o in owed]
        #: (type, seq, payload) of the last state-changing command and its ACK's error: the
        #: same again with a non-zero seq is a retry (STOP and ESTOP excepted: always done)
        self.last_cmd: tuple[int, int, bytes, int] | None = None
        self._current: Packet | None = None
        self.tel_count = self.edge_count = 0
        self.tx_dropped = self.hotter_count = 0
        #: the gait of the next cycle (SET_NEXT_GAIT while running), swapped in at the boundary
        self.next_gait: GaitCommand | None = None
        self.gait_swaps = 0
        self.cycle_start_us = now_us

    def _cool_owed_us(self, side: int, now_us: int, lim: Limits) -> int:
        """The cool-down this coil would owe if the board reset at now_us."""
        cool = lim.min_cool_ms * 1000
        owed = 0
        if self.duty[side] > 0:
            owed = cool
        elif self.ever_on[side] and now_us - self.off_since[side] < cool:
            owed = cool - (now_us - self.off_since[side])
        owed = max(owed, self.cool_until[side] - now_us)
        return -(-owed // 1000) * 1000  # whole ms, rounded up (the firmware keeps ms)

    @property
    def rx_errors(self) -> int:
        return self.reader.errors

    def heat_permille(self, side: int) -> int:
        return self.heat_sum[side] // (HEAT_WINDOW_MS * 1000)

    # -- bytes in and out ------------------------------------------------------------------
    def on_bytes(self, data: bytes, now_us: int) -> None:
        for p in self.reader.feed(data):
            self.handle(p, now_us)

    def send(self, msg: Msg, seq: int, payload: bytes = b"") -> None:
        self.out += encode(Packet(int(msg), seq, payload))

    def ack(self, p: Packet, err: AckError) -> None:
        if p.type not in IDEMPOTENT:
            self.last_cmd = (p.type, p.seq, p.payload, int(err))
        self.send(Msg.ACK, p.seq, bytes([p.type, int(err)]))

    def is_retry(self, p: Packet) -> bool:
        return (p.seq != 0 and p.type not in IDEMPOTENT | ALWAYS_DONE
                and self.last_cmd is not None
                and self.last_cmd[:3] == (p.type, p.seq, p.payload))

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
            self.send(Msg.LED_EDGE, 0, struct.pack("<IBBH", now_us & 0xFFFFFFFF, side, int(on),
                                                   self.edge_count & 0xFFFF))
            self.edge_count += 1

    def all_off(self, now_us: int) -> None:
        self.set_output(0, 0, now_us)
        self.set_output(1, 0, now_us)

    def raise_fault(self, flag: Fault, now_us: int) -> None:
        self.all_off(now_us)
        self.next_gait = None
        self.faults |= int(flag)
        self.state = FAULTED

    # -- commands ----------------------------------------------------------------------------
    def handle(self, p: Packet, now_us: int) -> None:  # noqa: C901 - a dispatch table
        self.last_host_us = now_us
        n = len(p.payload)
        t = p.type
        if self.is_retry(p):  # the command just done again: answered, not redone
            assert self.last_cmd is not None
            return self.send(Msg.ACK, p.seq, bytes([p.type, self.last_cmd[3]]))
        if t == Msg.HELLO:
            if n:
                return self.ack(p, AckError.BAD_LENGTH)
            self.last_cmd = None  # a new session
            return self.send(Msg.HELLO_ACK, p.seq, struct.pack(
                "<BBBIHHIIIHI", self.protocol, *FW_VERSION, self.board_id, self.capabilities,
                CEIL_DUTY_PERMILLE, CEIL_ON_MS, FLOOR_COOL_MS, HEAT_WINDOW_MS,
                CEIL_HEAT_PERMILLE, self.build_hash))
        if t == Msg.SET_GAIT:
            if n != 40:
                return self.ack(p, AckError.BAD_LENGTH)
            if self.state == RUNNING:
                return self.ack(p, AckError.BUSY)
            g = GaitCommand.from_values(struct.unpack("<I" + "IIIIH" * 2, p.payload))
            if not g.valid():
                return self.ack(p, AckError.BAD_VALUE)
            self.gait, self.next_gait = g, None
            return self.ack(p, AckError.OK)
        if t == Msg.SET_NEXT_GAIT:
            # while running: the next cycle's gait (the last before the boundary wins),
            # checked against the limits now; when idle: the gait, as SET_GAIT
            if n != 40:
                return self.ack(p, AckError.BAD_LENGTH)
            g = GaitCommand.from_values(struct.unpack("<I" + "IIIIH" * 2, p.payload))
            if not g.valid():
                return self.ack(p, AckError.BAD_VALUE)
            why = check_next_gait(g, self.limits.duty_cap_permille, self.limits.max_on_ms,
                                  self.limits.heat_permille)
            if why != AckError.OK:
                return self.ack(p, why)
            if self.state == RUNNING:
                self.next_gait = g
            else:
                self.gait, self.next_gait = g, None
            return self.ack(p, AckError.OK)
        if t == Msg.START:
            if n != 2:
                return self.ack(p, AckError.BAD_LENGTH)
            (cycles,) = struct.unpack("<H", p.payload)
            if not 1 <= cycles <= MAX_CYCLES:
                return self.ack(p, AckError.BAD_VALUE)
            if self.state == RUNNING:
                return self.ack(p, AckError.BUSY)
            if self.faults:
                return self.ack(p, AckError.FAULT_ACTIVE)
            self.cycles_total, self.cycle, self.start_us = cycles, 0, now_us
            self.cycle_start_us = now_us
            self.next_gait = None  # a next-cycle gait belongs to the run it was sent into
            self.state = RUNNING
            return self.ack(p, AckError.OK)
        if t == Msg.STOP:
            if n:
                return self.ack(p, AckError.BAD_LENGTH)
            self.all_off(now_us)
            self.next_gait = None
            if self.state == RUNNING:
                self.state = IDLE
            return self.ack(p, AckError.OK)
        if t == Msg.STATUS:
            if n:
                return self.ack(p, AckError.BAD_LENGTH)
            return self.send(Msg.STATUS_REPLY, p.seq, struct.pack(
                "<BHHIHHHHBBHH", self.state, self.faults, self.cycle, now_us & 0xFFFFFFFF,
                min(self.rx_errors, 0xFFFF), self.tel_count & 0xFFFF,
                self.edge_count & 0xFFFF, min(self.tx_dropped, 0xFFFF), int(self.reset_cause),
                int(self.restored) | (2 if self.limits.hotter() else 0)
                | (4 if self.next_gait is not None else 0),
                min(self.hotter_count, 0xFFFF), self.gait_swaps & 0xFFFF))
        if t == Msg.SET_LIMITS:
            if n != 15:
                return self.ack(p, AckError.BAD_LENGTH)
            if self.state == RUNNING:
                return self.ack(p, AckError.BUSY)
            *values, flags = struct.unpack("<HIIHHB", p.payload)
            lim = Limits(*values)
            if not lim.valid() or flags & ~ALLOW_HOTTER:
                return self.ack(p, AckError.BAD_VALUE)
            if lim.hotter() and not flags & ALLOW_HOTTER:
                return self.ack(p, AckError.NOT_CONFIRMED)
            self.hotter_count += lim.hotter()
            self.limits = lim
            return self.ack(p, AckError.OK)
        if t == Msg.HEARTBEAT:
            return self.ack(p, AckError.BAD_LENGTH if n else AckError.OK)
        if t == Msg.ESTOP:
            self.raise_fault(Fault.ESTOP, now_us)
            return self.ack(p, AckError.OK)
        if t == Msg.CLEAR_FAULTS:
            # no payload: every fault but a reset in a run; a u16 mask: the faults it names
            if n not in (0, 2):
                return self.ack(p, AckError.BAD_LENGTH)
            mask = struct.unpack("<H", p.payload)[0] if n else 0xFFFF & ~Fault.RESET_IN_RUN
            self.faults &= ~mask & 0xFFFF
            if self.state == FAULTED and not self.faults:
                self.state = IDLE
            return self.ack(p, AckError.OK)
        return self.ack(p, AckError.UNKNOWN_TYPE)

    # -- the 1 kHz tick ----------------------------------------------------------------------
    def _integrate_heat(self, now_us: int) -> None:
        bucket_us = HEAT_BUCKET_MS * 1000
        t = self.last_tick_us
        while t < now_us:
            idx = t // bucket_us
            if idx != self.heat_bucket:
                for k in range(1, min(idx - self.heat_bucket, HEAT_BUCKETS) + 1):
                    b = (self.heat_bucket + k) % HEAT_BUCKETS
                    for s in (0, 1):
                        self.heat_sum[s] -= self.heat[s][b]
                        self.heat[s][b] = 0
                self.heat_bucket = idx
            end = min((idx + 1) * bucket_us, now_us)
            b = idx % HEAT_BUCKETS
            for s in (0, 1):
                e = self.duty[s] * (end - t)
                self.heat[s][b] += e
                self.heat_sum[s] += e
            t = end
        self.last_tick_us = max(self.last_tick_us, now_us)

    def tick(self, now_us: int) -> None:
        self._integrate_heat(now_us)
        lim = self.limits
        budget = lim.heat_permille * HEAT_WINDOW_MS * 1000
        for s, flag in ((0, Fault.HEAT_LEFT), (1, Fault.HEAT_RIGHT)):
            if self.heat_sum[s] > budget:
                self.raise_fault(flag, now_us)
        phase_ms = 0
        if self.state == RUNNING:
            if now_us - self.last_host_us > lim.heartbeat_ms * 1000:
                self.raise_fault(Fault.HEARTBEAT, now_us)
            else:
                # each cycle begins one period (of the gait it ran) after the last; a
                # next-cycle gait takes over at the boundary
                while (self.cycle < self.cycles_total and
                       max(now_us - self.cycle_start_us, 0) // 1000 >= self.gait.period_ms):
                    self.cycle_start_us += self.gait.period_ms * 1000
                    self.cycle += 1
                    if self.next_gait is not None:
                        self.gait, self.next_gait = self.next_gait, None
                        self.gait_swaps += 1
                if self.cycle >= self.cycles_total:
                    self.all_off(now_us)
                    self.state, self.cycle = IDLE, self.cycles_total
                    self.next_gait = None
                else:
                    phase_ms = max(now_us - self.cycle_start_us, 0) // 1000
                    for s in (0, 1):
                        want = min(gait_duty(self.gait, phase_ms, s), lim.duty_cap_permille)
                        cooling = self.duty[s] == 0 and (
                            (self.ever_on[s]
                             and now_us - self.off_since[s] < lim.min_cool_ms * 1000)
                            or now_us < self.cool_until[s])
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
                "<IHIHHBHHHH", now_us & 0xFFFFFFFF, self.cycle, phase_ms, self.duty[0],
                self.duty[1], leds, self.faults, self.heat_permille(0), self.heat_permille(1),
                self.tel_count & 0xFFFF))
            self.tel_count += 1
            self.last_tel_us = now_us
