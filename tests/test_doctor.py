"""`doctor` on the simulated rig and on the firmware-in-the-loop board: a healthy rig passes,
and each fault a lab meets, injected through the rig's URLs, is caught by its own check with
its fix (issue 18)."""

import json
import time

import cv2
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from inchworm_lab.board.driver import Board
from inchworm_lab.board.protocol import Fault
from inchworm_lab.cli import main
from inchworm_lab.experiment.doctor import OK, SKIP, WARN, doctor
from inchworm_lab.experiment.rig import SceneOptions, SimulatedRig
from inchworm_lab.model.params import RobotParams

ORDER = ["board", "firmware", "limits", "faults", "heartbeat", "camera", "exposure",
         "camera calibration", "robot calibration", "markers", "sync LEDs"]


def _doctor(**kw):
    return doctor(RobotParams(), seconds=kw.pop("seconds", 1.0), **kw)


def _clean(port, cool=False):
    """The shared FIL board with no fault latched by an earlier test, idle; with `cool`, once
    the coils' cool-down after doctor's blink (the board's 2 s minimum) has passed, so that a
    test after this one finds them free to turn on (as the fixture waits out the cold boot)."""
    if cool:
        time.sleep(2.1)
    with Board.open(port) as b:
        b.stop()
        b.clear_faults(acknowledge_reset=True)
    return port


def _statuses(report):
    return {c.name: c.status for c in report.checks}


def test_the_simulated_rig_is_healthy():
    r = _doctor()
    assert [c.name for c in r.checks] == ORDER
    st = _statuses(r)
    # the paper's robot stands in for the lab's own: a warning, with the fix
    assert st.pop("robot calibration") == WARN
    assert set(st.values()) == {OK}, [c for c in r.checks if c.status != OK]
    assert r.ok and r.exit_code == 0
    assert r.by_name("markers").data["found"] == 7
    cam = r.by_name("camera").data
    assert cam["size"] == [640, 480] and cam["fps_measured"] == pytest.approx(30.0, rel=1e-6)
    leds = r.by_name("sync LEDs").data["leds"]
    assert all(d["contrast"] >= 40 and d["lit_with_the_other"] < 40 for d in leds), leds


def _calibration(tmp_path, size="640x480"):
    path = tmp_path / f"camera-{size}.toml"
    SceneOptions(size=size).camera().calibration().to_toml(path)
    return path


#: (what is injected, the check that must fail, words its fix must have)
FAULTS = [
    (dict(port="sim://?protocol=2"), "firmware", "flash"),
    (dict(port="sim://?caps=0x00ff"), "firmware", "flash"),
    (dict(port="sim://?fault=estop"), "faults", "clear-faults"),
    (dict(port="sim://?fault=reset_in_run"), "faults", "--acknowledge-reset"),
    (dict(camera="scene://?x_start_mm=-200"), "markers", "into view"),
    (dict(camera="scene://?leds=dark"), "sync LEDs", "wiring"),
    (dict(camera="scene://?leds=lit"), "sync LEDs", "wiring"),
    (dict(camera="scene://?size=1280x720", calibration="640x480"), "camera calibration",
     "set the camera to 640x480"),
]


@pytest.mark.parametrize("inject,check,fix", FAULTS,
                         ids=[f"{c}-{next(iter(i.values()))}" for i, c, _ in FAULTS])
def test_each_injected_fault_is_caught_with_its_fix(tmp_path, inject, check, fix):
    if "calibration" in inject:
        inject = {**inject, "calibration": _calibration(tmp_path, inject["calibration"])}
    r = _doctor(**inject)
    failed = [c for c in r.checks if c.status == "fail"]
    assert [c.name for c in failed] == [check], [(c.name, c.summary) for c in failed]
    assert fix in failed[0].fix and failed[0].summary, failed[0]
    assert r.exit_code == 1 and not r.ok
    # what could not be checked says why; nothing after a failure pretends to be ok
    for c in r.checks:
        assert c.status != SKIP or c.summary.startswith(("not checked", "found in the frame"))


def test_a_build_of_other_sources_is_a_warning_not_a_failure():
    r = _doctor(port="sim://?build=0x1234", blink=False)
    assert r.by_name("firmware").status == WARN and "flash" in r.by_name("firmware").fix
    assert r.exit_code == 0


