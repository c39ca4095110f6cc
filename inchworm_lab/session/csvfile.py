"""Per-frame fits as CSV: one row per frame, the same columns whether the frames come from a
live run, a replay or an offline `track` (all three make `events.Frame`s through the camera
pipeline)."""

from __future__ import annotations

import csv
from collections.abc import Sequence
from pathlib import Path

from .. import events as ev

CSV_COLUMNS = ("t_s", "frame", "ok", "a_left", "a_right", "sigma_a_left", "sigma_a_right",
               "foot_x_mm", "residual_rms_mm", "markers_seen")


def write_frames_csv(frames: Sequence[ev.Frame], path: str | Path) -> Path:
    """Time from the first frame (s), the frame's index, whether it fitted, A and its
    1-sigma, the left foot's x, the fit's residual and the markers seen."""
    p = Path(path)
    with open(p, "w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CSV_COLUMNS)
        t0 = frames[0].t_ns if frames else 0
        for f in frames:
            w.writerow([f"{(f.t_ns - t0) / 1e9:.6f}", f.index, int(f.fit_ok), f"{f.a_left:.6f}",
                        f"{f.a_right:.6f}", f"{f.sigma_a_left:.3g}", f"{f.sigma_a_right:.3g}",
                        f"{f.foot_x_mm:.4f}", f"{f.residual_rms_mm:.4f}", f.markers_seen])
    return p
