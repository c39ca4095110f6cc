"""Shape-space geometry: the connection's line integral against the area integral of its
curvature, inside smooth regions and across the friction switches."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from inchworm_lab.model.gait import Trapezoid
from inchworm_lab.model.geometry import Geometry, signature_change
from inchworm_lab.model.locomotion import Locomotion

#: a region of the paper robot with no friction switch and a curvature that does not vanish:
#: the left foot long on mu_high, the right clamped to c_min on mu_low
SMOOTH = ((0.06, 0.19), (0.32, 0.80))


@pytest.fixture(scope="module")
def geo(locomotion):
    return Geometry(locomotion)


def star(center, radii, angles):
    """A star-shaped (simple) polygon around `center`, counter-clockwise."""
    order = np.argsort(angles)
    a = np.asarray(angles)[order]
    r = np.asarray(radii)[order]
    return np.c_[center[0] + r * np.cos(a), center[1] + r * np.sin(a)]


@settings(max_examples=8, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(0.0, 2 * math.pi),
       st.lists(st.tuples(st.floats(0.2, 1.0), st.floats(0.7, 1.3)), min_size=3,
                max_size=6))
def test_line_and_area_integrals_agree_inside_a_smooth_region(geo, cx, cy, turn, spokes):
    (x0, x1), (y0, y1) = SMOOTH
    half = np.array([(x1 - x0) / 2, (y1 - y0) / 2])
    center = np.array([x0, y0]) + half
    center = center + (np.array([cx, cy]) - 0.5) * half          # inside the middle half
    room = np.min(np.minimum(center - [x0, y0], [x1, y1] - center))
    gaps = np.array([g for _, g in spokes])
    angles = turn + 2 * math.pi * np.cumsum(gaps) / gaps.sum()   # each gap under pi
    p = star(center, [r * room for r, _ in spokes], angles)
    r = geo.loop_integrals(p)
    assert r.smooth and r.jump_cm == 0.0
    assert abs(r.line_cm) > 1e-5                     # the curvature is not zero here
    assert abs(r.line_cm - r.area_cm) <= 1e-9 * abs(r.line_cm)
    assert r.area_error_cm <= 1e-8 * abs(r.line_cm)   # and the estimate says it is that good


def test_the_difference_across_a_switch_is_the_jump_term(geo):
    """A loop across the left foot's c_min clamp (K jumps from ~0.19 to 1/2): the area
    integral of the curvature misses a quarter of the displacement, and the stated jump
    term is that difference."""
    p = [(0.1, 0.3), (0.4, 0.3), (0.4, 0.6), (0.1, 0.6)]
    r = geo.loop_integrals(p)
    assert not r.smooth
    assert list(r.jumps) == ["left foot's mu branch, left foot's c_min clamp"]
    assert abs(r.difference_cm) > 0.5 * abs(r.line_cm)
    assert abs(r.closure_cm) <= 1e-8 * abs(r.line_cm)
    assert abs(r.closure_cm) <= r.area_error_cm + r.jump_error_cm + r.line_error_cm
    back = geo.loop_integrals(p[::-1])                    # the loop the other way round
    np.testing.assert_allclose([back.line_cm, back.area_cm, back.jump_cm],
                               [-r.line_cm, -r.area_cm, -r.jump_cm], rtol=1e-9, atol=1e-14)


def test_the_paper_gaits_loop_closes_within_its_stated_error(geo, locomotion):
    """The idealised paper gait's square (0, 0) -> (a, 0) -> (a, a) -> (0, a): both feet's
    switches, lift-off near A = 0 and the axes; its line integral is the solver's
    displacement per cycle of the same gait."""
    a = 0.75
    r = geo.loop_integrals([(0, 0), (a, 0), (a, a), (0, a)])
    qs = locomotion.quasi_static(Trapezoid(rise_time_s=2, phase_shift_s=2, amplitude=a)
                                 .gait())
    assert r.line_cm == pytest.approx(qs.displacement_per_cycle_cm[0], rel=1e-9)
    assert abs(r.closure_cm) <= r.area_error_cm + r.jump_error_cm + r.line_error_cm
    assert abs(r.closure_cm) <= 1e-3 * abs(r.line_cm)
    assert {"left foot's mu branch, left foot's c_min clamp",
            "right foot's mu branch, right foot's c_min clamp"} <= set(r.jumps)


def test_the_curvature_vanishes_where_both_feet_are_clamped(geo):
    """K = 1/2 wherever both feet slide clamped on mu_low (docs/geometry.md)."""
    al, ar = np.meshgrid(np.linspace(0.3, 0.6, 5), np.linspace(0.3, 0.6, 5))
    k, sig = geo.ratio(al, ar)
    assert np.all(k == pytest.approx(0.5, abs=1e-15)) and np.unique(sig).size == 1
    assert np.max(np.abs(geo.curvature(al, ar))) < 1e-9


def test_a_coulomb_robots_split_is_said_to_be_unverified(paper):
    """The line integral is the solver's; the area/jump split is not resolved under the
    Coulomb law (its thin holding bands), and the result says so instead of passing it off."""
    loc = Locomotion(paper.replace(friction_law="coulomb"))
    r = Geometry(loc).loop_integrals([(0.1, 0.3), (0.5, 0.3), (0.5, 0.7), (0.1, 0.7)])
    # the line integral against a brute-force midpoint sum of -K_C dDelta-lambda
    p = np.array([(0.1, 0.3), (0.5, 0.3), (0.5, 0.7), (0.1, 0.7), (0.1, 0.3)])
    t = np.linspace(0.0, 1.0, 4001)
    brute = 0.0
    for a, b in zip(p[:-1], p[1:], strict=True):
        x, y = a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])
        k, _ = Geometry(loc).ratio((x[1:] + x[:-1]) / 2, (y[1:] + y[:-1]) / 2)
        brute -= float(np.sum(k * np.diff(loc.surrogate.delta_lambda(x, y))))
    assert r.line_cm == pytest.approx(brute, abs=2e-5)
    assert r.warnings and "not verified" in r.warnings[0]


def test_the_field_covers_the_feasible_domain(geo):
    f = geo.field(n=15)
    inside = f.signature >= 0
    assert inside[0, 0] and not inside[-1, -1]          # (0, 0) in, the far corner out
    assert np.all(np.isnan(f.omega[~inside])) and np.all(np.isfinite(f.omega[inside]))
    # where the connection is smooth its curvature is finite
    assert np.mean(np.isfinite(f.curvature[inside])) > 0.95


def test_signature_changes_are_named():
    assert signature_change(16687, 16677) == "left foot's mu branch, left foot's c_min clamp"
    assert "lift-off" in signature_change(16 * 2, 16 * 4)
    assert signature_change(5, 5) == "no change"


def test_a_loop_needs_three_finite_vertices(geo):
    with pytest.raises(ValueError, match="three finite vertices"):
        geo.loop_integrals([(0.1, 0.1), (0.2, 0.2)])
