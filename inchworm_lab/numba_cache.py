"""One cache stamp for kernels compiled across several files.

numba's on-disk cache (`cache=True`) keys a compiled function on its own source file only (the
file's hash, its bytecode and its signature): a kernel that calls, and so compiles in, a
function from another file would keep the old callee's machine code after that file changed
(a `git pull` of an editable install). So a package of kernels stamps its cache folder with
one hash of every source its kernels compile in: at import, before any kernel is called
(numba reads its index at the first call), `drop_stale` compares the stamp beside numba's
cache files with the sources' hash and, when they differ, deletes the package's cached kernels
and writes the new stamp; the next call of each kernel compiles it afresh. It costs reading
a few files once per process (well under a millisecond).

This is the one file I/O the numerical core reaches (numba's compiled code, not the model's
data); the model's own files are `store.py`'s.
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
    """The folders numba caches these dispatchers in (beside the sources, NUMBA_CACHE_DIR or
    the user's cache, wherever numba puts them)."""
    return sorted({Path(d.stats.cache_path) for d in dispatchers})


def dispatchers(*modules) -> list:
    """The numba dispatchers defined in these modules."""
    return [v for m in modules for v in vars(m).values()
            if hasattr(v, "py_func") and v.py_func.__module__ == m.__name__]


def is_compiled(dirs: Iterable[Path]) -> bool:
    """Whether numba's on-disk cache holds compiled kernels in any of these folders."""
    return any(any(d.glob("*.nbi")) for d in dirs)


def stamp_package(modules, *sources: str | Path) -> list[Path]:
    """Check the cache of `modules`' kernels against the stamp of `sources` (dropping the
    stale ones); returns their cache folders."""
    dirs = cache_dirs(dispatchers(*modules))
    stamp = sources_stamp(*sources)
    for d in dirs:
        drop_stale(d, stamp, [m.__name__.rsplit(".", 1)[-1] for m in modules])
    return dirs
