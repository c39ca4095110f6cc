"""The actuator half of identification: the SMA coils' response fitted to the measured A(t).

Two models (model/sma.py), each fitted by weighted least squares (scipy's trust-region
reflective `least_squares`, residuals (A_model - A_measured) / σ_fit on the training frames,
the model run over the whole session so that heat carries from cycle to cycle):

* the first-order lag as the calibration holds it: each side's gain, one heating and one
  cooling time constant for both coils (fitted jointly on both sides), and the duty
  saturation scale when the sessions hold two or more duty levels (one level cannot separate
  it from the gain: it is then kept from the base calibration and said so);
* the thermal model with hysteresis, each side on its own: gain, thermal time constant, the
  heating window and the cooling window (and the power exponent of the duty with two or more
  duty levels, else 1: Joule heating), from several starts (a scrambled Sobol set and the base
  calibration's values) through a task map, serial or on a cluster alike.

Held out: the last third of each session's cycles (rounded; at least one cycle when a session
has two or more), or the last third of the time of a one-cycle session. The models are
compared there (RMS error and χ² per frame) and by an information criterion on the training
frames (BIC = χ² + k ln n, AIC = χ² + 2k; σ known, so χ² is -2 log L up to a constant); the
thermal model is chosen only when it is better on both, else the lag (the simpler model is
kept unless the data show the richer one predicts better).

Uncertainty: the Jacobian of the weighted residuals at the solution, in the physical
parameters (central differences), scaled to each parameter's size; its singular values give
the condition number and the flat directions (a combination of parameters that a 50% move
changes χ² by less than 1); the covariance is its inverse, scaled by the reduced χ² where that
exceeds 1 (a model that does not fit to σ). A parameter whose σ exceeds half its size, or that
loads a flat direction, is reported as not determined by the data; one that the fit pushes
against a constraint (the cooling window's edges) is reported at its bound, its σ not a
regular estimate.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares
from scipy.stats import qmc

from ...jsonable import no_json
from ...model.kernels import lag_response, thermal_response
from ...model.params import THERMAL_FIELDS, RobotParams
from ...model.sma import response
from ...progress import SILENT, Progress
from ..taskmap import SerialMap, TaskMap
from .sessions import SessionData

SIDES = ("left", "right")
LAG, THERMAL = "lag", "thermal"
#: a duty held this long (s) at one level is a plateau (the levels say what is observable)
PLATEAU_S = 0.3
#: the thermal model's physical parameters per side, and their unit and size floor (the
#: scale below which a parameter's σ is judged against the floor, not its value)
THERMAL_NAMES = ("gain", "tau_s", "power", "heat_start", "heat_finish", "cool_start",
                 "cool_finish")
UNITS = {"gain": "", "tau_s": "s", "power": "", "heat_start": "", "heat_finish": "",
         "cool_start": "", "cool_finish": "", "gain_left": "", "gain_right": "",
         "tau_heat_s": "s", "tau_cool_s": "s", "duty_saturation": ""}
FLOOR = {"gain": 0.05, "tau_s": 0.05, "power": 0.1, "heat_start": 0.05, "heat_finish": 0.05,
         "cool_start": 0.05, "cool_finish": 0.05, "gain_left": 0.05, "gain_right": 0.05,
         "tau_heat_s": 0.05, "tau_cool_s": 0.05, "duty_saturation": 0.05}
#: a parameter with σ above this share of its size is not determined
UNDETERMINED = 0.5


# -- the data of the fits -----------------------------------------------------------------------
@dataclass(frozen=True)
class SideSeries:
    """One coil's data in one session, ready for the kernels: the duty as steps (each run of
    milliseconds at one duty one step, cut at the grid points the frames lie between: exact,
    and ten times fewer steps than milliseconds) and, per fitted frame, its A and σ, whether
    it is held out, and where it lies between two step ends."""

    duty: np.ndarray            # (n_steps,) 0..1, contiguous
    dt_s: np.ndarray            # (n_steps,) each step's length
    t_s: np.ndarray
    a: np.ndarray
    sigma: np.ndarray
    held: np.ndarray            # bool per frame
    lo: np.ndarray              # frame k lies between step ends lo[k] and lo[k] + 1 ...
    w: np.ndarray               # ... at fraction w[k]

    @classmethod
    def of(cls, s: SessionData, side: int, held: np.ndarray) -> SideSeries:
        duty = s.duty[:, side]
        m = duty.size
        pos = (s.t_s - s.duty_start_s) / s.dt_s
        i0 = np.clip(np.floor(pos).astype(np.int64), 0, m - 1)
        # the grid points (ms boundaries, 0..m) where a step must end: duty changes, frames
        cuts = np.unique(np.concatenate([[0, m], np.flatnonzero(np.diff(duty)) + 1, i0,
                                         i0 + 1]))
        steps = np.diff(cuts)
        lo = np.searchsorted(cuts, i0)
        assert np.all(cuts[lo + 1] == i0 + 1)
        return cls(np.ascontiguousarray(duty[cuts[:-1]]), steps * s.dt_s, s.t_s,
                   s.a[:, side].copy(), s.sigma_a[:, side].copy(), held, lo,
                   np.clip(pos - i0, 0.0, 1.0))

    def at_frames(self, ends: np.ndarray) -> np.ndarray:
        """A model's values at the step ends (n_steps + 1,) at the frames (linear within the
        millisecond)."""
        return ends[self.lo] * (1.0 - self.w) + ends[self.lo + 1] * self.w


def lag_at_frames(series: SideSeries, gain: float, d_sat: float, tau_heat_s: float,
                  tau_cool_s: float) -> np.ndarray:
    out = np.empty(series.duty.size + 1)
    lag_response(series.duty, series.dt_s, gain, d_sat, tau_heat_s, tau_cool_s, 0.0, out)
    return series.at_frames(out)


def thermal_at_frames(series: SideSeries, gain: float, tau_s: float, power: float,
                      heat_start: float, heat_finish: float, cool_start: float,
                      cool_finish: float) -> np.ndarray:
    out = np.empty(series.duty.size + 1)
    thermal_response(series.duty, series.dt_s, gain, tau_s, power, heat_start, heat_finish,
                     cool_start, cool_finish, 0.0, 0.0, out)
    return series.at_frames(out)


def plateau_levels(sessions: Sequence[SessionData], side: int) -> list[int]:
    """The distinct non-zero duties (permille) held PLATEAU_S or longer on a side."""
    levels: set[int] = set()
    n_min = int(PLATEAU_S / 1e-3)
    for s in sessions:
        d = np.rint(s.duty[:, side] * 1000).astype(int)
        edges = np.flatnonzero(np.diff(d)) + 1
        starts = np.r_[0, edges]
        ends = np.r_[edges, d.size]
        levels |= {int(d[a]) for a, b in zip(starts, ends, strict=True)
                   if d[a] > 0 and b - a >= n_min}
    return sorted(levels)


def holdout(sessions: Sequence[SessionData]) -> tuple[list[np.ndarray], str]:
    """The held-out frames of each session and how they were chosen, in words."""
    held, parts = [], []
    for s in sessions:
        n = s.complete_cycles
        k = int(round(n / 3.0))
        if k >= 1 and n >= 2:
            t_cut = float(s.cycle_bounds_s[n - k])
            parts.append(f"{s.path.name}: cycles {n - k + 1}-{n} of {n}" if k > 1 else
                         f"{s.path.name}: cycle {n} of {n}")
        else:
            t0, t1 = s.span_s
            t_cut = t0 + 2.0 / 3.0 * (t1 - t0)
            parts.append(f"{s.path.name}: the last third of its time (from {t_cut:.1f} s; "
                         f"{n} cycle(s): record 3 or more to hold out whole cycles)")
        held.append(s.t_s >= t_cut)
    return held, "; ".join(parts)


# -- one least-squares start (a task-map cell) ---------------------------------------------------
@dataclass(frozen=True)
class FitCase:
    """One start of one problem: the lag on both sides, or the thermal model of one side."""

    model: str
    side: int                                   # the thermal model's side; -1 for the lag
    series: tuple[tuple[SideSeries, ...], ...]  # per side fitted (lag: both), per session
    x0: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    fixed: tuple[tuple[str, float], ...]        # parameters held (d_sat, power)


@dataclass(frozen=True)
class StartResult:
    x: tuple[float, ...]
    cost: float                                 # 0.5 * chi^2 on the training frames
    nfev: int
    message: str


def _lag_phys(x: np.ndarray, fixed: dict, side: int = -1) -> dict[str, float]:
    """Fit coordinates -> physical: both sides (gain_left, gain_right, tau_heat, tau_cool,
    [d]) or one side's own lag (gain, tau_heat, tau_cool, [d])."""
    if side < 0:
        p = {"gain_left": x[0], "gain_right": x[1], "tau_heat_s": x[2], "tau_cool_s": x[3]}
        p["duty_saturation"] = x[4] if x.size > 4 else fixed["duty_saturation"]
    else:
        p = {("gain_left", "gain_right")[side]: x[0], "tau_heat_s": x[1], "tau_cool_s": x[2]}
        p["duty_saturation"] = x[3] if x.size > 3 else fixed["duty_saturation"]
    return {k: float(v) for k, v in p.items()}


