"""Straight-line body-frame locomotion (paper eqs. 7-8, 10, 13-16): quasi-static and dynamic.

Body frame at the left foot, x along the feet line. With Omega the vertical body velocity (the
world velocity of the centre of mass), the locked momentum is p = m Omega (m = rho0 L; the
locked inertia's x-x entry), and the connection gives the foot velocity

    xi = Omega - grad CoM_x(A) . dA/dt          (A_loc = +grad CoM_x; see docs/model.md)

so that in free space (p = 0) the world CoM stays put. Straight-line ad* = 0, so

    dp/dt = F_x = -c(A) xi - k(A) dDelta-lambda/dt        (contact.py)

* quasi-static (m -> 0): F = 0, xi = -K(A) grad Delta-lambda . dA/dt with K = k/c, and the
  displacement per leg is the line integral  -int K dDelta-lambda  along the gait's path.
* dynamic: integrate X_com' = Omega, m Omega' = F with RODAS4 (compiled, L-stable; LSODA and
  Radau where it stops: solve_ode), piece by piece
  between gait corners and friction switches; a step (instantaneous SMA switch-off) is the
  exact impulsive limit: X_com is continuous and m dOmega = int (c grad CoM - k grad Dl) . dA.

c(A) and k(A) are smooth between friction switches; switches along each leg are located by
multisection to 1e-12 of the leg, and every smooth piece is integrated by Gauss-Legendre (the
quasi-static integral and the step impulses) or by Chebyshev interpolation of c and k in time
(dynamic), each with an error estimate from a second, coarser rule.

What depends on the friction law (viscous or Coulomb-type: the quasi-static ratio, the dynamic
right-hand side, the inertia estimate, units and report notes) is the law object's
(friction/, `law_for(params)`); this module keeps what every law shares.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.integrate import ODEintWarning, odeint, solve_ivp

from . import kernels
from .contact import friction, kernel_consts
from .friction import DynamicsError, FrictionLaw, Step, law_for
from .gait import Gait, Leg, leg_ends
from .params import RobotParams
from .quadrature import embedded_gauss_legendre, smoothstep
from .shape import ShapeModel
from .surrogate import ShapeSurrogate, load_surrogate

__all__ = ["DynamicsError", "Locomotion", "LocomotionResult", "SolverChoice", "choose_solver"]

GL_NODES = 20
SWITCH_TOL = 1e-12
SAMPLES_PER_LEG = 17
#: the dynamic model's ODE solvers (Locomotion's integrator)
INTEGRATORS = ("rodas4", "lsoda")
#: RODAS4's tolerance as a share of the dynamic model's rtol, and its step limit per piece
#: (beyond it LSODA takes the piece; Locomotion.solve_ode)
RODAS_RTOL = 0.1
RODAS_MAX_STEPS = 20000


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
    #: how the solver ran (mass, tolerance, regularisation)
    notes: list[str] = field(default_factory=list)
    #: what the caller asked for that the solver could not honour, for the user to see
    warnings: list[str] = field(default_factory=list)


class Locomotion:
    """Solvers for one robot: shape quantities from the certified surrogate, friction from
    the exact contact computation on the surrogate's Delta-lambda."""

    def __init__(self, params: RobotParams, surrogate: ShapeSurrogate | None = None,
                 gl_nodes: int = GL_NODES, law: FrictionLaw | None = None,
                 integrator: str = "rodas4"):
        if integrator not in INTEGRATORS:
            raise ValueError(f"integrator: one of {INTEGRATORS}, got {integrator!r}")
        self.params = params
        self.gl_nodes = gl_nodes
        #: the dynamic model's ODE solver: "rodas4" (compiled; the Coulomb law's contact
        #: state as series) or "lsoda" (scipy, every force exact: the peer benchmarks and
        #: tests compare against)
        self.integrator = integrator
        self.surrogate = surrogate or load_surrogate(params)
        self.shape: ShapeModel = self.surrogate.shape
        #: the friction law params.friction_law names (friction/), unless one is given
        self.law: FrictionLaw = law_for(params) if law is None else law
        #: where a friction switch is located to, as a fraction of its leg
        self.switch_tol = SWITCH_TOL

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
        a0, a1 = leg_ends(legs)
        out, count = kernels.switch_points(self.kernel_surrogate, self._consts, a0, a1,
                                           SAMPLES_PER_LEG, SWITCH_TOL)
        return [np.unique(out[i, :count[i]]) for i in range(len(legs))]

    @property
    def kernel_surrogate(self):
        """The surrogate as the compiled kernels read it."""
        return self.surrogate.kernel_data

    @property
    def _consts(self):
        return kernel_consts(self.params, self.shape)

    def pieces_many(self, legs: list[Leg]) -> list[list[tuple[float, float]]]:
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
        a0, a1 = leg_ends(legs)
        piece = np.arange(s.size) if piece is None else piece
        return kernels.leg_fields(self.kernel_surrogate, self._consts, a0, a1 - a0,
                                  np.ascontiguousarray(leg_of, dtype=np.int64),
                                  np.ascontiguousarray(s, dtype=float),
                                  np.ascontiguousarray(piece, dtype=np.int64), with_com)

    def legs_integral(self, legs: list[Leg], integrand, with_com: bool
                       ) -> list[tuple[float, float]]:
        """int_0^1 integrand ds along each leg: Gauss-Legendre in tau on each smooth piece,
        s = a + (b - a) smoothstep(tau), which makes the square-root behaviour of contact
        lengths at a lift-off switch smooth. `integrand(F)` maps leg_fields rows F of all nodes
        of all legs (one batch) to values. Returns per leg (value, |value - value with half
        the nodes|)."""
        if not legs:
            return []
        n = self.gl_nodes
        tau, wt, is_fine = embedded_gauss_legendre(n)
        pieces = [(i, a, b) for i, p in enumerate(self.pieces_many(legs)) for a, b in p]
        lo = np.array([a for _, a, _ in pieces])
        width = np.array([b - a for _, a, b in pieces])
        leg_of = np.repeat([i for i, _, _ in pieces], tau.size)
        piece = np.repeat(np.arange(len(pieces)), tau.size)
        s_all = (lo[:, None] + width[:, None] * smoothstep(tau)[None, :]).ravel()
        w_all = (width[:, None] * wt[None, :]).ravel()
        fine = np.tile(is_fine, len(pieces))
        vals = integrand(self.leg_fields(legs, leg_of, s_all, piece, with_com)) * w_all
        hi = np.bincount(leg_of[fine], vals[fine], minlength=len(legs))
        lo = np.bincount(leg_of[~fine], vals[~fine], minlength=len(legs))
        return [(float(h), float(abs(h - c))) for h, c in zip(hi, lo, strict=True)]


    # -- quasi-static ------------------------------------------------------------------------
    def qs_legs(self, legs: list[Leg]) -> list[tuple[float, float]]:
        """Foot displacement over each leg with inertia neglected, and its error estimate:
        the line integral -int K grad(Delta-lambda) . dA with the law's quasi-static ratio K
        (k / c under the viscous law, the weighted median K_C under the Coulomb law)."""
        return self.law.quasi_static_legs(self, legs)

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

    def fastest_foot_speed(self, gait: Gait) -> float:
        """The largest |dDelta-lambda/dt| = |grad Delta-lambda . dA/dt| (cm/s) over the gait's
        timed legs, at five points of each: how fast the feet part or close in the body
        frame (the Coulomb law's velocity scale). 0 for a gait that does not move."""
        timed = [leg for leg in gait.legs() if not leg.is_step and leg.moves]
        if not timed:
            return 0.0
        s = np.linspace(0, 1, 5)
        a = np.concatenate([np.stack(leg.at(s), axis=1) for leg in timed])
        _, gl, gr = self.surrogate.evaluate(a[:, 0], a[:, 1], gradient=True)
        rates = np.repeat([(np.subtract(leg.a1, leg.a0)) / (leg.t1_s - leg.t0_s)
                           for leg in timed], s.size, axis=0)
        return float(np.max(np.abs(gl[:, 0] * rates[:, 0] + gr[:, 0] * rates[:, 1])))

    # -- the quasi-static model's inertia error ----------------------------------------------
    def inertia_estimate(self, gait: Gait) -> float:
        """First-order estimate of |dynamic - quasi-static| per cycle (cm) under the robot's
        friction law (its inertia_estimate)."""
        return self.law.inertia_estimate(self, gait)

    # -- dynamic -------------------------------------------------------------------------------
    def dynamic(self, gait: Gait, cycles: int = 1, rtol: float = 1e-8, mass_g: float | None = None,
                cheb_nodes: int = 24, samples_per_piece: int = 8) -> LocomotionResult:
        """Integrate the body-frame dynamics over `cycles` repetitions of a periodic gait (or
        once over a non-periodic one), starting at rest with the left foot at x = 0: the
        friction law's plan (its steps and smooth pieces, friction/base.py) piece by piece."""
        m = self.params.mass_g if mass_g is None else float(mass_g)
        plan = self.law.dynamics(self, gait, rtol, m, cheb_nodes, samples_per_piece)
        span = gait.period_s or gait.duration_s
        x_com = float(self.surrogate.com_x(gait.a_left[0], gait.a_right[0]))
        omega = 0.0
        t_out, x_out = [float(gait.t_s[0])], [0.0]
        err = self._surrogate_error(gait) * cycles
        cyc_start, per_cycle = 0.0, []
        for k in range(cycles):
            off = k * span
            for piece in plan.pieces:
                if isinstance(piece, Step):  # X_com continuous, Omega jumps by the impulse
                    if piece.impulse is not None:
                        omega += piece.impulse / m
                        err += piece.error_cm
                    t_out.append(off + piece.t1_s)
                    x_out.append(x_com - float(self.surrogate.com_x(*piece.a1)))
                    continue
                ts, xs, (x_com, omega) = piece(x_com, omega, off)
                t_out.extend(ts)
                x_out.extend(xs)
            per_cycle.append(x_out[-1] - cyc_start)
            cyc_start = x_out[-1]
        t_arr = np.array(t_out)
        err = plan.error_cm(err, float(np.sum(np.abs(np.diff(x_out)))), cycles, span)
        res = LocomotionResult("dynamic", t_arr, np.array(x_out), per_cycle, err,
                               *gait.at(t_arr))
        res.notes.append(plan.note())
        res.warnings.extend(plan.warnings)
        return res

    def solve_ode(self, solve, rhs, jac, y0: np.ndarray, t_eval: np.ndarray, args: tuple,
                  rtol: float, atol: float, rodas: bool = True
                  ) -> tuple[np.ndarray | None, str]:
        """One smooth piece from t_eval[0] = 0 to t_eval[-1] of y' = rhs(t, y, *args), jac =
        d rhs / dy (compiled kernels): `solve`, the kernel's RODAS4 on rhs (compiled,
        kernels/rosenbrock.py: its steps run without a call into Python) at RODAS_RTOL times
        rtol; where it stops (too many steps, a step below the float spacing) LSODA (scipy's
        odeint: BDF when the problem is stiff) with the analytic Jacobian; where LSODA
        stalls (m/c of 1e-11 s against seconds, an extremely short piece) Radau (implicit,
        L-stable), which takes those in a few steps. Under integrator "lsoda", or rodas
        False (a law's choice where LSODA is the faster: friction/coulomb.py), LSODA first.
        Returns (states at t_eval, or None where all failed; Radau's message)."""
        y0 = np.asarray(y0, dtype=float)
        t_eval = np.asarray(t_eval, dtype=float)
        if self.integrator == "rodas4" and rodas:
            ys, status, _, _ = solve(y0, t_eval, args, RODAS_RTOL * rtol, RODAS_RTOL * atol,
                                     RODAS_MAX_STEPS)
            if status == kernels.RODAS.ok:
                return ys, ""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ODEintWarning)
            ys, info = odeint(rhs, y0, t_eval, args=args, Dfun=jac, rtol=rtol, atol=atol,
                              full_output=True, mxstep=100000, tfirst=True)
        if info["message"] == "Integration successful.":
            return ys, ""
        with np.errstate(all="ignore"):  # Radau divides by a zero error norm
            sol = solve_ivp(rhs, (0.0, t_eval[-1]), y0, method="Radau", t_eval=t_eval,
                            jac=jac, args=args, rtol=rtol, atol=atol)
        return (sol.y.T, "") if sol.success else (None, str(sol.message))

    def _surrogate_error(self, gait: Gait) -> float:
        """Displacement error from the surrogate's gradient error along the path."""
        rep = self.surrogate.report or self.surrogate.validate()
        path = float(np.sum(np.hypot(np.diff(gait.a_left), np.diff(gait.a_right))))
        return path * rep.gradient_max_error["delta_lambda_cm"]


