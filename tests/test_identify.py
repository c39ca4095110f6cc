"""`identify` (studies/identify), the actuator half: sessions read onto the board's clock,
both SMA models recovered from synthetic A(t) made by each (noise at the camera's σ), the lag
chosen for lag data and the thermal model for thermal data, what the data cannot determine
named, and the recorded sample session end to end (library and CLI)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from inchworm_lab import events as ev
from inchworm_lab.cli import main
from inchworm_lab.model.command import GaitCommand, SideGait, duty_table
from inchworm_lab.model.params import RobotParams
from inchworm_lab.model.sma import response
from inchworm_lab.session.reader import read_session
from inchworm_lab.session.schedule import duty_cap_permille, gait_schedule
from inchworm_lab.session.writer import SessionWriter
from inchworm_lab.store import read_robot
from inchworm_lab.studies.identify import IdentifyError, identify, identify_data
from inchworm_lab.studies.identify.actuator import holdout, plateau_levels
from inchworm_lab.studies.identify.contact import NOT_IDENTIFIED
from inchworm_lab.studies.identify.sessions import SessionData, _board_duty, read_identification

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "recordings" / "sample-simulated.mcap"
#: the median σ of A the shape fit gave on the sample session's frames
CAMERA_SIGMA = 4e-4

LAG_TRUTH = RobotParams(gain_left=0.70, gain_right=0.82, sma_tau_heat_s=0.30,
                        sma_tau_cool_s=1.4)
THERMAL_TRUTH = RobotParams(
    sma_model="thermal", gain_left=0.72, gain_right=0.80, sma_thermal_tau_s=(0.6, 0.75),
    sma_thermal_heat_start=(0.2, 0.15), sma_thermal_heat_finish=(0.55, 0.6),
    sma_thermal_cool_start=(0.4, 0.45), sma_thermal_cool_finish=(0.08, 0.05))


def truth_of(p: RobotParams) -> dict[tuple[str, str], float]:
    """The identified estimates' (side, name) -> the true value."""
    if p.sma_model == "lag":
        return {("left", "gain_left"): p.gain_left, ("right", "gain_right"): p.gain_right,
                ("both", "tau_heat_s"): p.sma_tau_heat_s, ("both", "tau_cool_s"):
                p.sma_tau_cool_s, ("both", "duty_saturation"): p.sma_duty_saturation}
    out = {}
    for k, side in enumerate(("left", "right")):
        out[(side, "gain")] = (p.gain_left, p.gain_right)[k]
        for name in ("tau_s", "power", "heat_start", "heat_finish", "cool_start",
                     "cool_finish"):
            out[(side, name)] = getattr(p, f"sma_thermal_{name}")[k]
    return out


def synthetic(truth: RobotParams, seed: int, cycles: int = 3, fps: float = 10.0,
              sigma: float = CAMERA_SIGMA, gaits: list[GaitCommand] | None = None
              ) -> SessionData:
    """A session as a camera would measure `truth`'s coils under the paper's gait: frames at
    `fps` (random phase), A with Gaussian noise of `sigma`, the duty every ms."""
    rng = np.random.default_rng(seed)
    gaits = gaits or [GaitCommand()] * cycles
    lead = 1000
    duty = np.zeros((lead + sum(g.period_ms for g in gaits) + 500, 2))
    row = lead
    for g in gaits:
        duty[row:row + g.period_ms] = duty_table(g, 800) / 1000.0
        row += g.period_ms
    a = response(truth, duty, 1e-3).a
    grid = -lead / 1000 + np.arange(a.shape[0]) * 1e-3
    end = sum(g.period_ms for g in gaits) / 1000
    t = np.arange(-0.3, end + 0.3, 1 / fps) + rng.uniform(0, 1 / fps)
    clean = np.stack([np.interp(t, grid, a[:, k]) for k in (0, 1)], axis=1)
    bounds = np.cumsum([0.0] + [g.period_ms / 1000 for g in gaits])
    return SessionData(Path(f"synthetic-{truth.sma_model}-{seed}.mcap"), t,
                       clean + rng.normal(0, sigma, clean.shape), np.full_like(clean, sigma),
                       duty, -lead / 1000, bounds, len(gaits), "synthetic", None, list(gaits))


