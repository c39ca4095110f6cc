"""Sweeps: designs, each row being `simulate`'s answer for its case, failures kept as rows, the
table read back bit for bit, and a sweep killed halfway (in a real process, by SIGKILL)
resumed to the same table. (On Dask workers: tests/test_daskmap.py.)"""

import math
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from inchworm_lab.cli import main
from inchworm_lab.errors import UsageError
from inchworm_lab.model.command import GaitCommand
from inchworm_lab.model.gait import Trapezoid
from inchworm_lab.model.params import RobotParams
from inchworm_lab.studies.simulate import simulate
from inchworm_lab.studies.sweep import (
    SweepError,
    grid_design,
    random_design,
    read_sweep,
    sweep,
)
from inchworm_lab.studies.taskmap import SerialMap


def same_rows(a, b) -> bool:
    """Row lists equal, NaN equal to NaN (a failed case's outputs)."""
    def norm(rows):
        return [{k: ("nan" if isinstance(v, float) and math.isnan(v) else v)
                 for k, v in r.items()} for r in rows]
    return norm(a) == norm(b)


class Counting(SerialMap):
    def __init__(self):
        self.seen = []

    def map(self, fn, cases, progress=None, label="", prepare=None):
        self.seen += [c.index for c in cases]
        return super().map(fn, cases, prepare=prepare)


def test_designs():
    g = grid_design({"duty_permille": [600, 700], "phase_ms": [1000, 2000, 3000]})
    assert len(g) == 6 and g[0] == {"duty_permille": 600, "phase_ms": 1000}
    assert g[1] == {"duty_permille": 600, "phase_ms": 2000}  # the last axis fastest
    r1 = random_design({"duty_permille": (500, 900), "f_gnd_cm": (0.02, 0.1)}, 50, seed=4)
    assert r1 == random_design({"duty_permille": (500, 900), "f_gnd_cm": (0.02, 0.1)}, 50, 4)
    assert r1 != random_design({"duty_permille": (500, 900), "f_gnd_cm": (0.02, 0.1)}, 50, 5)
    assert all(isinstance(c["duty_permille"], int) and 500 <= c["duty_permille"] <= 900
               and 0.02 <= c["f_gnd_cm"] <= 0.1 for c in r1)
    ideal = random_design({"amplitude": (0.4, 0.7)}, 5, ideal=True)
    assert all(isinstance(c["amplitude"], float) for c in ideal)
    with pytest.raises(UsageError, match="idealised trapezoid"):
        grid_design({"amplitude": [0.5]})            # an ideal axis without ideal=True
    with pytest.raises(UsageError, match="unknown sweep axis colour"):
        grid_design({"colour": [1]})
    with pytest.raises(UsageError, match="not an interval"):
        random_design({"f_gnd_cm": (0.1, 0.02)}, 3)


def test_each_row_is_what_simulate_says_and_failures_are_rows(tmp_path, paper):
    cases = grid_design({"duty_permille": [650], "phase_ms": [1500, 9000]})
    r = sweep(paper, cases, tmp_path / "s.csv", cycles=2)
    ok, refused = r.rows
    want = simulate(paper, GaitCommand.symmetric(phase_ms=1500, duty_permille=650), cycles=2,
                    solver="quasi-static")
    assert ok["ok"] and ok["mean_mm_per_cycle"] == sum(want.displacement_per_cycle_mm) / 2
    assert [ok["cycle_1_mm"], ok["cycle_2_mm"]] == want.displacement_per_cycle_mm
    assert ok["mm_per_minute"] == pytest.approx(ok["mean_mm_per_cycle"] * 5, rel=1e-15)
    # phase 9000 ms + 4000 ms on exceeds the 12 s period: the board refuses it
    assert not refused["ok"] and "board would refuse" in refused["error"]
    assert math.isnan(refused["mean_mm_per_cycle"])
    assert r.failed == 1 and r.best == ok
    _, _, back = read_sweep(r.path)
    assert same_rows(back, r.rows)                  # the file is the table, bit for bit
    assert [type(v) for v in back[0].values()] == [type(v) for v in r.rows[0].values()]


def test_a_robot_axis_reaches_the_model(tmp_path, paper):
    r = sweep(paper, grid_design({"amplitude": [0.7], "f_gnd_cm": [0.03, 0.08]}, ideal=True),
              tmp_path / "s.csv", cycles=1, ideal=True)
    for row in r.rows:
        want = simulate(paper.replace(f_gnd_cm=row["f_gnd_cm"]),
                        ideal=Trapezoid(amplitude=0.7), cycles=1, solver="quasi-static")
        assert row["cycle_1_mm"] == want.displacement_per_cycle_mm[0]
    assert r.rows[0]["cycle_1_mm"] != r.rows[1]["cycle_1_mm"]