@dataclass(frozen=True)
class SolverChoice:
    solver: str
    #: the friction law's time constant (its time_constant): m / min c over the gait under
    #: the viscous law, the stopping time of the fastest foot v / (mu_low g) under Coulomb
    time_constant_s: float
    shortest_phase_s: float
    #: the bound on |dynamic - quasi-static| per cycle the choice used (inf: a step)
    qs_error_estimate_cm: float
    reason: str


#: the estimate's safety factor: on bench solver's grid (docs/model.md §10) the first-order
#: viscous estimate equals the measured error to a few percent where tau <= 25 ms and only
#: over-estimates beyond; on an idealised trapezoid with corners it came out 17% low
SAFETY = 2.0


def choose_solver(loc: Locomotion, gait: Gait, tol_cm: float, qs: LocomotionResult
                  ) -> SolverChoice:
    """Quasi-static where inertia cannot matter at `tol_cm`: its error, bounded by SAFETY
    times the friction law's first-order estimate (its inertia_estimate) plus the quadrature
    error, is within the tolerance. A gait with
    steps always needs the dynamic model (an impulse relaxes over a distance independent of
    the mass)."""
    legs = gait.legs()
    timed = [leg.t1_s - leg.t0_s for leg in legs
             if not leg.is_step and np.any(np.subtract(leg.a1, leg.a0))]
    shortest = min(timed) if timed else gait.duration_s
    tau, what = loc.law.time_constant(loc, gait)
    first = loc.law.inertia_estimate(loc, gait)
    bound = SAFETY * first + qs.estimated_error_cm
    mm = 10.0 * bound
    if math.isinf(bound):
        return SolverChoice("dynamic", tau, shortest, bound,
                            "the gait has steps (an instant switch-off): the quasi-static model "
                            "cannot represent the impulse")
    if bound <= tol_cm:
        return SolverChoice("quasi-static", tau, shortest, bound,
                            f"{what}: inertia changes the displacement by at most "
                            f"{mm:.2g} mm per cycle, within --tol {10 * tol_cm:.2g} mm")
    return SolverChoice("dynamic", tau, shortest, bound,
                        f"{what}: inertia is not negligible at --tol {10 * tol_cm:.2g} mm "
                        f"(the bound on what it changes, twice the first-order estimate, is "
                        f"{mm:.2g} mm per cycle)")
