"""The locomotion solvers against physical limits and against each other."""

import numpy as np
import pytest

from inchworm_lab.model.gait import Trapezoid
from inchworm_lab.model.locomotion import Locomotion, choose_solver

STEP = Trapezoid().gait()                    # the paper's step deactivation
RAMP = Trapezoid(fall_time_s=1.0).gait()     # idealised, with a fall time


def test_quasi_static_quadrature_is_converged(paper, surrogate, locomotion):
    fine = Locomotion(paper, surrogate, gl_nodes=64)
    for gait in (STEP, RAMP):
        a = locomotion.quasi_static(gait).displacement_per_cycle_cm[0]
        b = fine.quasi_static(gait).displacement_per_cycle_cm[0]
        assert abs(a - b) < 1e-9
    assert 0.3 < a < 0.8  # forward, a few mm per cycle


@pytest.mark.parametrize("gait", [STEP, RAMP])
def test_reversed_gaits_move_backwards(locomotion, gait):
    fwd = locomotion.quasi_static(gait).displacement_per_cycle_cm[0]
    assert locomotion.quasi_static(gait.mirrored()).displacement_per_cycle_cm[0] == \
        pytest.approx(-fwd, abs=1e-12)
    assert locomotion.quasi_static(gait.time_reversed()).displacement_per_cycle_cm[0] == \
        pytest.approx(-fwd, abs=1e-12)
    # dynamic: exact mirror symmetry, seen to the solver's accuracy
    dyn = locomotion.dynamic(gait, 1, rtol=1e-11, cheb_nodes=40).displacement_per_cycle_cm[0]
    mir = locomotion.dynamic(gait.mirrored(), 1, rtol=1e-11, cheb_nodes=40)
    assert mir.displacement_per_cycle_cm[0] == pytest.approx(-dyn, abs=1e-9)


def test_cycles_repeat(locomotion):
    d = locomotion.dynamic(STEP, 3).displacement_per_cycle_cm
    assert abs(d[1] - d[0]) < 1e-9 and abs(d[2] - d[1]) < 1e-9


def test_dynamic_tends_to_quasi_static_as_mass_vanishes(locomotion):
    qs = locomotion.quasi_static(RAMP).displacement_per_cycle_cm[0]
    errs = [abs(locomotion.dynamic(RAMP, 1, mass_g=m, rtol=1e-10)
                .displacement_per_cycle_cm[0] - qs) for m in (1e-2, 1e-4, 1e-6)]
    assert errs[0] > errs[1] > errs[2]
    assert errs[2] < 1e-8
    # first order in m: two decades of mass, about two decades of error
    assert errs[0] / errs[1] == pytest.approx(100, rel=0.3)


def test_free_space_keeps_the_centre_of_mass(paper, surrogate):
    """Without friction the world CoM must not move: the foot moves by -Delta CoM_x."""
    free = Locomotion(paper.replace(mu_high_g_per_cm_s=1e-12, mu_low_g_per_cm_s=1e-12),
                      surrogate)
    res = free.dynamic(RAMP, 1)
    com = surrogate.com_x(res.a_left, res.a_right)
    world_com = res.foot_x_cm + com
    np.testing.assert_allclose(world_com, world_com[0], atol=1e-9)


def test_solver_choice(paper, surrogate, locomotion):
    qs = locomotion.quasi_static(RAMP)
    heavy = choose_solver(locomotion, RAMP, 1e-4, qs)
    assert heavy.solver == "dynamic" and heavy.time_constant_s > 1
    light = Locomotion(paper.replace(rho0_g_per_cm=1e-9), surrogate)
    choice = choose_solver(light, RAMP, 1e-4, light.quasi_static(RAMP))
    assert choice.solver == "quasi-static"
    assert choice.qs_error_estimate_cm < 1e-4
    # a step (instant switch-off) is an impulse: dynamic at every mass
    step = Trapezoid().gait()
    assert choose_solver(light, step, 1.0, light.quasi_static(step)).solver == "dynamic"


@pytest.mark.parametrize("contact", [{}, {"f_gnd_cm": 0.0}])
def test_a_fall_shorter_than_the_clock_resolution_is_a_step(paper, surrogate, contact):
    """A 1e-9 s fall at t = 4 s splits into contact pieces shorter than the resolution of t
    (an end time t0 + dur rounds to t0; CI found the zero duration as a ZeroDivisionError):
    each piece keeps its own length, and the result tends to the step gait's."""
    loc = Locomotion(paper.replace(**contact), surrogate)
    step = loc.dynamic(STEP, 1).displacement_per_cycle_cm[0]
    short = loc.dynamic(Trapezoid(fall_time_s=1e-9).gait(), 1)
    assert np.all(np.isfinite(short.foot_x_cm))
    assert short.displacement_per_cycle_cm[0] == pytest.approx(step, abs=1e-6)


@pytest.mark.parametrize("amplitude, c_min_mm, expected_mm", [
    (0.75, 0.585, 6.255),     # just below the toe's contact length at (a-bar, a-bar)
    (0.75, 0.603, 10.0),      # 2.6 % above it: the paper's simulated 10 mm
    (0.8843, 0.68, 11.74),    # sigma_min reached: the paper's measured 11.74 mm
])
def test_what_reproduces_the_papers_figures(amplitude, c_min_mm, expected_mm, tmp_path,
                                            capsys):
    """docs/identification.md's statement: the paper's 10 mm and 11.74 mm per cycle come out
    of the quasi-static model only with c_min within a few percent above a foot's contact
    length (f_GND 0.5 mm, the paper's mu), and 11.74 mm only at the amplitude that reaches
    sigma_min; a contact 3 % shorter than the 10 mm one falls back to 6.3 mm."""
    import json

    from inchworm_lab.cli import main
    from inchworm_lab.model.params import RobotParams
    from inchworm_lab.store import write_robot

    robot = tmp_path / "robot.toml"
    write_robot(RobotParams().replace(f_gnd_cm=0.05, c_min_cm=c_min_mm / 10), robot)
    assert main(["simulate", "--ideal", "--amplitude", str(amplitude), "--solver",
                 "quasi-static", "--cycles", "2", "--robot-calibration", str(robot),
                 "--json", "--quiet"]) == 0
    got = json.loads(capsys.readouterr().out)["displacement_per_cycle_mm"][-1]
    assert got == pytest.approx(expected_mm, abs=0.02)
