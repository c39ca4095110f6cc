"""Calibrate a robot from three stills (paper Sec. V, Fig. 7a): the left SMA fully on, both on,
the right SMA fully on, and the relaxed body (or its length).

One joint least-squares problem over all stills fits the beta exponents (alpha, beta),
sigma_min, the length L, each side's full-actuation amplitude, the markers' arclength
fractions along the body and each still's pose, to the markers' positions in the locomotion
plane (mm, from the camera calibration's plane mapping). The model of a still is the
shape-centric body: the beta shape at A = (a_L, 0), (a_L, a_R), (0, a_R) or (0, 0), its feet
offset from the arclength constraint, the markers at their arclengths (model/shape_fit.py).

The plane's axes come from the data: the ground line through the relaxed body's markers (or
the stills' feet), "up" as the side the actuated bodies bulge to, and the left foot as the end
that fits the left still as a left-on body (both ends are fitted), so that the viewing
direction and the plane mapping's handedness do not matter. Uncertainties are the fit's
covariance scaled by the measured residual; the verdict says whether the result can be
trusted.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import brentq, least_squares

from ..camera.calibration import CameraCalibration
from ..camera.ground import chord_bulge
from ..camera.markers import MarkerSpec, detect
from ..errors import InchwormError
from ..jsonable import no_json
from ..model.params import ParameterError, RobotParams
from ..model.quadrature import tanh_sinh
from ..model.shape import InfeasibleActuation, ShapeModel
from ..model.shape_fit import marker_body_points_cm

ROLES = ("left", "both", "right")
#: a floor on each marker's position error for the detector's bias (docs/model.md section 8
#: measures 0.006 px mid-body to 0.021 px at the feet on the simulated scene)
DETECTOR_BIAS_PX = 0.01
#: the verdict's thresholds
MAX_RMS_MM = 0.3
#: how the note of a pass above MAX_RMS_MM (allowed by `max_rms_mm`) begins
ACCEPTED_ABOVE = "accepted above the default limit"
MIN_SIDE_SHARE = 0.02   # an actuated still's feet must be >= 2% of L closer than relaxed
MIN_END_RATIO = 1.5     # the other end as the left foot must fit this much worse (RMS)
TRIAL_NFEV = 20         # evaluations of the short fit that picks the left foot's end
EXP_BOUNDS = (1.5, 8.0)     # the marker rule's integrand vanishes at the bump ends above 1.5
RULE_STEP = 1 / 24      # tanh-sinh step of the shape model during the fit (1e-14 cm at the
                        # paper's robot; the exponents' bounds keep the ends integrable)


class RobotCalibrationError(InchwormError):
    """Stills that cannot calibrate a robot; the message says which and why."""


@dataclass(frozen=True)
class Uncertain:
    value: float
    sigma: float          # 1-sigma, from the covariance scaled by the measured residual


@dataclass(frozen=True)
class StillReport:
    role: str
    image: str
    rms_mm: float
    per_marker_mm: list[float]
    feet_distance_mm: float         # measured: between the end markers' fitted foot points
    model_feet_distance_mm: float   # sigma_min + Delta-lambda(A) of the fit


@dataclass(frozen=True)
class RobotCalibration:
    alpha: Uncertain
    beta: Uncertain
    sigma_min_mm: Uncertain
    length_mm: Uncertain
    a_full_left: Uncertain
    a_full_right: Uncertain
    marker_fractions: list[Uncertain]
    stills: list[StillReport]
    rms_mm: float
    passed: bool
    reasons: list[str]
    notes: list[str]
    #: the robot calibration this writes: the fitted shape, the rest from the base
    params: RobotParams = no_json()
    #: per still: fitted pose and A, detected px, for the overlay plot
    detail: dict = no_json(default_factory=dict)


# -- reading the stills --------------------------------------------------------------------
def _markers(path: str | Path, spec: MarkerSpec, n: int) -> tuple[np.ndarray, tuple]:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise RobotCalibrationError(f"{path}: not a readable image")
    det = detect(image, spec)
    if det.count != n:
        raise RobotCalibrationError(
            f"{path}: {det.count} markers found, {n} expected (check --markers and --color; "
            f"`inchworm-lab markers {path} --color ...` shows what is found)")
    return det.centres_px, image.shape[:2]


def _ground_frame(points: list[np.ndarray], relaxed: np.ndarray | None):
    """Origin and unit axes (ex along the ground, ez up) of the locomotion plane, from the
    data: the relaxed body's line, else the line through each still's two farthest markers."""
    if relaxed is not None:
        c = relaxed.mean(axis=0)
        _, _, vt = np.linalg.svd(relaxed - c)
        ex = vt[0]
    else:
        dirs = []
        for p in points:
            d = np.linalg.norm(p[:, None] - p[None], axis=-1)
            i, j = np.unravel_index(np.argmax(d), d.shape)
            v = p[j] - p[i]
            dirs.append(v / np.linalg.norm(v))
        ex = dirs[0]
        ex = np.mean([v if v @ ex >= 0 else -v for v in dirs], axis=0)
        ex /= np.linalg.norm(ex)
        c = np.mean([p.mean(axis=0) for p in points], axis=0)
    ez = np.array([-ex[1], ex[0]])
    # up: the side the actuated bodies bulge to, off the chord through their end markers
    # (camera/ground.py, which `track` and `run` orient their plane with)
    bulge = 0.0
    for p in points:
        q = (p - c) @ np.column_stack([ex, ez])
        bulge += chord_bulge(q[np.argsort(q[:, 0])]).bulge_mm
    if bulge < 0:
        ez = -ez
    return c, ex, ez


def _to_frame(p: np.ndarray, c, ex, ez) -> np.ndarray:
    return (p - c) @ np.column_stack([ex, ez])


def _feet_span(q: np.ndarray) -> float:
    return float(q[:, 0].max() - q[:, 0].min())


def _polyline(q: np.ndarray) -> float:
    q = q[np.argsort(q[:, 0])]
    return float(np.sum(np.linalg.norm(np.diff(q, axis=0), axis=1)))


# -- the model of a still ------------------------------------------------------------------
def _exact(params: RobotParams) -> ShapeModel:
    """The exact shape model at the calibration's quadrature (a ShapeSource, as the
    surrogates are, for marker_body_points_cm)."""
    return ShapeModel._with_rule(params, tanh_sinh(RULE_STEP))


def _robot(base: RobotParams, alpha, beta, sigma_min_cm, length_cm) -> RobotParams:
    return base.replace(alpha=float(alpha), beta=float(beta), sigma_min_cm=float(sigma_min_cm),
                        length_cm=float(length_cm), c_min_cm=min(base.c_min_cm,
                                                                 0.2 * float(sigma_min_cm)))


def _body_mm(model: ShapeModel, fractions: np.ndarray, al: float, ar: float) -> np.ndarray:
    """Markers (K, 2) mm in the left-foot body frame; raises InfeasibleActuation."""
    if al == 0.0 and ar == 0.0:  # the relaxed body lies flat along its length
        return np.column_stack([fractions * model.params.length_cm * 10.0,
                                np.zeros(fractions.size)])
    return marker_body_points_cm(model, fractions, np.array([al]), np.array([ar]))[0] * 10.0


def _bodies_mm(model: ShapeModel, fractions: np.ndarray, al: float, ar: float, roles
               ) -> dict[str, np.ndarray]:
    """`_body_mm` of each still in `roles` at its actuation (ACT), the actuated ones in one
    batched call."""
    out = {r: _body_mm(model, fractions, 0.0, 0.0) for r in roles if ACT[r] == (0, 0)}
    bent = [r for r in roles if r not in out]
    if bent:
        pts = marker_body_points_cm(model, fractions, np.array([al * ACT[r][0] for r in bent]),
                                    np.array([ar * ACT[r][1] for r in bent])) * 10.0
        out.update(zip(bent, pts, strict=True))
    return out


def _tangents(model: ShapeModel, body_mm: np.ndarray, al: float, ar: float) -> np.ndarray:
    """Unit tangents (K, 2) of the body at its markers (d point / d arclength)."""
    if al == 0.0 and ar == 0.0:
        return np.tile([1.0, 0.0], (len(body_mm), 1))
    d = float(model.delta_lambda(al, ar))
    with np.errstate(invalid="ignore"):
        f1 = model.slope(body_mm[:, 0] / 10.0, al, ar, d)
    f1 = np.where(np.isfinite(f1), f1, 0.0)
    n = np.sqrt(1.0 + f1 * f1)
    return np.column_stack([1.0 / n, f1 / n])


def _placed(body: np.ndarray, pose) -> np.ndarray:
    x0, z0, th = pose
    c, s = math.cos(th), math.sin(th)
    return body @ np.array([[c, s], [-s, c]]) + [x0, z0]


# -- the fit -------------------------------------------------------------------------------
@dataclass
class _Layout:
    """Where each unknown sits in the parameter vector."""

    k: int
    stills: list[str]          # roles with a pose, in order ("relaxed" last when present)
    fit_length: bool
    #: the fit's recent shape models, feasibility radii and evaluated parameter vectors
    #: (`_shape`, `_evaluated`): least squares evaluates the residual and then the Jacobian
    #: at the same point, and the Jacobian's steps in the amplitudes keep the shape model
    #: (and its radius, for the step in t); each is computed once, so the same numbers
    memo: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def n_shape(self) -> int:
        # alpha, beta, sigma_min, [L], then the amplitudes as (t, phi): A_both = t R(phi)
        # (cos phi, sin phi), R the feasible region's radius along phi, so that every still
        # the fit tries is a shape that exists (the both-on still may lie on the boundary,
        # t = 1: sigma_min is then its feet distance, as the paper defines it)
        return 6 if self.fit_length else 5

    def size(self) -> int:
        return self.n_shape + self.k + 3 * len(self.stills)

    def unpack(self, th: np.ndarray, length_mm: float):
        alpha, beta, sm = th[0], th[1], th[2]
        i = 3
        if self.fit_length:
            length = th[3]
            i = 4
        else:
            length = length_mm
        t, phi = th[i], th[i + 1]
        i += 2
        u = th[i:i + self.k]
        i += self.k
        poses = {r: th[i + 3 * j:i + 3 * j + 3] for j, r in enumerate(self.stills)}
        return alpha, beta, sm, length, t, phi, u, poses


#: entries the fit's memo keeps (a Jacobian needs at most 8 shapes at once)
MEMO_SIZE = 32


def _memo(lay: _Layout, key: tuple, make):
    """lay.memo[key], made by `make()` when absent (not kept when it raises)."""
    memo = lay.memo
    if key not in memo:
        if len(memo) >= MEMO_SIZE:
            memo.clear()
        memo[key] = make()
    return memo[key]


def _shape(lay: _Layout, th: np.ndarray, base: RobotParams, length_mm: float):
    alpha, beta, sm, length, t, phi, u, poses = lay.unpack(th, length_mm)
    shape_key = ("model", float(alpha), float(beta), float(sm), float(length))
    model = _memo(lay, shape_key, lambda: _exact(_robot(base, alpha, beta, sm / 10.0,
                                                        length / 10.0)))
    c, s = math.cos(phi), math.sin(phi)
    r = _memo(lay, ("radius", *shape_key[1:], float(phi)),
              lambda: float(model.boundary_scale(c, s)[0]))
    al, ar = t * r * c, t * r * s
    return model, al, ar, np.clip(u, 0.0, 1.0), poses, length


def _evaluated(lay: _Layout, th: np.ndarray, base: RobotParams, length_mm: float):
    """`_shape` at th and the stills' bodies (mm, body frame) there, remembered by th."""
    th = np.array(th, dtype=float)  # its own copy: the poses kept are views of it
    def make():
        model, al, ar, uc, poses, length = _shape(lay, th, base, length_mm)
        return model, al, ar, uc, poses, length, _bodies_mm(model, uc, al, ar, lay.stills)
    return _memo(lay, ("th", th.tobytes(), length_mm), make)


