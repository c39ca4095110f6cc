"""Text tables shared by `run` and `replay`."""

from __future__ import annotations

import math


def _mm(v: float) -> str:
    return "-" if not math.isfinite(v) else f"{v:8.3f}"


def cycle_table(res) -> str:
    """The per-cycle table: measured, both predictions, differences (mm and % of L)."""
    body = res.body_length_mm
    head = (f"{'cycle':>5} {'measured':>9} {'command':>9} {'meas. A':>9} {'Δ cmd':>8} "
            f"{'Δ meas.A':>8} {'%L':>6}" + (f" {'twin':>8}" if res.simulated else ""))
    lines = ["displacement per cycle, mm (predictions by the quasi-static model from the "
             "commanded gait and from the measured A(t))", head]
    for c in res.cycles:
        d1 = c.measured_mm - c.predicted_open_loop_mm
        d2 = c.measured_mm - c.predicted_measured_a_mm
        pct = 100 * c.measured_mm / body if math.isfinite(c.measured_mm) else float("nan")
        lines.append(f"{c.cycle:>5} {_mm(c.measured_mm):>9} {_mm(c.predicted_open_loop_mm):>9} "
                     f"{_mm(c.predicted_measured_a_mm):>9} {_mm(d1):>8} {_mm(d2):>8} "
                     f"{'-' if not math.isfinite(pct) else f'{pct:6.2f}':>6}"
                     + (f" {_mm(c.twin_mm):>8}" if res.simulated else "")
                     + ("" if c.complete else "  (partial)"))
    if not res.cycles:
        lines.append("  (no complete cycle)")
    lines.append(f"{res.frames} frames ({res.frames_dropped} dropped, {res.fits_failed} fits "
                 f"failed) over {res.session_s:.1f} s in {res.wall_s:.1f} s; exit status "
                 f"{res.exit_status}" + (f": {res.message}" if res.message else ""))
    lines += control_lines(getattr(res, "control", []))
    unused = getattr(res, "unusable_frames", None)
    if unused:
        lines.append("frames not used: " + "; ".join(str(u) for u in unused))
    ground = getattr(res, "ground", None)
    if ground and ground.get("decided"):
        lines.append(f"ground: {ground['summary']}")
    warm = getattr(res, "warm_up", None)
    if warm:
        lines.append(f"camera before START: {warm['frames']} frames over {warm['s']:.2f} s, "
                     f"the pipeline keeping up (largest lag {warm['max_lag_ms']:.0f} ms)")
    video = getattr(res, "video_to_board", None)
    if video:
        lines.append(f"camera against board (sync LED, {video['matched_edges']} edges): "
                     f"latency {video['latency_ms']:.1f} ms")
    return "\n".join(lines)


def control_lines(steps) -> list[str]:
    """A closed-loop controller's learning, a line per cycle it learned from."""
    if not steps:
        return []
    lines = [f"{steps[0].controller}: A(t) against the target after each cycle (RMS error "
             "and peak error left/right; the gait sent takes effect two cycles on)"]
    for s in steps:
        sent = s.command
        what = (f"sent duty {sent[5]}/{sent[10]} permille, on {sent[3]}/{sent[8]} ms"
                if sent else "kept the command")
        gains = "" if math.isnan(s.gain_left) else f", gain {s.gain_left:g}/{s.gain_right:g}"
        lines.append(f"  cycle {s.cycle}: RMS {s.rms_error_left:.4f}/{s.rms_error_right:.4f}, "
                     f"peak {100 * s.peak_error_left:.1f}%/{100 * s.peak_error_right:.1f}%; "
                     f"{what}{gains}" + (f" ({s.reason})" if s.reason else ""))
    return lines
