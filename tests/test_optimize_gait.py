"""optimize-gait: candidates the board would refuse never reach the model, the search beats
the paper's gait in the model, and its files are what run, the board and the closed loop
read."""

import json
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from inchworm_lab.board.gait_file import gait_toml_text, read_gait
from inchworm_lab.board.protocol import AckError, GaitCommand, check_next_gait
from inchworm_lab.board.sim import Limits
from inchworm_lab.cli import main
from inchworm_lab.errors import UsageError
from inchworm_lab.experiment.ilc import ShapeTarget
from inchworm_lab.studies.optimize_gait import (
    FALL_SHARE,
    PENALTY,
    PERIOD_MS,
    Objective,
    command_of,
    optimize_gait,
    refusal,
    robust_robots,
    values_of,
)


@settings(max_examples=200, deadline=None)
@given(st.floats(*PERIOD_MS), st.lists(st.floats(0.0, 1.0), min_size=9, max_size=9),
       st.sampled_from([Limits(), Limits(duty_cap_permille=600, max_on_ms=3000,
                                         min_cool_ms=4000, heat_permille=150)]))
def test_every_candidate_is_a_gait_the_board_runs_or_is_refused_before_the_model(
        period, u, limits):
    """The search's values always decode to a valid gait within the pulse, rest and period
    limits; the heat budget alone can be violated, and then the refusal is positive and the
    board (check_next_gait) refuses it too."""
    x = [period, 0.02 + 0.98 * u[0], FALL_SHARE[1] * u[1], 0.02 + 0.98 * u[2],
         limits.duty_cap_permille * u[3], 0.02 + 0.98 * u[4], FALL_SHARE[1] * u[5],
         0.02 + 0.98 * u[6], limits.duty_cap_permille * u[7], u[8]]
    g = command_of(np.array(x), limits)
    assert g.valid()
    for s in g.sides:
        assert s.on_ms + s.fall_ms <= limits.max_on_ms
        assert g.period_ms - s.on_ms - s.fall_ms >= limits.min_cool_ms or g.period_ms < 4200
        assert s.duty_permille <= limits.duty_cap_permille
    answer = check_next_gait(g, limits.duty_cap_permille, limits.max_on_ms,
                             limits.heat_permille)
    if answer != AckError.OK:
        assert refusal(g, limits) > 0
        assert Objective(None, limits)(np.array(x)) >= PENALTY   # robot never consulted


def test_values_of_inverts_command_of():
    g = GaitCommand()
    assert command_of(np.array(values_of(g, Limits())), Limits()) == g


def test_the_search_beats_the_papers_gait_in_the_model(paper):
    d = optimize_gait(paper, generations=1, population=2, seed=1, local_rounds=3)
    assert d.best.per_cycle_mm > d.paper.per_cycle_mm > 3.0
    assert d.gain > 1.0 and d.evaluations > 30
    assert d.history == sorted(d.history)          # the best never gets worse
    g = d.gait()
    assert g.valid() and check_next_gait(g, 800, 6000, 500) == AckError.OK
    assert read_gait_text(gait_toml_text(g)) == g


def read_gait_text(text):
    import tempfile
    from pathlib import Path
    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "g.toml"
        p.write_text(text)
        return read_gait(p)


def test_the_cli_writes_a_gait_and_a_target_that_run_reads(tmp_path, capsys):
    gait, target = tmp_path / "best.toml", tmp_path / "target.toml"
    argv = ["optimize-gait", "--generations", "1", "--population", "2", "--local-rounds", "1",
            "--out", str(gait),
            "--target", str(target), "--json"]
    assert main(argv) == 0
    data = json.loads(capsys.readouterr().out)
    g = read_gait(gait)
    assert data["best"]["command"]["period_ms"] == g.period_ms
    t = ShapeTarget.from_toml(target)
    assert t.period_s == pytest.approx(g.period_ms / 1000)
    assert 0.3 < float(t.a.max()) < 1.0
    assert main(argv) == 2                                       # not over an existing one
    assert "exists" in capsys.readouterr().err


def test_the_geometry_command_prints_and_plots(tmp_path, capsys):
    fig = tmp_path / "g.png"
    assert main(["geometry", "--grid", "15", "--plot", str(fig), "--loop",
                 "0.1,0.3;0.4,0.3;0.4,0.6;0.1,0.6"]) == 0
    text = capsys.readouterr().out
    assert "loop 1: line integral 1.0210" in text
    assert "jump across left foot's mu branch" in text
    assert fig.stat().st_size > 10_000
    assert main(["geometry", "--loop", "0.1,0.3;0.2"]) == 2
    assert "three or more" in capsys.readouterr().err


def test_a_robust_design_scores_by_the_mean_or_the_least_over_its_robots(paper):
    robots = robust_robots(paper, {"f_gnd_cm": (0.03, 0.08), "c_min_cm": (0.15, 0.25)}, 3,
                           seed=2)
    assert len(robots) == 3 and len({r.f_gnd_cm for r in robots}) == 3
    assert all(0.03 <= r.f_gnd_cm <= 0.08 and 0.15 <= r.c_min_cm <= 0.25 for r in robots)
    assert all(r.alpha == paper.alpha for r in robots)          # the rest is kept
    x = np.array(values_of(GaitCommand(), Limits()))
    each = [Objective(r, Limits())(x) for r in robots]
    assert Objective(paper, Limits(), robots=robots)(x) == pytest.approx(np.mean(each))
    assert Objective(paper, Limits(), robots=robots, combine="worst")(x) == max(each)
    assert len(set(each)) == 3                                   # the robots differ


def test_robust_ranges_and_options_are_checked(paper):
    with pytest.raises(UsageError, match="LO < HI"):
        robust_robots(paper, {"f_gnd_cm": (0.1, 0.05)}, 4)
    with pytest.raises(UsageError, match="combine"):
        optimize_gait(paper, combine="median")


def test_the_twin_moves_further_under_the_gait_designed_for_its_identified_coils(
        tmp_path, capsys, monkeypatch):
    """calibration/twin-best-gait.toml is optimize-gait's answer for the robot `identify`
    found in two twin sessions (calibration/twin-identified-robot.toml, README "Gait design"):
    on the twin (its thermal coils and its own contact, which the design never saw) it moves
    the robot further per cycle than the paper's gait, open loop and closed loop."""
    monkeypatch.setenv("INCHWORM_LAB_HOME", str(tmp_path))
    root = Path(__file__).resolve().parents[1] / "calibration"

    def measured(cycles, *extra):
        assert main(["run", "--cycles", str(cycles), "--camera", "scene://?fps=10", "--json",
                     "--quiet", *extra]) == 0
        d = json.loads(capsys.readouterr().out)
        assert d["exit_status"] == "ok", d["message"]
        return [c["measured_mm"] for c in d["cycles"]], d

    paper, _ = measured(1)
    # cycles 1-2 run the designed gait as it is (the closed loop's first correction takes
    # effect in cycle 3), cycles 3-4 the closed loop's corrections of it
    best, d = measured(4, "--gait", str(root / "twin-best-gait.toml"), "--closed-loop",
                       "--target", str(root / "twin-best-target.toml"))
    assert min(best) > 1.3 * paper[0], (best, paper)
    sent = [c["command"] for c in d["control"]]
    assert any(c != sent[0] for c in sent)          # the loop did change the gait