ACT = {"left": (1, 0), "both": (1, 1), "right": (0, 1), "relaxed": (0, 0)}


def _model_points(lay: _Layout, th: np.ndarray, base: RobotParams, length_mm: float
                  ) -> dict[str, np.ndarray]:
    *_, poses, _, bodies = _evaluated(lay, th, base, length_mm)
    return {r: _placed(b, poses[r]) for r, b in bodies.items()}


def _jacobian(th, lay, base, length_mm, meas) -> np.ndarray:
    """d residual / d parameters: the shape's (alpha, beta, sigma_min, L, amplitudes) by
    forward differences, the marker fractions and the poses exactly."""
    k, n = lay.k, th.size
    rows = 2 * k * len(lay.stills)
    jac = np.zeros((rows, n))
    try:
        model, al, ar, uc, poses, length, bodies = _evaluated(lay, th, base, length_mm)
        base_pts = {r: _placed(bodies[r], poses[r]) for r in lay.stills}
        for i in range(lay.n_shape):
            step = 1e-6 * max(1.0, abs(th[i]))
            t2 = th.copy()
            t2[i] += step
            pts = _model_points(lay, t2, base, length_mm)
            jac[:, i] = np.concatenate([(pts[r] - base_pts[r]).ravel()
                                        for r in lay.stills]) / step
    except (InfeasibleActuation, ParameterError, FloatingPointError, ValueError):
        return np.eye(rows, n) * 1e3
    for j, r in enumerate(lay.stills):
        x0, z0, t = poses[r]
        c, s = math.cos(t), math.sin(t)
        b = bodies[r]
        tan = _tangents(model, b, al * ACT[r][0], ar * ACT[r][1])
        row0 = 2 * k * j
        ip = lay.n_shape + k + 3 * j
        for m in range(k):
            rx, rz = row0 + 2 * m, row0 + 2 * m + 1
            jac[rx, ip], jac[rz, ip + 1] = 1.0, 1.0
            jac[rx, ip + 2] = -b[m, 0] * s - b[m, 1] * c
            jac[rz, ip + 2] = b[m, 0] * c - b[m, 1] * s
            dx, dz = tan[m] * length  # d body point / d u_m (mm)
            jac[rx, lay.n_shape + m] = dx * c - dz * s
            jac[rz, lay.n_shape + m] = dx * s + dz * c
    return jac