def _thermal_phys(x: np.ndarray, fixed: dict) -> dict[str, float]:
    """Fit coordinates -> physical: (gain, tau, [power], heat_start, width, q, rho) with
    heat_finish = heat_start + width, cool_finish = heat_start (1 - q), cool_start =
    cool_finish + rho (heat_finish - cool_finish): box bounds keep the loop a loop."""
    if "power" in fixed:
        gain, tau, hs, wh, q, rho = x
        power = fixed["power"]
    else:
        gain, tau, power, hs, wh, q, rho = x
    hf = hs + wh
    cf = hs * (1.0 - q)
    cs = cf + rho * (hf - cf)
    return {"gain": float(gain), "tau_s": float(tau), "power": float(power),
            "heat_start": float(hs), "heat_finish": float(hf), "cool_start": float(cs),
            "cool_finish": float(cf)}


def _thermal_coords(p: dict[str, float], fit_power: bool) -> list[float]:
    hs, hf, cs, cf = p["heat_start"], p["heat_finish"], p["cool_start"], p["cool_finish"]
    q = 1.0 - cf / hs if hs > 0 else 0.0
    rho = (cs - cf) / (hf - cf)
    return [p["gain"], p["tau_s"], *([p["power"]] if fit_power else []), hs, hf - hs, q, rho]