def test_no_board_and_no_camera(capsys):
    """A board that is not there: the board fails with its fix, the checks that need it are
    skipped, a camera that was not given fails; exit status 1, not a traceback or 2."""
    assert main(["doctor", "--port", "/dev/ttyNOPE", "--quiet"]) == 1
    out = capsys.readouterr().out
    assert "fail  board" in out and "fix: plug the XIAO in" in out
    assert "fail  camera" in out and "no camera given" in out
    assert "skip  heartbeat" in out


def test_the_command_prints_json_and_its_exit_status(capsys):
    assert main(["doctor", "--json", "--quiet", "--seconds", "0.5"]) == 0
    d = json.loads(capsys.readouterr().out, parse_constant=lambda c: pytest.fail(c))
    assert d["ok"] is True and d["exit_code"] == 0 and [c["name"] for c in d["checks"]] == ORDER
    assert main(["doctor", "--json", "--quiet", "--seconds", "0.5", "--no-blink",
                 "--port", "sim://?fault=heat_left"]) == 1
    d = json.loads(capsys.readouterr().out)
    assert d["ok"] is False and {c["name"]: c["status"] for c in d["checks"]}["faults"] == "fail"
    assert main(["doctor", "--leds", "1,2,3", "--quiet"]) == 2  # one disc, and a simulated rig


@settings(max_examples=25, deadline=None)
@given(st.sets(st.sampled_from([f for f in Fault if f != Fault.RESET]), min_size=1))
def test_the_fault_option_latches_exactly_the_faults_it_names(faults):
    names = sorted(f.name.lower() for f in faults)
    with Board.open(f"sim://latched?fault={','.join(names)}") as b:
        # the power-up reset flag too, until a test's clearing below has cleared it
        assert set(names) <= set(b.status()["faults"]) <= {*names, "reset"}
        b.clear_faults(acknowledge_reset=True)


# -- the firmware-in-the-loop board, a video as the camera ------------------------------------
@pytest.fixture(scope="module")
def video(tmp_path_factory):
    """2.5 s of the simulated camera at 15 fps as a video file, its calibration and LEDs."""
    root = tmp_path_factory.mktemp("doctor")
    rig = SimulatedRig(RobotParams(), SceneOptions.parse("scene://?fps=15&coil=lag"), "sim://")
    try:
        path = root / "rig.avi"
        w = cv2.VideoWriter(str(path), cv2.VideoWriter.fourcc(*"MJPG"), 15.0, (640, 480), False)
        for i, f in enumerate(rig.camera.frames()):
            w.write(f.image)
            if i >= 37:
                break
        w.release()
        return path, rig.leds_px, root
    finally:
        rig.close()


def test_the_firmware_in_the_loop_board_and_a_video(fil_port, video, tmp_path):
    """The real rig's path: the FIL build of the C++ core on its pty and a video played as a
    camera. The board's checks pass; the board blinks its LEDs (its four edges reported) but
    a video cannot show them lit: caught; so is a calibration of another size."""
    path, leds, _ = video
    r = _doctor(port=_clean(fil_port), camera=str(path), leds_px=leds,
                calibration=_calibration(tmp_path, "1280x720"))
    st = _statuses(r)
    assert st["board"] == st["firmware"] == st["faults"] == OK, r.checks
    # the shared board may have taken hotter limits from a driver test since it booted: the
    # board says so in STATUS, and doctor passes it on as a warning
    limits = r.by_name("limits")
    assert limits.status == OK or (limits.status == WARN and "hotter" in limits.summary), limits
    assert st["heartbeat"] in (OK, WARN)  # a loaded host's round trips may come near 50 ms
    assert st["camera"] in (OK, WARN) and r.by_name("camera").data["size"] == [640, 480]
    assert st["markers"] == OK
    cal = r.by_name("camera calibration")
    assert cal.status == "fail" and "set the camera to 1280x720" in cal.fix
    led = r.by_name("sync LEDs")
    assert led.status == "fail" and "4 edges" in led.summary and "did not light" in led.summary
    assert r.exit_code == 1
    _clean(fil_port, cool=True)


def test_a_latched_fault_on_the_firmware_in_the_loop_board(fil_port, video, tmp_path):
    path, leds, _ = video
    port = _clean(fil_port)
    with Board.open(port) as b:
        b.estop()
    try:
        r = _doctor(port=port, camera=str(path), leds_px=leds,
                    calibration=_calibration(tmp_path))
    finally:
        _clean(port)
    faults = r.by_name("faults")
    assert faults.status == "fail" and "estop" in faults.summary and "clear-faults" in faults.fix
    assert r.by_name("sync LEDs").status == SKIP
    assert r.by_name("camera calibration").status == OK
