"""`inchworm-lab bench`: speed against error, side by side, against a reference or a peer."""

from __future__ import annotations

import math
from collections import Counter

from ..errors import UsageError
from ._types import int_in


def register(sub) -> None:
    from ._common import add_output, add_robot
    p = sub.add_parser("bench", help="speed against error benchmarks",
                       description="Benchmarks that print speed and error side by side. "
                                   "Run with OMP_NUM_THREADS=1 for one-core numbers.")
    p.add_argument("target", choices=("model", "track", "run", "solver", "board", "twin",
                                      "sweep", "closed-loop"),
                   help="model: the shape and locomotion computations; track: markers and "
                        "the A(t) fit; run: the live pipeline's budget per frame; solver: "
                        "the auto solver's inertia estimate against the measured effect over "
                        "masses, gait speeds and both friction laws; board: the board link's "
                        "margin (this host's thread lateness with busy processes beside it, "
                        "one-cycle runs over a lossy sim:// link); twin: the simulated rig's "
                        "twin per frame against the former quasi-static one (docs/twin.md); "
                        "sweep: a sweep's throughput on a Dask LocalCluster against serial, "
                        "the per-task overhead and the break-even task size; closed-loop: "
                        "the closed loop against open loop on 12 hidden settings of the "
                        "simulated board's thermal coils (docs/closed-loop.md)")
    p.add_argument("--busy", type=int_in(0, 64), default=2,
                   help="board: busy processes beside the measurement (default 2)")
    p.add_argument("--cases", type=int_in(10, 1_000_000), default=10_000,
                   help="sweep: cases in the design (default 10000)")
    p.add_argument("--workers", type=int_in(2, 1024), default=2,
                   help="sweep: Dask workers of the LocalCluster (default 2)")
    p.add_argument("--quick", action="store_true", help="fewer repetitions (for CI)")
    add_robot(p)
    add_output(p)
    p.set_defaults(func=run)


def run(args, out) -> int:
    if args.target == "solver":
        from ..bench.solver import MASSES_G, solver_rows
        from ._common import robot
        laws = ("viscous",) if args.quick else ("viscous", "coulomb")
        solver = solver_rows(robot(args), laws=laws,
                           masses=(1e-3, 1.0, 42.72) if args.quick else
                           MASSES_G,
                           speeds=(1.0,) if args.quick else (0.5, 1.0, 2.0),
                           progress=out.progress)
        out.emit({"rows": solver}, _solver_text(solver))
        return 0
    if args.target == "board":
        import logging

        from ..bench.board import margin
        logging.getLogger("inchworm_lab.board.driver").setLevel(logging.ERROR)  # per-run notes
        result = margin(args.quick, args.busy)
        out.emit(result, _board_text(result))
        return 0
    if args.target == "sweep":
        from ..bench.sweep import sweep_bench
        from ._common import robot
        result = sweep_bench(200 if args.quick else args.cases, args.workers, robot(args),
                             out.progress)
        out.emit(result, _sweep_text(result))
        return 0 if result["identical"] else 1
    if args.target == "closed-loop":
        from ..bench.closed_loop import closed_loop_rows
        from ._common import robot
        rows = closed_loop_rows(robot(args), args.quick, out.progress)
        out.emit({"rows": rows}, _closed_loop_text(rows))
        return 0
    if args.target in ("track", "run", "twin") and args.robot_calibration is not None:
        raise UsageError(f"bench {args.target} renders the paper's robot; "
                         "--robot-calibration applies to bench model only")
    if args.target == "run":
        from ..bench.run import realtime_rows, simulated_rows, stage_rows
        stages, live = stage_rows(args.quick), realtime_rows(args.quick)
        sim = simulated_rows(args.quick)
        out.emit({"stages": stages, "realtime": live, "simulated": sim},
                 _run_text(stages, live) + "\n" + _sim_text(sim))
        return 0
    if args.target == "twin":
        from ..bench.twin import twin_rows
        rows = twin_rows(args.quick)
        out.emit({"rows": rows}, _twin_text(rows))
        return 0
    if args.target == "track":
        from ..bench.track import decode_vs_track, track_rows
        rows, dec = track_rows(args.quick), decode_vs_track(args.quick)
        out.emit({"rows": rows, "decode_vs_track": dec}, _track_text(rows, dec))
        return 0
    from ..bench.model import model_rows
    from ._common import robot
    rows = model_rows(robot(args), args.quick)
    out.emit({"rows": rows}, _model_text(rows))
    return 0


def _sweep_text(r: dict) -> str:
    return "\n".join([
        f"{r['cases']} idealised gaits ({r['failed_cases']} outside the feasible gaits), "
        f"serial against {r['workers']} Dask workers:",
        f"  serial {r['serial_s']:8.1f} s  {r['serial_cases_per_s']:8.1f} cases/s  "
        f"({1000 * r['task_s']:.1f} ms a case)",
        f"  dask   {r['dask_s']:8.1f} s  {r['dask_cases_per_s']:8.1f} cases/s  "
        f"speed-up x{r['speedup']:.2f} (cluster start {r['cluster_start_s']:.1f} s, not "
        "counted)",
        f"  tables identical: {'yes' if r['identical'] else 'NO'}",
        f"  per-task overhead {1000 * r['overhead_per_task_s']:.2f} ms (a no-op task map); "
        f"break-even task size {1000 * r['break_even_task_s']:.2f} ms"])