def _predict(model: str, side_series: Sequence[SideSeries], phys: dict[str, float],
             side: int) -> list[np.ndarray]:
    if model == LAG:
        g = phys[("gain_left", "gain_right")[side]]
        return [lag_at_frames(s, g, phys["duty_saturation"], phys["tau_heat_s"],
                              phys["tau_cool_s"]) for s in side_series]
    return [thermal_at_frames(s, *(phys[n] for n in THERMAL_NAMES)) for s in side_series]


def _phys(case: FitCase, x: np.ndarray) -> dict[str, float]:
    fixed = dict(case.fixed)
    return _lag_phys(x, fixed, case.side) if case.model == LAG else _thermal_phys(x, fixed)


def residuals_of(case: FitCase, phys: dict[str, float], held: bool = False) -> np.ndarray:
    """The weighted residuals of a problem's training frames (or its held-out frames)."""
    out = []
    sides = (0, 1) if case.side < 0 else (case.side,)
    for j, side in enumerate(sides):
        for s, m in zip(case.series[j], _predict(case.model, case.series[j], phys, side),
                        strict=True):
            keep = s.held if held else ~s.held
            out.append((m[keep] - s.a[keep]) / s.sigma[keep])
    return np.concatenate(out) if out else np.zeros(0)


def fit_start(case: FitCase) -> StartResult:
    """One least-squares run from case.x0 (a top-level function of a picklable case: a task
    map may run it anywhere)."""
    def fun(x):
        return residuals_of(case, _phys(case, x))
    r = least_squares(fun, np.asarray(case.x0, float), bounds=(case.lower, case.upper),
                      method="trf", x_scale="jac", xtol=1e-10, ftol=1e-10, gtol=1e-10,
                      max_nfev=200 * len(case.x0))
    return StartResult(tuple(float(v) for v in r.x), float(r.cost), int(r.nfev), str(r.message))


