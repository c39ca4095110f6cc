"""Certified fast surrogates for Delta-lambda(A) and CoM_x(A) and their gradients.

The feasible actuation domain {A >= 0 : Delta-lambda(A) >= 0} is covered by two charts:

* a Cartesian square [0, c]^2 around A = 0 (inside the domain), where polar coordinates would
  be singular for gradients;
* a polar band (u, theta), A = u R(theta) (cos theta, sin theta), u in [u0, 1], where R(theta)
  is the boundary radius, so u = 1 lands exactly on the feasibility boundary.

Each chart is tiled adaptively by tensor Chebyshev patches: a patch is fitted on its
Chebyshev-Lobatto grid of exact values and kept only if it matches the exact computation at
off-grid check points to a quarter of the tolerance; otherwise it is split along the worse axis.
Splitting concentrates patches where the functions are not smooth: at the boundary
(Delta-lambda ~ dist^(min(alpha,beta)-1+...)), and near the axes when an exponent is < 2.
After building, the whole surrogate is validated on a dense grid plus random points not used in
fitting; the measured maximum error is stored as the stated bound and must be <= tol.
"""

from __future__ import annotations

import hashlib
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.polynomial import chebyshev as C

from ..progress import SILENT, Progress
from . import kernels
from .params import RobotParams
from .shape import InfeasibleActuation, ShapeModel

log = logging.getLogger(__name__)

FORMAT_VERSION = 4
#: batches up to this size are evaluated point by point in compiled code
SMALL_BATCH = 16
#: outputs fitted, in order
OUTPUTS = ("delta_lambda_cm", "com_x_cm")


def _cheb_points(n: int) -> np.ndarray:
    """Chebyshev-Lobatto points on [-1, 1], increasing."""
    return -np.cos(np.pi * np.arange(n + 1) / n)


def _fit_values(vals: np.ndarray) -> np.ndarray:
    """Chebyshev coefficients from values on a Lobatto grid along axis 0 (exact interpolation)."""
    n = vals.shape[0] - 1
    # DCT-I by explicit matrix (small n): c_j = (2/n) sum'' v_k T_j(x_k)
    k = np.arange(n + 1)
    x = -np.cos(np.pi * k / n)
    t = np.cos(np.outer(np.arange(n + 1), np.arccos(x)))  # T_j(x_k)
    w = np.full(n + 1, 1.0)
    w[0] = w[-1] = 0.5
    coef = (2.0 / n) * (t * w) @ vals.reshape(n + 1, -1)
    coef[0] *= 0.5
    coef[-1] *= 0.5
    return coef.reshape(vals.shape)


@dataclass
class _Patch:
    x0: float
    x1: float
    y0: float
    y1: float
    coef: np.ndarray | None = None  # (n+1, n+1, n_out)
    err: float = np.inf


