"""Sessions as identification data: per fitted frame the measured A of both sides with its σ
and the body's pose (the left foot's x with its σ, the rotation), and per board millisecond
the duty each coil was driven with, on one clock (the board's, in seconds from the first
cycle's start), with the cycles' bounds.

* The clock: the board's µs against the session's ns, refitted from the recorded telemetry
  (clocks.ClockSync, as a replay does; from the LED edges when no telemetry was recorded);
  each frame's capture time goes to board time through it.
* The first cycle's start: where the board's own cycle clock puts it (each telemetry sample
  carries the board time, the cycle and the ms into it), else the leading side's first LED
  edge less the ms its duty takes to leave zero.
* The duty: the gait of each cycle (session/schedule.py: the run's gait and a controller's
  changes) through the firmware's integer trapezoid (model/command.py), capped by the board's
  duty cap, every millisecond. Where the board's telemetry (every 20 ms while running) reports
  another duty than that (a coil held off to cool, a fault), the telemetry is taken, held
  until its next sample: the board's word over the command's; and then the LED edges (a
  coil's LED is lit while its duty is above zero) time the switching off and on to the µs.

Before the first cycle and after the last the duty is zero; the coils are taken as cold one
second before the first cycle (the board drives nothing before START).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ... import events as ev
from ...clocks import ClockError, ClockSync
from ...errors import InchwormError
from ...jsonable import no_json
from ...model.command import GaitCommand, duty_table, gait_duty
from ...model.params import ParameterError, RobotParams
from ...session.reader import Session, read_session
from ...session.schedule import duty_cap_permille, gait_schedule

#: the coils are cold this long before the first cycle (the grid's start), s
LEAD_S = 1.0
#: a telemetry duty this close to the command's (permille) agrees with it
AGREE_PERMILLE = 1


class IdentifyError(InchwormError):
    """Sessions that cannot identify the robot; the message says which and why."""


@dataclass(frozen=True)
class SessionData:
    """One session on the board's clock, times in s from its first cycle's start."""

    path: Path
    #: fitted frames (fit ok, finite A and σ > 0)
    t_s: np.ndarray = field(repr=False)
    a: np.ndarray = field(repr=False)          # (n, 2) A_L, A_R
    sigma_a: np.ndarray = field(repr=False)    # (n, 2) their 1-σ from the shape fit
    #: the duty (0..1) of each coil in each board millisecond from duty_start_s on, (m, 2)
    duty: np.ndarray = field(repr=False)
    duty_start_s: float
    #: the cycles' starts and the last one's end, s (cycles + 1 values)
    cycle_bounds_s: np.ndarray = field(repr=False)
    #: the cycles the frames cover from start to end
    complete_cycles: int
    #: where the duty came from, in words
    duty_source: str
    #: the robot calibration the run used (None when the file holds none)
    robot: RobotParams | None = no_json(default=None)
    gaits: list[GaitCommand] = no_json(default_factory=list)
    notes: tuple[str, ...] = ()
    #: per fitted frame the body's pose from the shape fit: the left foot's x in the
    #: locomotion plane (mm) and its 1-σ (NaN where the fit gave none), and the body's
    #: rotation in the image plane (rad); empty where the session holds none (the right foot
    #: and the centre of mass are the left foot plus the shape's S(A) and CoM_x(A):
    #: `right_foot_x_mm`)
    foot_x_mm: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    sigma_foot_x_mm: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)
    theta_rad: np.ndarray = field(default_factory=lambda: np.empty(0), repr=False)

    dt_s = 1e-3

    @property
    def span_s(self) -> tuple[float, float]:
        return float(self.t_s[0]), float(self.t_s[-1])

    def duty_at(self, t_s: np.ndarray) -> np.ndarray:
        """The duty (n, 2) in force at times t_s (zero outside the grid)."""
        k = np.floor((np.asarray(t_s, float) - self.duty_start_s) / self.dt_s).astype(int)
        ok = (k >= 0) & (k < self.duty.shape[0])
        out = np.zeros((k.size, 2))
        out[ok] = self.duty[k[ok]]
        return out

    @property
    def has_pose(self) -> bool:
        """Whether the frames carry the body's pose (the foot over time)."""
        return self.foot_x_mm.size == self.t_s.size and bool(np.isfinite(self.foot_x_mm).all())

    def right_foot_x_mm(self, sigma_min_cm: float, delta_lambda_cm: np.ndarray) -> np.ndarray:
        """The right foot per frame: the left foot plus the feet's distance S = σ_min + Δλ(A)
        (mm) of the fitted shape."""
        return self.foot_x_mm + 10.0 * (sigma_min_cm + np.asarray(delta_lambda_cm, float))

    def describe(self) -> str:
        return (f"{self.path.name}: {self.t_s.size} fitted frames over "
                f"{self.span_s[1] - self.span_s[0]:.1f} s, {self.complete_cycles} complete "
                f"cycle(s), duty from {self.duty_source}")


