"""Shape-space geometry of the quasi-static model (Hatton and Choset's connection and
constraint curvature, as in their GeometricSystemPlotter).

With inertia neglected the foot moves xi = -K(A) dDelta-lambda/dt (locomotion.py; K = k / c
under the viscous law, the weighted median K_C under the Coulomb law), so the **local
connection** is the one-form

    omega(A) = -K(A) grad Delta-lambda(A)            (cm of foot travel per unit of A)

and a closed gait's displacement is its line integral, oint omega . dA. Where K is smooth,
Stokes' theorem turns the line integral into the area integral of the **constraint curvature**

    kappa = d omega_R / dA_L - d omega_L / dA_R = -(dK/dA_L dDl/dA_R - dK/dA_R dDl/dA_L)

(the Hessian of Delta-lambda cancels), over the area the loop encloses, counted with its
winding. K is *not* smooth everywhere: it jumps or kinks where the friction changes branch
(a foot's mu branch, its c_min clamp, lift-off, a contact crossing passing a bump's end, or
under Coulomb friction the point that holds). Across such a switching curve Gamma the jump of
omega is [K] grad Delta-lambda, and

    oint omega . dA = iint_smooth kappa dA + sum_Gamma int_Gamma [K] dDelta-lambda

where [K] = K before the curve minus K after it along the integration chords below (winding
numbers counted). The line and area integrals of the curvature agree only where no
switching curve crosses the loop; the jump term is the difference, and it is where the paper
robot's displacement comes from (its curvature vanishes wherever both feet are clamped on
mu_low: K = 1/2 there).

Numerics, and their error bounds (tested, tests/test_geometry.py):
* the line integral is the locomotion solver's own (Locomotion.qs_legs: Gauss-Legendre on every
  smooth piece between switches located to 1e-12 of a leg);
* kappa by fourth-order central differences of K with step h (3e-4 by default), one-sided
  (fourth order) on an axis whose central stencil would reach across a switch, the step
  divided by 4 (twice) where neither fits, NaN where none does; truncation O(h^4 K^(5)) and
  round-off ~ 1e-13 / h (K's contact roots are refined to 1e-13 cm): about 1e-10 relative;
* the area integral: the polygon cut by chords along a direction d (coordinates A = s d + w n,
  default d = (1, -1), transversal to the switches, which run along the axes); along each
  chord the intervals inside the polygon with their winding numbers, the switches located on
  them as the solver locates them and kappa integrated piece by piece (Gauss-Legendre in a
  smoothstep variable, as the solver's legs); across the chords, pieces split at the
  vertices and wherever a chord's number of switches changes (bisected to 1e-12),
  Gauss-Legendre on each. The error estimate is the embedded half rule's difference in both
  directions plus the curvature's (h against 2h), plus the largest curvature of a chord times
  the weight of any node no stencil fits;
* the jump term: at every w node, [K] at each switch (K 1e-9 of the chord before and after it)
  times the rate of Delta-lambda along the switching curve (the switch located again at
  w +- DW and differenced: O(DW^2) plus 1e-12 / DW); a switching curve tangent to a chord
  there is left out of the sum and put in the error.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .gait import Leg
from .locomotion import Locomotion
from .quadrature import embedded_gauss_legendre, smoothstep

#: the finite-difference step of the curvature, in units of A
CURVATURE_STEP = 3e-4
#: Gauss-Legendre nodes per smooth piece of a chord and across the chords
AREA_NODES = 16
#: chords scanned between two vertices for changes of a chord's number of switches
W_SCAN = 17
#: the step in w of the switching curve's derivative
DW = 1e-6
#: either side of a switch at which K is read for its jump (fraction of the chord)
JUMP_SIDE = 1e-9

#: NOT DONE: the Coulomb law's holding point changes across bands (a point inside the body
#: holding) far thinner than the curvature's stencil, inside which K_C runs from 0 to 1; the
#: chords neither resolve them nor bound what they miss (measured: a loop whose line integral
#: is 0.711 mm gave area + jump = 4.48 mm)
UNVERIFIED = ("under the {} law the split into area and jump terms is not verified (thin "
              "bands where a point inside the body holds are not resolved); the line "
              "integral is the solver's")

_C4 = (np.array([-2.0, -1.0, 1.0, 2.0]), np.array([1.0, -8.0, 8.0, -1.0]) / 12.0)
_F4 = (np.arange(5.0), np.array([-25.0, 48.0, -36.0, 16.0, -3.0]) / 12.0)


def signature_change(a: int, b: int) -> str:
    """What changes between two friction signatures (kernels/friction.py: crossings x 16,
    8 low_l, 4 low_r, 2 clamp_l, clamp_r, 256 x crossings left of a bump end; Coulomb's class
    at 2^20)."""
    x = int(a) ^ int(b)
    names = []
    if x >> 20:
        names.append("the holding point (Coulomb)")
    x &= (1 << 20) - 1
    for bit, name in ((8, "left foot's mu branch"), (4, "right foot's mu branch"),
                      (2, "left foot's c_min clamp"), (1, "right foot's c_min clamp")):
        if x & bit:
            names.append(name)
    if (int(a) // 16) % 16 != (int(b) // 16) % 16:
        names.append("number of contact crossings (lift-off/touch-down)")
    if (int(a) >> 8) % (1 << 12) != (int(b) >> 8) % (1 << 12):
        names.append("a contact crossing passing a bump end")
    return ", ".join(names) or "no change"


@dataclass(frozen=True)
class Field:
    """The connection and curvature on a grid over the feasible domain (NaN outside it)."""

    a_left: np.ndarray          # (n,)
    a_right: np.ndarray         # (n,)
    #: (n, n, 2): omega_L, omega_R in cm per unit A, [i, j] at (a_left[i], a_right[j])
    omega: np.ndarray
    curvature: np.ndarray       # (n, n) cm per unit A^2 (NaN within 2h of two switches)
    ratio: np.ndarray           # (n, n) K
    signature: np.ndarray       # (n, n) int, -1 outside the feasible domain
    law: str


@dataclass(frozen=True)
class LoopIntegrals:
    """A closed polygon's quasi-static displacement two ways (cm)."""

    line_cm: float
    line_error_cm: float
    #: the area integral of the curvature over the smooth parts
    area_cm: float
    area_error_cm: float
    #: sum over the switching curves inside the loop of int [K] dDelta-lambda
    jump_cm: float
    jump_error_cm: float
    #: the jump term by which switch (signature_change's words), cm
    jumps: dict[str, float] = field(default_factory=dict)
    #: what the split into area and jump terms does not resolve (said to the user)
    warnings: list[str] = field(default_factory=list)

    @property
    def difference_cm(self) -> float:
        """line - area: what the area integral of the curvature misses."""
        return self.line_cm - self.area_cm

    @property
    def smooth(self) -> bool:
        """No switching curve crosses the loop."""
        return not self.jumps

    @property
    def closure_cm(self) -> float:
        """line - (area + jump): zero up to the three estimates."""
        return self.line_cm - self.area_cm - self.jump_cm


