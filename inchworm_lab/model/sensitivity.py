"""Displacement per cycle over the parameters the paper does not state.

The shape (and so the surrogate) does not depend on them, so one surrogate serves the grid.
"""

from __future__ import annotations

import itertools

from .gait import Gait
from .locomotion import Locomotion
from .params import RobotParams
from .surrogate import load_surrogate

F_GND_MM = (0.25, 0.5, 1.0, 2.0)
C_MIN_MM = (1.0, 2.0, 4.0)
RULES = ("contact-length", "tangent-angle")
#: mu read as g/(cm s) (CGS, scale 1) or as kg/(m s) = N s/m^2 (SI, 10 g/(cm s))
MU_UNITS = {"g/(cm s)": 1.0, "kg/(m s)": 10.0}


def sensitivity_grid(params: RobotParams, gait: Gait, cycles: int = 2, progress=None):
    sur = load_surrogate(params, 1e-9)
    rows = []
    combos = list(itertools.product(F_GND_MM, C_MIN_MM, RULES, MU_UNITS.items()))
    for f_gnd, c_min, rule, (unit, scale) in combos:
        p = params.replace(f_gnd_cm=f_gnd / 10, c_min_cm=c_min / 10, friction_rule=rule,
                           mu_high_g_per_cm_s=params.mu_high_g_per_cm_s * scale,
                           mu_low_g_per_cm_s=params.mu_low_g_per_cm_s * scale)
        loc = Locomotion(p, sur)
        qs = loc.quasi_static(gait).displacement_per_cycle_cm[0] * 10
        dyn = loc.dynamic(gait, cycles).displacement_per_cycle_cm[-1] * 10
        rows.append({"f_gnd_mm": f_gnd, "c_min_mm": c_min, "friction_rule": rule,
                     "mu_units": unit, "quasi_static_mm": qs, "dynamic_mm": dyn,
                     "dynamic_body_lengths": dyn / (p.length_cm * 10)})
        if progress:
            progress.advance()
    return rows


def run_sensitivity(args, params: RobotParams, gait: Gait, emit) -> int:
    from ..progress import Progress

    n = len(F_GND_MM) * len(C_MIN_MM) * len(RULES) * len(MU_UNITS)
    bar = Progress(n, "sensitivity", enabled=not args.quiet)
    rows = sensitivity_grid(params, gait, progress=bar)
    head = (f"{'f_GND mm':>8} {'c_min mm':>8} {'rule':>14} {'mu units':>9} "
            f"{'QS mm':>8} {'dyn mm':>8} {'dyn %L':>7}")
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['f_gnd_mm']:8.2f} {r['c_min_mm']:8.1f} {r['friction_rule']:>14} "
                     f"{r['mu_units']:>9} {r['quasi_static_mm']:8.3f} {r['dynamic_mm']:8.3f} "
                     f"{100 * r['dynamic_body_lengths']:7.2f}")
    lines.append("paper (Fig. 9, simulated): 10 mm = 12.0% of L; measured: 11.74 mm = 13.2%")
    emit(args, {"rows": rows, "paper_simulated_mm": 10.0, "paper_measured_mm": 11.74},
         "\n".join(lines))
    return 0
