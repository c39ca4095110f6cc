"""Build once what the first `inchworm-lab run` builds on its way: the robot's shape surrogate,
its marker surrogate for the run's marker count, and the compiled kernels (the model's, the
marker detector's, the twin's), so that the first run starts as fast as the next.

    result = prepare(RobotParams(), n_markers=7, progress=progress)
    result.ready_before        # True: nothing was missing (a second call, in about a second)

Each step is checked before it is done and skipped when its product is in the cache: the
surrogates by their cache files (store.py), the kernels by a stamp this step writes in the
cache folder once a dry run has compiled them (numba's own cache holds the machine code; the
stamp records the kernels' sources, numba's version and the robot, and is checked together
with numba's cache files, so an edited kernel, another numba or a cleared cache makes the
step run again). The kernels are compiled by the path that uses them: a one-cycle run of the
paper's gait on the simulated rig at 10 fps, recording nothing (numba compiles a kernel for
the argument types of its first call; a dry run calls each with the types a run does).
"""

from __future__ import annotations

import hashlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numba
import numpy as np

from .. import store
from ..camera.markers import locate
from ..model import kernels
from ..model.command import GaitCommand
from ..model.params import RobotParams
from ..model.shape_fit import (
    GRID,
    MARKER_DEGREE,
    MARKER_TOL_CM,
    MarkerSurrogate,
    ShapeFitter,
    marker_fractions,
)
from ..model.surrogate import ShapeSurrogate, cache_key
from ..progress import SILENT, Progress
from .rig import SceneOptions, SimulatedRig
from .run import RunConfig, run_experiment

#: the stamp of a dry run's compiled kernels, in the cache folder
STAMP = "prepared.json"
#: the dry run: the default camera at 10 fps (fewest frames), the paper's gait, one cycle
DRY_RUN_CAMERA = "scene://?fps=10"


@dataclass(frozen=True)
class PrepareStep:
    name: str
    ready_before: bool          # its product was already in the cache: skipped
    seconds: float
    detail: str = ""


@dataclass(frozen=True)
class PrepareResult:
    steps: list[PrepareStep]
    cache: Path                 # the surrogates' and the stamp's folder
    kernel_cache: list[Path]    # numba's folders
    seconds: float
    markers: int = 7
    notes: list[str] = field(default_factory=list)

    @property
    def ready_before(self) -> bool:
        """Nothing had to be built."""
        return all(s.ready_before for s in self.steps)


def _kernel_dirs() -> list[Path]:
    return sorted({*kernels.CACHE_DIRS, *(Path(d.stats.cache_path) for d in
                                          kernels.cache.dispatchers(locate))})


def _stamp(params: RobotParams) -> dict:
    """What the compiled kernels depend on: their sources, numba, and the robot (its
    constants are arguments, but a robot's first run is what is prepared)."""
    pkg = Path(kernels.__file__).parent
    markers = Path(locate.__file__).parent
    disc = markers.parent / "disc.py"
    sources = kernels.cache.sources_stamp(pkg, markers, disc)
    return {"sources": sources, "numba": numba.__version__,
            "robot": hashlib.sha256(params.cache_key().encode()).hexdigest()[:16]}


def _compiled(params: RobotParams) -> bool:
    path = store.cache_dir() / STAMP
    try:
        stamped = json.loads(path.read_text())
    except (OSError, ValueError):
        return False
    return stamped == _stamp(params) and all(kernels.cache.is_compiled([d])
                                             for d in _kernel_dirs())


def _write_stamp(params: RobotParams) -> None:
    path = store.cache_dir() / STAMP
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f"{STAMP}.tmp")
    tmp.write_text(json.dumps(_stamp(params)))
    tmp.replace(path)


def _cached(cls, params: RobotParams, tol_cm: float, degree: int, tag: str = "") -> bool:
    return store.NpzStore().path(cache_key(cls, params, tol_cm, degree, tag)).exists()


def prepare(params: RobotParams | None = None, n_markers: int = 7, force: bool = False,
            progress: Progress = SILENT) -> PrepareResult:
    """Build what is missing of a first run's needs for `params` (the paper's robot by
    default) and `n_markers` markers; `force` builds the kernels' dry run again."""
    params = params or RobotParams()
    t_all = time.monotonic()
    steps: list[PrepareStep] = []
    notes: list[str] = []

    t0 = time.monotonic()
    ready = _cached(ShapeSurrogate, params, 1e-9, 14)
    task = progress.task("shape surrogate", 1, "step")
    sur = store.load_surrogate(params, progress=progress)
    task.advance()
    task.close()
    steps.append(PrepareStep("shape surrogate", ready, time.monotonic() - t0,
                             "cached" if ready else "built, validated and cached"))

    t0 = time.monotonic()
    fractions = marker_fractions(params, n_markers)
    tag = f"{GRID}|{np.asarray(fractions, float).tolist()!r}"  # load_marker_surrogate's
    ready = _cached(MarkerSurrogate, params, MARKER_TOL_CM, MARKER_DEGREE, tag)
    task = progress.task(f"marker surrogate ({n_markers} markers)", 1, "step")
    ShapeFitter(sur, fractions).prepare(progress)
    task.advance()
    task.close()
    steps.append(PrepareStep(f"marker surrogate ({n_markers} markers)", ready,
                             time.monotonic() - t0,
                             "cached" if ready else "built, validated and cached"))

    t0 = time.monotonic()
    ready = not force and _compiled(params)
    detail = "compiled (numba's cache)"
    if not ready:
        rig = SimulatedRig(params, SceneOptions.parse(DRY_RUN_CAMERA), "sim://")
        try:
            res = run_experiment(rig, params, RunConfig(GaitCommand(), 1, n_markers=n_markers,
                                                        origin="inchworm-lab prepare"),
                                 [], None, progress)
        finally:
            rig.close()
        if not res.ok:  # the kernels ran all the same; say what the dry run met
            notes.append(f"the dry run ended {res.exit_status}: {res.message}")
        _write_stamp(params)
        detail = f"compiled by a dry run ({res.frames} frames on the simulated rig)"
    steps.append(PrepareStep("compiled kernels", ready, time.monotonic() - t0, detail))
    return PrepareResult(steps, store.cache_dir(), _kernel_dirs(), time.monotonic() - t_all,
                         n_markers, notes)
