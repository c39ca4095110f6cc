"""The task map on a Dask cluster: the same cases, the same results, more machines.

    with DaskMap(workers=4) as tasks:                       # a LocalCluster on this machine
        sensitivity_grid(params, gait, tasks=tasks)
    with DaskMap(scheduler="tcp://head:8786") as tasks:     # any running cluster (dask-jobqueue
        ...                                                 # on a lab's SLURM nodes, ...)

Each case is submitted as one task of the top-level `fn` (pickled by value); the results come
back in the cases' order, so a study cannot tell this map from `SerialMap` and its results are
the serial run's (the same code on the same inputs; the tests compare them bit for bit). A case
that raises re-raises here with the worker's exception. What a case needs that is costly to
build is built once per worker: the map's `prepare` (a picklable callable, e.g. loading a
robot's surrogate, which also compiles the kernels) runs on every worker before the tasks, all
workers at once, and the process-wide store then serves every task on it.

Dask is an optional dependency (`pip install 'inchworm-lab[dask]'`); it is imported only when a
DaskMap is made.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

from ..errors import UsageError
from ..progress import SILENT, Progress

T = TypeVar("T")
R = TypeVar("R")

INSTALL_HINT = "Dask is not installed: pip install 'inchworm-lab[dask]' (dask and distributed)"


def _distributed():
    try:
        import distributed
    except ImportError:
        raise UsageError(INSTALL_HINT) from None
    return distributed


class DaskMap:
    """Cases as Dask tasks: on a new `LocalCluster` of `workers` processes (one thread each:
    the kernels hold the GIL) or on the running cluster at `scheduler`. Use as a context
    manager (or call `close`) so a cluster it started is stopped."""

    def __init__(self, workers: int | None = None, scheduler: str | None = None,
                 timeout_s: float = 60.0):
        if (workers is None) == (scheduler is None):
            raise UsageError("a Dask map needs either a number of local workers or the "
                             "address of a running scheduler (tcp://HOST:PORT)")
        if workers is not None and workers < 1:
            raise UsageError(f"workers={workers}: at least 1")
        dist = _distributed()
        # the scheduler of a LocalCluster runs in this process: its INFO lines (a worker
        # registered, keys cancelled after each map) would reach a CLI logging at INFO
        quiet = logging.getLogger("distributed")
        if quiet.getEffectiveLevel() < logging.WARNING:
            quiet.setLevel(logging.WARNING)
        self._cluster = None
        try:
            if scheduler is not None:
                self.client = dist.Client(scheduler, timeout=timeout_s)
            else:
                # its shutdown chatter (closed comms, workers killed after 4 s on a loaded
                # host) is not the user's business; errors of the tasks still come back
                self._cluster = dist.LocalCluster(n_workers=workers, threads_per_worker=1,
                                                  processes=True, dashboard_address=":0",
                                                  silence_logs=logging.CRITICAL)
                self.client = dist.Client(self._cluster)
        except OSError as e:  # no scheduler there, or it did not answer in time
            self._close_cluster()
            raise UsageError(f"cannot reach the Dask scheduler {scheduler}: {e}") from None

    @property
    def workers(self) -> int:
        return len(self.client.scheduler_info().get("workers", {}))

    def map(self, fn: Callable[[T], R], cases: Sequence[T], progress: Progress = SILENT,
            label: str = "tasks", prepare: Callable[[], Any] | None = None) -> list[R]:
        """fn over the cases on the cluster, the results in the cases' order; `prepare` first
        on every worker."""
        dist = _distributed()
        if prepare is not None:
            self.client.run(_discard, prepare)
        futures = self.client.map(fn, list(cases), pure=False)
        task = progress.task(label, len(futures), "cases")
        try:
            for _ in dist.as_completed(futures):
                task.advance()
            return self.client.gather(futures)
        finally:
            task.close()
            self.client.cancel(futures)

    def close(self) -> None:
        """Disconnect, and stop the LocalCluster this map started (a cluster given by its
        scheduler's address keeps running)."""
        try:
            self.client.close()
        finally:
            self._close_cluster()

    def _close_cluster(self) -> None:
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    def __enter__(self) -> DaskMap:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _discard(fn: Callable[[], Any]) -> None:
    fn()  # what prepare returns stays on the worker (client.run would send it back)