def _twin_text(rows: list[dict]) -> str:
    lines = [f"the simulated rig's twin, default gait at 30 fps ({rows[0]['seconds']:g} s, "
             f"{rows[0]['frames']} frames; ms per frame):",
             f"  {'twin':42s} {'twin':>6} {'board':>6}  {'vs former':>9}  {'moved, mm':>9}"]
    for r in rows:
        ratio = r["twin_cost_vs_former"]
        lines.append(f"  {r['twin']:42s} {r['twin_ms_per_frame']:6.2f} "
                     f"{r['board_ms_per_frame']:6.2f}  {ratio if ratio is not None else 0:8.2f}x"
                     f"  {r['displacement_mm']:9.4f}")
    return "\n".join(lines)


def _closed_loop_text(rows: list[dict]) -> str:
    lines = ["the closed loop on the simulated board's thermal coils (SMA gain, electrical "
             "power and thermal time constant scaled per side; camera noise 0.004; the "
             "default target shape 2.5 s after each side's command; open/closed: RMS error "
             "ratio at cycle 5, and at 8; mm: the twin's body per cycle, cycles 5-8, against "
             "the model's prediction for the target):",
             f"  {'side':>5} {'gain':>4} {'power':>5} {'tau':>4} {'target':>6} "
             f"{'peak err c3':>11} {'c5':>6} {'RMS open c5':>11} {'RMS closed c5':>13} "
             f"{'open/closed':>11} {'c8':>6} {'max duty':>8}  note"]
    for r in rows:
        note = "" if r["reachable"] else (
            f"out of reach: the best peak under the board's ceilings is {r['best_peak']:.3f} "
            f"({100 * (1 - r['best_peak'] / r['target_peak']):.0f} % short)")
        if r["frozen"]:
            note = (note + "; " if note else "") + "frozen"
        lines.append(f"  {r['side']:>5} {r['gain']:4.1f} {r['power']:5.2f} {r['tau']:4.1f} "
                     f"{r['target_peak']:6.3f} {100 * r['peak_error_cycle3']:10.1f}% "
                     f"{100 * r['peak_error_cycle5']:5.1f}% {r['rms_open_cycle5']:11.4f} "
                     f"{r['rms_closed_cycle5']:13.4f} {r['ratio']:11.2f} "
                     f"{r['ratio_cycle8']:6.2f} {r['max_duty']:8d}  {note}")
        if r["side"] == "right":
            po, pc = r["mm_open"] - r["mm_predicted"], r["mm_closed"] - r["mm_predicted"]
            lines.append(f"        mm per cycle: model's prediction {r['mm_predicted']:.3f}, "
                         f"open {r['mm_open']:.3f} ({po:+.3f}), closed {r['mm_closed']:.3f} "
                         f"({pc:+.3f})")
    return "\n".join(lines)


def _board_text(result: dict) -> str:
    lines = ["thread lateness (a 20 ms sleep, the main thread busy in Python):"]
    for s in result["stalls"]:
        lines.append(f"  {s['busy_processes']} busy processes: p50 {s['p50_ms']:.1f} ms, p99 "
                     f"{s['p99_ms']:.1f} ms, max {s['max_ms']:.1f} ms ({s['samples']} wakes)")
    lines.append("one-cycle runs over a lossy sim:// link:")
    for r in result["runs"]:
        st = r.settings
        lines.append(f"  {r.url} ({r.busy_processes} busy, heartbeat {st['heartbeat_s']:g} s, "
                     f"timeout {st['timeout_s']:g} s x {st['attempts']} attempts): "
                     f"{r.completed}/{r.runs} complete in {r.seconds:.0f} s, {r.retries} "
                     f"retries, coils off after every failure: {r.coils_off_after_failure}")
        for msg, n in Counter(f.split(": ", 1)[-1] for f in r.failures).most_common():
            lines.append(f"    failed x{n}: {msg}")
    return "\n".join(lines)



def _solver_text(rows) -> str:
    head = (f"{'law':<8} {'mass g':>8} {'period s':>8} {'tau s':>9} {'bound mm':>9} "
            f"{'measured mm':>11} {'bound/meas':>10} {'choice':>12} {'QS s':>6} {'dyn s':>6}")
    lines = [head, "-" * len(head)]
    for r in rows:
        ratio = r.bound_mm / r.measured_mm if r.measured_mm > 0 else math.inf
        lines.append(f"{r.friction_law:<8} {r.mass_g:8.3g} {r.period_s:8.3g} "
                     f"{r.time_constant_s:9.3g} {r.bound_mm:9.2e} {r.measured_mm:11.2e} "
                     f"{ratio:10.3g} {r.choice:>12} {r.quasi_static_s:6.2f} "
                     f"{r.dynamic_s:6.2f}" + ("" if r.sound else "  BOUND BELOW MEASURED"))
    sound = sum(r.sound for r in rows)
    lines.append(f"bound >= measured in {sound} of {len(rows)} cells; the choice at --tol "
                 f"1e-3 mm is right in {sum(r.choice_right for r in rows)} of {len(rows)}")
    return "\n".join(lines)


