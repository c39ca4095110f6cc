"""pyserial URL handler for `sim://`: the simulated board behind the ordinary serial API.

    sim://?seed=1&latency_ms=2&drop=0.001&garbage=0.001&reset_at_s=3&unplug_at_s=5&speed=1

Registered explicitly by `inchworm_lab.board.driver.register_sim()` (pyserial looks up
`protocol_<scheme>` in `serial.protocol_handler_packages`). Board time runs from the host's
monotonic clock, times `speed`; the board is advanced in 1 ms ticks whenever the port is used.

* latency_ms: delay before the board's bytes become readable
* drop: probability that a byte sent to the board is lost (frames then fail their CRC)
* garbage: probability per board frame that a random garbage burst precedes it
* reset_at_s: the board resets (a brown-out, its RAM kept: the heat history survives, and
  a reset in a run is the reset_in_run fault) at this board time
* unplug_at_s: from this board time on the port raises SerialException, as when unplugged
* lose: probability that a frame from the board (telemetry, LED edge, reply) is lost whole;
  `lost_frames` counts them by message type, for checking what the host counted
* protocol, caps, build: what HELLO_ACK claims (an incompatible board, or one flashed from
  other sources, for the handshake's checks)
* fault=NAME[,NAME...]: faults latched when the port opens (estop, heat_left, watchdog, ...:
  docs/protocol.md's fault flags), as an earlier session would have left them
* clock=virtual: board time does not follow the host clock but moves only when the simulated
  rig calls `advance_to_us` (a run faster than real time; the rig feeds the watchdog)
* coil=thermal|lag and the coils' parameters (gain_left, gain_right, supply_v, ...; see
  board/coils.py): what the duty does to each side's actuation A. The default is a thermal
  wire with hysteresis and a dead zone, which is not the model's first-order lag; `coil=lag`
  is that lag. A board on the host clock keeps the coils it was first opened with (they stay
  warm between connections); opening it again with other coil options is an error.
"""

from __future__ import annotations

import random
import threading
import time
import urllib.parse
from collections import deque
from typing import Any

from serial.serialutil import PortNotOpenError, SerialBase, SerialException

from .coils import CoilOptionError, CoilSpec
from .protocol import Fault, ResetCause, decode_frame
from .sim import FAULTED, SimBoardCore

#: simulated boards open with exclusive=True, by name (sim://NAME?...; "" for sim://)
_OPEN: set[str] = set()
_OPEN_LOCK = threading.Lock()


class _Device:
    """One simulated board: it stays powered between connections (as a XIAO does when its
    port is closed and opened again), so latched faults survive a reconnect."""

    def __init__(self, coils: CoilSpec) -> None:
        self.board = SimBoardCore()
        #: what the coils are (the options they were made from) and the coils themselves
        self.coil_spec = coils
        self.sma = coils.coils()
        #: the coils' actuation at every 1 ms tick: (board µs, A_L, A_R), for a twin physics
        self.actuation_history: deque[tuple[int, float, float]] = deque(maxlen=20_000)
        self.t0 = time.monotonic()
        self.tick_us = 0


#: host-clock boards by name (a virtual-clock board belongs to its simulated rig alone)
_DEVICES: dict[str, _Device] = {}


def _fault_flags(url: str, text: str) -> int:
    """fault=estop,heat_left -> the fault flags they name."""
    flags = 0
    for name in filter(None, (n.strip().lower() for n in text.split(","))):
        try:
            flags |= int(Fault[name.upper()])
        except KeyError:
            raise SerialException(f"{url}: unknown fault {name!r}; known: "
                                  f"{', '.join(f.name.lower() for f in Fault)}") from None
    return flags


