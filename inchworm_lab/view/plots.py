"""Figures saved as image files (matplotlib, Agg backend: no display needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..model.locomotion import LocomotionResult

CM_TO_MM = 10.0


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_simulation(res: LocomotionResult, path: str | Path,
                    per_cycle_mm: list[float] | None = None) -> Path:
    """A(t) and the left-foot position, like the paper's Fig. 9; the title gives the mean of
    `per_cycle_mm` (default: the result's own cycles)."""
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5.5))
    ax1.plot(res.t_s, res.a_left, color="tab:red", label="$A^L$")
    ax1.plot(res.t_s, res.a_right, color="tab:blue", label="$A^R$")
    ax1.set_ylabel("actuation A")
    ax1.legend(loc="upper right")
    mean = (np.mean(per_cycle_mm) if per_cycle_mm
            else np.mean(res.displacement_per_cycle_cm) * CM_TO_MM)
    ax1.set_title(f"{res.solver} simulation, {mean:.2f} mm per cycle")
    ax2.plot(res.t_s, res.foot_x_cm * CM_TO_MM, color="k")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("left foot x (mm)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)


def plot_session(frames, cycles, telemetry, twin, path: str | Path, title: str = "") -> Path:
    """A session as the paper's Figs. 8-9: A(t) measured (and the coils' duty), the foot's
    displacement over time, and per cycle the measured displacement beside both predictions.
    `frames`, `cycles`, `telemetry`, `twin` are lists of the session's events."""
    plt = _pyplot()
    fig, (ax1, ax2, ax3) = plt.subplots(3, 1, figsize=(8, 8.5),
                                        gridspec_kw={"height_ratios": [2, 2, 1.6]})
    ok = [f for f in frames if f.fit_ok]
    t0 = frames[0].t_ns if frames else 0
    t = np.array([(f.t_ns - t0) / 1e9 for f in ok])
    if ok:
        al = np.array([f.a_left for f in ok])
        ar = np.array([f.a_right for f in ok])
        ax1.plot(t, al, color="tab:red", label="$A^L$ measured")
        ax1.plot(t, ar, color="tab:blue", label="$A^R$ measured")
        x = np.array([f.foot_x_mm for f in ok])
        ax2.plot(t, x - x[0], color="k", label="measured (camera)")
    if telemetry:
        tt = np.array([(e.t_ns - t0) / 1e9 for e in telemetry])
        ax1b = ax1.twinx()
        ax1b.step(tt, [e.duty_left / 10 for e in telemetry], color="tab:red", alpha=0.25,
                  where="post")
        ax1b.step(tt, [e.duty_right / 10 for e in telemetry], color="tab:blue", alpha=0.25,
                  where="post")
        ax1b.set_ylabel("commanded duty (%)", alpha=0.6)
    if twin:
        tw = np.array([(e.t_ns - t0) / 1e9 for e in twin])
        xw = np.array([e.foot_x_mm for e in twin])
        ax2.plot(tw, xw - xw[0], color="tab:green", ls="--", label="twin (simulated truth)")
    ax1.set_ylabel("actuation A")
    ax1.legend(loc="upper right", fontsize=8)
    ax1.set_title(title or "session")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("left foot displacement (mm)")
    ax2.grid(alpha=0.3)
    ax2.legend(loc="upper left", fontsize=8)
    if cycles:
        k = np.array([c.cycle for c in cycles])
        w = 0.2
        for i, (name, key, color) in enumerate((
                ("measured", "measured_mm", "k"),
                ("model, commanded gait", "predicted_open_loop_mm", "tab:orange"),
                ("model, measured A(t)", "predicted_measured_a_mm", "tab:purple"),
                ("twin", "twin_mm", "tab:green"))):
            v = np.array([getattr(c, key) for c in cycles], float)
            if np.any(np.isfinite(v)):
                ax3.bar(k + (i - 1.5) * w, np.nan_to_num(v), w, label=name, color=color)
        ax3.set_xticks(k)
        ax3.set_xlabel("gait cycle")
        ax3.set_ylabel("displacement per cycle (mm)")
        ax3.set_ylim(0, 1.45 * max(1e-9, np.nanmax([abs(c.measured_mm) for c in cycles]
                                                   + [abs(c.predicted_open_loop_mm)
                                                      for c in cycles])))
        ax3.legend(fontsize=7, ncol=4, loc="upper center")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)
