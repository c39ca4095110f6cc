"""Every command, fed bad values for every option: a one-line error (exit 2) or a correct
result, never a traceback; JSON output strict (no NaN or Infinity)."""

import argparse
import contextlib
import json
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader

from inchworm_lab.cli import build_parser, main

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real"
VIEW = REAL / "checkerboard-640x480"
SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "sample-simulated.mcap"


def _strict(text: str):
    def refuse(name):
        raise ValueError(f"not JSON: {name}")
    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    root = tmp_path_factory.mktemp("inputs")
    scene = root / "scene"
    # a tiny scene: 5 frames of a 4 s gait at 1 fps
    assert main(["synth", str(scene), "--cycles", "1", "--fps", "1", "--period", "4",
                 "--actuation-time", "1", "--rise-time", "0.5", "--phase-shift", "1",
                 "--quiet", "--json"]) == 0
    a_file = root / "a-file.txt"
    a_file.write_text("not an image, not TOML = [")
    views = sorted(VIEW.glob("*.png"))[:1] or [a_file]
    base = {
        "shape": ["shape", "--a-left", "0.3", "--a-right", "0.2", "--json"],
        "simulate": ["simulate", "--cycles", "1", "--solver", "quasi-static", "--json",
                     "--quiet"],
        "board": ["board", "status", "--json"],
        "calibrate-camera": ["calibrate-camera", str(views[0]), "--square-mm", "25",
                             "--output", str(root / "camera.toml"), "--json", "--quiet"],
        "markers": ["markers", str(a_file), "--json"],
        "synth": ["synth", str(root / "synth"), "--cycles", "1", "--fps", "0.5", "--json",
                  "--quiet"],
        # 5 frames are too few to find the ground from the data: the scene's mapping is right
        "track": ["track", str(scene), "--fps", "1", "--height-axis", "up", "--json",
                  "--quiet"],
        "bench": ["bench", "model", "--quick", "--json", "--quiet"],
        "run": ["run", "--cycles", "1", "--period", "3.2", "--rise-time", "0.5",
                "--actuation-time", "1", "--phase-shift", "0.5", "--camera",
                "scene://?fps=4&coil=lag",
                "--out", str(root / "run.mcap"), "--overwrite", "--json", "--quiet"],
        "replay": ["replay", str(SAMPLE), "--json", "--quiet"],
        "session": ["session", "check", str(SAMPLE), "--json"],
        # the contact fit at its cheapest (its defaults are test_identify's test_cli_identify)
        "identify": ["identify", str(SAMPLE), "--out", str(root / "identified.toml"),
                     "--overwrite", "--starts", "1", "--contact-starts", "1",
                     "--profile-points", "0", "--friction-law", "viscous", "--json",
                     "--quiet"],
        "doctor": ["doctor", "--seconds", "0.5", "--no-blink", "--json", "--quiet"],
        "prepare": ["prepare", "--json", "--quiet"],
    }
    return {"root": root, "a_file": a_file, "base": base}


BAD = ["-1", "0", "-0.5", "nan", "inf", "-inf", "1e308", "99999999999", "abc", "", "0x0",
       "1,2", "{dir}/missing/dir/file.png", "{file}/inside-a-file.png", "{dir}", "{file}"]


def _options(command: str):
    sub = next(a for a in build_parser()._actions if isinstance(a, argparse._SubParsersAction))
    parser = sub.choices[command]
    return [a for a in parser._actions
            if not isinstance(a, (argparse._HelpAction, argparse._StoreTrueAction))]


def _argv(base, action, value):
    """The base invocation with `value` for `action` (a positional replaced, an option
    appended)."""
    if action.option_strings:
        return [*base, action.option_strings[-1], value]
    positional = [a.dest for a in _options(base[0]) if not a.option_strings]
    i = positional.index(action.dest)
    words = list(base[1:])  # the base lists the positionals first, in order
    words[i] = value
    return [base[0], *words]


def _check(capsys, argv):
    code = main(argv)
    out, err = capsys.readouterr()
    assert code in (0, 1, 2), (argv, code)
    if code == 2:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert lines and "error:" in lines[-1], (argv, err)
        assert len([ln for ln in lines if "error" in ln]) == 1, (argv, err)
        assert "Traceback" not in err
    elif "--json" in argv and out.strip():
        _strict(out)
    return code, out, err