class Serial(SerialBase):
    """A serial port whose other end is a SimBoardCore."""

    def open(self) -> None:
        if self._port is None:
            raise SerialException("Port must be configured before it can be used.")
        if self.is_open:  # type: ignore[has-type]  # set by SerialBase.__init__
            raise SerialException("Port is already open.")
        opts = self.from_url(self._port)
        self._name = urllib.parse.urlsplit(self._port).netloc
        if self._exclusive:
            with _OPEN_LOCK:
                if self._name in _OPEN:
                    raise SerialException(f"{self._port}: the simulated board is busy (another "
                                          "session has it open exclusively)")
                _OPEN.add(self._name)
        self._held = bool(self._exclusive)
        self._rng = random.Random(opts["seed"])
        self._opts = opts
        self._lock = threading.RLock()
        self._readable = threading.Condition(self._lock)  # notified when bytes arrive
        coils = opts["coils"]
        if opts["clock"] == "virtual":
            self.dev = _Device(coils)
        else:
            with _OPEN_LOCK:
                self.dev = _DEVICES.setdefault(self._name, _Device(coils))
            if self.dev.coil_spec != coils:
                if self._held:
                    with _OPEN_LOCK:
                        _OPEN.discard(self._name)
                    self._held = False
                were = self.dev.coil_spec.options() or "the defaults"
                raise SerialException(
                    f"{self._port}: this simulated board's coils are {were} (it stays powered "
                    "between connections); open it with the same coil options or give it "
                    "another name (sim://NAME?...)")
        self.board, self.sma = self.dev.board, self.dev.sma
        if opts["protocol"] is not None:
            self.board.protocol = opts["protocol"]
        if opts["caps"] is not None:
            self.board.capabilities = opts["caps"]
        if opts["build"] is not None:
            self.board.build_hash = opts["build"]
        if opts["fault"]:  # latched before this session, the outputs off
            self.board.all_off(self.board.last_tick_us)
            self.board.faults |= opts["fault"]
            self.board.state = FAULTED
        self.lost_frames: dict[int, int] = {}
        self.actuation_history = self.dev.actuation_history
        self._virtual_us = 0
        self._pending: deque[tuple[float, bytes, int]] = deque()
        self._rx = bytearray()
        #: for each run of bytes in _rx: [how many, the board µs the board made them at]
        self._rx_made: deque[list[int]] = deque()
        #: the board µs at which the newest byte the last read returned was made: where the
        #: bytes arrive on the virtual clock (the driver stamps by it, not by when its reader
        #: thread got round to them, which a loaded host delays)
        self.made_at_us: int | None = None
        self._reset_done = False
        self.is_open = True
        # the device idled while nobody was connected: one late tick catches it up (what it
        # sent meanwhile went nowhere, as on a USB port without a reader)
        self._opened_us = self.board_time_us()
        if self.dev.tick_us + 1000 < self._opened_us:
            self.dev.tick_us = self._opened_us - self._opened_us % 1000
            self.board.tick(self.dev.tick_us)
            self.board.out.clear()

    def from_url(self, url: str) -> dict:
        parts = urllib.parse.urlsplit(url)
        if parts.scheme != "sim":
            raise SerialException(f"expected a sim:// URL, got {url!r}")
        opts: dict[str, Any] = {
            "seed": 0, "latency_ms": 0.0, "drop": 0.0, "garbage": 0.0, "lose": 0.0,
            "reset_at_s": None, "unplug_at_s": None, "speed": 1.0, "clock": "host",
            "protocol": None, "caps": None, "build": None, "fault": 0}
        coil_keys = CoilSpec.keys()
        coil_opts: dict[str, str] = {}
        for key, values in urllib.parse.parse_qs(parts.query, strict_parsing=False).items():
            if key in coil_keys:
                coil_opts[key] = values[-1]
                continue
            if key not in opts:
                raise SerialException(f"{url}: unknown option {key!r}; known: "
                                      f"{sorted([*opts, *coil_keys])}")
            if key == "fault":
                opts[key] = _fault_flags(url, values[-1])
                continue
            if key == "clock":
                if values[-1] not in ("host", "virtual"):
                    raise SerialException(f"{url}: clock must be host or virtual")
                opts[key] = values[-1]
                continue
            try:
                v: float = int(values[-1], 0) if key in ("seed", "protocol", "caps", "build") else \
                    float(values[-1])
            except ValueError:
                raise SerialException(
                    f"{url}: option {key}={values[-1]!r} is not a number") from None
            opts[key] = v
            if key in ("drop", "garbage", "lose") and not 0.0 <= v <= 1.0:
                why = "a probability in [0, 1]"
            elif key in ("latency_ms", "reset_at_s", "unplug_at_s") and not 0.0 <= v < 1e9:
                why = "a finite time >= 0"
            elif key == "speed" and not 0.0 < v <= 1000.0:
                why = "in (0, 1000]"
            elif key in ("protocol", "caps", "build") and not 0 <= v <= {
                    "protocol": 255, "caps": 0xFFFF, "build": 0xFFFFFFFF}[key]:
                why = "in range"
            else:
                continue
            raise SerialException(f"{url}: option {key}={values[-1]} must be {why}")
        try:
            opts["coils"] = CoilSpec.from_options(coil_opts, f"{url}: ")
        except CoilOptionError as exc:
            raise SerialException(str(exc)) from None
        return opts

    def _reconfigure_port(self) -> None:
        pass

    def close(self) -> None:
        if self.is_open and getattr(self, "_held", False):
            with _OPEN_LOCK:
                _OPEN.discard(self._name)
            self._held = False
        self.is_open = False

    # -- time -------------------------------------------------------------------------------
    @property
    def virtual(self) -> bool:
        return self._opts["clock"] == "virtual"

    def board_time_us(self) -> int:
        if self.virtual:
            return self._virtual_us
        return int((time.monotonic() - self.dev.t0) * 1e6 * self._opts["speed"])

    def advance_to_us(self, t_us: int) -> None:
        """Move a virtual clock forward to board time `t_us` (ticking the board through it)."""
        if not self.virtual:
            raise SerialException(f"{self._port}: advance_to_us needs clock=virtual")
        with self._lock:
            self._virtual_us = max(self._virtual_us, int(t_us))
            self._advance()

    def _advance(self) -> None:
        if not self.is_open:
            raise PortNotOpenError()
        now = self.board_time_us()
        since_open = now - (0 if self.virtual else self._opened_us)  # fault times: from open
        unplug = self._opts["unplug_at_s"]
        if unplug is not None and since_open >= unplug * 1e6:
            raise SerialException(f"{self._port}: device disconnected (simulated unplug)")
        reset = self._opts["reset_at_s"]
        dev = self.dev
        while dev.tick_us + 1000 <= now:
            dev.tick_us += 1000
            if reset is not None and not self._reset_done and \
                    dev.tick_us - (now - since_open) >= reset * 1e6:
                self._reset_done = True
                self.board.begin(dev.tick_us, ResetCause.BROWN_OUT)
            self.board.tick(dev.tick_us)
            for side in (0, 1):
                self.sma[side].step(self.board.duty[side] / 1000.0, 1e-3 / self._opts["speed"])
            self.actuation_history.append((dev.tick_us, self.sma[0].a, self.sma[1].a))
            self._flush_board()
        ready = time.monotonic()
        if self._pending and self._pending[0][0] <= ready:
            while self._pending and self._pending[0][0] <= ready:
                _, data, made = self._pending.popleft()
                self._rx += data
                self._rx_made.append([len(data), made])
            self._readable.notify_all()

    def _flush_board(self) -> None:
        if not self.board.out:
            return
        data = bytes(self.board.out)
        self.board.out.clear()
        if self._opts["lose"]:
            kept = []
            for frame in data.split(b"\x00")[:-1]:
                if self._rng.random() < self._opts["lose"]:
                    kind = decode_frame(frame).type
                    self.lost_frames[kind] = self.lost_frames.get(kind, 0) + 1
                else:
                    kept.append(frame + b"\x00")
            data = b"".join(kept)
            if not data:
                return
        if self._opts["garbage"] and self._rng.random() < self._opts["garbage"]:
            data = self._rng.randbytes(self._rng.randrange(1, 12)) + b"\x00" + data
        self._pending.append((time.monotonic() + self._opts["latency_ms"] / 1000.0, data,
                              self.dev.tick_us))

    @property
    def coil_spec(self) -> CoilSpec:
        """What this board's coils are (the options they were made from)."""
        return self.dev.coil_spec

    def set_coils(self, coils: list) -> None:
        """Replace both coils (the simulated rig gives a lag coil its robot's calibration)."""
        with self._lock:
            self.dev.sma[:] = coils
            self.sma = self.dev.sma

    def actuation_since(self, t_us: int | None) -> list[tuple[int, float, float]]:
        """The coils' actuation (board µs, A_L, A_R) at every tick after `t_us` (all kept
        ticks when None), oldest first."""
        with self._lock:
            out = []
            for rec in reversed(self.actuation_history):
                if t_us is not None and rec[0] <= t_us:
                    break
                out.append(rec)
        out.reverse()
        return out

    def actuation(self) -> tuple[float, float]:
        """The coils' actuation A (the simulated scene shows this shape)."""
        with self._lock:
            self._advance()
            return self.sma[0].a, self.sma[1].a

    # -- the serial API ----------------------------------------------------------------------
    @property
    def in_waiting(self) -> int:
        with self._lock:
            self._advance()
            return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        deadline = None if self._timeout is None else time.monotonic() + self._timeout
        out = bytearray()
        with self._lock:
            while True:
                self._advance()
                # at most to the end of one run of bytes the board made at one time, so that
                # each read's bytes have one arrival time (`made_at_us`)
                take = min(size - len(out), len(self._rx),
                           self._rx_made[0][0] if self._rx_made else len(self._rx))
                out += self._rx[:take]
                del self._rx[:take]
                if take and self._rx_made:
                    run = self._rx_made[0]
                    run[0] -= take
                    self.made_at_us = run[1]
                    if run[0] == 0:
                        self._rx_made.popleft()
                        if out:
                            return bytes(out)
                left = None if deadline is None else deadline - time.monotonic()
                if len(out) >= size or (left is not None and left <= 0):
                    return bytes(out)
                # wake for new bytes; on the host clock also to tick the board (1 ms)
                wait = 0.001 if not self.virtual or self._pending else 0.05
                self._readable.wait(wait if left is None else min(wait, left))

    def write(self, data: bytes) -> int:
        with self._lock:
            self._advance()
            drop = self._opts["drop"]
            if drop:
                data = bytes(b for b in data if self._rng.random() >= drop)
            # stamped with the last tick's time, as the firmware-in-the-loop does
            self.board.on_bytes(bytes(data), self.dev.tick_us if not self.virtual
                                else self.board_time_us())
            self._flush_board()
            self._advance()  # replies without latency become readable at once
        return len(data)

    def reset_input_buffer(self) -> None:
        with self._lock:
            self._rx.clear()
            self._rx_made.clear()
            self._pending.clear()

    def reset_output_buffer(self) -> None:
        pass

    @property
    def cts(self) -> bool:
        return True

    @property
    def dsr(self) -> bool:
        return True

    @property
    def ri(self) -> bool:
        return False

    @property
    def cd(self) -> bool:
        return True

    def _update_rts_state(self) -> None:
        pass

    def _update_dtr_state(self) -> None:
        pass

    def _update_break_state(self) -> None:
        pass
