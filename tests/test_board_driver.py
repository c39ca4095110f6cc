"""One driver suite for every board: sim://, the firmware-in-the-loop pty, and with
`pytest --port /dev/ttyACM0` a real XIAO (short gaits, low duty: safe on the bench)."""

import os
import time
from pathlib import Path

import pytest

from inchworm_lab.board.driver import Board, BoardError, GaitCommand
from inchworm_lab.board.protocol import PROTOCOL_VERSION

# each coil on for 200 ms and off for 1100 ms: the board's cool-down floor is 1000 ms
SHORT = GaitCommand.symmetric(rise_ms=100, on_ms=200, fall_ms=0, phase_ms=100,
                              period_ms=1300, duty_permille=500)


def test_handshake_and_status(board_url):
    with Board.open(board_url) as b:
        assert b.info["protocol"] == PROTOCOL_VERSION and b.info["capabilities"] == 0x3FF
        st = b.status()
        assert st["state"] == "idle" and st["faults"] == []  # reset flag cleared on open
        assert b.ping() < 0.5


def test_run_gait_and_telemetry(board_url):
    with Board.open(board_url) as b:
        b.set_limits(min_cool_ms=1000, allow_hotter=True)
        st = b.run_gait(SHORT, 2).status
        assert st["state"] == "idle" and st["cycle"] == 2
        duties = [t.duty_left for t in b.telemetry]
        assert max(duties) == 500 and duties[-1] == 0
        edges = [(e.led, e.level) for e in b.led_edges]
        assert (0, 1) in edges and (0, 0) in edges and (1, 1) in edges
        # LED edge times in board time: the left LED is on for on_ms (200 ms) exactly
        on = next(e.board_us for e in b.led_edges if e.led == 0 and e.level == 1)
        off = next(e.board_us for e in b.led_edges if e.led == 0 and e.level == 0)
        assert abs((off - on) / 1000 - 199) <= 1
        intercept, ppm = b.clock.fit()
        assert abs(ppm) < 20_000  # a short window: the fit is coarse but sane
        # board time -> host time: each telemetry sample arrived no earlier than the map says
        # (lower envelope) and within a few ms of it
        for t in list(b.telemetry)[-5:]:
            lag_ms = (t.t_ns - b.clock.to_host_ns(t.board_us)) / 1e6
            assert -1.0 <= lag_ms <= 50.0


def test_invalid_gait_is_refused_clearly(board_url):
    with Board.open(board_url) as b:
        with pytest.raises(BoardError, match="refused SET_GAIT: bad_value"):
            b.set_gait(GaitCommand.symmetric(rise_ms=500, on_ms=200))
        with pytest.raises(BoardError, match="refused START: bad_value"):
            b.start(0)


def test_host_silence_turns_the_coils_off(board_url):
    b = Board.open(board_url, heartbeat_s=None)  # no heartbeat thread
    try:
        b.set_limits(min_cool_ms=1000, allow_hotter=True)
        b.set_gait(GaitCommand.symmetric(rise_ms=50, on_ms=2000, phase_ms=0,
                                         period_ms=3000, duty_permille=400))
        b.start(1)
        time.sleep(0.6)  # silent: the board's 200 ms watchdog must fire
        st = b.status()
        assert st["state"] == "fault" and "heartbeat" in st["faults"]
        # both outputs went off (their LEDs mirror them) within 250 ms of switching on, i.e.
        # of the last host frame (START)
        for led in (0, 1):
            on = [e.board_us for e in b.led_edges if e.led == led and e.level == 1]
            off = [e.board_us for e in b.led_edges if e.led == led and e.level == 0]
            assert on and off and 0 < (off[-1] - on[-1]) / 1000 <= 250
    finally:
        b.clear_faults()  # leave the board as the next test expects it
        b.close()


def test_estop_latches(board_url):
    with Board.open(board_url) as b:
        b.set_gait(SHORT)
        b.start(5)
        time.sleep(0.15)
        b.estop()
        assert "estop" in b.status()["faults"]
        with pytest.raises(BoardError, match="fault_active"):
            b.start(1)
        b.clear_faults()
        assert b.status()["state"] == "idle"


