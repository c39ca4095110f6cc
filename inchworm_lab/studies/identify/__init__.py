"""`inchworm-lab identify`: learn the robot from its sessions (issue 20).

    result = identify(["a.mcap", "b.mcap"], base=robot, task_map=SerialMap())
    write_robot(result.params, "robot.toml", comment=result.calibration_comment())
    print(result.report())

Three parts, one module each:

* sessions.py: each session file on the board's clock (the measured A(t) with its σ, the duty
  every board millisecond, the cycles);
* actuator.py: the SMA response, the first-order lag and the thermal model with hysteresis,
  fitted, compared on held-out cycles and by an information criterion, the better chosen,
  with σ, the condition number and what the data cannot determine;
* contact.py: contact and friction from the measured A(t) and the foot over time: f_GND,
  c_min, the μ ratio, the absolute μ where the dynamics make it observable and the friction
  law (viscous dynamic, viscous quasi-static, Coulomb dynamic, compared on the held-out
  cycles and by BIC), with σ, c_min's profile and what the data cannot determine.

The result holds the base calibration with the identified actuator, contact and friction
(`params`), the report (`report()`), the calibration file's head comment (values, σ and the
source sessions) and the figure (`plot_identification`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from ...jsonable import no_json
from ...model.params import RobotParams
from ...progress import SILENT, Progress
from ..taskmap import SerialMap, TaskMap
from .actuator import LAG, THERMAL, ActuatorResult, Estimate, ModelFit, identify_actuator
from .contact import (
    CONTACT_FIELDS,
    NOT_IDENTIFIED,
    ContactFit,
    ContactResult,
    DisplacementScore,
    identify_contact,
)
from .sessions import IdentifyError, SessionData, read_sessions

__all__ = ["IdentifyError", "IdentifyResult", "SessionSummary", "identify", "identify_data",
           "plot_identification"]


@dataclass(frozen=True)
class SessionSummary:
    path: str
    frames: int
    span_s: float
    complete_cycles: int
    duty_source: str
    notes: list[str]


@dataclass(frozen=True)
class IdentifyResult:
    sessions: list[SessionSummary]
    actuator: ActuatorResult
    contact: ContactResult
    #: where the base calibration (everything not identified) came from
    base_source: str
    wall_s: float
    #: the base calibration with the identified actuator, contact and friction: the
    #: calibration to write
    params: RobotParams
    base: RobotParams = no_json()
    data: list[SessionData] = no_json(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def _estimates(self, fit: ModelFit) -> list[str]:
        lines = []
        for side in ("left", "right", "both"):
            mine = [e for e in fit.estimates if e.side == side]
            if mine:
                label = "both sides" if side == "both" else f"{side} coil"
                lines.append(f"    {label}: " + ", ".join(e.text() for e in mine))
        return lines

    def report(self) -> str:
        a = self.actuator
        frames = sum(s.frames for s in self.sessions)
        cycles = sum(s.complete_cycles for s in self.sessions)
        out = [f"identify: {len(self.sessions)} session(s), {frames} fitted frames, {cycles} "
               f"complete cycle(s) ({self.wall_s:.1f} s)"]
        out += [f"  {s.path}: {s.frames} frames over {s.span_s:.1f} s, {s.complete_cycles} "
                f"cycle(s); duty from {s.duty_source}" for s in self.sessions]
        out += [f"  note: {n}" for s in self.sessions for n in s.notes]
        out.append(f"  base calibration: {self.base_source}")
        out.append(f"  held out: {a.heldout}")
        out.append("")
        out.append("actuator (the SMA response): measured A(t) against each model")
        out.append(f"  {'model':<16}{'k':>3}{'χ²/frame':>10}{'BIC':>12}   held-out RMS of A "
                   "(left, right)   χ²/frame")
        rows = [(f"base ({a.base_model})", None, a.base)] + [
            (f.model, f, f.scores) for f in (a.lag, a.thermal)]
        for name, fit, sc in rows:
            k = f"{fit.k:>3}" if fit else "  -"
            train = sum(s.train_chi2 * s.n_train for s in sc) / max(
                sum(s.n_train for s in sc), 1)
            bic = f"{fit.bic:>12.1f}" if fit else f"{'':>12}"
            ho = sum(s.heldout_chi2 * s.n_heldout for s in sc) / max(
                sum(s.n_heldout for s in sc), 1)
            out.append(f"  {name:<16}{k}{train:>10.3g}{bic}   {sc[0].heldout_rms:.2e}, "
                       f"{sc[1].heldout_rms:.2e}{'':>13}{ho:.3g}")
        out.append(f"  chosen: {a.chosen}: {a.reason}")
        for fit in (a.lag, a.thermal):
            out.append(f"  {fit.model} ({fit.starts} least-squares starts, {fit.at_best} at the "
                       f"best; condition number {', '.join(f'{c:.3g}' for c in fit.condition)}"
                       f"; reduced χ² {fit.chi2_red:.3g}):")
            out += self._estimates(fit)
            out += [f"    {n}" for n in fit.notes]
        chosen = a.fit
        undetermined = [f"{e.name} ({e.side})" for e in chosen.estimates
                        if e.status == "not determined"]
        pinned = [f"{e.name} ({e.side})" for e in chosen.estimates if e.status == "at bound"]
        out.append("  not determined by these data (chosen model): " +
                   (", ".join(undetermined) if undetermined else "none"))
        if pinned:
            out.append("  at a constraint (not a regular estimate): " + ", ".join(pinned))
        out += [f"  flat direction: {f}" for f in chosen.flat]
        if chosen.chi2_red > 2.0:
            out.append(f"  the chosen model does not fit to the fit's σ (reduced χ² "
                       f"{chosen.chi2_red:.3g}): its σ are scaled by √χ², and the difference "
                       "is either a model the coils do not follow or an A(t) whose σ is "
                       "too small")
        out += [f"  note: {n}" for n in a.notes]
        out.append(f"  held-out RMS of A, before (base) -> after ({a.chosen}): "
                   f"{a.base_heldout_rms:.2e} -> {a.fit.heldout_rms:.2e}")
        out.append("")
        out += self._contact_report()
        out += [f"note: {n}" for n in self.notes]
        return "\n".join(out)

    def _contact_report(self) -> list[str]:
        c = self.contact
        if not c.identified:
            out = [f"contact and friction: {c.status}: {c.reason}"]
            if c.kept:
                out.append("  kept: " + ", ".join(f"{k} = {v}" for k, v in c.kept.items()))
            return out
        out = ["contact and friction: the measured foot over time against the model driven "
               "by the measured A(t)",
               f"  {'model':<26}{'k':>3}{'χ²/frame':>10}{'BIC':>12}   held-out: χ²/frame  "
               "RMS mm   |Δ| per cycle mm"]
        rows: list[tuple[str, ContactFit | None, DisplacementScore]] = [
            (f"base ({self.params_base_law()}, {m})", None, sc)
            for m, sc in c.base_scores.items()]
        rows += [(f.label, f, f.score) for f in c.fits]
        for name, fit, sc in rows:
            k = f"{fit.k:>3}" if fit else "  -"
            bic = f"{fit.bic:>12.1f}" if fit else f"{'':>12}"
            out.append(f"  {name:<26}{k}{sc.train_chi2:>10.3g}{bic}   {sc.heldout_chi2:>15.3g}"
                       f"  {sc.heldout_rms_mm:>7.3g}   {sc.heldout_cycle_mm:.3g}")
        out.append(f"  law: {c.chosen_law}: {c.law_reason}")
        out.append(f"  motion: {c.chosen_motion}: {c.motion_reason}")
        for f in c.fits:
            out.append(f"  {f.label} ({f.starts} least-squares starts, {f.at_best} at the best, "
                       f"{f.nfev} model runs; condition number {f.condition:.3g}; reduced χ² "
                       f"{f.chi2_red:.3g}; residuals' serial correlation {f.correlation:.2f}; "
                       f"σ scaled by √{f.inflation:.3g}):")
            out.append("    " + ", ".join(e.text() for e in f.estimates))
            out += [f"    {n}" for n in f.notes]
        p = c.profile
        if p is not None:
            def iv(v):
                return ", ".join("open" if not math.isfinite(x) else f"{x:.3g}" for x in v)
            out.append(f"  c_min profile ({len(p.values)} points, the others re-fitted at "
                       f"each): best {p.best:.3g} mm, 1-σ [{iv(p.one_sigma)}] mm, 2-σ "
                       f"[{iv(p.two_sigma)}] mm")
        r = c.ratio_profile
        if r is not None:
            out.append(f"  μ_low/μ_high profile over its box ({len(r.values)} points): best "
                       f"{r.best:.3g}, 2-σ [{r.two_sigma[0]:.3g}, {r.two_sigma[1]:.3g}]; Δχ² "
                       + ", ".join(f"{v:.2g}: {x:.3g}" for v, x in zip(r.values, r.delta_chi2,
                                                                       strict=True)))
        out.append("  not identifiable from these data: " +
                   ("; ".join(c.not_identifiable) if c.not_identifiable else "none"))
        out += [f"  note: {n}" for n in c.notes]
        fit = c.fit
        out.append("  held-out displacement error per cycle (model − measured, mm), before "
                   "(base) -> after (identified):")
        for m, sc in c.base_scores.items():
            out.append(f"    base, {m}: " + ", ".join(f"{e:+.3f}" for e in sc.cycle_errors_mm))
        out.append(f"    identified ({fit.label}): " +
                   ", ".join(f"{e:+.3f}" for e in fit.score.cycle_errors_mm))
        out.append(f"  mean |error| per held-out cycle: {c.before_cycle_mm:.3g} mm (base, its "
                   f"better motion model) -> {fit.score.heldout_cycle_mm:.3g} mm (identified)")
        return out

    def params_base_law(self) -> str:
        return self.base.friction_law

    def calibration_comment(self) -> str:
        """The calibration file's head: what was identified, from what, with σ."""
        a = self.actuator
        fit = a.fit
        lines = ["robot calibration by inchworm-lab identify from " +
                 ", ".join(s.path for s in self.sessions),
                 f"base (everything not identified): {self.base_source}",
                 f"actuator: sma_model = {a.chosen!r}: {a.reason}",
                 f"held out: {a.heldout}",
                 f"held-out RMS of A: {a.fit.heldout_rms:.2e} identified, "
                 f"{a.base_heldout_rms:.2e} the base calibration ({a.base_model})",
                 "identified values (1-sigma; 'fixed' = kept from the base):"]
        lines += [f"  {e.side}: {e.text()}" for e in fit.estimates]
        undetermined = [e.name for e in fit.estimates if e.status == "not determined"]
        if undetermined:
            lines.append("not determined by the data (kept as fitted, do not trust): " +
                         ", ".join(undetermined))
        other = a.thermal if a.chosen == LAG else a.lag
        lines.append(f"the other model ({other.model}, not used): held-out RMS "
                     f"{other.heldout_rms:.2e}")
        lines += [f"  {e.side}: {e.text()}" for e in other.estimates if e.status != "fixed"]
        c = self.contact
        if not c.identified:
            lines.append(f"contact and friction: {c.status} (the base's values): {c.reason}")
            return "\n".join(lines)
        cfit = c.fit
        lines.append(f"contact and friction: friction_law = {c.chosen_law!r} ({c.law_reason}); "
                     f"motion {c.chosen_motion} ({c.motion_reason})")
        lines.append(f"held-out displacement error per cycle: {cfit.score.heldout_cycle_mm:.3g}"
                     f" mm identified, {c.before_cycle_mm:.3g} mm the base calibration")
        lines.append("identified values (1-sigma; 'fixed' = kept from the base):")
        lines += [f"  {e.text()}" for e in cfit.estimates]
        if c.profile is not None:
            p = c.profile
            lines.append(f"  c_min profile: 1-sigma {list(p.one_sigma)} mm, 2-sigma "
                         f"{list(p.two_sigma)} mm (nan: open)")
        if c.ratio_profile is not None:
            lines.append(f"  mu_low/mu_high profile: 2-sigma {list(c.ratio_profile.two_sigma)}")
        lines += [f"not identifiable: {t}" for t in c.not_identifiable]
        return "\n".join(lines)


