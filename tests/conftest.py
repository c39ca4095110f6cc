import os
import sys
from pathlib import Path

# one BLAS/OpenMP thread per test process: with `pytest -n N` the N workers already fill the
# cores, and oversubscribed threads starve the real-time tests' heartbeat threads and the
# firmware-in-the-loop process (set before numpy is imported)
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import pytest
from hypothesis import settings
from hypothesis.configuration import set_hypothesis_home_dir

sys.path.insert(0, str(Path(__file__).parent))  # for mp_reference

from inchworm_lab.model.params import RobotParams  # noqa: E402
from inchworm_lab.model.shape import ShapeModel  # noqa: E402

# The suite draws the same examples on every run, so what passes here passes in CI (a random
# draw there once found what no run here had). `pytest --hypothesis-profile explore` draws
# afresh each run: search with it after changing a model or a parser, and turn what it finds
# into a fixed test (tests/test_locomotion.py's sub-resolution fall came from such a draw).
# Hypothesis keeps its state (the exploring profile's failures, its constants cache) in the
# user's cache, not in a `.hypothesis/` folder in the checkout.
set_hypothesis_home_dir(Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
                        / "inchworm-lab" / "hypothesis")
settings.register_profile("fixed", derandomize=True, database=None)
settings.register_profile("explore", derandomize=False)
settings.load_profile("fixed")


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory, worker_id):
    """Surrogates built by the tests go to a per-session cache, never the user's; the
    workers of one `pytest -n N` session share it (its writes are atomic renames), so a
    robot's surrogate is built once per session, not once per worker."""
    if worker_id == "master":
        path = tmp_path_factory.mktemp("cache")
    else:
        path = tmp_path_factory.getbasetemp().parent / "cache"
        path.mkdir(exist_ok=True)
    old = os.environ.get("INCHWORM_LAB_CACHE")
    os.environ["INCHWORM_LAB_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("INCHWORM_LAB_CACHE", None)
    else:
        os.environ["INCHWORM_LAB_CACHE"] = old


SOURCE_SUFFIXES = {".py", ".md", ".cpp", ".h", ".ino"}


def _checkout_files(root: Path) -> dict[str, int] | None:
    """Every file git would see in the checkout (tracked, or untracked and not ignored) with
    its modification time; None outside a git checkout."""
    import subprocess
    try:
        out = subprocess.run(["git", "-C", str(root), "ls-files", "-z", "--cached", "--others",
                              "--exclude-standard"], capture_output=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    files = {}
    for name in out.decode().split("\0"):
        if name:
            try:
                files[name] = (root / name).stat().st_mtime_ns
            except FileNotFoundError:
                files[name] = -1  # deleted in the work tree
    return files


@pytest.fixture(scope="session", autouse=True)
def _nothing_lands_in_the_checkout():
    """No test writes into the checkout: not a new file anywhere in it (a bad value such as
    "abc" is still a valid relative output path, and once such files got committed), not a
    change to a tracked one (source files aside, which a developer may be editing). Ignored
    build outputs (.venv, __pycache__, firmware/build) are not looked at."""
    root = Path(__file__).resolve().parents[1]
    before = _checkout_files(root)
    cwd = Path.cwd()
    cwd_before = {p.name for p in cwd.iterdir()}
    yield
    after = _checkout_files(root)
    if before is not None and after is not None:
        # source a developer edits while the suite runs is not a test's output
        changed = sorted(n for n in after if before.get(n) != after[n]
                         and Path(n).suffix not in SOURCE_SUFFIXES)
        assert not changed, f"tests wrote into the checkout {root}: {changed[:20]}"
    # the folder pytest runs in, where that is not the checkout (hidden tool state aside)
    new = sorted(n for n in {p.name for p in cwd.iterdir()} - cwd_before
                 if not n.startswith("."))
    assert not new, f"tests wrote into {cwd}: {new}"


@pytest.fixture(autouse=True)
def _numpy_errors_raise():
    with np.errstate(divide="raise", over="raise", invalid="raise", under="ignore"):
        yield


@pytest.fixture(scope="session")
def paper():
    return RobotParams()


@pytest.fixture(scope="session")
def model(paper):
    return ShapeModel.of(paper)


@pytest.fixture(scope="session")
def surrogate(paper, _isolated_cache):
    from inchworm_lab.store import load_surrogate
    return load_surrogate(paper, 1e-9)


@pytest.fixture(scope="session")
def locomotion(paper, surrogate):
    from inchworm_lab.model.locomotion import Locomotion
    return Locomotion(paper, surrogate)


def pytest_addoption(parser):
    parser.addoption("--port", action="append", default=None,
                     help="board URL(s) for the driver suite (default: sim:// and the "
                          "firmware-in-the-loop pty); e.g. --port /dev/ttyACM0")


FIRMWARE = Path(__file__).resolve().parents[1] / "firmware"


@pytest.fixture(scope="session")
def fil_port(fil_process):
    """The firmware-in-the-loop's pty path."""
    return fil_process[1]


@pytest.fixture(scope="session")
def fil_process():
    """Build and start the firmware-in-the-loop executable; yields (process, pty path)."""
    import shutil
    import subprocess
    if shutil.which("g++") is None or shutil.which("make") is None:
        pytest.skip("g++/make not installed: firmware-in-the-loop unavailable")
    subprocess.run(["make", "-s", "-C", str(FIRMWARE), "fil"], check=True)
    proc = subprocess.Popen([str(FIRMWARE / "build" / "fil")], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)
    path = proc.stdout.readline().strip()
    # a cold boot: the firmware keeps both coils off for its default cool-down (2 s), since
    # it cannot know they were not on just before; let it pass, as a bench board has
    import time
    time.sleep(2.1)
    yield proc, path
    proc.stdin.close()  # the firmware-in-the-loop exits when its stdin closes
    proc.wait(timeout=5)
    proc.stdout.close()


def pytest_generate_tests(metafunc):
    if "board_url" in metafunc.fixturenames:
        ports = metafunc.config.getoption("port") or ["sim://", "fil"]
        metafunc.parametrize("board_url", ports, indirect=True)


@pytest.fixture
def board_url(request):
    if request.param == "fil":
        return _fil_clean(request.getfixturevalue("fil_port"))
    return request.param


def _fil_clean(port: str) -> str:
    """The shared firmware-in-the-loop board as a fresh test should find it: no fault latched
    by an earlier test (a test that wants a latched fault makes its own), idle."""
    from inchworm_lab.board.driver import Board
    with Board.open(port) as b:
        b.stop()
        b.clear_faults(acknowledge_reset=True)
    return port


#: the longest tests (each minutes on a 2-core machine), started first so that with
#: `pytest -n N` they overlap the rest instead of running alone at the end
LONGEST = ("test_the_stated_uncertainties_cover_the_errors", "test_simulate_ends_in_a_result",
           "test_bench_runs_and_reports_errors_beside_times", "test_a_side_not_actuated",
           "test_the_twin_moves_further")


def pytest_collection_modifyitems(config, items):
    """Slow-marked and the LONGEST tests first (a stable sort: the rest keep their order)."""
    def first(item) -> int:
        return 0 if (item.get_closest_marker("slow") is not None
                     or item.name.startswith(LONGEST)) else 1
    items.sort(key=first)
