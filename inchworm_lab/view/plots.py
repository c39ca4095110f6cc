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


def plot_session(traces, frames, cycles, path: str | Path, title: str = "") -> Path:
    """A session's figure (the paper's Figs. 8-9, and what a reader of them asks next): A(t)
    with its 2-sigma band and the commanded duty; the measured displacement over time beside
    the model from the commanded gait and from the measured A(t) (and the twin's truth on a
    simulated rig); their differences over time with the measurement's 2-sigma band; and per
    cycle the difference, measured less predicted, with 2-sigma error bars against zero. The
    cycle bounds (from the board's LED edges) are marked throughout. `traces` is the replay's
    SessionTraces (None: a session without a gait, only A(t) and the foot are drawn)."""
    plt = _pyplot()
    if traces is None:
        return _plot_frames(plt, frames, path, title)
    tr = traces
    fig, axes = plt.subplots(4, 1, figsize=(8.5, 11), sharex=False,
                             gridspec_kw={"height_ratios": [2, 2, 1.5, 1.5]})
    ax1, ax2, ax3, ax4 = axes
    for ax in (ax1, ax2, ax3):
        for i, (s0, s1) in enumerate(tr.cycle_bounds_s):
            if i % 2:
                ax.axvspan(s0, s1, color="0.5", alpha=0.07, lw=0)
            ax.axvline(s0, color="0.6", lw=0.6, ls=":")
        ax.axvline(tr.cycle_bounds_s[-1][1], color="0.6", lw=0.6, ls=":")
    for a, s, color, name in ((tr.a_left, tr.sigma_a_left, "tab:red", "L"),
                              (tr.a_right, tr.sigma_a_right, "tab:blue", "R")):
        ax1.plot(tr.t_s, a, color=color, lw=1.2, label=f"$A^{name}$ measured")
        if np.any(np.isfinite(s)):
            ax1.fill_between(tr.t_s, a - 2 * s, a + 2 * s, color=color, alpha=0.25, lw=0,
                             label=f"$A^{name}$ ± 2σ")
    if tr.duty_t_s.size:
        twin_ax = ax1.twinx()
        twin_ax.step(tr.duty_t_s, tr.duty_left / 10, color="tab:red", alpha=0.3, where="post")
        twin_ax.step(tr.duty_t_s, tr.duty_right / 10, color="tab:blue", alpha=0.3,
                     where="post")
        twin_ax.set_ylabel("commanded duty (%)", alpha=0.6)
    ax1.set_ylabel("actuation A")
    ax1.legend(loc="upper right", fontsize=7, ncol=2)
    ax1.set_title(title or "session")
    cmd = np.interp(tr.t_s, tr.command_t_s, tr.from_command_mm)
    ax2.plot(tr.t_s, tr.measured_mm, color="k", lw=1.5, label="measured (camera)")
    ax2.plot(tr.command_t_s, tr.from_command_mm, color="tab:orange",
             label="model, commanded gait")
    ax2.plot(tr.t_s, tr.from_measured_a_mm, color="tab:purple", ls="--",
             label="model, measured A(t)")
    if tr.twin_t_s.size:
        keep = (tr.twin_t_s >= 0) & (tr.twin_t_s <= tr.cycle_bounds_s[-1][1])
        ax2.plot(tr.twin_t_s[keep], tr.twin_mm[keep], color="tab:green", ls=":",
                 label="twin (simulated truth)")
    ax2.set_ylabel("left foot displacement (mm)")
    ax2.legend(loc="upper left", fontsize=7)
    ax2.grid(alpha=0.3)
    d_cmd = tr.measured_mm - cmd
    d_a = tr.measured_mm - tr.from_measured_a_mm
    ax3.axhline(0.0, color="0.3", lw=0.8)
    if np.any(np.isfinite(tr.sigma_measured_mm)):
        ax3.fill_between(tr.t_s, -2 * tr.sigma_measured_mm, 2 * tr.sigma_measured_mm,
                         color="k", alpha=0.12, lw=0, label="measurement ± 2σ")
    ax3.plot(tr.t_s, d_cmd, color="tab:orange", label="measured − model (command)")
    ax3.plot(tr.t_s, d_a, color="tab:purple", ls="--", label="measured − model (A(t))")
    ax3.set_xlabel("time since the first cycle's start (s)")
    ax3.set_ylabel("difference (mm)")
    ax3.legend(loc="lower left", fontsize=7)
    ax3.grid(alpha=0.3)
    _per_cycle(ax4, cycles, tr)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def _per_cycle(ax, cycles, tr) -> None:
    """Per cycle: measured less each prediction, 2-sigma error bars from the foot's fit."""
    k = np.array([c.cycle for c in cycles])
    bounds = dict(zip([c.cycle for c in cycles if c.end_ns > c.start_ns],
                      tr.cycle_bounds_s, strict=False))
    sig = []
    for c in cycles:
        s0, s1 = bounds.get(c.cycle, (np.nan, np.nan))
        if np.isfinite(s0) and tr.t_s.size:
            i0 = int(np.argmin(np.abs(tr.t_s - s0)))
            i1 = int(np.argmin(np.abs(tr.t_s - s1)))
            sx = tr.sigma_measured_mm / np.sqrt(2.0)  # the foot's own sigma at each frame
            sig.append(float(np.hypot(sx[i0], sx[i1])))
        else:
            sig.append(np.nan)
    err = 2 * np.array(sig)
    ax.axhline(0.0, color="0.3", lw=0.8)
    for off, key, color, name in ((-0.12, "predicted_open_loop_mm", "tab:orange",
                                   "measured − model (command)"),
                                  (0.12, "predicted_measured_a_mm", "tab:purple",
                                   "measured − model (A(t))")):
        d = np.array([c.measured_mm - getattr(c, key) for c in cycles], float)
        ax.errorbar(k + off, d, yerr=np.where(np.isfinite(err), err, 0.0), fmt="o",
                    color=color, capsize=3, label=name)
    ax.set_xticks(k)
    ax.set_xlabel("gait cycle")
    ax.set_ylabel("per cycle (mm)")
    ax.legend(fontsize=7, loc="best")
    ax.grid(alpha=0.3)


