"""The paper's differential viscous friction (eqs. 13-16): F_x = -c(A) xi - k(A) dDelta-lambda/dt.

Each contact segment resists with mu times its velocity times its projected length (c and k
from contact.friction, compiled in model/kernels/friction.py). With inertia neglected the
forces balance at xi = -K dDelta-lambda/dt, K = k / c: the displacement per leg is the line
integral -int K dDelta-lambda. The dynamic model interpolates c, q = k dDelta-lambda/dt and
g = grad CoM . dA/dt in time by Chebyshev series on every smooth piece, the right-hand side
(Omega, (-c (Omega - g) - q) / m) compiled (kernels/ode.py); a step is the exact impulsive
limit m dOmega = int (c grad CoM - k grad Dl) . dA.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np
from numpy.polynomial import chebyshev as C

from .. import kernels
from ..kernels import LEG
from ..quadrature import smoothstep
from .base import DynamicsError, Piece, Step, solver_name

if TYPE_CHECKING:
    from ..gait import Gait, Leg
    from ..locomotion import Locomotion

#: points along each piece of a leg at which the inertia estimate samples Omega_qs
INERTIA_NODES = 6


@dataclass(frozen=True)
class Viscous:
    """Force = -mu x velocity x contact length (mu in g/(cm s))."""

    name: str = "viscous"
    units: str = "g/(cm s)"
    dynamic_cost_note: str | None = None
    dynamic_accuracy_note: str = ""

    # -- quasi-static ---------------------------------------------------------------------
    def quasi_static_legs(self, loc: Locomotion, legs: list[Leg]
                          ) -> list[tuple[float, float]]:
        """-int (k / c) grad(Delta-lambda) . dA along each leg, Gauss-Legendre on each smooth
        piece (Locomotion.legs_integral)."""
        def integrand(f):
            return -f[:, LEG.coupling] / f[:, LEG.damping] * f[:, LEG.grad_dl]

        res = iter(loc.legs_integral([leg for leg in legs if leg.moves], integrand, False))
        return [next(res) if leg.moves else (0.0, 0.0) for leg in legs]

    def quasi_static_ratio(self, loc: Locomotion, a_left: np.ndarray, a_right: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray]:
        """K = k / c, smooth between changes of the friction signature."""
        fr = loc.fields(a_left, a_right)[3]
        return fr.coupling_g_per_s / fr.damping_g_per_s, fr.signature

    def leg_switches(self, loc: Locomotion, legs: list[Leg]) -> list[np.ndarray]:
        return loc.switch_points_many(legs)

    # -- the quasi-static model's inertia error ------------------------------------------
    def inertia_estimate(self, loc: Locomotion, gait: Gait) -> float:
        """First-order estimate of |dynamic - quasi-static| per cycle (cm).

        With tau = m / c small against the gait's phases, the momentum trails its
        quasi-static value: Omega - Omega_qs ~ -(m / c) dOmega_qs / dt, so the foot travel
        differs by dX ~ -int (m / c) dOmega_qs, a Stieltjes sum over Omega_qs sampled along
        every smooth piece of every leg (including the jumps at the gait's corners and at
        friction switches, each weighted with the damping after it; the first cycle starts at
        rest). For a periodic gait the larger of the first and a later cycle. Infinite when
        the gait has steps (an impulse relaxes with the post-step damping at every mass:
        the limits m -> 0 and fall time -> 0 do not commute, docs/model.md)."""
        m = loc.params.mass_g
        legs = gait.legs()
        if any(leg.is_step and leg.moves for leg in legs):
            return math.inf
        timed = [leg for leg in legs if leg.moves]
        pieces = loc.pieces_many(timed)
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
            f = loc.leg_fields(timed, leg_of, s, piece)
            dur = np.array([leg.t1_s - leg.t0_s for leg in timed])[leg_of]
            w = (f[:, LEG.grad_com] - f[:, LEG.coupling] / f[:, LEG.damping]
                 * f[:, LEG.grad_dl]) / dur
            by_leg = iter(np.split(np.c_[w, f[:, LEG.damping]],
                                   np.cumsum(np.bincount(leg_of, minlength=len(timed)))[:-1]))
        held = [leg.a0 for leg in legs if not leg.moves]
        c_held = iter(loc.fields(*np.array(held).T)[3].damping_g_per_s if held else [])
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

    def time_constant(self, loc: Locomotion, gait: Gait) -> tuple[float, str]:
        """m / min c over the gait (c at nine points of every leg)."""
        s = np.linspace(0, 1, 9)
        a = np.concatenate([np.stack(leg.at(s), axis=1) for leg in gait.legs()])
        c_min = float(np.min(loc.fields(a[:, 0], a[:, 1])[3].damping_g_per_s))
        tau = loc.params.mass_g / c_min
        return tau, f"tau = m/c = {tau:.3g} s"

    def describe_inertia(self, mass_g: float, time_constant_s: float) -> str:
        return f"m = {mass_g:.3g} g, m/c up to {time_constant_s:.3g} s with mu in {self.units}"

    # -- dynamic --------------------------------------------------------------------------
    def step_impulses(self, loc: Locomotion, legs: list[Leg]) -> list[tuple[float, float]]:
        """m * (jump of Omega) across each instantaneous leg, and its error estimate."""
        def integrand(f):
            return (f[:, LEG.damping] * f[:, LEG.grad_com]
                    - f[:, LEG.coupling] * f[:, LEG.grad_dl])

        return loc.legs_integral(legs, integrand, True)

    def dynamics(self, loc: Locomotion, gait: Gait, rtol: float, mass_g: float,
                 cheb_nodes: int, samples_per_piece: int) -> ViscousDynamics:
        """Per leg: a step's impulse, or a timed leg's smooth pieces (between friction
        switches), each with the Chebyshev coefficients of c, q and g at Chebyshev-Gauss
        nodes in tau, where t = t0 + (t1 - t0) smoothstep(tau) (smooth at lift-off
        switches). All pieces' nodes are evaluated in one batch."""
        legs = gait.legs()
        nodes = np.cos(np.pi * (np.arange(cheb_nodes) + 0.5) / cheb_nodes)  # Chebyshev-Gauss
        steps = [leg for leg in legs if leg.is_step]
        ends = np.array([leg.a1 for leg in steps]).reshape(-1, 2)
        c_after = loc.fields(ends[:, 0], ends[:, 1])[3].damping_g_per_s if steps else []
        # an impulse error dJ moves X by dJ / c
        impulses = iter(Step(leg.t1_s, leg.a1, j, abs(e) / max(c, 1e-300)) for leg, (j, e), c
                        in zip(steps, self.step_impulses(loc, steps), c_after, strict=True))
        timed = [leg for leg in legs if not leg.is_step]
        rows = [(i, a, b) for i, pieces in enumerate(loc.pieces_many(timed))
                for a, b in pieces]
        plans: list[list[Piece]] = [[] for _ in timed]
        if rows:
            tau_nodes = smoothstep(0.5 * (nodes + 1.0))
            leg_of = np.repeat([i for i, _, _ in rows], nodes.size)
            piece = np.repeat(np.arange(len(rows)), nodes.size)
            s = np.concatenate([a + (b - a) * tau_nodes for _, a, b in rows])
            dur = np.array([leg.t1_s - leg.t0_s for leg in timed])[leg_of]
            f = loc.leg_fields(timed, leg_of, s, piece)
            vals = np.stack([f[:, LEG.damping], f[:, LEG.coupling] * f[:, LEG.grad_dl] / dur,
                             f[:, LEG.grad_com] / dur], axis=1)
            vals = vals.reshape(len(rows), nodes.size, 3)
            coefs = np.einsum("kj,pjc->pkc", cheb_gauss_interpolation(cheb_nodes), vals)
            for j, (i, a_, b_) in enumerate(rows):
                leg = timed[i]
                t_len = leg.t1_s - leg.t0_s
                coef = _chop(coefs[j])
                # (start, duration): a piece shorter than the start time's resolution keeps its
                # length instead of rounding to zero as an end time would
                plans[i].append(_ViscousPiece(loc, leg, leg.t0_s + a_ * t_len,
                                              (b_ - a_) * t_len, coef, mass_g, rtol,
                                              samples_per_piece))
        timed_plans = iter(plans)
        pieces: list[Step | Piece] = []
        for leg in legs:
            if leg.is_step:
                pieces.append(next(impulses))
            else:
                pieces.extend(next(timed_plans))
        return ViscousDynamics(pieces, mass_g, rtol, loc.integrator)


