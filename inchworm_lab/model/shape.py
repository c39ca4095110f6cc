"""The beta-bump body shape (paper eqs. 1-6) and the arclength constraint giving Delta-lambda(A).

Body frame: the left foot at sigma = 0, the right foot at S = sigma_min + Delta-lambda, sigma the
abscissa along the feet line (cm). Each actuator raises one beta bump of support sigma_min:

    f_L(sigma) = A_L * b(sigma / sigma_min)               on [0, sigma_min]
    f_R(sigma) = A_R * b((S - sigma) / sigma_min)          on [Delta-lambda, S]

with b(x) = x**(alpha-1) (1-x)**(beta-1) / B(alpha, beta): the right bump is the left one flipped
left-right and shifted by Delta-lambda, so each foot sees the x**(alpha-1) end of its own bump.
Delta-lambda is the root of  S + E(Delta-lambda; A) = L,  where the arclength excess

    E = integral_0^S ( sqrt(1 + f'^2) - 1 ) dsigma = integral f'^2 / (1 + sqrt(1 + f'^2))

is computed in that cancellation-free form (a naive arclength minus chord loses everything
for tiny A). All functions take arrays of shapes and are vectorised over them.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import beta as beta_fn

from ..errors import InchwormError
from .params import RobotParams
from .quadrature import UnitRule, tanh_sinh
from .roots import bracketed_root

#: Absolute tolerance (cm) of the Delta-lambda root and of the feasibility test.
ROOT_TOL_CM = 1e-14


class InfeasibleActuation(InchwormError, ValueError):
    """An actuation for which no shape of body length L exists (Delta-lambda would be < 0)."""


def as_actuation(a_left: object, a_right: object) -> tuple[np.ndarray, np.ndarray]:
    """Broadcast amplitudes to float arrays and reject negative or non-finite values."""
    al, ar = np.broadcast_arrays(np.asarray(a_left, dtype=float), np.asarray(a_right, dtype=float))
    if not (np.all(np.isfinite(al)) and np.all(np.isfinite(ar))):
        raise InfeasibleActuation("actuation amplitudes must be finite")
    if np.any(al < 0) or np.any(ar < 0):
        raise InfeasibleActuation(
            "actuation amplitudes must be >= 0: an SMA only contracts, so a bump never "
            "presses into the ground"
        )
    return al, ar


def _excess_of_slope(slope: np.ndarray) -> np.ndarray:
    """sqrt(1 + s^2) - 1 = s * s / (1 + sqrt(1 + s^2)), free of cancellation for small s.

    The ratio is formed from s clipped at 1e150 (where it equals 1 to double precision), so
    s*s never overflows; np.hypot would do the same but is ~6x slower.
    """
    s = np.abs(slope)
    sc = np.minimum(s, 1e150)
    return s * (sc / (1.0 + np.sqrt(1.0 + sc * sc)))


@dataclass(frozen=True)
class ShapeModel:
    """Exact (quadrature-to-round-off) shape computations for one robot.

    Use `ShapeModel.of(params)`, which picks the quadrature step by self-convergence.
    """

    params: RobotParams
    rule: UnitRule
    #: b'(x) at the rule's nodes across one bump, x measured from the bump's foot end
    unit_slope: np.ndarray
    #: (from_left ** (beta - 2), from_right ** (beta - 2)) at the rule's nodes
    inner_pow: tuple[np.ndarray, np.ndarray]

    @classmethod
    def of(cls, params: RobotParams, step: float | None = None) -> ShapeModel:
        if step is not None:
            return cls._with_rule(params, tanh_sinh(step))
        return _auto_model(params)

    @classmethod
    def _with_rule(cls, params: RobotParams, rule: UnitRule) -> ShapeModel:
        g = _bump_slope(params, rule.from_left, rule.from_right)
        inner = (rule.from_left ** (params.beta - 2.0), rule.from_right ** (params.beta - 2.0))
        for arr in (g, *inner):
            arr.setflags(write=False)
        return cls(params, rule, g, inner)

    # -- the bump and its slope ------------------------------------------------------------
    @property
    def norm(self) -> float:
        """1 / B(alpha, beta): the beta density normalisation (paper eq. 3)."""
        return _norm(self.params)

    def bump(self, x: np.ndarray, xc: np.ndarray) -> np.ndarray:
        """b(x) with xc = 1 - x supplied exactly."""
        p = self.params
        return self.norm * np.power(x, p.alpha - 1.0) * np.power(xc, p.beta - 1.0)

    def bump_slope(self, x: np.ndarray, xc: np.ndarray) -> np.ndarray:
        """db/dx = x**(a-2) (1-x)**(b-2) ((a-1)(1-x) - (b-1) x) / B, xc = 1 - x exact."""
        return _bump_slope(self.params, x, xc)

    def _bump_coords(self, sigma, a_left, a_right, delta):
        """Each bump's coordinate x and 1 - x at sigma (clipped to [0, 1]), its support mask,
        and the amplitudes, all broadcast together."""
        sm = self.params.sigma_min_cm
        sigma = np.asarray(sigma, dtype=float)
        al, ar, d = (np.asarray(v, dtype=float) for v in (a_left, a_right, delta))
        s_end = sm + d
        left = (np.clip(sigma / sm, 0, 1), np.clip((sm - sigma) / sm, 0, 1),
                (sigma >= 0) & (sigma <= sm))
        right = (np.clip((s_end - sigma) / sm, 0, 1), np.clip((sigma - d) / sm, 0, 1),
                 (sigma >= d) & (sigma <= s_end))
        return al, ar, left, right

    def height(self, sigma: np.ndarray, a_left, a_right, delta) -> np.ndarray:
        """f(sigma; A) (cm) for shapes broadcast against sigma (eq. 6)."""
        al, ar, (xl, xlc, in_l), (xr, xrc, in_r) = self._bump_coords(sigma, a_left, a_right,
                                                                      delta)
        return (np.where(in_l, al * self.bump(xl, xlc), 0.0)
                + np.where(in_r, ar * self.bump(xr, xrc), 0.0))

    def slope(self, sigma: np.ndarray, a_left, a_right, delta) -> np.ndarray:
        """f'(sigma; A) for shapes broadcast against sigma (inf where a slope is unbounded)."""
        al, ar, (xl, xlc, in_l), (xr, xrc, in_r) = self._bump_coords(sigma, a_left, a_right,
                                                                      delta)
        gl, gr = self.bump_slope(xl, xlc), self.bump_slope(xr, xrc)
        with np.errstate(invalid="ignore"):
            return (np.where(in_l & (al > 0), al * gl, 0.0)
                    - np.where(in_r & (ar > 0), ar * gr, 0.0)) / self.params.sigma_min_cm

    # -- arclength excess ----------------------------------------------------------------
    def single_excess(self, a, moment: bool = False):
        """Arclength excess of one bump alone, E_1(a) (cm), and optionally its moment about
        the bump's own foot, integral x sigma_min (sqrt(1+f'^2) - 1) dsigma (cm^2)."""
        a = np.asarray(a, dtype=float)[..., None]
        sm = self.params.sigma_min_cm
        e = self.rule.weight * _excess_of_slope(a * self.unit_slope / sm)
        total = sm * np.sum(e, axis=-1)
        if not moment:
            return total
        return total, sm * sm * np.sum(e * self.rule.from_left, axis=-1)

    def overlap_excess(self, a_left, a_right, delta, moment: bool = False):
        """I(delta; A): what the overlap of the bumps adds to E_L + E_R (usually < 0, since
        the descending left bump and the rising right bump cancel slopes), and its moment.

        Integrated over [delta, sigma_min], where every singular point is an interval end;
        all node distances to the bump ends are sums of non-negative terms.
        """
        sm = self.params.sigma_min_cm
        al, ar, d = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in
                                          (a_left, a_right, delta)))
        al, ar, d = (v[..., None] for v in (al, ar, d))
        width = np.maximum(sm - d, 0.0)
        r = self.rule
        p = self.params
        u = width / sm
        dl, dr = width * r.from_left, width * r.from_right
        # In the overlap the left bump's inner-end distance is u * from_right and the right
        # bump's is u * from_left, so (1 - x)^(beta - 2) = u^(beta-2) * (node power), with the
        # node powers precomputed; only the foot-end factors need a pow per node.
        x_l, xc_l = (d + dl) / sm, u * r.from_right
        x_r, xc_r = (d + dr) / sm, u * r.from_left
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
            ub = np.power(u, p.beta - 2.0) * (self.norm / sm)
            gl = ((p.alpha - 1.0) * xc_l - (p.beta - 1.0) * x_l) * (ub * self.inner_pow[1])
            gr = ((p.alpha - 1.0) * xc_r - (p.beta - 1.0) * x_r) * (ub * self.inner_pow[0])
            if p.alpha != 2.0:
                gl = gl * np.power(x_l, p.alpha - 2.0)
                gr = gr * np.power(x_r, p.alpha - 2.0)
            # no overlap (width 0, when L - sigma_min exceeds sigma_min) gives 0 * inf here:
            # masked to 0 below
            sl, sr = al * gl, ar * gr
            inter = _excess_of_slope(sl - sr) - _excess_of_slope(sl) - _excess_of_slope(sr)
        inter = np.where((width > 0) & (al > 0) & (ar > 0), inter, 0.0)
        total = np.sum(r.weight * inter, axis=-1) * width[..., 0]
        if not moment:
            return total
        return total, np.sum(r.weight * inter * (d + dl), axis=-1) * width[..., 0]

    def excess(self, a_left, a_right, delta, moment: bool = False):
        """E(delta; A) = arclength - chord over [0, S] (cm), optionally with the excess moment
        M = integral sigma (sqrt(1+f'^2) - 1) dsigma (cm^2). Shapes broadcast; delta >= 0.

        E = E_1(A_L) + E_1(A_R) + I(delta): the single-bump parts use fixed, precomputed
        slopes; only the overlap term depends on delta.
        """
        d = np.asarray(delta, dtype=float)
        if not moment:
            return (self.single_excess(a_left) + self.single_excess(a_right)
                    + self.overlap_excess(a_left, a_right, d))
        el, ml = self.single_excess(a_left, moment=True)
        er, mr = self.single_excess(a_right, moment=True)
        ei, mi = self.overlap_excess(a_left, a_right, d, moment=True)
        s_end = self.params.sigma_min_cm + d
        # the right bump's moment about the left foot: sigma = S - x sigma_min
        return el + er + ei, ml + (s_end * er - mr) + mi

    def residual(self, a_left, a_right, delta) -> np.ndarray:
        """g(delta) = S + E(delta; A) - L: the arclength constraint (zero at the solution)."""
        p = self.params
        return (np.asarray(delta) - p.max_stretch_cm) + self.excess(a_left, a_right, delta)

    # -- feasibility -----------------------------------------------------------------------
    def boundary_scale(self, a_left, a_right) -> np.ndarray:
        """t* such that t* * A lies on the feasibility boundary (Delta-lambda = 0).

        E(0; tA) grows strictly with t, so the root is unique; inf for A = (0, 0).
        """
        al, ar = as_actuation(a_left, a_right)
        al, ar = np.atleast_1d(al).astype(float), np.atleast_1d(ar).astype(float)
        out = np.full(al.shape, np.inf)
        nz = (al > 0) | (ar > 0)
        if not np.any(nz):
            return out.reshape(np.shape(a_left)) if np.ndim(a_left) else out
        bl, br = al[nz], ar[nz]

        def g(t, idx=slice(None)):
            return self.residual(t * bl[idx], t * br[idx], 0.0)

        lo = np.zeros(bl.shape)
        hi = np.ones(bl.shape)
        while np.any(grow := g(hi) < 0):
            lo = np.where(grow, hi, lo)
            hi = np.where(grow, 2.0 * hi, hi)
        out[nz] = bracketed_root(g, lo, hi, -self.params.max_stretch_cm, g(hi), xtol=1e-15)
        return out

    @property
    def shape(self) -> ShapeModel:
        """The model itself: the exact model is a shape source (shape_fit.ShapeSource) as a
        certified surrogate is, whose `shape` is the model it approximates."""
        return self

    # -- Delta-lambda ------------------------------------------------------------------------
    def delta_lambda(self, a_left, a_right) -> np.ndarray:
        """Delta-lambda(A) (cm): the feet offset beyond sigma_min that keeps the arclength L.

        Raises InfeasibleActuation, naming the boundary along A's direction, where no
        Delta-lambda >= 0 exists.
        """
        al, ar = as_actuation(a_left, a_right)
        shape = al.shape
        al, ar = np.atleast_1d(al).ravel(), np.atleast_1d(ar).ravel()
        p = self.params
        g0 = self.residual(al, ar, 0.0)
        bad = g0 > ROOT_TOL_CM
        if np.any(bad):
            i = int(np.argmax(bad))
            t = float(self.boundary_scale(al[i], ar[i])[0])
            raise InfeasibleActuation(
                f"actuation A=({al[i]:.6g}, {ar[i]:.6g}) is infeasible: the two bumps fully "
                f"overlapped already need {10 * g0[i]:.3g} mm more arclength than the body's "
                f"{p.length_cm:g} cm. Along this direction the feasible region ends at "
                f"A=({t * al[i]:.6g}, {t * ar[i]:.6g}), {100 * (1 - t):.3g}% below the "
                f"requested amplitude."
            )
        # g(d) = d - (L - sigma_min) + E_1(A_L) + E_1(A_R) + I(d): only I depends on d
        base = self.single_excess(al) + self.single_excess(ar) - p.max_stretch_cm

        def g(d, i):
            return d + base[i] + self.overlap_excess(al[i], ar[i], d)

        top = np.full_like(al, p.max_stretch_cm)
        g_top = base + p.max_stretch_cm + self.overlap_excess(al, ar, top)
        root = bracketed_root(g, np.zeros_like(al), top, np.minimum(g0, 0.0), g_top,
                               xtol=ROOT_TOL_CM)
        root = np.where(g0 >= 0, 0.0, root)
        return root.reshape(shape)

    def com_x(self, a_left, a_right, delta=None) -> np.ndarray:
        """CoM_x (cm) in the left-foot frame: integral sigma rho / integral rho (eq. 11).

        The mass integral is S + E (= L at the solved Delta-lambda), the moment S^2/2 + M.
        """
        al, ar = as_actuation(a_left, a_right)
        d = self.delta_lambda(al, ar) if delta is None else np.asarray(delta, dtype=float)
        e, m = self.excess(al, ar, d, moment=True)
        s_end = self.params.sigma_min_cm + d
        return (0.5 * s_end * s_end + m) / (s_end + e)


