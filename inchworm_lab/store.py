"""The model's files: the disk cache of built surrogates and compiled kernels, and robot
calibrations as TOML files.

The numerical core (`model/`) does no file I/O and reads no environment (the layer contract
forbids it): it builds surrogates and keeps them in whatever `model.surrogate.ArrayStore` it
is handed, and parses a calibration from its text. This module is that edge: everything above
the model that wants the cache or a calibration file comes here.

The cache folder is $INCHWORM_LAB_CACHE, else $XDG_CACHE_HOME/inchworm-lab, else
~/.cache/inchworm-lab.
"""

from __future__ import annotations

import logging
import os
import zipfile
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from .model import kernels
from .model import surrogate as _sur
from .model.params import ParameterError, RobotParams
from .progress import SILENT, Progress

log = logging.getLogger(__name__)


def cache_dir() -> Path:
    """$INCHWORM_LAB_CACHE, else $XDG_CACHE_HOME/inchworm-lab, else ~/.cache/inchworm-lab."""
    env = os.environ.get("INCHWORM_LAB_CACHE")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "inchworm-lab"


class NpzStore:
    """Surrogates as `surrogate-KEY.npz` files in a folder (the cache folder when none is
    given, looked up at each use so a changed $INCHWORM_LAB_CACHE is followed). A write is
    atomic (a crash never leaves half a file); an unreadable file is reported and rebuilt."""

    def __init__(self, root: str | Path | None = None):
        self._root = None if root is None else Path(root)

    @property
    def root(self) -> Path:
        return self._root if self._root is not None else cache_dir()

    def path(self, key: str) -> Path:
        return self.root / f"surrogate-{key}.npz"

    def load(self, key: str) -> Mapping[str, np.ndarray] | None:
        path = self.path(key)
        if not path.exists():
            return None
        try:
            with np.load(path, allow_pickle=False) as z:
                return {k: z[k] for k in z.files}
        except (OSError, ValueError, EOFError, zipfile.BadZipFile) as exc:
            log.warning("ignoring unreadable surrogate cache %s: %s", path, exc)
            return None

    def save(self, key: str, arrays: dict[str, np.ndarray]) -> None:
        path = self.path(key)
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(f".tmp{os.getpid()}.npz")
            np.savez(tmp, allow_pickle=False, **arrays)
            os.replace(tmp, path)
        except OSError as exc:
            log.warning("could not write surrogate cache %s: %s", path, exc)


class _ProcessStore:
    """The disk store with this process's memory in front: a surrogate read from the cache
    folder (or built) once is kept for the life of the process (a sweep's cells, a worker's
    tasks), per cache folder."""

    def __init__(self) -> None:
        self.memory = _sur.MemoryStore()

    def load(self, key: str) -> Mapping[str, np.ndarray] | None:
        disk = NpzStore()
        mem = f"{disk.root}|{key}"
        got = self.memory.load(mem)
        if got is None:
            got = disk.load(key)
            if got is not None:
                self.memory.save(mem, dict(got))
        return got

    def save(self, key: str, arrays: dict[str, np.ndarray]) -> None:
        disk = NpzStore()
        disk.save(key, arrays)
        self.memory.save(f"{disk.root}|{key}", arrays)


_PROCESS = _ProcessStore()


def load_surrogate(params: RobotParams, tol_cm: float = 1e-9, degree: int = 14,
                   use_cache: bool = True, progress: Progress = SILENT) -> _sur.ShapeSurrogate:
    """The robot's shape surrogate from the disk cache (read once per process), or built,
    validated and cached (the marker surrogates derived from it are cached beside it)."""
    return _sur.load_surrogate(params, tol_cm, degree, _PROCESS if use_cache else None,
                               progress)


def kernels_compiled() -> bool:
    """Whether numba's on-disk cache holds the model's kernels (else the first call compiles
    them, about 20 s): for telling a user why the first run after installing is slow."""
    return kernels.is_compiled()


COMPILING_NOTE = ("compiling the model's kernels (the first run after installing; about "
                  "20 s, cached afterwards)")


def note_if_compiling(progress: Progress) -> None:
    """Tell the user why the first run after installing is slow (the kernels compile)."""
    if not kernels_compiled():
        progress.note(COMPILING_NOTE)


# -- robot calibrations ---------------------------------------------------------------------
def read_robot(path: str | Path) -> RobotParams:
    """A robot calibration TOML file (one-line errors for a missing or unreadable file)."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ParameterError(f"calibration file not found: {path}") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ParameterError(f"{path}: cannot read the calibration: {exc}") from None
    return RobotParams.from_toml_text(text, str(path))


def load_robot(path: str | Path | None = None) -> RobotParams:
    """A calibration file, or the paper's robot (the defaults) when no path is given."""
    return RobotParams() if path is None else read_robot(path)


def write_robot(params: RobotParams, path: str | Path, comment: str = "") -> Path:
    """Write `params` as a robot calibration TOML, `comment` lines at its head."""
    p = Path(path)
    p.write_text(params.to_toml_text(comment), encoding="utf-8")
    return p
