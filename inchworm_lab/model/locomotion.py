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
multisection to 1e-12 of the leg, and every smooth piece is integrated by Gauss-Legendre (the
quasi-static integral and the step impulses) or by Chebyshev interpolation of c and k in time
(dynamic), each with an error estimate from a second, coarser rule.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial import chebyshev as C
from numpy.polynomial import legendre
from scipy.integrate import odeint

from . import kernels
from .contact import friction, kernel_consts
from .gait import Gait, Leg
from .kernels import LEG_COUPLING, LEG_DAMPING, LEG_GRAD_COM, LEG_GRAD_DL
from .params import RobotParams
from .shape import ShapeModel
from .surrogate import ShapeSurrogate, load_surrogate

GL_NODES = 10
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

    def switch_points_many(self, legs: list[Leg]) -> list[np.ndarray]:
        """Leg fractions (sorted, in (0, 1)) where the friction law changes branch, located to
        SWITCH_TOL of the leg (kernels.switch_points: a scan at SAMPLES_PER_LEG points, then
        root finding on the continuous quantity behind each change, or bisection). Two
        switches closer than 1/(SAMPLES_PER_LEG - 1) of a leg with equal signatures on both
        outer sides can hide each other: that is the stated resolution of the scan."""
        if not legs:
            return []
        a0, a1 = _leg_ends(legs)
        out, count = kernels.switch_points(self._kernel_surrogate, self._consts, a0, a1,
                                           SAMPLES_PER_LEG, SWITCH_TOL)
        return [np.unique(out[i, :count[i]]) for i in range(len(legs))]

    @property
    def _kernel_surrogate(self):
        return self.surrogate.kernel_data

    @property
    def _consts(self):
        return kernel_consts(self.params, self.shape)

    def _pieces_many(self, legs: list[Leg]) -> list[list[tuple[float, float]]]:
        out = []
        for sw in self.switch_points_many(legs):
            edges = np.concatenate([[0.0], sw, [1.0]])
            out.append([(a, b) for a, b in zip(edges[:-1], edges[1:], strict=True) if b > a])
        return out

    def leg_fields(self, legs: list[Leg], leg_of: np.ndarray, s: np.ndarray,
                   piece: np.ndarray | None = None, with_com: bool = True) -> np.ndarray:
        """At fraction s[i] of leg legs[leg_of[i]]: columns grad Delta-lambda . dA,
        grad CoM_x . dA (dA = the leg's a1 - a0), damping c, coupling k, Delta-lambda, CoM_x.
        Runs of equal `piece` (points in order along one switch-free stretch of a leg) share
        their contact topology, so each point tracks the previous point's contact ends. The
        CoM columns are NaN unless with_com."""
        a0, a1 = _leg_ends(legs)
        piece = np.arange(s.size) if piece is None else piece
        return kernels.leg_fields(self._kernel_surrogate, self._consts, a0, a1 - a0,
                                  np.ascontiguousarray(leg_of, dtype=np.int64),
                                  np.ascontiguousarray(s, dtype=float),
                                  np.ascontiguousarray(piece, dtype=np.int64), with_com)

    def _legs_integral(self, legs: list[Leg], integrand, with_com: bool
                       ) -> list[tuple[float, float]]:
        """int_0^1 integrand ds along each leg: Gauss-Legendre in tau on each smooth piece,
        s = a + (b - a) smoothstep(tau), which makes the square-root behaviour of contact
        lengths at a lift-off switch smooth. `integrand(F)` maps leg_fields rows F of all nodes
        of all legs (one batch) to values. Returns per leg (value, |value - value with half
        the nodes|)."""
        if not legs:
            return []
        n = self.gl_nodes
        tau, wt, is_fine = _embedded_rule(n)
        pieces = [(i, a, b) for i, p in enumerate(self._pieces_many(legs)) for a, b in p]
        lo = np.array([a for _, a, _ in pieces])
        width = np.array([b - a for _, a, b in pieces])
        leg_of = np.repeat([i for i, _, _ in pieces], tau.size)
        piece = np.repeat(np.arange(len(pieces)), tau.size)
        s_all = (lo[:, None] + width[:, None] * _smoothstep(tau)[None, :]).ravel()
        w_all = (width[:, None] * wt[None, :]).ravel()
        fine = np.tile(is_fine, len(pieces))
        vals = integrand(self.leg_fields(legs, leg_of, s_all, piece, with_com)) * w_all
        hi = np.bincount(leg_of[fine], vals[fine], minlength=len(legs))
        lo = np.bincount(leg_of[~fine], vals[~fine], minlength=len(legs))
        return [(float(h), float(abs(h - c))) for h, c in zip(hi, lo, strict=True)]

    # -- quasi-static ------------------------------------------------------------------------
    def qs_legs(self, legs: list[Leg]) -> list[tuple[float, float]]:
        """Foot displacement over each leg with inertia neglected, and its error estimate:
        the line integral -int K grad(Delta-lambda) . dA, K = k / c."""
        def integrand(f):
            return -f[:, LEG_COUPLING] / f[:, LEG_DAMPING] * f[:, LEG_GRAD_DL]

        res = iter(self._legs_integral([leg for leg in legs if leg.moves], integrand, False))
        return [next(res) if leg.moves else (0.0, 0.0) for leg in legs]

    def quasi_static(self, gait: Gait, cycles: int = 1, samples_per_leg: int = 0
                     ) -> LocomotionResult:
        legs = gait.legs()
        per_leg = self.qs_legs(legs)
        cycle = sum(v for v, _ in per_leg)
        err = sum(e for _, e in per_leg) + self._surrogate_error(gait)
        # the foot inside each timed leg (for plots): displacement over sub-legs from its start
        subs = []
        for leg in legs:
            moves = not leg.is_step and leg.moves
            fracs = np.arange(1, samples_per_leg) / samples_per_leg if moves else np.empty(0)
            subs.append([Leg(leg.t0_s, leg.t0_s + f * (leg.t1_s - leg.t0_s), leg.a0,
                             (float(leg.at(f)[0]), float(leg.at(f)[1]))) for f in fracs])
        sub_dx = iter(self.qs_legs([sub for row in subs for sub in row]))
        inner = [[(sub.t1_s, next(sub_dx)[0]) for sub in row] for row in subs]
        t, x = [float(gait.t_s[0])], [0.0]
        x_now = 0.0
        span = gait.period_s or gait.duration_s
        for k in range(cycles):
            off = k * span
            for leg, (dx, _), row in zip(legs, per_leg, inner, strict=True):
                for t_sub, dx_sub in row:
                    t.append(off + t_sub)
                    x.append(x_now + dx_sub)
                x_now += dx
                t.append(off + leg.t1_s)
                x.append(x_now)
        t_arr = np.array(t)
        return LocomotionResult("quasi-static", t_arr, np.array(x), [cycle] * cycles, err,
                                *gait.at(t_arr))

    # -- dynamic -------------------------------------------------------------------------------
    def step_impulses(self, legs: list[Leg]) -> list[tuple[float, float]]:
        """m * (jump of Omega) across each instantaneous leg, and its error estimate."""
        def integrand(f):
            return (f[:, LEG_DAMPING] * f[:, LEG_GRAD_COM]
                    - f[:, LEG_COUPLING] * f[:, LEG_GRAD_DL])

        return self._legs_integral(legs, integrand, True)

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
        plans = self._leg_plans(legs, nodes)
        for k in range(cycles):
            off = k * span
            for leg, plan in zip(legs, plans, strict=True):
                if leg.is_step:
                    jump, e, c_after = plan
                    omega += jump / m
                    err += abs(e) / max(c_after, 1e-300)  # an impulse error dJ moves X by dJ/c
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

    def _leg_plans(self, legs: list[Leg], nodes: np.ndarray):
        """Per leg: for a step, (m dOmega, its error, the damping after it); for a timed
        leg, per smooth piece the Chebyshev coefficients in tau of c(t), q(t) = k dDl/dt and
        g(t) = grad CoM . dA/dt, where t = t0 + (t1 - t0) smoothstep(tau) (smooth at lift-off
        switches). All pieces' nodes are evaluated in one batch."""
        steps = [leg for leg in legs if leg.is_step]
        ends = np.array([leg.a1 for leg in steps]).reshape(-1, 2)
        c_after = self.fields(ends[:, 0], ends[:, 1])[3].damping_g_per_s if steps else []
        impulses = iter((j, e, c) for (j, e), c in
                        zip(self.step_impulses(steps), c_after, strict=True))
        timed = [leg for leg in legs if not leg.is_step]
        rows = [(i, a, b) for i, pieces in enumerate(self._pieces_many(timed))
                for a, b in pieces]
        plans: list[list] = [[] for _ in timed]
        if rows:
            tau_nodes = _smoothstep(0.5 * (nodes + 1.0))
            leg_of = np.repeat([i for i, _, _ in rows], nodes.size)
            piece = np.repeat(np.arange(len(rows)), nodes.size)
            s = np.concatenate([a + (b - a) * tau_nodes for _, a, b in rows])
            dur = np.array([leg.t1_s - leg.t0_s for leg in timed])[leg_of]
            f = self.leg_fields(timed, leg_of, s, piece)
            vals = np.stack([f[:, LEG_DAMPING], f[:, LEG_COUPLING] * f[:, LEG_GRAD_DL] / dur,
                             f[:, LEG_GRAD_COM] / dur], axis=1)
            vals = vals.reshape(len(rows), nodes.size, 3)
            for j, (i, a_, b_) in enumerate(rows):
                leg = timed[i]
                t_len = leg.t1_s - leg.t0_s
                coef = _chop(C.chebfit(nodes, vals[j], nodes.size - 1))
                plans[i].append((leg.t0_s + a_ * t_len, leg.t0_s + b_ * t_len, coef))
        timed_plans = iter(plans)
        return [next(impulses) if leg.is_step else next(timed_plans) for leg in legs]

    @staticmethod
    def _integrate_piece(t0, t1, coef, m, y0, rtol, samples):
        """LSODA (scipy's odeint: switches to BDF when the problem is stiff, which it is for
        small m) on one smooth piece, with the analytic Jacobian. `coef` holds the Chebyshev
        coefficients in tau (t = t0 + (t1 - t0) smoothstep(tau)) of c, q and g."""
        coef = np.ascontiguousarray(coef, dtype=float)
        args = (float(t0), float(t1 - t0), coef, float(m))
        t_eval = np.linspace(t0, t1, samples + 1)
        ys, info = odeint(kernels.piece_rhs, np.array(y0, dtype=float), t_eval, args=args,
                          Dfun=kernels.piece_jac, rtol=rtol, atol=rtol * 1e-3,
                          full_output=True, mxstep=100000)
        if info["message"] != "Integration successful.":
            raise RuntimeError(f"dynamic integration failed on [{t0}, {t1}] s: "
                               f"{info['message']}")
        return t_eval, ys

    def _surrogate_error(self, gait: Gait) -> float:
        """Displacement error from the surrogate's gradient error along the path."""
        rep = self.surrogate.report or self.surrogate.validate()
        path = float(np.sum(np.hypot(np.diff(gait.a_left), np.diff(gait.a_right))))
        return path * rep.gradient_max_error["delta_lambda_cm"]


