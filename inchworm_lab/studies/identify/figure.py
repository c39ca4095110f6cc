"""The identification's figure: on the held-out frames of each side, the measured A(t) beside
the base calibration's model, the identified lag and the identified thermal model, and each
model's residual against the fit's ±σ band."""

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
    fig, axes = plt.subplots(2, 2, sharex=True, figsize=(11, 6),
                             gridspec_kw={"height_ratios": [2, 1]})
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
    fig.suptitle(f"SMA response: {a.chosen} chosen; held-out RMS of A "
                 f"{a.base_heldout_rms:.2e} (base) → {a.fit.heldout_rms:.2e}", fontsize=10)
    fig.tight_layout()
    out = Path(path)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


def _held(result, s: SessionData) -> np.ndarray:
    from .actuator import holdout
    held, _ = holdout(result.data)
    return held[[d.path for d in result.data].index(s.path)]
