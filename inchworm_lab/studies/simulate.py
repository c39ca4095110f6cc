"""Predict the displacement per gait cycle from what the board commands.

The default chain is the one a lab runs: the board's gait (per side: start, ramp, hold, fall,
duty) -> each coil's duty, millisecond by millisecond as the firmware computes it -> the SMA
response (heating and cooling lag, saturation, each side's gain; model/command.py) -> A(t)
-> the shape-centric model. An idealised A(t) (the paper's trapezoid in A, `ideal=`) stays
available. Both models are reported: the quasi-static one (inertia neglected, the paper's
assumption, Sec. III-B) and the body-frame dynamics, with the inertia time constant and the
friction units they assume; `solver` says which one is *the* prediction and why.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..errors import UsageError
from ..jsonable import no_json
from ..model.command import GaitCommand, commanded_actuation
from ..model.gait import Gait, GaitError, Trapezoid
from ..model.locomotion import Locomotion, LocomotionResult, choose_solver
from ..model.params import THERMAL_FIELDS, RobotParams
from ..model.shape import InfeasibleActuation
from ..progress import SILENT, Progress
from ..store import load_surrogate, note_if_compiling

CM_TO_MM = 10.0
SOLVERS = ("auto", "quasi-static", "dynamic")
#: at most this many A(t) samples in the JSON (the knots, thinned evenly)
JSON_SAMPLES = 400
PAPER_ASSUMPTION = ("the paper assumes quasi-static motion (inertia negligible against "
                    "friction, Sec. III-B): that supports the quasi-static figure; it holds "
                    "where the inertia time is short against the gait's phases")


@dataclass(frozen=True)
class Prediction:
    """One model's displacement per cycle; the error is the computation's (quadrature,
    surrogate, ODE tolerance, A(t) knots), not the model's."""

    model: str
    displacement_per_cycle_mm: list[float]
    displacement_per_cycle_body_lengths: list[float]
    estimated_error_mm: float
    #: how the solver ran (mass, ODE tolerance, the Coulomb regularisation)
    notes: list[str] = field(default_factory=list)
    #: what it could not do as asked (a tolerance it had to raise)
    warnings: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class SimulationResult:
    #: "command" (the board's gait through the SMA response) or "ideal" (a trapezoid in A)
    gait_source: str
    #: the board gait (GaitCommand fields, ms and permille) and the duty cap, or None
    command: dict | None
    #: the idealised trapezoid (seconds, A), or None
    ideal: dict | None
    #: the A(t) the model was driven by: t_s, a_left, a_right (at most JSON_SAMPLES of the
    #: knots), the peak per side, the knots' largest interpolation error, the SMA parameters
    actuation: dict
    #: "viscous" (force = mu x velocity x contact length) or "coulomb" (mu x normal load)
    friction_law: str
    #: the units mu was read in: g/(cm s) (viscous) or dimensionless (Coulomb)
    friction_units: str
    mass_g: float
    #: viscous: m / min c over the gait; Coulomb: the fastest foot's stopping time
    time_constant_s: float
    shortest_phase_s: float
    quasi_static: Prediction
    dynamic: Prediction | None
    #: which prediction is the result (solver), and why
    solver: str
    solver_requested: str
    solver_reason: str
    #: the bound on |dynamic - quasi-static| per cycle the auto choice used; None: unbounded
    quasi_static_model_error_mm: float | None
    paper_assumption: str
    displacement_per_cycle_mm: list[float]
    displacement_per_cycle_body_lengths: list[float]
    estimated_error_mm: float
    #: the requested accuracy
    tol_mm: float
    surrogate_tol_mm: float
    cycles: int
    calibration: dict
    #: the chosen solver's trajectory (t, A, foot x), for plots
    trajectory: LocomotionResult = no_json()


def surrogate_tol_cm(tol_mm: float) -> float:
    """Surrogate resolution from the requested displacement tolerance: 1/100 of it on a
    decade grid (so caches are reused), never coarser than the default 1e-9 cm (the surrogate
    every other command uses), within [1e-11, 1e-9] cm."""
    tol_cm = tol_mm / CM_TO_MM / 100.0
    return float(min(1e-9, max(1e-11, 10.0 ** math.floor(math.log10(tol_cm)))))


