"""Displacement per cycle over the parameters the paper does not state.

The shape (and so the surrogate) does not depend on them, so one surrogate serves the grid.
"""

from __future__ import annotations

import functools
import itertools
from dataclasses import dataclass

from ..model.gait import Gait
from ..model.locomotion import Locomotion
from ..model.params import RobotParams
from ..progress import SILENT, Progress
from ..store import load_surrogate
from .taskmap import SerialMap, TaskMap

F_GND_MM = (0.25, 0.5, 1.0, 2.0)
C_MIN_MM = (1.0, 2.0, 4.0)
RULES = ("contact-length", "tangent-angle")
#: mu read as g/(cm s) (CGS, scale 1) or as kg/(m s) = N s/m^2 (SI, 10 g/(cm s))
MU_UNITS = {"g/(cm s)": 1.0, "kg/(m s)": 10.0}
PAPER_SIMULATED_MM = 10.0
PAPER_MEASURED_MM = 11.74


@dataclass(frozen=True)
class SensitivityRow:
    f_gnd_mm: float
    c_min_mm: float
    friction_rule: str
    mu_units: str
    quasi_static_mm: float
    dynamic_mm: float
    dynamic_body_lengths: float


@dataclass(frozen=True)
class SensitivityResult:
    rows: list[SensitivityRow]
    paper_simulated_mm: float = PAPER_SIMULATED_MM
    paper_measured_mm: float = PAPER_MEASURED_MM


def sensitivity_grid(params: RobotParams, gait: Gait, cycles: int = 2,
                     progress: Progress = SILENT, tasks: TaskMap | None = None
                     ) -> SensitivityResult:
    """Quasi-static and dynamic displacement per cycle (mm) over f_GND x c_min x the friction
    rule x the units of mu (the dynamic figure is the last of `cycles` cycles); the cells run
    through `tasks` (one core by default)."""
    load_surrogate(params, 1e-9, progress=progress)  # built here, with progress, if new
    cases = [(params, gait, cycles, f_gnd, c_min, rule, unit, scale) for f_gnd, c_min, rule,
             (unit, scale) in itertools.product(F_GND_MM, C_MIN_MM, RULES, MU_UNITS.items())]
    rows = (tasks or SerialMap()).map(_cell, cases, progress, "sensitivity grid",
                                      prepare=functools.partial(load_surrogate, params, 1e-9))
    return SensitivityResult(rows)


def _cell(case: tuple) -> SensitivityRow:
    params, gait, cycles, f_gnd, c_min, rule, unit, scale = case
    p = params.replace(f_gnd_cm=f_gnd / 10, c_min_cm=c_min / 10, friction_rule=rule,
                       mu_high_g_per_cm_s=params.mu_high_g_per_cm_s * scale,
                       mu_low_g_per_cm_s=params.mu_low_g_per_cm_s * scale)
    loc = Locomotion(p, load_surrogate(params, 1e-9))  # the shape does not change: one table
    qs = loc.quasi_static(gait).displacement_per_cycle_cm[0] * 10
    dyn = loc.dynamic(gait, cycles).displacement_per_cycle_cm[-1] * 10
    return SensitivityRow(f_gnd, c_min, rule, unit, qs, dyn, dyn / (p.length_cm * 10))
