"""The compiled kernels against the numpy paths and brute force they replace in hot loops."""

import ast
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from inchworm_lab.model import kernels as K
from inchworm_lab.model.contact import friction, kernel_consts
from inchworm_lab.model.gait import Leg, Trapezoid
from inchworm_lab.model.locomotion import SWITCH_TOL, Locomotion


def test_scalar_surrogate_matches_the_batched_one(surrogate):
    """kernels.surrogate_point (one point, inside compiled loops) against
    ShapeSurrogate.evaluate (patch-grouped matrix products), both charts and the boundary."""
    al, ar = surrogate.sample_domain(n_grid=31, n_random=2000)
    v, gl, gr = surrogate.evaluate(al, ar, gradient=True)
    out = K.surrogate_many(surrogate.kernel_data, al, ar, True)
    np.testing.assert_allclose(out[:, 0:2], v, rtol=0, atol=1e-13)
    np.testing.assert_allclose(out[:, 2:4], gl, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out[:, 4:6], gr, rtol=1e-12, atol=1e-12)
    in_square = (al <= surrogate.c_square) & (ar <= surrogate.c_square)
    assert in_square.any() and (~in_square).any()


def _rows(loc, al, ar):
    d = loc.surrogate.delta_lambda(al, ar)
    return d, K.friction_many(np.asarray(al, float), np.asarray(ar, float), d, loc._consts)


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(-1e-3, 1e-3), st.floats(-1e-3, 1e-3))
def test_tracked_contacts_equal_the_full_search(locomotion, u, v, du, dv):
    """Tracking a neighbour's crossings by Newton finds the crossings the full search finds."""
    r = float(locomotion.surrogate.radius(np.array([v * np.pi / 2]))[0])
    a0 = np.array([u * r * np.cos(v * np.pi / 2), u * r * np.sin(v * np.pi / 2)]) * 0.98
    a1 = np.maximum(a0 + [du, dv], 0.0)
    d0, row0 = _rows(locomotion, a0[:1], a0[1:])
    d1, row1 = _rows(locomotion, a1[:1], a1[1:])
    # a topology change between the two: tracking is not used across it
    assume(row0[0, K.FR.n_cross] == row1[0, K.FR.n_cross])
    k = locomotion._consts
    buf = np.empty(K.MAX_CROSS)
    K.friction_one(a0[0], a0[1], d0[0], k, buf, np.empty(K.N_ROW))
    tracked = np.empty(K.N_ROW)
    K.friction_tracked(a1[0], a1[1], d1[0], k, buf, int(row1[0, K.FR.n_cross]), buf, tracked)
    keep = [j for j in range(K.N_ROW) if j != K.FR.h_max]
    np.testing.assert_allclose(tracked[keep], row1[0, keep], rtol=0, atol=1e-10)


def _dense_switches(loc, leg, n=4001):
    """Brute force: the signature on a dense grid of the leg, and the brackets where it
    changes."""
    s = np.linspace(0.0, 1.0, n)
    al, ar = leg.at(s)
    al, ar = np.maximum(al, 0.0), np.maximum(ar, 0.0)
    sig = friction(loc.params, loc.shape, al, ar, loc.surrogate.delta_lambda(al, ar)).signature
    k = np.flatnonzero(sig[1:] != sig[:-1])
    return s[k], s[k + 1]


LEGS = [leg for leg in Trapezoid().gait().legs() + Trapezoid(fall_time_s=1.0).gait().legs()
        if leg.moves] + [Leg(0.0, 1.0, (0.05, 0.7), (0.6, 0.02)),
                         Leg(0.0, 1.0, (0.0, 0.3), (0.45, 0.45))]


@pytest.mark.parametrize("rule", ["contact-length", "tangent-angle"])
def test_switches_match_a_dense_scan(paper, surrogate, rule):
    loc = Locomotion(paper.replace(friction_rule=rule), surrogate)
    found = loc.switch_points_many(LEGS)
    total = 0
    for leg, sw in zip(LEGS, found, strict=True):
        lo, hi = _dense_switches(loc, leg)
        # the same switches: one in each dense bracket (none hide at this resolution)
        assert sw.size == lo.size, (leg, sw, lo)
        assert np.all((sw >= lo - SWITCH_TOL) & (sw <= hi + SWITCH_TOL))
        total += sw.size
        # each is located to SWITCH_TOL: the signature differs across sw +- SWITCH_TOL
        for x in sw:
            s = np.array([x - SWITCH_TOL, x + SWITCH_TOL])
            al, ar = (np.maximum(v, 0.0) for v in leg.at(s))
            sig = friction(loc.params, loc.shape, al, ar,
                           loc.surrogate.delta_lambda(al, ar)).signature
            assert sig[0] != sig[1]
    assert total >= 10


