import numpy as np
import pytest

from inchworm_lab.model.gait import Gait, GaitError, Trapezoid


def test_paper_trapezoid_knots():
    g = Trapezoid().gait()
    # left ramps 0-2 s, holds to 4 s, steps off; right starts 2 s later
    al, ar = g.at(np.array([0, 1, 2, 3, 3.999, 4, 5, 5.999, 6, 9, 12]))
    np.testing.assert_allclose(al, [0, .375, .75, .75, .75, 0, 0, 0, 0, 0, 0])
    np.testing.assert_allclose(ar, [0, 0, 0, .375, .749625, .75, .75, .75, 0, 0, 0])
    steps = [leg for leg in g.legs() if leg.is_step]
    assert [(s.a0, s.a1) for s in steps] == [((.75, .75), (0, .75)), ((0, .75), (0, 0))]
    assert g.period_s == 12


def test_fall_time_and_periodic_wrap():
    g = Trapezoid(fall_time_s=1.0).gait()
    al, _ = g.at(np.array([4.5, 16.5]))
    np.testing.assert_allclose(al, [0.375, 0.375])
    assert not any(leg.is_step for leg in g.legs())


def test_direction_swaps_the_sides():
    f, r = Trapezoid().gait(), Trapezoid(direction=-1).gait()
    np.testing.assert_array_equal(f.a_left, r.a_right)
    np.testing.assert_array_equal(f.a_right, r.a_left)


def test_time_reversal_and_repeat():
    g = Trapezoid(fall_time_s=0.5).gait()
    rev = g.time_reversed()
    t = np.linspace(0.1, 11.9, 50)
    np.testing.assert_allclose(np.stack(rev.at(t)), np.stack(g.at(12 - t)), atol=1e-12)
    r3 = g.repeat(3)
    assert r3.duration_s == pytest.approx(36)
    np.testing.assert_allclose(np.stack(r3.at(t + 24)), np.stack(g.at(t)), atol=1e-12)


@pytest.mark.parametrize("kw,match", [
    ({"rise_time_s": 5.0}, "exceeds the actuation time"),
    ({"period_s": 5.0}, "after the period"),
    ({"amplitude": -1.0}, ">= 0"),
    ({"direction": 0}, "direction"),
])
def test_invalid_trapezoids(kw, match):
    with pytest.raises(GaitError, match=match):
        Trapezoid(**kw)


def test_invalid_sampled_gaits():
    with pytest.raises(GaitError, match="non-decreasing"):
        Gait.from_samples([0, 2, 1], [0, 0, 0], [0, 0, 0])
    with pytest.raises(GaitError, match=">= 0"):
        Gait.from_samples([0, 1], [0, -0.1], [0, 0])
    with pytest.raises(GaitError, match="end where it starts"):
        Gait(np.array([0.0, 1.0]), np.array([0.0, 0.5]), np.zeros(2), period_s=1.0)