@dataclass
class ViscousDynamics:
    pieces: list[Step | Piece]
    mass_g: float
    rtol: float
    integrator: str = "rodas4"
    warnings: list[str] = field(default_factory=list)

    def error_cm(self, err_cm: float, path_cm: float, cycles: int, span_s: float) -> float:
        # the integrator's local error control (RODAS4 at a tenth of rtol; LSODA where it
        # stops): about rtol of the distance the CoM travelled
        return err_cm + (10.0 * self.rtol * path_cm + 1e-3 * self.rtol)

    def note(self) -> str:
        return f"mass {self.mass_g:g} g, {solver_name(self.integrator)} rtol {self.rtol:g}"


@dataclass(frozen=True)
class _ViscousPiece:
    """One smooth piece of a timed leg: `dur` seconds from t0, c, q and g as Chebyshev
    coefficients in tau (t = t0 + dur smoothstep(tau))."""

    loc: Locomotion
    leg: Leg
    t0: float
    dur: float
    coef: np.ndarray
    mass_g: float
    rtol: float
    samples: int

    def __call__(self, x_com: float, omega: float, off: float
                 ) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
        ts, ys = self._integrate((x_com, omega))
        leg = self.leg
        # the body-frame CoM at the returned samples only (the first is the start's); the
        # fraction clipped: rounding can put the last time a hair past the leg's end, which
        # on a leg falling to A = 0 extrapolated to a negative (infeasible) A
        a_l, a_r = leg.at(np.clip((ts[1:] - leg.t0_s) / (leg.t1_s - leg.t0_s), 0.0, 1.0))
        com = self.loc.surrogate.com_x(a_l, a_r)
        x_end, omega_end = ys[-1]
        return off + ts[1:], ys[1:, 0] - com, (x_end, omega_end)

    def _integrate(self, y0):
        """The piece in its own time from 0 (a piece of 1e-12 s at t = 4 s is resolved):
        RODAS4 with the analytic Jacobian, LSODA and Radau where it stops
        (Locomotion.solve_ode)."""
        coef = np.ascontiguousarray(self.coef, dtype=float)
        dur, m, t0 = float(self.dur), self.mass_g, self.t0
        t_eval = np.linspace(0.0, dur, self.samples + 1)
        if not dur > 0.0:
            # a smooth piece of no duration (a switch at a leg's end, say) moves nothing:
            # the right-hand side is bounded, so the state changes by O(dur)
            return t0 + t_eval, np.tile(np.asarray(y0, dtype=float), (self.samples + 1, 1))
        args = (0.0, dur, coef, float(m))
        ys, why = self.loc.solve_ode(kernels.piece_solve, kernels.piece_rhs, kernels.piece_jac,
                                     np.array(y0, dtype=float), t_eval, args, self.rtol,
                                     self.rtol * 1e-3)
        if ys is None:
            raise DynamicsError(f"the dynamic model could not be integrated on [{t0:.6g}, "
                                f"{t0 + dur:.6g}] s (m = {m:.3g} g): {why}; try --solver "
                                "quasi-static or a looser --rtol")
        return t0 + t_eval, ys