def _residual(th, lay, base, length_mm, meas) -> np.ndarray:
    try:
        pts = _model_points(lay, th, base, length_mm)
    except (InfeasibleActuation, ParameterError, FloatingPointError, ValueError):
        return np.full(sum(m.size for m in meas.values()), 1e3)
    return np.concatenate([(pts[r] - meas[r]).ravel() for r in lay.stills])


def _initial(stills: dict[str, np.ndarray], relaxed_len_mm: float, k: int,
             base: RobotParams) -> tuple[float, float, float, ShapeModel]:
    """A start that does not depend on the paper's robot: alpha = beta = 2, sigma_min from
    the both-on still's feet, each side's amplitude solving its still's feet distance; and
    the shape model of that start."""
    span_both = _feet_span(stills["both"])
    sm = min(0.97 * span_both, 0.95 * relaxed_len_mm)
    model = _exact(_robot(base, 2.0, 2.0, sm / 10.0, relaxed_len_mm / 10.0))
    amps = []
    for role, direction in (("left", (1.0, 0.0)), ("right", (0.0, 1.0))):
        want = (_feet_span(stills[role]) - sm) / 10.0  # Delta-lambda (cm) this still shows
        top = float(model.boundary_scale(*direction)[0]) * 0.999

        def g(a, d=direction, w=want):
            return float(model.delta_lambda(a * d[0], a * d[1])) - w
        try:
            amps.append(brentq(g, 1e-6, top, xtol=1e-10) if g(1e-6) * g(top) < 0 else
                        0.5 * top)
        except (InfeasibleActuation, ValueError):
            amps.append(0.5 * top)
    # both at once must be feasible too: where the single-side amplitudes are not, shrink them
    # along their direction into the feasible region
    scale = float(model.boundary_scale(amps[0], amps[1])[0])
    if scale < 1.02:
        amps = [a * 0.95 * scale for a in amps]
    return sm, amps[0], amps[1], model