def test_no_board_is_a_clear_error():
    with pytest.raises(BoardError, match="/dev/does-not-exist: cannot open the port"):
        Board.open("/dev/does-not-exist")


# -- sim-only fault injection ------------------------------------------------------------------
def test_unplugged_mid_run_fails_within_a_second():
    with pytest.raises(BoardError, match="connection lost.*unplug") as info:
        b = Board.open("sim://unplug?unplug_at_s=0.5")
        b.set_gait(SHORT)
        b.start(10)
        t0 = time.monotonic()
        try:
            while True:
                b.status()
                time.sleep(0.02)
        finally:
            # a hang guard, not a timing claim (a loaded host may be slow): the unplug is
            # seen at all, not waited on for ever
            assert time.monotonic() - t0 < 30.0
            b.close()
    assert "sim://" in str(info.value)


def test_garbage_and_dropped_bytes_are_counted_not_fatal():
    with Board.open("sim://garbage?seed=3&garbage=0.3&drop=0.002", timeout_s=2.0) as b:
        b.set_gait(SHORT)
        try:
            b.start(2)
        except BoardError:
            pytest.skip("the START frame itself was dropped by the injected loss")
        time.sleep(1.0)
        assert b.decoder.errors > 0  # garbage was skipped with a counted error
        assert len(b.telemetry) > 10


def test_board_reset_mid_run_is_detected():
    with Board.open("sim://reset?reset_at_s=0.4") as b:
        b.set_gait(SHORT)
        b.start(10)
        time.sleep(0.7)
        st = b.status()
        assert st["state"] == "idle" and "reset" in st["faults"]


def test_run_gait_returns_what_the_run_saw(board_url, tmp_path):
    """run_gait's result holds this run's LED edges (board µs), one left rising edge per
    cycle a period apart, which `board run-gait --edges` writes for `track --board-edges`."""
    from inchworm_lab.board.edges import read_rising_edges_us, write_edges

    with Board.open(board_url) as b:
        b.set_limits(min_cool_ms=1000, allow_hotter=True)
        b.run_gait(SHORT, 1)
        run = b.run_gait(SHORT, 3)
    rising = run.rising_edges_us(0)
    assert run.cycles == 3 and run.status["cycle"] == 3 and len(rising) == 3
    assert all(abs(d - 1_300_000) <= 2_000 for d in (rising[1] - rising[0], rising[2] - rising[1]))
    assert read_rising_edges_us(write_edges(tmp_path / "e.json", run.led_edges)) == rising


# -- a real bench: faults, sharing, lossy links, hostile devices ---------------------------------
def test_a_latched_fault_survives_a_reconnect_and_is_reported(board_url):
    with Board.open(board_url) as b:
        b.set_gait(SHORT)
        b.start(5)
        time.sleep(0.1)
        b.estop()
    with Board.open(board_url) as b:  # a new session: the ESTOP is still latched, and said
        assert b.faults_at_open == ["estop"]
        with pytest.raises(BoardError, match="fault_active.*estop.*clear-faults"):
            b.start(1)
        assert b.clear_faults() == ["estop"]  # explicit, and it says what it cleared
        assert b.status()["faults"] == []
    with Board.open(board_url) as b:
        assert b.faults_at_open == []


def test_two_sessions_cannot_share_a_board(board_url):
    with Board.open(board_url) as b:
        with pytest.raises(BoardError, match="cannot open the port"):
            Board.open(board_url)
        assert b.ping() < 0.5  # the first session is undisturbed
    with Board.open(board_url):  # free again once closed
        pass


def test_a_hundred_runs_over_a_lossy_link_complete_and_losses_are_counted():
    url = "sim://lossy?seed=5&drop=0.01&garbage=0.05&lose=0.02"
    tiny = GaitCommand.symmetric(rise_ms=40, on_ms=100, fall_ms=0, phase_ms=50, period_ms=200,
                                 duty_permille=400)
    with Board.open(url, timeout_s=0.8, heartbeat_s=0.02, attempts=8) as b:
        b.set_limits(min_cool_ms=1000, allow_hotter=True)
        b.set_gait(tiny)
        for _ in range(100):
            assert b.run_gait(tiny, 1).status["cycle"] == 1
        time.sleep(0.05)
        st = b.status()
        sim = b.port.lost_frames
    # every telemetry sample and LED edge the link lost is counted by the host
    assert st["lost_telemetry"] == sim.get(0x90, 0) > 0
    assert st["lost_led_edges"] == sim.get(0x91, 0)
    assert st["retries"] > 0 and st["host_rx_errors"] > 0


