import json
from pathlib import Path

import numpy as np
import pytest

from inchworm_lab.board.protocol import PROTOCOL_VERSION
from inchworm_lab.cli import main

ROOT = Path(__file__).resolve().parents[1]


def strict_json(text):
    """JSON as a strict parser reads it: NaN or Infinity fail the test."""
    return json.loads(text, parse_constant=lambda c: pytest.fail(f"not JSON: {c}"))


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_shape_json(capsys):
    code, out, _ = run(capsys, "shape", "--a-left", "0", "--a-right", "0", "--json")
    assert code == 0
    d = strict_json(out)
    assert d["delta_lambda_mm"] == pytest.approx(22.64, abs=1e-12)
    assert d["feet_distance_mm"] == pytest.approx(89.0, abs=1e-12)
    assert d["com_x_mm"] == pytest.approx(44.5, abs=1e-12)
    assert [s["where"] for s in d["contact_segments"]] == ["whole body"]
    assert len(d["curve_mm"]) == 101


def test_shape_actuated(capsys):
    code, out, _ = run(capsys, "shape", "--a-left", "0.75", "--a-right", "0.2", "--json")
    d = strict_json(out)
    assert code == 0
    assert d["feet_distance_mm"] == pytest.approx(66.36 + d["delta_lambda_mm"])
    left, right = d["contact_segments"][0], d["contact_segments"][-1]
    assert left["friction"] == "low" and right["friction"] == "high"
    assert right["end_mm"] == pytest.approx(d["feet_distance_mm"])


def test_infeasible_shape_is_a_clear_error(capsys):
    code, _, err = run(capsys, "shape", "--a-left", "1", "--a-right", "1")
    assert code == 2
    assert "infeasible" in err and "feasible region ends at" in err


def test_bad_calibration_file(capsys, tmp_path):
    f = tmp_path / "r.toml"
    f.write_text("[robot]\nalpha = 0.9\n")
    code, _, err = run(capsys, "shape", "--a-left", "0.1", "--a-right", "0.1",
                       "--robot-calibration", str(f))
    assert code == 2 and "alpha and beta must both be > 1" in err


def test_simulate_json_reports_the_command_its_a_and_both_models(capsys, tmp_path):
    png = tmp_path / "sim.png"
    code, out, _ = run(capsys, "simulate", "--cycles", "2", "--json", "--plot", str(png),
                       "--quiet")
    assert code == 0
    d = strict_json(out)
    assert d["gait_source"] == "command" and d["command"]["left"]["duty_permille"] == 750
    assert d["command"]["duty_cap_permille"] == 800
    act = d["actuation"]
    assert len(act["t_s"]) == len(act["a_left"]) <= 401 and act["t_s"][-1] == pytest.approx(24)
    # the SMA lags the command: A still falls seconds after the step-off at 6 s
    t, al = np.array(act["t_s"]), np.array(act["a_left"])
    assert 0.6 < act["peak"][0] < 0.75 and 0.05 < np.interp(7.0, t, al) < 0.5
    assert act["sma"]["tau_cool_s"] == 1.2 and act["knot_error"] < 1e-3
    qs, dyn = d["quasi_static"], d["dynamic"]
    assert len(qs["displacement_per_cycle_mm"]) == len(dyn["displacement_per_cycle_mm"]) == 2
    assert d["time_constant_s"] == pytest.approx(10.68, abs=0.01)  # m / c, both feet low
    assert d["friction_units"] == "g/(cm s)" and d["mass_g"] == pytest.approx(42.72)
    # the paper's mass and mu in CGS: the body coasts, the dynamic model is the result
    assert d["solver"] == "dynamic" and "m/c" in d["solver_reason"]
    assert d["displacement_per_cycle_mm"] == dyn["displacement_per_cycle_mm"]
    assert 0.02 < abs(dyn["displacement_per_cycle_mm"][1] - qs["displacement_per_cycle_mm"][1])
    assert d["displacement_per_cycle_body_lengths"][0] == pytest.approx(
        d["displacement_per_cycle_mm"][0] / 89.0)
    assert 0 < d["estimated_error_mm"] < 1e-3  # the default --tol
    assert "quasi-static" in d["paper_assumption"]
    assert png.stat().st_size > 10_000