def _pose0(q: np.ndarray) -> np.ndarray:
    a = q[np.argmin(q[:, 0])]
    b = q[np.argmax(q[:, 0])]
    return np.array([a[0], a[1], math.atan2(b[1] - a[1], b[0] - a[0])])


def fit_stills(stills: dict[str, np.ndarray], length_mm: float | None = None,
               relaxed: np.ndarray | None = None, base: RobotParams | None = None,
               floor_mm: float = 0.0, start: np.ndarray | None = None,
               max_nfev: int = 100, restarts: int = 5):
    """The joint fit on marker positions already in the ground frame (mm, markers in the
    body's order), from `start` (a previous fit's parameters) or a start of its own, each
    least-squares run stopping after `max_nfev` evaluations and restarted up to `restarts`
    times while that lowers the cost. The covariance is (J^T J)^-1 (s^2 + floor_mm^2): the
    measured residual variance s^2, plus a floor for the marker detector's bias, which the
    residual does not show where the fit absorbs it. Returns (parameters, covariance,
    layout, residuals, length_mm, the shape parameters at a bound)."""
    base = base or RobotParams()
    k = len(stills["both"])
    meas = dict(stills)
    roles = list(ROLES)
    if relaxed is not None:
        meas["relaxed"] = relaxed
        roles.append("relaxed")
        relaxed_len = _polyline(relaxed)
        fit_length = length_mm is None
        length0 = length_mm or relaxed_len
    else:
        if length_mm is None:
            raise RobotCalibrationError("give the relaxed still (--relaxed) or the body's "
                                        "length (--length-mm)")
        fit_length = False
        length0 = length_mm
    lay = _Layout(k, roles, fit_length)
    sm0, al0, ar0, m0 = _initial(stills, length0, k, base)
    if relaxed is not None:
        x = relaxed[:, 0] - relaxed[:, 0].min()
        u0 = np.clip(x / length0, 0, 1)
    else:
        u0 = np.linspace(0.0, 1.0, k)
    phi0 = math.atan2(ar0, al0)
    r0 = float(m0.boundary_scale(math.cos(phi0), math.sin(phi0))[0])
    th = [2.0, 2.0, sm0] + ([length0] if fit_length else []) + [
        min(math.hypot(al0, ar0) / r0, 0.95), phi0, *u0]
    for r in roles:
        th += list(_pose0(meas[r]))
    lo = [EXP_BOUNDS[0], EXP_BOUNDS[0], 0.2 * length0] + ([0.5 * length0] if fit_length
                                                          else []) + [0.0, 0.01] + [0.0] * k
    hi = [EXP_BOUNDS[1], EXP_BOUNDS[1], 0.999 * length0 * (1.5 if fit_length else 1.0)] + (
        [1.5 * length0] if fit_length else []) + [1.0, math.pi / 2 - 0.01] + [1.0] * k
    lo += [-np.inf, -np.inf, -math.pi] * len(roles)
    hi += [np.inf, np.inf, math.pi] * len(roles)
    th0 = np.clip(np.array(th if start is None else start, float), np.array(lo) + 1e-9,
                  np.array(hi) - 1e-9)
    # trust-region reflective, restarted from where it stopped while that still lowers the
    # cost: a trust region collapsed near a bound ends a run before the minimum
    def solve(x0):
        return least_squares(_residual, x0, jac=_jacobian, bounds=(lo, hi), x_scale="jac",
                             method="trf", args=(lay, base, length0, meas), xtol=1e-9,
                             ftol=1e-10, gtol=1e-10, max_nfev=max_nfev)

    sol = solve(th0)
    for _ in range(restarts):
        run = solve(sol.x)
        improved = run.cost < sol.cost * (1 - 1e-4)
        if run.cost < sol.cost:
            sol = run
        if not improved:
            break
    r = sol.fun
    dof = max(r.size - th0.size, 1)
    s2 = float(r @ r) / dof
    jtj = sol.jac.T @ sol.jac
    cov = np.linalg.pinv(jtj) * (s2 + floor_mm ** 2)
    # a marker fraction at 0 or 1 is a marker on a foot, and t = 1 the both-on still at full
    # overlap: neither is a fit stuck at its bound
    full = lay.n_shape - 2
    at_bound = [i for i in range(lay.n_shape) if np.isfinite(lo[i]) and
                not (i == full and abs(sol.x[i] - 1.0) < 1e-6) and
                (abs(sol.x[i] - lo[i]) < 1e-6 * max(1.0, abs(lo[i])) or
                 abs(sol.x[i] - hi[i]) < 1e-6 * max(1.0, abs(hi[i])))]
    return sol.x, cov, lay, r, length0, at_bound