def _model_text(rows: list[dict]) -> str:
    lines = [f"{'quantity':<19} {'method':<34} {'setting':<34} {'time':>12} "
             f"{'max error':>11}  reference"]
    for r in rows:
        t = r["time_s"]
        ts = f"{t * 1e6:.2f} us" if t < 1e-3 else f"{t * 1e3:.2f} ms"
        err = "-" if math.isnan(r["max_error_cm"]) else f"{r['max_error_cm'] * 10:.1e} mm"
        lines.append(f"{r['quantity']:<19} {r['method']:<34} {r['setting']:<34} "
                     f"{ts + '/' + r['per']:>12} {err:>11}  {r['reference']}")
    exact = next(r for r in rows if r["setting"] == "one point")
    peer = next(r for r in rows if r["method"].startswith("peer"))
    lines.append(f"exact one point vs peer: {peer['time_s'] / exact['time_s']:.1f}x faster")
    return "\n".join(lines)


def _track_text(rows: list[dict], dec: dict) -> str:
    lines = [f"{'size':<10} {'noise':>5} {'method':<34} {'ms/frame':>9} {'RMS px':>8} "
             f"{'max px':>7} {'miss':>5} {'FP':>4} {'CRB px':>7} {'RMS/CRB':>8}"]
    for r in rows[:-1]:
        lines.append(f"{r['size']:<10} {r['noise']:5.0f} {r['method']:<34} "
                     f"{r['ms_per_frame']:9.3f} {r['rms_px']:8.3f} {r['max_px']:7.3f} "
                     f"{r['misses']:5d} {r['false_positives']:4d} {r['crb_px']:7.4f} "
                     f"{r['rms_px'] / r['crb_px']:8.2f}")
    a = rows[-1]
    lines.append(f"A fit: {a['ms_per_frame'] * 1e3:.0f} us/frame, RMS error in A "
                 f"{a['a_rms'][0]:.2e} / {a['a_rms'][1]:.2e} = {a['rms_px']:.2f}x its "
                 f"Cramér-Rao bound ({a['a_crb'][0]:.2e} / {a['a_crb'][1]:.2e}) at 0.1 mm noise")
    if "error" in dec:
        lines.append(f"track vs decode: {dec['error']}")
    else:
        lines.append(f"offline track of a 1080p MJPG video: {dec['track_fps']:.1f} fps against a "
                     f"bare decode rate of {dec['decode_fps']:.1f} fps ({100 * dec['ratio']:.0f}%),"
                     f" {dec['fits_ok']}/{dec['frames']} fits ok")
    return "\n".join(lines)


def _sim_text(rows: list[dict]) -> str:
    lines = []
    for r in rows:
        lines.append(f"the simulated rig ({r['size']} @ {r['fps']:g} fps, {r['frames']} frames, "
                     f"exit {r['exit_status']}): {r['times_real_time']:.1f}x real time "
                     f"({r['session_s']:.1f} s of gait in a {r['loop_s']:.2f} s loop; setup "
                     f"{r['setup_s']:.2f} s)")
        for k, v in r["stages_ms"].items():
            lines.append(f"  {k:<36} {v:8.3f} ms/frame")
        lines.append(f"  {'total':<36} {sum(r['stages_ms'].values()):8.3f} ms/frame "
                     f"(10x real time: {r['budget_ms_for_10x']:.3f})")
    return "\n".join(lines)


def _run_text(stages: list[dict], live: list[dict]) -> str:
    names = list(stages[0]["stages_ms"])
    lines = ["per-frame cost (ms), one core" + "".join(f" | {r['size']} @ {r['target_fps']:g} fps"
                                                     for r in stages)]
    for n in names:
        lines.append(f"  {n:<28}" + "".join(f" | {r['stages_ms'][n]:>18.3f}" for r in stages))
    lines.append(f"  {'host total (decode..log)':<28}" + "".join(
        f" | {r['host_ms_per_frame']:>18.3f}" for r in stages))
    lines.append(f"  {'frame interval':<28}" + "".join(f" | {r['budget_ms']:>18.3f}"
                                                       for r in stages))
    lines.append(f"  {'headroom':<28}" + "".join(f" | {r['headroom']:>17.1f}x" for r in stages))
    lines.append(f"  {'A fit RMS error vs truth':<28}" + "".join(
        f" | {r['a_rms_error']:>18.2e}" for r in stages))
    lines.append("real time (a video at its own rate, capture thread, sim:// board):")
    for r in live:
        lines.append(f"  {r['size']} @ {r['video_fps']:g} fps: {r['frames']} frames processed, "
                     f"{r['dropped']} dropped, {r['fits_failed']} fits failed, "
                     f"{r['processed_fps']:.1f} fps, exit {r['exit_status']}")
    return "\n".join(lines)