class Chart:
    """An adaptively tiled rectangle [x0,x1]x[y0,y1] of tensor Chebyshev patches."""

    def __init__(self, bounds, degree, patches):
        self.bounds = bounds
        self.degree = degree
        self.patches = patches  # list of _Patch
        self._index()

    def _index(self):
        # patches are leaves of a kd-tree; for fast lookup rasterise onto the finest grid of
        # all patch edges (a tensor grid of cells, each cell inside exactly one patch)
        xs = np.unique(np.concatenate([[p.x0, p.x1] for p in self.patches]))
        ys = np.unique(np.concatenate([[p.y0, p.y1] for p in self.patches]))
        self.xs, self.ys = xs, ys
        cell = np.full((len(xs) - 1, len(ys) - 1), -1, dtype=np.int64)
        for i, p in enumerate(self.patches):
            ix = slice(np.searchsorted(xs, p.x0), np.searchsorted(xs, p.x1))
            iy = slice(np.searchsorted(ys, p.y0), np.searchsorted(ys, p.y1))
            cell[ix, iy] = i
        assert (cell >= 0).all()
        self.cell = cell
        self.coef = np.stack([p.coef for p in self.patches])  # (P, n+1, n+1, n_out)
        self.box = np.array([[p.x0, p.x1, p.y0, p.y1] for p in self.patches])

    def locate(self, x, y):
        ix = np.clip(np.searchsorted(self.xs, x, side="right") - 1, 0, len(self.xs) - 2)
        iy = np.clip(np.searchsorted(self.ys, y, side="right") - 1, 0, len(self.ys) - 2)
        return self.cell[ix, iy]

    def evaluate(self, x, y, derivative: bool = False):
        """Values (N, n_out), and with derivative=True also d/dx and d/dy (N, n_out) each.

        Points are grouped by patch so each group is two small matrix products."""
        x, y = np.asarray(x, float).ravel(), np.asarray(y, float).ravel()
        pid = self.locate(x, y)
        n, n_out = self.degree, self.coef.shape[-1]
        val = np.empty((x.size, n_out))
        dx = np.empty_like(val)  # filled only with `derivative`
        dy = np.empty_like(val)
        order = np.argsort(pid, kind="stable")
        cuts = np.flatnonzero(np.diff(pid[order])) + 1
        for group in np.split(order, cuts):
            if group.size == 0:
                continue
            k = pid[group[0]]
            x0, x1, y0, y1 = self.box[k]
            hx, hy = 0.5 * (x1 - x0), 0.5 * (y1 - y0)
            tx = (x[group] - 0.5 * (x0 + x1)) / hx
            ty = (y[group] - 0.5 * (y0 + y1)) / hy
            coef = self.coef[k].reshape(n + 1, (n + 1) * n_out)
            bx = _cheb_basis(tx, n)  # (n+1, m), contiguous rows
            by = _cheb_basis(ty, n)
            cx = (bx.T @ coef).reshape(group.size, n + 1, n_out)  # summed over x modes
            val[group] = np.einsum("mjo,jm->mo", cx, by)
            if derivative:
                dcx = (_cheb_basis_derivative(tx, n).T @ coef).reshape(group.size, n + 1, n_out)
                dx[group] = np.einsum("mjo,jm->mo", dcx, by) / hx
                dy[group] = np.einsum("mjo,jm->mo", cx, _cheb_basis_derivative(ty, n)) / hy
        if not derivative:
            return val
        return val, dx, dy


    @property
    def kernel_data(self):
        """The chart as kernels.chart_point reads it (coef (P, n_out, n+1, n+1))."""
        if getattr(self, "_kernel_data", None) is None:
            self._kernel_data = kernels.ChartData(
                np.ascontiguousarray(self.xs, dtype=float),
                np.ascontiguousarray(self.ys, dtype=float),
                np.ascontiguousarray(self.cell, dtype=np.int64),
                np.ascontiguousarray(self.box, dtype=float),
                np.ascontiguousarray(self.coef.transpose(0, 3, 1, 2), dtype=float))
        return self._kernel_data


def _tail(coef: np.ndarray, axis: int) -> float:
    """Size of the two highest Chebyshev modes along `axis`: where the patch is under-resolved."""
    c = np.moveaxis(np.abs(coef), axis, 0)
    return float(c[-2:].max())


def _cheb_basis(t, n):
    """T_0..T_n at t (N,) -> (n+1, N), rows contiguous, by the three-term recurrence."""
    out = np.empty((n + 1, t.size))
    out[0] = 1.0
    if n >= 1:
        out[1] = t
    t2 = 2.0 * t
    for j in range(2, n + 1):
        np.multiply(t2, out[j - 1], out=out[j])
        out[j] -= out[j - 2]
    return out


def _cheb_basis_derivative(t, n):
    """T_j'(t) = j U_{j-1}(t) -> (n+1, N)."""
    out = np.zeros((n + 1, t.size))
    if n < 1:
        return out
    u = out[1:]  # u[j] = U_j, scaled by j + 1 at the end
    u[0] = 1.0
    t2 = 2.0 * t
    if n >= 2:
        u[1] = t2
    for j in range(2, n):
        np.multiply(t2, u[j - 1], out=u[j])
        u[j] -= u[j - 2]
    u *= np.arange(1, n + 1)[:, None]
    return out


