"""One way to run many independent model evaluations: a task map.

    rows = task_map.map(cell, cases, progress, "sensitivity grid")

`cell` is a top-level function of one picklable case, returning a picklable result, so the
same call runs on one core (`SerialMap`, the default) or on a cluster: a Dask map is one more
implementation of `TaskMap` (submit `cell` over the cases to a `distributed.Client`, gather
in order), with nothing changed in the studies that use it. What a case needs that is costly
to build (a robot's surrogate) the cell loads through `store.load_surrogate`, which keeps it
for the life of the process: built once per worker, not once per task.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol, TypeVar

from ..progress import SILENT, Progress

T = TypeVar("T")
R = TypeVar("R")


class TaskMap(Protocol):
    def map(self, fn: Callable[[T], R], cases: Sequence[T], progress: Progress = SILENT,
            label: str = "tasks") -> list[R]:
        """fn over the cases, the results in the cases' order."""


class SerialMap:
    """Every case in this process, in order."""

    def map(self, fn: Callable[[T], R], cases: Sequence[T], progress: Progress = SILENT,
            label: str = "tasks") -> list[R]:
        out: list[R] = []
        task = progress.task(label, len(cases), "cases")
        try:
            for case in cases:
                out.append(fn(case))
                task.advance()
        finally:
            task.close()
        return out
