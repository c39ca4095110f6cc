"""`inchworm-lab geometry`: the quasi-static model's shape-space geometry for one robot
(model/geometry.py): the connection and its curvature over the feasible domain, the friction
switching boundaries, loops' displacements as line integral and as area integral plus the
switching curves' jump term, and the paths gaits take through the domain."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass, field

import numpy as np

from ..model.command import GaitCommand, commanded_actuation
from ..model.geometry import Field, Geometry, LoopIntegrals
from ..model.locomotion import Locomotion
from ..model.params import RobotParams
from ..model.surrogate import load_surrogate
from ..progress import SILENT, Progress

CM_TO_MM = 10.0


@dataclass(frozen=True)
class GaitPath:
    """A commanded gait's path through shape space (its last of two cycles from cold, through
    the SMA response) and the displacement along it (the line integral, mm)."""

    name: str
    command: dict
    a_left: np.ndarray
    a_right: np.ndarray
    displacement_mm: float


@dataclass(frozen=True)
class LoopReport:
    name: str
    vertices: list[tuple[float, float]]
    integrals: LoopIntegrals

    @property
    def mm(self) -> dict:
        r = self.integrals
        return {k: getattr(r, k) * CM_TO_MM for k in
                ("line_cm", "line_error_cm", "area_cm", "area_error_cm", "jump_cm",
                 "jump_error_cm", "difference_cm", "closure_cm")}


@dataclass
class GeometryResult:
    law: str
    mesh: Field = field(repr=False)   # the connection and curvature on the grid
    loops: list[LoopReport]
    gaits: list[GaitPath]
    #: the friction regions: signature -> (share of the feasible grid, K's range there)
    regions: list[dict]


def paper_loop(robot: RobotParams) -> list[tuple[float, float]]:
    """The idealised paper gait's path: the square (0, 0) -> (a, 0) -> (a, a) -> (0, a)."""
    a = robot.a_max_cm
    return [(0.0, 0.0), (a, 0.0), (a, a), (0.0, a)]


def geometry(robot: RobotParams, loops: Sequence[tuple[str, Sequence[tuple[float, float]]]]
             = (), gaits: Sequence[tuple[str, GaitCommand]] = (), grid: int = 61,
             duty_cap_permille: int = 1000, a_max: float | None = None,
             progress: Progress = SILENT) -> GeometryResult:
    """The field on a grid x grid mesh from A = 0 to `a_max` (default: 1.25 x the largest A
    the loops and gaits reach, within the feasible domain), each loop's integrals and each
    gait's path."""
    loc = Locomotion(robot, load_surrogate(robot, progress=progress))
    geo = Geometry(loc)
    task = progress.task("geometry", 1 + len(loops) + len(gaits), "parts")
    try:
        reports = []
        for name, vertices in loops:
            reports.append(LoopReport(name, [(float(v[0]), float(v[1])) for v in vertices],
                                      geo.loop_integrals(vertices)))
            task.advance()
        paths = []
        for name, g in gaits:
            ca = commanded_actuation(g, 2, robot, duty_cap_permille)
            t0 = g.period_ms / 1000.0
            keep = ca.gait.t_s >= t0 - 1e-9
            legs = [leg for leg in ca.gait.legs() if leg.t0_s >= t0 - 1e-9]
            dx = sum(v for v, _ in loc.qs_legs(legs)) * CM_TO_MM
            paths.append(GaitPath(name, asdict(g), ca.gait.a_left[keep], ca.gait.a_right[keep],
                                  float(dx)))
            task.advance()
        if a_max is None:
            reach = [max(max(v) for v in lp.vertices) for lp in reports]
            reach += [max(float(p.a_left.max()), float(p.a_right.max())) for p in paths]
            a_max = 1.25 * max(reach) if reach else None
        if a_max is not None:
            domain = float(np.min(loc.shape.boundary_scale(np.array([1.0, 0.0]),
                                                           np.array([0.0, 1.0]))))
            a_max = min(a_max, domain)
        f = geo.field(grid, a_max)
        task.advance()
    finally:
        task.close()
    inside = f.signature >= 0
    regions = []
    total = int(inside.sum())
    for s in np.unique(f.signature[inside]):
        m = f.signature == s
        k = f.ratio[m]
        regions.append({"signature": int(s), "share": float(m.sum() / total),
                        "k_min": float(k.min()), "k_max": float(k.max())})
    regions.sort(key=lambda r: -r["share"])
    return GeometryResult(loc.law.name, f, reports, paths, regions)