def _plot_frames(plt, frames, path: str | Path, title: str) -> Path:
    """A(t) with its 2-sigma band and the foot over time (a session without a gait)."""
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5.5))
    ok = [f for f in frames if f.fit_ok]
    t0 = frames[0].t_ns if frames else 0
    t = np.array([(f.t_ns - t0) / 1e9 for f in ok])
    for key, skey, color, name in (("a_left", "sigma_a_left", "tab:red", "L"),
                                   ("a_right", "sigma_a_right", "tab:blue", "R")):
        a = np.array([getattr(f, key) for f in ok])
        s = np.array([getattr(f, skey) for f in ok])
        ax1.plot(t, a, color=color, label=f"$A^{name}$")
        ax1.fill_between(t, a - 2 * s, a + 2 * s, color=color, alpha=0.25, lw=0)
    ax1.set_ylabel("actuation A")
    ax1.legend(loc="upper right", fontsize=8)
    ax1.set_title(title or "session")
    x = np.array([f.foot_x_mm for f in ok])
    ax2.plot(t, x - (x[0] if x.size else 0.0), color="k")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("left foot displacement (mm)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return Path(path)


def plot_geometry(result, path: str | Path) -> Path:
    """The shape-space picture (studies/geometry.py): the constraint curvature as colour
    (symmetric log scale), the connection's direction as arrows, the friction switching
    boundaries as black lines, and each gait's path and loop with its displacement."""
    from matplotlib.colors import SymLogNorm
    plt = _pyplot()
    f = result.mesh
    al, ar = f.a_left, f.a_right
    fig, ax = plt.subplots(figsize=(7.5, 6.5))
    kap = np.ma.masked_invalid(f.curvature.T)
    lim = float(np.nanmax(np.abs(f.curvature))) if np.any(np.isfinite(f.curvature)) else 1.0
    mesh = ax.pcolormesh(al, ar, kap, shading="nearest", cmap="RdBu_r",
                         norm=SymLogNorm(linthresh=max(lim * 1e-3, 1e-12), vmin=-lim,
                                         vmax=lim))
    fig.colorbar(mesh, ax=ax, label="constraint curvature (cm per unit A²)")
    step = max(1, al.size // 20)
    om = f.omega[::step, ::step]
    norm = np.hypot(om[..., 0], om[..., 1])
    with np.errstate(invalid="ignore", divide="ignore"):
        ux, uy = om[..., 0] / norm, om[..., 1] / norm
    ax.quiver(al[::step], ar[::step], ux.T, uy.T, color="0.3", width=0.003, scale=30)
    sig = f.signature.astype(float)
    sig[sig < 0] = np.nan
    # a boundary wherever neighbouring grid points' friction signatures differ
    edge_x = np.diff(f.signature, axis=0) != 0
    edge_y = np.diff(f.signature, axis=1) != 0
    inside = f.signature >= 0
    xs, ys = [], []
    for i, j in zip(*np.nonzero(edge_x & inside[1:] & inside[:-1]), strict=True):
        x = 0.5 * (al[i] + al[i + 1])
        xs += [x, x, np.nan]
        ys += [ar[j] - 0.5 * (ar[1] - ar[0]), ar[j] + 0.5 * (ar[1] - ar[0]), np.nan]
    for i, j in zip(*np.nonzero(edge_y & inside[:, 1:] & inside[:, :-1]), strict=True):
        y = 0.5 * (ar[j] + ar[j + 1])
        ys += [y, y, np.nan]
        xs += [al[i] - 0.5 * (al[1] - al[0]), al[i] + 0.5 * (al[1] - al[0]), np.nan]
    ax.plot(xs, ys, color="k", lw=0.8, label="friction switches")
    colours = iter(["tab:green", "tab:orange", "tab:purple", "tab:brown", "tab:pink"])
    for g in result.gaits:
        ax.plot(g.a_left, g.a_right, lw=2, color=next(colours),
                label=f"{g.name}: {g.displacement_mm:.3f} mm/cycle")
    for lp in result.loops:
        v = np.array(lp.vertices + lp.vertices[:1])
        ax.plot(v[:, 0], v[:, 1], "--", lw=1.5, color=next(colours),
                label=f"{lp.name}: {lp.mm['line_cm']:.3f} mm (area {lp.mm['area_cm']:.3f} "
                      f"+ jumps {lp.mm['jump_cm']:.3f})")
    ax.set_xlabel("$A_L$")
    ax.set_ylabel("$A_R$")
    ax.set_xlim(al[0], al[-1])
    ax.set_ylim(ar[0], ar[-1])
    ax.set_aspect("equal")
    ax.set_title(f"shape-space geometry ({result.law} friction): arrows = connection "
                 "direction", fontsize=10)
    ax.legend(loc="upper right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return Path(path)