def calibrate_robot(left: str | Path, both: str | Path, right: str | Path,
                    camera: CameraCalibration, relaxed: str | Path | None = None,
                    length_mm: float | None = None, n_markers: int = 7,
                    spec: MarkerSpec | None = None, base: RobotParams | None = None,
                    max_rms_mm: float = MAX_RMS_MM) -> RobotCalibration:
    """Detect the markers in the stills, fit the robot, and judge the result.

    `max_rms_mm` raises the residual a passing calibration may have above the default
    `MAX_RMS_MM` (a body whose shape is known not to be a beta curve, e.g. the Cosserat rod):
    such a pass says so in its notes, with the residual, and every other check still holds."""
    if not MAX_RMS_MM <= max_rms_mm <= 50.0:
        raise RobotCalibrationError(f"the residual limit {max_rms_mm * 1000:g} µm must be "
                                    f"{MAX_RMS_MM * 1000:g}-50000 µm (the default is the "
                                    "lowest)")
    if camera.plane_homography is None:
        raise RobotCalibrationError("the camera calibration has no locomotion-plane mapping: "
                                    "calibrate the camera with --plane-view")
    if relaxed is None and length_mm is None:
        raise RobotCalibrationError("give the relaxed still (--relaxed) or the body's length "
                                    "(--length-mm)")
    if length_mm is not None and not 1.0 <= length_mm <= 2000.0:
        raise RobotCalibrationError(f"--length-mm {length_mm}: outside 1..2000 mm")
    base = base or RobotParams()
    spec = spec or MarkerSpec(brightness=160, max_area_px=8000, count=n_markers)
    paths = {"left": left, "both": both, "right": right}
    if relaxed is not None:
        paths["relaxed"] = relaxed
    px, sizes = {}, {}
    for role, path in paths.items():
        px[role], sizes[role] = _markers(path, spec, n_markers)
    if len(set(sizes.values())) > 1:
        raise RobotCalibrationError("the stills differ in size: " + ", ".join(
            f"{Path(paths[r]).name} {s[1]}x{s[0]}" for r, s in sizes.items()))
    plane = {r: camera.pixels_to_plane_mm(p) for r, p in px.items()}
    c, ex, ez = _ground_frame([plane[r] for r in ROLES], plane.get("relaxed"))
    q = {r: _to_frame(p, c, ex, ez) for r, p in plane.items()}
    _check_roles(paths, q, relaxed, length_mm)
    floor = DETECTOR_BIAS_PX * (camera.mm_per_px() or 0.0)
    # which end is the left foot: the one for which the left still is a left-on body and the
    # right still a right-on one. Where a bump peaks does not tell (its mode moves past the
    # middle when alpha > beta), so both ends are fitted and the better kept; the robot being
    # mirror-symmetric, the other end is the same stills with the sides' roles swapped.
    # A short trial fit of each end picks one (both are fitted in full where it is close).
    trials = []
    for sign in (1.0, -1.0):
        qs = {r: _to_frame(p, c, sign * ex, ez) for r, p in plane.items()}
        order = {r: np.argsort(v[:, 0]) for r, v in qs.items()}
        qs = {r: v[order[r]] for r, v in qs.items()}
        relaxed_q = qs.pop("relaxed", None)
        fit = fit_stills(qs, length_mm, relaxed_q, base, floor, max_nfev=TRIAL_NFEV,
                         restarts=0)
        trials.append([float(fit[3] @ fit[3]), sign, order, qs, relaxed_q, fit])
    trials.sort(key=lambda f: f[0])
    close = math.sqrt(trials[1][0] / max(trials[0][0], 1e-300)) < 2 * MIN_END_RATIO
    for t in trials[:2 if close else 1]:
        t[5] = fit_stills(t[3], length_mm, t[4], base, floor, start=t[5][0])
        t[0] = float(t[5][3] @ t[5][3])
    trials.sort(key=lambda f: f[0])
    (cost, sign, order, q, relaxed_q, fit), other = trials
    th, cov, lay, resid, length0, at_bound = fit
    cal = _report(th, cov, lay, resid, length0, at_bound, paths, px, order, q, relaxed_q,
                  base, camera, (c, sign * ex, ez), max_rms_mm)
    ratio = math.sqrt(other[0] / max(cost, 1e-300))
    if cal.rms_mm > max_rms_mm:
        worst = max(cal.stills, key=lambda st: st.rms_mm)
        cal.reasons.append(f"largest misfit {worst.image} (RMS {worst.rms_mm:.2f} mm); check "
                           "that LEFT shows the left SMA alone fully on, BOTH both, RIGHT the "
                           "right alone, and that nothing moved the camera")
    elif ratio < MIN_END_RATIO:
        cal.reasons.append(
            f"the stills do not tell which end is the left foot: with the feet swapped they "
            f"fit only {ratio:.2f}x as far off (is each side's still that side alone, fully "
            "on?)")
    cal.notes.insert(0, f"left foot found: with the feet swapped the stills fit {ratio:.0f}x "
                        "worse (residual RMS" + (")" if close else ", by a short trial fit)"))
    return replace(cal, passed=not cal.reasons)