def test_an_interrupted_sweep_resumes_computing_only_what_is_missing(tmp_path, paper):
    cases = grid_design({"amplitude": [0.5, 0.6, 0.7], "phase_shift_s": [1.0, 2.0]},
                        ideal=True)
    whole = sweep(paper, cases, tmp_path / "whole.csv", cycles=1, ideal=True)
    path = tmp_path / "cut.csv"
    sweep(paper, cases[:4], tmp_path / "head.csv", cycles=1, ideal=True)  # (another design)
    text = (tmp_path / "whole.csv").read_text().split("\n")
    # what a kill leaves: the design, the header, four whole rows and a torn fifth
    path.write_text("\n".join(text[:6]) + "\n" + text[6][:15])
    tasks = Counting()
    resumed = sweep(paper, cases, path, cycles=1, ideal=True, tasks=tasks, chunk=4)
    assert tasks.seen == [4, 5] and resumed.computed == 2
    assert same_rows(resumed.rows, whole.rows)
    assert path.read_text() == (tmp_path / "whole.csv").read_text()
    # another sweep cannot resume into it, nor a file that is not a sweep
    with pytest.raises(UsageError, match="holds another sweep"):
        sweep(paper, cases, path, cycles=2, ideal=True)
    (tmp_path / "junk.csv").write_text("a,b\n1,2\n")
    with pytest.raises(SweepError, match="not a sweep file"):
        sweep(paper, cases, tmp_path / "junk.csv", cycles=1, ideal=True)


def test_a_sweep_killed_by_sigkill_resumes_to_the_same_table(tmp_path):
    out = tmp_path / "k.csv"
    argv = [sys.executable, "-m", "inchworm_lab", "sweep", "--ideal", "--cycles", "1",
            "--grid", "amplitude=0.4:0.7:12", "--grid", "phase_shift_s=1,2", "--chunk", "1",
            "--out", str(out), "--json"]
    proc = subprocess.Popen(argv, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            cwd=tmp_path)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and proc.poll() is None:
            if out.exists() and out.read_text().count("\n") >= 2 + 5:
                break
            time.sleep(0.05)
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.wait(30)
    _, _, before = read_sweep(out)
    assert 5 <= len(before) < 24, "the kill came too late to test a resume"
    assert subprocess.run(argv, cwd=tmp_path, capture_output=True).returncode == 0
    _, _, after = read_sweep(out)
    fresh = sweep(RobotParams(), grid_design({"amplitude": np.linspace(0.4, 0.7, 12),
                                              "phase_shift_s": [1.0, 2.0]}, ideal=True),
                  tmp_path / "fresh.csv", cycles=1, ideal=True)
    assert len(after) == 24 and same_rows(after, fresh.rows)


@pytest.mark.parametrize("argv, message", [
    (["sweep"], "give the design"),
    (["sweep", "--range", "f_gnd_cm=0.1:0.2"], "give --random N too"),
    (["sweep", "--random", "3", "--grid", "f_gnd_cm=1"], "not both"),
    (["sweep", "--grid", "f_gnd_cm"], "AXIS=VALUES"),
    (["sweep", "--grid", "f_gnd_cm=a,b"], "numbers separated by commas"),
    (["sweep", "--grid", "duty_permille=600.5"], "whole numbers"),
    (["sweep", "--random", "3", "--range", "f_gnd_cm=0.1"], "LO:HI"),
    (["sweep", "--grid", "f_gnd_cm=0.1", "--grid", "f_gnd_cm=0.2"], "given twice"),
    (["sweep", "--grid", "amplitude=0.5"], "--ideal"),
])
def test_bad_designs_are_one_line_errors(tmp_path, capsys, argv, message):
    assert main(argv + ["--out", str(tmp_path / "x.csv")]) == 2
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(err) == 1 and message in err[0], err
    assert not (tmp_path / "x.csv").exists()


def test_the_cli_prints_the_best_case_and_resumes(tmp_path, capsys):
    argv = ["sweep", "--ideal", "--grid", "amplitude=0.5,0.7", "--cycles", "1", "--out",
            str(tmp_path / "c.csv")]
    assert main(argv) == 0
    text = capsys.readouterr().out
    assert "2 cases" in text and "most per cycle: case 1 (amplitude=0.7)" in text
    assert main(argv) == 0
    assert "none left to compute; 2 were in the file" in capsys.readouterr().out
    assert main(argv + ["--overwrite"]) == 0
    assert "2 computed" in capsys.readouterr().out
