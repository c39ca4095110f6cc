"""The task map on Dask: a LocalCluster of worker processes gives the serial map's results,
bit for bit and in order; failures, a missing Dask, and an unreachable scheduler are one-line
errors. (The studies never see which map they were given: tests/test_library.py.)"""

import functools
import math
import os
import sys

import pytest

from inchworm_lab.errors import UsageError
from inchworm_lab.model.gait import Trapezoid
from inchworm_lab.studies import sensitivity as S
from inchworm_lab.studies.taskmap import SerialMap, task_map

pytest.importorskip("distributed")
from inchworm_lab.studies.daskmap import INSTALL_HINT, DaskMap  # noqa: E402

PREPARED = "INCHWORM_LAB_TEST_PREPARED"


class Recorder:
    """A progress sink that counts what the grid's map reports."""

    def __init__(self):
        self.advanced, self.totals, self.closed = 0, [], 0

    def note(self, text):
        pass

    def task(self, label, total=None, unit="it"):
        self.totals.append((label, total))
        rec, counts = self, label == "sensitivity grid"

        class _Task:
            def advance(self, n=1):
                rec.advanced += n if counts else 0

            def update(self, done, total=None):
                pass

            def describe(self, text):
                pass

            def close(self):
                rec.closed += counts
        return _Task()


@pytest.fixture(scope="module")
def cluster():
    with DaskMap(workers=2) as tasks:
        yield tasks


def test_a_study_on_two_dask_workers_gives_the_serial_results_bit_for_bit(cluster, paper):
    gait = Trapezoid().gait()
    progress = Recorder()
    on_dask = S.sensitivity_grid(paper, gait, cycles=1, tasks=cluster, progress=progress)
    serial = S.sensitivity_grid(paper, gait, cycles=1, tasks=SerialMap())
    assert cluster.workers == 2
    assert on_dask.rows == serial.rows          # dataclass equality: every float identical
    n = len(serial.rows)
    assert ("sensitivity grid", n) in progress.totals and progress.advanced == n
    assert progress.closed == 1


def test_prepare_runs_on_every_worker_before_the_cases(cluster):
    assert PREPARED not in os.environ
    # a builtin pickles by reference (a bound os.environ method would carry a copy)
    prepare = functools.partial(exec, f"import os; os.environ[{PREPARED!r}] = 'yes'")
    seen = cluster.map(os.getenv, [PREPARED] * 8, prepare=prepare)
    assert seen == ["yes"] * 8
    assert PREPARED not in os.environ        # it ran on the workers, not here


def test_a_failing_case_raises_the_workers_error_here(cluster):
    assert cluster.map(math.sqrt, [4.0, 9.0]) == [2.0, 3.0]
    with pytest.raises(ValueError, match="math domain error"):
        cluster.map(math.sqrt, [4.0, -1.0, 9.0])
    assert cluster.map(math.sqrt, [16.0]) == [4.0]  # the cluster still serves


def test_task_map_is_serial_unless_asked_and_checks_its_arguments():
    with task_map() as tasks:
        assert isinstance(tasks, SerialMap)
        assert tasks.map(math.sqrt, [1.0, 4.0], prepare=lambda: None) == [1.0, 2.0]
    with pytest.raises(UsageError, match="either"):
        DaskMap(workers=2, scheduler="tcp://127.0.0.1:1")
    with pytest.raises(UsageError, match="either"):
        DaskMap()
    with pytest.raises(UsageError, match="at least 1"):
        DaskMap(workers=0)


def test_an_unreachable_scheduler_is_a_one_line_error():
    with pytest.raises(UsageError, match="cannot reach the Dask scheduler tcp://127.0.0.1:9"):
        DaskMap(scheduler="tcp://127.0.0.1:9", timeout_s=2)


def test_without_dask_the_error_says_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "distributed", None)  # import distributed -> ImportError
    with pytest.raises(UsageError) as e:
        task_map(workers=2)
    assert str(e.value) == INSTALL_HINT


def test_the_cli_spreads_only_what_has_cases(capsys):
    from inchworm_lab.cli import main

    assert main(["simulate", "--workers", "2"]) == 2
    assert "--sensitivity" in capsys.readouterr().err


def test_a_sweep_on_dask_writes_the_serial_table(cluster, paper, tmp_path):
    from inchworm_lab.studies.sweep import grid_design, sweep

    cases = grid_design({"amplitude": [0.5, 0.6, 0.7], "phase_shift_s": [1.0, 2.0, 9.0]},
                        ideal=True)
    on_dask = sweep(paper, cases, tmp_path / "d.csv", cycles=1, ideal=True, tasks=cluster,
                    chunk=4)
    serial = sweep(paper, cases, tmp_path / "s.csv", cycles=1, ideal=True)
    assert on_dask.workers == 2 and on_dask.computed == 9
    assert (tmp_path / "d.csv").read_text() == (tmp_path / "s.csv").read_text()
    assert on_dask.failed == serial.failed == 3        # phase 9 s: past the period
