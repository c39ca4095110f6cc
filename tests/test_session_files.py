"""Session files that stay whole: a damaged chunk is found by its CRC and named, a killed or
damaged file is repaired into a complete, indexed MCAP that rerun's own checker and the mcap
reader's CRC validation accept, losing only what was damaged or cut."""

import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from inchworm_lab.cli import main
from inchworm_lab.session.reader import read_session
from inchworm_lab.session.repair import repair

SAMPLE = Path(__file__).resolve().parents[1] / "recordings" / "sample-simulated.mcap"
RERUN = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")


def _chunks(path: Path):
    """(start offset, length, first and last log time) of each chunk, from the index."""
    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    return sorted((c.chunk_start_offset, c.chunk_length, c.message_start_time,
                   c.message_end_time) for c in summary.chunk_indexes)


def _valid(path: Path) -> int:
    """Every message read through the index with every CRC validated; rerun's checker too."""
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None and summary.statistics is not None
        n = sum(1 for _ in reader.iter_messages())
        assert n == summary.statistics.message_count
    proc = subprocess.run([RERUN, "mcap", "check", str(path)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return n


def _damage(tmp_path: Path, chunk: int = 5) -> Path:
    """The sample with 40 bytes overwritten in the middle of one chunk (by default one of
    frames after the chunk that declares the frames' channels: the run holds its first frames
    back until the ground is found, so telemetry fills the first chunks)."""
    bad = tmp_path / "damaged.mcap"
    data = bytearray(SAMPLE.read_bytes())
    start, length, _, _ = _chunks(SAMPLE)[chunk]
    mid = start + length // 2
    data[mid:mid + 40] = bytes(range(40))
    bad.write_bytes(bytes(data))
    return bad


def test_a_damaged_chunk_is_found_and_named(tmp_path, capsys):
    bad = _damage(tmp_path)
    whole, s = read_session(SAMPLE), read_session(bad)
    assert whole.whole and not whole.damaged
    assert s.complete and not s.whole and len(s.damaged) == 1 and "chunk 6" in s.damaged[0]
    assert 0 < len(s.frames) < len(whole.frames)  # only that chunk's frames are lost
    lost = {f.index for f in whole.frames} - {f.index for f in s.frames}
    assert lost and max(lost) - min(lost) + 1 == len(lost)  # one run of frames: the chunk's
    assert main(["replay", str(bad), "--quiet"]) == 0
    assert "DAMAGED: 1 chunk(s) failed their CRC" in capsys.readouterr().out
    assert main(["session", "check", str(bad)]) == 1
    assert main(["session", "check", str(SAMPLE)]) == 0


def test_a_damaged_file_is_repaired_into_a_whole_one(tmp_path):
    bad = _damage(tmp_path)
    out = tmp_path / "repaired.mcap"
    r = repair(bad, out)
    assert r.complete_before and len(r.damaged) == 1 and r.ended
    s = read_session(out)
    assert s.whole and s.exit_status == "ok"
    assert [f.index for f in s.frames] == [f.index for f in read_session(bad).frames]
    assert _valid(out) == r.messages


@pytest.mark.parametrize("seed", range(10))
def test_a_file_killed_at_a_random_moment_is_repaired(tmp_path, seed):
    """The writer writes the file front to back, a chunk at least every 0.5 s of wall clock: a
    kill is the file cut at a byte. The repaired file holds every frame of every chunk written
    before the cut, and the chunk the cut fell in holds under a second's work."""
    data = SAMPLE.read_bytes()
    chunks = _chunks(SAMPLE)
    end_of_data = chunks[-1][0] + chunks[-1][1]
    cut_at = int(np.random.default_rng(seed).integers(chunks[0][0] + 1, end_of_data))
    killed = tmp_path / "killed.mcap"
    killed.write_bytes(data[:cut_at])
    out = tmp_path / "repaired.mcap"
    r = repair(killed, out)
    assert not r.complete_before and not r.ended
    s = read_session(out)
    assert s.whole and s.exit_status.startswith("unknown (repaired")
    whole = read_session(SAMPLE).frames
    cut = next(c for c in chunks if c[0] + c[1] > cut_at)
    # the frames before the first message of the chunk the cut fell in are all in chunks
    # written whole (frames are written in time order; other messages' times may overlap a
    # chunk boundary by a frame interval, so the last whole chunk's end time does not bound)
    before = [f.index for f in whole if f.t_ns < cut[2]]
    assert [f.index for f in s.frames][:len(before)] == before  # nothing written is lost
    # what the cut lost, the chunk it fell in, was made (wall clock) within a second
    made = [f.publish_ns for f in whole if cut[2] <= f.t_ns <= cut[3]]
    assert made and (max(made) - min(made)) / 1e9 < 1.0
    assert _valid(out) == r.messages


def test_repair_refuses_what_it_cannot_do(tmp_path):
    from inchworm_lab.session.writer import SessionFileError

    with pytest.raises(SessionFileError, match="not over it"):
        repair(SAMPLE, SAMPLE)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"not an mcap file at all")
    with pytest.raises(SessionFileError, match="not a session file"):
        repair(junk, tmp_path / "out.mcap")
    assert not (tmp_path / "out.mcap").exists()


def test_a_session_is_not_started_on_a_full_disk(tmp_path, monkeypatch):
    from collections import namedtuple

    from inchworm_lab.session.writer import SessionFileError, SessionWriter

    usage = namedtuple("usage", "total used free")
    monkeypatch.setattr("shutil.disk_usage", lambda p: usage(10**9, 10**9 - 10**7, 10**7))
    with pytest.raises(SessionFileError, match="nearly full"):
        SessionWriter(tmp_path / "s.mcap")
    assert not (tmp_path / "s.mcap").exists()


def test_a_disk_that_fills_during_a_run_ends_it_cleanly(tmp_path, monkeypatch):
    """The writer looks at the free space at every flush: below its margin the run stops as
    on any error, coils off, and the file is finalised with what was written."""
    from collections import namedtuple

    from inchworm_lab.experiment.rig import SceneOptions, SimulatedRig
    from inchworm_lab.experiment.run import RunConfig, run_experiment
    from inchworm_lab.model.command import GaitCommand
    from inchworm_lab.model.params import RobotParams
    from inchworm_lab.session.writer import SessionWriter

    usage = namedtuple("usage", "total used free")
    path = tmp_path / "s.mcap"

    def filling(_):  # a disk that is full once the session file holds 300 kB
        written = path.stat().st_size if path.exists() else 0
        return usage(10**10, 0, 10**10 if written < 300_000 else 10**6)

    monkeypatch.setattr("shutil.disk_usage", filling)
    gait = GaitCommand.symmetric(rise_ms=500, on_ms=1000, fall_ms=0, phase_ms=500,
                                 period_ms=3200)
    robot = RobotParams()
    # the lag coils: this short gait barely warms the default thermal ones (docs/twin.md)
    rig = SimulatedRig(robot, SceneOptions.parse("scene://?fps=15&coil=lag"))
    writer = SessionWriter(path, flush_s=0.05)
    try:
        res = run_experiment(rig, robot, RunConfig(gait, 20), [writer], path)
    finally:
        rig.close()
    assert res.exit_status == "error" and "nearly full" in res.message
    assert res.coils_off_confirmed
    s = read_session(path)
    assert res.frames < 20 * 3.2 * 15 / 10  # stopped within the first cycles of twenty
    assert s.complete and 0 < len(s.frames) <= res.frames