def pulls(result, truth: RobotParams) -> dict[str, float]:
    """(estimate - truth) / σ of every estimate the fit calls determined."""
    fit = result.actuator.lag if truth.sma_model == "lag" else result.actuator.thermal
    true = truth_of(truth)
    return {f"{e.side}:{e.name}": (e.value - true[(e.side, e.name)]) / e.sigma
            for e in fit.estimates if e.status == "determined"}


# -- sessions ---------------------------------------------------------------------------------
def test_the_sample_session_on_the_boards_clock():
    """The recorded sample: frames, duty and cycle on one clock, checked by the simulated
    board's own SMA (the default lag, which the sample's robot calibration states): its
    response to the reconstructed duty predicts the measured A to the fit's σ (a clock or
    duty misplaced by 10 ms would cost χ² per frame > 10)."""
    d = read_identification(SAMPLE)
    assert d.complete_cycles == 1 and np.allclose(d.cycle_bounds_s, [0.0, 12.0])
    # 0.4 s of frames before START (the camera runs first), then 12.8 s at 10 fps
    assert d.t_s.size == 132 and d.t_s[0] == pytest.approx(-0.4) and np.all(np.diff(d.t_s) > 0)
    assert "telemetry" in d.duty_source and "all agree" in d.duty_source
    # the trapezoid: the left side ramps from the cycle's start, the right 2 s later
    assert np.allclose(d.duty_at(np.array([-0.5, 1.0, 3.0, 4.5]))[:, 0],
                       [0.0, 0.375, 0.75, 0.0], atol=1e-3)
    assert d.duty_at(np.array([1.999]))[0, 1] == 0 and d.duty_at(np.array([3.0]))[0, 1] > 0
    a = response(d.robot, d.duty, 1e-3).a
    grid = d.duty_start_s + np.arange(a.shape[0]) * 1e-3
    for side in (0, 1):
        chi2 = np.mean(((np.interp(d.t_s, grid, a[:, side]) - d.a[:, side])
                        / d.sigma_a[:, side]) ** 2)
        assert chi2 < 3.0
        shifted = np.interp(d.t_s + 0.01, grid, a[:, side])
        assert np.mean(((shifted - d.a[:, side]) / d.sigma_a[:, side]) ** 2) > 10.0


def test_the_boards_telemetry_overrides_the_command():
    """Where the board reports another duty than the gait's (a coil held off to cool), the
    telemetry is taken and held to its next sample; where it agrees, the command's ms."""
    cmd = np.zeros((200, 2))
    cmd[:, 0] = np.arange(200)  # a ramp, permille
    tel = [ev.Telemetry(0, 1000 * k, 0, k, int(cmd[k, 0]), 0, 0, 0) for k in range(0, 200, 20)]
    tel[4] = replace(tel[4], duty_left=0)    # at 80 ms the board held the left coil off
    duty, used, bad = _board_duty(cmd, tel, 0)
    assert used == 10 and bad == 1
    assert np.all(duty[80:100, 0] == 0) and np.array_equal(duty[:80], cmd[:80])
    assert np.array_equal(duty[100:], cmd[100:])


def test_the_gait_schedule_follows_a_controllers_changes():
    s = read_session(SAMPLE)
    assert gait_schedule(s) == [GaitCommand.symmetric()] and duty_cap_permille(s) == 800
    other = GaitCommand(9000, SideGait(0, 1000, 3000, 0, 600), SideGait(1000, 1000, 3000, 0,
                                                                           600))
    s.metadata["session"]["cycles"] = "3"
    s.events.append(ev.Command(0, "SET_NEXT_GAIT", {**other.__dict__, "left": other.left.__dict__,
                                                    "right": other.right.__dict__,
                                                    "from_cycle": 2, "controller": "x"}))
    assert gait_schedule(s) == [GaitCommand.symmetric(), other, other]
    del s.metadata["session"]["gait_json"]
    assert gait_schedule(s) is None


