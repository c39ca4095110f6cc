import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from inchworm_lab.model.contact import find_contacts, friction
from inchworm_lab.model.params import RobotParams
from inchworm_lab.model.shape import ShapeModel


def _shape(model, al, ar):
    return al, ar, float(model.delta_lambda(al, ar))


def test_flat_body_is_one_segment(model, paper):
    fr = friction(paper, model, 0.0, 0.0, paper.max_stretch_cm)
    assert fr.n_segments[0] == 0
    assert fr.damping_g_per_s[0] == pytest.approx(paper.mu_high_g_per_cm_s * paper.length_cm)
    # linear stretch profile: k = mu S / 2
    assert fr.coupling_g_per_s[0] == pytest.approx(0.5 * fr.damping_g_per_s[0])


@settings(max_examples=40, deadline=None)
@given(st.floats(0.0, 0.8), st.floats(0.0, 0.8))
def test_contact_ends_are_on_the_threshold(model, paper, al, ar):
    assume(float(model.boundary_scale(al + 1e-9, ar + 1e-9)[0]) > 1.0)  # feasible
    al, ar, d = _shape(model, al, ar)
    con = find_contacts(model, al, ar, d, paper.f_gnd_cm)
    c = con.cross[0]
    assert c.size % 2 == 0
    np.testing.assert_allclose(model.height(c, al, ar, d), paper.f_gnd_cm, atol=1e-12)
    # between crossings the body alternates lifted / in contact
    s_end = paper.sigma_min_cm + d
    pts = np.concatenate([[0.0], c, [s_end]])
    mids = 0.5 * (pts[1:] + pts[:-1])
    lifted = model.height(mids, al, ar, d) > paper.f_gnd_cm
    assert not lifted[0] and not lifted[-1]
    assert np.all(lifted[1::2]) and not np.any(lifted[2::2])


def test_grazing_bump_is_found(paper):
    """A bump rising only 1e-9 cm above f_GND, narrower than the sampling grid."""
    model = ShapeModel.of(paper)
    peak = model.norm * (1 / 2.3) * (1 - 1 / 2.3) ** 1.3  # beta density at its mode
    a = (paper.f_gnd_cm + 1e-9) / peak
    d = float(model.delta_lambda(a, 0.0))
    con = find_contacts(model, a, 0.0, d, paper.f_gnd_cm)
    c = con.cross[0]
    assert c.size == 2 and 0 < c[1] - c[0] < 0.01
    a_below = (paper.f_gnd_cm - 1e-9) / peak
    con = find_contacts(model, a_below, 0.0, float(model.delta_lambda(a_below, 0.0)),
                        paper.f_gnd_cm)
    assert con.cross[0].size == 0


def test_contact_length_rule(paper, model):
    al, ar, d = _shape(model, 0.75, 0.0)
    fr = friction(paper, model, al, ar, d)
    # the lifted left foot touches over 0.59 mm < c_min = 2 mm: corrected and low friction
    assert fr.left_low[0] and fr.left_len_cm[0] == paper.c_min_cm
    assert not fr.right_low[0] and fr.right_len_cm[0] > paper.c_min_cm
    mu_h, mu_l = paper.mu_high_g_per_cm_s, paper.mu_low_g_per_cm_s
    assert fr.damping_g_per_s[0] == pytest.approx(mu_l * paper.c_min_cm
                                                  + mu_h * fr.right_len_cm[0])
    assert fr.coupling_g_per_s[0] == pytest.approx(mu_h * fr.right_len_cm[0])


def test_tangent_angle_rule():
    steep = RobotParams(friction_rule="tangent-angle", dfm_critical_angle_deg=30.0)
    flat = RobotParams(friction_rule="tangent-angle", dfm_critical_angle_deg=60.0)
    for p, low in ((steep, True), (flat, False)):
        m = ShapeModel.of(p)
        d = float(m.delta_lambda(0.75, 0.0))
        # foot tangent angle atan(0.75 * b'(0) / sigma_min) = 40.6 degrees
        assert friction(p, m, 0.75, 0.0, d).left_low[0] == low