# -- results ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class Estimate:
    name: str
    side: str               # "left", "right" or "both"
    value: float
    sigma: float            # 1-σ (NaN where not a regular estimate)
    unit: str
    #: "determined", "not determined" (σ > half its size or a flat direction), "at bound"
    #: (pushed against a constraint) or "fixed" (held at the base calibration's value)
    status: str

    def text(self) -> str:
        unit = f" {self.unit}" if self.unit else ""
        value = 0.0 if abs(self.value) < 1e-12 else self.value  # a bound's rounding
        if self.status == "fixed":
            return f"{self.name} = {value:.4g}{unit} (fixed)"
        sig = f" ± {self.sigma:.2g}" if math.isfinite(self.sigma) else ""
        tail = "" if self.status == "determined" else f" ({self.status})"
        return f"{self.name} = {value:.4g}{sig}{unit}{tail}"


@dataclass(frozen=True)
class SideScore:
    side: str
    train_rms: float
    train_chi2: float       # per training frame
    heldout_rms: float
    heldout_chi2: float     # per held-out frame (1 where the model fits to σ)
    n_train: int
    n_heldout: int


@dataclass(frozen=True)
class ModelFit:
    model: str
    estimates: list[Estimate]
    chi2: float             # on the training frames
    n: int                  # training frames (both sides)
    k: int                  # fitted parameters
    scores: list[SideScore]
    #: per problem (the lag: one; the thermal model: each side), the scaled Jacobian's
    condition: list[float]
    flat: list[str]         # the flat directions, in words
    starts: int             # least-squares starts, all problems
    at_best: int            # starts that reached the best cost (within 1e-6 relative)
    notes: list[str]
    params: RobotParams = no_json()

    @property
    def chi2_red(self) -> float:
        return self.chi2 / max(self.n - self.k, 1)

    @property
    def aic(self) -> float:
        return self.chi2 + 2 * self.k

    @property
    def bic(self) -> float:
        return self.chi2 + self.k * math.log(max(self.n, 1))

    @property
    def heldout_rms(self) -> float:
        return _pooled(self.scores)

    @property
    def heldout_chi2(self) -> float:
        n = sum(s.n_heldout for s in self.scores)
        return sum(s.heldout_chi2 * s.n_heldout for s in self.scores) / max(n, 1)


def _pooled(scores: Sequence[SideScore]) -> float:
    n = sum(s.n_heldout for s in scores)
    return math.sqrt(sum(s.heldout_rms ** 2 * s.n_heldout for s in scores) / max(n, 1))


@dataclass(frozen=True)
class ActuatorResult:
    lag: ModelFit
    thermal: ModelFit
    #: the base calibration's own model on the same frames (the "before")
    base: list[SideScore]
    base_model: str
    chosen: str
    reason: str
    heldout: str            # which frames were held out, in words
    duty_levels: list[list[int]]  # the plateau duties (permille) of each side
    notes: list[str] = field(default_factory=list)

    @property
    def fit(self) -> ModelFit:
        return self.lag if self.chosen == LAG else self.thermal

    @property
    def base_heldout_rms(self) -> float:
        return _pooled(self.base)


def score(params: RobotParams, sessions: Sequence[SessionData],
          held: Sequence[np.ndarray]) -> list[SideScore]:
    """How a calibration's actuator (its own model, through model/sma.py) predicts the
    measured A of each side on the training and on the held-out frames."""
    out = []
    preds = []
    for s in sessions:
        a = response(params, s.duty, s.dt_s).a
        grid_t = s.duty_start_s + np.arange(a.shape[0]) * s.dt_s
        preds.append(np.stack([np.interp(s.t_s, grid_t, a[:, k]) for k in (0, 1)], axis=1))
    for side, name in enumerate(SIDES):
        r = [(p[:, side] - s.a[:, side], s.sigma_a[:, side], h)
             for p, s, h in zip(preds, sessions, held, strict=True)]
        tr = np.concatenate([e[~h] for e, _, h in r])
        ts = np.concatenate([sg[~h] for _, sg, h in r])
        he = np.concatenate([e[h] for e, _, h in r])
        hs = np.concatenate([sg[h] for _, sg, h in r])
        out.append(SideScore(name, _rms(tr), _chi2(tr, ts), _rms(he), _chi2(he, hs),
                             int(tr.size), int(he.size)))
    return out


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e ** 2))) if e.size else float("nan")


def _chi2(e: np.ndarray, sigma: np.ndarray) -> float:
    """χ² per frame."""
    return float(np.mean((e / sigma) ** 2)) if e.size else float("nan")


# -- uncertainty ------------------------------------------------------------------------------
@dataclass(frozen=True)
class _Uncertainty:
    sigma: dict[str, float]
    undetermined: set[str]
    condition: float
    flat: list[str]