def _rewrite(tmp_path, name, keep):
    """The sample session written anew with only the events `keep(event)` returns (or
    changes)."""
    path = tmp_path / name
    w = SessionWriter(path)
    try:
        for e in read_session(SAMPLE).events:
            e = keep(e)
            if e is not None:
                w.handle(e)
    finally:
        w.close()
    return path


def test_sessions_that_cannot_identify_say_why(tmp_path):
    no_fit = _rewrite(tmp_path, "nofit.mcap", lambda e: replace(e, fit_ok=False)
                      if isinstance(e, ev.Frame) else e)
    with pytest.raises(IdentifyError, match="0 frame.s. with a shape fit"):
        identify([no_fit])
    t_end = read_session(SAMPLE).frames[60].t_ns
    short = _rewrite(tmp_path, "short.mcap", lambda e: None if isinstance(e, ev.Frame) and
                     e.t_ns > t_end else e)
    with pytest.raises(IdentifyError, match="too few cycles"):
        identify([short])
    no_gait = _rewrite(tmp_path, "video.mcap", lambda e: ev.SessionStart(e.t_ns, {
        k: v for k, v in e.metadata.items() if k != "gait_json"})
        if isinstance(e, ev.SessionStart) else e)
    with pytest.raises(IdentifyError, match="no board gait"):
        identify([no_gait])
    with pytest.raises(IdentifyError, match="no session"):
        identify([])


def test_holdout_is_the_last_third_of_the_cycles():
    three = synthetic(LAG_TRUTH, 0, cycles=3)
    six = synthetic(LAG_TRUTH, 0, cycles=6)
    one = synthetic(LAG_TRUTH, 0, cycles=1)
    (h3, h6, h1), text = holdout([three, six, one])
    assert np.array_equal(h3, three.t_s >= 24.0) and np.array_equal(h6, six.t_s >= 48.0)
    assert h1.mean() == pytest.approx(1 / 3, abs=0.05)
    assert "cycle 3 of 3" in text and "cycles 5-6 of 6" in text and "last third" in text
    assert plateau_levels([three], 0) == [750]


# -- identification on synthetic truth ------------------------------------------------------
def test_lag_data_are_identified_as_the_lag():
    """A(t) from the first-order lag (gains 0.70/0.82, taus 0.30/1.4 s, away from the base's):
    the lag is chosen (not the richer model), its parameters recovered within 2σ, and the
    written calibration is the truth's actuator."""
    r = identify_data([synthetic(LAG_TRUTH, 1)], RobotParams(), starts=4)
    a = r.actuator
    z = pulls(r, LAG_TRUTH)
    print("lag pulls:", {k: round(v, 2) for k, v in z.items()})
    assert a.chosen == "lag" and "does not predict the held-out cycles better" in a.reason
    assert set(z) == {"left:gain_left", "right:gain_right", "both:tau_heat_s",
                      "both:tau_cool_s"} and all(abs(v) < 3 for v in z.values())
    assert a.lag.chi2_red == pytest.approx(1.0, abs=0.25) and a.thermal.chi2_red > 10
    assert r.params.sma_model == "lag" and r.params.sma_tau_cool_s == pytest.approx(1.4, rel=2e-3)
    assert a.fit.heldout_rms < 1.2 * CAMERA_SIGMA < a.base_heldout_rms
    assert r.contact.status == NOT_IDENTIFIED and "no session holds the body's pose" in \
        r.report()


def test_thermal_data_are_identified_as_thermal():
    """A(t) from the thermal model with hysteresis and a dead zone: the thermal model is
    chosen, every window edge and time constant recovered within 3σ, and the held-out A
    predicted to the camera's σ where the lag misses by far more."""
    r = identify_data([synthetic(THERMAL_TRUTH, 2)], RobotParams(), starts=8, seed=2)
    a = r.actuator
    z = pulls(r, THERMAL_TRUTH)
    print("thermal pulls:", {k: round(v, 2) for k, v in z.items()})
    assert a.chosen == "thermal" and "predicts the held-out cycles better" in a.reason
    assert len(z) == 12 and all(abs(v) < 3 for v in z.values())
    assert a.thermal.heldout_rms < 1.2 * CAMERA_SIGMA and a.lag.heldout_rms > 20 * CAMERA_SIGMA
    p = r.params
    assert p.sma_model == "thermal" and p.sma_thermal_heat_start == pytest.approx(
        THERMAL_TRUTH.sma_thermal_heat_start, abs=0.01)


