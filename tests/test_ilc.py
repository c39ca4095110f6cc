"""The shape ILC (experiment/ilc.py): its target, its convergence on coils that are not its
nominal model, no chatter at the camera's noise, freezing outside its convergence condition,
holding on bad trials, and never a command the board would refuse; then a closed-loop run on
the simulated rig, recorded and replayed.

The plant here is a coil whose electrical power and time constants differ from the nominal
(the steady state at duty d is the nominal one at g d: a coil of other resistance), sampled as
the camera samples it (30 fps, Gaussian noise of the fit's sigma), with the gait a controller
returns after cycle k running from cycle k + 2, as on the board."""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from inchworm_lab import events as ev
from inchworm_lab.bench.closed_loop import CoilPlant, loop
from inchworm_lab.board.protocol import AckError, check_next_gait
from inchworm_lab.errors import UsageError
from inchworm_lab.experiment.control import CycleResult
from inchworm_lab.experiment.ilc import Limits, ShapeILC, ShapeTarget, heat_ok
from inchworm_lab.model.command import GaitCommand, duty_table
from inchworm_lab.model.params import RobotParams
from inchworm_lab.model.sma import SmaModel

ROBOT = RobotParams()
GAIT = GaitCommand()


class PoweredLag:
    """The nominal lag with the duty's heating scaled by g (a coil of other resistance: the
    steady state at duty d is the nominal one at g d), its time constants by s and,
    optionally, its strain by k."""

    def __init__(self, side, g, s, k=1.0):
        m = SmaModel.of(ROBOT, side)
        self.g = g
        self.lag = SmaModel(m.a_sat * k, m.d_sat, m.tau_heat_s * s, m.tau_cool_s * s)

    def follow(self, duty, dt_s):
        return self.lag.follow(np.minimum(np.asarray(duty) * self.g, 1.0), dt_s)


def Plant(hidden, noise=0.004, seed=0):
    return CoilPlant([PoweredLag(side, *h) for side, h in enumerate(hidden)], noise, seed)


def trial(k, gait, t, a, noise, faults=0, cycles=99):
    sig = np.full(t.size, max(noise, 1e-3))
    return CycleResult(ev.CycleSummary(k, k, 0, 0, 0.0, 0.0, 0.0), gait, t, a[:, 0], a[:, 1],
                       sig, sig, faults, cycles - k)


def run_loop(hidden, cycles, closed=True, noise=0.004, seed=0, amplitude=None, **kw):
    """(per cycle: true peak error per side, RMS of target - true A per side, the gait that
    ran), and the controller: bench/closed_loop.py's loop on these coils."""
    return loop(Plant(hidden, noise, seed), ROBOT, GAIT,
                ShapeTarget.default(ROBOT, GAIT, amplitude=amplitude), cycles, closed, **kw)


def test_the_default_target_is_the_idealised_trapezoid_the_coil_can_reach():
    t = ShapeTarget.default(ROBOT, GAIT)
    reach = SmaModel.of(ROBOT, 0).steady(0.8)
    amp = min(ROBOT.a_max_cm, 0.9 * reach)
    assert t.a.max() == pytest.approx(amp) and amp < ROBOT.a_max_cm  # 0.75 is out of reach
    left = t.at(np.array([0.0, 1.0, 2.0, 3.9, 4.0 + ROBOT.sma_tau_cool_s]))[:, 0]
    tail = amp * math.exp(-8.0 / ROBOT.sma_tau_cool_s)  # the last cycle's fall, 8 s on
    assert left[:4] == pytest.approx([tail, amp / 2, amp, amp], abs=1e-9)
    assert left[4] == pytest.approx(amp / math.e, rel=1e-6)       # free cooling
    right = t.at(np.array([1.0, 3.0, 6.0]))[:, 1]                 # starts 2 s later
    tail = amp * math.exp(-7.0 / ROBOT.sma_tau_cool_s)
    assert right == pytest.approx([tail, amp / 2, amp], abs=1e-9)
    assert "beyond the nominal coil" in t.description


