"""Host driver for the inchworm board over any pyserial URL (/dev/ttyACM0, COM5, sim://...).

    with Board.open("sim://") as board:        # handshake; coils off again on any exit
        board.set_gait(GaitCommand(...)); board.start(3)
        board.wait_idle()

A reader thread decodes every frame, stamps it with host monotonic ns beside the board's µs
and fits the clock offset and drift; a heartbeat thread keeps the board's watchdog fed. Every
error names the port.
"""

from __future__ import annotations

import logging
import struct
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import serial

from ..clocks import ClockSync
from ..errors import InchwormError
from ..events import LedEdge, Telemetry  # what arrives: stamped t_ns (host), board_us
from ..progress import SILENT, Progress, Task
from .protocol import (
    ALLOW_HOTTER,
    DEFAULT_LIMITS,
    HOST_LEAD,
    PROTOCOL_VERSION,
    REQUIRED_CAPABILITIES,
    AckError,
    Capability,
    Fault,
    FrameDecoder,
    GaitCommand,
    Msg,
    Packet,
    describe_faults,
    encode,
    firmware_source_hash,
    hotter_than_defaults,
    make,
    reset_cause_name,
)

__all__ = ["Board", "BoardError", "GaitCommand", "GaitRun", "IncompatibleBoardError",
           "register_sim"]

#: the most cycles one START may ask for (docs/protocol.md)
MAX_CYCLES = 10000
#: the link's settings (README.md "The board link's margin" has the measurements)
DEFAULT_TIMEOUT_S = 2.0
DEFAULT_HEARTBEAT_S = 0.02
DEFAULT_ATTEMPTS = 40
#: the reply each command gets when it is not an ACK
REPLY_TYPE = {Msg.HELLO: Msg.HELLO_ACK, Msg.STATUS: Msg.STATUS_REPLY}

log = logging.getLogger(__name__)


def register_sim() -> None:
    """Make `sim://` URLs open the simulated board (explicit, not an import side effect)."""
    if "inchworm_lab.board" not in serial.protocol_handler_packages:
        serial.protocol_handler_packages.append("inchworm_lab.board")


class BoardError(InchwormError, RuntimeError):
    """Something went wrong talking to the board; the message names the port."""


class IncompatibleBoardError(BoardError):
    """A board that answered but speaks another protocol or lacks a capability this host
    needs (the fix is to flash this version's firmware)."""