def _norm(p: RobotParams) -> float:
    return 1.0 / float(beta_fn(p.alpha, p.beta))


def _bump_slope(p: RobotParams, x: np.ndarray, xc: np.ndarray) -> np.ndarray:
    """db/dx with xc = 1 - x exact; an exponent of exactly 0 (alpha or beta = 2) skips pow."""
    ea, eb = p.alpha - 2.0, p.beta - 2.0
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        g = _norm(p) * ((p.alpha - 1.0) * xc - (p.beta - 1.0) * x)
        if ea != 0.0:
            g = g * np.power(x, ea)
        if eb != 0.0:
            g = g * np.power(xc, eb)
    return g


def _auto_model(params: RobotParams) -> ShapeModel:
    """The coarsest tanh-sinh step whose Delta-lambda and CoM_x agree with the next finer
    step to 2e-14 cm (the root tolerance) at probe shapes spread over the feasible domain,
    the boundary included."""
    steps = (1 / 6, 1 / 8, 1 / 12, 1 / 16, 1 / 24, 1 / 32, 1 / 48)
    models = [ShapeModel._with_rule(params, tanh_sinh(h)) for h in steps]
    finest = models[-1]
    a = params.a_max_cm
    t = finest.boundary_scale([1.0, 1.0, 0.2, 1.0], [1.0, 0.3, 1.0, 0.0])
    al = np.concatenate([[0.3 * a, 1e-3 * a, 0.9 * a], t * np.array([1.0, 1.0, 0.2, 1.0])])
    ar = np.concatenate([[0.6 * a, 1e-3 * a, 0.9 * a], t * np.array([1.0, 0.3, 1.0, 0.0])])
    al, ar = al * (1 - 1e-12), ar * (1 - 1e-12)
    ref = None
    for model_i, model_next in zip(models[:-1], models[1:], strict=True):
        try:
            di = model_i.delta_lambda(al, ar)
            dn = model_next.delta_lambda(al, ar) if ref is None else ref
            ci = model_i.com_x(al, ar, di)
            cn = model_next.com_x(al, ar, dn)
        except InfeasibleActuation:
            continue
        if max(np.max(np.abs(di - dn)), np.max(np.abs(ci - cn))) <= 2 * ROOT_TOL_CM:
            return model_i
    return finest