def test_tracking_does_not_change_the_integral(locomotion):
    """leg_fields with tracking inside pieces equals the full search at every node."""
    legs = [leg for leg in Trapezoid(fall_time_s=1.0).gait().legs() if leg.moves]
    s = np.concatenate([np.linspace(a + 1e-3, b - 1e-3, 9)
                        for pieces in locomotion.pieces_many(legs) for a, b in pieces])
    leg_of = np.concatenate([np.full(9, i) for i, pieces in
                             enumerate(locomotion.pieces_many(legs)) for _ in pieces])
    piece = np.repeat(np.arange(s.size // 9), 9)
    tracked = locomotion.leg_fields(legs, leg_of, s, piece)
    full = locomotion.leg_fields(legs, leg_of, s, np.arange(s.size))
    np.testing.assert_allclose(tracked, full, rtol=0, atol=1e-10)


def test_kernel_consts_follow_the_params(paper, model):
    k = kernel_consts(paper.replace(friction_rule="tangent-angle"), model)
    assert k[K.CONSTS.rule] == 1.0 and k[K.CONSTS.sigma_min] == paper.sigma_min_cm
    assert k[K.CONSTS.norm] == pytest.approx(model.norm)


# -- one cache stamp across the kernel files ------------------------------------------------------
_KERNELS = Path(K.__file__).parent
#: what a kernel file may import: anything else could be compiled into a kernel without the
#: stamp (a hash of this package's files) seeing it change
_ALLOWED = {"__future__", "math", "typing", "hashlib", "os", "collections.abc", "pathlib",
            "numpy", "numba"}


def test_the_kernel_files_import_nothing_the_stamp_does_not_cover():
    seen = set()
    for path in sorted(_KERNELS.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom):
                assert node.level in (0, 1), (path.name, node.module)  # no `from ..`
                if node.level == 0:
                    seen.add(node.module)
            elif isinstance(node, ast.Import):
                seen.update(a.name for a in node.names)
    assert seen <= _ALLOWED, seen - _ALLOWED
    assert len(list(_KERNELS.glob("*.py"))) >= 9  # the package, not a stray folder


def test_the_stamp_changes_with_any_kernel_file_and_only_then(tmp_path):
    pkg = tmp_path / "kernels"
    shutil.copytree(_KERNELS, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    stamp = K.cache.sources_stamp(pkg)
    assert K.cache.sources_stamp(pkg) == stamp == K.cache.sources_stamp(_KERNELS)
    for path in sorted(pkg.glob("*.py")):
        text = path.read_text()
        path.write_text(text + "\n")
        assert K.cache.sources_stamp(pkg) != stamp, path.name
        path.write_text(text)
    assert K.cache.sources_stamp(pkg) == stamp
    (pkg / "shape.py").rename(pkg / "shapes.py")  # a renamed file is a change too
    assert K.cache.sources_stamp(pkg) != stamp


def test_a_stale_stamp_drops_the_packages_cached_kernels_and_nothing_else(tmp_path):
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    ours = ["friction.friction_one-12.py311.nbi", "friction.friction_one-12.py311.1.nbc",
            "legs.leg_fields-80.py311.nbi"]
    others = ["frictional.f-1.py311.nbi", "friction.cpython-311.pyc", "other.g-2.py311.1.nbc"]
    for name in ours + others:
        (cache / name).write_text("")
    assert K.cache.drop_stale(cache, "a", ["friction", "legs"])      # no stamp yet: dropped
    assert sorted(p.name for p in cache.iterdir()) == sorted(others + [K.cache.STAMP])
    (cache / ours[0]).write_text("")
    assert not K.cache.drop_stale(cache, "a", ["friction", "legs"])  # the same stamp: kept
    assert (cache / ours[0]).exists()
    assert K.cache.drop_stale(cache, "b", ["friction", "legs"])      # a new stamp: dropped
    assert not (cache / ours[0]).exists()
    assert (cache / K.cache.STAMP).read_text() == "b"


_PROBE = """
import math
import numpy as np
import kernels
# the paper robot's constants (contact.kernel_consts), and the left foot's contact end of a
# shape, which depends on the bump heights (shape.py) that track_crossing (contacts.py)
# compiles in
norm = math.gamma(4.3) / (math.gamma(2.0) * math.gamma(2.3))
k = np.array([6.636, 2.0, 2.3, norm, 0.05, 40.0, 10.0, 0.2, 0.0, 0.9272952180016122])
print(repr(kernels.track_crossing(0.1, True, 0.0, 6.646, 0.3, 0.2, 0.01, k)))
print(kernels.CACHE_DIRS[0])
"""


def _probe(pkg_parent, numba_cache):
    env = {**os.environ, "PYTHONPATH": str(pkg_parent), "NUMBA_CACHE_DIR": str(numba_cache)}
    out = subprocess.run([sys.executable, "-c", _PROBE], env=env, cwd=pkg_parent,
                         capture_output=True, text=True, check=True).stdout.splitlines()
    return out[0], Path(out[1])


def test_an_edit_in_one_kernel_file_is_not_served_stale_by_the_others_cache(tmp_path):
    """numba keys track_crossing's cached code on contacts.py alone; after an edit of
    shape.py, whose height_slope it compiles in, numba by itself serves the old result (shown
    with the stamp forged to the new sources); the package's stamp makes it compile afresh."""
    pkg = tmp_path / "kernels"
    shutil.copytree(_KERNELS, pkg, ignore=shutil.ignore_patterns("__pycache__"))
    first, cache_dir = _probe(tmp_path, tmp_path / "numba")   # compiles and caches
    assert (cache_dir / K.cache.STAMP).exists() and any(cache_dir.glob("contacts.*.nbi"))
    shape = pkg / "shape.py"
    edited = shape.read_text().replace("    return h, g / sm\n", "    return 0.5 * h, g / sm\n")
    assert edited != shape.read_text()
    shape.write_text(edited)
    fresh, _ = _probe(tmp_path, tmp_path / "numba-fresh")    # the edit, compiled from nothing
    assert fresh != first
    # numba alone: the stamp forged to say the cache is current serves contacts.py's old code
    old_stamp = (cache_dir / K.cache.STAMP).read_text()
    (cache_dir / K.cache.STAMP).write_text(K.cache.sources_stamp(pkg))
    assert _probe(tmp_path, tmp_path / "numba")[0] == first
    # the real stamp: the cached kernels are dropped and the edit is what runs
    (cache_dir / K.cache.STAMP).write_text(old_stamp)
    assert _probe(tmp_path, tmp_path / "numba")[0] == fresh
    assert (cache_dir / K.cache.STAMP).read_text() == K.cache.sources_stamp(pkg)
