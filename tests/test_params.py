import pytest

from inchworm_lab.model.params import ParameterError, RobotParams
from inchworm_lab.store import load_robot, read_robot, write_robot

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


def test_paper_calibration_file_is_the_default():
    assert read_robot(ROOT / "calibration" / "paper-robot.toml") == RobotParams()
    assert load_robot(None) == RobotParams()


def test_paper_values():
    p = RobotParams()
    assert (p.alpha, p.beta, p.sigma_min_cm, p.length_cm) == (2.0, 2.3, 6.636, 8.9)
    assert (p.rho0_g_per_cm, p.a_max_cm, p.mu_high_g_per_cm_s, p.mu_low_g_per_cm_s) == (
        4.8, 0.75, 40.0, 10.0)
    assert p.mass_g == pytest.approx(4.8 * 8.9)


def test_toml_round_trip(tmp_path):
    p = RobotParams(alpha=1.5, friction_rule="tangent-angle", c_min_cm=0.3)
    f = tmp_path / "r.toml"
    write_robot(p, f, comment="test robot\nsecond line")
    assert read_robot(f) == p


@pytest.mark.parametrize("field,value,match", [
    ("alpha", 1.0, "alpha and beta must both be > 1"),
    ("beta", 0.5, "alpha and beta must both be > 1"),
    ("length_cm", 6.0, "must exceed sigma_min_cm"),
    ("mu_low_g_per_cm_s", 50.0, "exceeds mu_high"),
    ("friction_rule", "magic", "friction_rule must be one of"),
    ("rho0_g_per_cm", float("nan"), "must be finite"),
    ("a_max_cm", "big", "must be a number"),
])
def test_invalid_parameters_are_rejected_clearly(field, value, match):
    with pytest.raises(ParameterError, match=match):
        RobotParams(**{field: value})


def test_bad_files(tmp_path):
    with pytest.raises(ParameterError, match="not found"):
        read_robot(tmp_path / "missing.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("[robot\nalpha = ")
    with pytest.raises(ParameterError, match="not valid TOML"):
        read_robot(bad)
    unk = tmp_path / "unk.toml"
    unk.write_text("[robot]\nalpah = 2.0\n")
    with pytest.raises(ParameterError, match="unknown parameter"):
        read_robot(unk)