class Geometry:
    """The connection, its curvature and loop integrals for one robot and friction law."""

    def __init__(self, loc: Locomotion, step: float = CURVATURE_STEP,
                 nodes: int = AREA_NODES):
        self.loc = loc
        self.law = loc.law
        self.step = step
        self.nodes = nodes

    # -- pointwise ---------------------------------------------------------------------------
    def ratio(self, a_left, a_right) -> tuple[np.ndarray, np.ndarray]:
        """K and its smoothness signature at each shape."""
        al = np.ascontiguousarray(np.asarray(a_left, float).ravel())
        ar = np.ascontiguousarray(np.asarray(a_right, float).ravel())
        return self.law.quasi_static_ratio(self.loc, al, ar)

    def connection(self, a_left, a_right) -> tuple[np.ndarray, np.ndarray]:
        """omega = -K grad Delta-lambda, (N, 2), and the signature."""
        al = np.asarray(a_left, float).ravel()
        ar = np.asarray(a_right, float).ravel()
        k, sig = self.ratio(al, ar)
        g = self.loc.fields(al, ar)[1]
        return -k[:, None] * g, sig

    def curvature(self, a_left, a_right, step: float | None = None) -> np.ndarray:
        """kappa at each shape (cm per unit A^2), by differences of K with the stencil kept
        on the point's side of every switch (module docstring); where neither a central nor
        a one-sided stencil fits, with the step divided by 4, twice; NaN where none fits."""
        h = self.step if step is None else step
        al = np.asarray(a_left, float).ravel()
        ar = np.asarray(a_right, float).ravel()
        out = self._curvature(al, ar, h)
        for _ in range(2):
            bad = np.isnan(out)
            if not np.any(bad):
                break
            h /= 4.0
            out[bad] = self._curvature(al[bad], ar[bad], h)
        return out

    def _curvature(self, al: np.ndarray, ar: np.ndarray, h: float) -> np.ndarray:
        n = al.size
        if n == 0:
            return np.empty(0)
        k0, sig0 = self.ratio(al, ar)
        g = self.loc.fields(al, ar)[1]
        offs = np.concatenate([_C4[0], -_F4[0][1:], _F4[0][1:]]) * h
        grads = []
        for axis in (0, 1):
            x = np.concatenate([al + (o if axis == 0 else 0.0) for o in offs])
            y = np.concatenate([ar + (o if axis == 1 else 0.0) for o in offs])
            ok = self._feasible(x, y)
            flat_k = np.full(x.size, np.nan)
            sv = np.full(x.size, -1, dtype=np.int64)
            if np.any(ok):
                flat_k[ok], sv[ok] = self.ratio(x[ok], y[ok])
            kv = flat_k.reshape(len(offs), n)
            same = sv.reshape(len(offs), n) == sig0[None, :]
            central = _C4[1] @ kv[:4] / h
            back = -(_F4[1][0] * k0 + _F4[1][1:] @ kv[4:8]) / h
            fwd = (_F4[1][0] * k0 + _F4[1][1:] @ kv[8:12]) / h
            grads.append(np.where(same[:4].all(axis=0), central,
                                  np.where(same[8:12].all(axis=0), fwd,
                                           np.where(same[4:8].all(axis=0), back, np.nan))))
        return -(grads[0] * g[:, 1] - grads[1] * g[:, 0])

    def _feasible(self, x, y) -> np.ndarray:
        return self.loc.surrogate.feasible(x, y)

    def field(self, n: int = 61, a_max: float | None = None) -> Field:
        """The connection and curvature on an n x n grid from A = 0 to a_max (the feasible
        domain's extent along an axis, by default)."""
        if a_max is None:
            a_max = float(np.min(self.loc.shape.boundary_scale(np.array([1.0, 0.0]),
                                                               np.array([0.0, 1.0]))))
        top = a_max
        g = np.linspace(0.0, top * (1 - 1e-9), n)
        al, ar = (v.ravel() for v in np.meshgrid(g, g, indexing="ij"))
        inside = self._feasible(al, ar)
        om = np.full((al.size, 2), np.nan)
        kap = np.full(al.size, np.nan)
        rat = np.full(al.size, np.nan)
        sig = np.full(al.size, -1, dtype=np.int64)
        om[inside], sig[inside] = self.connection(al[inside], ar[inside])
        rat[inside] = self.ratio(al[inside], ar[inside])[0]
        kap[inside] = self.curvature(al[inside], ar[inside])
        return Field(g, g, om.reshape(n, n, 2), kap.reshape(n, n), rat.reshape(n, n),
                     sig.reshape(n, n), self.law.name)

    # -- loops -------------------------------------------------------------------------------
    def loop_integrals(self, vertices, direction=(1.0, -1.0)) -> LoopIntegrals:
        """The closed polygon through `vertices` ((M, 2), the first not repeated): its line
        integral (the solver's), and the area integral of the curvature plus the jump term,
        over chords along `direction` (module docstring; a switching curve parallel to the
        chords cannot be integrated across: the diagonal default is transversal to the
        friction switches, which run along the axes)."""
        p = np.asarray(vertices, float)
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3 or not np.all(np.isfinite(p)):
            raise ValueError("a loop needs at least three finite vertices, shape (M, 2)")
        legs = [Leg(float(i), float(i + 1), (float(p[i, 0]), float(p[i, 1])),
                    (float(p[(i + 1) % len(p), 0]), float(p[(i + 1) % len(p), 1])))
                for i in range(len(p))]
        per = self.loc.qs_legs(legs)
        line = sum(v for v, _ in per)
        line_err = sum(e for _, e in per)
        d = np.asarray(direction, float)
        d = d / np.hypot(*d)
        n = np.array([-d[1], d[0]])          # (s, w) right-handed: A = s d + w n
        sw = np.c_[p @ d, p @ n]
        chords = _Chords(self, sw, d, n)
        tau, wt, fine = embedded_gauss_legendre(self.nodes)
        edges = chords.w_breaks()
        w = np.concatenate([a + (b - a) * smoothstep(tau)
                            for a, b in zip(edges[:-1], edges[1:], strict=True)])
        ww = np.concatenate([(b - a) * wt for a, b in zip(edges[:-1], edges[1:], strict=True)])
        fw = np.tile(fine, edges.size - 1)
        inner, inner_err, jump, jump_err, by = chords.integrals(w)
        area = float(np.sum((ww * inner)[fw]))
        area_err = (abs(area - float(np.sum((ww * inner)[~fw])))
                    + float(np.sum(np.abs(ww * inner_err)[fw])))
        j = float(np.sum((ww * jump)[fw]))
        j_err = (abs(j - float(np.sum((ww * jump)[~fw])))
                 + float(np.sum(np.abs(ww * jump_err)[fw])))
        jumps = {k: float(np.sum((ww * v)[fw])) for k, v in by.items()}
        warn = [] if self.law.name == "viscous" else [UNVERIFIED.format(self.law.name)]
        return LoopIntegrals(line, line_err, area, area_err, j, j_err, jumps, warn)


