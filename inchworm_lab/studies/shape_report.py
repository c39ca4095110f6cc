"""The body at one actuation A = (A_L, A_R): feet offset, centre of mass, contacts, curve."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..model.contact import find_contacts, friction
from ..model.params import RobotParams
from ..model.shape import ShapeModel

CM_TO_MM = 10.0


@dataclass(frozen=True)
class ContactSegment:
    start_mm: float
    end_mm: float
    where: str                  # "left foot", "right foot", "interior" or "whole body"
    length_used_mm: float       # the length friction acts on (c_min applied)
    friction: str               # "low" or "high"
    mu_g_per_cm_s: float


@dataclass(frozen=True)
class ShapeReport:
    a_left: float
    a_right: float
    delta_lambda_mm: float
    feet_distance_mm: float
    com_x_mm: float
    mass_g: float
    #: how far this actuation may be scaled before the shape becomes infeasible (None at
    #: A = 0, where any direction is open)
    feasible_scale: float | None
    contact_segments: list[ContactSegment]
    curve_mm: np.ndarray        # (points, 2): x along the feet line, height


def shape_at(params: RobotParams, a_left: float, a_right: float, points: int = 101
             ) -> ShapeReport:
    """Solve the arclength constraint at A (paper eqs. 1-6, 11, 12) and describe the shape;
    raises InfeasibleActuation outside the feasible region."""
    model = ShapeModel.of(params)
    d = float(model.delta_lambda(a_left, a_right))
    com = float(model.com_x(a_left, a_right, d))
    s_end = params.sigma_min_cm + d
    con = find_contacts(model, a_left, a_right, d, params.f_gnd_cm)
    fr = friction(params, model, a_left, a_right, d)
    segs = con.segments(0)
    out = []
    for i, (a, b) in enumerate(segs):
        if i == 0:
            low, length = bool(fr.left_low[0]), float(fr.left_len_cm[0])
            where = "left foot" if len(segs) > 1 else "whole body"
        elif i == len(segs) - 1:
            low, length, where = bool(fr.right_low[0]), float(fr.right_len_cm[0]), "right foot"
        else:
            low, length, where = False, b - a, "interior"
        out.append(ContactSegment(
            a * CM_TO_MM, b * CM_TO_MM, where, length * CM_TO_MM, "low" if low else "high",
            params.mu_low_g_per_cm_s if low else params.mu_high_g_per_cm_s))
    sig = np.linspace(0.0, s_end, points)
    height = model.height(sig, a_left, a_right, d)
    scale = float(model.boundary_scale(a_left, a_right)[0]) if (a_left or a_right) else math.inf
    return ShapeReport(
        float(a_left), float(a_right), d * CM_TO_MM, s_end * CM_TO_MM, com * CM_TO_MM,
        params.mass_g, scale if math.isfinite(scale) else None, out,
        np.stack([sig, height], axis=1) * CM_TO_MM)
