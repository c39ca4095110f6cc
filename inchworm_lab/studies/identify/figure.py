"""The identification's figure: on the held-out frames of each side, the measured A(t) beside
the base calibration's model, the identified lag and the identified thermal model, and each
model's residual against the fit's ±σ band; and, where contact and friction were identified,
the measured foot over time against the base calibration's and the identified model (driven
by the measured A(t)), with c_min's χ² profile."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ...model.params import RobotParams
from ...model.sma import response
from .sessions import SessionData

COLORS = {"base": "tab:gray", "lag": "tab:blue", "thermal": "tab:red"}


def _curve(params: RobotParams, s: SessionData) -> tuple[np.ndarray, np.ndarray]:
    a = response(params, s.duty, s.dt_s).a
    return s.duty_start_s + np.arange(a.shape[0]) * s.dt_s, a


def plot_identification(result, path: str | Path) -> Path:
    from ...view.plots import _pyplot
    plt = _pyplot()
    a = result.actuator
    models = {"base": result.base, "lag": a.lag.params, "thermal": a.thermal.params}
    s = next((d for d in result.data if d.t_s.size), result.data[0])
    held_t0 = s.t_s[np.flatnonzero(_held(result, s))[0]] if _held(result, s).any() else \
        s.t_s[0]
    keep = s.t_s >= held_t0
    contact = result.contact.identified
    rows = 3 if contact else 2
    fig, axes = plt.subplots(rows, 2, figsize=(11, 9 if contact else 6),
                             gridspec_kw={"height_ratios": [2, 1, 2][:rows]})
    axes[1, 0].sharex(axes[0, 0])
    axes[1, 1].sharex(axes[0, 1])
    curves = {name: _curve(p, s) for name, p in models.items()}
    for side, label in ((0, "left"), (1, "right")):
        top, bottom = axes[0, side], axes[1, side]
        top.errorbar(s.t_s[keep], s.a[keep, side], yerr=s.sigma_a[keep, side], fmt=".",
                     ms=3, color="k", label="measured (±σ)", zorder=3)
        for name, (t, v) in curves.items():
            inside = t >= held_t0
            lw = 2.0 if name == a.chosen else 1.0
            top.plot(t[inside], v[inside, side], color=COLORS[name], lw=lw,
                     label=f"{name}{' (chosen)' if name == a.chosen else ''}")
            res = np.interp(s.t_s[keep], t, v[:, side]) - s.a[keep, side]
            bottom.plot(s.t_s[keep], res, ".-", ms=2, lw=0.6, color=COLORS[name])
        sig = s.sigma_a[keep, side]
        bottom.fill_between(s.t_s[keep], -sig, sig, color="k", alpha=0.15, lw=0,
                            label="±σ")
        top.set_title(f"{label} coil: held-out frames of {s.path.name}")
        top.set_ylabel("A")
        bottom.set_ylabel("model − measured")
        bottom.set_xlabel("board time from the first cycle's start (s)")
        for t0, _ in zip(s.cycle_bounds_s[:-1], s.cycle_bounds_s[1:], strict=True):
            if t0 >= held_t0:
                top.axvline(t0, color="k", lw=0.5, alpha=0.3)
    axes[0, 0].legend(loc="upper right", fontsize=8)
    title = (f"SMA response: {a.chosen} chosen; held-out RMS of A {a.base_heldout_rms:.2e} "
             f"(base) → {a.fit.heldout_rms:.2e}")
    if contact:
        _contact_panels(result, axes[2, 0], axes[2, 1])
        c = result.contact
        title += (f"\ncontact: {c.chosen_law}, {c.chosen_motion}; held-out displacement error "
                  f"{c.before_cycle_mm:.3g} (base) → {c.fit.score.heldout_cycle_mm:.3g} mm "
                  "per cycle")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _held(result, s: SessionData) -> np.ndarray:
    from .actuator import holdout
    held, _ = holdout(result.data)
    return held[[d.path for d in result.data].index(s.path)]


def _contact_panels(result, ax_x, ax_p) -> None:
    """The measured foot against the base's and the identified model over the first
    session's time (training and held-out), and c_min's profile."""
    c = result.contact
    s = c.series[0]
    ax_x.errorbar(s.t_s, s.x_mm - s.x_mm[0], yerr=s.sigma_mm, fmt=".", ms=2, color="k",
                  lw=0.5, label="measured (±σ)", zorder=3)
    for motion, curves in c.base_curves.items():
        if curves:
            ax_x.plot(s.t_s, curves[0] - s.x_mm[0], lw=1.0, ls="--" if motion == "dynamic"
                      else ":", color="tab:gray", label=f"base, {motion}")
    fit = c.fit
    if fit.curves:
        ax_x.plot(s.t_s, fit.curves[0] - s.x_mm[0], lw=1.6, color="tab:green",
                  label=f"identified ({fit.label})")
    if s.held.any():
        ax_x.axvspan(float(s.t_s[s.held][0]), float(s.t_s[-1]), color="tab:orange",
                     alpha=0.08, lw=0, label="held out")
    ax_x.set_title(f"left foot over time: {s.name}")
    ax_x.set_xlabel("board time from the first cycle's start (s)")
    ax_x.set_ylabel("displacement (mm)")
    ax_x.legend(loc="upper left", fontsize=7)
    p = c.profile
    if p is None:
        ax_p.set_axis_off()
        return
    ax_p.plot(p.values, p.delta_chi2, "o-", color="tab:green", ms=4)
    for level, ls in ((1.0, "--"), (4.0, ":")):
        ax_p.axhline(level, color="k", lw=0.7, ls=ls, label=f"Δχ² = {level:g}")
    ax_p.axvline(p.best, color="tab:green", lw=0.7, alpha=0.5)
    ax_p.set_xlabel("c_min (mm)")
    ax_p.set_ylabel("Δχ² (scaled), others re-fitted")
    ax_p.set_title("c_min profile")
    ax_p.legend(fontsize=7)