def _check_roles(paths, q, relaxed, length_mm) -> None:
    """Stills given in the wrong order, not actuated as claimed, or longer than the length
    given: say which. (LEFT and RIGHT given the other way round cannot be told from the
    viewing direction: the LEFT still defines which side is the left.)"""
    spans = {r: _feet_span(v) for r, v in q.items()}
    relaxed_len = _polyline(q["relaxed"]) if "relaxed" in q else length_mm
    # the both-on still has the shortest feet distance
    both = min(ROLES, key=lambda r: spans[r])
    if both != "both":
        rest = iter(Path(paths[r]).name for r in ROLES if r != both)
        given = [Path(paths[both]).name if role == "both" else next(rest) for role in ROLES]
        raise RobotCalibrationError(
            "the stills seem to be in another order: give them as LEFT BOTH RIGHT = "
            + " ".join(given) + " (left SMA on, both on, right SMA on; the both-on still has "
            "the feet closest together)")
    if relaxed is None and length_mm is not None:
        longest = max(_polyline(q[r]) for r in ROLES)
        if longest > 1.02 * length_mm:
            raise RobotCalibrationError(
                f"--length-mm {length_mm:g} is shorter than the body the stills show "
                f"({longest:.1f} mm along its markers)")
    for role in ROLES:
        if relaxed_len and spans[role] > (1 - MIN_SIDE_SHARE) * relaxed_len:
            raise RobotCalibrationError(
                f"{Path(paths[role]).name}: its feet are {spans[role]:.1f} mm apart, as far as "
                f"the relaxed body's {relaxed_len:.1f} mm: the {role} still does not show "
                + ("both sides" if role == "both" else f"the {role} side") + " actuated")