class _Chords:
    """A polygon cut by the lines w = const (coordinates s along the chords, w across)."""

    def __init__(self, geo: Geometry, sw: np.ndarray, d: np.ndarray, n: np.ndarray):
        self.geo, self.sw, self.d, self.n = geo, sw, d, n
        self.nodes = geo.nodes

    def a_of(self, s, w) -> tuple[np.ndarray, np.ndarray]:
        s, w = np.asarray(s, float), np.asarray(w, float)
        return s * self.d[0] + w * self.n[0], s * self.d[1] + w * self.n[1]

    def intervals(self, w: float) -> list[tuple[float, float, int]]:
        """(s_lo, s_hi, winding) of the chord at w inside the polygon."""
        p = self.sw
        q = np.roll(p, -1, axis=0)
        cross = []
        for (s0, w0), (s1, w1) in zip(p, q, strict=True):
            if (w0 <= w < w1) or (w1 <= w < w0):
                cross.append((s0 + (w - w0) / (w1 - w0) * (s1 - s0), 1 if w1 > w0 else -1))
        cross.sort()
        out = []
        # winding of the interval left of a crossing: the signs of the crossings right of it
        signs = [c for _, c in cross]
        for k in range(len(cross) - 1):
            wind = sum(signs[k + 1:])
            if wind and cross[k + 1][0] > cross[k][0]:
                out.append((cross[k][0], cross[k + 1][0], wind))
        return out

    def switches(self, w: float, ivals) -> list[np.ndarray]:
        """The switches (s values) inside each interval of the chord at w."""
        if not ivals:
            return []
        legs = []
        for sa, sb, _ in ivals:
            a0, a1 = self.a_of([sa, sb], [w, w])
            legs.append(Leg(0.0, 1.0, (float(a0[0]), float(a1[0])),
                            (float(a0[1]), float(a1[1]))))
        found = self.geo.law.leg_switches(self.geo.loc, legs)
        return [sa + f * (sb - sa) for (sa, sb, _), f in zip(ivals, found, strict=True)]

    def count(self, w: float) -> int:
        iv = self.intervals(w)
        return sum(x.size for x in self.switches(w, iv)) + 1000 * len(iv)

    def w_breaks(self) -> np.ndarray:
        """The w range split at the vertices and wherever a chord's number of switches
        changes (a switching curve leaving through a side, or touching a chord), by bisection
        to 1e-12."""
        ws = np.unique(self.sw[:, 1])
        out = list(ws)
        for a, b in zip(ws[:-1], ws[1:], strict=True):
            grid = np.linspace(a, b, W_SCAN)
            inner = grid[1:-1]
            cnt = [self.count(x) for x in inner]
            for k in range(len(inner) - 1):
                if cnt[k] == cnt[k + 1]:
                    continue
                lo, hi = inner[k], inner[k + 1]
                while hi - lo > 1e-12 * max(1.0, abs(hi)):
                    mid = 0.5 * (lo + hi)
                    if self.count(mid) == cnt[k]:
                        lo = mid
                    else:
                        hi = mid
                out.append(0.5 * (lo + hi))
        return np.unique(out)

    def integrals(self, w: np.ndarray):
        """Per w: the winding-weighted int kappa ds along the chord (its error), the jump
        density sum wind [K]_(left - right) dDelta-lambda/dw along each switching curve (its
        error), and that density by switch."""
        geo = self.geo
        tau, wt, fine = embedded_gauss_legendre(self.nodes)
        rows_k, rows_s, rows_w, rows_f = [], [], [], []
        found = []   # (w index, s, winding, interval)
        for k, x in enumerate(w):
            iv = self.intervals(float(x))
            for (sa, sb, wind), sws in zip(iv, self.switches(float(x), iv), strict=True):
                for sj in sws:
                    found.append((k, float(sj), wind, (sa, sb)))
                ends = np.concatenate([[sa], sws, [sb]])
                for a, b in zip(ends[:-1], ends[1:], strict=True):
                    if b > a:
                        rows_k.append(np.full(tau.size, k))
                        rows_s.append(a + (b - a) * smoothstep(tau))
                        rows_w.append(wind * (b - a) * wt)
                        rows_f.append(fine)
        inner: np.ndarray = np.zeros(w.size)
        inner_err: np.ndarray = np.zeros(w.size)
        if rows_k:
            ku, sv = np.concatenate(rows_k), np.concatenate(rows_s)
            wv, fv = np.concatenate(rows_w), np.concatenate(rows_f)
            x, y = self.a_of(sv, w[ku])
            kap = geo.curvature(x, y)
            kap2 = geo.curvature(x, y, 2 * geo.step)
            # a node no stencil fits (within a few steps of two switches) counts as zero,
            # with the largest curvature of its chord in the error
            lost = np.isnan(kap)
            big = np.zeros(w.size)
            np.maximum.at(big, ku[~lost], np.abs(kap[~lost]))
            kap = np.where(lost, 0.0, kap)
            kap2 = np.where(np.isnan(kap2), kap, kap2)
            hi = np.bincount(ku[fv], (wv * kap)[fv], minlength=w.size)
            lo = np.bincount(ku[~fv], (wv * kap)[~fv], minlength=w.size)
            # fourth order: the h result's error is about (kappa_2h - kappa_h) / 15
            fd = np.bincount(ku[fv], np.abs(wv * (kap2 - kap))[fv], minlength=w.size) / 15
            miss = np.bincount(ku[fv & lost], np.abs(wv)[fv & lost], minlength=w.size) * big
            inner, inner_err = hi, np.abs(hi - lo) + fd + miss
        jump = np.zeros(w.size)
        jump_err = np.zeros(w.size)
        by: dict[str, np.ndarray] = {}
        for k, sj, wind, (sa, sb) in found:
            eps = JUMP_SIDE * (sb - sa)
            kk, ss = geo.ratio(*self.a_of([sj - eps, sj + eps], [w[k], w[k]]))
            dk = float(kk[0] - kk[1])                      # left minus right
            near = [self._near(sj, float(w[k]) + sign * DW, sb - sa) for sign in (1, -1)]
            if near[0] is None or near[1] is None:
                jump_err[k] += abs(dk) * 1.0   # a tangency: counted in the error, not the sum
                continue
            a_p = self.a_of([near[0], near[1]], [w[k] + DW, w[k] - DW])
            dl = geo.loc.surrogate.delta_lambda(*a_p)
            rate = float(dl[0] - dl[1]) / (2 * DW)
            jump[k] += wind * dk * rate
            jump_err[k] += abs(dk) * (1e-12 * (sb - sa) / DW + DW) * max(1.0, abs(rate))
            name = signature_change(int(ss[0]), int(ss[1]))
            by.setdefault(name, np.zeros(w.size))[k] += wind * dk * rate
        return inner, inner_err, jump, jump_err, by

    def _near(self, s: float, w: float, span: float) -> float | None:
        """The switch nearest s within 1e-3 of the chord's span on the chord at w (the same
        curve's: two curves closer than the curve moves in DW would be confused)."""
        half = 1e-3 * span
        a0, a1 = self.a_of([s - half, s + half], [w, w])
        leg = Leg(0.0, 1.0, (float(a0[0]), float(a1[0])), (float(a0[1]), float(a1[1])))
        if not np.all(self.geo.loc.surrogate.feasible(a0, a1)):
            return None
        f = s - half + self.geo.law.leg_switches(self.geo.loc, [leg])[0] * 2 * half
        return float(f[np.argmin(np.abs(f - s))]) if f.size else None