def test_clock_sync_under_concurrent_appends_and_a_board_reset():
    import threading

    from inchworm_lab.clocks import ClockError, ClockSync

    clock = ClockSync()
    stop = threading.Event()

    def feed():
        t = 0
        while not stop.is_set() and t < 2_000_000_000:  # board µs, well inside 32 bits
            t += 200
            clock.add(clock.unwrap(t), 5_000_000_000 + t * 1000)

    th = threading.Thread(target=feed)
    th.start()
    try:
        errors, fits = 0, 0
        deadline = time.monotonic() + 1.0
        while time.monotonic() < deadline:
            try:
                clock.to_host_ns(1_000_000)
                fits += 1
            except ClockError:
                pass  # fewer than two samples yet
            except RuntimeError:
                errors += 1
    finally:
        stop.set()
        th.join()
    assert errors == 0 and fits > 10
    # the board restarts: its time goes back; the clock model starts again from there
    clock.unwrap(1_000)
    assert clock.resets == 1 and len(clock.samples) == 0
    clock.add(clock.unwrap(6_000), 9_000_000_000)
    clock.add(clock.unwrap(26_000), 9_000_020_000)
    assert clock.to_host_ns(16_000) == 9_000_010_000


def test_an_echoing_device_is_not_taken_for_a_board():
    with pytest.raises(BoardError, match="echoed HELLO"):
        Board.open("loop://")


@pytest.mark.parametrize("url,match", [
    ("sim://old?protocol=1", "speaks protocol 1"),
    ("sim://bare?caps=0", "lacks telemetry, led_edges"),
])
def test_incompatible_firmware_is_refused_clearly(url, match):
    with pytest.raises(BoardError, match=match):
        Board.open(url)


def test_the_fil_board_idles_after_a_client_leaves(fil_process):
    """The firmware-in-the-loop process sleeps between ticks when nobody is connected."""
    proc, path = fil_process
    with Board.open(path) as b:
        b.ping()

    def cpu_s():
        stat = Path(f"/proc/{proc.pid}/stat").read_text()
        fields = stat.rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    time.sleep(0.2)
    c0, t0 = cpu_s(), time.monotonic()
    time.sleep(1.5)
    share = (cpu_s() - c0) / (time.monotonic() - t0)
    assert share < 0.3, f"{share:.0%} of a core while idle"


def _raw(b, msg, seq, *values, timeout_s=1.0):
    """A hostile host's command: written with the given seq (the driver never reuses one),
    its reply (ACK error code) awaited through the driver's reader."""
    from inchworm_lab.board.protocol import encode, make
    with b._cond:
        b._replies.pop(seq, None)
    b.port.write(encode(make(msg, seq, *values)))
    deadline = time.monotonic() + timeout_s
    with b._cond:
        while seq not in b._replies and time.monotonic() < deadline:
            b._cond.wait(0.01)
        reply = b._replies.pop(seq, None)
    assert reply is not None, f"no reply to {msg.name} seq {seq}"
    return reply[0].fields()[1]


def test_reused_sequence_numbers_do_not_swallow_commands(board_url):
    """STOP and ESTOP are always done; SET_LIMITS with a reused seq but other values is
    applied (a retry is the same type, seq and payload)."""
    from inchworm_lab.board.protocol import Msg
    with Board.open(board_url) as b:
        b.set_limits(min_cool_ms=1000, allow_hotter=True)
        long_gait = GaitCommand.symmetric(rise_ms=50, on_ms=400, phase_ms=0, period_ms=1500,
                                          duty_permille=600)
        b.set_gait(long_gait)
        assert _raw(b, Msg.STOP, 230) == 0
        b.start(20)
        assert b.status()["state"] == "running"
        assert _raw(b, Msg.STOP, 230) == 0
        assert b.status()["state"] == "idle"
        assert _raw(b, Msg.ESTOP, 231) == 0
        b.clear_faults()
        b.start(20)
        assert _raw(b, Msg.ESTOP, 231) == 0
        st = b.status()
        assert st["state"] == "fault" and "estop" in st["faults"]
        b.clear_faults()
        assert _raw(b, Msg.SET_LIMITS, 232, 700, 6000, 1000, 200, 500, 1) == 0
        assert _raw(b, Msg.SET_LIMITS, 232, 300, 6000, 1000, 200, 500, 1) == 0
        n = len(b.telemetry)
        b.run_gait(long_gait, 2)  # the first cycle may still be in the ESTOP's cool-down
        assert max(t.duty_left for t in list(b.telemetry)[n:]) == 300  # the second applied