def default_rtol(tol_mm: float, params: RobotParams, cycles: int) -> float:
    """The ODE tolerance that keeps the dynamic model's error (about 10 rtol times the
    distance the body travels, a few strokes per cycle) below tol."""
    travel_cm = 4.0 * params.max_stretch_cm * cycles
    return float(min(1e-6, max(1e-12, tol_mm / CM_TO_MM / (10.0 * travel_cm))))


def _check(cycles: int, solver: str, tol_mm: float, rtol: float | None) -> None:
    if cycles < 1:
        raise UsageError(f"cycles must be >= 1, got {cycles}")
    if not (tol_mm > 0 and math.isfinite(tol_mm)):
        raise UsageError(f"the tolerance must be a positive number of mm, got {tol_mm}")
    if rtol is not None and not 0 < rtol < 1:
        raise UsageError(f"rtol must lie in (0, 1), got {rtol}")
    if solver not in SOLVERS:
        raise UsageError(f"solver must be one of {SOLVERS}, got {solver!r}")


def simulate(params: RobotParams, command: GaitCommand | None = None,
             ideal: Trapezoid | None = None, cycles: int = 3, solver: str = "auto",
             tol_mm: float = 1e-3, rtol: float | None = None, duty_cap_permille: int = 1000,
             samples_per_leg: int = 0, progress: Progress = SILENT) -> SimulationResult:
    """Simulate `cycles` cycles from rest, from the board `command` (default: the board's
    default gait) or, when given, the idealised trapezoid `ideal`. `solver="auto"` makes the
    quasi-static model the result where inertia changes it by less than `tol_mm` (computing
    the dynamic one beside it), "quasi-static" skips the dynamic model. `samples_per_leg`
    adds trajectory points inside each leg (plots)."""
    _check(cycles, solver, tol_mm, rtol)
    if command is not None and ideal is not None:
        raise UsageError("give the gait as the board's command or as an idealised A(t), not "
                         "both")
    if ideal is None and command is None:
        command = GaitCommand()
    if command is not None and not command.valid():
        raise UsageError(f"the board would refuse this gait: {command}")
    rtol = default_rtol(tol_mm, params, cycles) if rtol is None else rtol
    note_if_compiling(progress)
    sur = load_surrogate(params, surrogate_tol_cm(tol_mm), progress=progress)
    loc = Locomotion(params, sur)
    knot_err_cm = 0.0
    if ideal is not None:
        gait = ideal.gait()
        period, thinned = ideal.period_s, None
        actuation = _samples(gait, {"knot_error": 0.0})
    else:
        assert command is not None
        ca = commanded_actuation(command, cycles, params, duty_cap_permille)
        gait, period, thinned = ca.gait, ca.period_s, ca.thinned()
        actuation = _samples(gait, {"knot_error": ca.knot_error, "sma": _sma(params)})
    _feasible(loc, gait)
    # the gait over the whole run: a periodic one repeats, a commanded one is the run itself
    run_cycles = cycles if gait.period_s is not None else 1
    bounds = np.arange(cycles + 1) * period + float(gait.t_s[0])
    qs = loc.quasi_static(gait, run_cycles, samples_per_leg=samples_per_leg)
    qs_cycles = _per_cycle(qs, bounds)
    if thinned is not None:  # what the A(t) knots cost: against the same at twice the step
        coarse = _per_cycle(loc.quasi_static(thinned, 1), bounds)
        knot_err_cm = max(abs(a - b) for a, b in zip(qs_cycles, coarse, strict=True)) / 3.0
    qs_err = qs.estimated_error_cm + knot_err_cm
    if gait.period_s is None and cycles > 1:  # the bound is per cycle: the first, from cold
        first = _first_cycle(gait, period)
        choice = choose_solver(loc, first, tol_mm / CM_TO_MM, loc.quasi_static(first, 1))
    else:
        choice = choose_solver(loc, gait, tol_mm / CM_TO_MM, qs)
    body_mm = params.length_cm * CM_TO_MM
    qs_pred = _prediction("quasi-static", qs_cycles, qs_err, body_mm)
    dyn_pred, dyn = None, None
    if solver != "quasi-static":
        if loc.law.dynamic_cost_note:
            progress.note(loc.law.dynamic_cost_note)
        dyn = loc.dynamic(gait, run_cycles, rtol=rtol)
        dyn_pred = _prediction("dynamic", _per_cycle(dyn, bounds),
                               dyn.estimated_error_cm + knot_err_cm, body_mm, dyn)
    chosen = choice.solver if solver == "auto" else solver
    primary, traj = (qs_pred, qs) if chosen == "quasi-static" else (dyn_pred, dyn)
    assert primary is not None and traj is not None
    bound = choice.qs_error_estimate_cm
    return SimulationResult(
        "ideal" if ideal is not None else "command",
        None if command is None else {**asdict(command),
                                      "duty_cap_permille": duty_cap_permille},
        None if ideal is None else asdict(ideal), actuation, params.friction_law, loc.law.units,
        params.mass_g, choice.time_constant_s, choice.shortest_phase_s, qs_pred, dyn_pred,
        chosen, solver, choice.reason, None if math.isinf(bound) else bound * CM_TO_MM,
        PAPER_ASSUMPTION, primary.displacement_per_cycle_mm,
        primary.displacement_per_cycle_body_lengths, primary.estimated_error_mm, tol_mm,
        sur.tol_cm * CM_TO_MM, cycles, params.as_dict(), traj)


