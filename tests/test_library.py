"""The library calls behind the commands: result objects, strict JSON, progress, files."""

import json
import math
import time
from dataclasses import dataclass

import cv2
import numpy as np
import pytest

from inchworm_lab.board.edges import EdgesFileError, read_rising_edges_us, write_edges
from inchworm_lab.camera.sources import (
    Frame,
    FrameSource,
    ImageFolderSource,
    SourceError,
    VideoFileSource,
    open_source,
)
from inchworm_lab.errors import InchwormError, UsageError
from inchworm_lab.jsonable import jsonable, no_json, to_json
from inchworm_lab.model.gait import Trapezoid
from inchworm_lab.studies.shape_report import shape_at
from inchworm_lab.studies.simulate import simulate
from inchworm_lab.studies.synth import prepare_folder


class Recorder:
    """A Progress that remembers what it was told."""

    def __init__(self):
        self.events = []

    def task(self, label, total=None, unit="it"):
        rec = self

        class T:
            def advance(self, n=1):
                rec.events.append(("advance", label, n))

            def update(self, done, total=None):
                rec.events.append(("update", label, done, total))

            def describe(self, text):
                rec.events.append(("describe", label, text))

            def close(self):
                rec.events.append(("close", label))
        rec.events.append(("task", label, total))
        return T()

    def note(self, text):
        self.events.append(("note", text))


def test_json_is_strict_and_leaves_out_bulky_fields():
    @dataclass
    class R:
        a: float
        b: np.ndarray
        c: list = no_json(default_factory=list)

    d = jsonable(R(math.inf, np.array([1.0, np.nan, 2.0]), [1]))
    assert d == {"a": None, "b": [1.0, None, 2.0]}
    text = to_json({"x": np.float32(0.5), "y": np.int64(3), "z": (np.bool_(True),)})
    assert json.loads(text) == {"x": 0.5, "y": 3, "z": [True]}
    with pytest.raises(TypeError):
        to_json(object())


def test_shape_at_zero_actuation_is_strict_json(paper):
    r = shape_at(paper, 0.0, 0.0, points=11)
    assert r.feasible_scale is None  # unbounded, not Infinity
    d = json.loads(to_json(r), parse_constant=lambda c: pytest.fail(c))
    assert d["feet_distance_mm"] == pytest.approx(89.0) and len(d["curve_mm"]) == 11


def test_simulate_returns_a_result_and_reports_progress(paper, tmp_path, monkeypatch):
    monkeypatch.setenv("INCHWORM_LAB_CACHE", str(tmp_path))  # a cold cache: a build
    rec = Recorder()
    r = simulate(paper, ideal=Trapezoid(fall_time_s=1.0), cycles=1, solver="quasi-static",
                 tol_mm=1e-3, progress=rec)
    assert r.solver == "quasi-static" and len(r.displacement_per_cycle_mm) == 1
    assert r.dynamic is None and r.gait_source == "ideal"
    assert r.displacement_per_cycle_mm == r.quasi_static.displacement_per_cycle_mm
    assert r.trajectory.t_s.size > 2 and "trajectory" not in jsonable(r)
    assert any(e[0] == "task" and "ShapeSurrogate" in e[1] for e in rec.events)
    assert rec.events[-1][0] == "close"


@pytest.mark.parametrize("kw,match", [({"cycles": 0}, "cycles"), ({"tol_mm": 0.0}, "tolerance"),
                                      ({"rtol": 0.0}, "rtol"), ({"solver": "magic"}, "solver")])
def test_simulate_refuses_bad_requests(paper, kw, match):
    with pytest.raises(UsageError, match=match):
        simulate(paper, ideal=Trapezoid(), **kw)


