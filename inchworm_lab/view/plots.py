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


def plot_simulation(res: LocomotionResult, path: str | Path) -> Path:
    """A(t) and the left-foot position, like the paper's Fig. 9."""
    plt = _pyplot()
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 5.5))
    ax1.plot(res.t_s, res.a_left, color="tab:red", label="$A^L$")
    ax1.plot(res.t_s, res.a_right, color="tab:blue", label="$A^R$")
    ax1.set_ylabel("actuation A")
    ax1.legend(loc="upper right")
    ax1.set_title(f"{res.solver} simulation, {np.mean(res.displacement_per_cycle_cm) * 10:.2f}"
                  f" mm per cycle")
    ax2.plot(res.t_s, res.foot_x_cm * CM_TO_MM, color="k")
    ax2.set_xlabel("time (s)")
    ax2.set_ylabel("left foot x (mm)")
    ax2.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return Path(path)