class _Radius:
    """R(theta): the boundary radius, piecewise Chebyshev in theta (1-D, adaptive)."""

    def __init__(self, shape: ShapeModel, tol_rel: float, degree: int = 16):
        pieces = [(0.0, 0.25 * np.pi), (0.25 * np.pi, 0.5 * np.pi)]
        done = []
        nodes = 0.5 * (_cheb_points(degree) + 1.0)
        while pieces:
            a, b = pieces.pop()
            th = a + (b - a) * nodes
            r = _boundary_radius(shape, th)
            coef = C.chebfit(2 * nodes - 1, r, degree)
            chk = a + (b - a) * (np.arange(7) + 0.5) / 7
            rc = _boundary_radius(shape, chk)
            err = np.max(np.abs(C.chebval(2 * (chk - a) / (b - a) - 1, coef) - rc) / rc)
            if err <= tol_rel or b - a < 1e-9:
                done.append((a, b, coef))
            else:
                m = 0.5 * (a + b)
                pieces += [(a, m), (m, b)]
        done.sort()
        self.edges = np.array([d[0] for d in done] + [done[-1][1]])
        self.coef = np.stack([d[2] for d in done])
        self.degree = degree

    def __call__(self, theta, derivative: bool = False):
        i = np.clip(np.searchsorted(self.edges, theta, side="right") - 1, 0, len(self.coef) - 1)
        a, b = self.edges[i], self.edges[i + 1]
        t = 2 * (theta - a) / (b - a) - 1
        basis = _cheb_basis(np.atleast_1d(t), self.degree)
        r = np.einsum("jn,nj->n", basis, self.coef[i])
        if not derivative:
            return r
        d = np.einsum("jn,nj->n", _cheb_basis_derivative(np.atleast_1d(t), self.degree),
                      self.coef[i]) * 2 / (b - a)
        return r, d


def _boundary_radius(shape: ShapeModel, theta):
    c, s = np.cos(theta), np.sin(theta)
    return shape.boundary_scale(c, s)


@dataclass
class SurrogateReport:
    tol_cm: float
    max_error_cm: dict[str, float]
    gradient_max_error: dict[str, float]
    n_patches: int
    n_validation: int


