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
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING, NamedTuple

import numpy as np

from .. import kernels
from ..contact import _flat, kernel_consts
from ..gait import leg_ends
from ..kernels import CO
from ..kernels import COULOMB_LEG as P
from ..params import RobotParams
from ..quadrature import embedded_gauss_legendre, smoothstep
from ..shape import ShapeModel
from .base import DynamicsError, Piece, Step, solver_name
from .viscous import cheb_gauss_interpolation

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
#: a piece's state series is used where it meets the exact state at the check points within
#: this share of rtol (CoulombDynamics.interpolate)
SERIES_TOL = 0.1
#: how often a span whose series does not hold is halved before it keeps the exact force
SPLIT_DEPTH = 3
#: the tightest rtol the series and RODAS4 are used at (identify's 1e-5), measured on one
#: cycle against the converged motion: on the 4/2/2/12 s gait with a 2 s fall LSODA ends
#: 24 µm off at 1e-5 (and 7.7 µm at 1e-6), 4-5x its stated error, where RODAS4 on the series
#: is within 0.5 µm at about the same speed; on identify's 10 fps drives (short pieces) it
#: is 2.4x faster; on `bench model`'s own gait the same speed and error. Tighter, RODAS4's
#: steps through the stick-slip layers of seconds-long legs grow faster than LSODA's (1e-6:
#: 5x slower; 1e-8: ~100x) and LSODA on the exact force is used, as before (docs/model.md
#: §11)
SERIES_RTOL = 1e-5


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
        """sign(v) regularised to tanh(v / eps): per piece of a timed leg, RODAS4 (LSODA
        and Radau where it stops; the regularised law is stiff) with the compiled right-hand
        side and Jacobian, the contact's state as a Chebyshev series where it holds
        (CoulombDynamics.interpolate). A step (instant shape change) moves the feet around a
        continuous CoM with no friction impulse (the force is bounded).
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
        dyn.interpolate(cheb_nodes)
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

    @property
    def fast(self) -> bool:
        """Whether this solve runs RODAS4 on the contact state's series (the "rodas4"
        integrator at rtol >= SERIES_RTOL), else LSODA on the exact force."""
        return self.loc.integrator == "rodas4" and self.rtol >= SERIES_RTOL

    def note(self) -> str:
        smooth = [p for p in self.pieces if isinstance(p, _CoulombPiece)]
        time = sum(p.dur for p in smooth)
        series = sum(q.dur for p in smooth for q in p.parts if q.coef is not None)
        return (f"mass {self.mass_g:g} g, Coulomb friction regularised at "
                f"{self.eps_used:.2g} cm/s, "
                f"{solver_name('rodas4' if self.fast else 'lsoda')} rtol "
                f"{self.rtol:g}; the force from Chebyshev series of the contact state over "
                f"{series / time if time > 0 else 0.0:.1%} of the time, exact elsewhere")

    def interpolate(self, nodes: int) -> None:
        """Give the smooth pieces their state (kernels.CS: the contact's capacities and
        rates, which depend on A(t) only) as Chebyshev series, so that the force costs a
        series sum instead of a contact search. A span's series (`nodes` Chebyshev-Gauss
        nodes in the span's time) is used where it holds (`_state_series`);
        where it does not (a kink inside: a load share cut at 0, a contact appearing) the
        span is halved, down to SPLIT_DEPTH halvings, and the halves tried in turn; what is
        left keeps the exact force. Under the "lsoda" integrator every force is exact (the
        solver before this one, kept as the peer), and below SERIES_RTOL too (LSODA on the
        exact force is then the faster)."""
        smooth = [p for p in self.pieces if isinstance(p, _CoulombPiece) and p.dur > 0]
        if not smooth or nodes < 2 or not self.fast:
            return
        todo = [(j, 0.0, p.dur) for j, p in enumerate(smooth)]
        parts: list[list[_Part]] = [[] for _ in smooth]
        for depth in range(SPLIT_DEPTH + 1):
            if not todo:
                break
            series = self._state_series(smooth, todo, nodes)
            split = []
            for (j, start, dur), sr in zip(todo, series, strict=True):
                if sr is not None or depth == SPLIT_DEPTH:
                    parts[j].append(_Part(start, dur, *(sr or (None, 0))))
                else:
                    split += [(j, start, 0.5 * dur), (j, start + 0.5 * dur, 0.5 * dur)]
            todo = split
        better = {}
        for p, ps in zip(smooth, parts, strict=True):
            if any(q.coef is not None for q in ps):
                better[id(p)] = replace(p, parts=tuple(sorted(ps, key=lambda q: q.start)))
        self.pieces = [better.get(id(p), p) for p in self.pieces]

    def _state_series(self, pieces: list[_CoulombPiece], spans: list[tuple[int, float, float]],
                      nodes: int) -> list[tuple[np.ndarray, int] | None]:
        """Per span (piece, start, duration): the state's Chebyshev coefficients (nodes,
        columns) and its inner segments' count, or None where the series does not hold: a
        different number of contact segments at some node or check point (or more than
        kernels.INNER_CAP inner ones), or at the check points (the ends and the mid-points
        between nodes) an error above SERIES_TOL of rtol in the capacities (relative to
        their sum) or of the regularisation width eps in the rates (a rate error shifts a
        holding foot's creep by as much)."""
        C = kernels.CS
        z = np.cos(np.pi * (np.arange(nodes) + 0.5) / nodes)        # Chebyshev-Gauss
        zc = np.r_[-1.0, 0.5 * (z[:-1] + z[1:]), 1.0]                # ends and mid-points
        u = 0.5 * (np.r_[z, zc] + 1.0)
        npt = u.size
        dur = np.array([d for _, _, d in spans])
        a0 = np.array([pieces[j].a0 + start * pieces[j].v for j, start, _ in spans], float)
        v = np.array([pieces[j].v for j, _, _ in spans], dtype=float)
        loc = self.loc
        st = kernels.coulomb_states(
            loc.kernel_surrogate, coulomb_consts(loc.params, loc.shape), a0, v,
            np.repeat(np.arange(len(spans)), npt), (dur[:, None] * u[None, :]).ravel()
        ).reshape(len(spans), npt, kernels.N_CS)
        coef = np.einsum("kj,pjc->pkc", cheb_gauss_interpolation(nodes), st[:, :nodes])
        van = np.polynomial.chebyshev.chebvander(zc, nodes - 1)
        err = np.abs(np.einsum("ik,pkc->pic", van, coef) - st[:, nodes:])
        n_seg = st[:, :, C.n_seg]
        n_inner = np.where(n_seg[:, 0] == 1, 1, n_seg[:, 0] - 2).astype(int)
        same = np.all(n_seg == n_seg[:, :1], axis=1) & (n_seg[:, 0] >= 1) & \
            (n_inner <= kernels.INNER_CAP)
        col = np.arange(kernels.N_CS)
        rel = (col - C.inner) % 3
        used = col[None, :] < C.inner + 3 * n_inner[:, None]
        is_cap = np.isin(col, [C.w_left, C.w_right])[None, :] | (
            used & (col >= C.inner)[None, :] & (rel == 0)[None, :])
        is_frac = used & (col >= C.inner)[None, :] & (rel != 0)[None, :]
        total = np.max(np.sum(np.abs(st) * is_cap[:, None, :], axis=2), axis=1)
        cap_err = np.max(err * is_cap[:, None, :], axis=(1, 2))
        q_max = np.max(np.abs(st[:, :, C.q]), axis=1)
        rate_err = np.maximum(np.max(err[:, :, [C.q, C.com_rate]], axis=(1, 2)),
                              np.max(err * is_frac[:, None, :], axis=(1, 2)) * q_max)
        ok = same & (cap_err <= SERIES_TOL * self.rtol * total) & \
            (rate_err <= SERIES_TOL * self.eps)
        return [(np.ascontiguousarray(coef[i, :, :C.inner + 3 * n_inner[i]]), int(n_inner[i]))
                if ok[i] else None for i in range(len(spans))]

    def solve(self, a0, v, x_com, omega, t_eval, series=None):
        """One piece in its own time from 0 (A = a0 + v t) and its own CoM offset (a 13 ms
        piece at t = 15.66 s, or a CoM at 4.5 cm under rtol 1e-10, would otherwise ask for
        steps below the float spacing): Locomotion.solve_ode (RODAS4 within its step budget,
        then LSODA, then Radau), again with the regularisation eps widened 10x (up to
        1000x) where the stick-slip layer is too thin for all. The force from the contact
        state's series (coefficients, inner segments) where given, else exact. Returns
        (states at t_eval or None, the eps used)."""
        loc, rtol, eps = self.loc, self.rtol, self.eps
        atol = rtol * 1e-3 * self.v_scale
        y0, shift = np.array([0.0, omega]), np.array([x_com, 0.0])
        kernel: tuple
        if series is None:
            kernel = (kernels.coulomb_leg_solve, kernels.coulomb_leg_rhs,
                      kernels.coulomb_leg_jac)
            head: tuple = (float(a0[0]), float(a0[1]), float(v[0]), float(v[1]),
                           loc.kernel_surrogate, coulomb_consts(loc.params, loc.shape))
        else:
            kernel = (kernels.coulomb_piece_solve, kernels.coulomb_piece_rhs,
                      kernels.coulomb_piece_jac)
            head = (float(t_eval[-1]), series[0], series[1])
        for widen in (1.0, 10.0, 100.0, 1000.0):
            args = (*head, eps * widen, self.mass_g, self.weight)
            ys, _ = loc.solve_ode(kernel[0], kernel[1], kernel[2], y0, t_eval, args, rtol,
                                  atol, rodas=self.fast)
            if ys is not None:
                return ys + shift, eps * widen
        return None, eps * 1000.0


class _Part(NamedTuple):
    """A span of a piece (from `start` s after its start, `dur` s long) and its state's
    series (CoulombDynamics._state_series), or None: the exact force."""

    start: float
    dur: float
    coef: np.ndarray | None
    n_inner: int


@dataclass(frozen=True)
class _CoulombPiece:
    """`dur` seconds of a timed leg from t0, A = a0 + v (t - t0)."""

    dyn: CoulombDynamics
    t0: float
    dur: float
    a0: np.ndarray
    v: np.ndarray
    #: consecutive spans of the piece with the state's series or the exact force
    #: (CoulombDynamics.interpolate); none: the exact force over the whole piece
    parts: tuple[_Part, ...] = ()

    def __call__(self, x_com: float, omega: float, off: float
                 ) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
        dyn, t0, dur, a0, v = self.dyn, self.t0, self.dur, self.a0, self.v
        t_eval = np.linspace(0.0, dur, dyn.samples + 1)
        if not self.parts:
            ys, used = dyn.solve(a0, v, x_com, omega, t_eval)
        else:
            ys, used = self._solve_parts(x_com, omega, t_eval)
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

    def _solve_parts(self, x_com: float, omega: float, t_eval: np.ndarray
                     ) -> tuple[np.ndarray | None, float]:
        """The piece part by part, each from the state the last one ended in; the states at
        the piece's t_eval (t_eval[0] = 0, the start)."""
        dyn = self.dyn
        out = np.empty((t_eval.size, 2))
        out[0] = x_com, omega
        used = dyn.eps
        # each sample after the start to the part it ends in (a sample on a border: the
        # part before it)
        owner = np.searchsorted([q.start for q in self.parts], t_eval[1:], side="left") - 1
        for k, part in enumerate(self.parts):
            inside = 1 + np.flatnonzero(owner == k)
            times = np.r_[0.0, np.clip(t_eval[inside] - part.start, 0.0, part.dur)]
            if times[-1] < part.dur:
                times = np.r_[times, part.dur]
            ys, eps = dyn.solve(self.a0 + part.start * self.v, self.v, x_com, omega, times,
                                None if part.coef is None else (part.coef, part.n_inner))
            if ys is None:
                return None, eps
            used = max(used, eps)
            out[inside] = ys[1:1 + inside.size]
            x_com, omega = float(ys[-1, 0]), float(ys[-1, 1])
        out[-1] = x_com, omega
        return out, used
