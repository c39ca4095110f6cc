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
import math
import warnings
from dataclasses import dataclass, field

import numpy as np
from numpy.polynomial import chebyshev as C
from numpy.polynomial import legendre
from scipy.integrate import ODEintWarning, odeint, solve_ivp

from ..errors import InchwormError
from . import kernels
from .contact import coulomb_consts, friction, kernel_consts
from .gait import Gait, Leg
from .kernels import LEG_COUPLING, LEG_DAMPING, LEG_GRAD_COM, LEG_GRAD_DL
from .params import RobotParams
from .shape import ShapeModel
from .surrogate import ShapeSurrogate, load_surrogate


class DynamicsError(InchwormError, RuntimeError):
    """The body-frame dynamics could not be integrated to the requested tolerance."""


GL_NODES = 20
COULOMB_SCAN = 33
#: the regularised Coulomb dynamics' accuracy floor per cycle: over rtol 1e-7..1e-11 the
#: paper gait's cycle scatters by 1.3e-5 cm (stick-slip at eps-wide layers; docs/model.md)
COULOMB_FLOOR_CM = 1e-4
#: the tightest ODE tolerance the Coulomb dynamics is run at: below it the floor above
#: dominates the error, and the tanh layer (eps = rtol x foot speed) grows so thin that an
#: rtol of 1e-12 ran for over ten minutes on one leg (a property test's draw)
COULOMB_RTOL_MIN = 1e-10
INERTIA_NODES = 6
#: standard gravity, cm/s^2 (the Coulomb law's normal load is the weight)
G_CM_S2 = 980.665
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
    #: how the solver ran (mass, tolerance, regularisation)
    notes: list[str] = field(default_factory=list)
    #: what the caller asked for that the solver could not honour, for the user to see
    warnings: list[str] = field(default_factory=list)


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
        the line integral -int K grad(Delta-lambda) . dA, with K = k / c under the viscous
        law and K = K_C (a weighted median, contact.coulomb) under the Coulomb law."""
        if self.params.friction_law == "coulomb":
            return self.qs_legs_coulomb(legs)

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

    # -- Coulomb-type friction (rate-independent) -------------------------------------------
    @property
    def _coulomb_consts(self):
        return coulomb_consts(self.params, self.shape)

    def _coulomb_points(self, legs: list[Leg], leg_of: np.ndarray, s: np.ndarray):
        a0, a1 = _leg_ends(legs)
        return kernels.coulomb_leg_points(self._kernel_surrogate, self._coulomb_consts, a0,
                                          a1 - a0, np.ascontiguousarray(leg_of, np.int64),
                                          np.ascontiguousarray(s, float))

    def coulomb_switches(self, legs: list[Leg]) -> list[np.ndarray]:
        """Leg fractions where the Coulomb law changes which point holds (the class of
        contact.coulomb: the left foot, the right foot, or inside the body): a scan at
        COULOMB_SCAN points, then bisection of every changing bracket to SWITCH_TOL (all
        brackets at once). Two changes within one scan step can hide each other."""
        if not legs:
            return []
        n = COULOMB_SCAN
        grid = np.linspace(0.0, 1.0, n)
        owner = np.repeat(np.arange(len(legs)), n)
        cls = self._coulomb_points(legs, owner, np.tile(grid, len(legs)))[:, 1]
        cls = cls.reshape(len(legs), n)
        li, ji = np.nonzero(cls[:, 1:] != cls[:, :-1])
        lo, hi = grid[ji].copy(), grid[ji + 1].copy()
        left = cls[li, ji]
        while lo.size and np.max(hi - lo) > SWITCH_TOL:
            mid = 0.5 * (lo + hi)
            same = self._coulomb_points(legs, li, mid)[:, 1] == left
            lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
        out: list[list[float]] = [[] for _ in legs]
        for i, x in zip(li, 0.5 * (lo + hi), strict=True):
            out[i].append(float(x))
        return [np.array(sorted(v)) for v in out]

    def qs_legs_coulomb(self, legs: list[Leg]) -> list[tuple[float, float]]:
        """-int K_C dDelta-lambda along each leg: K_C is 0 while the left foot holds (no
        travel), 1 while the right foot holds (the foot travels -dDelta-lambda, exactly), and
        in between only while a point inside the body holds (Gauss-Legendre there, the error
        estimated by the half rule). Pieces split at the class changes and the friction
        switches (a foot's mu branch). Error: the quadrature's plus each switch's location
        (SWITCH_TOL) times |dDelta-lambda/ds|."""
        moving = [leg for leg in legs if leg.moves]
        if not moving:
            return [(0.0, 0.0) for _ in legs]
        cuts = [np.union1d(a, b) for a, b in zip(self.coulomb_switches(moving),
                                                   self.switch_points_many(moving),
                                                   strict=True)]
        pieces = [(i, a, b) for i, c in enumerate(cuts)
                  for a, b in zip(np.r_[0.0, c], np.r_[c, 1.0], strict=True) if b > a]
        owner = np.array([i for i, _, _ in pieces])
        lo = np.array([a for _, a, _ in pieces])
        hi = np.array([b for _, _, b in pieces])
        ends = self._coulomb_points(moving, np.r_[owner, owner, owner],
                                    np.r_[lo, hi, 0.5 * (lo + hi)])
        n = len(pieces)
        d_lo, d_hi, cls = ends[:n, 2], ends[n:2 * n, 2], ends[2 * n:, 1]
        dx = np.where(cls == 2, -(d_hi - d_lo), 0.0)
        err = np.full(n, SWITCH_TOL) * np.abs(ends[n:2 * n, 3])
        inside = np.nonzero(cls == 1)[0]
        if inside.size:
            tau, wt, is_fine = _embedded_rule(self.gl_nodes)
            width = (hi - lo)[inside]
            s_all = (lo[inside, None] + width[:, None] * _smoothstep(tau)[None, :]).ravel()
            rows = self._coulomb_points(moving, np.repeat(owner[inside], tau.size), s_all)
            vals = (-rows[:, 0] * rows[:, 3]).reshape(inside.size, tau.size) \
                * width[:, None] * wt[None, :]
            fine, coarse = vals[:, is_fine].sum(axis=1), vals[:, ~is_fine].sum(axis=1)
            dx[inside] = fine
            err[inside] += np.abs(fine - coarse)
        per = np.bincount(owner, dx, minlength=len(moving))
        per_err = np.bincount(owner, err, minlength=len(moving))
        res = iter(zip(per.tolist(), per_err.tolist(), strict=True))
        return [next(res) if leg.moves else (0.0, 0.0) for leg in legs]

    def _dynamic_coulomb(self, gait: Gait, cycles: int, rtol: float, m: float,
                         samples_per_piece: int) -> LocomotionResult:
        """The body-frame dynamics under Coulomb-type friction, sign(v) regularised to
        tanh(v / eps): per timed leg, LSODA (Radau where it stalls; the regularised law is
        stiff) with the compiled right-hand side and Jacobian. A step (instant shape change)
        moves the feet around a continuous CoM with no friction impulse (the force is
        bounded).
        eps = rtol times the fastest foot speed of the gait (floor 1e-12 cm/s): a holding
        point creeps at most ~3 eps while its load is below 99.5% of its capacity, which is
        the regularisation's error, eps * 3 * duration, added to the estimate, with the
        measured accuracy floor COULOMB_FLOOR_CM per cycle. rtol is raised to
        COULOMB_RTOL_MIN where it is tighter (said in the warnings)."""
        asked = rtol
        rtol = max(rtol, COULOMB_RTOL_MIN)
        legs = gait.legs()
        span = gait.period_s or gait.duration_s
        v_max = self.fastest_foot_speed(gait)
        eps = max(rtol * v_max, 1e-12)
        weight = m * G_CM_S2
        x_com = float(self.surrogate.com_x(gait.a_left[0], gait.a_right[0]))
        omega = 0.0
        t_out, x_out = [float(gait.t_s[0])], [0.0]
        per_cycle, cyc_start = [], 0.0
        pieces = self._coulomb_pieces(legs)
        eps_used = eps
        for c in range(cycles):
            off = c * span
            for piece in pieces:
                if isinstance(piece, Leg):  # a step: X_com continuous, no friction impulse
                    t_out.append(off + piece.t1_s)
                    x_out.append(x_com - float(self.surrogate.com_x(*piece.a1)))
                    continue
                t0, dur, a0, v = piece
                t_eval = np.linspace(0.0, dur, samples_per_piece + 1)
                ys, used = self._coulomb_piece(a0, v, x_com, omega, t_eval, eps, rtol, m,
                                               weight, max(v_max, 1e-9))
                if ys is None:
                    raise DynamicsError(
                        f"the Coulomb dynamics could not be integrated on [{off + t0:.6g}, "
                        f"{off + t0 + dur:.6g}] s even with the friction regularised at "
                        f"{used:.2g} cm/s; try --solver quasi-static")
                eps_used = max(eps_used, used)
                x_com, omega = float(ys[-1, 0]), float(ys[-1, 1])
                t_out.extend(off + t0 + t_eval[1:])
                # A as the compiled force reads it: a0 + v t, which may end a rounding below 0
                # on a leg that falls to 0 (a 60 s fall did), clamped there
                a_l, a_r = (np.maximum(a0[j] + v[j] * t_eval, 0.0) for j in (0, 1))
                x_out.extend((ys[:, 0] - self.surrogate.com_x(a_l, a_r))[1:])
            per_cycle.append(x_out[-1] - cyc_start)
            cyc_start = x_out[-1]
        t_arr = np.array(t_out)
        err = (self._surrogate_error(gait) * cycles + 3.0 * eps_used * cycles * span
               + 10.0 * rtol * float(np.sum(np.abs(np.diff(x_out))))
               + COULOMB_FLOOR_CM * cycles)
        res = LocomotionResult("dynamic", t_arr, np.array(x_out), per_cycle, err,
                               *gait.at(t_arr))
        res.notes.append(f"mass {m:g} g, Coulomb friction regularised at {eps_used:.2g} cm/s, "
                         f"LSODA/Radau rtol {rtol:g}")
        if asked < rtol:
            res.warnings.append(f"rtol {asked:.2g} raised to {rtol:g}: the Coulomb model's "
                                f"accuracy floor ({COULOMB_FLOOR_CM * 10:g} mm per cycle) "
                                "dominates below it")
        return res

    def _coulomb_piece(self, a0, v, x_com, omega, t_eval, eps, rtol, m, weight, v_scale):
        """One piece of the Coulomb dynamics, in its own time from 0 (A = a0 + v t) and its
        own CoM offset (a 13 ms piece at t = 15.66 s, or a CoM at 4.5 cm under rtol 1e-10,
        would otherwise ask for steps below the float spacing): LSODA, then Radau where it
        stalls, then both with the regularisation eps widened 10x (up to 1000x) where the
        stick-slip layer is too thin for either. Returns (states at t_eval or None, the eps
        used)."""
        S, k = self._kernel_surrogate, self._coulomb_consts
        atol = rtol * 1e-3 * v_scale
        y0, shift = np.array([0.0, omega]), np.array([x_com, 0.0])
        for widen in (1.0, 10.0, 100.0, 1000.0):
            args = (float(a0[0]), float(a0[1]), float(v[0]), float(v[1]), S, k, eps * widen,
                    m, weight)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", ODEintWarning)
                ys, info = odeint(kernels.coulomb_leg_rhs, y0, t_eval, args=args,
                                  Dfun=kernels.coulomb_leg_jac, rtol=rtol, atol=atol,
                                  full_output=True, mxstep=100000, tfirst=True)
            if info["message"] == "Integration successful.":
                return ys + shift, eps * widen
            with np.errstate(all="ignore"):  # Radau divides by a zero error norm
                sol = solve_ivp(kernels.coulomb_leg_rhs, (0.0, t_eval[-1]), y0,
                                method="Radau", t_eval=t_eval, jac=kernels.coulomb_leg_jac,
                                args=args, rtol=rtol, atol=atol)
            if sol.success:
                return sol.y.T + shift, eps * widen
        return None, eps * 1000.0

    def _coulomb_pieces(self, legs: list[Leg]) -> list:
        """The gait as pieces (t0, duration, A at t0, dA/dt), one ODE solve each, where the
        regularised force is continuous in time: every leg (dA/dt jumps between legs) split
        where a foot's mu branch flips; steps are kept as Legs."""
        cuts = iter(self._pieces_many([leg for leg in legs if leg.moves and not leg.is_step]))
        pieces: list = []
        for leg in legs:
            if leg.is_step:
                pieces.append(leg)
                continue
            dur = leg.t1_s - leg.t0_s
            v = np.subtract(leg.a1, leg.a0) / dur
            for a, b in (next(cuts) if leg.moves else [(0.0, 1.0)]):
                if b > a:
                    pieces.append((leg.t0_s + a * dur, (b - a) * dur,
                                   np.add(leg.a0, a * dur * v), v))
        return pieces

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

    def coulomb_inertia_estimate(self, gait: Gait) -> float:
        """Estimate of |dynamic - quasi-static| per cycle (cm) under the Coulomb law.

        Where the holding foot changes (a class switch of K_C) the quasi-static model lets
        xi jump by dK q (q = dDelta-lambda/dt); a body of mass m needs the friction imbalance,
        which grows from 0 at the rate r (in units of the weight), to change its velocity:
        the switch takes t* = sqrt(2 |dK q| / (g r)), and the foot travels (2/3) |dK q| t*
        more than the quasi-static model says (independent of m: friction and inertia both
        scale with it). Summed over the switches of one pass of the gait. Near a tie (both
        feet of almost equal capacity) r is small and the estimate large: that is where the
        quasi-static Coulomb model is not to be trusted. Infinite for a gait with steps."""
        legs = gait.legs()
        if any(leg.is_step and leg.moves for leg in legs):
            return math.inf
        moving = [leg for leg in legs if leg.moves]
        sw = self.coulomb_switches(moving)
        li = np.array([i for i, v in enumerate(sw) for _ in v], dtype=np.int64)
        if not li.size:
            return 0.0
        x = np.concatenate([v for v in sw if v.size])
        h = 1e-6
        rows = self._coulomb_points(moving, np.r_[li, li],
                                    np.r_[np.clip(x - h, 0, 1), np.clip(x + h, 0, 1)])
        n = li.size
        before, after = rows[:n], rows[n:]
        dur = np.array([leg.t1_s - leg.t0_s for leg in moving])[li]
        q = 0.5 * (before[:, 3] + after[:, 3]) / dur
        jump = np.abs((after[:, 0] - before[:, 0]) * q)
        rate = np.abs(after[:, 4] - before[:, 4]) / (2 * h * dur)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_star = np.sqrt(2 * jump / (G_CM_S2 * rate))
        each = np.where(jump > 0, 2.0 / 3.0 * jump * np.nan_to_num(t_star, nan=np.inf,
                                                                  posinf=np.inf), 0.0)
        return float(np.sum(each))

    # -- the quasi-static model's inertia error ----------------------------------------------
    def inertia_estimate(self, gait: Gait, mass_g: float | None = None) -> float:
        """First-order estimate of |dynamic - quasi-static| per cycle (cm), viscous law.

        With tau = m / c small against the gait's phases, the momentum trails its
        quasi-static value: Omega - Omega_qs ~ -(m / c) dOmega_qs / dt, so the foot travel
        differs by dX ~ -int (m / c) dOmega_qs, a Stieltjes sum over Omega_qs sampled along
        every smooth piece of every leg (including the jumps at the gait's corners and at
        friction switches, each weighted with the damping after it; the first cycle starts at
        rest). For a periodic gait the larger of the first and a later cycle. Infinite when
        the gait has steps (an impulse relaxes with the post-step damping at every mass:
        the limits m -> 0 and fall time -> 0 do not commute, docs/model.md)."""
        m = self.params.mass_g if mass_g is None else float(mass_g)
        legs = gait.legs()
        if any(leg.is_step and leg.moves for leg in legs):
            return math.inf
        timed = [leg for leg in legs if leg.moves]
        pieces = self._pieces_many(timed)
        frac = np.linspace(0.0, 1.0, INERTIA_NODES)
        # points just inside each piece's ends: a jump at a switch shows between two of them
        inner = np.clip(frac, 1e-9, 1 - 1e-9)
        rows = [(i, j, a + (b - a) * f) for j, (i, a, b) in enumerate(
            (i, a, b) for i, p in enumerate(pieces) for a, b in p) for f in inner]
        omega: list[float] = []
        damp: list[float] = []
        if rows:
            leg_of = np.array([i for i, _, _ in rows])
            piece = np.array([j for _, j, _ in rows])
            s = np.array([x for _, _, x in rows])
            f = self.leg_fields(timed, leg_of, s, piece)
            dur = np.array([leg.t1_s - leg.t0_s for leg in timed])[leg_of]
            w = (f[:, LEG_GRAD_COM] - f[:, LEG_COUPLING] / f[:, LEG_DAMPING]
                 * f[:, LEG_GRAD_DL]) / dur
            by_leg = iter(np.split(np.c_[w, f[:, LEG_DAMPING]],
                                   np.cumsum(np.bincount(leg_of, minlength=len(timed)))[:-1]))
        held = [leg.a0 for leg in legs if not leg.moves]
        c_held = iter(self.fields(*np.array(held).T)[3].damping_g_per_s if held else [])
        for leg in legs:
            if leg.moves:
                blk = next(by_leg)
                omega.extend(blk[:, 0])
                damp.extend(blk[:, 1])
            else:
                omega.append(0.0)
                damp.append(float(next(c_held)))
        om, cc = np.array(omega), np.array(damp)
        first = -np.sum(m / cc * np.diff(np.r_[0.0, om]))
        if gait.period_s is None:
            return float(abs(first))
        later = -np.sum(m / cc * np.diff(np.r_[om[-1], om]))
        return float(max(abs(first), abs(later)))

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
        if self.params.friction_law == "coulomb":
            return self._dynamic_coulomb(gait, cycles, rtol, m, samples_per_piece)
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
                for t0, dur, coef in plan:
                    ts, ys = self._integrate_piece(t0, dur, coef, m, (x_com, omega), rtol,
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
                # (start, duration): a piece shorter than the start time's resolution keeps its
                # length instead of rounding to zero as an end time would
                plans[i].append((leg.t0_s + a_ * t_len, (b_ - a_) * t_len, coef))
        timed_plans = iter(plans)
        return [next(impulses) if leg.is_step else next(timed_plans) for leg in legs]

    @staticmethod
    def _integrate_piece(t0, dur, coef, m, y0, rtol, samples):
        """LSODA (scipy's odeint: switches to BDF when the problem is stiff, which it is for
        small m) on one smooth piece of `dur` seconds from t0, with the analytic Jacobian.
        `coef` holds the Chebyshev coefficients in tau (t = t0 + dur smoothstep(tau)) of c, q
        and g."""
        coef = np.ascontiguousarray(coef, dtype=float)
        # in the piece's own time, from 0: a piece of 1e-12 s at t = 4 s is resolved
        dur = float(dur)
        t_eval = np.linspace(0.0, dur, samples + 1)
        if not dur > 0.0:
            # a smooth piece of no duration (a switch at a leg's end, say) moves nothing:
            # the right-hand side is bounded, so the state changes by O(dur)
            return t0 + t_eval, np.tile(np.asarray(y0, dtype=float), (samples + 1, 1))
        args = (0.0, dur, coef, float(m))
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ODEintWarning)
            ys, info = odeint(kernels.piece_rhs, np.array(y0, dtype=float), t_eval, args=args,
                              Dfun=kernels.piece_jac, rtol=rtol, atol=rtol * 1e-3,
                              full_output=True, mxstep=100000)
        if info["message"] == "Integration successful.":
            return t0 + t_eval, ys
        # LSODA can stall on an extremely stiff piece (m/c of 1e-11 s against seconds) or an
        # extremely short one; Radau (implicit, L-stable) takes those in a few steps
        with np.errstate(all="ignore"):  # Radau divides by a zero error norm
            sol = solve_ivp(lambda t, y: kernels.piece_rhs(y, t, *args), (0.0, dur),
                            np.array(y0, dtype=float), method="Radau", t_eval=t_eval,
                            jac=lambda t, y: kernels.piece_jac(y, t, *args), rtol=rtol,
                            atol=rtol * 1e-3)
        if not sol.success:
            raise DynamicsError(f"the dynamic model could not be integrated on [{t0:.6g}, "
                                f"{t0 + dur:.6g}] s (m = {m:.3g} g): {sol.message}; try "
                                "--solver quasi-static or a looser --rtol")
        return t0 + t_eval, sol.y.T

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
    #: m / min c over the gait (viscous law); under the Coulomb law the stopping time of the
    #: fastest foot, v / (mu_low g)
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
    times the first-order estimate (Locomotion.inertia_estimate, viscous law, or
    coulomb_inertia_estimate) plus the quadrature error, is within the tolerance. A gait with
    steps always needs the dynamic model (an impulse relaxes over a distance independent of
    the mass)."""
    legs = gait.legs()
    timed = [leg.t1_s - leg.t0_s for leg in legs
             if not leg.is_step and np.any(np.subtract(leg.a1, leg.a0))]
    shortest = min(timed) if timed else gait.duration_s
    s = np.linspace(0, 1, 9)
    a = np.concatenate([np.stack(leg.at(s), axis=1) for leg in legs])
    coulomb = loc.params.friction_law == "coulomb"
    if coulomb:
        tau = loc.fastest_foot_speed(gait) / (loc.params.coulomb_mu_low * G_CM_S2)
        first = loc.coulomb_inertia_estimate(gait)
        what = f"stopping time v/(mu_low g) = {tau:.3g} s"
    else:
        c_min = float(np.min(loc.fields(a[:, 0], a[:, 1])[3].damping_g_per_s))
        tau = loc.params.mass_g / c_min
        first = loc.inertia_estimate(gait)
        what = f"tau = m/c = {tau:.3g} s"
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