def test_each_sides_own_lag_checks_the_shared_time_constants():
    """The calibration's lag shares its time constants: the check fits each side's own and
    says whether they agree (the lag truth: yes; coils with other constants: no)."""
    same = identify_data([synthetic(LAG_TRUTH, 4)], RobotParams(), starts=1)
    assert "they agree" in same.actuator.lag.notes[0]
    left, right = synthetic(LAG_TRUTH, 5), synthetic(LAG_TRUTH.replace(
        sma_tau_heat_s=0.5, sma_tau_cool_s=0.9), 5)
    mixed = replace(left, a=np.stack([left.a[:, 0], right.a[:, 1]], axis=1))
    r = identify_data([mixed], RobotParams(), starts=1)
    assert "they differ" in r.actuator.lag.notes[0] and "they differ" in r.report()


class PicklingMap:
    """A task map that sends every case and result through pickle, as a cluster's (Dask's
    `Client.map`) would, and counts them."""

    def __init__(self):
        self.cases = 0

    def map(self, fn, cases, progress=None, label="tasks"):
        import pickle
        out = []
        for case in cases:
            self.cases += 1
            remote_fn, remote_case = pickle.loads(pickle.dumps((fn, case)))
            out.append(pickle.loads(pickle.dumps(remote_fn(remote_case))))
        return out


def test_the_fits_go_through_any_task_map():
    """Every least-squares start is a picklable case of a top-level function: a map that
    pickles them (as a cluster does) gives the serial result."""
    data = [synthetic(THERMAL_TRUTH, 6, cycles=2)]
    tm = PicklingMap()
    remote = identify_data(data, RobotParams(), task_map=tm, starts=3)
    local = identify_data(data, RobotParams(), starts=3)
    assert tm.cases == 4 + 2 + 2 * 3  # the lag's starts, its per-side check, 3 per side
    assert remote.params == local.params and remote.actuator.chosen == "thermal"


def test_what_the_data_cannot_determine_is_named():
    """A left coil whose heating window ends above the temperature 750 ‰ reaches never
    transforms fully: its gain and window top trade against each other (a flat direction),
    which the report names; the right coil, fully transformed, stays determined."""
    deep = THERMAL_TRUTH.replace(sma_thermal_heat_finish=(0.9, 0.6),
                                 sma_thermal_cool_start=(0.5, 0.45))
    r = identify_data([synthetic(deep, 0)], RobotParams(), starts=8)
    th = r.actuator.thermal
    assert r.actuator.chosen == "thermal"
    undetermined = {(e.side, e.name) for e in th.estimates if e.status == "not determined"}
    assert {("left", "gain"), ("left", "heat_finish")} <= undetermined
    assert not any(side == "right" for side, _ in undetermined)
    assert any(f.startswith("left:") and "gain" in f and "heat_finish" in f for f in th.flat)
    assert "not determined by these data (chosen model): gain (left)" in r.report()


def test_two_duty_levels_make_the_saturation_observable():
    """Cycles at 750 and at 450 ‰: the lag's duty saturation scale (and the thermal model's
    power exponent) are fitted (one level keeps them from the base, and says so)."""
    truth = LAG_TRUTH.replace(sma_duty_saturation=0.35)
    low = GaitCommand.symmetric(duty_permille=450)
    data = synthetic(truth, 3, gaits=[GaitCommand(), low, GaitCommand(), low])
    r = identify_data([data], RobotParams(), starts=2)
    sat = next(e for e in r.actuator.lag.estimates if e.name == "duty_saturation")
    assert sat.status == "determined" and abs(sat.value - 0.35) < 3 * sat.sigma
    assert all(e.status != "fixed" for e in r.actuator.thermal.estimates if e.name == "power")
    assert r.actuator.lag.k == 5 and r.actuator.thermal.k == 14
    one = identify_data([synthetic(truth, 3)], RobotParams(), starts=2)
    assert next(e for e in one.actuator.lag.estimates if e.name == "duty_saturation"
                ).status == "fixed"
    assert any("one duty level" in n for n in one.actuator.notes)