def test_every_user_error_is_an_inchworm_error():
    from inchworm_lab.board.driver import BoardError
    from inchworm_lab.camera.calibration import CalibrationError
    from inchworm_lab.camera.markers import MarkerSpecError
    from inchworm_lab.clocks import SyncError
    from inchworm_lab.model.gait import GaitError
    from inchworm_lab.model.params import ParameterError
    from inchworm_lab.model.shape import InfeasibleActuation
    for cls in (BoardError, CalibrationError, MarkerSpecError, SyncError, GaitError,
                ParameterError, InfeasibleActuation, SourceError, EdgesFileError, UsageError):
        assert issubclass(cls, InchwormError), cls


def test_synth_folder_rules(tmp_path):
    prepare_folder(tmp_path / "new", overwrite=False)  # absent: fine
    f = tmp_path / "file"
    f.write_text("x")
    with pytest.raises(UsageError, match="not a folder"):
        prepare_folder(f, overwrite=False)
    scene = tmp_path / "scene"
    scene.mkdir()
    (scene / "frame00000.png").write_bytes(b"")
    (scene / "truth.json").write_text("{}")
    with pytest.raises(UsageError, match="--overwrite"):
        prepare_folder(scene, overwrite=False)
    prepare_folder(scene, overwrite=True)
    assert list(scene.iterdir()) == []
    (scene / "thesis.tex").write_text("precious")
    with pytest.raises(UsageError, match="not a rendered scene"):
        prepare_folder(scene, overwrite=True)
    assert (scene / "thesis.tex").exists()


def test_board_edges_round_trip_and_bad_files(tmp_path):
    @dataclass
    class E:
        board_us: int
        led: int
        level: int

    edges = [E(10, 0, 1), E(20, 1, 1), E(30, 0, 0), E(12_000_010, 0, 1)]
    p = write_edges(tmp_path / "edges.json", edges, "sim://")
    assert read_rising_edges_us(p) == [10, 12_000_010]
    legacy = tmp_path / "legacy.json"
    legacy.write_text("[5000000, 17000000]")
    assert read_rising_edges_us(legacy) == [5_000_000, 17_000_000]
    for text, match in (("nope", "not a board-edges"), ('{"a": 1}', "expected a list"),
                        ("[1]", "at least 2"), ('["x", "y"]', "expected a list")):
        bad = tmp_path / "bad.json"
        bad.write_text(text)
        with pytest.raises(EdgesFileError, match=match):
            read_rising_edges_us(bad)
    with pytest.raises(EdgesFileError, match="no such"):
        read_rising_edges_us(tmp_path / "missing.json")


def _video(path, n=12, fps=20.0, size=(64, 48)):
    w = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), fps, size)
    assert w.isOpened()
    for i in range(n):
        img = np.full((size[1], size[0], 3), 10 * i, np.uint8)
        w.write(img)
    w.release()


def test_frame_sources_share_one_interface(tmp_path):
    folder = tmp_path / "stills"
    folder.mkdir()
    for i in range(3):
        cv2.imwrite(str(folder / f"f{i}.png"), np.full((8, 8, 3), 40 * i, np.uint8))
    video = tmp_path / "v.avi"
    _video(video)
    with ImageFolderSource(folder, fps=4.0, grey=False) as src:
        assert isinstance(src, FrameSource) and src.frame_count == 3
        frames = list(src.frames())
    assert [f.t_ns for f in frames] == [0, 250_000_000, 500_000_000]
    assert frames[0].image.shape == (8, 8, 3) and isinstance(frames[0], Frame)
    with open_source(str(video)) as src:
        assert isinstance(src, FrameSource) and src.fps == pytest.approx(20.0)
        frames = list(src.frames())
    assert len(frames) == 12 and frames[1].image.ndim == 2
    assert all(isinstance(f.t_ns, int) for f in frames)
    assert np.allclose(np.diff([f.t_ns for f in frames]), 50_000_000, atol=1e6)


def test_a_video_played_in_real_time_keeps_its_rate(tmp_path):
    video = tmp_path / "v.avi"
    _video(video, n=10, fps=50.0)
    t0 = time.monotonic_ns()
    with VideoFileSource(video, realtime=True) as src:
        stamps = [f.t_ns for f in src.frames()]
    assert len(stamps) == 10
    # paced at the video's rate, never faster (a loaded host may only be slower: no upper
    # bound on the wall clock here)
    assert stamps[0] >= t0 and (stamps[-1] - stamps[0]) / 1e9 >= 0.18 - 0.005
    assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False))