@lru_cache(maxsize=8)
def cheb_gauss_interpolation(n: int) -> np.ndarray:
    """The (n, n) matrix taking values at the n Chebyshev-Gauss nodes cos(pi (j + 1/2) / n)
    to the coefficients of their degree n - 1 interpolant: the discrete orthogonality of
    T_0..T_{n-1} on those nodes, c_k = (2 - [k = 0]) / n sum_j y_j T_k(x_j). It is the exact
    solution `chebfit(nodes, y, n - 1)` finds by least squares (equal to it to rounding,
    about 1e-16 of the largest value), as one matrix product for all pieces at once."""
    nodes = np.cos(np.pi * (np.arange(n) + 0.5) / n)
    m = C.chebvander(nodes, n - 1).T * (2.0 / n)
    m[0] *= 0.5
    m.setflags(write=False)
    return m


def _chop(coef: np.ndarray, rel: float = 1e-15) -> np.ndarray:
    """Drop trailing Chebyshev rows below rel * the largest coefficient of each column."""
    scale = np.max(np.abs(coef), axis=0) + 1e-300
    small = np.all(np.abs(coef) <= rel * scale, axis=1)
    keep = coef.shape[0]
    while keep > 1 and small[keep - 1]:
        keep -= 1
    return coef[:keep]
