"""Progress drawn with tqdm on stderr (the library only reports through progress.Progress)."""

from __future__ import annotations

import sys

from tqdm import tqdm

from ..progress import Task


class _Bar:
    def __init__(self, label: str, total: int | None, unit: str):
        tty = sys.stderr.isatty()
        self.bar = tqdm(total=total, desc=label, unit=unit, file=sys.stderr, leave=False,
                        dynamic_ncols=True, mininterval=0.1 if tty else 5.0,
                        bar_format=None if total else "{desc}: {n_fmt} {unit} "
                                                      "[{elapsed}, {rate_fmt}{postfix}]")

    def advance(self, n: int = 1) -> None:
        self.bar.update(n)

    def update(self, done: int, total: int | None = None) -> None:
        if total is not None and total != self.bar.total:
            self.bar.total = total
        self.bar.update(done - self.bar.n)

    def describe(self, text: str) -> None:
        self.bar.set_postfix_str(text, refresh=False)

    def close(self) -> None:
        self.bar.close()


class TqdmProgress:
    def task(self, label: str, total: int | None = None, unit: str = "it") -> Task:
        return _Bar(label, total, unit)

    def note(self, text: str) -> None:
        tqdm.write(text, file=sys.stderr)