@settings(max_examples=250, deadline=None, suppress_health_check=list(HealthCheck))
@given(st.data())
def test_every_option_of_every_command_survives_bad_values(work, capsys, data):
    command = data.draw(st.sampled_from(sorted(work["base"])), label="command")
    if command == "bench":  # running it is a benchmark: only the parse is exercised here
        actions = [a for a in _options(command) if not a.option_strings]
    else:
        actions = _options(command)
    action = data.draw(st.sampled_from(actions), label="option")
    value = data.draw(st.sampled_from(BAD), label="value").format(
        dir=work["root"], file=work["a_file"])
    if command == "bench" and value in ("model", "track"):
        return
    # a bad value may still be a valid relative output path ("0", "abc"): run in the
    # scratch folder so nothing lands in the checkout
    with contextlib.chdir(work["root"]):
        _check(capsys, _argv(work["base"][command], action, value))


def test_the_base_invocations_work(work, capsys):
    for command, argv in work["base"].items():
        if command == "bench":
            continue
        if command == "synth":  # a folder of its own (the property test fills the other)
            argv = [argv[0], str(work["root"] / "synth-base"), *argv[2:]]
        code, out, err = _check(capsys, argv)
        # calibrate-camera from one view and markers on a text file fail by design
        assert code == (2 if command == "calibrate-camera" else 1 if command == "markers"
                        else 0), (command, err)


@pytest.mark.parametrize("argv,needle", [
    (["simulate", "--cycles", "0"], "--cycles"),
    (["simulate", "--cycles", "-1"], "--cycles"),
    (["simulate", "--rtol", "0"], "--rtol"),
    (["simulate", "--tol", "0"], "--tol"),
    (["simulate", "--plot", "{root}/no-such-folder/x.png"], "does not exist"),
    (["calibrate-camera", "{file}", "--square-mm", "25", "--board", "0x0"], "--board"),
    (["calibrate-camera", "{file}", "--square-mm", "25", "--output", "{dir}"], "is a folder"),
    (["track", "{scene}", "--fps", "1", "--csv", "{dir}"], "is a folder"),
    (["track", "{scene}", "--fps", "-10"], "--fps"),
    (["track", "{scene}", "--fps", "1", "--board-edges", "{file}"], "not a board-edges"),
    (["track", "{scene}", "--fps", "1", "--board-edges", "/no/such.json"], "no such file"),
    (["markers", "{file}", "--overlay", "{file}"], "is a file"),
    (["synth", "{file}"], "is a file"),
    (["synth", "{root}/s2", "--fps", "1e9"], "--fps"),
    (["synth", "{root}/s2", "--fps", "-10"], "--fps"),
    (["synth", "{root}/s2", "--cycles", "-1"], "--cycles"),
    (["synth", "{scene}"], "not empty"),
    (["board", "run-gait", "--cycles", "-1"], "--cycles"),
    (["board", "run-gait", "--duty", "-5"], "--duty"),
    (["board", "run-gait", "--amplitude", "99"], "unrecognized arguments: --amplitude"),
    (["board", "info", "--robot-calibration", "{file}"], "unrecognized arguments"),
    (["markers", "{file}", "--robot-calibration", "{file}"], "unrecognized arguments"),
    (["board", "ping", "--count", "0"], "--count"),
    (["board", "info", "--timeout", "0"], "--timeout"),
    (["shape", "--a-left", "0", "--a-right", "0", "--robot-calibration", "{dir}"],
     "is a folder"),
    (["shape", "--a-left", "0", "--a-right", "0", "--robot-calibration", "{empty}"],
     "no [robot] table"),
    (["track", "{scene}", "--fps", "1", "--markers", "2"], "--markers"),
    (["run", "--camera", "scene://?fps=4", "--camera-calibration", "{file}"],
     "brings its own calibration"),
    (["run", "--cycles", "1", "--camera", "scene://?fps=4", "--markers", "3", "--out",
      "{root}/m3.mcap"], "markers are missing"),
    (["replay", "{file}"], "not a session file"),
    (["replay", "{sample}", "--retrack", "--refit"], "not allowed with"),
])
def test_the_inputs_the_architecture_issue_lists(work, capsys, argv, needle):
    empty = work["root"] / "empty.toml"
    empty.write_text("")
    # the property test may have written a valid output over it ("run --out {file}")
    work["a_file"].write_text("not an image, not TOML = [")
    names = {"file": work["a_file"], "dir": work["root"], "root": work["root"],
             "scene": work["root"] / "scene", "empty": empty, "sample": SAMPLE}
    code, _, err = _check(capsys, [a.format(**names) for a in argv])
    assert code == 2 and needle in err, err