def test_simulate_text_names_both_models_and_what_the_paper_supports(capsys):
    code, out, _ = run(capsys, "simulate", "--cycles", "1", "--quiet")
    assert code == 0
    assert "through the SMA response" in out and "quasi-static (inertia neglected" in out
    assert "dynamic (m = 42.7 g, m/c up to 10.7 s with mu in g/(cm s))" in out
    assert "the paper's assumption does not hold" in out
    assert "cm" not in out.replace("g/(cm s)", "")  # lengths in mm only


def test_simulate_forced_quasi_static_reverse(capsys):
    code, out, _ = run(capsys, "simulate", "--solver", "quasi-static", "--json",
                       "--direction", "reverse", "--cycles", "1", "--ideal", "--fall-time", "1")
    d = strict_json(out)
    assert code == 0 and d["solver"] == "quasi-static" and d["dynamic"] is None
    assert d["displacement_per_cycle_mm"] == d["quasi_static"]["displacement_per_cycle_mm"]
    assert d["displacement_per_cycle_mm"][0] < 0
    assert d["ideal"]["direction"] == -1 and d["command"] is None


def test_simulate_from_a_gait_file_and_the_idealised_one_differ(capsys):
    code, out, _ = run(capsys, "simulate", "--gait", str(ROOT / "calibration" /
                                                         "stills-left-on.toml"),
                       "--cycles", "1", "--json", "--solver", "quasi-static")
    d = strict_json(out)
    assert code == 0 and d["command"]["right"]["duty_permille"] == 0
    assert max(d["actuation"]["a_right"]) == 0.0 and d["actuation"]["peak"][0] > 0.6
    code, _, err = run(capsys, "simulate", "--amplitude", "0.5")
    assert code == 2 and "--ideal" in err


def test_bad_gait_is_a_clear_error(capsys):
    code, _, err = run(capsys, "simulate", "--rise-time", "9")
    assert code == 2 and "exceeds the actuation time" in err


def test_help_explains(capsys):
    with pytest.raises(SystemExit):
        main(["simulate", "--help"])
    out = capsys.readouterr().out
    assert "--sensitivity" in out and "trapezoid" in out


def test_board_commands_against_the_simulated_board(capsys):
    code, out, _ = run(capsys, "board", "info", "--json")
    assert code == 0 and strict_json(out)["protocol"] == PROTOCOL_VERSION
    code, out, _ = run(capsys, "board", "run-gait", "--rise-time", "0.1", "--actuation-time",
                       "0.2", "--phase-shift", "0.1", "--period", "0.4", "--cycles", "2",
                       "--duty", "600", "--json")
    d = strict_json(out)
    assert code == 0 and d["status"]["cycle"] == 2 and d["gait"]["left"]["duty_permille"] == 600
    assert d["led_edges"] >= 2


def test_board_unreachable_port_is_a_clear_error(capsys):
    code, _, err = run(capsys, "board", "status", "--port", "/dev/no-such-board")
    assert code == 2 and "/dev/no-such-board: cannot open the port" in err


@pytest.mark.parametrize("target", ["model", "track"])
def test_bench_runs_and_reports_errors_beside_times(capsys, target):
    code, out, _ = run(capsys, "bench", target, "--quick", "--json")
    d = strict_json(out)
    assert code == 0 and d["rows"]
    for r in d["rows"]:
        assert r[next(k for k in ("time_s", "ms_per_frame") if k in r)] > 0
    if target == "track":
        ours = [r for r in d["rows"] if r["method"].startswith("ours")]
        assert all(r["misses"] == 0 and r["false_positives"] == 0 for r in ours)
        assert d["decode_vs_track"]["fits_ok"] == d["decode_vs_track"]["frames"]
