import json

import pytest

from inchworm_lab.cli import main


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


def test_shape_json(capsys):
    code, out, _ = run(capsys, "shape", "--a-left", "0", "--a-right", "0", "--json")
    assert code == 0
    d = json.loads(out)
    assert d["delta_lambda_mm"] == pytest.approx(22.64, abs=1e-12)
    assert d["feet_distance_mm"] == pytest.approx(89.0, abs=1e-12)
    assert d["com_x_mm"] == pytest.approx(44.5, abs=1e-12)
    assert [s["where"] for s in d["contact_segments"]] == ["whole body"]
    assert len(d["curve_mm"]) == 101


def test_shape_actuated(capsys):
    code, out, _ = run(capsys, "shape", "--a-left", "0.75", "--a-right", "0.2", "--json")
    d = json.loads(out)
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


def test_simulate_json_and_plot(capsys, tmp_path):
    png = tmp_path / "sim.png"
    code, out, _ = run(capsys, "simulate", "--cycles", "2", "--fall-time", "1", "--json",
                       "--plot", str(png), "--quiet")
    assert code == 0
    d = json.loads(out)
    assert d["solver"] == "dynamic"  # the paper's robot: m/c is seconds, phases are 2 s
    assert len(d["displacement_per_cycle_mm"]) == 2
    assert d["displacement_per_cycle_body_lengths"][0] == pytest.approx(
        d["displacement_per_cycle_mm"][0] / 89.0)
    assert 0 < d["estimated_error_mm"] < 1e-3
    assert png.stat().st_size > 10_000


def test_simulate_forced_quasi_static_reverse(capsys):
    code, out, _ = run(capsys, "simulate", "--solver", "quasi-static", "--json",
                       "--direction", "reverse", "--cycles", "1")
    d = json.loads(out)
    assert code == 0 and d["solver"] == "quasi-static"
    assert d["displacement_per_cycle_mm"][0] == pytest.approx(
        -d["quasi_static_displacement_per_cycle_mm"] * -1)
    assert d["displacement_per_cycle_mm"][0] < 0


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
    assert code == 0 and json.loads(out)["protocol"] == 2
    code, out, _ = run(capsys, "board", "run-gait", "--rise-time", "0.1", "--actuation-time",
                       "0.2", "--phase-shift", "0.1", "--period", "0.4", "--cycles", "2",
                       "--duty", "600", "--json")
    d = json.loads(out)
    assert code == 0 and d["status"]["cycle"] == 2 and d["gait"]["left"]["duty_permille"] == 600
    assert d["led_edges"] >= 2


def test_board_unreachable_port_is_a_clear_error(capsys):
    code, _, err = run(capsys, "board", "status", "--port", "/dev/no-such-board")
    assert code == 2 and "/dev/no-such-board: cannot open the port" in err


@pytest.mark.parametrize("target", ["model", "track"])
def test_bench_runs_and_reports_errors_beside_times(capsys, target):
    code, out, _ = run(capsys, "bench", target, "--quick", "--json")
    d = json.loads(out)
    assert code == 0 and d["rows"]
    for r in d["rows"]:
        assert r[next(k for k in ("time_s", "ms_per_frame") if k in r)] > 0
    if target == "track":
        ours = [r for r in d["rows"] if r["method"].startswith("ours")]
        assert all(r["misses"] == 0 and r["false_positives"] == 0 for r in ours)
        assert d["decode_vs_track"]["fits_ok"] == d["decode_vs_track"]["frames"]