def _clock(session: Session, telemetry: list[ev.Telemetry]) -> tuple[ClockSync, str]:
    clock = ClockSync(keep=10**7)
    samples = [(t.board_us, t.t_ns) for t in telemetry]
    what = "telemetry"
    if len(samples) < 2:
        samples = [(e.board_us, e.t_ns) for e in session.of(ev.LedEdge)]
        what = "LED edges"
    if any(b1 < b0 for (b0, _), (b1, _) in zip(samples, samples[1:], strict=False)):
        raise IdentifyError(f"{session.path}: the board's clock went back during the session "
                            "(a board reset): identify the parts before and after it apart")
    for b, h in samples:
        clock.add(b, h)
    try:
        clock.fit()
    except ClockError as exc:
        raise IdentifyError(f"{session.path}: cannot place the board's time ({what}: {exc})"
                            ) from None
    return clock, what


def _first_cycle_us(session: Session, telemetry: list[ev.Telemetry],
                    gaits: list[GaitCommand]) -> int:
    """The board µs at which cycle 1 began."""
    starts = np.cumsum([0] + [1000 * g.period_ms for g in gaits])
    upper = []
    for t in telemetry:
        if 0 <= t.cycle < len(gaits) and (t.phase_ms > 0 or t.duty_left or t.duty_right):
            # the cycle began in (board_us - (phase + 1) ms, board_us - phase ms]
            upper.append(t.board_us - 1000 * t.phase_ms - int(starts[t.cycle]))
    if upper:
        return int(min(upper))
    lead = gaits[0].lead
    rising = [e.board_us for e in session.of(ev.LedEdge) if e.led == lead and e.level == 1]
    if not rising:
        raise IdentifyError(f"{session.path}: neither telemetry nor an LED edge places the "
                            "first cycle")
    first_on = next((ms for ms in range(gaits[0].period_ms)
                     if gait_duty(gaits[0], ms, lead) > 0), 0)
    return int(rising[0] - 1000 * first_on)


def _command_duty(gaits: Sequence[GaitCommand], cap: int, lead_ms: int, n_ms: int
                  ) -> np.ndarray:
    """Permille per board ms from lead_ms before cycle 1 on, n_ms rows: the schedule's."""
    out = np.zeros((n_ms, 2))
    row = lead_ms
    tables: dict[GaitCommand, np.ndarray] = {}
    for g in gaits:
        if row >= n_ms:
            break
        if g not in tables:
            tables[g] = duty_table(g, cap)
        take = min(g.period_ms, n_ms - row)
        out[row:row + take] = tables[g][:take]
        row += g.period_ms
    return out