def _report(th, cov, lay, resid, length0, at_bound, paths, px, order, q, relaxed_q, base,
            camera, frame, max_rms_mm: float = MAX_RMS_MM) -> RobotCalibration:
    alpha, beta, sm, length, t_full, _, u, poses = lay.unpack(th, length0)
    model0, al, ar, _, _, _ = _shape(lay, th, base, length0)
    sd = np.sqrt(np.clip(np.diag(cov), 0, None))
    i_len = 3 if lay.fit_length else None
    length_sd = float(sd[i_len]) if i_len is not None else 0.0
    unc = [Uncertain(float(v), float(s)) for v, s in zip(th, sd, strict=True)]
    fr = [unc[lay.n_shape + j] for j in range(lay.k)]
    # the amplitudes' uncertainty through the (t, phi) parametrisation and the shape
    g = np.zeros((2, th.size))
    for i in range(lay.n_shape):
        step = 1e-6 * max(1.0, abs(th[i]))
        t2 = th.copy()
        t2[i] += step
        try:
            _, bl, br, _, _, _ = _shape(lay, t2, base, length0)
        except InfeasibleActuation:
            t2[i] -= 2 * step
            _, bl, br, _, _, _ = _shape(lay, t2, base, length0)
            step = -step
        g[:, i] = [(bl - al) / step, (br - ar) / step]
    cov_a = g @ cov @ g.T
    amp_l = Uncertain(float(al), float(math.sqrt(max(cov_a[0, 0], 0.0))))
    amp_r = Uncertain(float(ar), float(math.sqrt(max(cov_a[1, 1], 0.0))))
    robot = _robot(base, alpha, beta, sm / 10.0, length / 10.0).replace(
        gain_left=float(al), gain_right=float(ar), a_max_cm=float(max(al, ar)),
        marker_fractions=tuple(float(v) for v in u))
    model = _exact(robot)
    meas = dict(q)
    if relaxed_q is not None:
        meas["relaxed"] = relaxed_q
    per = resid.reshape(-1, lay.k, 2)
    stills, reasons, notes = [], [], []
    detail = {"frame": frame, "camera": camera}
    for j, role in enumerate(lay.stills):
        err = np.linalg.norm(per[j], axis=1)
        fl, fr_ = ACT[role]
        d = float(model.delta_lambda(al * fl, ar * fr_)) * 10.0
        m = meas[role]
        stills.append(StillReport(role, Path(paths[role]).name, float(np.sqrt(np.mean(err ** 2))),
                                  [float(e) for e in err], _feet_span(m), sm + d))
        detail[role] = {"pose": poses[role].tolist(), "a": (al * fl, ar * fr_),
                        "px": px[role][order[role]], "image": str(paths[role])}
    rms = float(np.sqrt(np.mean(np.sum(per ** 2, axis=2))))
    if rms > max_rms_mm:
        reasons.append(f"residual RMS {rms:.3f} mm above {max_rms_mm:g} mm: the stills do not "
                       "fit one beta-shaped body (markers mis-detected, or a still moved)")
    elif rms > MAX_RMS_MM:
        notes.append(f"{ACCEPTED_ABOVE}: residual RMS {rms:.3f} mm against "
                     f"{MAX_RMS_MM} mm, allowed up to {max_rms_mm:g} mm: the body is not one "
                     "beta shape to the markers' accuracy, and what is predicted from this "
                     "calibration carries that misfit")
    names = (["alpha", "beta", "sigma_min"] + (["length"] if lay.fit_length else [])
             + ["the both-on actuation", "the sides' balance"])
    bound = [names[i] for i in at_bound if i < len(names)]
    if bound:
        reasons.append(f"parameters at a bound of the fit: {', '.join(bound)}")
    for side, a in (("left", al), ("right", ar)):
        if a < 1e-3:
            reasons.append(f"the {side} side is not actuated in its stills (amplitude {a:.2g})")
    if t_full > 1 - 1e-6:
        notes.append("the both-on still is at full overlap (Delta-lambda = 0): sigma_min is "
                     "its feet distance, as the paper defines it")
    if not lay.fit_length:
        notes.append(f"length fixed at {length0:g} mm" + ("" if relaxed_q is None else
                                                          " (given with --length-mm)"))
    notes.append(f"friction, contact and mass parameters from the base calibration "
                 f"(rho0 {base.rho0_g_per_cm:g} g/cm, mu {base.mu_high_g_per_cm_s:g}/"
                 f"{base.mu_low_g_per_cm_s:g}, f_GND {base.f_gnd_cm * 10:g} mm, c_min "
                 f"{robot.c_min_cm * 10:g} mm)")
    return RobotCalibration(
        unc[0], unc[1], unc[2], Uncertain(float(length), length_sd), amp_l, amp_r,
        fr, stills, rms, not reasons, reasons, notes, robot, detail)


