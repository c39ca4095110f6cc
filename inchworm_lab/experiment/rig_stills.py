"""Calibration stills filmed on the simulated rig: what a bench gives `calibrate`.

`synth --stills` draws the four stills of the shape model itself (its own beta curve); this
films them as a lab does (docs/calibration.md): each still's gait (calibration/stills-*.toml:
the side(s) ramped over 2 s to 800 permille and held to 6 s) runs on the simulated board, the
coils respond as theirs do, and the simulated camera takes the frame at 5 s, once the shape
has stopped changing (the sync LEDs dark: `calibrate` has none to mask); the relaxed still
before any coil was on. With `scene://?physics=rod`
the body filmed is the Cosserat rod (experiment/rod.py): stills of a body the model did not
draw.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import cv2

from ..board.protocol import GaitCommand, SideGait
from ..errors import UsageError
from ..jsonable import jsonable
from ..model.params import RobotParams
from ..progress import SILENT, Progress
from .rig import SceneOptions, SimulatedRig
from .rod import Rod

#: the stills, as `synth --stills` names them (studies/synth.py)
STILLS = ("left", "both", "right", "relaxed")
#: what film_stills writes (and so what it may replace when told to overwrite)
OUTPUTS = ("left.png", "both.png", "right.png", "relaxed.png", "camera.toml", "truth.json")


def _prepare(out: Path, overwrite: bool) -> None:
    """A new or empty folder, or one holding only an earlier film's files with `overwrite`
    (those are removed); anything else refused."""
    if out.exists() and not out.is_dir():
        raise UsageError(f"{out}: exists and is not a folder")
    present = sorted(p.name for p in out.iterdir()) if out.exists() else []
    if not present:
        return
    if not overwrite:
        raise UsageError(f"{out}: the folder is not empty ({len(present)} entries); give "
                         "--overwrite to replace earlier stills, or another folder")
    others = [n for n in present if n not in OUTPUTS]
    if others:
        raise UsageError(f"{out}: holds files that are not filmed stills "
                         f"({', '.join(others[:3])}...): choose another folder")
    for n in present:
        (out / n).unlink()

#: calibration/stills-*.toml: each side ramped over 2 s to 800 permille, held to 6 s
STILL_SIDE = SideGait(0, 2000, 6000, 0, 800)
OFF_SIDE = SideGait(0, 2000, 6000, 0, 0)
ROLE_GAITS = {"left": GaitCommand(12000, STILL_SIDE, OFF_SIDE),
              "both": GaitCommand(12000, STILL_SIDE, STILL_SIDE),
              "right": GaitCommand(12000, OFF_SIDE, STILL_SIDE)}


@dataclass(frozen=True)
class FilmedStills:
    out: Path
    images: dict[str, Path]                 # role -> PNG
    actuation: dict[str, list[float]]       # role -> the coils' (A_L, A_R) at the still
    feet_distance_mm: dict[str, float]      # role -> the filmed body's, where it knows it
    camera_calibration: Path
    truth: Path


def film_stills(out_dir: str | Path, robot: RobotParams, scene: str = "scene://?physics=rod",
                at_s: float = 5.0, overwrite: bool = False,
                progress: Progress = SILENT) -> FilmedStills:
    """Film left.png, both.png, right.png and relaxed.png of the simulated rig the `scene`
    URL describes into `out_dir`, with camera.toml (the scene camera's exact calibration)
    and truth.json (each still's coil actuation and, on the rod, its feet distance and
    length)."""
    if not 0.5 <= at_s <= 6.0:
        raise UsageError(f"at_s = {at_s}: the still is taken while the coils are held on, "
                         "within 0.5-6 s")
    opts = SceneOptions.parse(scene)
    out = Path(out_dir)
    _prepare(out, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    images: dict[str, Path] = {}
    act: dict[str, list[float]] = {}
    feet: dict[str, float] = {}
    shapes: dict[str, dict] = {}
    cam_path = out / "camera.toml"
    for role in STILLS:
        progress.note(f"filming the {role} still")
        rig = SimulatedRig(robot, opts, progress=progress)
        try:
            if role == "relaxed":
                t_us = 0
            else:
                rig.board.set_gait(ROLE_GAITS[role])
                rig.board.start(1)
                t_us = int(round(at_s * 1e6))
            img, _ = rig.frame_at(t_us, leds=False)
            images[role] = out / f"{role}.png"
            cv2.imwrite(str(images[role]), img)
            act[role] = [float(v) for v in rig.twin.a]
            if isinstance(rig.twin, Rod):
                feet[role] = rig.twin.feet_distance_mm()
                shapes[role] = {"feet_distance_mm": feet[role],
                                "length_mm": rig.twin.length_mm(),
                                "centreline_mm": rig.twin.centreline_mm().round(4).tolist()}
            if role == "relaxed":
                rig.calibration.to_toml(cam_path)
            description = rig.twin_description()
        finally:
            rig.board.stop()
            rig.close()
    truth = {"scene": scene, "at_s": at_s, "stills": {r: p.name for r, p in images.items()},
             "actuation": act, "bodies": shapes, "rig": description}
    truth_path = out / "truth.json"
    truth_path.write_text(json.dumps(jsonable(truth), indent=1))
    return FilmedStills(out, images, act, feet, cam_path, truth_path)
