"""One way to run many independent model evaluations: a task map.

    rows = task_map.map(cell, cases, progress, "sensitivity grid")

`cell` is a top-level function of one picklable case, returning a picklable result, so the
same call runs on one core (`SerialMap`, the default) or on a cluster (`daskmap.DaskMap`, a
LocalCluster or any running scheduler), with nothing changed in the studies that use it;
`task_map` picks one from what the user asked for. What a case needs that is costly
to build (a robot's surrogate) the cell loads through `store.load_surrogate`, which keeps it
for the life of the process: built once per worker, not once per task.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol, TypeVar

from ..progress import SILENT, Progress

T = TypeVar("T")
R = TypeVar("R")


class TaskMap(Protocol):
    def map(self, fn: Callable[[T], R], cases: Sequence[T], progress: Progress = SILENT,
            label: str = "tasks", prepare: Callable[[], Any] | None = None) -> list[R]:
        """fn over the cases, the results in the cases' order; `prepare` (what the cases need
        that is costly to build, e.g. a surrogate) first, once per process that runs them."""


class SerialMap:
    """Every case in this process, in order."""

    def map(self, fn: Callable[[T], R], cases: Sequence[T], progress: Progress = SILENT,
            label: str = "tasks", prepare: Callable[[], Any] | None = None) -> list[R]:
        if prepare is not None:
            prepare()
        out: list[R] = []
        task = progress.task(label, len(cases), "cases")
        try:
            for case in cases:
                out.append(fn(case))
                task.advance()
        finally:
            task.close()
        return out

    def close(self) -> None:
        pass

    def __enter__(self) -> SerialMap:
        return self

    def __exit__(self, *exc) -> None:
        pass


def task_map(workers: int | None = None, scheduler: str | None = None):
    """The map a user asked for, as a context manager: serial in this process (the default),
    `workers` local Dask worker processes, or the running Dask cluster at `scheduler`."""
    if workers is None and scheduler is None:
        return SerialMap()
    from .daskmap import DaskMap
    return DaskMap(workers, scheduler)