def test_a_target_file_round_trips_and_bad_ones_are_one_line_errors(tmp_path):
    t = ShapeTarget.default(ROBOT, GAIT, amplitude=0.5)
    f = tmp_path / "target.toml"
    f.write_text(t.to_toml_text())
    back = ShapeTarget.from_toml(f)
    assert back.period_s == t.period_s and np.allclose(back.a, t.a) and np.allclose(back.t_s,
                                                                                   t.t_s)
    (tmp_path / "bad.toml").write_text("[target]\nperiod_ms = 12000\nt_ms = [0, 5]\n")
    with pytest.raises(UsageError, match="not a target file"):
        ShapeTarget.from_toml(tmp_path / "bad.toml")
    (tmp_path / "neg.toml").write_text(
        "[target]\nperiod_ms = 12000\nt_ms = [0, 5]\na_left = [0, -1]\na_right = [0, 0]\n")
    with pytest.raises(UsageError, match="increase within one period"):
        ShapeTarget.from_toml(tmp_path / "neg.toml")
    with pytest.raises(UsageError, match="period"):
        ShapeILC(ROBOT, GaitCommand(period_ms=10000), t)


#: a coil with less than 0.79x the nominal power cannot reach the default target (90 % of what
#: the nominal coil reaches at the 800 permille cap): those are tested against a lower one
@pytest.mark.parametrize("hidden", [
    [(1.4, 1.0), (0.8, 1.0)],     # a hot and a cold coil
    [(1.2, 0.5), (0.85, 2.0)],    # and time constants halved / doubled
    [(1.0, 1.0), (1.0, 1.0)],     # the nominal coil
])
def test_the_peak_reaches_the_target_and_the_error_shrinks(hidden):
    """Within 2 % by cycle 8 on lag coils of other gains and time constants (the thermal
    wire's cycle-3 targets are tests/test_ilc_thermal.py's): the trust region is the short
    one until the model fits a trial to the noise, and a trial that ran the command already
    learned from takes no second step."""
    open_, _ = run_loop(hidden, 8, closed=False)
    closed, ctl = run_loop(hidden, 8)
    for side in (0, 1):
        assert closed[7][0][side] < 0.02, (side, closed[7][0])
        assert closed[7][1][side] <= open_[7][1][side] + 1e-3
        assert closed[2][1][side] <= open_[2][1][side] + 1e-3   # no step makes it worse
    assert not any(s.frozen for s in ctl.steps)


def test_a_gain_error_alone_is_learned_five_times_smaller_than_open_loop():
    # +40 % and -30 % power: a target both coils can reach
    # (by cycle 7: the trust region takes three steps to the hot coil's duty)
    open_, _ = run_loop([(1.4, 1.0), (0.7, 1.0)], 7, closed=False, amplitude=0.5)
    closed, _ = run_loop([(1.4, 1.0), (0.7, 1.0)], 7, amplitude=0.5)
    ratio = open_[6][1] / closed[6][1]
    print(f"\nRMS A error open/closed at cycle 7: {np.round(ratio, 2).tolist()}")
    assert np.all(ratio >= 4.0)


def test_a_coil_that_cannot_reach_the_target_saturates_at_the_cap_without_windup():
    closed, ctl = run_loop([(0.6, 1.0), (1.0, 1.0)], 6)
    duties = [g.left.duty_permille for _, _, g in closed]
    assert duties[-1] == 800 and max(duties) == 800            # the board's duty cap
    assert closed[-1][0][0] > 0.1                               # out of reach, and said so
    # no windup: once the cap holds, the command stays there (nothing accumulates)
    assert duties[3:] == [800] * 3


def _duty_change(a: GaitCommand, b: GaitCommand) -> float:
    """The largest over the sides of the RMS change of the duty waveform between two
    commands, relative to the side's duty amplitude."""
    da, db = duty_table(a), duty_table(b)
    return float(max(np.sqrt(np.mean((da[:, i] - db[:, i]) ** 2)) / max(da[:, i].max(), 1)
                     for i in (0, 1)))