def _uncertainty(case: FitCase, phys: dict[str, float], free: Sequence[str],
                 chi2_red: float, label: str) -> _Uncertainty:
    """σ of the free physical parameters from the weighted residuals' Jacobian (central
    differences), its condition number and flat directions (see the module docstring)."""
    base = residuals_of(case, phys)
    scale = np.array([max(abs(phys[n]), FLOOR[n]) for n in free])
    cols = []
    for n, sc in zip(free, scale, strict=True):
        h = 1e-5 * sc
        up, dn = dict(phys), dict(phys)
        up[n] += h
        dn[n] -= h
        cols.append((residuals_of(case, up) - residuals_of(case, dn)) / (2 * h) * sc)
    if not cols or base.size == 0:
        return _Uncertainty({}, set(), float("nan"), [])
    j = np.stack(cols, axis=1)
    _, s, vt = np.linalg.svd(j, full_matrices=False)
    cond = float(s[0] / s[-1]) if s[-1] > 0 else float("inf")
    inflate = max(1.0, chi2_red)
    flat, undetermined = [], set()
    with np.errstate(divide="ignore"):
        spread = np.where(s > 0, math.sqrt(inflate) / s, np.inf)  # 1-σ along each direction
    for i in np.flatnonzero(spread > UNDETERMINED):
        v = vt[i]
        names = [f"{free[k]} {v[k]:+.2f}" for k in np.argsort(-np.abs(v)) if abs(v[k]) >= 0.3]
        undetermined |= {free[k] for k in range(len(free)) if abs(v[k]) >= 0.3}
        flat.append(f"{label}: " + ", ".join(names) + f" (1-σ along it: {spread[i]:.2g} of "
                    "their size)")
    good = s > s[0] * 1e-12
    cov = (vt[good].T / s[good] ** 2) @ vt[good] * inflate
    sig = np.sqrt(np.clip(np.diag(cov), 0, None)) * scale
    sigma = {}
    for k, n in enumerate(free):
        bad = not good.all() and np.any(np.abs(vt[~good][:, k]) > 1e-3)
        sigma[n] = float("inf") if bad else float(sig[k])
        if sigma[n] > UNDETERMINED * scale[k]:
            undetermined.add(n)
    return _Uncertainty(sigma, undetermined, cond, flat)


def _at_bounds(case: FitCase, x: np.ndarray, names: Sequence[str]) -> set[str]:
    """The physical parameters a fit coordinate at its bound pins (thermal: q at 0 puts
    cool_finish at heat_start, q at 1 at 0; rho at 1 puts cool_start at heat_finish)."""
    lo, hi = np.asarray(case.lower), np.asarray(case.upper)
    tol = 1e-6 * np.maximum(hi - lo, 1e-9)
    pinned = set()
    for k, name in enumerate(names):
        if x[k] - lo[k] <= tol[k] or hi[k] - x[k] <= tol[k]:
            pinned.add({"q": "cool_finish", "rho": "cool_start", "width": "heat_finish"}
                       .get(name, name))
    if "heat_start" in pinned:  # at 0: the cooling window's foot with it (0 <= it <= 0)
        pinned.add("cool_finish")
    return pinned


# -- the two models ---------------------------------------------------------------------------
def _best(results: Sequence[StartResult]) -> tuple[StartResult, int]:
    best = min(results, key=lambda r: r.cost)
    same = sum(1 for r in results if r.cost <= best.cost * (1 + 1e-6) + 1e-12)
    return best, same


