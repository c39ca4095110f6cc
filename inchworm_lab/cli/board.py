"""`inchworm-lab board`: talk to the SMA driver board (real or simulated)."""

from __future__ import annotations

import argparse
import statistics
from pathlib import Path

from ..board.driver import MAX_CYCLES, Board
from ..board.edges import write_edges
from ..board.flash import flash_xiao
from ..board.ports import AUTO, resolve_port
from ..board.protocol import DEFAULT_LIMITS
from ..errors import UsageError
from ._common import add_command, add_gait, add_output, command_gait
from ._types import existing_file, float_in, int_in, output_file


def board_limits(text: str) -> dict[str, int]:
    """--limits NAME=VALUE,...: some of the board's limits (the others keep their defaults)."""
    out = {}
    for item in text.split(","):
        name, _, value = item.partition("=")
        if name.strip() not in DEFAULT_LIMITS:
            raise argparse.ArgumentTypeError(f"unknown limit {name.strip()!r}; known: "
                                             f"{', '.join(DEFAULT_LIMITS)}")
        try:
            out[name.strip()] = int(value)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{item!r} is not NAME=whole number") from None
    return out


def register(sub) -> None:
    p = sub.add_parser("board", help="talk to the SMA driver board (real or simulated)",
                       description="Drive the board over any pyserial URL: /dev/ttyACM0, "
                                   "COM5, or sim://[?options] for the built-in simulated "
                                   "board; auto for the one XIAO on USB. The coils are "
                                   "switched off on every exit. `board flash` writes the "
                                   "firmware onto a XIAO (firmware/README.md, Flashing).")
    p.add_argument("action", choices=("info", "ping", "status", "run-gait", "stop",
                                      "clear-faults", "flash"),
                   help="clear-faults clears the board's latched faults (say why they happened "
                        "first: an emergency stop, an on-time, heat or watchdog fault); flash "
                        "writes the firmware (make -C firmware uf2) onto a XIAO")
    p.add_argument("--acknowledge-reset", action="store_true",
                   help="clear-faults: also clear reset_in_run, a board reset while a gait ran "
                        "(find out why first: status names the reset's cause)")
    p.add_argument("--limits", type=board_limits, default={}, metavar="NAME=VALUE,...",
                   help="run-gait: the board's limits for the run (" +
                        ", ".join(f"{k} default {v}" for k, v in DEFAULT_LIMITS.items()) +
                        "); looser than a default needs --allow-hotter")
    p.add_argument("--allow-hotter", action="store_true",
                   help="confirm --limits looser than the board's defaults (the board's "
                        "ceilings still hold; the board and the output record it)")
    p.add_argument("--port", default=None, metavar="URL",
                   help="serial port or URL, or auto: the one XIAO on USB (default sim://, the "
                        "simulated board; for flash, auto)")
    p.add_argument("--timeout", type=float_in(0.0, 60.0, lo_open=True), default=1.0,
                   help="reply timeout in s (default 1)")
    p.add_argument("--count", type=int_in(1, 10_000), default=10, help="pings to send (ping)")
    p.add_argument("--cycles", type=int_in(1, MAX_CYCLES), default=1,
                   help="gait cycles (run-gait)")
    p.add_argument("--edges", type=output_file, default=None, metavar="JSON",
                   help="write the LED edges the board reported (run-gait), for "
                        "`track --board-edges`")
    add_command(p, "run-gait")
    add_gait(p, amplitude=False)
    add_flash(p)
    add_output(p)
    p.set_defaults(func=run)


def add_flash(p) -> None:
    g = p.add_argument_group("flash (bossac where found, else the UF2 copied to the XIAO's "
                             "bootloader drive, after a 1200-baud reset; each step printed)")
    g.add_argument("--uf2", type=existing_file, default=None, metavar="FILE",
                   help="the image (default: firmware/build/xiao/inchworm.uf2 of the checkout)")
    g.add_argument("--drive", type=Path, default=None, metavar="FOLDER",
                   help="copy to this mounted bootloader drive (\"Arduino\") instead of using "
                        "bossac (default: found under /media, /run/media or /Volumes)")


def flash(args, out) -> int:
    res = flash_xiao(args.uf2, args.port or AUTO, args.drive, progress=out.progress)
    out.emit(res, f"flashed {res.image} ({res.image_bytes:,} bytes at 0x{res.start_addr:05X}) "
                  f"by {res.method}: the firmware runs on {res.port_after}")
    return 0


def run(args, out) -> int:
    if args.action == "flash":
        return flash(args, out)
    if args.uf2 is not None or args.drive is not None:
        raise UsageError("--uf2 and --drive are options of `board flash`")
    args.port = resolve_port(args.port or "sim://")
    with Board.open(args.port, timeout_s=args.timeout) as board:
        if args.action == "info":
            data = dict(board.info)
            text = "\n".join(f"{k}: {v}" for k, v in data.items())
        elif args.action == "ping":
            rtt = [board.ping() * 1e3 for _ in range(args.count)]
            data = {"port": args.port, "rtt_ms": rtt}
            text = (f"{args.port}: {len(rtt)} pings, round trip min {min(rtt):.2f} / median "
                    f"{statistics.median(rtt):.2f} / max {max(rtt):.2f} ms")
        elif args.action == "status":
            data = board.status()
            text = "\n".join(f"{k}: {v}" for k, v in data.items())
        elif args.action == "clear-faults":
            data = {"port": args.port,
                    "cleared": board.clear_faults(acknowledge_reset=args.acknowledge_reset)}
            text = f"{args.port}: cleared " + (", ".join(data["cleared"]) or "nothing")
        elif args.action == "stop":
            board.stop()
            data = {"port": args.port, "stopped": True}
            text = f"{args.port}: outputs off"
        else:
            gait = command_gait(args)
            if args.limits or args.allow_hotter:
                board.set_limits(**args.limits, allow_hotter=args.allow_hotter)
            res = board.run_gait(gait, args.cycles, out.progress)
            data = {"port": args.port, "gait": gait, "status": res.status,
                    "limits": board.limits, "limits_log": board.limits_log,
                    "telemetry_samples": len(res.telemetry), "led_edges": len(res.led_edges)}
            text = (f"{args.port}: {res.status['cycle']} cycles done, {len(res.telemetry)} "
                    f"telemetry samples, {len(res.led_edges)} LED edges")
            if args.edges:
                data["edges_file"] = str(write_edges(args.edges, res.led_edges, args.port))
                text += f"\nLED edges written to {args.edges}"
    out.emit(data, text)
    return 0
