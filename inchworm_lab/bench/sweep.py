"""A sweep's throughput on a Dask LocalCluster against serial, in the same run.

    inchworm-lab bench sweep [--cases 10000] [--workers 2] [--quick]

Three measurements:

* the same random design of idealised gaits (amplitude, phase, rise and on time, f_GND) swept
  serially and on `workers` local Dask workers: wall time, cases/s, the speed-up, and whether
  the two tables are identical (they must be, bit for bit);
* the per-task overhead of the cluster: the wall time per task of a no-op task map over as
  many tasks, on the same workers;
* the break-even task size: with W workers and an overhead o per task, a cluster beats one
  core when a task costs more than o * W / (W - 1) (the serial time N t against N t / W + N o).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

from ..model.params import RobotParams
from ..progress import SILENT, Progress
from ..studies.daskmap import DaskMap
from ..studies.sweep import random_design, sweep
from ..studies.taskmap import SerialMap

RANGES = {"amplitude": (0.4, 0.75), "phase_shift_s": (0.5, 3.0), "rise_time_s": (0.5, 3.0),
          "actuation_time_s": (3.0, 5.0), "f_gnd_cm": (0.02, 0.1)}


def _noop(x):
    return x


def sweep_bench(cases: int = 10_000, workers: int = 2, robot: RobotParams | None = None,
                progress: Progress = SILENT) -> dict:
    robot = robot or RobotParams()
    design = random_design(RANGES, cases, seed=1, ideal=True)
    with tempfile.TemporaryDirectory(prefix="inchworm-bench-sweep-") as tmp:
        serial_csv, dask_csv = Path(tmp) / "serial.csv", Path(tmp) / "dask.csv"
        progress.note(f"serial sweep of {cases} idealised gaits")
        serial = sweep(robot, design, serial_csv, cycles=1, ideal=True, tasks=SerialMap(),
                       progress=progress)
        t0 = time.perf_counter()
        with DaskMap(workers=workers) as tasks:
            start_s = time.perf_counter() - t0
            progress.note(f"the same sweep on {workers} Dask workers")
            on_dask = sweep(robot, design, dask_csv, cycles=1, ideal=True, tasks=tasks,
                            progress=progress)
            t1 = time.perf_counter()
            tasks.map(_noop, list(range(cases)))
            overhead_s = (time.perf_counter() - t1) / cases
        identical = serial_csv.read_text() == dask_csv.read_text()
    task_s = serial.seconds / cases
    return {"cases": cases, "workers": workers, "identical": identical,
            "failed_cases": serial.failed,
            "serial_s": serial.seconds, "dask_s": on_dask.seconds,
            "cluster_start_s": start_s,
            "serial_cases_per_s": cases / serial.seconds,
            "dask_cases_per_s": cases / on_dask.seconds,
            "speedup": serial.seconds / on_dask.seconds,
            "task_s": task_s, "overhead_per_task_s": overhead_s,
            "break_even_task_s": overhead_s * workers / max(workers - 1, 1)}
