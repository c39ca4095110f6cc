"""One cache stamp for every kernel file.

numba's on-disk cache (`cache=True`) keys a compiled function on its own source file only (the
file's hash, its bytecode and its signature): a kernel in friction.py that calls, and so
compiles in, contacts.height_slope from another file would keep the old callee's machine code
after contacts.py changed (a `git pull` of an editable install). So the package stamps the
cache with one hash of all its sources: at import, before any kernel is called (numba reads
its index at the first call), `drop_stale` compares the stamp beside numba's cache files with
the sources' hash and, when they differ, deletes this package's cached kernels and writes the
new stamp; the next call of each kernel compiles it afresh. It costs reading the package's
few files once per process (well under a millisecond).

The kernel files import nothing from the project outside this package (tested), so the hash
covers everything compiled into them; numba's own check covers a new numba version. The cost
of one stamp for all files: an edit anywhere (a docstring too) recompiles every kernel once
(about 20 s). The limit: a process that imported the old sources and first compiles a kernel
after the edit still stores the old code under the new stamp (numba's cache has no hook to
stop it); restart such a process after editing the kernels.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterable
from pathlib import Path

#: the stamp's file name in each cache folder
STAMP = "kernels.stamp"

def sources_stamp(*sources: str | Path) -> str:
    """The sha256 of the names and contents of the source files: each a file, or a folder
    whose *.py files count (in name order)."""
    h = hashlib.sha256()
    for src in sources:
        src = Path(src)
        for path in sorted(src.glob("*.py")) if src.is_dir() else [src]:
            h.update(path.name.encode())
            h.update(b"\0")
            h.update(path.read_bytes())
            h.update(b"\0")
    return h.hexdigest()


def drop_stale(cache_dir: Path, stamp: str, modules: Iterable[str]) -> bool:
    """Delete numba's cached kernels of `modules` (file stems) in cache_dir unless the stamp
    there equals `stamp`, then write it; True when it dropped them. Best effort: a cache
    folder that cannot be read or written is left to numba (which then does not use it)."""
    marker = cache_dir / STAMP
    try:
        if marker.exists() and marker.read_text() == stamp:
            return False
        for stem in modules:
            for path in cache_dir.glob(f"{stem}.*.nb[ic]"):
                path.unlink(missing_ok=True)
        cache_dir.mkdir(parents=True, exist_ok=True)
        tmp = marker.with_name(f"{STAMP}.{os.getpid()}.tmp")
        tmp.write_text(stamp)
        tmp.replace(marker)  # atomic: another process never reads half a stamp
    except OSError:
        return False
    return True


def cache_dirs(dispatchers: Iterable) -> list[Path]:
    """The folders numba caches these dispatchers in (one for a package's files, wherever
    numba puts it: beside the sources, NUMBA_CACHE_DIR or the user's cache); a kernel that
    is not cached itself (rosenbrock.rodas4, compiled into its cached callers) has none."""
    return sorted({Path(d.stats.cache_path) for d in dispatchers if d.stats.cache_path})


def dispatchers(*modules) -> list:
    """The numba dispatchers defined in these modules."""
    return [v for m in modules for v in vars(m).values()
            if hasattr(v, "py_func") and v.py_func.__module__ == m.__name__]


def stamp_package(modules, *sources: str | Path) -> list[Path]:
    """Check the cached kernels of `modules` against one stamp of `sources` (everything
    compiled into them), dropping the stale ones; returns their cache folders. For another
    package of kernels across files (camera.markers: its own sources and camera/disc.py)."""
    dirs = cache_dirs(dispatchers(*modules))
    stamp = sources_stamp(*sources)
    for d in dirs:
        drop_stale(d, stamp, [m.__name__.rsplit(".", 1)[-1] for m in modules])
    return dirs


def is_compiled(dirs: Iterable[Path]) -> bool:
    """Whether numba's on-disk cache holds compiled kernels in any of these folders."""
    return any(any(d.glob("*.nbi")) for d in dirs)