def plot_calibration(cal: RobotCalibration, path: str | Path) -> Path:
    """Each still with its detected markers and the fitted body (the paper's Fig. 7a)."""
    from ..view.plots import _pyplot
    plt = _pyplot()
    roles = [r for r in ("left", "both", "right", "relaxed") if r in cal.detail]
    fig, axes = plt.subplots(1, len(roles), figsize=(4.2 * len(roles), 3.6))
    c, ex, ez = cal.detail["frame"]
    camera: CameraCalibration = cal.detail["camera"]
    model = _exact(cal.params)
    for ax, role in zip(np.atleast_1d(axes), roles, strict=True):
        d = cal.detail[role]
        img = cv2.imread(d["image"], cv2.IMREAD_COLOR)
        if img is not None:
            ax.imshow(img[..., ::-1])
        al, ar = d["a"]
        dl = float(model.delta_lambda(al, ar))
        sig = np.linspace(0, cal.params.sigma_min_cm + dl, 80)
        body = np.column_stack([sig, model.height(sig, al, ar, dl)]) * 10.0
        curve = _placed(body, d["pose"])
        plane = c + curve[:, :1] * ex + curve[:, 1:] * ez
        cpx = camera.plane_mm_to_pixels(plane)
        ax.plot(cpx[:, 0], cpx[:, 1], "-", color="lime", lw=1.5, label="fitted body")
        ax.plot(d["px"][:, 0], d["px"][:, 1], "x", color="red", ms=6, label="markers")
        pad = 30
        ax.set_xlim(cpx[:, 0].min() - pad, cpx[:, 0].max() + pad)
        lo, hi = min(cpx[:, 1].min(), d["px"][:, 1].min()), max(cpx[:, 1].max(),
                                                                  d["px"][:, 1].max())
        ax.set_ylim(hi + pad, lo - pad)
        rms = next(s.rms_mm for s in cal.stills if s.role == role)
        ax.set_title(f"{role}: RMS {rms * 1000:.0f} µm", fontsize=9)
        ax.set_xticks([])
        ax.set_yticks([])
    np.atleast_1d(axes)[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"alpha {cal.alpha.value:.3f}, beta {cal.beta.value:.3f}, sigma_min "
                 f"{cal.sigma_min_mm.value:.2f} mm, L {cal.length_mm.value:.2f} mm - "
                 + ("FAILED" if not cal.passed else
                    f"PASSED at {cal.rms_mm * 1000:.0f} µm RMS, above the default "
                    f"{MAX_RMS_MM * 1000:.0f} µm limit" if cal.rms_mm > MAX_RMS_MM else
                    "PASSED"), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)

