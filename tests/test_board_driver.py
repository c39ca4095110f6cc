"""One driver suite for every board: sim://, the firmware-in-the-loop pty, and with
`pytest --port /dev/ttyACM0` a real XIAO (short gaits, low duty: safe on the bench)."""

import time

import pytest

from inchworm_lab.board.driver import Board, BoardError, GaitCommand

SHORT = GaitCommand(rise_ms=100, on_ms=200, fall_ms=0, phase_ms=100, period_ms=400,
                    duty_permille=500)


def test_handshake_and_status(board_url):
    with Board.open(board_url) as b:
        assert b.info["protocol"] == 1 and b.info["capabilities"] & 1
        st = b.status()
        assert st["state"] == "idle" and st["faults"] == []  # reset flag cleared on open
        assert b.ping() < 0.5


def test_run_gait_and_telemetry(board_url):
    with Board.open(board_url) as b:
        b.set_limits(min_cool_ms=100)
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
            b.set_gait(GaitCommand(rise_ms=500, on_ms=200))
        with pytest.raises(BoardError, match="refused START: bad_value"):
            b.start(0)


def test_host_silence_turns_the_coils_off(board_url):
    b = Board.open(board_url, heartbeat_s=None)  # no heartbeat thread
    try:
        b.set_limits(min_cool_ms=100)
        b.set_gait(GaitCommand(rise_ms=50, on_ms=2000, phase_ms=0, period_ms=3000,
                               duty_permille=400))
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
        b = Board.open("sim://?unplug_at_s=0.5")
        b.set_gait(SHORT)
        b.start(10)
        t0 = time.monotonic()
        try:
            while True:
                b.status()
                time.sleep(0.02)
        finally:
            assert time.monotonic() - t0 < 1.5
            b.close()
    assert "sim://" in str(info.value)


def test_garbage_and_dropped_bytes_are_counted_not_fatal():
    with Board.open("sim://?seed=3&garbage=0.3&drop=0.002", timeout_s=2.0) as b:
        b.set_gait(SHORT)
        try:
            b.start(2)
        except BoardError:
            pytest.skip("the START frame itself was dropped by the injected loss")
        time.sleep(1.0)
        assert b.decoder.errors > 0  # garbage was skipped with a counted error
        assert len(b.telemetry) > 10


def test_board_reset_mid_run_is_detected():
    with Board.open("sim://?reset_at_s=0.4") as b:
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
        b.set_limits(min_cool_ms=100)
        b.run_gait(SHORT, 1)
        run = b.run_gait(SHORT, 3)
    rising = run.rising_edges_us(0)
    assert run.cycles == 3 and run.status["cycle"] == 3 and len(rising) == 3
    assert all(abs(d - 400_000) <= 2_000 for d in (rising[1] - rising[0], rising[2] - rising[1]))
    assert read_rising_edges_us(write_edges(tmp_path / "e.json", run.led_edges)) == rising