def identify(paths: Sequence[str | Path], base: RobotParams | None = None,
             task_map: TaskMap | None = None, progress: Progress = SILENT, starts: int = 8,
             seed: int = 0, contact_starts: int = 3, profile_points: int = 7,
             contact: bool = True, friction_laws: Sequence[str] = ("viscous", "coulomb")
             ) -> IdentifyResult:
    """The robot's actuator, contact and friction identified from session files, on top of
    `base` (default: the first session's recorded calibration, else the paper's robot).
    `starts`: least-squares starts of the thermal model per side; `contact_starts`: of the
    viscous contact fit; `profile_points`: c_min's profile grid; `contact=False`: the
    actuator only (the base's contact and friction kept); `friction_laws`: the laws fitted
    and compared."""
    wall0 = time.monotonic()
    return identify_data(read_sessions(paths), base, task_map, progress, starts, seed, wall0,
                         contact_starts, profile_points, contact, friction_laws)


def identify_data(data: Sequence[SessionData], base: RobotParams | None = None,
                  task_map: TaskMap | None = None, progress: Progress = SILENT,
                  starts: int = 8, seed: int = 0, wall0: float | None = None,
                  contact_starts: int = 3, profile_points: int = 7, contact: bool = True,
                  friction_laws: Sequence[str] = ("viscous", "coulomb")) -> IdentifyResult:
    """`identify` on sessions already read (or made: a synthetic session for a test)."""
    wall0 = time.monotonic() if wall0 is None else wall0
    data = list(data)
    for d in data:
        if d.complete_cycles < 1:
            raise IdentifyError(f"{d.path}: too few cycles: the fitted frames cover no "
                                "complete gait cycle (identify needs at least one per session "
                                "and three or more to hold out whole cycles)")
    notes = []
    if base is not None:
        source = "given (--robot-calibration)"
    elif data[0].robot is not None:
        base, source = data[0].robot, f"the calibration {data[0].path.name} was recorded with"
    else:
        base, source = RobotParams(), "the paper's robot (no calibration given or recorded)"
    recorded = {d.robot for d in data if d.robot is not None}
    if len(recorded) > 1:
        notes.append("the sessions were recorded with different robot calibrations; the base "
                     f"is {source}")
    tm = task_map or SerialMap()
    actuator = identify_actuator(data, base, tm, progress, starts, seed)
    if contact:
        contact_result = identify_contact(data, actuator.fit.params, tm, progress,
                                          contact_starts, seed, profile_points,
                                          laws=friction_laws)
    else:
        contact_result = ContactResult(NOT_IDENTIFIED, "not asked for (the actuator only): "
                                       "the base calibration's values are kept",
                                       {f: getattr(actuator.fit.params, f)
                                        for f in CONTACT_FIELDS})
    params = contact_result.params if contact_result.params is not None else \
        actuator.fit.params
    summaries = [SessionSummary(d.path.name, int(d.t_s.size), d.span_s[1] - d.span_s[0],
                                d.complete_cycles, d.duty_source, list(d.notes)) for d in data]
    return IdentifyResult(summaries, actuator, contact_result, source,
                          time.monotonic() - wall0, params, base, data, notes)


def plot_identification(result: IdentifyResult, path: str | Path) -> Path:
    from .figure import plot_identification as plot
    return plot(result, path)


__all__ += ["ActuatorResult", "ContactFit", "ContactResult", "Estimate", "LAG", "ModelFit",
            "THERMAL"]