def test_calibrate_camera_defaults_to_the_working_folder(tmp_path, monkeypatch, capsys):
    """Run outside the checkout: the calibration goes to $INCHWORM_LAB_HOME, not the cwd."""
    views = sorted(VIEW.glob("*.png"))
    if len(views) < 8:
        pytest.skip("shared/data/real not present")
    monkeypatch.setenv("INCHWORM_LAB_HOME", str(tmp_path / "home"))
    monkeypatch.chdir(tmp_path)
    code, out, _ = _check(capsys, ["calibrate-camera", *map(str, views[:8]), "--square-mm",
                                   "25", "--json", "--quiet"])
    assert code == 0
    written = Path(_strict(out)["output"])
    assert written == tmp_path / "home" / "camera.toml" and written.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["home"]


def test_a_bug_is_a_traceback_not_a_user_error(monkeypatch):
    """main() turns only InchwormError into exit 2; anything else propagates."""
    from inchworm_lab.cli import shape

    def broken(*a, **k):
        raise ValueError("a bug inside numpy")
    monkeypatch.setattr(shape, "shape_at", broken)
    with pytest.raises(ValueError, match="a bug inside numpy"):
        main(["shape", "--a-left", "0.1", "--a-right", "0.1"])


@pytest.mark.parametrize("argv,needle", [
    # issue 18: a session is not replaced by accident
    (["run", "--cycles", "1", "--out", "{sample_copy}"], "exists: give --overwrite"),
    (["track", "{scene}", "--fps", "1", "--session", "{sample_copy}"],
     "exists: give --overwrite"),
    # bad scene:// values are one line, not a traceback or a run that measures nothing
    (["run", "--camera", "scene://?seed=-5"], "seed >= 0"),
    (["run", "--camera", "scene://?fps=0.01"], "fps in [1, 240]"),
    (["run", "--camera", "scene://?fps=1", "--period", "8"], "needs at least 10"),
    # outputs that cannot be written fail before the work
    (["replay", "{sample}", "--plot", "/sys/x.png"], "cannot be written"),
    (["replay", "{sample}", "--csv", "/sys/x.csv"], "cannot be written"),
    (["run", "--rrd", "/sys/x.rrd"], "cannot be written"),
    # a file cut before its first frame replays nothing: an error, not exit 0
    (["replay", "{cut}"], "no frame to replay"),
])
def test_the_inputs_the_sessions_issue_lists(work, capsys, argv, needle):
    copy = work["root"] / "existing.mcap"
    copy.write_bytes(SAMPLE.read_bytes())
    cut = work["root"] / "cut.mcap"
    # the file cut after its first chunk (the session's start and the board's first
    # messages; the run holds its first frames back until the ground is found)
    with open(SAMPLE, "rb") as fh:
        first = min(make_reader(fh).get_summary().chunk_indexes,
                    key=lambda c: c.chunk_start_offset)
    cut.write_bytes(SAMPLE.read_bytes()[:first.chunk_start_offset + first.chunk_length])
    names = {"sample": SAMPLE, "sample_copy": copy, "cut": cut,
             "scene": work["root"] / "scene"}
    code, _, err = _check(capsys, [a.format(**names) for a in argv])
    assert code == 2 and needle in err, err
    assert copy.read_bytes() == SAMPLE.read_bytes()  # nothing lost


def test_a_viewer_without_a_display_is_refused_before_the_run(monkeypatch, capsys):
    """Issue 18: `run --view` on a machine without a display ran the whole experiment and then
    lost the table to a gRPC traceback."""
    import sys

    if not sys.platform.startswith("linux"):
        pytest.skip("the display check is Linux's DISPLAY / WAYLAND_DISPLAY")
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    for argv in (["run", "--view"], ["replay", str(SAMPLE), "--view"]):
        code, _, err = _check(capsys, argv)
        assert code == 2 and "no display" in err and "--serve" in err, err