@pytest.mark.slow
@pytest.mark.parametrize("truth", [LAG_TRUTH, THERMAL_TRUTH], ids=["lag", "thermal"])
def test_recovery_coverage_over_seeds(truth):
    """Five seeded sessions per model: the model is chosen every time and the estimates it
    calls determined lie within 2σ of the truth in most cases (printed: the coverage)."""
    hits = total = 0
    for seed in range(5):
        r = identify_data([synthetic(truth, 100 + seed)], RobotParams(), starts=6, seed=seed)
        assert r.actuator.chosen == truth.sma_model
        z = pulls(r, truth)
        hits += sum(abs(v) <= 2 for v in z.values())
        total += len(z)
    print(f"{truth.sma_model}: {hits}/{total} estimates within 2σ ({hits / total:.0%})")
    assert hits / total >= 0.75


# -- end to end -------------------------------------------------------------------------------
def test_identify_the_sample_session():
    """The recorded simulated session (one cycle: its last third held out): the identified
    lag predicts the held-out A(t) no worse than the calibration it was recorded with, whose
    lag the simulated board runs."""
    r = identify([SAMPLE], starts=4, contact=False)
    a = r.actuator
    print(f"sample: held-out RMS of A {a.base_heldout_rms:.3e} (recorded calibration) -> "
          f"{a.lag.heldout_rms:.3e} (identified lag); chosen {a.chosen}")
    assert a.lag.heldout_rms <= 1.02 * a.base_heldout_rms
    assert r.base_source.startswith("the calibration sample-simulated.mcap")
    assert r.params.replace(**{f: getattr(r.base, f) for f in (
        "gain_left", "gain_right", "sma_tau_heat_s", "sma_tau_cool_s", "sma_model",
        *[n for n in RobotParams.__dataclass_fields__ if n.startswith("sma_thermal")])}
    ) == r.base  # nothing but the actuator changed
    assert "last third of its time" in a.heldout


def test_cli_identify(tmp_path, capsys):
    out, fig = tmp_path / "robot.toml", tmp_path / "identify.png"
    assert main(["identify", str(SAMPLE), "--out", str(out), "--plot", str(fig), "--starts",
                 "2", "--contact-starts", "1", "--profile-points", "3", "--quiet"]) == 0
    text = capsys.readouterr().out
    assert "chosen:" in text and "contact and friction: the measured foot" in text
    assert "held-out displacement error per cycle" in text
    p = read_robot(out)
    head = out.read_text().split("[robot]")[0]
    assert "sample-simulated.mcap" in head and "±" in head and p.sma_model in ("lag", "thermal")
    assert fig.stat().st_size > 10_000
    before = out.read_bytes()
    assert main(["identify", str(SAMPLE), "--out", str(out), "--quiet", "--actuator-only"]) == 2
    assert "exists: give --overwrite" in capsys.readouterr().err and out.read_bytes() == before
    junk = tmp_path / "junk.mcap"
    junk.write_text("not a session")
    assert main(["identify", str(junk), "--out", str(tmp_path / "x.toml")]) == 2
    assert "not a session file" in capsys.readouterr().err
    assert not (tmp_path / "x.toml").exists()
    assert main(["identify", str(SAMPLE), "--out", str(tmp_path / "j.toml"), "--json",
                 "--starts", "1", "--actuator-only"]) == 0
    import json
    data = json.loads(capsys.readouterr().out)
    assert data["identify"]["actuator"]["chosen"] in ("lag", "thermal")
    assert data["identify"]["contact"]["status"] == NOT_IDENTIFIED


