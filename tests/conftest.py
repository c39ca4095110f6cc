import os
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings

sys.path.insert(0, str(Path(__file__).parent))  # for mp_reference

from inchworm_lab.model.params import RobotParams  # noqa: E402
from inchworm_lab.model.shape import ShapeModel  # noqa: E402

# The suite draws the same examples on every run, so what passes here passes in CI (a random
# draw there once found what no run here had). `pytest --hypothesis-profile explore` draws
# afresh each run: search with it after changing a model or a parser, and turn what it finds
# into a fixed test (tests/test_locomotion.py's sub-resolution fall came from such a draw).
settings.register_profile("fixed", derandomize=True)
settings.register_profile("explore", derandomize=False)
settings.load_profile("fixed")


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    """Surrogates built by the tests go to a per-session cache, never the user's."""
    path = tmp_path_factory.mktemp("cache")
    old = os.environ.get("INCHWORM_LAB_CACHE")
    os.environ["INCHWORM_LAB_CACHE"] = str(path)
    yield path
    if old is None:
        os.environ.pop("INCHWORM_LAB_CACHE", None)
    else:
        os.environ["INCHWORM_LAB_CACHE"] = old


@pytest.fixture(scope="session", autouse=True)
def _nothing_lands_in_the_working_folder():
    """No command run by a test writes into the folder pytest runs in (the checkout): a bad
    value such as "abc" is still a valid relative output path, and once such files got
    committed."""
    cwd = Path.cwd()
    before = {p.name for p in cwd.iterdir()}
    yield
    # hidden folders are tool state (.pytest_cache, .hypothesis, the CI's .ci-home)
    new = sorted(n for n in {p.name for p in cwd.iterdir()} - before if not n.startswith("."))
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
    from inchworm_lab.model.surrogate import load_surrogate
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
        return request.getfixturevalue("fil_port")
    return request.param