def _board_duty(cmd: np.ndarray, telemetry: list[ev.Telemetry], origin_us: int
                ) -> tuple[np.ndarray, int, int]:
    """The command's duty corrected by the telemetry: between two samples the command where
    the first agrees with it, else the first's duty held. Returns (duty, samples used,
    samples that disagreed)."""
    out = cmd.copy()
    rows = [((t.board_us - origin_us) // 1000, (t.duty_left, t.duty_right)) for t in telemetry]
    rows = [(k, d) for k, d in rows if 0 <= k < cmd.shape[0]]
    bad = 0
    for i, (k, d) in enumerate(rows):
        if max(abs(cmd[k, 0] - d[0]), abs(cmd[k, 1] - d[1])) <= AGREE_PERMILLE:
            continue
        bad += 1
        end = rows[i + 1][0] if i + 1 < len(rows) else cmd.shape[0]
        out[k:end] = d
    return out, len(rows), bad


def _led_on(edges: list[ev.LedEdge], origin_us: int, n_ms: int) -> np.ndarray | None:
    """Per board ms and side, whether the board's LED (lit while the coil's duty is above
    zero) was on, from its edges (off before the first); None without edges."""
    if not edges:
        return None
    on = np.zeros((n_ms, 2), bool)
    for side in (0, 1):
        level, row = False, 0
        for e in sorted((e for e in edges if e.led == side), key=lambda e: e.board_us):
            k = min(max((e.board_us - origin_us) // 1000, 0), n_ms)
            on[row:k, side] = level
            level, row = bool(e.level), k
        on[row:, side] = level
    return on


def read_identification(path: str | Path) -> SessionData:
    """One session file as identification data (a clear error when it cannot be)."""
    session = read_session(path)
    p = session.path
    gaits = gait_schedule(session)
    if gaits is None:
        raise IdentifyError(f"{p}: no board gait recorded (a tracked video?): identification "
                            "needs the duty the coils were driven with")
    ok = [f for f in session.frames if f.fit_ok and math.isfinite(f.a_left) and
          math.isfinite(f.a_right) and f.sigma_a_left > 0 and f.sigma_a_right > 0]
    if len(ok) < 10:
        raise IdentifyError(f"{p}: {len(ok)} frame(s) with a shape fit ({len(session.frames)} "
                            "frames): identification needs the measured A(t)")
    telemetry = sorted(session.of(ev.Telemetry), key=lambda t: t.board_us)
    clock, clock_from = _clock(session, telemetry)
    cycle0_us = _first_cycle_us(session, telemetry, gaits)
    # the frames on the board's clock: the clock map is linear, inverted through two points
    b0 = cycle0_us
    b1 = b0 + 1000 * sum(g.period_ms for g in gaits)
    h0, h1 = clock.to_host_ns(b0), clock.to_host_ns(b1)
    t_ns = np.array([f.t_ns for f in ok], dtype=np.int64)
    t_s = (t_ns - h0).astype(float) / float(h1 - h0) * ((b1 - b0) / 1e6)
    order = np.argsort(t_s, kind="stable")
    t_s = t_s[order]
    a = np.array([(f.a_left, f.a_right) for f in ok])[order]
    sig = np.array([(f.sigma_a_left, f.sigma_a_right) for f in ok])[order]
    foot = np.array([f.foot_x_mm for f in ok], float)[order]
    sigma_foot = np.array([f.sigma_foot_x_mm for f in ok], float)[order]
    theta = np.array([f.theta_rad for f in ok], float)[order]
    bounds = np.cumsum([0.0] + [g.period_ms / 1000.0 for g in gaits])
    lead_ms = int(round(LEAD_S * 1000)) + max(0, int(math.ceil(-t_s[0] * 1000)))
    n_ms = lead_ms + int(math.ceil(max(t_s[-1], bounds[-1]) * 1000)) + 2
    cap = duty_cap_permille(session)
    cmd = _command_duty(gaits, cap, lead_ms, n_ms)
    origin_us = cycle0_us - 1000 * lead_ms
    duty, used, bad = _board_duty(cmd, telemetry, origin_us)
    on = _led_on(session.of(ev.LedEdge), origin_us, n_ms) if bad else None
    if on is not None:
        # the LEDs' edges time where the board switched a coil off and on again to the µs:
        # off, the duty is zero; on again inside a held sample, the command's
        duty = np.where(on, np.where(duty > 0, duty, cmd), 0.0)
    if used:
        source = (f"the board's telemetry ({used} samples; " +
                  ("all agree with the commanded gait, which fills in between)" if not bad else
                   f"{bad} differ from the commanded gait and are held to the next sample" +
                   (", the coils' on and off times from the LED edges)" if on is not None
                    else ")")))
    else:
        source = f"the commanded gait (no telemetry; cycle clock from {clock_from})"
    frame_s = float(np.median(np.diff(t_s))) if t_s.size > 1 else 0.0
    complete = sum(1 for s, e in zip(bounds[:-1], bounds[1:], strict=True)
                   if t_s[0] <= s + frame_s and t_s[-1] >= e - frame_s)
    notes = []
    if clock_from != "telemetry":
        notes.append(f"no telemetry: the board's clock is placed by its {clock_from}")
    robot = None
    text = session.metadata.get("session", {}).get("robot_calibration_toml")
    if text:
        try:
            robot = RobotParams.from_toml_text(text, f"{p} (recorded robot calibration)")
        except ParameterError as exc:
            notes.append(f"the recorded robot calibration is not readable here: {exc}")
    if not session.whole:
        notes.append(f"the file is not whole: {session.describe()}")
    return SessionData(p, t_s, a, sig, duty / 1000.0, -lead_ms / 1000.0, bounds, complete,
                       source, robot, list(gaits), tuple(notes), foot, sigma_foot, theta)


def read_sessions(paths: Sequence[str | Path]) -> list[SessionData]:
    if not paths:
        raise IdentifyError("no session given")
    return [read_identification(p) for p in paths]