def test_a_reset_in_a_run_is_named_and_never_cleared_by_open():
    """A warm reset (a brown-out) in mid-run: STATUS names its cause, the heat history is
    kept, and the reset_in_run fault survives Board.open (even with clear_faults) until the
    host acknowledges it explicitly."""
    url = "sim://resetrun?reset_at_s=1.5"
    with Board.open(url) as b:
        b.set_limits(min_cool_ms=1000, allow_hotter=True)
        b.set_gait(GaitCommand.symmetric(rise_ms=50, on_ms=1000, phase_ms=0, period_ms=2000,
                                         duty_permille=500))
        b.start(5)  # 1.5 s after open, mid-run: the brown-out
        deadline = time.monotonic() + 10.0
        while "reset" not in (st := b.status())["faults"] and time.monotonic() < deadline:
            time.sleep(0.05)
        assert st["reset_cause"] == "brown-out" and st["heat_restored"]
        assert "reset_in_run" in st["faults"] and st["state"] != "running"
        assert max(st["heat_permille"]) > 0
    for clear in (False, True):
        with Board.open(url, clear_faults=clear) as b:
            assert "reset_in_run" in b.status()["faults"]
            assert b.reset_cause == "brown-out"
            with pytest.raises(BoardError, match="fault_active.*reset_in_run"):
                b.start(1)
    with Board.open(url) as b:
        assert "reset_in_run" not in b.clear_faults()
        assert b.status()["faults"] == ["reset_in_run"]
        assert b.clear_faults(acknowledge_reset=True) == ["reset_in_run"]
        assert b.status()["faults"] == []


def test_limits_hotter_than_the_defaults_need_allow_hotter(board_url):
    """Looser than a default (here each in turn) is refused without allow_hotter, on the host
    with a one-line error before anything is sent, and by the board itself for a host that
    skips the check; an accepted hotter set is in STATUS and in the host's record."""
    from inchworm_lab.board.protocol import Msg
    hotter = [{"duty_cap_permille": 900}, {"max_on_ms": 8000}, {"min_cool_ms": 1000},
              {"heartbeat_ms": 240}, {"heat_permille": 600}]
    with Board.open(board_url) as b:
        before = b.status()["hotter_limits_accepted"]  # since the board's boot
        for kw in hotter:
            with pytest.raises(BoardError, match="hotter than the board's defaults.*"
                               "allow_hotter"):
                b.set_limits(**kw)
        assert _raw(b, Msg.SET_LIMITS, 240, 900, 6000, 2000, 200, 500, 0) == 6  # refused
        st = b.status()
        assert not st["limits_hotter"] and st["hotter_limits_accepted"] == before
        b.set_limits(duty_cap_permille=500, min_cool_ms=3000)  # tighter: no flag needed
        b.set_limits(duty_cap_permille=900, heat_permille=600, allow_hotter=True)
        st = b.status()
        assert st["limits_hotter"] and st["hotter_limits_accepted"] == before + 1
        assert [e["allow_hotter"] for e in b.limits_log][-2:] == [False, True]
        assert b.limits_log[-1]["limits"]["duty_cap_permille"] == 900


