"""The board link's margin under load: how late this host's threads run with busy processes
beside it, and how many one-cycle runs complete over a lossy simulated link.

    inchworm-lab bench board [--quick] [--busy 2]

Two measurements, side by side with the link settings they justify:

* stalls: a probe thread asks to wake every 20 ms (as the heartbeat thread does) while the
  main thread does Python work (a run loop holding the GIL) and `busy` processes spin on
  the other cores; its lateness (p50, p99, max) is what a heartbeat can be late by.
* runs: consecutive one-cycle runs through `Board.open` / `run_gait` at a lossy `sim://`
  URL (bytes to the board dropped, garbage bursts before the board's frames), with the
  driver's link settings (heartbeat period, reply timeout, attempts) and the same busy
  processes; each failure is kept as its one-line message, with the coils' state after it.
"""

from __future__ import annotations

import multiprocessing as mp
import threading
import time
from dataclasses import dataclass, field

from ..board.driver import DEFAULT_ATTEMPTS, DEFAULT_HEARTBEAT_S, DEFAULT_TIMEOUT_S, Board
from ..board.protocol import GaitCommand
from ..errors import InchwormError

#: the one-cycle gait of the runs (each coil 100 ms on; the cool-down floor is 1 s)
TINY = GaitCommand.symmetric(rise_ms=40, on_ms=100, fall_ms=0, phase_ms=50, period_ms=200,
                             duty_permille=400)


def _spin() -> None:
    while True:
        pass


class Busy:
    """`n` processes spinning at full speed (a loaded host), for the `with` block."""

    def __init__(self, n: int) -> None:
        self.n = n
        self._procs: list = []

    def __enter__(self) -> Busy:
        ctx = mp.get_context("spawn")
        self._procs = [ctx.Process(target=_spin, daemon=True) for _ in range(self.n)]
        for p in self._procs:
            p.start()
        return self

    def __exit__(self, *exc) -> None:
        for p in self._procs:
            p.terminate()
            p.join(timeout=5)


def stall_row(seconds: float, busy: int, period_s: float = 0.02) -> dict:
    """The lateness of a thread that sleeps `period_s` at a time, for `seconds`, while the
    main thread runs Python code and `busy` processes spin."""
    late: list[float] = []
    done = threading.Event()

    def probe() -> None:
        last = time.monotonic()
        while not done.is_set():
            time.sleep(period_s)
            now = time.monotonic()
            late.append(now - last - period_s)
            last = now

    with Busy(busy):
        t = threading.Thread(target=probe, daemon=True)
        t.start()
        t0, x = time.monotonic(), 0
        while time.monotonic() - t0 < seconds:
            for i in range(20000):
                x += i
        done.set()
        t.join()
    late.sort()
    n = len(late)
    return {"busy_processes": busy, "samples": n, "p50_ms": 1e3 * late[n // 2],
            "p99_ms": 1e3 * late[min(n - 1, int(0.99 * n))], "max_ms": 1e3 * late[-1]}


@dataclass
class RunsRow:
    url: str
    busy_processes: int
    runs: int
    completed: int = 0
    failures: list[str] = field(default_factory=list)
    coils_off_after_failure: bool = True
    retries: int = 0
    seconds: float = 0.0
    settings: dict = field(default_factory=dict)


def runs_row(url: str, runs: int, busy: int, heartbeat_s: float = DEFAULT_HEARTBEAT_S,
             timeout_s: float = DEFAULT_TIMEOUT_S, attempts: int = DEFAULT_ATTEMPTS
             ) -> RunsRow:
    """`runs` consecutive one-cycle runs of TINY at `url` (one session, as an experiment
    holds it), `busy` processes spinning beside; a failed run (or a failed open) is one line
    and the next run goes on in a fresh session, as a lab's script would."""
    row = RunsRow(url, busy, runs, settings={"heartbeat_s": heartbeat_s,
                                             "timeout_s": timeout_s, "attempts": attempts})
    t0 = time.monotonic()
    with Busy(busy):
        board = None
        for _ in range(runs):
            try:
                if board is None:
                    board = Board.open(url, timeout_s=timeout_s, heartbeat_s=heartbeat_s,
                                       attempts=attempts)
                    board.set_limits(min_cool_ms=1000, allow_hotter=True)
                board.run_gait(TINY, 1)
                row.completed += 1
            except InchwormError as exc:
                row.failures.append(str(exc).splitlines()[0])
                if board is not None:
                    sim = getattr(board.port, "board", None)
                    if sim is not None and any(sim.duty):
                        row.coils_off_after_failure = False
                    row.retries += board.retries
                    board.close()
                    board = None
        if board is not None:
            row.retries += board.retries
            board.close()
    row.seconds = time.monotonic() - t0
    return row


def margin(quick: bool = False, busy: int = 2) -> dict:
    """The stall probe and the two fault-injection levels of issue 17."""
    stalls = [stall_row(5.0 if quick else 20.0, b) for b in (0, busy)]
    runs = [runs_row("sim://bench-a?seed=11&drop=0.02&garbage=0.05", 20 if quick else 100,
                     busy),
            runs_row("sim://bench-b?seed=12&drop=0.05&garbage=0.1", 20, busy),
            # the peer: the settings before issue 17 (50 ms heartbeat, 1 s x 4 attempts)
            runs_row("sim://bench-c?seed=12&drop=0.05&garbage=0.1", 20, busy, 0.05, 1.0, 4)]
    return {"stalls": stalls, "runs": runs}