def test_simulate_uses_an_identified_thermal_actuator(tmp_path, capsys):
    """A calibration holding the thermal model drives `simulate`'s open-loop A(t) (and says
    so in the text)."""
    path = tmp_path / "thermal.toml"
    path.write_text(THERMAL_TRUTH.to_toml_text())
    assert main(["simulate", "--robot-calibration", str(path), "--cycles", "1", "--solver",
                 "quasi-static", "--quiet"]) == 0
    assert "thermal model, time constants 0.6 / 0.75 s" in capsys.readouterr().out
    from inchworm_lab.studies.simulate import _sma
    assert _sma(THERMAL_TRUTH)["tau_s"] == [0.6, 0.75] and _sma(RobotParams())["model"] == "lag"


def test_the_runs_prediction_uses_an_identified_thermal_actuator():
    """The open-loop prediction every run makes (experiment/predict.py) goes through the
    calibration's SMA model: a thermal calibration predicts its own A(t)'s displacement, not
    the lag's."""
    from inchworm_lab.experiment.predict import OpenLoopPrediction, displacement_between
    from inchworm_lab.model.command import commanded_actuation
    from inchworm_lab.model.locomotion import Locomotion
    from inchworm_lab.store import load_surrogate
    g = GaitCommand()
    sur = load_surrogate(RobotParams())
    lag = OpenLoopPrediction(Locomotion(RobotParams(), sur), g, 1).cycle_mm(1)
    thermal_loc = Locomotion(THERMAL_TRUTH, sur)
    thermal = OpenLoopPrediction(thermal_loc, g, 1, duty_cap=800).cycle_mm(1)
    ca = commanded_actuation(g, 1, THERMAL_TRUTH, 800).gait
    direct = float(displacement_between(thermal_loc, ca.t_s, ca.a_left, ca.a_right,
                                        np.array([0.0, 12.0]))[0])
    print(f"one cycle: {lag:.4f} mm (default lag), {thermal:.4f} mm (thermal calibration)")
    assert thermal == pytest.approx(direct, abs=1e-12) and abs(thermal - lag) > 0.05


@pytest.mark.slow
def test_a_session_whose_board_held_the_coils_off(tmp_path):
    """A recorded session whose gait leaves the coils less than the board's 2 s cooling time:
    the board holds them off at the next cycle's start. The duty from its telemetry (and LED
    edges) identifies the simulated board's own lag (0.75, 0.35 s, 1.2 s) to 1%; the
    commanded gait alone, which the board did not run, would not."""
    from inchworm_lab.studies.identify.sessions import _command_duty
    path = tmp_path / "hold.mcap"
    # the board's coils the lag, its markers where the fit assumes them (the twin's default
    # glues them up to ~0.6 mm off, which biases the fitted A by a few percent)
    assert main(["run", "--cycles", "3", "--period", "2.5", "--rise-time", "0.3",
                 "--actuation-time", "1.2", "--phase-shift", "0.4", "--camera",
                 "scene://?fps=12&coil=lag&marker_sigma_mm=0", "--out", str(path),
                 "--quiet"]) == 0
    d = read_identification(path)
    assert "differ from the commanded gait" in d.duty_source and "LED edges" in d.duty_source
    r = identify_data([d], starts=1, contact=False)
    lag = {e.name: e.value for e in r.actuator.lag.estimates}
    print("held coils:", r.actuator.chosen, lag)
    assert r.actuator.chosen == "lag"
    assert lag["gain_left"] == pytest.approx(0.75, rel=0.01)
    assert lag["tau_heat_s"] == pytest.approx(0.35, rel=0.01)
    assert lag["tau_cool_s"] == pytest.approx(1.2, rel=0.01)
    cmd = _command_duty(d.gaits, 800, int(round(-d.duty_start_s * 1000)), d.duty.shape[0])
    naive = identify_data([replace(d, duty=cmd / 1000.0)], starts=1, contact=False)
    assert naive.actuator.lag.chi2_red > 100 * r.actuator.lag.chi2_red