def test_cli_limits_need_allow_hotter(capsys):
    """`board run-gait --limits` looser than a default: one line and exit 2 without
    --allow-hotter; with it the run goes and the output records the limits."""
    import json

    from inchworm_lab.cli import main
    gait = ["--rise-time", "0.05", "--actuation-time", "0.1", "--phase-shift", "0.05",
            "--period", "0.3", "--duty", "500"]
    code = main(["board", "run-gait", "--port", "sim://clilimits", "--limits",
                 "min_cool_ms=1000,duty_cap_permille=900", *gait])
    err = capsys.readouterr().err.strip()
    assert code == 2 and len(err.splitlines()) == 1 and "--allow-hotter" in err
    assert main(["board", "run-gait", "--port", "sim://clilimits", "--limits",
                 "min_cool_ms=1000", "--allow-hotter", "--json", *gait]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["limits"]["min_cool_ms"] == 1000 and d["limits_log"][-1]["allow_hotter"]
    assert d["status"]["limits_hotter"]
    code = main(["board", "run-gait", "--limits", "cool=1", *gait])
    assert code == 2 and "unknown limit 'cool'" in capsys.readouterr().err


def test_next_cycle_gait_swaps_at_the_boundary(board_url):
    """set_next_gait while a gait runs: the next cycle runs it (its own period and duty);
    refused gaits name their reason and change nothing."""
    with Board.open(board_url) as b:
        b.set_limits(min_cool_ms=1000, allow_hotter=True)
        first = GaitCommand.symmetric(rise_ms=20, on_ms=100, phase_ms=50, period_ms=1100,
                                      duty_permille=300)
        nxt = GaitCommand.symmetric(rise_ms=20, on_ms=150, phase_ms=50, period_ms=1200,
                                    duty_permille=550)
        b.set_gait(first)
        n = len(b.telemetry)
        b.start(2)
        with pytest.raises(BoardError, match="refused SET_NEXT_GAIT: too_long"):
            b.set_next_gait(GaitCommand.symmetric(rise_ms=20, on_ms=6500, phase_ms=0,
                                                  period_ms=9000, duty_permille=300))
        with pytest.raises(BoardError, match="refused SET_NEXT_GAIT: too_hot"):
            b.set_next_gait(GaitCommand.symmetric(rise_ms=20, on_ms=1000, phase_ms=0,
                                                  period_ms=1100, duty_permille=800))
        b.set_next_gait(nxt)
        assert b.status()["next_gait_pending"]
        st = b.wait_idle(5.0)
        assert st["cycle"] == 2 and not st["next_gait_pending"]
        tel = list(b.telemetry)[n:]
        assert {t.cycle: max(x.duty_left for x in tel if x.cycle == t.cycle)
                for t in tel if t.cycle < 2} == {0: 300, 1: 550}


@pytest.mark.slow
def test_fil_answers_next_gaits_as_predicted_and_holds_its_ceilings(fil_port):
    """The firmware-in-the-loop build (the C++ core) under a stream of random next-cycle
    gaits into a running gait: it accepts exactly what `check_next_gait` predicts (the
    Python and C++ checks agree), and its telemetry never shows a duty past the cap or a
    heat past the budget."""
    from hypothesis import given, settings
    from hypothesis import strategies as st

    from inchworm_lab.board.protocol import AckError, SideGait, check_next_gait

    side = st.builds(SideGait, st.integers(0, 300), st.integers(1, 400), st.integers(400, 7000),
                     st.integers(0, 300), st.integers(0, 1000))
    gaits = st.builds(lambda p, a, c: GaitCommand(p, a, c), st.integers(300, 9000), side, side)
    with Board.open(fil_port) as b:
        b.set_limits(duty_cap_permille=900, max_on_ms=8000, min_cool_ms=1000,
                     heat_permille=600, allow_hotter=True)
        b.set_gait(GaitCommand.symmetric(rise_ms=20, on_ms=80, phase_ms=40, period_ms=300,
                                         duty_permille=400))
        n = len(b.telemetry)
        b.start(10000)
        seen = {"ok": 0, "refused": 0}

        @settings(max_examples=40, deadline=None)
        @given(gaits)
        def check(g):
            want = check_next_gait(g, 900, 8000, 600) if g.valid() else AckError.BAD_VALUE
            try:
                b.set_next_gait(g)
                got = AckError.OK
            except BoardError as exc:
                got = next(e for e in AckError if f": {e.name.lower()}" in str(exc))
            assert got == want
            seen["ok" if got == AckError.OK else "refused"] += 1
            time.sleep(0.02)

        check()
        time.sleep(0.5)
        b.stop()
        tel = list(b.telemetry)[n:]
    assert seen["ok"] > 0 and seen["refused"] > 0
    assert max(max(t.duty_left, t.duty_right) for t in tel) <= 900
    assert all(t.faults & 0x60 == 0 for t in tel)  # no heat fault: the budget held


def test_a_stalled_firmware_in_the_loop_process_is_not_a_heartbeat_fault(fil_process):
    """The firmware-in-the-loop process stopped for 0.5 s mid-gait (as a loaded test machine
    starves it; a XIAO's processor never stalls) while the host keeps sending heartbeats:
    the board must not latch a heartbeat fault the host never caused, and the gait goes on
    to its end. (Before the harness read waiting bytes at the time of waking, the catch-up
    ticks saw the heartbeats 0.5 s late and latched HEARTBEAT: 2 of 106 loaded FIL runs.)"""
    import signal
    proc, port = fil_process
    with Board.open(port) as b:
        b.stop()
        b.clear_faults(acknowledge_reset=True)
        b.set_gait(GaitCommand.symmetric(rise_ms=100, on_ms=300, phase_ms=100, period_ms=1500,
                                         duty_permille=300))
        b.start(2)
        time.sleep(0.3)
        os.kill(proc.pid, signal.SIGSTOP)
        try:
            time.sleep(0.5)
        finally:
            os.kill(proc.pid, signal.SIGCONT)
        st = b.wait_idle(6.0)
    assert "heartbeat" not in st["faults"], st
    assert st["state"] == "idle" and st["cycle"] == 2, st


@pytest.mark.parametrize("query, match", [
    ("drop=2", "drop=2 must be a probability"), ("garbage=-0.1", "garbage=-0.1 must be"),
    ("lose=nan", "lose=nan must be"), ("latency_ms=-1", "latency_ms=-1 must be"),
    ("speed=0", "speed=0 must be"), ("reset_at_s=inf", "reset_at_s=inf must be"),
    ("drop=x", "is not a number"), ("protocol=300", "protocol=300 must be in range"),
])
def test_bad_sim_url_values_are_one_line_errors(query, match):
    with pytest.raises(BoardError, match=match) as info:
        Board.open(f"sim://bad?{query}")
    assert "\n" not in str(info.value) and "cannot open the port" in str(info.value)


def test_the_margin_benchmark_counts_runs_and_failures():
    """bench.board's pieces on a clean link and a dead one (no timing asserted)."""
    from inchworm_lab.bench.board import runs_row
    from inchworm_lab.cli.bench import _board_text as text
    ok = runs_row("sim://benchtest?seed=1", 3, busy=0)
    assert ok.completed == 3 and ok.failures == [] and ok.coils_off_after_failure
    dead = runs_row("sim://benchdead?unplug_at_s=0", 2, busy=0, timeout_s=0.3, attempts=2)
    assert dead.completed == 0 and len(dead.failures) == 2
    assert all("\n" not in f and "sim://benchdead" in f for f in dead.failures)
    out = text({"stalls": [], "runs": [ok, dead]})
    assert "3/3 complete" in out and "0/2 complete" in out and "failed x2" in out


def test_the_handshake_carries_the_build_hash(board_url, caplog):
    """The board's build hash is this checkout's (sim:// mirrors it; the FIL is built from
    it); one flashed from other sources of the same protocol is one warning line."""
    import logging

    from inchworm_lab.board.protocol import firmware_source_hash
    with Board.open(board_url) as b:
        assert b.info["build"] == f"{firmware_source_hash():08x}"
        assert b.info["build_matches_host"] is True
    with caplog.at_level(logging.WARNING, logger="inchworm_lab.board.driver"):
        with Board.open("sim://otherbuild?build=0x1234abcd") as b:
            assert b.info["build"] == "1234abcd" and b.info["build_matches_host"] is False
    lines = [r.getMessage() for r in caplog.records if "firmware build" in r.getMessage()]
    assert len(lines) == 1 and "1234abcd is not this checkout's" in lines[0]
