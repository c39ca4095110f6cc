"""A rate-independent (Coulomb-type) friction law (docs/model.md §11).

Each contact point resists sliding with mu_c times the normal load on it (mu_c =
coulomb_mu_high or coulomb_mu_low, picked by the robot's friction rule as the viscous mu); the
weight is carried by the rigid-body (linear) pressure profile over the contact whose resultant
passes through the centre of mass (kernels/coulomb.py). With inertia neglected the forces
balance where -xi / (dDelta-lambda/dt) is the capacity-weighted *median* K_C of the contact's
velocity fractions (the viscous law's K = k / c is the weighted mean). The dynamic model
regularises sign(v) to tanh(v / eps) and integrates the compiled right-hand side per piece.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from .. import kernels
from ..contact import _flat, kernel_consts
from ..gait import leg_ends
from ..kernels import CO
from ..kernels import COULOMB_LEG as P
from ..params import RobotParams
from ..quadrature import embedded_gauss_legendre, smoothstep
from ..shape import ShapeModel
from .base import DynamicsError, Piece, Step

if TYPE_CHECKING:
    from ..gait import Gait, Leg
    from ..locomotion import Locomotion

#: scan points per leg of the search for changes of the holding point (coulomb_switches)
COULOMB_SCAN = 33
#: the regularised Coulomb dynamics' accuracy floor per cycle: over rtol 1e-7..1e-11 the
#: paper gait's cycle scatters by 1.3e-5 cm (stick-slip at eps-wide layers; docs/model.md)
COULOMB_FLOOR_CM = 1e-4
#: the tightest ODE tolerance the Coulomb dynamics is run at: below it the floor above
#: dominates the error, and the tanh layer (eps = rtol x foot speed) grows so thin that an
#: rtol of 1e-12 ran for over ten minutes on one leg (a property test's draw)
COULOMB_RTOL_MIN = 1e-10
#: standard gravity, cm/s^2 (the Coulomb law's normal load is the weight)
G_CM_S2 = 980.665
#: the holding class's place in quasi_static_ratio's signature (above the friction's bits)
HOLDS_BIT = 1 << 20


def coulomb_consts(params: RobotParams, shape: ShapeModel) -> np.ndarray:
    """kernel_consts with the Coulomb coefficients in place of the viscous ones (the same
    friction rule picks high or low)."""
    k = kernel_consts(params, shape)
    k[kernels.CONSTS.mu_high] = params.coulomb_mu_high
    k[kernels.CONSTS.mu_low] = params.coulomb_mu_low
    return k


@dataclass(frozen=True)
class CoulombFriction:
    """Coulomb-type friction of N shapes: capacities (mu_c times the share of the weight on
    it, dimensionless) of the left foot, the right foot and the interior contact (the loads
    from the rigid-body pressure profile, kernels.coulomb_loads), the contact length (cm),
    and the quasi-static ratio K_C (xi = -K_C dDelta-lambda/dt) with its class (0: the left
    foot holds, 2: the right foot holds, 1: a point inside the body holds)."""

    left_capacity: np.ndarray
    right_capacity: np.ndarray
    interior_capacity: np.ndarray
    contact_len_cm: np.ndarray
    ratio: np.ndarray
    holds: np.ndarray


def coulomb(params: RobotParams, shape: ShapeModel, a_left, a_right, delta, com_x
            ) -> CoulombFriction:
    al, ar, d = _flat(a_left, a_right, delta)
    com = np.ascontiguousarray(np.broadcast_to(np.asarray(com_x, float).ravel(), d.shape))
    out = kernels.coulomb_many(al, ar, d, com, coulomb_consts(params, shape))
    return CoulombFriction(out[:, CO.w_left], out[:, CO.w_right], out[:, CO.w_inside],
                           out[:, CO.length], out[:, CO.ratio], out[:, CO.holds].astype(np.int64))


@dataclass(frozen=True)
class Coulomb:
    """Force = -mu_c x normal load x sign(velocity) (mu_c dimensionless)."""

    name: str = "coulomb"
    units: str = "dimensionless"
    dynamic_cost_note: str | None = ("dynamic model under Coulomb friction: a stiff solve per "
                                     "leg (about 1-2 s per cycle)")
    dynamic_accuracy_note: str = (" (the regularised Coulomb dynamics resolve about 1e-3 mm "
                                  "per cycle)")

    @staticmethod
    def leg_points(loc: Locomotion, legs: list[Leg], leg_of: np.ndarray, s: np.ndarray
                   ) -> np.ndarray:
        """kernels.coulomb_leg_points at fraction s[i] of leg legs[leg_of[i]]: K_C, its class,
        Delta-lambda, grad Delta-lambda . dA, the capacity imbalance right minus left."""
        a0, a1 = leg_ends(legs)
        return kernels.coulomb_leg_points(loc.kernel_surrogate,
                                          coulomb_consts(loc.params, loc.shape), a0, a1 - a0,
                                          np.ascontiguousarray(leg_of, np.int64),
                                          np.ascontiguousarray(s, float))

    def switches(self, loc: Locomotion, legs: list[Leg]) -> list[np.ndarray]:
        """Leg fractions where the Coulomb law changes which point holds (the class of
        coulomb(): the left foot, the right foot, or inside the body): a scan at
        COULOMB_SCAN points, then bisection of every changing bracket to loc.switch_tol (all
        brackets at once). Two changes within one scan step can hide each other."""
        if not legs:
            return []
        n = COULOMB_SCAN
        tol = loc.switch_tol
        grid = np.linspace(0.0, 1.0, n)
        owner = np.repeat(np.arange(len(legs)), n)
        cls = self.leg_points(loc, legs, owner, np.tile(grid, len(legs)))[:, P.holds]
        cls = cls.reshape(len(legs), n)
        li, ji = np.nonzero(cls[:, 1:] != cls[:, :-1])
        lo, hi = grid[ji].copy(), grid[ji + 1].copy()
        left = cls[li, ji]
        while lo.size and np.max(hi - lo) > tol:
            mid = 0.5 * (lo + hi)
            same = self.leg_points(loc, legs, li, mid)[:, P.holds] == left
            lo, hi = np.where(same, mid, lo), np.where(same, hi, mid)
        out: list[list[float]] = [[] for _ in legs]
        for i, x in zip(li, 0.5 * (lo + hi), strict=True):
            out[i].append(float(x))
        return [np.array(sorted(v)) for v in out]

    # -- quasi-static ---------------------------------------------------------------------
    def quasi_static_ratio(self, loc: Locomotion, a_left: np.ndarray, a_right: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
        """K_C, smooth between changes of which point holds and of the friction signature
        (a foot's mu branch; HOLDS_BIT up: the class)."""
        dlam, _, _, fr = loc.fields(a_left, a_right)
        com = loc.surrogate.com_x(a_left, a_right)
        co = coulomb(loc.params, loc.shape, a_left, a_right, dlam, com)
        return co.ratio, fr.signature + HOLDS_BIT * co.holds

    def leg_switches(self, loc: Locomotion, legs: list[Leg]) -> list[np.ndarray]:
        """The class changes and the friction switches (a foot's mu branch)."""
        return [np.union1d(a, b) for a, b in zip(self.switches(loc, legs),
                                                   loc.switch_points_many(legs), strict=True)]

    def quasi_static_legs(self, loc: Locomotion, legs: list[Leg]
                          ) -> list[tuple[float, float]]:
        """-int K_C dDelta-lambda along each leg: K_C is 0 while the left foot holds (no
        travel), 1 while the right foot holds (the foot travels -dDelta-lambda, exactly), and
        in between only while a point inside the body holds (Gauss-Legendre there, the error
        estimated by the half rule). Pieces split at the class changes and the friction
        switches (a foot's mu branch). Error: the quadrature's plus each switch's location
        (loc.switch_tol) times |dDelta-lambda/ds|."""
        moving = [leg for leg in legs if leg.moves]
        if not moving:
            return [(0.0, 0.0) for _ in legs]
        cuts = self.leg_switches(loc, moving)
        pieces = [(i, a, b) for i, c in enumerate(cuts)
                  for a, b in zip(np.r_[0.0, c], np.r_[c, 1.0], strict=True) if b > a]
        owner = np.array([i for i, _, _ in pieces])
        lo = np.array([a for _, a, _ in pieces])
        hi = np.array([b for _, _, b in pieces])
        ends = self.leg_points(loc, moving, np.r_[owner, owner, owner],
                               np.r_[lo, hi, 0.5 * (lo + hi)])
        n = len(pieces)
        d_lo, d_hi = ends[:n, P.delta_lambda], ends[n:2 * n, P.delta_lambda]
        cls = ends[2 * n:, P.holds]
        dx = np.where(cls == 2, -(d_hi - d_lo), 0.0)
        err = np.full(n, loc.switch_tol) * np.abs(ends[n:2 * n, P.grad_dl])
        inside = np.nonzero(cls == 1)[0]
        if inside.size:
            tau, wt, is_fine = embedded_gauss_legendre(loc.gl_nodes)
            width = (hi - lo)[inside]
            s_all = (lo[inside, None] + width[:, None] * smoothstep(tau)[None, :]).ravel()
            rows = self.leg_points(loc, moving, np.repeat(owner[inside], tau.size), s_all)
            vals = (-rows[:, P.ratio] * rows[:, P.grad_dl]).reshape(inside.size, tau.size) \
                * width[:, None] * wt[None, :]
            fine, coarse = vals[:, is_fine].sum(axis=1), vals[:, ~is_fine].sum(axis=1)
            dx[inside] = fine
            err[inside] += np.abs(fine - coarse)
        per = np.bincount(owner, dx, minlength=len(moving))
        per_err = np.bincount(owner, err, minlength=len(moving))
        res = iter(zip(per.tolist(), per_err.tolist(), strict=True))
        return [next(res) if leg.moves else (0.0, 0.0) for leg in legs]

    # -- the quasi-static model's inertia error ------------------------------------------
    def inertia_estimate(self, loc: Locomotion, gait: Gait) -> float:
        """Estimate of |dynamic - quasi-static| per cycle (cm).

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
        sw = self.switches(loc, moving)
        li = np.array([i for i, v in enumerate(sw) for _ in v], dtype=np.int64)
        if not li.size:
            return 0.0
        x = np.concatenate([v for v in sw if v.size])
        h = 1e-6
        rows = self.leg_points(loc, moving, np.r_[li, li],
                               np.r_[np.clip(x - h, 0, 1), np.clip(x + h, 0, 1)])
        n = li.size
        before, after = rows[:n], rows[n:]
        dur = np.array([leg.t1_s - leg.t0_s for leg in moving])[li]
        q = 0.5 * (before[:, P.grad_dl] + after[:, P.grad_dl]) / dur
        jump = np.abs((after[:, P.ratio] - before[:, P.ratio]) * q)
        rate = np.abs(after[:, P.imbalance] - before[:, P.imbalance]) / (2 * h * dur)
        with np.errstate(divide="ignore", invalid="ignore"):
            t_star = np.sqrt(2 * jump / (G_CM_S2 * rate))
        each = np.where(jump > 0, 2.0 / 3.0 * jump * np.nan_to_num(t_star, nan=np.inf,
                                                                  posinf=np.inf), 0.0)
        return float(np.sum(each))

    def time_constant(self, loc: Locomotion, gait: Gait) -> tuple[float, str]:
        """The stopping time of the fastest foot, v / (mu_low g)."""
        tau = loc.fastest_foot_speed(gait) / (loc.params.coulomb_mu_low * G_CM_S2)
        return tau, f"stopping time v/(mu_low g) = {tau:.3g} s"

    def describe_inertia(self, mass_g: float, time_constant_s: float) -> str:
        return (f"m = {mass_g:.3g} g, Coulomb friction (mu {self.units}), stopping time "
                f"{time_constant_s:.3g} s")

    # -- dynamic --------------------------------------------------------------------------
    def dynamics(self, loc: Locomotion, gait: Gait, rtol: float, mass_g: float,
                 cheb_nodes: int, samples_per_piece: int) -> CoulombDynamics:
        """sign(v) regularised to tanh(v / eps): per piece of a timed leg, LSODA (Radau
        where it stalls; the regularised law is stiff) with the compiled right-hand side and
        Jacobian. A step (instant shape change) moves the feet around a continuous CoM with
        no friction impulse (the force is bounded).
        eps = rtol times the fastest foot speed of the gait (floor 1e-12 cm/s): a holding
        point creeps at most ~3 eps while its load is below 99.5% of its capacity, which is
        the regularisation's error, eps * 3 * duration, added to the estimate, with the
        measured accuracy floor COULOMB_FLOOR_CM per cycle. rtol is raised to
        COULOMB_RTOL_MIN where it is tighter (said in the warnings)."""
        asked = rtol
        rtol = max(rtol, COULOMB_RTOL_MIN)
        legs = gait.legs()
        v_max = loc.fastest_foot_speed(gait)
        eps = max(rtol * v_max, 1e-12)
        dyn = CoulombDynamics([], loc, mass_g, rtol, eps, eps, mass_g * G_CM_S2,
                              max(v_max, 1e-9), samples_per_piece)
        if asked < rtol:
            dyn.warnings.append(f"rtol {asked:.2g} raised to {rtol:g}: the Coulomb model's "
                                f"accuracy floor ({COULOMB_FLOOR_CM * 10:g} mm per cycle) "
                                "dominates below it")
        # every leg (dA/dt jumps between legs) split where a foot's mu branch flips, where
        # the regularised force is continuous in time; steps have no impulse
        cuts = iter(loc.pieces_many([leg for leg in legs if leg.moves and not leg.is_step]))
        for leg in legs:
            if leg.is_step:
                dyn.pieces.append(Step(leg.t1_s, leg.a1))
                continue
            dur = leg.t1_s - leg.t0_s
            v = np.subtract(leg.a1, leg.a0) / dur
            for a, b in (next(cuts) if leg.moves else [(0.0, 1.0)]):
                if b > a:
                    dyn.pieces.append(_CoulombPiece(dyn, leg.t0_s + a * dur, (b - a) * dur,
                                                    np.add(leg.a0, a * dur * v), v))
        return dyn


@dataclass
class CoulombDynamics:
    pieces: list[Step | Piece]
    loc: Locomotion
    mass_g: float
    rtol: float
    eps: float
    #: the widest regularisation a piece needed so far
    eps_used: float
    weight: float
    v_scale: float
    samples: int
    warnings: list[str] = field(default_factory=list)

    def error_cm(self, err_cm: float, path_cm: float, cycles: int, span_s: float) -> float:
        return (err_cm + 3.0 * self.eps_used * cycles * span_s + 10.0 * self.rtol * path_cm
                + COULOMB_FLOOR_CM * cycles)

    def note(self) -> str:
        return (f"mass {self.mass_g:g} g, Coulomb friction regularised at "
                f"{self.eps_used:.2g} cm/s, LSODA/Radau rtol {self.rtol:g}")

    def solve(self, a0, v, x_com, omega, t_eval):
        """One piece in its own time from 0 (A = a0 + v t) and its own CoM offset (a 13 ms
        piece at t = 15.66 s, or a CoM at 4.5 cm under rtol 1e-10, would otherwise ask for
        steps below the float spacing): LSODA, then Radau where it stalls, then both with the
        regularisation eps widened 10x (up to 1000x) where the stick-slip layer is too thin
        for either. Returns (states at t_eval or None, the eps used)."""
        loc, rtol, eps = self.loc, self.rtol, self.eps
        S, k = loc.kernel_surrogate, coulomb_consts(loc.params, loc.shape)
        atol = rtol * 1e-3 * self.v_scale
        y0, shift = np.array([0.0, omega]), np.array([x_com, 0.0])
        for widen in (1.0, 10.0, 100.0, 1000.0):
            args = (float(a0[0]), float(a0[1]), float(v[0]), float(v[1]), S, k, eps * widen,
                    self.mass_g, self.weight)
            ys, _ = loc.solve_ode(kernels.coulomb_leg_rhs, kernels.coulomb_leg_jac, y0, t_eval,
                                  args, rtol, atol, tfirst=True)
            if ys is not None:
                return ys + shift, eps * widen
        return None, eps * 1000.0


@dataclass(frozen=True)
class _CoulombPiece:
    """`dur` seconds of a timed leg from t0, A = a0 + v (t - t0)."""

    dyn: CoulombDynamics
    t0: float
    dur: float
    a0: np.ndarray
    v: np.ndarray

    def __call__(self, x_com: float, omega: float, off: float
                 ) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
        dyn, t0, dur, a0, v = self.dyn, self.t0, self.dur, self.a0, self.v
        t_eval = np.linspace(0.0, dur, dyn.samples + 1)
        ys, used = dyn.solve(a0, v, x_com, omega, t_eval)
        if ys is None:
            raise DynamicsError(
                f"the Coulomb dynamics could not be integrated on [{off + t0:.6g}, "
                f"{off + t0 + dur:.6g}] s even with the friction regularised at "
                f"{used:.2g} cm/s; try --solver quasi-static")
        dyn.eps_used = max(dyn.eps_used, used)
        # A as the compiled force reads it: a0 + v t, which may end a rounding below 0 on a
        # leg that falls to 0 (a 60 s fall did), clamped there
        a_l, a_r = (np.maximum(a0[j] + v[j] * t_eval, 0.0) for j in (0, 1))
        x = (ys[:, 0] - dyn.loc.surrogate.com_x(a_l, a_r))[1:]
        return off + t0 + t_eval[1:], x, (float(ys[-1, 0]), float(ys[-1, 1]))
