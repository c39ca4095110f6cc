"""The rerun view of a session: a Sink that logs events, computing nothing.

A live run and a replay call the same `RerunView.handle`, so both show the same thing under
one blueprint: the camera image with the markers and the fitted body, A(t) with its
uncertainty, the foot displacement against both predictions per cycle, and the coils' duty
and LED timeline. Logging is asynchronous in rerun's SDK; frames beyond `max_image_fps` are
left out of the view (never out of the session file), so the view cannot slow a run.
"""

from __future__ import annotations

import os
import socket
import sys
from pathlib import Path

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from .. import events as ev

APP_ID = "inchworm_lab"
TIMELINE = "capture_time"
#: the port rerun's web viewer is served on (`--serve`)
WEB_PORT = 9090


def display_problem() -> str | None:
    """Why a viewer window cannot open here (None: it can): checked before a run starts,
    not after it ends."""
    if sys.platform.startswith("linux") and not (os.environ.get("DISPLAY")
                                                 or os.environ.get("WAYLAND_DISPLAY")):
        return ("--view opens a rerun window and this machine has no display (DISPLAY is not "
                "set): use --serve to watch in a browser, or --rrd FILE to save a recording")
    return None


def blueprint() -> rrb.Blueprint:
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial2DView(name="camera", origin="camera"),
            rrb.Vertical(
                rrb.TimeSeriesView(name="shape A(t)", origin="shape"),
                rrb.TimeSeriesView(name="foot displacement (mm)", origin="displacement"),
                rrb.TimeSeriesView(name="coils and LEDs", origin="board"),
            ),
            column_shares=[3, 2],
        ),
        collapse_panels=True,
    )


class RerunView:
    """Logs every event to one rerun recording (spawned viewer, web server or .rrd)."""

    def __init__(self, recording: rr.RecordingStream, max_image_fps: float = 15.0):
        self.rec = recording
        #: where to watch a served recording (`serve`), else None
        self.web_url: str | None = None
        self.min_gap_ns = int(1e9 / max_image_fps) if max_image_fps > 0 else 0
        self._last_image_ns: int | None = None
        self._x0: float | None = None   # foot x at the start: displacement is against it
        self.images_skipped = 0

    # -- ways to open one ----------------------------------------------------------------------
    @classmethod
    def open(cls, *, spawn: bool = False, serve: bool = False, rrd: str | Path | None = None,
             recording_id: str | None = None, max_image_fps: float = 15.0) -> RerunView:
        rec = rr.RecordingStream(APP_ID, recording_id=recording_id)
        bp = blueprint()
        if rrd is not None:
            rec.save(str(rrd), default_blueprint=bp)
        if spawn:
            rec.spawn(default_blueprint=bp)
        view = cls(rec, max_image_fps)
        if serve:
            url = rec.serve_grpc(default_blueprint=bp)
            rr.serve_web_viewer(web_port=WEB_PORT, connect_to=url, open_browser=False)
            view.web_url = f"http://{socket.gethostname()}:{WEB_PORT}/?url={url}"
        return view

    # -- the sink ------------------------------------------------------------------------------
    def handle(self, e: ev.Event) -> None:
        rec = self.rec
        if isinstance(e, ev.SessionStart):
            rec.log("session", rr.TextDocument("\n".join(
                f"{k}: {v}" for k, v in sorted(e.metadata.items()) if "\n" not in v)),
                static=True)
            return
        if isinstance(e, ev.SessionStop):
            rec.set_time(TIMELINE, timestamp=np.datetime64(e.t_ns, "ns"))
            rec.log("session/end", rr.TextLog(f"{e.exit_status}: {e.message}"))
            return
        rec.set_time(TIMELINE, timestamp=np.datetime64(e.t_ns, "ns"))
        if isinstance(e, ev.Frame):
            self._frame(e)
        elif isinstance(e, ev.Telemetry):
            rec.log("board/duty_left", rr.Scalars(e.duty_left / 1000.0))
            rec.log("board/duty_right", rr.Scalars(e.duty_right / 1000.0))
            rec.log("board/led_left", rr.Scalars(float(e.leds & 1)))
            rec.log("board/led_right", rr.Scalars(float((e.leds >> 1) & 1)))
        elif isinstance(e, ev.LedEdge):
            rec.log("board/edges", rr.TextLog(
                f"{'left' if e.led == 0 else 'right'} LED {'on' if e.level else 'off'} at "
                f"board {e.board_us} us"))
        elif isinstance(e, ev.TwinState):
            rec.log("shape/twin_a_left", rr.Scalars(e.a_left))
            rec.log("shape/twin_a_right", rr.Scalars(e.a_right))
            if self._x0 is not None:
                rec.log("displacement/twin", rr.Scalars(e.foot_x_mm - self._x0))
        elif isinstance(e, ev.CycleSummary):
            for name, v in (("measured", e.measured_mm),
                            ("predicted_open_loop", e.predicted_open_loop_mm),
                            ("predicted_measured_a", e.predicted_measured_a_mm),
                            ("twin", e.twin_mm)):
                if np.isfinite(v):
                    rec.log(f"displacement/per_cycle/{name}", rr.Scalars(v))
            rec.log("session/cycles", rr.TextLog(
                f"cycle {e.cycle}: measured {e.measured_mm:.3f} mm, predicted "
                f"{e.predicted_open_loop_mm:.3f} (command) / {e.predicted_measured_a_mm:.3f} "
                "(measured A) mm"))

    def _frame(self, e: ev.Frame) -> None:
        rec = self.rec
        if e.fit_ok:
            rec.log("shape/a_left", rr.Scalars(e.a_left))
            rec.log("shape/a_right", rr.Scalars(e.a_right))
            rec.log("shape/sigma_a_left", rr.Scalars(e.sigma_a_left))
            rec.log("shape/residual_rms_mm", rr.Scalars(e.residual_rms_mm))
            if self._x0 is None:
                self._x0 = e.foot_x_mm
            rec.log("displacement/measured", rr.Scalars(e.foot_x_mm - self._x0))
        rec.log("shape/markers_seen", rr.Scalars(float(e.markers_seen)))
        if self._last_image_ns is not None and e.t_ns - self._last_image_ns < self.min_gap_ns:
            self.images_skipped += 1
            return
        self._last_image_ns = e.t_ns
        rec.log("camera/image", rr.EncodedImage(contents=e.data,
                                                media_type=f"image/{e.image_format}"))
        seen = e.markers_px[np.isfinite(e.markers_px[:, 0])] if e.markers_px.size else \
            np.empty((0, 2))
        rec.log("camera/markers", rr.Points2D(seen, radii=3.0, colors=[255, 200, 30]))
        if len(e.curve_px):
            rec.log("camera/fitted_body", rr.LineStrips2D([e.curve_px], colors=[60, 230, 80]))
        else:
            rec.log("camera/fitted_body", rr.Clear(recursive=False))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
