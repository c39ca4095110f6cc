"""`inchworm-lab bench model`: speed against error for the model's computations.

Every row times one method and gives its maximum error against a reference computed in the
same run: the exact solver at half the quadrature step (self-convergence), an independent
peer (scipy.integrate.quad + brentq on the naive arclength), or a converged solve.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.integrate import quad
from scipy.optimize import brentq

from ..model.gait import Trapezoid
from ..model.locomotion import Locomotion
from ..model.params import RobotParams
from ..model.quadrature import tanh_sinh
from ..model.shape import ShapeModel
from ..store import load_surrogate


def _best(fn, repeat: int) -> float:
    """Best wall time of `repeat` calls (s): the least disturbed by a shared machine."""
    best = np.inf
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t)
    return best


def _peer_delta_lambda(model: ShapeModel, al: float, ar: float) -> float:
    """The textbook way: quad of sqrt(1 + f'^2) split at the bump ends, and brentq."""
    p = model.params

    def arclen(d):
        pts = sorted({0.0, d, p.sigma_min_cm, p.sigma_min_cm + d})
        return sum(quad(lambda s: np.sqrt(1.0 + model.slope(s, al, ar, d) ** 2), a, b,
                        epsabs=1e-13, epsrel=1e-13, limit=200)[0]
                   for a, b in zip(pts[:-1], pts[1:], strict=True) if b > a)

    return brentq(lambda d: arclen(d) - p.length_cm, 0.0, p.max_stretch_cm, xtol=1e-15)


def model_rows(params: RobotParams, quick: bool = False) -> list[dict]:
    rep = 3 if quick else 7
    rng = np.random.default_rng(0)
    model = ShapeModel.of(params)
    fine = ShapeModel._with_rule(params, tanh_sinh(0.5 * model.rule.step))
    sur = load_surrogate(params, 1e-9)
    rows = []

    def row(quantity, method, setting, seconds, per, err, ref):
        rows.append({"quantity": quantity, "method": method, "setting": setting,
                     "time_s": seconds, "per": per, "max_error_cm": err, "reference": ref})

    # points over the feasible domain, boundary included
    al, ar = sur.sample_domain(n_grid=9, n_random=200 if quick else 1000)
    n = al.size
    d_ref = fine.delta_lambda(al, ar)
    c_ref = fine.com_x(al, ar, d_ref)
    t = _best(lambda: model.delta_lambda(al, ar), rep)
    d = model.delta_lambda(al, ar)
    row("delta_lambda", "exact (tanh-sinh + regula falsi)", f"batch of {n}", t / n, "point",
        float(np.max(np.abs(d - d_ref))), "exact at half step")
    t = _best(lambda: model.delta_lambda(0.4, 0.3), rep * 10)
    row("delta_lambda", "exact", "one point", t, "point",
        float(abs(model.delta_lambda(0.4, 0.3) - fine.delta_lambda(0.4, 0.3))),
        "exact at half step")
    k = 3 if quick else 10
    idx = rng.choice(n, k, replace=False)
    t0 = time.perf_counter()
    peer = np.array([_peer_delta_lambda(model, al[i], ar[i]) for i in idx])
    t_peer = (time.perf_counter() - t0) / k
    row("delta_lambda", "peer: scipy quad + brentq", f"{k} points", t_peer, "point",
        float(np.max(np.abs(peer - d_ref[idx]))), "exact at half step")
    t = _best(lambda: model.com_x(al, ar, d), rep)
    row("com_x", "exact", f"batch of {n} (given delta-lambda)", t / n, "point",
        float(np.max(np.abs(model.com_x(al, ar, d) - c_ref))), "exact at half step")
    big = 20_000 if quick else 200_000
    bl = np.repeat(al, big // n + 1)[:big]
    br = np.repeat(ar, big // n + 1)[:big]
    t = _best(lambda: sur.evaluate(bl, br), rep)
    v = sur.evaluate(al, ar)
    row("delta_lambda+com_x", "surrogate (Chebyshev patches)", f"vectorised {big}", t / big,
        "point", float(max(np.max(np.abs(v[:, 0] - d_ref)), np.max(np.abs(v[:, 1] - c_ref)))),
        "exact at half step")
    t = _best(lambda: sur.evaluate(bl, br, gradient=True), rep)
    row("gradients", "surrogate", f"vectorised {big}", t / big, "point",
        (sur.report or sur.validate()).gradient_max_error["delta_lambda_cm"],
        "central differences of exact")

    loc = Locomotion(params, sur)
    gait = Trapezoid(amplitude=params.a_max_cm, fall_time_s=1.0).gait()
    qs_ref = Locomotion(params, sur, gl_nodes=64).quasi_static(gait).displacement_per_cycle_cm[0]
    t = _best(lambda: loc.quasi_static(gait), max(2, rep // 2))
    qs = loc.quasi_static(gait).displacement_per_cycle_cm[0]
    row("cycle", "quasi-static line integral", f"{loc.gl_nodes} Gauss nodes per piece", t,
        "cycle", abs(qs - qs_ref), "64 Gauss nodes")
    ref = loc.dynamic(gait, 2, rtol=1e-11, cheb_nodes=48).displacement_per_cycle_cm
    lsoda = Locomotion(params, sur, integrator="lsoda")
    for name, lo in (("RODAS4", loc), ("peer: scipy LSODA", lsoda)):
        for n in (1, 3):
            t = _best(lambda n=n, lo=lo: lo.dynamic(gait, n, rtol=1e-8), max(2, rep // 2)) / n
            dyn = lo.dynamic(gait, n, rtol=1e-8).displacement_per_cycle_cm
            row("cycle", f"dynamic ({name})",
                f"rtol 1e-8, {n} cycle{'s' * (n > 1)} incl. set-up", t, "cycle",
                abs(dyn[min(n, 2) - 1] - ref[min(n, 2) - 1]), "rtol 1e-11, 48 Chebyshev nodes")
    # the Coulomb-type law at identify's rtol: RODAS4 on the contact state's series against
    # LSODA on the exact force (the solver before it), on this gait and (not --quick) the
    # 4/2/2/12 s one
    cp = params.replace(friction_law="coulomb")
    c_loc, c_peer = Locomotion(cp, sur), Locomotion(cp, sur, integrator="lsoda")
    coulomb_gaits = [("", gait)] + ([] if quick else [
        ("the 4/2/2/12 s gait with a 2 s fall, ", Trapezoid(4, 2, 2, 12, 0.75, 2).gait())])
    for label, g in coulomb_gaits:
        coul_ref = c_peer.dynamic(g, 1, rtol=1e-10).displacement_per_cycle_cm[0]
        for name, lo in (("RODAS4, contact state as series", c_loc),
                         ("peer: scipy LSODA, every force exact", c_peer)):
            t = _best(lambda lo=lo, g=g: lo.dynamic(g, 1, rtol=1e-5), max(2, rep // 2))
            c_dyn = lo.dynamic(g, 1, rtol=1e-5).displacement_per_cycle_cm[0]
            row("cycle", f"Coulomb dynamic ({name})", f"{label}rtol 1e-5, 1 cycle", t,
                "cycle", abs(c_dyn - coul_ref), "LSODA, exact force, rtol 1e-10")
    amps = np.linspace(0.3, 1.0, 6 if quick else 20) * params.a_max_cm
    t0 = time.perf_counter()
    for a in amps:
        loc.quasi_static(Trapezoid(amplitude=a).gait())
    dt = time.perf_counter() - t0
    row("sweep", "quasi-static, amplitude sweep", f"{amps.size} gaits", dt / amps.size, "gait",
        float("nan"), "-")
    return rows