def fit_lag(series: tuple[tuple[SideSeries, ...], tuple[SideSeries, ...]], base: RobotParams,
            fit_saturation: bool, task_map: TaskMap, progress: Progress
            ) -> tuple[dict[str, float], list[Estimate], int, int, float, list[str], int,
                       list[str]]:
    """The lag on both sides, its time constants shared as the calibration holds them, and
    each side's own as a check: (values, estimates, k, starts, condition, flat, at_best,
    notes)."""
    x0 = [base.gain_left, base.gain_right, base.sma_tau_heat_s, base.sma_tau_cool_s]
    lower, upper = [1e-3, 1e-3, 1e-3, 1e-3], [5.0, 5.0, 100.0, 100.0]
    if fit_saturation:
        x0.append(base.sma_duty_saturation)
        lower.append(1e-2)
        upper.append(100.0)
    fixed = () if fit_saturation else (("duty_saturation", base.sma_duty_saturation),)
    starts = []
    for f_heat, f_cool in ((1.0, 1.0), (0.3, 0.3), (3.0, 3.0), (0.5, 2.0)):
        x = list(x0)
        x[2] = min(max(x0[2] * f_heat, 2e-3), 50.0)
        x[3] = min(max(x0[3] * f_cool, 2e-3), 50.0)
        starts.append(FitCase(LAG, -1, series, tuple(x), tuple(lower), tuple(upper), fixed))
    results = task_map.map(fit_start, starts, progress, "lag fits")
    best, same = _best(results)
    case = starts[0]
    phys = _lag_phys(np.asarray(best.x), dict(fixed))
    free = ["gain_left", "gain_right", "tau_heat_s", "tau_cool_s"] + (
        ["duty_saturation"] if fit_saturation else [])
    n = residuals_of(case, phys).size
    unc = _uncertainty(case, phys, free, 2 * best.cost / max(n - len(free), 1), "lag")
    pinned = _at_bounds(case, np.asarray(best.x), free)
    est = []
    for name in ["gain_left", "gain_right", "tau_heat_s", "tau_cool_s", "duty_saturation"]:
        if name not in free:
            est.append(Estimate(name, "both", phys[name], float("nan"), UNITS[name], "fixed"))
            continue
        status = "at bound" if name in pinned else (
            "not determined" if name in unc.undetermined else "determined")
        side = {"gain_left": "left", "gain_right": "right"}.get(name, "both")
        est.append(Estimate(name, side, phys[name], unc.sigma.get(name, float("nan")),
                            UNITS[name], status))
    notes = _lag_sides(series, phys, fixed, lower, upper, task_map, progress)
    return phys, est, len(free), len(starts), unc.condition, unc.flat, same, notes


def _lag_sides(series, joint: dict[str, float], fixed, lower, upper,
               task_map: TaskMap, progress: Progress) -> list[str]:
    """Each side's own lag, from the joint fit: whether one pair of time constants (as the
    calibration holds it) serves both coils, in words."""
    cases = []
    for side in (0, 1):
        gain = joint[("gain_left", "gain_right")[side]]
        x0 = [gain, joint["tau_heat_s"], joint["tau_cool_s"]]
        lo, hi = [lower[side], lower[2], lower[3]], [upper[side], upper[2], upper[3]]
        if len(lower) > 4:
            x0.append(joint["duty_saturation"])
            lo.append(lower[4])
            hi.append(upper[4])
        cases.append(FitCase(LAG, side, (series[side],), tuple(x0), tuple(lo), tuple(hi),
                             fixed))
    results = task_map.map(fit_start, cases, progress, "lag per side")
    own = []
    for side, (case, r) in enumerate(zip(cases, results, strict=True)):
        phys = _lag_phys(np.asarray(r.x), dict(fixed), side)
        free = [("gain_left", "gain_right")[side], "tau_heat_s", "tau_cool_s"] + (
            ["duty_saturation"] if len(case.x0) > 3 else [])
        n = residuals_of(case, phys).size
        unc = _uncertainty(case, phys, free, 2 * r.cost / max(n - len(free), 1),
                           f"lag {SIDES[side]}")
        own.append((phys, unc.sigma))
    parts, worst = [], 0.0
    for name in ("tau_heat_s", "tau_cool_s"):
        (a, sa), (b, sb) = ((p[name], sg.get(name, math.inf)) for p, sg in own)
        z = abs(a - b) / math.hypot(sa, sb) if math.isfinite(math.hypot(sa, sb)) else 0.0
        worst = max(worst, z)
        parts.append(f"{name} {a:.4g} ± {sa:.2g} (left) and {b:.4g} ± {sb:.2g} (right)")
    verdict = ("they agree (within 2σ): one pair serves both coils" if worst <= 2 else
               f"they differ by {worst:.1f}σ: the calibration's lag holds one pair (the joint "
               "fit above, written); the thermal model is fitted per side")
    return [f"each side's own lag: {'; '.join(parts)}: {verdict}"]