def test_after_convergence_the_command_does_not_chatter_at_the_cameras_noise():
    closed, ctl = run_loop([(1.2, 1.0), (0.9, 1.0)], 22, noise=0.004, seed=3)
    gaits = [g for _, _, g in closed][6:]
    changes = [_duty_change(a, b) for a, b in zip(gaits, gaits[1:], strict=False)]
    print(f"\nlargest cycle-to-cycle change of the duty waveform after cycle 6: "
          f"{100 * max(changes):.2f}%")
    assert max(changes) < 0.01
    assert not any(s.frozen for s in ctl.steps)


def test_outside_its_convergence_condition_the_controller_freezes():
    # no refit of the coil (the nominal model) and gamma 1.9 on coils that strain 1.6x the
    # nominal: gamma r = 3 > 2, so each step overshoots further
    closed, ctl = run_loop([(1.0, 1.0, 1.6), (1.0, 1.0, 1.6)], 12, adapt=False, gamma=1.9,
                           gamma_fine=1.9, amplitude=0.5)
    frozen = [s for s in ctl.steps if s.frozen]
    assert frozen and "worse than its best" in frozen[0].reason
    first = ctl.steps.index(frozen[0])
    # frozen for good: every later trial keeps the best command, and it holds still
    assert all(s.frozen for s in ctl.steps[first:])
    last = [g for _, _, g in closed][-3:]
    assert last[0] == last[1] == last[2]
    worst = max(r.max() for _, r, _ in closed)
    assert closed[-1][1].max() < worst      # it kept the best, not the last


def test_a_fault_or_too_few_frames_keeps_the_command():
    ctl = ShapeILC(ROBOT, GAIT, ShapeTarget.default(ROBOT, GAIT))
    t, _, seen = Plant([(1.3, 1.0), (1.3, 1.0)]).cycle(GAIT)
    assert ctl.on_cycle(trial(1, GAIT, t, seen, 0.004, faults=0x4)) is None
    assert ctl.steps[-1].frozen and "faults" in ctl.steps[-1].reason
    assert ctl.on_cycle(trial(2, GAIT, t[:5], seen[:5], 0.004)) is None
    assert "5 frames fitted" in ctl.steps[-1].reason
    assert ctl.on_cycle(trial(3, GAIT, t, seen, 0.004)) is not None  # then it learns again
    assert not ctl.steps[-1].frozen


@settings(max_examples=15, deadline=None)
@given(cap=st.integers(200, 800), max_on=st.integers(1500, 6000),
       heat=st.integers(60, 500), scale=st.floats(0.0, 1.5), bias=st.floats(-0.3, 0.3),
       seed=st.integers(0, 2**16))
def test_no_command_passes_a_board_ceiling_or_the_heat_budget(cap, max_on, heat, scale, bias,
                                                              seed):
    """Whatever the camera reports (random A, far from any coil), every gait the controller
    sends is one the board accepts as a next gait under its limits, and keeps the windowed
    heat budget the board's supervisor enforces while running."""
    lim = Limits(cap, max_on, heat)
    ctl = ShapeILC(ROBOT, GAIT, ShapeTarget.default(ROBOT, GAIT, cap), lim)
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 12.0, 1 / 15)
    for k in range(1, 4):
        a = np.clip(scale * np.abs(np.sin(t[:, None] * rng.uniform(0.2, 2, 2))) + bias
                    + rng.normal(0, 0.01, (t.size, 2)), 0, None)
        g = ctl.on_cycle(trial(k, ctl.command, t, a, 0.01))
        if g is not None:
            assert g.valid()
            assert check_next_gait(g, cap, max_on, heat) == AckError.OK
            assert all(heat_ok(s, g.period_ms, heat) for s in g.sides)
            assert all(s.duty_permille <= cap for s in g.sides)