def _prediction(model: str, per_cycle_cm: list[float], err_cm: float, body_mm: float,
                res: LocomotionResult | None = None) -> Prediction:
    mm = [v * CM_TO_MM for v in per_cycle_cm]
    return Prediction(model, mm, [v / body_mm for v in mm], err_cm * CM_TO_MM,
                      list(res.notes) if res else [], list(res.warnings) if res else [])


def _per_cycle(res: LocomotionResult, bounds: np.ndarray) -> list[float]:
    """Foot travel over each [bounds[i], bounds[i+1]] (the trajectory holds every leg end,
    so cycle bounds that are knots are exact)."""
    x = np.interp(bounds, res.t_s, res.foot_x_cm)
    return [float(v) for v in np.diff(x)]


def _first_cycle(gait: Gait, period_s: float) -> Gait:
    """The knots of a run's first period (its end is a knot: commanded_actuation puts one at
    every cycle bound)."""
    n = int(np.searchsorted(gait.t_s, gait.t_s[0] + period_s, side="right"))
    return Gait.from_samples(gait.t_s[:n], gait.a_left[:n], gait.a_right[:n], gait.name)


def _samples(gait: Gait, extra: dict) -> dict:
    step = max(1, math.ceil(gait.t_s.size / JSON_SAMPLES))
    keep = np.r_[np.arange(0, gait.t_s.size, step), gait.t_s.size - 1]
    keep = np.unique(keep)
    return {"t_s": gait.t_s[keep].tolist(), "a_left": gait.a_left[keep].tolist(),
            "a_right": gait.a_right[keep].tolist(),
            "peak": [float(gait.a_left.max()), float(gait.a_right.max())], **extra}


def _sma(params: RobotParams) -> dict:
    """The coils' model and its parameters (the thermal model's as (left, right) pairs)."""
    if params.sma_model == "thermal":
        return {"model": "thermal", "gain_left": params.gain_left,
                "gain_right": params.gain_right,
                **{n.removeprefix("sma_thermal_"): list(getattr(params, n))
                   for n in THERMAL_FIELDS}}
    return {"model": "lag", "gain_left": params.gain_left, "gain_right": params.gain_right,
            "tau_heat_s": params.sma_tau_heat_s, "tau_cool_s": params.sma_tau_cool_s,
            "duty_saturation": params.sma_duty_saturation}


def _feasible(loc: Locomotion, gait: Gait) -> None:
    """Every knot of the gait is a shape the robot can take (a clear error otherwise)."""
    try:
        loc.shape.delta_lambda(gait.a_left, gait.a_right)
    except InfeasibleActuation as exc:
        raise GaitError(f"the gait reaches an actuation the robot cannot take: {exc}") from None
