"""`inchworm-lab prepare`: what the first run builds, built once; each step skipped when its
product is cached, a second call says everything is ready, and a changed kernel source or a
cleared numba cache makes the kernels' step run again."""

import json
import shutil
from dataclasses import replace

import pytest

from inchworm_lab import store
from inchworm_lab.cli import main
from inchworm_lab.experiment import prepare as prep
from inchworm_lab.model.params import RobotParams
from inchworm_lab.model.shape_fit import ShapeFitter, marker_fractions


class Recorder:
    """A Progress that keeps the tasks' labels."""

    def __init__(self):
        self.tasks, self.notes = [], []

    def task(self, label, total=None, unit="it"):
        self.tasks.append(label)
        from inchworm_lab.progress import SILENT
        return SILENT.task(label, total, unit)

    def note(self, text):
        self.notes.append(text)


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A cache folder of its own holding the session's surrogates (built once per test
    session) but no stamp of compiled kernels."""
    params = RobotParams()
    ShapeFitter(store.load_surrogate(params), marker_fractions(params, 7)).prepare()
    own = tmp_path / "cache"
    shutil.copytree(store.cache_dir(), own, ignore=shutil.ignore_patterns(prep.STAMP))
    monkeypatch.setenv("INCHWORM_LAB_CACHE", str(own))
    return own


def test_prepare_builds_what_is_missing_once(cache, capsys, monkeypatch):
    progress = Recorder()
    first = prep.prepare(progress=progress)
    assert [s.name for s in first.steps] == ["shape surrogate", "marker surrogate (7 markers)",
                                             "compiled kernels"]
    assert [s.ready_before for s in first.steps] == [True, True, False]
    assert not first.ready_before and not first.notes, first.notes
    assert "dry run" in first.steps[2].detail and (cache / prep.STAMP).exists()
    # a progress bar for each step (the dry run's is the run's own, over its frames)
    assert {"shape surrogate", "marker surrogate (7 markers)", "run"} <= set(progress.tasks)

    def no_run(*args, **kwargs):
        raise AssertionError("a second prepare ran the dry run again")

    monkeypatch.setattr(prep, "run_experiment", no_run)
    again = prep.prepare()
    assert again.ready_before
    assert main(["prepare", "--quiet"]) == 0
    assert capsys.readouterr().out.startswith("everything is ready")
    assert main(["prepare", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert [s["ready_before"] for s in out["steps"]] == [True, True, True]

    monkeypatch.undo()
    monkeypatch.setenv("INCHWORM_LAB_CACHE", str(cache))
    forced = prep.prepare(force=True)
    assert not forced.steps[2].ready_before and forced.steps[0].ready_before


def test_a_changed_source_or_another_robot_is_not_ready(cache, monkeypatch):
    prep._write_stamp(RobotParams())
    assert prep._compiled(RobotParams())
    stamped = json.loads((cache / prep.STAMP).read_text())
    (cache / prep.STAMP).write_text(json.dumps({**stamped, "sources": "edited"}))
    assert not prep._compiled(RobotParams())
    prep._write_stamp(RobotParams())
    other = replace(RobotParams(), length_cm=RobotParams().length_cm * 1.1)
    assert not prep._compiled(other)
    # numba's cache cleared: its folders hold no compiled kernel
    monkeypatch.setattr(prep, "_kernel_dirs", lambda: [cache / "no-kernels-here"])
    assert not prep._compiled(RobotParams())


def test_a_missing_surrogate_is_seen(cache):
    params = RobotParams()
    tag = f"{prep.GRID}|{[float(f) for f in marker_fractions(params, 7)]!r}"
    assert prep._cached(prep.MarkerSurrogate, params, prep.MARKER_TOL_CM, prep.MARKER_DEGREE,
                        tag)
    assert not prep._cached(prep.MarkerSurrogate, params, prep.MARKER_TOL_CM,
                            prep.MARKER_DEGREE, tag + "x")
    for f in cache.glob("surrogate-*.npz"):
        f.unlink()
    assert not prep._cached(prep.ShapeSurrogate, params, 1e-9, 14)
