"""Body-ground contact segments (paper eq. 12) and the differential viscous friction
(eqs. 13-16) they produce, vectorised over many shapes.

Contact C = {sigma in [0, S] : f(sigma) <= f_GND}. Its ends are roots of f - f_GND, found per
shape by the compiled kernels.contacts_one (kernels/contacts.py): f is sampled so that it is
monotone between samples (each bump's mode where one bump alone shapes f, a grid of S/48 where
both overlap, plus every critical point whose f' sign change shows between grid samples), so no
excursion above or below f_GND between samples is missed (a grazing bump or dip is found as
long as its two crossings are not within one grid cell of a *second* critical point), and each
sign change is refined to 1e-13 cm by safeguarded Newton.

Friction per segment (force = -mu * velocity * projected length):
* the segment at the left foot moves with the body frame (v^b = 0),
* the segment at the right foot moves with the right foot (v^b = d Delta-lambda / dt),
* a segment touching neither foot, or one spanning the whole body, is given the linear
  stretch profile v^b(sigma) = (sigma / S) d Delta-lambda / dt (the paper is silent;
  docs/model.md),
* the foot segments pick mu_low or mu_high by the robot's friction rule and the c_min
  correction; other segments use mu_high (body silicone).

The result reduces to two numbers per shape: the damping c = sum mu_i l_i (g/s) and the coupling
k = sum mu_i integral(v^b / dDelta-lambda/dt) (g/s), so F_x = -c xi - k dDelta-lambda/dt.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from . import kernels
from .params import RobotParams
from .shape import ShapeModel


@dataclass(frozen=True)
class Contacts:
    """Contact crossings of N shapes, flat: `roots` sorted by (owner, abscissa, cm), with
    `start[n]:start[n+1]` the crossings of shape n."""

    s_end: np.ndarray  # (N,) S = sigma_min + Delta-lambda
    roots: np.ndarray
    owner: np.ndarray
    start: np.ndarray  # (N + 1,)

    @property
    def cross(self) -> list[np.ndarray]:
        return [self.roots[a:b] for a, b in zip(self.start[:-1], self.start[1:], strict=True)]

    def segments(self, n: int) -> list[tuple[float, float]]:
        c = self.cross[n]
        pts = np.concatenate([[0.0], c, [self.s_end[n]]])
        return [(float(pts[i]), float(pts[i + 1])) for i in range(0, pts.size, 2)]


def kernel_consts(params: RobotParams, shape: ShapeModel) -> np.ndarray:
    """The parameters the compiled kernels read (layout: kernels.CONSTS)."""
    return np.array([params.sigma_min_cm, params.alpha, params.beta, shape.norm,
                     params.f_gnd_cm, params.mu_high_g_per_cm_s, params.mu_low_g_per_cm_s,
                     params.c_min_cm, 0.0 if params.friction_rule == "contact-length" else 1.0,
                     np.deg2rad(params.dfm_critical_angle_deg)])


def _flat(a_left, a_right, delta):
    return tuple(np.ascontiguousarray(np.atleast_1d(np.asarray(v, dtype=float)).ravel())
                 for v in np.broadcast_arrays(a_left, a_right, delta))


def find_contacts(shape: ShapeModel, a_left, a_right, delta, f_gnd_cm: float) -> Contacts:
    al, ar, d = _flat(a_left, a_right, delta)
    consts = kernel_consts(shape.params, shape)
    consts[kernels.CONSTS.f_gnd] = f_gnd_cm
    roots, count = kernels.contacts_many(al, ar, d, consts)
    keep = np.arange(roots.shape[1])[None, :] < count[:, None]
    start = np.concatenate([[0], np.cumsum(count)])
    return Contacts(shape.params.sigma_min_cm + d, roots[keep],
                    np.repeat(np.arange(al.size), count), start)


@dataclass(frozen=True)
class Friction:
    """Friction of N shapes. Lengths in cm, mu in g/(cm s), c and k in g/s."""

    damping_g_per_s: np.ndarray
    coupling_g_per_s: np.ndarray
    left_len_cm: np.ndarray
    right_len_cm: np.ndarray
    left_low: np.ndarray  # bool: the left foot slides on its low-friction element
    right_low: np.ndarray
    n_segments: np.ndarray
    left_clamped: np.ndarray  # bool: the left contact was lengthened to c_min
    right_clamped: np.ndarray
    #: crossings left of the right bump's start (Delta-lambda) and of the left bump's end
    #: (sigma_min): a crossing passing a bump end moves non-smoothly with A
    n_below_ends: np.ndarray
    #: an integer that changes exactly where c(A), k(A) stop being smooth: a foot's friction
    #: branch, its c_min clamp, the number of contact crossings, or one passing a bump end
    signature: np.ndarray


def friction(params: RobotParams, shape: ShapeModel, a_left, a_right, delta) -> Friction:
    al, ar, d = _flat(a_left, a_right, delta)
    out = kernels.friction_many(al, ar, d, kernel_consts(params, shape))

    def col(j, kind=float):
        return out[:, j] != 0 if kind is bool else out[:, j].astype(kind)

    FR = kernels.FR
    return Friction(col(FR.damping), col(FR.coupling), col(FR.len_left), col(FR.len_right),
                    col(FR.low_left, bool), col(FR.low_right, bool), col(FR.n_cross, np.int64),
                    col(FR.clamp_left, bool), col(FR.clamp_right, bool),
                    col(FR.below, np.int64), col(FR.signature, np.int64))