def _thermal_starts(series: tuple[SideSeries, ...], side: int, base: RobotParams,
                    fit_power: bool, n_starts: int, seed: int) -> list[FitCase]:
    peak = max(float(np.max(s.duty)) for s in series)
    a_top = max(float(np.percentile(s.a, 99)) for s in series)
    base_p = {n: (getattr(base, f)[side] if f else (base.gain_left, base.gain_right)[side])
              for n, f in zip(THERMAL_NAMES, ("",) + THERMAL_FIELDS, strict=True)}
    power = base_p["power"] if fit_power else 1.0
    theta_top = peak ** power
    lower = [1e-3, 1e-2] + ([0.3] if fit_power else []) + [0.0, 1e-3, 0.0, 1e-3]
    upper = [5.0, 30.0] + ([3.0] if fit_power else []) + [1.5, 2.0, 1.0, 1.0]
    fixed = () if fit_power else (("power", 1.0),)
    x0s = [_thermal_coords(base_p, fit_power)]
    m = max(0, math.ceil(math.log2(max(n_starts - 1, 1))))
    sob = qmc.Sobol(5, scramble=True, seed=seed + 7919 * side).random_base2(m)
    for u in sob[:max(n_starts - 1, 0)]:
        tau = 0.1 * 50.0 ** u[0]                       # 0.1 .. 5 s
        hs = 0.6 * theta_top * u[1]
        wh = theta_top * (0.05 + 0.9 * u[2]) * (1.0 - hs / theta_top) + 1e-3
        f_top = min(1.0, (theta_top - hs) / wh)
        gain = max(a_top, 1e-2) / max(f_top, 0.05)
        x0s.append([gain, tau] + ([power] if fit_power else []) +
                   [hs, wh, u[3], 0.05 + 0.95 * u[4]])
    out = []
    for x in x0s:
        x = [min(max(v, lo + 1e-9 * (hi - lo)), hi - 1e-9 * (hi - lo))
             for v, lo, hi in zip(x, lower, upper, strict=True)]
        out.append(FitCase(THERMAL, side, (series,), tuple(x), tuple(lower), tuple(upper),
                           fixed))
    return out


def fit_thermal(series: tuple[tuple[SideSeries, ...], tuple[SideSeries, ...]],
                base: RobotParams, fit_power: tuple[bool, bool], n_starts: int, seed: int,
                task_map: TaskMap, progress: Progress):
    """The thermal model of each side, multi-start: (values per side, estimates, k, starts,
    conditions, flat, at_best)."""
    cases = [c for side in (0, 1) for c in
             _thermal_starts(series[side], side, base, fit_power[side], n_starts, seed)]
    results = task_map.map(fit_start, cases, progress, "thermal fits")
    values, est, conds, flat = [], [], [], []
    k = starts = same_total = 0
    for side in (0, 1):
        mine = [(c, r) for c, r in zip(cases, results, strict=True) if c.side == side]
        best, same = _best([r for _, r in mine])
        case = next(c for c, r in mine if r is best)
        phys = _thermal_phys(np.asarray(best.x), dict(case.fixed))
        coord_names = ["gain", "tau_s"] + (["power"] if fit_power[side] else []) + [
            "heat_start", "width", "q", "rho"]
        pinned = _at_bounds(case, np.asarray(best.x), coord_names)
        free = [n for n in THERMAL_NAMES if (n != "power" or fit_power[side])
                and n not in pinned]
        n = residuals_of(case, phys).size
        kk = len(coord_names)
        unc = _uncertainty(case, phys, free, 2 * best.cost / max(n - kk, 1), SIDES[side])
        for name in THERMAL_NAMES:
            if name == "power" and not fit_power[side]:
                est.append(Estimate(name, SIDES[side], phys[name], float("nan"), "", "fixed"))
                continue
            status = "at bound" if name in pinned else (
                "not determined" if name in unc.undetermined else "determined")
            est.append(Estimate(name, SIDES[side], phys[name],
                                unc.sigma.get(name, float("nan")), UNITS[name], status))
        values.append(phys)
        conds.append(unc.condition)
        flat += unc.flat
        k += kk
        starts += len(mine)
        same_total += same
    return values, est, k, starts, conds, flat, same_total


