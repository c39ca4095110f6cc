"""`shape` and `simulate` fed random valid robot calibrations and gait options (zeros, tiny and
huge masses, extreme tolerances, both friction laws): every run ends with a result or a
one-line error (exit 2), never a traceback, and --json output is strict JSON."""

import json
import math

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from inchworm_lab.cli import main
from inchworm_lab.model.params import ParameterError, RobotParams

PAPER = RobotParams()


def _strict(text):
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


def _toml(d: dict) -> str:
    def val(v):
        if isinstance(v, str):
            return f'"{v}"'
        if isinstance(v, (tuple, list)):  # the thermal SMA model's (left, right) pairs
            return "[" + ", ".join(repr(float(x)) for x in v) + "]"
        return repr(float(v))
    return "[robot]\n" + "".join(f"{k} = {val(v)}\n" for k, v in d.items())


def _log_float(lo, hi):
    return st.floats(math.log10(lo), math.log10(hi)).map(lambda e: 10.0 ** e)


def _edge(lo, hi, *special):
    return st.one_of(st.sampled_from(special), _log_float(lo, hi)) if special else \
        _log_float(lo, hi)


#: what does not change the shape (so the cached surrogate serves every example)
FRICTION = {
    "rho0_g_per_cm": _edge(1e-9, 1e6, 1e-9, 4.8, 1e6),
    "mu_high_g_per_cm_s": _edge(1e-3, 1e4, 40.0),
    "mu_low_g_per_cm_s": _edge(1e-3, 1e4, 10.0),
    "f_gnd_cm": st.one_of(st.just(0.0), _log_float(1e-6, 0.5)),
    "c_min_cm": st.one_of(st.just(0.0), _log_float(1e-6, 1.0)),
    "gain_left": _edge(1e-6, 2.0, 0.75),
    "gain_right": _edge(1e-6, 2.0, 0.75),
    "sma_tau_heat_s": _edge(1e-6, 100.0, 0.35),
    "sma_tau_cool_s": _edge(1e-6, 100.0, 1.2),
    "sma_duty_saturation": _edge(1e-3, 100.0, 0.5),
    "friction_law": st.sampled_from(["viscous", "coulomb"]),
    "friction_rule": st.sampled_from(["contact-length", "tangent-angle"]),
    "coulomb_mu_high": _edge(1e-3, 10.0, 0.8),
    "coulomb_mu_low": _edge(1e-3, 10.0, 0.2),
}
SHAPE = {
    "alpha": st.floats(1.01, 6.0),
    "beta": st.floats(1.01, 6.0),
    "sigma_min_cm": _log_float(0.05, 50.0),
    "length_cm": _log_float(0.06, 80.0),
    "a_max_cm": _log_float(1e-6, 5.0),
}


def _calibration(tmp_path, data, keys, name):
    d = PAPER.as_dict()
    d.pop("marker_fractions")
    for k, strat in keys.items():
        if data.draw(st.booleans(), label=f"change {k}"):
            d[k] = data.draw(strat, label=k)
    try:
        RobotParams(**d)
        valid = True
    except ParameterError:
        valid = False
    f = tmp_path / name
    f.write_text(_toml(d))
    return f, valid


def _check(capsys, argv, valid):
    code = main(argv)
    out, err = capsys.readouterr()
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert "Traceback" not in err, (argv, err)
    if code == 2:
        assert len(lines) == 1 and "error:" in lines[0], (argv, err)
    else:
        assert code == 0 and valid, (argv, code, err)
        if "--json" in argv:
            return _strict(out)
    return None


@settings(max_examples=25, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.data())
def test_simulate_ends_in_a_result_or_one_line(tmp_path_factory, capsys, data):
    tmp = tmp_path_factory.mktemp("sim")
    f, valid = _calibration(tmp, data, FRICTION, "robot.toml")
    period = data.draw(st.sampled_from([2.0, 4.0, 12.0, 360.0]), label="period")
    rise = data.draw(st.sampled_from([0.001, 0.5, period / 8]), label="rise")
    on = data.draw(st.sampled_from([rise, period / 4, period / 3]), label="on")
    argv = ["simulate", "--robot-calibration", str(f), "--cycles", "1", "--json", "--quiet",
            "--period", str(period), "--rise-time", str(rise), "--actuation-time", str(on),
            "--phase-shift", str(data.draw(st.sampled_from([0.0, on / 2, on]))),
            "--tol", str(data.draw(st.sampled_from([1e-9, 1e-3, 10.0]), label="tol")),
            "--duty", str(data.draw(st.sampled_from([0, 1, 750, 1000]), label="duty"))]
    if data.draw(st.booleans(), label="ideal"):
        argv += ["--ideal", "--fall-time",
                 str(data.draw(st.sampled_from([0.0, 1e-9, 0.5, period / 6])))]
        if data.draw(st.booleans(), label="amplitude"):
            argv += ["--amplitude", str(data.draw(st.sampled_from([0.0, 1e-9, 0.3, 3.0])))]
    argv += ["--solver", data.draw(st.sampled_from(["auto", "quasi-static"]), label="solver")]
    d = _check(capsys, argv, valid)
    if d is not None:
        assert all(math.isfinite(v) for v in d["displacement_per_cycle_mm"])
        assert d["estimated_error_mm"] >= 0


@settings(max_examples=60, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.data())
def test_shape_ends_in_a_result_or_one_line(tmp_path_factory, capsys, data):
    tmp = tmp_path_factory.mktemp("shape")
    f, valid = _calibration(tmp, data, {**SHAPE, **FRICTION}, "robot.toml")
    a = st.sampled_from([0.0, 1e-12, 1e-6, 0.3, 0.75, 5.0])
    argv = ["shape", "--robot-calibration", str(f), "--a-left", str(data.draw(a)),
            "--a-right", str(data.draw(a)), "--json"]
    _check(capsys, argv, valid)