@functools.cache
def _embedded_rule(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gauss-Legendre with n and n // 2 nodes on [0, 1] in tau, weights times the smoothstep
    slope, sorted by tau (in order along a piece, for contact tracking), and which nodes
    belong to the n-node rule."""
    x, w = legendre.leggauss(n)
    xh, wh = legendre.leggauss(n // 2)
    tau = 0.5 * (np.concatenate([x, xh]) + 1.0)
    wt = 0.5 * np.concatenate([w, wh]) * _smoothstep_slope(tau)
    is_fine = np.arange(tau.size) < n
    order = np.argsort(tau, kind="stable")
    return tau[order], wt[order], is_fine[order]


def _leg_ends(legs: list[Leg]) -> tuple[np.ndarray, np.ndarray]:
    a0 = np.ascontiguousarray([leg.a0 for leg in legs], dtype=float).reshape(-1, 2)
    a1 = np.ascontiguousarray([leg.a1 for leg in legs], dtype=float).reshape(-1, 2)
    return a0, a1


def _smoothstep(tau):
    return tau * tau * (3.0 - 2.0 * tau)


def _smoothstep_slope(tau):
    return 6.0 * tau * (1.0 - tau)


def _chop(coef: np.ndarray, rel: float = 1e-15) -> np.ndarray:
    """Drop trailing Chebyshev rows below rel * the largest coefficient of each column."""
    scale = np.max(np.abs(coef), axis=0) + 1e-300
    small = np.all(np.abs(coef) <= rel * scale, axis=1)
    keep = coef.shape[0]
    while keep > 1 and small[keep - 1]:
        keep -= 1
    return coef[:keep]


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
    a = np.concatenate([np.stack(leg.at(s), axis=1) for leg in legs])
    c_min = float(np.min(loc.fields(a[:, 0], a[:, 1])[3].damping_g_per_s))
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
