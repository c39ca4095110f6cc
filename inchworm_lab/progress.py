"""A dependency-free progress bar on stderr (redrawn in place on a terminal, sparse lines
otherwise, silent with --quiet)."""

from __future__ import annotations

import sys
import time


class Progress:
    def __init__(self, total: int, label: str, enabled: bool = True):
        self.total, self.label, self.enabled = max(total, 1), label, enabled
        self.done = 0
        self.t0 = time.monotonic()
        self._last = -1.0
        self.tty = sys.stderr.isatty()

    def advance(self, n: int = 1) -> None:
        self.done += n
        if not self.enabled:
            return
        now = time.monotonic()
        if self.done < self.total and now - self._last < (0.1 if self.tty else 5.0):
            return
        self._last = now
        frac = self.done / self.total
        bar = "#" * int(30 * frac)
        eta = (now - self.t0) * (1 - frac) / frac if frac > 0 else 0.0
        line = f"{self.label} [{bar:<30}] {self.done}/{self.total} eta {eta:4.0f} s"
        sys.stderr.write(("\r" + line) if self.tty else (line + "\n"))
        if self.tty and self.done >= self.total:
            sys.stderr.write("\n")
        sys.stderr.flush()