@pytest.mark.parametrize("make,match", [
    (lambda p: p / "none.avi", "no such video"),
    (lambda p: (p / "empty").mkdir() or p / "empty", "no images"),
])
def test_frame_source_errors_are_clear(tmp_path, make, match):
    with pytest.raises(SourceError, match=match):
        open_source(str(make(tmp_path)), fps=5)
    with pytest.raises(SourceError, match="frame rate"):
        d = tmp_path / "one"
        d.mkdir(exist_ok=True)
        cv2.imwrite(str(d / "a.png"), np.zeros((4, 4), np.uint8))
        open_source(str(d))


def test_the_model_does_no_file_io_and_reads_no_environment():
    """The import contract forbids os/pathlib in model/; this catches what imports cannot:
    the open() builtin, numpy's file functions and path methods. The one exception is the
    stamp on numba's cache of compiled kernels (model/kernels/cache.py, named in the
    contract too)."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[1] / "inchworm_lab" / "model"
    exempt = {root / "kernels" / "cache.py"}
    numpy_io = {"save", "savez", "savez_compressed", "load", "loadtxt", "savetxt", "fromfile",
                "genfromtxt", "memmap"}
    path_io = {"read_text", "write_text", "read_bytes", "write_bytes", "unlink", "mkdir",
               "rmdir", "touch", "tofile", "environ", "getenv"}
    found = []
    files = sorted(set(root.rglob("*.py")) - exempt)
    assert len(files) > 20
    for f in files:
        for node in ast.walk(ast.parse(f.read_text(encoding="utf-8"))):
            if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and \
                    node.func.id == "open":
                found.append(f"{f.name}:{node.lineno} open()")
            if isinstance(node, ast.Attribute) and (
                    node.attr in path_io or (node.attr in numpy_io and isinstance(
                        node.value, ast.Name) and node.value.id in ("np", "numpy"))):
                found.append(f"{f.name}:{node.lineno} .{node.attr}")
    assert not found, found


def test_a_study_runs_its_cells_through_the_task_map_it_is_given(paper):
    """The sensitivity grid's cells go through a TaskMap: each case and the cell function
    pickle (what a Dask map ships to its workers), results come back in the cases' order, and
    a cell evaluated through the map is the cell the serial map evaluates."""
    import pickle

    from inchworm_lab.studies import sensitivity as S
    from inchworm_lab.studies.taskmap import SerialMap

    class Shipping:
        """Ships every case as a cluster would; evaluates two of them (the grid's dynamic
        cells cost seconds each) and repeats the last for the rest."""

        def __init__(self):
            self.cases = []

        def map(self, fn, cases, progress=None, label="", prepare=None):
            fn = pickle.loads(pickle.dumps(fn))
            pickle.loads(pickle.dumps(prepare))()  # what a worker runs before the cases
            self.cases = [pickle.loads(pickle.dumps(c)) for c in cases]
            done = [fn(c) for c in self.cases[:2]]
            return done + [done[-1]] * (len(cases) - 2)

    gait = Trapezoid(fall_time_s=1.0).gait()
    shipping = Shipping()
    res = S.sensitivity_grid(paper, gait, cycles=1, tasks=shipping)
    n = len(S.F_GND_MM) * len(S.C_MIN_MM) * len(S.RULES) * len(S.MU_UNITS)
    assert len(shipping.cases) == len(res.rows) == n
    first = SerialMap().map(S._cell, shipping.cases[:2])
    assert res.rows[:2] == first
    assert (first[0].f_gnd_mm, first[0].c_min_mm) == (S.F_GND_MM[0], S.C_MIN_MM[0])
    assert np.isfinite(first[0].quasi_static_mm) and np.isfinite(first[0].dynamic_mm)
