"""Straight-line body-frame locomotion (paper eqs. 7-8, 10, 13-16): quasi-static and dynamic.

Body frame at the left foot, x along the feet line. With Omega the vertical body velocity (the
world velocity of the centre of mass), the locked momentum is p = m Omega (m = rho0 L; the
locked inertia's x-x entry), and the connection gives the foot velocity

    xi = Omega - grad CoM_x(A) . dA/dt          (A_loc = +grad CoM_x; see docs/model.md)

so that in free space (p = 0) the world CoM stays put. Straight-line ad* = 0, so

    dp/dt = F_x = -c(A) xi - k(A) dDelta-lambda/dt        (contact.py)

* quasi-static (m -> 0): F = 0, xi = -K(A) grad Delta-lambda . dA/dt with K = k/c, and the
  displacement per leg is the line integral  -int K dDelta-lambda  along the gait's path.
* dynamic: integrate X_com' = Omega, m Omega' = F with LSODA (stiff-capable), piece by piece
  between gait corners and friction switches; a step (instantaneous SMA switch-off) is the
  exact impulsive limit: X_com is continuous and m dOmega = int (c grad CoM - k grad Dl) . dA.

c(A) and k(A) are smooth between friction switches; switches along each leg are located by
bisection to 1e-12 of the leg, and every smooth piece is integrated by Gauss-Legendre (the
quasi-static integral and the step impulses) or by Chebyshev interpolation of c and k in time
(dynamic), each with an error estimate from a second, coarser rule.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial import chebyshev as C
from numpy.polynomial import legendre
from scipy.integrate import odeint

from .contact import friction
from .gait import Gait, Leg
from .params import RobotParams
from .shape import ShapeModel
from .surrogate import ShapeSurrogate, load_surrogate

GL_NODES = 16
SWITCH_TOL = 1e-12
SAMPLES_PER_LEG = 17


@dataclass
class LocomotionResult:
    """Outcome of a locomotion solve; lengths in cm, times in s."""

    solver: str
    t_s: np.ndarray
    foot_x_cm: np.ndarray
    displacement_per_cycle_cm: list[float]
    estimated_error_cm: float
    a_left: np.ndarray = field(default_factory=lambda: np.empty(0))
    a_right: np.ndarray = field(default_factory=lambda: np.empty(0))
    notes: list[str] = field(default_factory=list)


class Locomotion:
    """Solvers for one robot: shape quantities from the certified surrogate, friction from
    the exact contact computation on the surrogate's Delta-lambda."""

    def __init__(self, params: RobotParams, surrogate: ShapeSurrogate | None = None,
                 gl_nodes: int = GL_NODES):
        self.params = params
        self.gl_nodes = gl_nodes
        self.surrogate = surrogate or load_surrogate(params)
        self.shape: ShapeModel = self.surrogate.shape

    # -- shape-space fields ------------------------------------------------------------------
    def fields(self, al, ar):
        """Delta-lambda, grad Delta-lambda (N,2), grad CoM (N,2), damping c, coupling k."""
        val, gl, gr = self.surrogate.evaluate(al, ar, gradient=True)
        dlam = val[..., 0]
        fr = friction(self.params, self.shape, al, ar, dlam)
        g_dl = np.stack([gl[..., 0], gr[..., 0]], axis=-1)
        g_com = np.stack([gl[..., 1], gr[..., 1]], axis=-1)
        return dlam, g_dl, g_com, fr

    def switch_points(self, leg: Leg) -> np.ndarray:
        """Leg fractions where the friction law changes branch (sorted, in (0, 1)).

        Multisection: every bracket whose end signatures differ is probed at 15 interior
        points per round (all brackets in one batch); each neighbouring probe pair that
        differs becomes a bracket of the next round, so close or repeated switches are all
        kept. Switches closer together than 1/(16 * SAMPLES_PER_LEG) of the leg *and* of
        equal signature on both sides can hide each other; that is the stated resolution.
        """
        s = np.linspace(0.0, 1.0, SAMPLES_PER_LEG)
        sig = self._signature(*leg.at(s))
        k = np.flatnonzero(sig[1:] != sig[:-1])
        lo, hi, sig_lo, sig_hi = s[k], s[k + 1], sig[k], sig[k + 1]
        probes = np.arange(1, 16) / 16.0
        while lo.size and np.max(hi - lo) > SWITCH_TOL:
            pts = lo[:, None] + (hi - lo)[:, None] * probes[None, :]
            sig_pts = self._signature(*leg.at(pts.ravel())).reshape(pts.shape)
            grid = np.concatenate([lo[:, None], pts, hi[:, None]], axis=1)
            sg = np.concatenate([sig_lo[:, None], sig_pts, sig_hi[:, None]], axis=1)
            r, c = np.nonzero(sg[:, 1:] != sg[:, :-1])
            lo, hi, sig_lo, sig_hi = grid[r, c], grid[r, c + 1], sg[r, c], sg[r, c + 1]
        return np.unique(0.5 * (lo + hi))

    def _signature(self, al, ar):
        dlam = self.surrogate.delta_lambda(al, ar)
        return friction(self.params, self.shape, al, ar, dlam).signature

    def _pieces(self, leg: Leg) -> list[tuple[float, float]]:
        edges = np.concatenate([[0.0], self.switch_points(leg), [1.0]])
        return [(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a]

    def _leg_integral(self, leg: Leg, integrand):
        """int_0^1 integrand(s) ds over a leg: Gauss-Legendre in tau on each smooth piece,
        s = a + (b - a) smoothstep(tau), which makes the square-root behaviour of contact
        lengths at a lift-off switch smooth. Returns (value, |value - value with n/2 nodes|)."""
        n = self.gl_nodes
        x, w = legendre.leggauss(n)
        xh, wh = legendre.leggauss(n // 2)
        tau = 0.5 * (np.concatenate([x, xh]) + 1.0)
        wt = 0.5 * np.concatenate([w, wh]) * _smoothstep_slope(tau)
        total, coarse = 0.0, 0.0
        for a, b in self._pieces(leg):
            vals = integrand(a + (b - a) * _smoothstep(tau)) * wt * (b - a)
            total += float(np.sum(vals[:n]))
            coarse += float(np.sum(vals[n:]))
        return total, abs(total - coarse)

    # -- quasi-static ------------------------------------------------------------------------
    def qs_leg(self, leg: Leg) -> tuple[float, float]:
        """Foot displacement over one leg with inertia neglected, and its error estimate."""
        da = np.subtract(leg.a1, leg.a0)
        if not np.any(da):
            return 0.0, 0.0

        def integrand(s):
            al, ar = leg.at(s)
            _, g_dl, _, fr = self.fields(al, ar)
            return -fr.quasi_static_ratio * (g_dl @ da)

        return self._leg_integral(leg, integrand)

    def quasi_static(self, gait: Gait, cycles: int = 1, samples_per_leg: int = 0
                     ) -> LocomotionResult:
        legs = gait.legs()
        per_leg = [self.qs_leg(leg) for leg in legs]
        cycle = sum(v for v, _ in per_leg)
        err = sum(e for _, e in per_leg) + self._surrogate_error(gait)
        t, x = [float(gait.t_s[0])], [0.0]
        x_now = 0.0
        span = gait.period_s or gait.duration_s
        for k in range(cycles):
            off = k * span
            for leg, (dx, _) in zip(legs, per_leg, strict=True):
                moves = not leg.is_step and bool(np.any(np.subtract(leg.a1, leg.a0)))
                for j in range(1, samples_per_leg if moves else 0):
                    frac = j / samples_per_leg
                    a_mid = tuple(float(v) for v in leg.at(frac))
                    sub = Leg(leg.t0_s, leg.t0_s + frac * (leg.t1_s - leg.t0_s), leg.a0, a_mid)
                    t.append(off + sub.t1_s)
                    x.append(x_now + self.qs_leg(sub)[0])
                x_now += dx
                t.append(off + leg.t1_s)
                x.append(x_now)
        t_arr = np.array(t)
        return LocomotionResult("quasi-static", t_arr, np.array(x), [cycle] * cycles, err,
                                *gait.at(t_arr))

    # -- dynamic -------------------------------------------------------------------------------
    def step_impulse(self, leg: Leg) -> tuple[float, float]:
        """m * (jump of Omega) across an instantaneous leg, and its error estimate."""
        da = np.subtract(leg.a1, leg.a0)

        def integrand(s):
            al, ar = leg.at(s)
            _, g_dl, g_com, fr = self.fields(al, ar)
            return fr.damping_g_per_s * (g_com @ da) - fr.coupling_g_per_s * (g_dl @ da)

        return self._leg_integral(leg, integrand)

    def dynamic(self, gait: Gait, cycles: int = 1, rtol: float = 1e-8, mass_g: float | None = None,
                cheb_nodes: int = 24, samples_per_piece: int = 8) -> LocomotionResult:
        """Integrate the body-frame dynamics over `cycles` repetitions of a periodic gait (or
        once over a non-periodic one), starting at rest with the left foot at x = 0."""
        m = self.params.mass_g if mass_g is None else float(mass_g)
        legs = gait.legs()
        span = gait.period_s or gait.duration_s
        com0 = float(self.surrogate.com_x(gait.a_left[0], gait.a_right[0]))
        x_com, omega = com0, 0.0
        t_out, x_out = [float(gait.t_s[0])], [0.0]
        err = self._surrogate_error(gait) * cycles
        cyc_start, per_cycle = 0.0, []
        nodes = np.cos(np.pi * (np.arange(cheb_nodes) + 0.5) / cheb_nodes)  # Chebyshev-Gauss
        plans = [self._leg_plan(leg, m, nodes) for leg in legs]
        for k in range(cycles):
            off = k * span
            for leg, plan in zip(legs, plans, strict=True):
                if leg.is_step:
                    jump, e = plan
                    omega += jump / m
                    err += abs(e) / max(self._min_damping(leg), 1e-300)
                    com_after = float(self.surrogate.com_x(*leg.a1))
                    t_out.append(off + leg.t1_s)
                    x_out.append(x_com - com_after)
                    continue
                for t0, t1, coef in plan:
                    ts, ys = self._integrate_piece(t0, t1, coef, m, (x_com, omega), rtol,
                                                   samples_per_piece)
                    x_com, omega = ys[-1]
                    a_l, a_r = leg.at((ts - leg.t0_s) / (leg.t1_s - leg.t0_s))
                    com = self.surrogate.com_x(a_l, a_r)
                    t_out.extend(off + ts[1:])
                    x_out.extend(ys[1:, 0] - com[1:])
            per_cycle.append(x_out[-1] - cyc_start)
            cyc_start = x_out[-1]
        t_arr = np.array(t_out)
        # LSODA's local error control: about rtol of the distance the CoM travelled
        err += 10.0 * rtol * float(np.sum(np.abs(np.diff(x_out)))) + 1e-3 * rtol
        res = LocomotionResult("dynamic", t_arr, np.array(x_out), per_cycle, err,
                               *gait.at(t_arr))
        res.notes.append(f"mass {m:g} g, LSODA rtol {rtol:g}")
        return res

    def _leg_plan(self, leg: Leg, m: float, nodes: np.ndarray):
        """For a step: (m dOmega, error). For a timed leg: per smooth piece the Chebyshev
        coefficients in local time of c(t), q(t) = k dDl/dt and g(t) = grad CoM . dA/dt."""
        if leg.is_step:
            return self.step_impulse(leg)
        da = np.subtract(leg.a1, leg.a0)
        dur = leg.t1_s - leg.t0_s
        rate = da / dur
        pieces = []
        deg = nodes.size - 1
        for a, b in self._pieces(leg):
            # interpolate in tau, s = a + (b - a) smoothstep(tau): smooth at lift-off switches
            s = a + (b - a) * _smoothstep(0.5 * (nodes + 1.0))
            al, ar = leg.at(s)
            _, g_dl, g_com, fr = self.fields(al, ar)
            vals = np.stack([fr.damping_g_per_s, fr.coupling_g_per_s * (g_dl @ rate),
                             g_com @ rate], axis=1)
            coef = _chop(C.chebfit(nodes, vals, deg))
            pieces.append((leg.t0_s + a * dur, leg.t0_s + b * dur, coef))
        return pieces

    @staticmethod
    def _integrate_piece(t0, t1, coef, m, y0, rtol, samples):
        """LSODA (scipy's odeint: switches to BDF when the problem is stiff, which it is for
        small m) on one smooth piece, with the analytic Jacobian. `coef` holds the Chebyshev
        coefficients in tau (t = t0 + (t1 - t0) smoothstep(tau)) of c, q and g."""
        cols = [list(map(float, coef[:, j])) for j in range(3)]
        dur = t1 - t0

        def coeffs(t):
            u = min(max((t - t0) / dur, 0.0), 1.0)
            z = 2.0 * _smoothstep_inverse(u) - 1.0
            return [_clenshaw(z, c) for c in cols]

        def rhs(y, t):
            c, q, g = coeffs(t)
            return [y[1], (-c * (y[1] - g) - q) / m]

        def jac(y, t):
            u = min(max((t - t0) / dur, 0.0), 1.0)
            c = _clenshaw(2.0 * _smoothstep_inverse(u) - 1.0, cols[0])
            return [[0.0, 1.0], [0.0, -c / m]]

        t_eval = np.linspace(t0, t1, samples + 1)
        ys, info = odeint(rhs, list(y0), t_eval, Dfun=jac, rtol=rtol, atol=rtol * 1e-3,
                          full_output=True, mxstep=100000)
        if info["message"] != "Integration successful.":
            raise RuntimeError(f"dynamic integration failed on [{t0}, {t1}] s: "
                               f"{info['message']}")
        return t_eval, ys

    def _min_damping(self, leg: Leg) -> float:
        """Smallest damping c at the end of a step: an impulse error dJ moves X by dJ / c."""
        return float(self.fields(*leg.at(np.array([1.0])))[3].damping_g_per_s[0])

    def _surrogate_error(self, gait: Gait) -> float:
        """Displacement error from the surrogate's gradient error along the path."""
        rep = self.surrogate.report or self.surrogate.validate()
        path = float(np.sum(np.hypot(np.diff(gait.a_left), np.diff(gait.a_right))))
        return path * rep.gradient_max_error["delta_lambda_cm"]


def _smoothstep(tau):
    return tau * tau * (3.0 - 2.0 * tau)


def _smoothstep_slope(tau):
    return 6.0 * tau * (1.0 - tau)


def _smoothstep_inverse(u: float) -> float:
    """tau in [0, 1] with smoothstep(tau) = u (the middle root of the cubic)."""
    return 0.5 - math.sin(math.asin(1.0 - 2.0 * u) / 3.0)


def _chop(coef: np.ndarray, rel: float = 1e-15) -> np.ndarray:
    """Drop trailing Chebyshev rows below rel * the largest coefficient of each column."""
    scale = np.max(np.abs(coef), axis=0) + 1e-300
    small = np.all(np.abs(coef) <= rel * scale, axis=1)
    keep = coef.shape[0]
    while keep > 1 and small[keep - 1]:
        keep -= 1
    return coef[:keep]


def _clenshaw(z: float, c: list[float]) -> float:
    """sum_j c_j T_j(z) by Clenshaw's recurrence, on plain floats (fast for one point)."""
    b1 = b2 = 0.0
    z2 = 2.0 * z
    for cj in reversed(c[1:]):
        b1, b2 = z2 * b1 - b2 + cj, b1
    return z * b1 - b2 + c[0]


@dataclass(frozen=True)
class SolverChoice:
    solver: str
    time_constant_s: float
    shortest_phase_s: float
    qs_error_estimate_cm: float
    reason: str


def choose_solver(loc: Locomotion, gait: Gait, tol_cm: float, qs: LocomotionResult
                  ) -> SolverChoice:
    """Quasi-static when inertia cannot matter at `tol_cm`: the slowest momentum decay
    tau = m / min c over the gait, against its shortest timed phase T. The quasi-static error
    is first order in tau / T (dynamic result tends to QS linearly in m), estimated as
    (tau / T) * |displacement| + the path-quadrature error; steps always need the dynamic
    model when tau is not negligible, since an impulse relaxes with the post-step damping."""
    legs = gait.legs()
    timed = [leg.t1_s - leg.t0_s for leg in legs
             if not leg.is_step and np.any(np.subtract(leg.a1, leg.a0))]
    shortest = min(timed) if timed else gait.duration_s
    s = np.linspace(0, 1, 9)
    c_min = np.inf
    for leg in legs:
        al, ar = leg.at(s)
        c_min = min(c_min, float(np.min(loc.fields(al, ar)[3].damping_g_per_s)))
    tau = loc.params.mass_g / c_min
    disp = abs(qs.displacement_per_cycle_cm[0]) if qs.displacement_per_cycle_cm else 0.0
    has_step = any(leg.is_step for leg in legs)
    estimate = (tau / shortest) * max(disp, loc.params.max_stretch_cm) + qs.estimated_error_cm
    if estimate <= tol_cm and not (has_step and tau / shortest > 1e-3):
        return SolverChoice("quasi-static", tau, shortest, estimate,
                            f"tau = m/c = {tau:.3g} s << shortest phase {shortest:.3g} s")
    return SolverChoice("dynamic", tau, shortest, estimate,
                        f"tau = m/c = {tau:.3g} s is not negligible against the shortest "
                        f"phase {shortest:.3g} s (quasi-static error ~{estimate:.2g} cm)")
