"""The experiment engine's hook: a controller that changes the gait every cycle, on the
simulated rig. What the board ran, the cycle bounds, the open-loop prediction, the session
file and replay all follow the gait cycle by cycle."""

import dataclasses

import numpy as np
import pytest

from inchworm_lab import events as ev
from inchworm_lab.experiment.control import CycleResult
from inchworm_lab.experiment.predict import displacement_between
from inchworm_lab.experiment.replay import replay
from inchworm_lab.experiment.rig import SceneOptions, SimulatedRig
from inchworm_lab.experiment.run import RunConfig, run_experiment
from inchworm_lab.model.command import GaitCommand, commanded_actuation
from inchworm_lab.model.locomotion import Locomotion
from inchworm_lab.model.params import RobotParams
from inchworm_lab.session.reader import read_session
from inchworm_lab.session.writer import SessionWriter
from inchworm_lab.store import load_surrogate

# two short gaits that differ in duty and period (each side on 1 s, cooling >= 2 s)
A = GaitCommand.symmetric(rise_ms=500, on_ms=1000, fall_ms=0, phase_ms=500, period_ms=3200,
                          duty_permille=750)
B = GaitCommand.symmetric(rise_ms=300, on_ms=1000, fall_ms=0, phase_ms=600, period_ms=4000,
                          duty_permille=500)


class Alternating:
    """A test controller: after every cycle, the other gait than the one that just ran (it
    takes effect two cycles on: cycle k + 1 is running when cycle k is summed up)."""

    name = "alternating (test)"

    def __init__(self):
        self.seen: list[CycleResult] = []

    def on_cycle(self, result: CycleResult) -> GaitCommand:
        self.seen.append(result)
        return B if result.gait == A else A

    def step_event(self):
        return None


#: what runs: A, A, then after cycle 1 (A) B, after 2 (A) B, after 3 (B) A
RAN = [A, A, B, B, A]


@pytest.fixture(scope="module")
def controlled(tmp_path_factory):
    path = tmp_path_factory.mktemp("control") / "session.mcap"
    robot = RobotParams()
    # the model's lag coils (coil=lag): these gaits' 1 s pulses from cold barely warm the
    # default thermal coils past their transformation start (docs/twin.md: a real wire needs
    # longer or hotter pulses), and the controller's bookkeeping wants cycles that move
    rig = SimulatedRig(robot, SceneOptions.parse("scene://?fps=15&coil=lag"))
    ctl = Alternating()
    try:
        res = run_experiment(rig, robot, RunConfig(A, 5, controller=ctl), [SessionWriter(path)],
                             path)
    finally:
        rig.close()
    return res, path, ctl


def test_the_controller_sees_every_cycle_it_can_still_change(controlled):
    res, _, ctl = controlled
    assert res.exit_status == "ok", res.message
    assert [c.cycle for c in res.cycles] == [1, 2, 3, 4, 5] and all(c.complete
                                                                     for c in res.cycles)
    # after cycles 1-3 (the 4th's gait goes to the 5th's, the 5th is the last)
    assert [r.summary.cycle for r in ctl.seen] == [1, 2, 3]
    assert res.gait_changes == 3 and res.controller == "alternating (test)"
    for r in ctl.seen:
        period = r.gait.period_ms / 1000.0
        assert r.t_s.size > 0.8 * 15 * period  # the cycle's fitted frames at 15 fps
        assert np.all((r.t_s >= 0) & (r.t_s <= period + 1e-9))
        assert np.all(r.sigma_left > 0) and r.faults == 0
        assert r.a_left.max() > 0.3


def test_the_board_runs_the_gait_of_each_cycle(controlled):
    res, path, ctl = controlled
    s = read_session(path)
    sent = [c for c in s.of(ev.Command) if c.name == "SET_NEXT_GAIT"]
    # a gait chosen after cycle k runs from cycle k + 2 (cycle k + 1 has started)
    assert [c.args["from_cycle"] for c in sent] == [3, 4, 5]
    ran = RAN
    # each cycle spans its own gait's period on the board's clock: the left LED rises at each
    # cycle's start (both gaits start the left side at 0 ms)
    rises = [e.board_us for e in s.of(ev.LedEdge) if e.led == 0 and e.level == 1]
    assert np.diff(rises).tolist() == [g.period_ms * 1000 for g in ran[:-1]]
    # and the cycle bounds follow them on the session clock: the simulated rig stamps what
    # the board sends with the virtual time it was made at, so the clock map is exact
    for c, g in zip(res.cycles, ran, strict=True):
        assert (c.end_ns - c.start_ns) / 1e6 == pytest.approx(g.period_ms, abs=0.01)
    # and the coils got each cycle's duty: the telemetry's peak duty per cycle
    tel = s.of(ev.Telemetry)
    for c, g in zip(res.cycles, ran, strict=True):
        inside = [t.duty_left for t in tel if c.start_ns < t.t_ns < c.end_ns]
        assert max(inside) == min(g.left.duty_permille, 800)


def test_the_open_loop_prediction_follows_the_schedule(controlled):
    """Cycle by cycle from the coils' carried state equals the whole schedule at once."""
    res, _, _ = controlled
    robot = RobotParams()
    loc = Locomotion(robot, load_surrogate(robot))
    ran = RAN
    ca = commanded_actuation(ran, len(ran), robot, 800).gait
    bounds = np.concatenate([[0], np.cumsum([g.period_ms for g in ran])]) / 1000.0
    whole = displacement_between(loc, ca.t_s, ca.a_left, ca.a_right, bounds)
    np.testing.assert_allclose([c.predicted_open_loop_mm for c in res.cycles], whole,
                               atol=1e-9)
    np.testing.assert_allclose(res.predicted_open_loop_mm, whole, atol=1e-9)
    # the slower, weaker gait B moves the robot less per cycle than A
    assert whole[2] < whole[1] and whole[3] < whole[4]


def test_replay_rebuilds_the_schedule(controlled):
    res, path, _ = controlled
    again = replay(path, refit=True)
    assert [c.cycle for c in again.cycles] == [1, 2, 3, 4, 5]
    for live, re in zip(res.cycles, again.cycles, strict=True):
        # the replay refits the clock map over all the telemetry, the run over its latest
        assert abs(re.start_ns - live.start_ns) < 2e6 and abs(re.end_ns - live.end_ns) < 2e6
        assert re.predicted_open_loop_mm == pytest.approx(live.predicted_open_loop_mm, abs=1e-9)
        assert re.measured_mm == pytest.approx(live.measured_mm, abs=0.02)


def test_a_controller_cannot_change_a_cycle_that_is_over():
    from inchworm_lab.experiment.cycles import CycleBook
    from inchworm_lab.experiment.predict import OpenLoopPrediction

    robot = RobotParams()
    loc = Locomotion(robot, load_surrogate(robot))
    book = CycleBook(loc, OpenLoopPrediction(loc, A, 3), lambda us: us * 1000)
    book.done.append(dataclasses.replace(ev.CycleSummary(0, 1, 0, 0, 0.0, 0.0, 0.0, 0.0, True)))
    with pytest.raises(ValueError, match="over"):
        book.set_gait(1, B)
    book.set_gait(2, B)
    assert book.gaits == [A, B, B]