def lag_params(base: RobotParams, v: dict[str, float]) -> RobotParams:
    return base.replace(sma_model=LAG, gain_left=v["gain_left"], gain_right=v["gain_right"],
                        sma_tau_heat_s=v["tau_heat_s"], sma_tau_cool_s=v["tau_cool_s"],
                        sma_duty_saturation=v["duty_saturation"])


def thermal_params(base: RobotParams, sides: Sequence[dict[str, float]]) -> RobotParams:
    pairs = {f: (sides[0][n], sides[1][n]) for f, n in zip(THERMAL_FIELDS, THERMAL_NAMES[1:],
                                                            strict=True)}
    return base.replace(sma_model=THERMAL, gain_left=sides[0]["gain"],
                        gain_right=sides[1]["gain"], **pairs)


def identify_actuator(sessions: Sequence[SessionData], base: RobotParams,
                      task_map: TaskMap | None = None, progress: Progress = SILENT,
                      starts: int = 8, seed: int = 0) -> ActuatorResult:
    """Both models fitted to the sessions' training frames, scored on the held-out ones, the
    better chosen (see the module docstring)."""
    task_map = task_map or SerialMap()
    held, held_text = holdout(sessions)
    series = tuple(tuple(SideSeries.of(s, side, h) for s, h in zip(sessions, held, strict=True))
                   for side in (0, 1))
    levels = [plateau_levels(sessions, side) for side in (0, 1)]
    notes = []
    multi = [len(lv) >= 2 for lv in levels]
    if not any(multi):
        notes.append(f"one duty level ({', '.join(str(v) for lv in levels for v in lv[:1])} ‰"
                     "): the lag's duty saturation scale and the thermal model's power "
                     "exponent are not observable (each trades against the gain): kept at the "
                     "base calibration's saturation and at power 1 (Joule heating); record "
                     "gaits at two or more duties to fit them")
    lag_v, lag_est, lag_k, lag_starts, lag_cond, lag_flat, lag_same, lag_notes = fit_lag(
        (series[0], series[1]), base, any(multi), task_map, progress)
    lag_rp = lag_params(base, lag_v)
    th_v, th_est, th_k, th_starts, th_cond, th_flat, th_same = fit_thermal(
        (series[0], series[1]), base, (multi[0], multi[1]), starts, seed, task_map, progress)
    th_rp = thermal_params(base, th_v)
    fits = []
    for model, rp, est, k, cond, flat, n_st, same, fit_notes in (
            (LAG, lag_rp, lag_est, lag_k, [lag_cond], lag_flat, lag_starts, lag_same,
             lag_notes),
            (THERMAL, th_rp, th_est, th_k, th_cond, th_flat, th_starts, th_same, [])):
        sc = score(rp, sessions, held)
        chi2 = sum(s.train_chi2 * s.n_train for s in sc)
        n = sum(s.n_train for s in sc)
        fits.append(ModelFit(model, est, chi2, n, k, sc, cond, flat, n_st, same, fit_notes,
                             rp))
    lag, thermal = fits
    base_scores = score(base, sessions, held)
    chosen, reason = choose(lag, thermal)
    return ActuatorResult(lag, thermal, base_scores, base.sma_model, chosen, reason, held_text,
                          levels, notes)


def choose(lag: ModelFit, thermal: ModelFit) -> tuple[str, str]:
    """The thermal model where it predicts the held-out frames better and its information
    criterion is lower; else the lag. Returns (model, why)."""
    d_bic = thermal.bic - lag.bic
    ho = (f"held-out RMS {thermal.heldout_rms:.2e} (thermal) vs {lag.heldout_rms:.2e} (lag), "
          f"χ² per frame {thermal.heldout_chi2:.3g} vs {lag.heldout_chi2:.3g}")
    crit = f"BIC {'lower' if d_bic < 0 else 'higher'} by {abs(d_bic):.1f} for the thermal model"
    if thermal.heldout_chi2 < lag.heldout_chi2 and d_bic < 0:
        return THERMAL, f"the thermal model predicts the held-out cycles better ({ho}) and " \
                        f"its {crit} ({thermal.k} parameters against {lag.k})"
    why = "does not predict the held-out cycles better" if \
        thermal.heldout_chi2 >= lag.heldout_chi2 else \
        "predicts the held-out cycles better, but not by enough to pay for its extra " \
        "parameters"
    return LAG, f"the thermal model {why} ({ho}; {crit}; {thermal.k} parameters against " \
                f"{lag.k})"
