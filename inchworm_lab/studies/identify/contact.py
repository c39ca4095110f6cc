"""The contact and friction half of identification (issue 20): f_GND, c_min, the μ ratio, the
absolute μ where the dynamics make it observable and the friction law, from the measured A(t)
and the body's pose over time.

**What is compared.** The model (model/locomotion.py) is driven by the A(t) the camera measured
(`Gait.from_samples` through the fitted frames, linear between them) and predicts the left
foot's x at every fitted frame; the camera measured it (the shape fit's pose, with its σ).
Given the measured A, the right foot and the centre of mass are the left foot plus S(A) and
CoM_x(A) of the same shape, so they carry no information the left foot does not: one foot's
residual is the whole of it (both feet would count it twice). Each session's start position
is unknown, one offset per session, solved in closed form (the weighted mean) inside every
residual evaluation, and counted as a parameter.

**Three candidate models**, each fitted by weighted least squares (residuals (x_model -
x_measured) / σ on the training frames; the model runs over the whole session from rest at
its first frame, so the held-out cycles start from the state the model carried there):

* viscous friction, dynamic (inertia kept): f_GND, c_min, μ_high and the ratio μ_low/μ_high;
* viscous friction, quasi-static (m → 0): f_GND, c_min and the ratio; under this model the
  motion depends on the ratio only (docs/model.md §3), so the absolute μ is kept from the
  base calibration and named not identifiable;
* Coulomb-type friction, dynamic: f_GND, c_min, μ_c,high and the ratio.

The friction law is chosen by the held-out cycles (−2 log L per frame) and the training BIC
(the two dynamic models have the same number of parameters); within the
viscous law the dynamic model, which has one parameter more (the absolute μ), is chosen only
when it is better on both, else the quasi-static one and the absolute μ is "not identifiable
from these data (the motion is quasi-static)". Under the viscous law the dynamic model
depends on μ and the mass only through m/μ: the absolute μ is identified given the
calibration's mass (ρ0 L), which the report states.

**The model's own error from the measured A's noise** (errors in variables): each model is
fitted on the frames' σ, then refitted from there with a covariance of the frames that adds
the spread of 24 predictions at the fit's values, each driven by the measured A redrawn
within its σ (`with_drive_spread`): under the Coulomb law near a tie of the feet's loads
that spread is ~0.1 mm, five times the camera's σ, and mostly a lasting shift. Residuals
are whitened by that covariance's Cholesky factor, the offset is its generalised least-
squares mean, and the comparisons (BIC, held-out frames) use −2 log L = χ² + log det.

**Uncertainty.** The covariance is (JᵀJ)⁻¹ of the weighted residuals' Jacobian (the last
least-squares step's, in the fit coordinates: f_GND and c_min in mm, log10 μ_high, the
ratio) scaled by the reduced χ² where it exceeds 1, and by the residuals' serial correlation
(n / n_eff with n_eff = n (1 - ρ) / (1 + ρ), ρ the lag-1 autocorrelation: a misfit that
lasts several frames, e.g. from the markers' placement or the friction's drift, is not n
independent errors). c_min is where the problem is not regular (near the μ switch the
displacement swings within a few percent of it): its uncertainty comes from a profile of χ²
(the other parameters re-fitted at each point of a grid), the 1-σ and 2-σ intervals where the
scaled Δχ² crosses 1 and 4; an interval that reaches the grid's end is open and c_min is
then "not determined". The μ ratio has a profile over its whole box (RATIO_GRID) and around
the fit: its σ is at least a quarter of the profile's 2-σ interval, and every other
estimate's σ at least a quarter of the range it spans along that interval (the Jacobian's
σ can be many times too narrow where the valley is a shelf, as under the Coulomb law). A
parameter whose σ exceeds half its size (or a floor: 0.1 mm for f_GND, 0.2 mm for c_min,
0.05 for the ratio) is "not determined".

Every least-squares start and every profile point is a picklable case of a top-level
function through the task map (studies/taskmap.py): serial by default, Dask unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.linalg import solve_triangular
from scipy.optimize import least_squares
from scipy.stats import qmc

from ...errors import InchwormError
from ...jsonable import no_json
from ...model.gait import Gait
from ...model.locomotion import Locomotion
from ...model.params import RobotParams
from ...progress import SILENT, Progress
from ...store import load_surrogate
from ..taskmap import SerialMap, TaskMap
from .actuator import Estimate, holdout
from .sessions import SessionData

#: the parameters this half identifies (RobotParams fields)
CONTACT_FIELDS = ("f_gnd_cm", "c_min_cm", "mu_high_g_per_cm_s", "mu_low_g_per_cm_s",
                  "friction_law", "coulomb_mu_high", "coulomb_mu_low")
NOT_IDENTIFIED = "not identified"
IDENTIFIED = "identified"
VISCOUS, COULOMB = "viscous", "coulomb"
DYNAMIC, QUASI_STATIC = "dynamic", "quasi-static"
#: the dynamic solves' ODE tolerance per law (the foot's error about 10 rtol of the distance
#: travelled: 1e-4 mm over a session at 1e-6; the Coulomb law's regularised solve is ~7x
#: dearer, and at 1e-5 its error is ~1e-3 mm, still 20x below the camera's σ of the foot)
RTOL = {VISCOUS: 1e-6, COULOMB: 1e-5}
#: Chebyshev nodes per smooth piece (the twin's: pieces between frames are short)
CHEB_NODES = 12
#: finite-difference step of the Jacobian, in the fit coordinates (absolute, they are O(1)):
#: well above the ODE's error, so the differences are not its noise
DIFF_STEP = 1e-3
#: predictions driven by the measured A redrawn within its σ, for the model's own error
#: from the drive's noise (`with_drive_spread`; the covariance's rank is DRAWS − 1)
DRAWS = 24
#: a residual where the model cannot be solved (a parameter set that fails): a barrier
PENALTY = 1e4
#: a parameter with σ above this share of its size (or floor) is not determined
UNDETERMINED = 0.5
FLOOR = {"f_gnd_mm": 0.1, "c_min_mm": 0.2, "mu_ratio": 0.05, "mu_high": 0.0, "mu_low": 0.0}
NAMES = ("f_gnd_mm", "c_min_mm", "mu_high", "mu_ratio")
#: the fit's box (coordinates: mm, mm, log10 mu_high, ratio), per law for mu_high
LOWER = {"f_gnd_mm": 0.02, "c_min_mm": 0.1, "mu_ratio": 0.02}
UPPER = {"f_gnd_mm": 3.0, "c_min_mm": 8.0, "mu_ratio": 1.0}
LOG_MU_BOX = {VISCOUS: (-0.5, 3.5), COULOMB: (-2.0, 0.7)}
#: where the starts are drawn (besides the base calibration's values)
START_BOX = {"f_gnd_mm": (0.2, 1.2), "c_min_mm": (1.0, 4.0), "mu_ratio": (0.1, 0.6),
             VISCOUS: (0.8, 2.5), COULOMB: (-0.6, 0.3)}
UNIT_MU = {VISCOUS: "g/(cm s)", COULOMB: ""}


# -- the data ---------------------------------------------------------------------------------
@dataclass(frozen=True)
class FootSeries:
    """One session's fitted frames for the contact fit: times (s, strictly increasing), the
    measured A (clipped at 0: the model's drive), the left foot's x and its σ (mm), which are
    held out, and the spans whose displacement is scored (held-out cycles)."""

    name: str
    t_s: np.ndarray
    a: np.ndarray
    x_mm: np.ndarray
    sigma_mm: np.ndarray
    held: np.ndarray
    #: (start, end) s of each held-out cycle (or of the held-out part of a short session)
    spans: tuple[tuple[float, float], ...]
    #: the model's drive: knots (times, A) through the measured A (`drive_knots`)
    drive_t: np.ndarray = field(default_factory=lambda: np.empty(0))
    drive_a: np.ndarray = field(default_factory=lambda: np.empty((0, 2)))

    #: the model's error from the drive's resolution (mm per frame, `with_drive_error`),
    #: added to sigma_mm in quadrature; zeros until estimated
    drive_error_mm: np.ndarray = field(default_factory=lambda: np.empty(0))
    #: the model's prediction error from the measured A's own noise (`with_drive_spread`):
    #: the deviations (K, n) mm of K predictions, each driven by the measured A redrawn
    #: within its σ, from their mean; their covariance is added to the frames' diagonal
    #: one. Empty until estimated (the residuals are then (model − measured) / σ)
    spread_mm: np.ndarray = field(default_factory=lambda: np.empty((0, 0)))
    #: the lower Cholesky factors of that covariance on the training and held-out frames
    #: (set with spread_mm)
    chol: tuple[np.ndarray, np.ndarray] | None = field(default=None, repr=False)

    def frames(self, held: bool) -> np.ndarray:
        return self.held if held else ~self.held

    def with_spread(self, dev: np.ndarray) -> FootSeries:
        """This series with the frames' covariance diag(σ²) + devᵀ dev / (K − 1), dev the
        (K, n) deviations of K predictions from their mean (mm)."""
        dev = np.asarray(dev, float)
        chol = []
        for h in (False, True):
            m = self.frames(h)
            cov = np.diag(self.sigma_mm[m] ** 2) + dev[:, m].T @ dev[:, m] / (len(dev) - 1)
            chol.append(np.linalg.cholesky(cov))
        return replace(self, spread_mm=dev, chol=(chol[0], chol[1]))

    def whiten(self, r: np.ndarray, held: bool = False) -> np.ndarray:
        """Residuals (mm) on the training (or held-out) frames → independent unit-variance
        ones: divided by σ, or L⁻¹ r with L the Cholesky factor of the covariance."""
        if self.chol is None:
            return r / self.sigma_mm[self.frames(held)]
        return solve_triangular(self.chol[int(held)], r, lower=True)

    def logdet(self, held: bool = False) -> float:
        """log det of the residuals' covariance on those frames (mm²): what a model that
        claims a wider error pays in its likelihood."""
        if self.chol is None:
            return float(2.0 * np.sum(np.log(self.sigma_mm[self.frames(held)])))
        return float(2.0 * np.sum(np.log(np.diag(self.chol[int(held)]))))

    @classmethod
    def of(cls, s: SessionData, held: np.ndarray, actuator: RobotParams | None = None,
           density: int = 2) -> FootSeries:
        keep = np.r_[True, np.diff(s.t_s) > 0]
        t = s.t_s[keep]
        sig = np.asarray(s.sigma_foot_x_mm, float)[keep]
        good = np.isfinite(sig) & (sig > 0)
        fill = float(np.median(sig[good])) if good.any() else 0.05
        sig = np.where(good, sig, fill)
        h = held[keep]
        spans = []
        if h.any():
            t_cut = float(t[h][0])
            b = s.cycle_bounds_s
            for b0, b1 in zip(b[:-1], b[1:], strict=True):
                if b0 >= t_cut - 1e-9 and b1 <= t[-1] + 1e-9:
                    spans.append((float(b0), float(b1)))
            if not spans:
                spans.append((t_cut, float(t[-1])))
        a = np.clip(s.a[keep], 0.0, None)
        dt, da = drive_knots(s, t, a, actuator, density)
        return cls(s.path.name, t, a, s.foot_x_mm[keep].copy(), sig, h, tuple(spans), dt, da,
                   np.zeros(t.size))


#: a duty held this long (s) is a plateau: its ends are the corners of A(t)
CORNER_RUN_S = 0.02


def duty_corners(s: SessionData) -> np.ndarray:
    """The times (s) where either coil's duty starts or ends a plateau (a run of one duty
    CORNER_RUN_S or longer): where A(t) has its kinks (heating starts, the current is cut)."""
    out = []
    n_min = max(int(round(CORNER_RUN_S / s.dt_s)), 2)
    for side in (0, 1):
        d = np.rint(s.duty[:, side] * 1000).astype(int)
        edges = np.flatnonzero(np.diff(d)) + 1
        starts, ends = np.r_[0, edges], np.r_[edges, d.size]
        long = (ends - starts) >= n_min
        out += [starts[long], ends[long]]
    k = np.unique(np.concatenate(out)) if out else np.zeros(0, int)
    return s.duty_start_s + k * s.dt_s


def drive_knots(s: SessionData, t: np.ndarray, a: np.ndarray, actuator: RobotParams | None,
                density: int = 2) -> tuple[np.ndarray, np.ndarray]:
    """The A(t) the model is driven by: the measured A at every frame and, between frames, at
    the duty's corners and `density` − 1 points between frames (the mid-points at 2), the
    actuator's response to the duty
    corrected by the measured-minus-actuator difference interpolated from the frames. Through
    the frames alone (linear between them) a 10 fps camera cuts the kinks of A(t) (the
    current cut off: A turns from rising to falling within a frame), which biases what the
    model predicts by several σ of the foot; with the corners and mid-points the drive
    follows the actuator's shape, still passing through every measurement. Without an
    actuator (None): the frames alone."""
    if actuator is None or s.duty.size == 0:
        return t, a
    from ...model.sma import response
    resp = response(actuator, s.duty, s.dt_s).a
    grid = s.duty_start_s + np.arange(resp.shape[0]) * s.dt_s
    inner = [t[:-1] + f * np.diff(t) for f in np.arange(1, density) / density]
    extra = np.concatenate([duty_corners(s), *inner])
    extra = extra[(extra > t[0]) & (extra < t[-1])]
    knots = np.union1d(t, extra)
    model_f = np.stack([np.interp(t, grid, resp[:, k]) for k in (0, 1)], axis=1)
    model_k = np.stack([np.interp(knots, grid, resp[:, k]) for k in (0, 1)], axis=1)
    corr = np.stack([np.interp(knots, t, a[:, k] - model_f[:, k]) for k in (0, 1)], axis=1)
    drive = np.clip(model_k + corr, 0.0, None)
    at_frame = np.isin(knots, t)
    drive[at_frame] = a  # exactly the measurement at the frames (t is sorted, unique)
    return knots, drive


def with_drive_error(s: FootSeries, session: SessionData, held: np.ndarray,
                     params: RobotParams, actuator: RobotParams) -> FootSeries:
    """The series with the model's error from its drive's resolution estimated and added to
    each frame's σ in quadrature: the dynamic viscous model at `params` on this drive against
    the same on a drive twice as dense, the difference (its offset removed) times 4/3 (the
    drive's error is second order in its spacing: the coarser one's is ~4/3 of the
    difference). Where the camera measures the foot to ~1 µm (noise-free rendering, markers
    where the fit assumes them), this error (~10 µm on a 10 fps drive) and not the camera's
    is what the fit must not take for signal."""
    dense = FootSeries.of(session, held, actuator, density=4)
    try:
        fine = predict_mm(params, DYNAMIC, dense)
        coarse = predict_mm(params, DYNAMIC, s)
    except (InchwormError, ValueError):
        return s
    d = coarse - fine
    d = np.abs(d - np.mean(d[~s.held])) * 4.0 / 3.0
    return FootSeries(s.name, s.t_s, s.a, s.x_mm, np.hypot(s.sigma_mm, d), s.held, s.spans,
                      s.drive_t, s.drive_a, d)


def with_drive_spread(s: FootSeries, session: SessionData, held: np.ndarray,
                      params: RobotParams, motion: str, actuator: RobotParams | None,
                      draws: int = DRAWS, seed: int = 0) -> FootSeries:
    """The series with the model's prediction error from the measured A's noise (errors in
    variables): `draws` predictions of the model at `params`, each driven by the session's
    measured A redrawn with its σ at every frame (the drive built as the fit's), their
    deviations kept as a low-rank covariance of the foot beside the frames' σ. Under the
    viscous law it is a few µm; under the Coulomb law, where the feet's loads come near a
    tie, the motion after it turns on A at the 1e-5 level and a 10 fps drive with σ_A 1e-3
    moves the predicted foot by ~0.1 mm, mostly as a lasting shift: errors that the frames'
    σ alone would take for signal (and did: χ² of the true values 10 per frame,
    docs/identification.md "Errors in the drive"). Without a σ of A: the series as it is."""
    sig_a = np.asarray(session.sigma_a, float)
    if draws < 2 or not np.all(np.isfinite(sig_a)) or not np.any(sig_a > 0):
        return s
    rng = np.random.default_rng([seed, 20])
    preds = []
    for _ in range(draws):
        redrawn = replace(session, a=session.a + rng.standard_normal(session.a.shape) * sig_a)
        try:
            preds.append(predict_mm(params, motion, FootSeries.of(redrawn, held, actuator)))
        except (InchwormError, ValueError, FloatingPointError):
            continue
    if len(preds) < 2 or not np.all(np.isfinite(preds)):
        return s
    return s.with_spread(np.asarray(preds) - np.mean(preds, axis=0))


def predict_mm(params: RobotParams, motion: str, s: FootSeries) -> np.ndarray:
    """The model's left foot (mm, 0 at the first frame) at each frame, driven by the measured
    A(t): from rest at the first frame (dynamic) or inertia neglected (quasi-static)."""
    loc = Locomotion(params, load_surrogate(params))
    t, a = (s.drive_t, s.drive_a) if s.drive_t.size else (s.t_s, s.a)
    g = Gait.from_samples(t, a[:, 0], a[:, 1], name="measured")
    if motion == DYNAMIC:
        r = loc.dynamic(g, rtol=RTOL[params.friction_law], cheb_nodes=CHEB_NODES,
                        samples_per_piece=1)
    else:
        r = loc.quasi_static(g)
    return np.interp(s.t_s, r.t_s, 10.0 * r.foot_x_cm)


def _offset(s: FootSeries, pred: np.ndarray) -> float:
    """The session's start position: the generalised least-squares mean of measured − model
    on the training frames (the weighted mean where the frames' errors are independent)."""
    m = ~s.held
    one = s.whiten(np.ones(int(m.sum())))
    return float(one @ s.whiten(s.x_mm[m] - pred[m]) / (one @ one))


def params_of(base: RobotParams, law: str, phys: dict[str, float]) -> RobotParams:
    """The base calibration with these contact and friction values under `law`."""
    mu, r = phys["mu_high"], phys["mu_ratio"]
    mus = ({"mu_high_g_per_cm_s": mu, "mu_low_g_per_cm_s": r * mu} if law == VISCOUS else
           {"coulomb_mu_high": mu, "coulomb_mu_low": r * mu})
    return base.replace(friction_law=law, f_gnd_cm=phys["f_gnd_mm"] / 10.0,
                        c_min_cm=phys["c_min_mm"] / 10.0, **mus)


def phys_of(base: RobotParams, law: str) -> dict[str, float]:
    if law == VISCOUS:
        mu, low = base.mu_high_g_per_cm_s, base.mu_low_g_per_cm_s
    else:
        mu, low = base.coulomb_mu_high, base.coulomb_mu_low
    return {"f_gnd_mm": 10.0 * base.f_gnd_cm, "c_min_mm": 10.0 * base.c_min_cm,
            "mu_high": mu, "mu_ratio": low / mu}


# -- one least-squares start or profile point (a task-map cell) -------------------------------
@dataclass(frozen=True)
class ContactCase:
    law: str
    motion: str
    base: RobotParams
    series: tuple[FootSeries, ...]
    names: tuple[str, ...]                  # the free coordinates (mu_high as log10)
    x0: tuple[float, ...]
    lower: tuple[float, ...]
    upper: tuple[float, ...]
    fixed: tuple[tuple[str, float], ...]    # physical values held
    max_nfev: int

    def phys(self, x) -> dict[str, float]:
        p = dict(self.fixed)
        for n, v in zip(self.names, x, strict=True):
            p[n] = 10.0 ** float(v) if n == "mu_high" else float(v)
        return p


@dataclass(frozen=True)
class ContactStart:
    x: tuple[float, ...]
    cost: float                              # 0.5 χ² on the training frames
    nfev: int
    message: str
    jac: np.ndarray = field(repr=False)      # at x, (n_train, len(x))


def evaluate(case: ContactCase, phys: dict[str, float]) -> list[np.ndarray] | None:
    """The model's foot per session (offsets applied), or None where it cannot be solved."""
    try:
        params = params_of(case.base, case.law, phys)
        preds = [predict_mm(params, case.motion, s) for s in case.series]
    except (InchwormError, ValueError, FloatingPointError):
        return None
    if not all(np.all(np.isfinite(p)) for p in preds):
        return None
    return [p + _offset(s, p) for s, p in zip(case.series, preds, strict=True)]


def residuals(case: ContactCase, preds: list[np.ndarray] | None, held: bool = False
              ) -> np.ndarray:
    out = []
    for k, s in enumerate(case.series):
        m = s.frames(held)
        if preds is None:
            out.append(np.full(int(m.sum()), PENALTY))
        else:
            out.append(s.whiten(preds[k][m] - s.x_mm[m], held))
    return np.concatenate(out) if out else np.zeros(0)


def fit_contact_start(case: ContactCase) -> ContactStart:
    """One least-squares run from case.x0 (a top-level function of a picklable case)."""
    def fun(x):
        return residuals(case, evaluate(case, case.phys(x)))
    x0 = np.asarray(case.x0, float)
    if not case.names:
        r0 = fun(x0)
        return ContactStart((), 0.5 * float(r0 @ r0), 1, "nothing free",
                            np.zeros((r0.size, 0)))
    r = least_squares(fun, x0, bounds=(case.lower, case.upper), method="trf",
                      diff_step=DIFF_STEP, xtol=1e-6, ftol=1e-8, gtol=1e-8,
                      max_nfev=case.max_nfev)
    return ContactStart(tuple(float(v) for v in r.x), float(r.cost), int(r.nfev),
                        str(r.message), np.asarray(r.jac, float))


# -- results ----------------------------------------------------------------------------------
@dataclass(frozen=True)
class DisplacementScore:
    """How a model predicts the measured foot: χ² per frame on the training and held-out
    frames, the held-out RMS, and per held-out cycle the predicted minus the measured
    displacement (mm)."""

    train_chi2: float
    heldout_chi2: float
    heldout_rms_mm: float
    cycle_errors_mm: list[float]
    n_train: int
    n_heldout: int
    #: log det of the held-out frames' covariance per frame (mm²; `FootSeries.logdet`)
    heldout_logdet: float = 0.0

    @property
    def heldout_nll(self) -> float:
        """−2 log-likelihood per held-out frame, the constant dropped: χ² plus what the
        model's claimed error costs (equal for two models with the same error, so then the
        χ² decides)."""
        return self.heldout_chi2 + self.heldout_logdet

    @property
    def heldout_cycle_mm(self) -> float:
        """The mean |error| of the held-out cycles' displacement, mm per cycle."""
        e = self.cycle_errors_mm
        return float(np.mean(np.abs(e))) if e else float("nan")


def score_of(case: ContactCase, preds: list[np.ndarray] | None) -> DisplacementScore:
    tr, he = residuals(case, preds), residuals(case, preds, held=True)
    errs, sq = [], []
    for k, s in enumerate(case.series):
        if preds is None:
            continue
        sq.append((preds[k] - s.x_mm)[s.held])
        for b0, b1 in s.spans:
            meas = np.interp([b0, b1], s.t_s, s.x_mm)
            model = np.interp([b0, b1], s.t_s, preds[k])
            errs.append(float((model[1] - model[0]) - (meas[1] - meas[0])))
    d = np.concatenate(sq) if sq else np.zeros(0)
    logdet = sum(s.logdet(held=True) for s in case.series)
    return DisplacementScore(float(np.mean(tr ** 2)) if tr.size else math.nan,
                             float(np.mean(he ** 2)) if he.size else math.nan,
                             float(np.sqrt(np.mean(d ** 2))) if d.size else math.nan,
                             errs, int(tr.size), int(he.size),
                             logdet / he.size if he.size else 0.0)


@dataclass(frozen=True)
class Profile:
    """χ² along c_min with the other parameters re-fitted at each point, scaled as the
    covariance is (Δχ² = 1: 1-σ)."""

    name: str
    values: list[float]
    delta_chi2: list[float]
    best: float
    one_sigma: tuple[float, float]           # NaN where the profile's grid ends first
    two_sigma: tuple[float, float]
    note: str

    @property
    def closed(self) -> bool:
        return all(math.isfinite(v) for v in self.two_sigma)


@dataclass(frozen=True)
class ContactFit:
    law: str
    motion: str
    estimates: list[Estimate]
    chi2: float                 # training frames
    n: int
    k: int                      # fitted parameters, the sessions' offsets included
    score: DisplacementScore
    starts: int
    at_best: int
    nfev: int
    condition: float
    #: the factor the covariance is scaled by (reduced χ² above 1, serial correlation)
    inflation: float
    correlation: float          # the residuals' lag-1 autocorrelation
    notes: list[str]
    params: RobotParams = no_json()
    #: the model's foot at every frame of each session (for the figure)
    curves: list[np.ndarray] = no_json(default_factory=list)
    x: tuple[float, ...] = ()
    #: log det of the training frames' covariance (mm²), the model's drive spread in it
    logdet: float = 0.0

    @property
    def label(self) -> str:
        return f"{self.law}, {self.motion}"

    @property
    def bic(self) -> float:
        """−2 log-likelihood (the constant dropped) + k log n: with the frames' covariance
        in it, two models whose drive spreads differ are compared on one scale."""
        return self.chi2 + self.logdet + self.k * math.log(max(self.n, 1))

    @property
    def aic(self) -> float:
        return self.chi2 + self.logdet + 2 * self.k

    @property
    def chi2_red(self) -> float:
        return self.chi2 / max(self.n - self.k, 1)

    def estimate(self, name: str) -> Estimate:
        return next(e for e in self.estimates if e.name == name)


@dataclass(frozen=True)
class ContactResult:
    status: str                                 # IDENTIFIED or NOT_IDENTIFIED
    reason: str
    #: the values the calibration keeps where nothing was identified (the base's), by field
    kept: dict[str, object] = field(default_factory=dict)
    fits: list[ContactFit] = field(default_factory=list)
    chosen_law: str = ""
    chosen_motion: str = ""
    law_reason: str = ""
    motion_reason: str = ""
    #: the base calibration's own contact and friction on the same frames: quasi-static
    #: (as run and replay predict) and dynamic
    base_scores: dict[str, DisplacementScore] = field(default_factory=dict)
    profile: Profile | None = None
    #: what these data cannot determine, one statement each
    not_identifiable: list[str] = field(default_factory=list)
    heldout: str = ""
    notes: list[str] = field(default_factory=list)
    params: RobotParams | None = no_json(default=None)
    base_curves: dict[str, list[np.ndarray]] = no_json(default_factory=dict)
    series: list[FootSeries] = no_json(default_factory=list)
    #: the μ ratio's profile over its box (where the ratio is fitted)
    ratio_profile: Profile | None = None

    @property
    def identified(self) -> bool:
        return self.status == IDENTIFIED

    @property
    def fit(self) -> ContactFit:
        return next(f for f in self.fits if f.law == self.chosen_law and
                    f.motion == self.chosen_motion)

    def of(self, law: str, motion: str) -> ContactFit:
        return next(f for f in self.fits if f.law == law and f.motion == motion)

    @property
    def before_cycle_mm(self) -> float:
        """The base calibration's held-out error per cycle (its better motion model)."""
        return min(s.heldout_cycle_mm for s in self.base_scores.values())


# -- the fits ---------------------------------------------------------------------------------
def _coords(law: str, phys: dict[str, float], names: Sequence[str]) -> list[float]:
    return [math.log10(phys["mu_high"]) if n == "mu_high" else phys[n] for n in names]


def _box(law: str, names: Sequence[str]) -> tuple[list[float], list[float]]:
    lo = [LOG_MU_BOX[law][0] if n == "mu_high" else LOWER[n] for n in names]
    hi = [LOG_MU_BOX[law][1] if n == "mu_high" else UPPER[n] for n in names]
    return lo, hi


def _clip(x: Sequence[float], lo: Sequence[float], hi: Sequence[float]) -> tuple[float, ...]:
    return tuple(min(max(v, a + 1e-6 * (b - a)), b - 1e-6 * (b - a))
                 for v, a, b in zip(x, lo, hi, strict=True))


def _cases(law: str, motion: str, base: RobotParams, series: tuple[FootSeries, ...],
           firsts: Sequence[dict[str, float]], n_random: int, seed: int, max_nfev: int
           ) -> list[ContactCase]:
    """The starts of one model: the given physical points, then a scrambled Sobol set over
    START_BOX."""
    names = tuple(n for n in NAMES if not (n == "mu_high" and motion == QUASI_STATIC))
    fixed = (("mu_high", phys_of(base, law)["mu_high"]),) if motion == QUASI_STATIC else ()
    lo, hi = _box(law, names)
    x0s = [_coords(law, p, names) for p in firsts]
    if n_random > 0:
        m = max(0, math.ceil(math.log2(n_random)))
        sob = qmc.Sobol(len(names), scramble=True, seed=seed).random_base2(m)[:n_random]
        for u in sob:
            x0s.append([START_BOX[law if n == "mu_high" else n][0] + ui * (
                START_BOX[law if n == "mu_high" else n][1] -
                START_BOX[law if n == "mu_high" else n][0]) for n, ui in zip(names, u,
                                                                           strict=True)])
    return [ContactCase(law, motion, base, series, names, _clip(x, lo, hi), tuple(lo),
                        tuple(hi), fixed, max_nfev) for x in x0s]


def _serial_correlation(case: ContactCase, preds: list[np.ndarray] | None) -> float:
    """The training residuals' lag-1 autocorrelation, pooled over the sessions."""
    if preds is None:
        return 0.0
    num = den = 0.0
    for k, s in enumerate(case.series):
        r = s.whiten((preds[k] - s.x_mm)[~s.held])
        r = r - r.mean()
        num += float(np.sum(r[1:] * r[:-1]))
        den += float(np.sum(r * r))
    return num / den if den > 0 else 0.0


def _estimates(case: ContactCase, best: ContactStart, phys: dict[str, float],
               inflation: float, law: str) -> tuple[list[Estimate], float]:
    """The physical estimates with σ from the Jacobian (in the fit coordinates), and its
    condition number."""
    names = list(case.names)
    j = best.jac
    cov = np.full((len(names), len(names)), np.inf)
    cond = math.inf
    if j.size and np.all(np.isfinite(j)):
        _, s, vt = np.linalg.svd(j, full_matrices=False)
        cond = float(s[0] / s[-1]) if s[-1] > 0 else math.inf
        good = s > s[0] * 1e-12
        if good.all():
            cov = (vt.T / s ** 2) @ vt * inflation
    var = {n: cov[i, i] for i, n in enumerate(names)}
    idx = {n: i for i, n in enumerate(names)}
    sigma: dict[str, float] = {}
    for n in names:
        sd = math.sqrt(var[n]) if math.isfinite(var[n]) and var[n] >= 0 else math.inf
        sigma[n] = phys["mu_high"] * math.log(10) * sd if n == "mu_high" else sd
    # mu_low = ratio * mu_high, propagated with the covariance
    if "mu_high" in idx and math.isfinite(sigma["mu_high"]):
        r, mu = phys["mu_ratio"], phys["mu_high"]
        c_rl = cov[idx["mu_ratio"], idx["mu_high"]] * mu * math.log(10)
        v_low = (mu * sigma["mu_ratio"]) ** 2 + (r * sigma["mu_high"]) ** 2 + 2 * r * mu * c_rl
        sigma["mu_low"] = math.sqrt(max(v_low, 0.0))
    elif "mu_high" in idx:
        sigma["mu_low"] = math.inf
    phys = dict(phys, mu_low=phys["mu_ratio"] * phys["mu_high"])
    lo, hi = np.asarray(case.lower), np.asarray(case.upper)
    x = np.asarray(best.x)
    pinned = {n for k, n in enumerate(names)
              if x[k] - lo[k] <= 1e-4 * (hi[k] - lo[k]) or hi[k] - x[k] <= 1e-4 * (hi[k] - lo[k])}
    out = []
    unit = UNIT_MU[law]
    prefix = "" if law == VISCOUS else "coulomb_"
    for n, label, u in (("f_gnd_mm", "f_gnd", "mm"), ("c_min_mm", "c_min", "mm"),
                        ("mu_ratio", "mu_low/mu_high", ""), ("mu_high", f"{prefix}mu_high", unit),
                        ("mu_low", f"{prefix}mu_low", unit)):
        if n not in sigma:   # the quasi-static model's absolute mu: kept from the base
            out.append(Estimate(label, "robot", phys[n], math.nan, u, "fixed"))
            continue
        sd = sigma[n]
        status = "at bound" if n in pinned else (
            "not determined" if not math.isfinite(sd) or
            sd > UNDETERMINED * max(abs(phys[n]), FLOOR[n]) else "determined")
        out.append(Estimate(label, "robot", phys[n], sd, u, status))
    return out, cond


def fit_model(law: str, motion: str, base: RobotParams, series: tuple[FootSeries, ...],
              firsts: Sequence[dict[str, float]], n_random: int, seed: int, max_nfev: int,
              task_map: TaskMap, progress: Progress) -> tuple[ContactFit, ContactCase]:
    cases = _cases(law, motion, base, series, firsts, n_random, seed, max_nfev)
    results = task_map.map(fit_contact_start, cases, progress, f"{law} {motion} fits")
    best = min(results, key=lambda r: r.cost)
    at_best = sum(1 for r in results if r.cost <= best.cost * (1 + 1e-3) + 1e-9)
    case = cases[results.index(best)]
    return _fit_from(case, best, len(cases), at_best, sum(r.nfev for r in results)), case


def _fit_from(case: ContactCase, best: ContactStart, starts: int, at_best: int, nfev: int,
              notes: Sequence[str] = ()) -> ContactFit:
    phys = case.phys(best.x)
    preds = evaluate(case, phys)
    sc = score_of(case, preds)
    chi2 = 2.0 * best.cost
    n = sc.n_train
    k = len(case.names) + len(case.series)
    rho = _serial_correlation(case, preds)
    corr = (1 + rho) / (1 - rho) if 0 < rho < 1 else 1.0
    inflation = max(1.0, chi2 / max(n - k, 1)) * corr
    est, cond = _estimates(case, best, phys, inflation, case.law)
    fit_notes = list(notes)
    if best.nfev >= case.max_nfev:
        fit_notes.append(f"the best start stopped at its {case.max_nfev} evaluations (not "
                         "converged to the tolerances; the estimate is where it stopped)")
    return ContactFit(case.law, case.motion, est, chi2, n, k, sc, starts, at_best, nfev, cond,
                      inflation, rho, fit_notes, params_of(case.base, case.law, phys),
                      preds or [], best.x, sum(s.logdet() for s in case.series))


def with_spread(fit: ContactFit, case: ContactCase,
                sessions: Sequence[tuple[SessionData, np.ndarray]], actuator: RobotParams,
                seed: int, task_map: TaskMap, progress: Progress
                ) -> tuple[ContactFit, ContactCase]:
    """The fit redone with its model's drive spread (`with_drive_spread`, estimated at the
    fit's values) in the frames' covariance, from the fit's values: the estimates, their σ
    and the model comparisons then count the model's error from the measured A's noise.
    Unchanged where no session has a σ of A."""
    series = tuple(with_drive_spread(s, sess, h, fit.params, case.motion, actuator, DRAWS,
                                     seed + k)
                   for k, (s, (sess, h)) in enumerate(zip(case.series, sessions, strict=True)))
    if all(s.chol is None for s in series):
        return fit, case
    new = replace(case, series=series, x0=_clip(fit.x, case.lower, case.upper))
    r = task_map.map(fit_contact_start, [new], progress, f"{case.law} {case.motion} refit")[0]
    spread = float(np.median(np.concatenate([np.std(s.spread_mm, axis=0) for s in series
                                             if s.chol is not None])))
    return _fit_from(new, r, fit.starts + 1, 1, fit.nfev + r.nfev,
                     [*fit.notes, f"refitted with the model's spread from the measured A's "
                                  f"noise ({DRAWS} redrawn drives: median {spread:.2g} mm per "
                                  f"frame) in the frames' covariance"]), new


def profile_case(case: ContactCase, x_best: Sequence[float], name: str, value: float
                 ) -> ContactCase:
    """The fit with `name` held at `value`, the others from the best fit's values."""
    k = case.names.index(name)
    lo, hi = case.lower[:k] + case.lower[k + 1:], case.upper[:k] + case.upper[k + 1:]
    return replace(case, names=case.names[:k] + case.names[k + 1:],
                   x0=_clip(tuple(x_best[:k]) + tuple(x_best[k + 1:]), lo, hi), lower=lo,
                   upper=hi, fixed=case.fixed + ((name, float(value)),))


def _crossing(v: np.ndarray, d: np.ndarray, i0: int, level: float, step: int) -> float:
    """Where d rises through `level` walking from index i0 by `step` (linear between grid
    points); NaN if the grid ends first."""
    i = i0
    while 0 <= i + step < v.size:
        j = i + step
        if d[j] >= level:
            f = (level - d[i]) / (d[j] - d[i]) if d[j] != d[i] else 0.0
            return float(v[i] + f * (v[j] - v[i]))
        i = j
    return math.nan


#: the μ ratio's profile grid: its whole box, since its χ² can be nearly flat across it
#: (the Coulomb twin: Δχ² 8 from μ_low/μ_high 0.19, the truth, to 0.92, μ_high re-fitted
#: along with it), where the Jacobian's σ at one end says ±0.03
RATIO_GRID = (0.03, 0.1, 0.2, 0.35, 0.55, 0.8, 1.0)


def _profile(case: ContactCase, fit: ContactFit, name: str, grid: Sequence[float] | np.ndarray,
             task_map: TaskMap, progress: Progress, box_closed: bool = False
             ) -> tuple[Profile, ContactStart | None, list[dict[str, float]]]:
    """χ² along `name` over `grid`, the others re-fitted at each point (see the module
    docstring): the profile, a start at a lower minimum where it found one (the fit was
    then not the global one), and the fitted values at each of the profile's points (in
    its order). `box_closed`: the grid spans the parameter's whole box, whose ends close an
    interval that reaches them (else such an interval is open: not determined)."""
    label = name.removesuffix("_mm")
    best = fit.x[case.names.index(name)]
    cases = [profile_case(case, fit.x, name, float(v)) for v in grid]
    results = task_map.map(fit_contact_start, cases, progress, f"{label} profile")
    chi = np.array([2.0 * r.cost for r in results])
    values = np.r_[np.asarray(grid, float), best]
    chi_all = np.r_[chi, fit.chi2]
    phys = [c.phys(r.x) for c, r in zip(cases, results, strict=True)] + [case.phys(fit.x)]
    order = np.argsort(values, kind="stable")
    values, chi_all, phys = values[order], chi_all[order], [phys[i] for i in order]
    lower_min = None
    note = ""
    i_low = int(np.argmin(chi))
    if chi[i_low] < fit.chi2 - 1e-6 * max(fit.chi2, 1.0):
        r = results[i_low]
        k = case.names.index(name)
        x = tuple(r.x[:k]) + (float(grid[i_low]),) + tuple(r.x[k:])
        lower_min = ContactStart(x, r.cost, r.nfev, r.message, np.zeros((0, 0)))
        note = (f"the profile found a lower χ² at {label} = {grid[i_low]:.3g} than the fit's "
                f"{best:.3g}: the fit restarts from there")
    d = (chi_all - chi_all.min()) / fit.inflation
    i0 = int(np.argmin(d))

    def interval(level):
        lo, hi = _crossing(values, d, i0, level, -1), _crossing(values, d, i0, level, 1)
        if box_closed:
            lo, hi = (values[0] if math.isnan(lo) else lo), (values[-1] if math.isnan(hi)
                                                             else hi)
        return lo, hi

    one, two = interval(1.0), interval(4.0)
    if not all(math.isfinite(v) for v in two):
        note = (note + "; " if note else "") + (
            f"the 2-σ interval reaches the profile's grid end: {label} is not determined to "
            "that level by these data")
    return (Profile(name, values.tolist(), d.tolist(), float(values[i0]), one, two, note),
            lower_min, phys)


def c_min_profile(case: ContactCase, fit: ContactFit, points: int, task_map: TaskMap,
                  progress: Progress) -> tuple[Profile, ContactStart | None]:
    """The χ² profile of c_min around the fit, ±4σ of the Jacobian's estimate (at least
    0.5%, at most 50%): a profile that is not the quadratic the Jacobian says shows as an
    interval other than ±σ, or an open one."""
    c = fit.params.c_min_cm * 10.0
    sd = fit.estimate("c_min").sigma
    w = min(max(4.0 * sd / c if math.isfinite(sd) else 0.5, 0.005), 0.5)
    grid = np.linspace(max(LOWER["c_min_mm"], c * (1 - w)), c * (1 + w), points)
    prof, lower, _ = _profile(case, fit, "c_min_mm", grid, task_map, progress)
    return prof, lower


def ratio_profile(case: ContactCase, fit: ContactFit, task_map: TaskMap, progress: Progress
                  ) -> tuple[Profile, ContactStart | None, list[dict[str, float]]]:
    """The χ² profile of μ_low/μ_high over its whole box (RATIO_GRID) and ±4σ of the
    Jacobian's estimate around the fit (5 points: a well-determined ratio's profile is
    resolved there, where the box's grid alone would cut its interval by straight lines
    between far points), the others re-fitted at each point, with the fitted values along
    it."""
    r = fit.estimate("mu_low/mu_high")
    lo, hi = case.lower[case.names.index("mu_ratio")], case.upper[case.names.index("mu_ratio")]
    w = 4.0 * r.sigma if math.isfinite(r.sigma) else 0.0
    local = (np.linspace(max(lo, r.value - w), min(hi, r.value + w), 5) if w > 0 else
             np.zeros(0))
    grid = np.unique(np.round(np.r_[RATIO_GRID, local], 12))
    return _profile(case, fit, "mu_ratio", grid, task_map, progress, box_closed=True)


def _with_ratio_profile(fit: ContactFit, prof: Profile, path: list[dict[str, float]]
                        ) -> ContactFit:
    """The ratio's σ from its profile: a quarter of its 2-σ interval where that is wider
    than the Jacobian's (the profile's shape
    can be a narrow dip beside a long shelf, where half the 1-σ interval would say little);
    every other estimate's σ at least a quarter of the range its re-fitted value spans over
    the ratio's 2-σ interval (linear between the profile's points): the valley the ratio
    moves along carries the others with it, and the projection of the 2-σ region on each is
    at least that wide. The Jacobian's σ at the best point alone can be many times narrower
    where the χ² valley is not a quadratic (the Coulomb twin: ±0.008 on a ratio whose
    profile stays within 2σ from 0.6 to 0.92)."""
    lo, hi = prof.two_sigma
    closed = all(map(math.isfinite, (lo, hi)))
    v = np.asarray(prof.values)
    inside = np.linspace(lo, hi, 33) if closed else v
    span = {}
    for n in ("f_gnd_mm", "c_min_mm", "mu_high", "mu_low"):
        vals = np.array([p["mu_ratio"] * p["mu_high"] if n == "mu_low" else p[n]
                         for p in path])
        span[n] = 0.25 * float(np.ptp(np.interp(inside, v, vals)))
    names = {"f_gnd": "f_gnd_mm", "c_min": "c_min_mm", "mu_low/mu_high": "mu_ratio"}
    est = []
    for e in fit.estimates:
        n = names.get(e.name, "mu_low" if e.name.endswith("mu_low") else "mu_high")
        if e.status in ("fixed", "at bound"):
            est.append(e)
            continue
        if n == "mu_ratio":
            # an interval from one end of the box to the other says nothing, however the
            # ratio's σ compares with its value
            whole = closed and lo <= v[0] and hi >= v[-1]
            sd = math.inf if whole or not closed else max(e.sigma, 0.25 * (hi - lo))
        else:
            sd = max(e.sigma, span[n])
        status = "not determined" if (e.status == "not determined" and n != "mu_ratio") or \
            not math.isfinite(sd) or sd > UNDETERMINED * max(abs(e.value), FLOOR[n]) \
            else "determined"
        est.append(Estimate(e.name, e.side, e.value, sd, e.unit, status))
    return replace(fit, estimates=est)


def _with_profile(fit: ContactFit, prof: Profile) -> ContactFit:
    """c_min's σ from the profile (half its 1-σ interval; not determined when open)."""
    lo, hi = prof.one_sigma
    est = []
    for e in fit.estimates:
        if e.name == "c_min":
            closed = prof.closed and math.isfinite(lo) and math.isfinite(hi)
            sd = 0.5 * (hi - lo) if closed else math.inf
            status = e.status if e.status == "at bound" else (
                "determined" if closed and sd <= UNDETERMINED * max(e.value, FLOOR["c_min_mm"])
                else "not determined")
            e = Estimate(e.name, e.side, e.value, sd, e.unit, status)
        est.append(e)
    return replace(fit, estimates=est)


def _better(a: ContactFit, b: ContactFit) -> tuple[bool, bool]:
    """(a better on the held-out frames, a lower BIC): both likelihoods with each model's
    own covariance of the frames."""
    return a.score.heldout_nll < b.score.heldout_nll, a.bic < b.bic


def choose_law(viscous: ContactFit, coulomb: ContactFit) -> tuple[str, str]:
    ho, ic = _better(viscous, coulomb)
    nums = (f"held-out −2 log L per frame {viscous.score.heldout_nll:.3g} (viscous) vs "
            f"{coulomb.score.heldout_nll:.3g} (coulomb), BIC {viscous.bic:.1f} vs "
            f"{coulomb.bic:.1f}")
    if ho == ic:
        law = VISCOUS if ho else COULOMB
        return law, f"{law} friction predicts the held-out cycles better and has the lower " \
                    f"BIC ({nums})"
    law = VISCOUS if ho else COULOMB
    return law, f"{law} friction predicts the held-out cycles better but the training BIC " \
                f"favours the other (a weak choice; {nums})"


def choose_motion(dynamic: ContactFit, qs: ContactFit) -> tuple[str, str]:
    ho, ic = _better(dynamic, qs)
    nums = (f"held-out −2 log L per frame {dynamic.score.heldout_nll:.3g} (dynamic) vs "
            f"{qs.score.heldout_nll:.3g} (quasi-static), BIC {dynamic.bic:.1f} vs "
            f"{qs.bic:.1f}")
    if ho and ic:
        return DYNAMIC, f"the dynamic model predicts the held-out cycles better and its " \
                        f"BIC is lower ({nums}): inertia shows, the absolute μ is observable"
    return QUASI_STATIC, f"the dynamic model is not better on both the held-out cycles and " \
                         f"the BIC ({nums}): the motion is quasi-static to these data"


def _base_scores(sessions_case: ContactCase, base: RobotParams
                 ) -> tuple[dict[str, DisplacementScore], dict[str, list[np.ndarray]]]:
    scores, curves = {}, {}
    law = base.friction_law
    for motion in (QUASI_STATIC, DYNAMIC):
        case = ContactCase(law, motion, base, sessions_case.series, (), (), (), (), (), 1)
        preds = evaluate(case, phys_of(base, law))
        scores[motion] = score_of(case, preds)
        curves[motion] = preds or []
    return scores, curves


def identify_contact(sessions: Sequence[SessionData], robot: RobotParams,
                     task_map: TaskMap | None = None, progress: Progress = SILENT,
                     starts: int = 4, seed: int = 0, profile_points: int = 7,
                     max_nfev: int = 60, laws: Sequence[str] = (VISCOUS, COULOMB)
                     ) -> ContactResult:
    """Contact and friction from the sessions' measured A(t) and foot over time, on top of
    `robot` (the base calibration with the identified actuator). `starts`: least-squares
    starts of the viscous models (the base's values and starts - 1 Sobol points; the Coulomb
    law from the base's values and, with two or more, the viscous fit's contact);
    `profile_points`: c_min's
    profile grid (0: no profile, c_min's σ from the Jacobian); `laws`: the friction laws
    fitted (a law known beforehand saves the other's fit)."""
    task_map = task_map or SerialMap()
    laws = tuple(laws)
    if not laws or any(law not in (VISCOUS, COULOMB) for law in laws):
        raise InchwormError(f"friction laws to fit: one or both of {VISCOUS!r} and "
                            f"{COULOMB!r}, got {laws}")
    kept = {f: getattr(robot, f) for f in CONTACT_FIELDS}
    posed = [s for s in sessions if s.has_pose]
    if not posed:
        return ContactResult(NOT_IDENTIFIED, "no session holds the body's pose over time (the "
                             "fitted foot position): the base calibration's values are kept",
                             kept)
    held_all, held_text = holdout(sessions)
    pairs = [(s, h) for s, h in zip(sessions, held_all, strict=True) if s.has_pose]
    if any(h.all() or not h.any() for _, h in pairs):
        raise InchwormError("a session's frames are all held out or none is: the contact fit "
                            "needs both")
    at = robot.replace(friction_law=VISCOUS)
    series = tuple(with_drive_error(FootSeries.of(s, h, robot), s, h, at, robot)
                   for s, h in pairs)
    worst = max(float(np.max(s.drive_error_mm)) for s in series)
    med_cam = float(np.median(np.concatenate([s.sigma_mm for s in series])))
    notes = [f"the model's error from its drive's resolution (a drive twice as dense against "
             f"this one, at the base's values) is up to {worst:.2g} mm, added to each frame's "
             f"σ of the foot (median σ with it {med_cam:.2g} mm)"]
    if len(posed) < len(sessions):
        notes.append(f"{len(sessions) - len(posed)} session(s) without the body's pose are "
                     "left out of the contact fit")
    base_scores, base_curves = _base_scores(
        ContactCase(robot.friction_law, DYNAMIC, robot, series, (), (), (), (), (), 1), robot)
    n_random = max(starts - 1, 0)
    fits: dict[tuple[str, str], tuple[ContactFit, ContactCase]] = {}

    def fit(law, motion, firsts, n, seed_):
        # each model fitted on the frames' σ, then refitted with its own drive spread
        return with_spread(*fit_model(law, motion, robot, series, firsts, n, seed_, max_nfev,
                                      task_map, progress), pairs, robot, seed_, task_map,
                           progress)

    if VISCOUS in laws:
        fits[(VISCOUS, DYNAMIC)] = vd, _ = fit(VISCOUS, DYNAMIC, [phys_of(robot, VISCOUS)],
                                               n_random, seed)
        fits[(VISCOUS, QUASI_STATIC)] = fit(
            VISCOUS, QUASI_STATIC, [phys_of(robot, VISCOUS), phys_of(vd.params, VISCOUS)],
            n_random, seed + 1)
    if COULOMB in laws:
        # the Coulomb law's solve is ~7x dearer: from the base's values (and, with two or
        # more starts, from the viscous fit's contact)
        firsts = [phys_of(robot, COULOMB)]
        if starts > 1 and VISCOUS in laws:
            firsts.append(dict(phys_of(fits[(VISCOUS, DYNAMIC)][0].params, VISCOUS),
                               mu_high=robot.coulomb_mu_high))
        fits[(COULOMB, DYNAMIC)] = fit(COULOMB, DYNAMIC, firsts, 0, seed)
    if len(laws) == 2:
        law, law_reason = choose_law(fits[(VISCOUS, DYNAMIC)][0], fits[(COULOMB, DYNAMIC)][0])
    else:
        law, law_reason = laws[0], f"the only law fitted (asked for: {laws[0]})"
    if law == VISCOUS:
        motion, motion_reason = choose_motion(fits[(VISCOUS, DYNAMIC)][0],
                                              fits[(VISCOUS, QUASI_STATIC)][0])
    else:
        motion, motion_reason = DYNAMIC, "the Coulomb law is fitted dynamically only (its " \
            "quasi-static limit errs by 0.06-0.5 mm per cycle at every mass, docs/model.md §11)"
    chosen, case = fits[(law, motion)]
    prof = ratio_prof = None
    if profile_points > 0:
        # the ratio's profile over its box first: a lower minimum it finds (another basin
        # of the valley) is where the fit restarts, and so is c_min's
        for which in ("mu_ratio", "c_min_mm"):
            if which not in case.names:
                continue
            if which == "mu_ratio":
                p, lower, path = ratio_profile(case, chosen, task_map, progress)
            else:
                p, lower = c_min_profile(case, chosen, profile_points, task_map, progress)
            if lower is not None:
                case = replace(case, x0=_clip(lower.x, case.lower, case.upper))
                r = task_map.map(fit_contact_start, [case], progress, "restart")[0]
                chosen = _fit_from(case, r, chosen.starts + 1, 1, chosen.nfev + r.nfev,
                                   [*chosen.notes, p.note.split(";")[0]])
                if which == "mu_ratio":
                    p, _, path = ratio_profile(case, chosen, task_map, progress)
                else:
                    p, _ = c_min_profile(case, chosen, profile_points, task_map, progress)
            if which == "mu_ratio":
                ratio_prof, ratio_path = p, path
            else:
                prof = p
        if prof is not None:
            chosen = _with_profile(chosen, prof)
        if ratio_prof is not None:
            chosen = _with_ratio_profile(chosen, ratio_prof, ratio_path)
        fits[(law, motion)] = (chosen, case)
    not_identifiable = []
    mu_name = "mu_high" if law == VISCOUS else "coulomb_mu_high"
    if motion == QUASI_STATIC:
        not_identifiable.append(
            f"the absolute μ ({mu_name}, and with it mu_low): not identifiable from these "
            "data, the motion is quasi-static (it depends on μ_low/μ_high only); kept at the "
            f"base's mu_high = {robot.mu_high_g_per_cm_s:.4g} g/(cm s), mu_low from the "
            "identified ratio. Record a faster gait (or two speeds) to make inertia show")
    for e in chosen.estimates:
        if e.status == "not determined":
            not_identifiable.append(f"{e.name}: not determined by these data (σ "
                                    f"{e.sigma:.2g} against its {e.value:.4g})")
    if law == VISCOUS and motion == DYNAMIC:
        notes.append(f"the dynamic viscous model depends on μ and the mass through m/μ only: "
                     f"the absolute μ is identified given the calibration's mass "
                     f"{robot.mass_g:.4g} g (ρ0 L)")
    if prof is not None and prof.note:
        notes.append(f"c_min profile: {prof.note}")
    if ratio_prof is not None:
        one, two = ratio_prof.one_sigma, ratio_prof.two_sigma
        notes.append(f"μ_low/μ_high profile over its box and around the fit "
                     f"({len(ratio_prof.values)} points, the others re-fitted): 1-σ "
                     f"{one[0]:.3g}-{one[1]:.3g}, 2-σ {two[0]:.3g}-{two[1]:.3g}; the other "
                     "estimates' σ at least a quarter of the range they span along its 2-σ "
                     "interval" + (f"; {ratio_prof.note}" if ratio_prof.note else ""))
    result_fits = [fits[k][0] for k in ((VISCOUS, DYNAMIC), (VISCOUS, QUASI_STATIC),
                                        (COULOMB, DYNAMIC)) if k in fits]
    return ContactResult(IDENTIFIED, f"{law} friction, {motion} model", {}, result_fits, law,
                         motion, law_reason, motion_reason, base_scores, prof,
                         not_identifiable, held_text, notes, chosen.params, base_curves,
                         list(series), ratio_prof)