class Board:
    """One connected board. Use `Board.open(url)` (a context manager)."""

    def __init__(self, port: serial.SerialBase, url: str, timeout_s: float, heartbeat_s: float,
                 clock_ns: Callable[[], int] = time.monotonic_ns):
        self.port, self.url, self.timeout_s = port, url, timeout_s
        self.clock_ns = clock_ns
        #: the session ns of a port's own µs, where the port says when its bytes arrived
        #: (`made_at_us`: the simulated board on a virtual clock); else bytes are stamped when
        #: the reader thread reads them
        self.port_clock_ns: Callable[[int], int] | None = None
        self.decoder = FrameDecoder()
        self.clock = ClockSync()
        self.telemetry: deque[Telemetry] = deque(maxlen=100_000)
        self.led_edges: deque[LedEdge] = deque(maxlen=100_000)
        self.info: dict = {}
        #: faults the board had latched when this session opened it
        self.faults_at_open: list[str] = []
        #: why the board last reset ('power-on', 'brown-out', 'watchdog', ...), at open
        self.reset_cause = ""
        #: the limits set in this session, and every change (host ns, limits, allow_hotter,
        #: what was hotter than the defaults): for the session's record
        self.limits: dict[str, int] = dict(DEFAULT_LIMITS)
        self.limits_log: list[dict] = []
        #: the gait the board holds (acknowledged in this session), so that run_gait sends
        #: it once, not before every run: a long frame is the likeliest lost on a bad link
        self._loaded_gait: GaitCommand | None = None
        self._loaded_resets = 0

        #: unsolicited messages lost in transit (from the board's sequence counters)
        self.lost = {"telemetry": 0, "led_edges": 0}
        self._last_count: dict[str, int] = {}
        self.received = {"telemetry": 0, "led_edges": 0}
        #: the board's own counts, unwrapped from its u16 counters, and this host's, at the
        #: first STATUS of the session: the baseline of the lost counts
        self._sent: dict[str, list[int]] = {}
        self._resets_seen = 0
        self.malformed = 0
        self.retries = 0
        self.attempts = DEFAULT_ATTEMPTS  # sends of a command (each a share of timeout_s)
        self.heat_permille = (0, 0)
        #: called from the reader thread with every Telemetry and LedEdge as it arrives
        self.listeners: list[Callable[[Telemetry | LedEdge], None]] = []
        self._replies: dict[int, tuple[Packet, dict[str, int]]] = {}
        self._cond = threading.Condition()
        self._seq = 0
        self._stop = threading.Event()
        self._failure: Exception | None = None
        self._write_lock = threading.Lock()
        self._reader = threading.Thread(target=self._read_loop, name=f"board-rx {url}",
                                        daemon=True)
        self._heartbeat_s = heartbeat_s
        self._beater = threading.Thread(target=self._beat_loop, name=f"board-hb {url}",
                                        daemon=True)

    # -- lifecycle ---------------------------------------------------------------------------
    @classmethod
    def open(cls, url: str, timeout_s: float = DEFAULT_TIMEOUT_S,
             heartbeat_s: float | None = DEFAULT_HEARTBEAT_S, clear_faults: bool = False,
             clock_ns: Callable[[], int] = time.monotonic_ns,
             attempts: int = DEFAULT_ATTEMPTS) -> Board:
        """Open the port and handshake (the XIAO does not reset on open, so HELLO is retried
        until it answers or `timeout_s` passes). `heartbeat_s=None` sends no heartbeats (the
        caller feeds the board's watchdog with `heartbeat()`); `clock_ns` stamps what
        arrives (host monotonic ns, or a simulated rig's virtual clock).

        The port is opened exclusively: a second session cannot share it. Faults the board
        latched before (an emergency stop, an on-time, heat or watchdog fault of an earlier
        session) are reported in `faults_at_open` and left latched unless `clear_faults`
        (logged); a bare power-up reset flag is cleared (and logged). A reset during a run
        (`reset_in_run`) is never cleared here, whatever `clear_faults` says: the host
        acknowledges it with `clear_faults(acknowledge_reset=True)`."""
        register_sim()
        try:
            port = serial.serial_for_url(url, timeout=0.01, write_timeout=timeout_s,
                                         exclusive=True)
        except (serial.SerialException, ValueError, OSError) as exc:
            why = str(exc)
            if "lock" in why.lower() or "busy" in why.lower():
                why += " (another session has this board open)"
            raise BoardError(f"{url}: cannot open the port: {why}") from None
        board = cls(port, url, timeout_s, heartbeat_s or 0.0, clock_ns)
        board.attempts = attempts
        board._reader.start()
        try:
            board._handshake()
            board.command(Msg.STOP)  # outputs off, whatever the last session left behind
            board._faults_at_open(clear_faults)
            if board.status()["state"] != "running":
                board.set_limits()  # the board's defaults: a known, safe state
        except BaseException:
            board.close()
            raise
        if heartbeat_s:
            board._beater.start()
        return board

    def __enter__(self) -> Board:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Leave the coils off: STOP (and if that fails the board's own heartbeat timeout
        turns them off within 250 ms), then stop the threads and close the port."""
        if self._failure is None and self.port.is_open:
            try:
                self.command(Msg.STOP, timeout_s=0.5)
            except BoardError as exc:
                log.warning("%s: STOP on close failed (%s); the board's heartbeat timeout "
                            "will switch the coils off", self.url, exc)
        self._stop.set()
        for t in (self._beater, self._reader):
            if t.is_alive():
                t.join(timeout=1.0)
        try:
            self.port.close()
        except serial.SerialException:
            pass

    # -- threads -----------------------------------------------------------------------------
    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = self.port.read(1)  # blocks up to the port timeout for the first byte
                if data:
                    data += self.port.read(self.port.in_waiting)
            except (serial.SerialException, OSError, TypeError) as exc:
                self._fail(BoardError(f"{self.url}: connection lost while reading: {exc}"))
                return
            if not data:
                continue
            made = getattr(self.port, "made_at_us", None)
            now = (self.port_clock_ns(made) if self.port_clock_ns is not None and made is not None
                   else self.clock_ns())
            for p in self.decoder.feed(data):
                self._dispatch(p, now)

    @property
    def failure(self) -> Exception | None:
        """The error that ended the connection (None while it is alive)."""
        return self._failure

    def _faults_at_open(self, clear: bool) -> None:
        st = self.status()
        flags = st["fault_flags"]
        self.faults_at_open = describe_faults(flags)
        if not flags:
            return
        self.reset_cause = st["reset_cause"]
        if flags == Fault.RESET or clear:
            log.info("%s: clearing the board's faults at open: %s (last reset: %s)", self.url,
                     ", ".join(self.faults_at_open), st["reset_cause"])
            self.clear_faults()
            if not flags & Fault.RESET_IN_RUN:
                return
        log.warning("%s: the board has latched faults from before: %s (last reset: %s; left "
                    "latched; `inchworm-lab board clear-faults%s` clears them)", self.url,
                    ", ".join(self.faults_at_open), st["reset_cause"],
                    " --acknowledge-reset" if flags & Fault.RESET_IN_RUN else "")

    def heartbeat(self) -> None:
        """Feed the board's watchdog without waiting for the reply."""
        self._send(make(Msg.HEARTBEAT, 0))

    def _beat_loop(self) -> None:
        while not self._stop.wait(self._heartbeat_s):
            try:
                self._send(make(Msg.HEARTBEAT, 0))
            except BoardError:
                return

    def _fail(self, exc: Exception) -> None:
        with self._cond:
            if self._failure is None:  # the first failure is the cause; keep it
                self._failure = exc
            self._cond.notify_all()

    def _count(self, kind: str, count: int) -> None:
        """Sequence counters of unsolicited messages: a gap is messages lost in transit."""
        last = self._last_count.get(kind)
        if last is not None:
            gap = (count - last - 1) & 0xFFFF
            if gap and gap < 0x8000:
                self.lost[kind] += gap
        self._last_count[kind] = count

    def _dispatch(self, p: Packet, now_ns: int) -> None:
        if p.type in (Msg.TELEMETRY, Msg.LED_EDGE):
            try:
                fields = p.fields()
            except struct.error:
                self.malformed += 1  # another protocol's layout: not ours to read
                return
            if p.type == Msg.TELEMETRY:
                t_us, cycle, phase, dl, dr, leds, faults, hl, hr, count = fields
                board_us = self.clock.unwrap(t_us)
                if self.clock.resets != self._resets_seen:  # the board restarted
                    self._resets_seen = self.clock.resets
                    self._last_count.clear()
                    self._sent.clear()
                self._count("telemetry", count)
                self.received["telemetry"] += 1
                self.clock.add(board_us, now_ns)
                self.heat_permille = (hl, hr)
                tel = Telemetry(now_ns, board_us, cycle, phase, dl, dr, leds, faults)
                self.telemetry.append(tel)
                self._notify(tel)
            else:
                t_us, led, level, count = fields
                self._count("led_edges", count)
                self.received["led_edges"] += 1
                edge = LedEdge(now_ns, self.clock.unwrap(t_us), led, level)
                self.led_edges.append(edge)
                self._notify(edge)
        elif p.seq != 0:
            with self._cond:
                # with what had arrived before it (the board sends in order): a STATUS
                # reply's counters are compared with exactly these
                self._replies[p.seq] = (p, dict(self.received))
                self._cond.notify_all()

    def _notify(self, item: Telemetry | LedEdge) -> None:
        for listener in self.listeners:
            try:
                listener(item)
            except Exception:  # noqa: BLE001 - a listener's bug must not stop the reader
                log.exception("%s: a telemetry listener failed", self.url)

    # -- commands ------------------------------------------------------------------------------
    def _send(self, p: Packet) -> None:
        if self._failure is not None:
            raise self._failure
        try:
            with self._write_lock:
                self.port.write(HOST_LEAD + encode(p))
        except (serial.SerialException, OSError) as exc:
            failure = BoardError(f"{self.url}: connection lost while writing: {exc}")
            self._fail(failure)
            raise (self._failure or failure) from None

    def command(self, msg: Msg, *values, timeout_s: float | None = None,
                attempts: int | None = None) -> Packet:
        """Send a command and wait for its reply (see `_exchange`)."""
        return self._exchange(msg, *values, timeout_s=timeout_s, attempts=attempts)[0]

    def _exchange(self, msg: Msg, *values, timeout_s: float | None = None,
                  attempts: int | None = None) -> tuple[Packet, dict[str, int]]:
        """Send a command and wait for its reply (ACK or the command's own reply), sending it
        again with the same sequence number when no reply comes (the board answers a retry
        without doing the command twice); raises BoardError on no reply after `attempts`,
        an error code, a reply that does not fit, or a lost connection."""
        with self._cond:
            self._seq = self._seq % 255 + 1  # seq 0 is for unsolicited messages
            seq = self._seq
            self._replies.pop(seq, None)
        packet = make(msg, seq, *values)
        wait_s = timeout_s or self.timeout_s
        attempts = attempts or self.attempts
        reply: tuple[Packet, dict[str, int]] | None = None
        for attempt in range(attempts):
            if attempt:
                self.retries += 1
                log.debug("%s: no reply to %s (seq %d); sending it again", self.url,
                          msg.name, seq)
            self._send(packet)
            deadline = time.monotonic() + wait_s / attempts
            with self._cond:
                while seq not in self._replies:
                    if self._failure is not None:
                        raise self._failure
                    left = deadline - time.monotonic()
                    if left <= 0:
                        break
                    self._cond.wait(left)
                reply = self._replies.pop(seq, None)
            if reply is not None:
                break
        if reply is None:
            raise BoardError(f"{self.url}: no reply to {msg.name} within {wait_s:g} s "
                             f"({attempts} attempts)")
        return self._checked(msg, reply[0]), reply[1]

    def _checked(self, msg: Msg, reply: Packet) -> Packet:
        expected = REPLY_TYPE.get(msg, Msg.ACK)
        if reply.type == msg:
            raise BoardError(f"{self.url}: the device echoed {msg.name} back: a loopback or "
                             "an echoing device, not an inchworm board")
        if reply.type != expected:
            name = Msg(reply.type).name if reply.type in Msg._value2member_map_ else \
                f"type 0x{reply.type:02X}"
            raise BoardError(f"{self.url}: {msg.name} was answered with {name}, not "
                             f"{expected.name}: not an inchworm board, or incompatible firmware")
        if reply.type == Msg.HELLO_ACK and reply.payload and \
                reply.payload[0] != PROTOCOL_VERSION:  # its layout may differ: say which
            raise IncompatibleBoardError(
                f"{self.url}: the board speaks protocol {reply.payload[0]}, this host "
                f"{PROTOCOL_VERSION}: flash firmware/inchworm of this version")
        try:
            fields = reply.fields()
        except struct.error:
            raise IncompatibleBoardError(
                f"{self.url}: a {expected.name} of {len(reply.payload)} bytes does not fit "
                f"protocol {PROTOCOL_VERSION}: incompatible firmware (flash firmware/inchworm)"
            ) from None
        if reply.type == Msg.ACK:
            acked, err = fields
            if acked != msg:
                raise BoardError(f"{self.url}: the ACK to {msg.name} acknowledges type "
                                 f"0x{acked:02X}")
            if err != AckError.OK:
                why = (AckError(err).name.lower() if err in AckError._value2member_map_
                       else f"error {err}")
                if err == AckError.FAULT_ACTIVE:
                    why += f" ({', '.join(self.status()['faults'])}; clear with " \
                           "`inchworm-lab board clear-faults` once the cause is understood)"
                raise BoardError(f"{self.url}: board refused {msg.name}: {why}")
        return reply

    def _handshake(self) -> None:
        """HELLO until it is answered (the XIAO does not reset when the port opens, but a
        board just plugged in may still be booting), then check that this host can drive it."""
        deadline = time.monotonic() + self.timeout_s
        last: Exception | None = None
        reply = None
        while reply is None and time.monotonic() < deadline:
            try:
                reply = self.command(Msg.HELLO, timeout_s=min(0.3, self.timeout_s))
            except BoardError as exc:
                if self._failure is not None or isinstance(exc, IncompatibleBoardError) or \
                        "echoed" in str(exc) or "answered with" in str(exc):
                    raise
                last = exc
        if reply is None:
            raise BoardError(f"{self.url}: no answer to HELLO within {self.timeout_s:g} s "
                             f"(is this an inchworm board? {last})")
        proto = reply.payload[0] if reply.payload else None
        if proto != PROTOCOL_VERSION:
            raise IncompatibleBoardError(f"{self.url}: the board speaks protocol {proto}, this "
                                         f"host {PROTOCOL_VERSION}: flash firmware/inchworm of "
                                         "this version")
        _, major, minor, board_id, caps, ceil_duty, ceil_on, floor_cool, heat_win, \
            ceil_heat, build = reply.fields()
        missing = [c.name.lower() for c in Capability if (REQUIRED_CAPABILITIES & c)
                   and not (caps & c)]
        if missing:
            raise IncompatibleBoardError(f"{self.url}: firmware {major}.{minor} lacks "
                                         f"{', '.join(missing)}: flash firmware/inchworm of "
                                         "this version")
        host_build = firmware_source_hash()
        if build and host_build is not None and build != host_build:
            log.warning("%s: the board's firmware build %08x is not this checkout's %08x "
                        "(same protocol %d): flash firmware/inchworm to match", self.url,
                        build, host_build, proto)
        self.info = {"port": self.url, "protocol": proto, "firmware": f"{major}.{minor}",
                     "build": f"{build:08x}" if build else "unknown",
                     "build_matches_host": None if not build or host_build is None
                     else build == host_build,
                     "board_id": f"0x{board_id:06X}", "capabilities": caps,
                     "ceilings": {"duty_permille": ceil_duty, "on_ms": ceil_on,
                                  "cool_ms": floor_cool, "heat_window_ms": heat_win,
                                  "heat_permille": ceil_heat}}

    def set_gait(self, gait: GaitCommand) -> None:
        self._loaded_gait = None
        self.command(Msg.SET_GAIT, *gait.values())
        self._loaded_gait = gait

    def set_next_gait(self, gait: GaitCommand) -> None:
        """The gait of the next cycle, while a gait runs (double-buffered on the board,
        swapped in at the cycle boundary; the last one sent before it wins). The board checks
        it against its limits first and refuses it with the reason: too_hot (a side's mean
        duty over a cycle above the heat budget), too_long (a pulse longer than the on-time
        limit) or bad_value. When idle it is the gait, as `set_gait`."""
        self._loaded_gait = None  # the board's gait changes at the boundary
        self.command(Msg.SET_NEXT_GAIT, *gait.values())

    def set_limits(self, duty_cap_permille: int = 800, max_on_ms: int = 6000,
                   min_cool_ms: int = 2000, heartbeat_ms: int = 200,
                   heat_permille: int = 500, allow_hotter: bool = False) -> None:
        """Set the board's limits: duty cap, continuous on-time, cool-down, heartbeat
        timeout, and the heat budget (the largest mean duty over the heat window). The
        defaults are the board's; tighter is always accepted, looser than a default only
        with `allow_hotter` (the board refuses it otherwise, and reports an accepted hotter
        set in STATUS), and never past its compile-time ceilings (`info["ceilings"]`). Each
        change is logged and kept in `limits_log`."""
        limits = {"duty_cap_permille": duty_cap_permille, "max_on_ms": max_on_ms,
                  "min_cool_ms": min_cool_ms, "heartbeat_ms": heartbeat_ms,
                  "heat_permille": heat_permille}
        hotter = hotter_than_defaults(limits)
        if hotter and not allow_hotter:
            raise BoardError(f"{self.url}: limits hotter than the board's defaults "
                             f"({', '.join(hotter)}): confirm with allow_hotter=True "
                             "(--allow-hotter)")
        self.command(Msg.SET_LIMITS, *limits.values(), ALLOW_HOTTER if allow_hotter else 0)
        self.limits = limits
        self.limits_log.append({"t_ns": self.clock_ns(), "limits": dict(limits),
                                "allow_hotter": allow_hotter, "hotter": hotter})
        if hotter:
            log.warning("%s: limits hotter than the defaults, confirmed: %s", self.url,
                        ", ".join(hotter))

    def start(self, cycles: int) -> None:
        self.command(Msg.START, cycles)

    def stop(self) -> None:
        self.command(Msg.STOP)

    def estop(self) -> None:
        self.command(Msg.ESTOP)

    def clear_faults(self, acknowledge_reset: bool = False) -> list[str]:
        """Clear the board's latched faults (logged); returns what was cleared. A reset
        during a run (`reset_in_run`: the gait was cut off, the coils' state unknown to the
        host) stays latched unless `acknowledge_reset`."""
        st = self.status()
        flags = st["fault_flags"]
        if acknowledge_reset:
            self.command(Msg.CLEAR_FAULTS, 0xFFFF)
        else:
            self.command(Msg.CLEAR_FAULTS)
            flags &= ~Fault.RESET_IN_RUN
        cleared = describe_faults(flags)
        log.info("%s: cleared faults %s%s", self.url, ", ".join(cleared) or "(none)",
                 f" (acknowledged a reset in a run: {st['reset_cause']})"
                 if acknowledge_reset and st["fault_flags"] & Fault.RESET_IN_RUN else "")
        return cleared

    def ping(self) -> float:
        """Round trip of a HEARTBEAT in seconds."""
        t = time.perf_counter()
        self.command(Msg.HEARTBEAT)
        return time.perf_counter() - t

    def status(self) -> dict:
        reply, got = self._exchange(Msg.STATUS)
        state, faults, cycle, t_us, rx_errors, tel_sent, edges_sent, tx_dropped, cause, \
            flags, hotter_sets, swaps = reply.fields()
        for kind, count in (("telemetry", tel_sent), ("led_edges", edges_sent)):
            entry = self._sent.get(kind)
            if entry is None:  # baseline: [last raw count, sent since, received then]
                self._sent[kind] = [count, 0, got[kind]]
                continue
            entry[1] += (count - entry[0]) & 0xFFFF
            entry[0] = count
            # exact (the sequence gaps miss a loss at the end of a burst until the next one)
            self.lost[kind] = entry[1] - (got[kind] - entry[2])
        return {"state": ("idle", "running", "fault")[state] if state < 3 else state,
                "faults": describe_faults(faults), "fault_flags": faults, "cycle": cycle,
                "board_time_us": t_us, "rx_errors": rx_errors,
                "host_rx_errors": self.decoder.errors, "retries": self.retries,
                "lost_telemetry": self.lost["telemetry"],
                "lost_led_edges": self.lost["led_edges"],
                "heat_permille": list(self.heat_permille),
                # telemetry, LED edges and seq-0 ACKs the board's link had no room for (a host
                # that did not read): part of the lost counts above, which are exact
                "board_tx_dropped": tx_dropped,
                # why the board last reset, and whether its heat history survived it
                "reset_cause": reset_cause_name(cause), "heat_restored": bool(flags & 1),
                # the board's own record: limits looser than its defaults now, and how many
                # such sets it accepted since boot
                "limits_hotter": bool(flags & 2), "hotter_limits_accepted": hotter_sets,
                # a next-cycle gait waiting for the boundary; next-cycle gaits swapped in
                "next_gait_pending": bool(flags & 4), "gait_swaps": swaps}

    def wait_idle(self, timeout_s: float, task: Task | None = None) -> dict:
        """Poll STATUS until the board is no longer running (advancing `task` by completed
        cycles); raises on a fault or when it still runs after `timeout_s`."""
        deadline = time.monotonic() + timeout_s
        done = 0
        while True:
            st = self.status()
            if task is not None and st["cycle"] > done:
                task.advance(st["cycle"] - done)
                done = st["cycle"]
            if st["state"] != "running":
                if st["fault_flags"]:
                    raise BoardError(f"{self.url}: board faulted: {', '.join(st['faults'])}")
                return st
            if time.monotonic() > deadline:
                raise BoardError(f"{self.url}: still running after {timeout_s:g} s")
            time.sleep(0.02)

    def run_gait(self, gait: GaitCommand, cycles: int, progress: Progress = SILENT
                 ) -> GaitRun:
        """Run `cycles` cycles of `gait` to the end (board-timed) and return what the board
        reported. The coils are off when this returns or raises."""
        if not 1 <= cycles <= MAX_CYCLES:
            raise BoardError(f"{self.url}: cycles must be 1..{MAX_CYCLES}, got {cycles}")
        first_edge = len(self.led_edges)
        first_tel = len(self.telemetry)
        if gait != self._loaded_gait or self.clock.resets != self._loaded_resets:
            self.set_gait(gait)  # (a board that reset meanwhile refuses START anyway)
            self._loaded_resets = self.clock.resets
        self.start(cycles)
        task = progress.task("gait cycles", cycles, "cycles")
        try:
            st = self.wait_idle(cycles * gait.period_ms / 1000.0 + 2.0, task)
        except BaseException:
            try:
                self.stop()
            except BoardError as exc:
                log.warning("%s: STOP after a failed run failed: %s", self.url, exc)
            raise
        finally:
            task.close()
        return GaitRun(self.url, gait, cycles, st, list(self.telemetry)[first_tel:],
                       list(self.led_edges)[first_edge:])


@dataclass(frozen=True)
class GaitRun:
    """What one `Board.run_gait` saw: the final status, telemetry and LED edges."""

    port: str
    gait: GaitCommand
    cycles: int
    status: dict
    telemetry: list[Telemetry]
    led_edges: list[LedEdge]

    def rising_edges_us(self, led: int = 0) -> list[int]:
        """Board µs of the rising edges of one LED (0 left: the cycle starts)."""
        return [e.board_us for e in self.led_edges if e.led == led and e.level == 1]
