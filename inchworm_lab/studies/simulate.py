"""Predict the displacement per gait cycle: the quasi-static and, where needed, the dynamic
shape-centric model under a trapezoid gait."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

from ..errors import UsageError
from ..jsonable import no_json
from ..model import kernels
from ..model.gait import Trapezoid
from ..model.locomotion import Locomotion, LocomotionResult, choose_solver
from ..model.params import RobotParams
from ..model.surrogate import load_surrogate
from ..progress import SILENT, Progress

CM_TO_MM = 10.0
SOLVERS = ("auto", "quasi-static", "dynamic")


@dataclass(frozen=True)
class SimulationResult:
    solver: str
    solver_requested: str
    solver_reason: str
    time_constant_s: float
    displacement_per_cycle_mm: list[float]
    displacement_per_cycle_body_lengths: list[float]
    quasi_static_displacement_per_cycle_mm: float
    estimated_error_mm: float
    surrogate_tol_mm: float
    surrogate_max_error_mm: float
    gait: dict
    cycles: int
    calibration: dict
    #: the solver's trajectory (t, A, foot x), for plots
    trajectory: LocomotionResult = no_json()


def surrogate_tol_cm(tol_mm: float) -> float:
    """Surrogate resolution from the requested displacement tolerance: 1/100 of it, on a
    decade grid (so caches are reused), within [1e-11, 1e-6] cm."""
    tol_cm = tol_mm / CM_TO_MM / 100.0
    return float(min(1e-6, max(1e-11, 10.0 ** math.floor(math.log10(tol_cm)))))


def simulate(params: RobotParams, trapezoid: Trapezoid, cycles: int = 3, solver: str = "auto",
             tol_mm: float = 1e-6, rtol: float = 1e-8, samples_per_leg: int = 0,
             progress: Progress = SILENT) -> SimulationResult:
    """Simulate `cycles` cycles. `solver="auto"` takes the quasi-static model only where
    inertia cannot matter at `tol_mm` (locomotion.choose_solver); `samples_per_leg` adds
    trajectory points inside each leg (for plots)."""
    if cycles < 1:
        raise UsageError(f"cycles must be >= 1, got {cycles}")
    if not (tol_mm > 0 and math.isfinite(tol_mm)):
        raise UsageError(f"the tolerance must be a positive number of mm, got {tol_mm}")
    if not 0 < rtol < 1:
        raise UsageError(f"rtol must lie in (0, 1), got {rtol}")
    if solver not in SOLVERS:
        raise UsageError(f"solver must be one of {SOLVERS}, got {solver!r}")
    gait = trapezoid.gait()
    if not kernels.is_compiled():
        progress.note(kernels.COMPILING_NOTE)
    sur = load_surrogate(params, surrogate_tol_cm(tol_mm), progress=progress)
    loc = Locomotion(params, sur)
    qs = loc.quasi_static(gait, cycles, samples_per_leg=samples_per_leg)
    choice = choose_solver(loc, gait, tol_mm / CM_TO_MM, qs)
    chosen = choice.solver if solver == "auto" else solver
    res = qs if chosen == "quasi-static" else loc.dynamic(gait, cycles, rtol=rtol)
    per_cycle_mm = [v * CM_TO_MM for v in res.displacement_per_cycle_cm]
    body_mm = params.length_cm * CM_TO_MM
    return SimulationResult(
        res.solver, solver, choice.reason, choice.time_constant_s, per_cycle_mm,
        [v / body_mm for v in per_cycle_mm], qs.displacement_per_cycle_cm[0] * CM_TO_MM,
        res.estimated_error_cm * CM_TO_MM, sur.tol_cm * CM_TO_MM, sur.max_error_cm * CM_TO_MM,
        asdict(trapezoid), cycles, params.as_dict(), res)
