"""`inchworm-lab bench twin`: what the simulated rig's twin (docs/twin.md) costs per frame, the
former quasi-static twin on the model's lag as the peer in the same run, and what each walks.

Each row steps a simulated rig frame by frame through the default gait (30 fps, the board and
the twin only: no frame is drawn) and reads the rig's own stage clocks."""

from __future__ import annotations

import time

from ..experiment.rig import SceneOptions, SimulatedRig
from ..model.command import GaitCommand
from ..model.params import RobotParams

#: the peer (the twin before issue 20), the default twin, the Coulomb option
URLS = (("former: quasi-static, lag coils",
         "scene://?motion=quasi-static&coil=lag&drift=0&marker_sigma_mm=0"),
        ("default: dynamic, viscous, thermal coils", "scene://"),
        ("coulomb", "scene://?friction=coulomb"))


def twin_rows(quick: bool = False) -> list[dict]:
    gait = GaitCommand()
    seconds = 4.0 if quick else gait.period_ms / 1000.0
    fps = 30.0
    n = int(seconds * fps)
    rows: list[dict] = []
    for name, url in URLS:
        # its own board name: a simulated rig in the same process keeps sim:// to itself
        rig = SimulatedRig(RobotParams(), SceneOptions.parse(url), "sim://bench-twin")
        try:
            rig.board.set_gait(gait)
            rig.board.start(1)
            t0 = time.perf_counter()
            for k in range(1, n + 1):
                rig.step_to(int(k * 1e6 / fps))
            wall = time.perf_counter() - t0
            rows.append({"twin": name, "url": url, "frames": n,
                         "twin_ms_per_frame": 1e3 * rig.stage_s["twin"] / n,
                         "board_ms_per_frame": 1e3 * rig.stage_s["board"] / n,
                         "wall_ms_per_frame": 1e3 * wall / n,
                         "displacement_mm": rig.twin.delta(0, int(seconds * 1e6)),
                         "seconds": seconds})
        finally:
            rig.close()
    peer = float(rows[0]["twin_ms_per_frame"])
    for r in rows:
        r["twin_cost_vs_former"] = r["twin_ms_per_frame"] / peer if peer > 0 else None
    return rows
