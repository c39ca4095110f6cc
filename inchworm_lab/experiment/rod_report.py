"""The shape-centric model against the rod, in the paper's terms (docs/rod.md).

From recorded sessions of the rod (`scene://?physics=rod`, recordings/rod-*.mcap), and
nothing else: per session and cycle the displacement the camera measured, the model's
prediction from the commanded gait and from the measured A(t), and their relative errors
(the paper's "coincided within 9%"); the beta shape's fit residual on the rod's frames
(median and maximum, in mm and in marker σ, the marker σ being the per-frame residual of the
same fit on the twin's frames of the same scene, where the beta shape is exact and the
residual is the markers' detection noise alone); and, with `robot`, the predictions again
under another calibration (an `identify` result from another session). Reading only: the
rod need not be installed.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from ..errors import InchwormError
from ..model.params import RobotParams
from ..session.reader import read_session
from .replay import replay

#: frames whose fitted actuation on either side exceeds this count as "bent" (a flat body
#: fits any shape; the residual of a bent one is the shape's test)
BENT_A = 0.1


class RodReportError(InchwormError, ValueError):
    """A session that cannot be reported on (not the rod's, no fitted frame)."""


@dataclass(frozen=True)
class CycleRow:
    cycle: int
    measured_mm: float
    predicted_command_mm: float
    predicted_measured_a_mm: float
    rod_mm: float                       # the rod's own foot displacement (the truth)

    @property
    def error_command(self) -> float:
        """(prediction - measured) / measured."""
        return (self.predicted_command_mm - self.measured_mm) / self.measured_mm

    @property
    def error_measured_a(self) -> float:
        return (self.predicted_measured_a_mm - self.measured_mm) / self.measured_mm


@dataclass(frozen=True)
class Residuals:
    frames: int
    median_mm: float
    max_mm: float
    bent_frames: int
    bent_median_mm: float


@dataclass(frozen=True)
class SessionReport:
    session: str
    cycles: list[CycleRow]
    residuals: Residuals
    recalibrated: list[CycleRow] | None  # the same under `robot` (None: not asked)


@dataclass(frozen=True)
class RodReport:
    sessions: list[SessionReport]
    marker_sigma_mm: float | None      # the twin reference's median per-frame residual
    reference: str | None

    def in_sigma(self, mm: float) -> float:
        return float("nan") if not self.marker_sigma_mm else mm / self.marker_sigma_mm


def _residuals(frames: list) -> Residuals:
    ok = [f for f in frames if f.fit_ok]
    if not ok:
        raise RodReportError("no fitted frame in the session")
    r = np.array([f.residual_rms_mm for f in ok])
    bent = np.array([f.residual_rms_mm for f in ok if max(f.a_left, f.a_right) > BENT_A])
    return Residuals(len(ok), float(np.median(r)), float(r.max()), int(bent.size),
                     float(np.median(bent)) if bent.size else float("nan"))


def _rows(cycles: list) -> list[CycleRow]:
    return [CycleRow(c.cycle, c.measured_mm, c.predicted_open_loop_mm,
                     c.predicted_measured_a_mm, c.twin_mm) for c in cycles if c.complete]


def rod_report(sessions: list[str | Path], reference: str | Path | None = None,
               robot: RobotParams | None = None, refit: bool = False) -> RodReport:
    """The report of the rod `sessions`; `reference`: a session of the twin on the same
    scene (marker_sigma_mm=0), for the marker σ; `robot`: a calibration to recompute the
    predictions under as well, with `refit` the frames' shape fits too (a calibration of
    the body's shape, e.g. from the rod's own stills, changes the A(t) the markers give; an
    identified actuator does not)."""
    out = []
    for path in sessions:
        s = read_session(path)
        twin = s.metadata.get("session", {}).get("twin_json", "")
        if '"physics": "rod"' not in twin:
            raise RodReportError(f"{path}: not a session of the rod (scene://?physics=rod)")
        again = (_rows(replay(path, robot=robot, refit=refit).cycles) if robot is not None
                 else None)
        out.append(SessionReport(Path(path).name, _rows(s.cycles), _residuals(s.frames),
                                 again))
    sigma = None
    if reference is not None:
        sigma = _residuals(read_session(reference).frames).median_mm
    return RodReport(out, sigma, None if reference is None else Path(reference).name)


def _worst_frame(path: str | Path):
    s = read_session(path)
    ok = [f for f in s.frames if f.fit_ok]
    return max(ok, key=lambda f: f.residual_rms_mm)


def plot_rod_report(report: RodReport, sessions: list[str | Path], png: str | Path) -> Path:
    """Three panels: the beta fit's residual per frame on each rod session (and the marker
    σ), the displacement per cycle measured and predicted, and the worst-fitted frame with
    its markers and the fitted beta body."""
    import matplotlib  # noqa: PLC0415

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # noqa: PLC0415

    fig, ax = plt.subplots(1, 3, figsize=(16, 4.6), gridspec_kw={"width_ratios": [1.2, 1, 1.3]})
    for path in sessions:
        s = read_session(path)
        t0 = s.frames[0].t_ns
        ok = [f for f in s.frames if f.fit_ok]
        ax[0].plot([(f.t_ns - t0) / 1e9 for f in ok], [f.residual_rms_mm for f in ok], ".-",
                   ms=3, lw=0.6, label=Path(path).stem)
    if report.marker_sigma_mm:
        ax[0].axhline(report.marker_sigma_mm, color="k", ls="--", lw=0.8,
                      label=f"marker σ ({report.marker_sigma_mm * 1000:.1f} µm, twin)")
    ax[0].set_yscale("log")
    ax[0].set_xlabel("time, s")
    ax[0].set_ylabel("beta shape's fit residual RMS, mm")
    ax[0].set_title("the beta shape on the rod's frames")
    ax[0].legend(fontsize=8)
    width = 0.25
    labels, meas, cmd, mea = [], [], [], []
    for sr in report.sessions:
        for row in sr.cycles:
            labels.append(f"{Path(sr.session).stem.replace('rod-', '')} {row.cycle}")
            meas.append(abs(row.measured_mm))
            cmd.append(abs(row.predicted_command_mm))
            mea.append(abs(row.predicted_measured_a_mm))
    x = np.arange(len(labels))
    ax[1].bar(x - width, meas, width, label="measured (camera)")
    ax[1].bar(x, cmd, width, label="model, commanded gait")
    ax[1].bar(x + width, mea, width, label="model, measured A(t)")
    ax[1].set_xticks(x, labels, rotation=45, fontsize=8)
    ax[1].set_ylabel("|displacement| per cycle, mm")
    ax[1].set_title("displacement per cycle")
    ax[1].set_ylim(0, 1.35 * max(meas + cmd + mea))
    ax[1].legend(fontsize=8, loc="upper center", ncol=2)
    f = _worst_frame(sessions[0])
    img = cv2.imdecode(np.frombuffer(f.data, np.uint8), cv2.IMREAD_GRAYSCALE)
    pts = np.vstack([f.markers_px, f.curve_px])
    pts = pts[np.all(np.isfinite(pts), axis=1)]
    (x0, y0), (x1, y1) = pts.min(axis=0) - 25, pts.max(axis=0) + 25
    ax[2].imshow(img, cmap="gray", vmin=0, vmax=255)
    ax[2].plot(f.curve_px[:, 0], f.curve_px[:, 1], "g-", lw=1.2, label="fitted beta body")
    ax[2].plot(f.markers_px[:, 0], f.markers_px[:, 1], "rx", ms=7, label="markers (rod)")
    ax[2].set_xlim(x0, x1)
    ax[2].set_ylim(y1, y0)
    ax[2].set_title(f"worst fit, {Path(sessions[0]).stem}: RMS {f.residual_rms_mm:.2f} mm, "
                    f"A = ({f.a_left:.2f}, {f.a_right:.2f})", fontsize=9)
    ax[2].legend(fontsize=8, loc="upper right")
    ax[2].set_axis_off()
    fig.tight_layout()
    out = Path(png)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out