@settings(max_examples=6, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(cap=st.integers(200, 800), max_on=st.integers(1500, 6000),
       heat=st.integers(60, 500), scale=st.floats(0.0, 1.5), seed=st.integers(0, 2**16))
def test_the_board_itself_accepts_every_command(board_url, cap, max_on, heat, scale, seed):
    """The same property against the board: the simulated one and the firmware-in-the-loop
    build of the C++ core. Under random limits every gait the controller sends is accepted
    by the board's own SET_NEXT_GAIT check (an AckError would raise)."""
    from inchworm_lab.board.driver import Board
    lim = Limits(cap, max_on, heat)
    ctl = ShapeILC(ROBOT, GAIT, ShapeTarget.default(ROBOT, GAIT, cap), lim)
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 12.0, 1 / 15)
    from inchworm_lab.board.driver import BoardError
    with Board.open(board_url) as b:
        b.set_limits(duty_cap_permille=cap, max_on_ms=max_on, heat_permille=heat)
        try:
            for k in range(1, 4):
                a = np.clip(scale * np.abs(np.sin(t[:, None] * rng.uniform(0.2, 2, 2)))
                            + rng.normal(0, 0.01, (t.size, 2)), 0, None)
                g = ctl.on_cycle(trial(k, ctl.command, t, a, 0.01))
                if g is not None:
                    b.set_next_gait(g)            # raises on the board's refusal
            b.set_next_gait(ctl.command)          # the command it keeps, too
            # and the board does refuse what breaks these limits
            hot = GaitCommand.symmetric(rise_ms=100, on_ms=min(max_on, 6000),
                                        period_ms=12000, duty_permille=cap)
            if check_next_gait(hot, cap, max_on, heat) != AckError.OK:
                with pytest.raises(BoardError, match="too_hot|too_long"):
                    b.set_next_gait(hot)
        finally:
            b.set_limits()                        # the defaults back for the next test


def test_a_closed_loop_run_on_the_simulated_rig_is_recorded_and_replayed(tmp_path):
    """The whole path: the engine hands each cycle's fits to the controller, its gaits go to
    the simulated board (which checks them), its state goes to the session file, and replay
    reads it back."""
    from inchworm_lab.experiment.replay import replay
    from inchworm_lab.experiment.rig import SceneOptions, SimulatedRig
    from inchworm_lab.experiment.run import RunConfig, run_experiment
    from inchworm_lab.session.reader import read_session
    from inchworm_lab.session.writer import SessionWriter

    path = tmp_path / "closed.mcap"
    rig = SimulatedRig(ROBOT, SceneOptions.parse("scene://?fps=15"))
    ctl = ShapeILC(ROBOT, GAIT, ShapeTarget.default(ROBOT, GAIT), Limits.of(rig.board.limits))
    try:
        res = run_experiment(rig, ROBOT, RunConfig(GAIT, 3, controller=ctl),
                             [SessionWriter(path)], path)
    finally:
        rig.close()
    assert res.exit_status == "ok", res.message
    assert [s.cycle for s in res.control] == [1]   # the cycle whose next-but-one can change
    assert all(math.isfinite(s.rms_error_left) and not s.frozen for s in res.control)
    sent = [s for s in res.control if s.command]
    assert res.gait_changes == len(sent) >= 1
    session = read_session(path)
    assert session.of(ev.ControlStep) == res.control
    commands = [c for c in session.of(ev.Command) if c.name == "SET_NEXT_GAIT"]
    assert [GaitCommand.from_values(s.command) for s in sent] == \
        [GaitCommand.from_values(tuple(_values(c.args))) for c in commands]
    assert "control_target_json" not in session.metadata["session"]  # only the CLI adds it
    assert replay(path).control == res.control


def _values(args: dict) -> list[int]:
    left, right = args["left"], args["right"]
    keys = ("start_ms", "rise_ms", "on_ms", "fall_ms", "duty_permille")
    return [args["period_ms"], *(left[k] for k in keys), *(right[k] for k in keys)]
