"""The compiled kernels against the numpy paths and brute force they replace in hot loops."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from inchworm_lab.model import kernels as K
from inchworm_lab.model.contact import friction, kernel_consts
from inchworm_lab.model.gait import Leg, Trapezoid
from inchworm_lab.model.locomotion import SWITCH_TOL, Locomotion


def test_scalar_surrogate_matches_the_batched_one(surrogate):
    """kernels.surrogate_point (one point, inside compiled loops) against
    ShapeSurrogate.evaluate (patch-grouped matrix products), both charts and the boundary."""
    al, ar = surrogate.sample_domain(n_grid=31, n_random=2000)
    v, gl, gr = surrogate.evaluate(al, ar, gradient=True)
    out = K.surrogate_many(surrogate.kernel_data, al, ar, True)
    np.testing.assert_allclose(out[:, 0:2], v, rtol=0, atol=1e-13)
    np.testing.assert_allclose(out[:, 2:4], gl, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out[:, 4:6], gr, rtol=1e-12, atol=1e-12)
    in_square = (al <= surrogate.c_square) & (ar <= surrogate.c_square)
    assert in_square.any() and (~in_square).any()


def _rows(loc, al, ar):
    d = loc.surrogate.delta_lambda(al, ar)
    return d, K.friction_many(np.asarray(al, float), np.asarray(ar, float), d, loc._consts)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(-1e-3, 1e-3), st.floats(-1e-3, 1e-3))
def test_tracked_contacts_equal_the_full_search(locomotion, u, v, du, dv):
    """Tracking a neighbour's crossings by Newton finds the crossings the full search finds."""
    r = float(locomotion.surrogate.radius(np.array([v * np.pi / 2]))[0])
    a0 = np.array([u * r * np.cos(v * np.pi / 2), u * r * np.sin(v * np.pi / 2)]) * 0.98
    a1 = np.maximum(a0 + [du, dv], 0.0)
    d0, row0 = _rows(locomotion, a0[:1], a0[1:])
    d1, row1 = _rows(locomotion, a1[:1], a1[1:])
    if row0[0, K.FR_NCROSS] != row1[0, K.FR_NCROSS]:
        return  # a topology change between the two: tracking is not used across it
    k = locomotion._consts
    buf = np.empty(K.MAX_CROSS)
    K.friction_one(a0[0], a0[1], d0[0], k, buf, np.empty(K.N_ROW))
    tracked = np.empty(K.N_ROW)
    K.friction_tracked(a1[0], a1[1], d1[0], k, buf, int(row1[0, K.FR_NCROSS]), buf, tracked)
    keep = [j for j in range(K.N_ROW) if j != K.FR_HMAX]
    np.testing.assert_allclose(tracked[keep], row1[0, keep], rtol=0, atol=1e-10)


def _dense_switches(loc, leg, n=4001):
    """Brute force: the signature on a dense grid of the leg, and the brackets where it
    changes."""
    s = np.linspace(0.0, 1.0, n)
    al, ar = leg.at(s)
    al, ar = np.maximum(al, 0.0), np.maximum(ar, 0.0)
    sig = friction(loc.params, loc.shape, al, ar, loc.surrogate.delta_lambda(al, ar)).signature
    k = np.flatnonzero(sig[1:] != sig[:-1])
    return s[k], s[k + 1]


LEGS = [leg for leg in Trapezoid().gait().legs() + Trapezoid(fall_time_s=1.0).gait().legs()
        if leg.moves] + [Leg(0.0, 1.0, (0.05, 0.7), (0.6, 0.02)),
                         Leg(0.0, 1.0, (0.0, 0.3), (0.45, 0.45))]


@pytest.mark.parametrize("rule", ["contact-length", "tangent-angle"])
def test_switches_match_a_dense_scan(paper, surrogate, rule):
    loc = Locomotion(paper.replace(friction_rule=rule), surrogate)
    found = loc.switch_points_many(LEGS)
    total = 0
    for leg, sw in zip(LEGS, found, strict=True):
        lo, hi = _dense_switches(loc, leg)
        # the same switches: one in each dense bracket (none hide at this resolution)
        assert sw.size == lo.size, (leg, sw, lo)
        assert np.all((sw >= lo - SWITCH_TOL) & (sw <= hi + SWITCH_TOL))
        total += sw.size
        # each is located to SWITCH_TOL: the signature differs across sw +- SWITCH_TOL
        for x in sw:
            s = np.array([x - SWITCH_TOL, x + SWITCH_TOL])
            al, ar = (np.maximum(v, 0.0) for v in leg.at(s))
            sig = friction(loc.params, loc.shape, al, ar,
                           loc.surrogate.delta_lambda(al, ar)).signature
            assert sig[0] != sig[1]
    assert total >= 10


def test_tracking_does_not_change_the_integral(locomotion):
    """leg_fields with tracking inside pieces equals the full search at every node."""
    legs = [leg for leg in Trapezoid(fall_time_s=1.0).gait().legs() if leg.moves]
    s = np.concatenate([np.linspace(a + 1e-3, b - 1e-3, 9)
                        for pieces in locomotion.pieces_many(legs) for a, b in pieces])
    leg_of = np.concatenate([np.full(9, i) for i, pieces in
                             enumerate(locomotion.pieces_many(legs)) for _ in pieces])
    piece = np.repeat(np.arange(s.size // 9), 9)
    tracked = locomotion.leg_fields(legs, leg_of, s, piece)
    full = locomotion.leg_fields(legs, leg_of, s, np.arange(s.size))
    np.testing.assert_allclose(tracked, full, rtol=0, atol=1e-10)


def test_kernel_consts_follow_the_params(paper, model):
    k = kernel_consts(paper.replace(friction_rule="tangent-angle"), model)
    assert k[K.RULE] == 1.0 and k[K.SM] == paper.sigma_min_cm
    assert k[K.NORM] == pytest.approx(model.norm)