class ShapeSurrogate:
    """Delta-lambda(A), CoM_x(A) (cm) and gradients, to a stated max error on the domain.

    Subclasses approximate other smooth functions of A on the same domain by overriding
    `outputs` and `_exact` (shape_fit.MarkerSurrogate: the markers' body-frame positions)."""

    #: where this surrogate is kept (set by load_or_build); derived surrogates go there too
    store: ArrayStore | None = None

    @property
    def outputs(self) -> tuple[str, ...]:
        return OUTPUTS

    def __init__(self, params: RobotParams, tol_cm: float = 1e-9, degree: int = 14,
                 shape: ShapeModel | None = None, progress: Progress = SILENT,
                 max_patches: int = 4000):
        self.params = params
        self.tol_cm = tol_cm
        self.degree = degree
        self.shape = shape or ShapeModel.of(params)
        self.max_patches = max_patches
        self.radius = _Radius(self.shape, tol_rel=1e-14)
        # inner Cartesian square: feasibility is monotone in each amplitude, so the square
        # [0, c]^2 is feasible when its corner is; take c at 80% of the diagonal boundary
        r45 = float(self.radius(np.array([0.25 * np.pi]))[0])
        self.c_square = 0.8 * r45 * np.cos(0.25 * np.pi)
        r_max = float(np.max(self.radius(np.linspace(0, 0.5 * np.pi, 257))))
        self.u0 = 0.9 * self.c_square / r_max
        task = progress.task(f"building the {type(self).__name__} (first run for this robot; "
                             "cached afterwards)", None, "patches")
        try:
            self.square = self._build((0.0, self.c_square, 0.0, self.c_square),
                                      self._cartesian, task)
            self.band = self._build((self.u0, 1.0, 0.0, 0.5 * np.pi), self._polar, task)
        finally:
            task.close()
        self.report: SurrogateReport | None = None

    # -- charts ------------------------------------------------------------------------------
    def _cartesian(self, x, y):
        return x, y

    def _polar(self, u, th):
        r = self.radius(th)
        # stay a hair inside the boundary so the exact solver never sees round-off outside
        u = np.minimum(u, 1.0 - 1e-15)
        return u * r * np.cos(th), u * r * np.sin(th)

    def _exact(self, al, ar):
        d = self.shape.delta_lambda(al, ar)
        return np.stack([d, self.shape.com_x(al, ar, d)], axis=-1)

    def _build(self, bounds, chart_map, task):
        n = self.degree
        grid = 0.5 * (_cheb_points(n) + 1.0)
        off = (np.arange(n) + 0.5) / n  # off the Lobatto grid: where interpolation errs most
        mid = 0.5 * (grid[n // 2] + grid[n // 2 + 1])
        shuffled = np.random.default_rng(12345).permutation(off)
        todo: list[_Patch] = [_Patch(*bounds)]
        done: list[_Patch] = []
        min_w = 1e-7 * (bounds[1] - bounds[0]), 1e-7 * (bounds[3] - bounds[2])
        while todo:
            if len(done) + len(todo) > self.max_patches:
                raise RuntimeError(
                    f"surrogate for tol={self.tol_cm:g} cm needs more than {self.max_patches} "
                    "patches; ask for a looser tolerance")
            p = todo.pop()
            wx, wy = p.x1 - p.x0, p.y1 - p.y0
            gx, gy = np.meshgrid(p.x0 + wx * grid, p.y0 + wy * grid, indexing="ij")
            vals = self._exact(*chart_map(gx.ravel(), gy.ravel())).reshape(n + 1, n + 1, -1)
            p.coef = _fit_values(_fit_values(vals).swapaxes(0, 1)).swapaxes(0, 1)
            one = Chart(bounds, n, [p])
            # three off-grid probes: a scattered set, a line along x and a line along y
            probes = [(p.x0 + wx * shuffled, p.y0 + wy * off),
                      (p.x0 + wx * off, np.full(n, p.y0 + wy * mid)),
                      (np.full(n, p.x0 + wx * mid), p.y0 + wy * off)]
            errs = [float(np.max(np.abs(one.evaluate(x, y) - self._exact(*chart_map(x, y)))))
                    for x, y in probes]
            p.err = max(errs)
            if p.err <= 0.25 * self.tol_cm or wx < min_w[0] or wy < min_w[1]:
                done.append(p)
            elif _tail(p.coef, 0) >= _tail(p.coef, 1):
                m = 0.5 * (p.x0 + p.x1)
                todo += [_Patch(p.x0, m, p.y0, p.y1), _Patch(m, p.x1, p.y0, p.y1)]
            else:
                m = 0.5 * (p.y0 + p.y1)
                todo += [_Patch(p.x0, p.x1, p.y0, m), _Patch(p.x0, p.x1, m, p.y1)]
            task.update(len(done), len(done) + len(todo))
        return Chart(bounds, n, done)

    # -- evaluation ------------------------------------------------------------------------
    def feasible(self, a_left, a_right) -> np.ndarray:
        """Whether each A (finite, >= 0) lies in the surrogate's domain, the feasible shapes."""
        al, ar = np.broadcast_arrays(np.asarray(a_left, float), np.asarray(a_right, float))
        ok = np.isfinite(al) & np.isfinite(ar) & (al >= 0) & (ar >= 0)
        out = np.zeros(al.shape, bool)
        sq, u, _ = self._coords(al[ok], ar[ok])
        out[ok] = sq | (u <= 1.0 + 1e-12)
        return out

    def _coords(self, al, ar):
        """Chart membership and chart coordinates of actuation points."""
        in_square = (al <= self.c_square) & (ar <= self.c_square)
        th = np.arctan2(ar, al)
        rr = np.hypot(al, ar)
        with np.errstate(invalid="ignore", divide="ignore"):
            u = rr / self.radius(th)
        return in_square, u, th

    def evaluate(self, a_left, a_right, gradient: bool = False):
        """(Delta-lambda, CoM_x) in cm, shape (..., 2); with gradient=True also d/dA_L and
        d/dA_R of both, each (..., 2). Raises InfeasibleActuation outside the domain."""
        al, ar = np.broadcast_arrays(np.asarray(a_left, float), np.asarray(a_right, float))
        shape = al.shape
        al, ar = al.ravel(), ar.ravel()
        if np.any(al < 0) or np.any(ar < 0) or not np.all(np.isfinite(al + ar)):
            raise InfeasibleActuation("actuation amplitudes must be finite and >= 0")
        m = len(self.outputs)
        if al.size <= SMALL_BATCH:
            bad, res = kernels.surrogate_batch(self.kernel_data, np.ascontiguousarray(al),
                                               np.ascontiguousarray(ar), gradient, m)
            if bad >= 0:
                self.shape.delta_lambda(al[bad], ar[bad])  # raises with the boundary named
                raise InfeasibleActuation(f"A=({al[bad]}, {ar[bad]}) lies outside the "
                                          "surrogate")
            out = res[:, :m].reshape(*shape, m)
            if not gradient:
                return out
            return (out, res[:, m:2 * m].reshape(out.shape),
                    res[:, 2 * m:].reshape(out.shape))
        sq, u, th = self._coords(al, ar)
        outside = ~sq & (u > 1.0 + 1e-12)
        if np.any(outside):
            i = int(np.argmax(outside))
            self.shape.delta_lambda(al[i], ar[i])  # raises with the boundary named
            raise InfeasibleActuation(f"A=({al[i]}, {ar[i]}) lies outside the surrogate")
        u = np.minimum(u, 1.0)
        val = np.empty((al.size, len(self.outputs)))
        dl = np.empty_like(val)
        dr = np.empty_like(val)
        for mask, chart, cx, cy in ((sq, self.square, al, ar), (~sq, self.band, u, th)):
            if not np.any(mask):
                continue
            if not gradient:
                val[mask] = chart.evaluate(cx[mask], cy[mask])
                continue
            v, dx, dy = chart.evaluate(cx[mask], cy[mask], derivative=True)
            val[mask] = v
            if chart is self.square:
                dl[mask], dr[mask] = dx, dy
            else:  # chain rule through A = u R(th) (cos th, sin th)
                t = th[mask]
                r, rp = self.radius(t, derivative=True)
                uu = u[mask]
                c, s = np.cos(t), np.sin(t)
                # J = dA/d(u, th) = [[r c, uu (rp c - r s)], [r s, uu (rp s + r c)]]
                j11, j12 = r * c, uu * (rp * c - r * s)
                j21, j22 = r * s, uu * (rp * s + r * c)
                det = j11 * j22 - j12 * j21
                # grad_A = J^-T grad_(u, th)
                dl[mask] = (j22[:, None] * dx - j21[:, None] * dy) / det[:, None]
                dr[mask] = (-j12[:, None] * dx + j11[:, None] * dy) / det[:, None]
        out = val.reshape(*shape, len(self.outputs))
        if not gradient:
            return out
        return out, dl.reshape(out.shape), dr.reshape(out.shape)

    @property
    def kernel_data(self):
        """The surrogate as compiled loops read it (kernels.surrogate_point evaluates one
        point; this class's own evaluate groups a batch by patch into matrix products)."""
        if getattr(self, "_kernel_data", None) is None:
            self._kernel_data = kernels.SurrogateData(
                float(self.c_square), self.square.kernel_data, self.band.kernel_data,
                np.ascontiguousarray(self.radius.edges, dtype=float),
                np.ascontiguousarray(self.radius.coef, dtype=float))
        return self._kernel_data

    def delta_lambda(self, a_left, a_right):
        return self.evaluate(a_left, a_right)[..., 0]

    def com_x(self, a_left, a_right):
        return self.evaluate(a_left, a_right)[..., 1]

    # -- validation ----------------------------------------------------------------------
    def sample_domain(self, n_grid: int = 41, n_random: int = 2000, seed: int = 7):
        """Validation points: a dense polar grid reaching the boundary (u = 1 included), the
        axes, A = 0, and uniform random points of the feasible region."""
        u = np.linspace(0.0, 1.0, n_grid)
        th = np.linspace(0.0, 0.5 * np.pi, n_grid)
        U, T = np.meshgrid(u, th, indexing="ij")
        rng = np.random.default_rng(seed)
        ur = np.sqrt(rng.random(n_random))
        tr = rng.random(n_random) * 0.5 * np.pi
        U = np.concatenate([U.ravel(), ur])
        T = np.concatenate([T.ravel(), tr])
        r = self.radius(T) * (1.0 - 1e-15)
        return U * r * np.cos(T), U * r * np.sin(T)

    def validate(self, n_grid: int = 41, n_random: int = 2000) -> SurrogateReport:
        al, ar = self.sample_domain(n_grid, n_random)
        ex = self._exact(al, ar)
        approx, gl, gr = self.evaluate(al, ar, gradient=True)
        err = np.max(np.abs(approx - ex), axis=0)
        # gradients against central differences of the exact functions (h = 1e-5, away
        # from the boundary so both stencil points are feasible); FD error ~1e-9
        h = 1e-5
        keep = np.hypot(al, ar) < 0.97 * self.radius(np.arctan2(ar, al))
        keep &= (al > h) & (ar > h)
        a1, a2 = al[keep], ar[keep]
        fd_l = (self._exact(a1 + h, a2) - self._exact(a1 - h, a2)) / (2 * h)
        fd_r = (self._exact(a1, a2 + h) - self._exact(a1, a2 - h)) / (2 * h)
        gerr = np.maximum(np.max(np.abs(gl[keep] - fd_l), axis=0),
                          np.max(np.abs(gr[keep] - fd_r), axis=0))
        self.report = SurrogateReport(
            tol_cm=self.tol_cm,
            max_error_cm={k: float(v) for k, v in zip(self.outputs, err, strict=True)},
            gradient_max_error={k: float(v) for k, v in zip(self.outputs, gerr, strict=True)},
            n_patches=len(self.square.patches) + len(self.band.patches),
            n_validation=al.size,
        )
        return self.report

    @property
    def max_error_cm(self) -> float:
        """The stated bound: the validated maximum error of the values (cm)."""
        rep = self.report or self.validate()
        return max(rep.max_error_cm.values())


# -- where built surrogates are kept -----------------------------------------------------------
class ArrayStore(Protocol):
    """Where built surrogates are kept between uses, as named arrays under a key. The model
    does no file I/O: the disk cache (`inchworm_lab.store.NpzStore`) is handed in by the
    layers above; without one, a process keeps what it built in memory."""

    def load(self, key: str) -> Mapping[str, np.ndarray] | None:
        """The arrays saved under `key`, or None (absent, or unreadable: then rebuilt)."""

    def save(self, key: str, arrays: dict[str, np.ndarray]) -> None: ...


class MemoryStore:
    """Surrogates built in this process, kept for its lifetime (no file I/O)."""

    def __init__(self) -> None:
        self._arrays: dict[str, dict[str, np.ndarray]] = {}

    def load(self, key: str) -> Mapping[str, np.ndarray] | None:
        return self._arrays.get(key)

    def save(self, key: str, arrays: dict[str, np.ndarray]) -> None:
        self._arrays[key] = {k: np.array(v, copy=True) for k, v in arrays.items()}


#: the default store: what this process built, in memory
MEMORY = MemoryStore()


def cache_key(cls, params: RobotParams, tol_cm: float, degree: int, tag: str = "") -> str:
    """A stable key of everything a surrogate depends on (format, class, shape, tolerance)."""
    key = f"{FORMAT_VERSION}|{cls.__name__}|{params.cache_key()}|{tol_cm!r}|{degree}|{tag}"
    return hashlib.sha256(key.encode()).hexdigest()[:16]


def to_arrays(sur: ShapeSurrogate) -> dict[str, np.ndarray]:
    """A surrogate as named arrays (what a store keeps)."""
    rep = sur.report or sur.validate()
    arrays: dict[str, np.ndarray] = {
        "meta": np.array([sur.tol_cm, sur.degree, sur.c_square, sur.u0]),
        "outputs": np.array(sur.outputs),
        "radius_edges": sur.radius.edges, "radius_coef": sur.radius.coef,
        "report": np.array([rep.max_error_cm[k] for k in sur.outputs]
                           + [rep.gradient_max_error[k] for k in sur.outputs]
                           + [float(rep.n_validation)]),
    }
    for name, chart in (("square", sur.square), ("band", sur.band)):
        arrays[f"{name}_bounds"] = np.array(chart.bounds)
        arrays[f"{name}_box"] = chart.box
        arrays[f"{name}_coef"] = chart.coef
        arrays[f"{name}_err"] = np.array([p.err for p in chart.patches])
    return arrays


def from_arrays(cls, params: RobotParams, z: Mapping[str, np.ndarray], shape: ShapeModel,
                **attrs) -> ShapeSurrogate:
    """The surrogate `to_arrays` gave (KeyError or ValueError if the arrays are not one)."""
    sur = object.__new__(cls)
    tol, degree, c_square, u0 = z["meta"]
    sur.params, sur.tol_cm, sur.degree = params, float(tol), int(degree)
    sur.shape, sur.max_patches = shape, 0
    sur.c_square, sur.u0 = float(c_square), float(u0)
    for k, v in attrs.items():
        setattr(sur, k, v)
    names = tuple(str(v) for v in z["outputs"])
    if names != tuple(sur.outputs):
        raise ValueError(f"cached outputs {names} are not {tuple(sur.outputs)}")
    rad = object.__new__(_Radius)
    rad.edges, rad.coef = z["radius_edges"], z["radius_coef"]
    rad.degree = rad.coef.shape[1] - 1
    sur.radius = rad
    for name in ("square", "band"):
        patches = [_Patch(float(b[0]), float(b[1]), float(b[2]), float(b[3]), coef=c,
                          err=float(e)) for b, c, e in
                   zip(z[f"{name}_box"], z[f"{name}_coef"], z[f"{name}_err"], strict=True)]
        setattr(sur, name, Chart(tuple(z[f"{name}_bounds"]), sur.degree, patches))
    r = z["report"]
    n = len(names)
    sur.report = SurrogateReport(sur.tol_cm,
                                 {k: float(v) for k, v in zip(names, r[:n], strict=True)},
                                 {k: float(v) for k, v in
                                  zip(names, r[n:2 * n], strict=True)},
                                 len(sur.square.patches) + len(sur.band.patches),
                                 int(r[-1]))
    return sur


def load_surrogate(params: RobotParams, tol_cm: float = 1e-9, degree: int = 14,
                   store: ArrayStore | None = MEMORY, progress: Progress = SILENT
                   ) -> ShapeSurrogate:
    """The surrogate for `params` at `tol_cm`, from `store` when it holds one; a new one is
    built, validated (its measured bound must be <= tol_cm) and saved there (store None:
    always built)."""
    shape = ShapeModel.of(params)
    return load_or_build(ShapeSurrogate, params, tol_cm, degree, store, progress, shape=shape)


def load_or_build(cls, params: RobotParams, tol_cm: float, degree: int,
                  store: ArrayStore | None = MEMORY, progress: Progress = SILENT, tag: str = "",
                  **attrs):
    """A surrogate of class `cls` (constructor cls(params, tol_cm, degree, progress=...,
    **attrs)) from `store` under `tag`, or built, validated and saved there. The surrogate
    remembers its store, so the ones derived from it (the markers') are kept beside it."""
    key = cache_key(cls, params, tol_cm, degree, tag)
    if store is not None:
        arrays = store.load(key)
        if arrays is not None:
            try:
                rest = {k: v for k, v in attrs.items() if k != "shape"}
                sur = from_arrays(cls, params, arrays, attrs.get("shape") or
                                  ShapeModel.of(params), **rest)
                sur.store = store
                return sur
            except (KeyError, ValueError, IndexError) as exc:
                log.warning("ignoring a malformed cached surrogate %s: %s", key, exc)
    sur = cls(params, tol_cm, degree, progress=progress, **attrs)
    rep = sur.validate()
    worst = max(rep.max_error_cm.values())
    if worst > tol_cm:
        raise RuntimeError(f"surrogate validation failed: max error {worst:.3g} cm exceeds the "
                           f"requested {tol_cm:.3g} cm; please report this parameter set")
    if store is not None:
        store.save(key, to_arrays(sur))
        sur.store = store
    return sur
