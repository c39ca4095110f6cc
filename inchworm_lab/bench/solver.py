"""The auto solver's check: its estimate of what inertia changes against the measured change.

Over a grid of masses (rho0 scaled) and gait speeds (the board's default command with every
time divided by the speed factor), for each friction law: the quasi-static and the dynamic
model on the same commanded A(t), the measured |dynamic - quasi-static| per cycle, the bound
the auto solver uses (locomotion.choose_solver), which model it picks at `tol_mm`, and what
each model costs. A row is sound when the bound is at least the measured change.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

from ..model.command import GaitCommand, commanded_actuation
from ..model.locomotion import Locomotion, choose_solver
from ..model.params import RobotParams
from ..progress import SILENT, Progress
from ..store import load_surrogate

MASSES_G = (1e-3, 1e-2, 0.1, 1.0, 10.0, 42.72)
SPEEDS = (0.5, 1.0, 2.0)
CM_TO_MM = 10.0


@dataclass(frozen=True)
class SolverRow:
    friction_law: str
    mass_g: float
    period_s: float
    time_constant_s: float
    bound_mm: float
    measured_mm: float
    sound: bool
    choice: str
    #: the choice is right: quasi-static exactly when the measured change is within tol
    choice_right: bool
    quasi_static_s: float
    dynamic_s: float


def solver_rows(params: RobotParams, tol_mm: float = 1e-3, masses=MASSES_G, speeds=SPEEDS,
                laws=("viscous",), duty: int = 750, progress: Progress = SILENT
                ) -> list[SolverRow]:
    sur = load_surrogate(params, progress=progress)
    rows = []
    cells = [(law, m, v) for law in laws for m in masses for v in speeds]
    task = progress.task("solver validation", total=len(cells), unit="cell")
    for law, m, v in cells:
        p = params.replace(rho0_g_per_cm=m / params.length_cm, friction_law=law)
        loc = Locomotion(p, sur)
        base = GaitCommand()
        cmd = GaitCommand.symmetric(round(2000 / v), round(4000 / v), 0, round(2000 / v),
                                    round(12000 / v), duty)
        assert cmd.period_ms == round(base.period_ms / v)
        gait = commanded_actuation(cmd, 1, p, 1000).gait
        t0 = time.perf_counter()
        qs = loc.quasi_static(gait, 1)
        t1 = time.perf_counter()
        dyn = loc.dynamic(gait, 1, rtol=1e-10, samples_per_piece=1)
        t2 = time.perf_counter()
        choice = choose_solver(loc, gait, tol_mm / CM_TO_MM, qs)
        measured = abs(dyn.displacement_per_cycle_cm[0] - qs.displacement_per_cycle_cm[0])
        bound = choice.qs_error_estimate_cm
        rows.append(SolverRow(law, m, cmd.period_ms / 1000.0, choice.time_constant_s,
                              bound * CM_TO_MM, measured * CM_TO_MM, bound >= measured,
                              choice.solver,
                              (choice.solver == "quasi-static") <= (measured * CM_TO_MM
                                                                    <= tol_mm),
                              t1 - t0, t2 - t1))
        task.advance()
    task.close()
    return rows
