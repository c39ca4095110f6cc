import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from inchworm_lab.camera.sync import frame_timing
from inchworm_lab.clocks import match_edges


def test_led_edges_map_video_to_board_time():
    rng = np.random.default_rng(0)
    board = np.arange(10) * 12.0 + 3.217          # board LED edges, s
    scale, offset = 1 + 150e-6, -3.0               # camera clock 150 ppm fast, started later
    video = (board - offset) / scale + rng.normal(0, 0.004, board.size)  # sub-frame timing
    video = np.delete(video, 4)                    # one edge missed by the camera
    board_extra = np.sort(np.append(board, 200.0))  # an edge after the video ended
    m = match_edges(video, board_extra)
    assert m.matched_edges == 9
    assert m.drift_ppm == pytest.approx(150, abs=400)  # ~4 ms jitter over 108 s
    assert m(video[0]) == pytest.approx(board[0], abs=0.01)
    assert m.residual_rms_s < 0.01


def test_mismatched_logs_are_a_clear_error():
    with pytest.raises(ValueError, match="at least 2 LED edges"):
        match_edges([1.0], [1.0, 2.0])


def test_dropped_and_duplicated_frames():
    t = np.arange(100) / 30.0
    t = np.delete(t, [10, 11, 50])                 # three frames dropped
    t = np.insert(t, 20, t[19])                    # a repeated timestamp
    frames = [np.full((4, 4), i % 256, np.uint8) for i in range(len(t))]
    frames[70] = frames[69].copy()                 # a pixel-identical frame
    ft = frame_timing(t, frames)
    assert ft.dropped == 3
    assert ft.duplicated == [20, 70]
    assert ft.interval_s == pytest.approx(1 / 30)


# -- the board clock's map from telemetry arrival stamps (clocks.ClockSync) -------------------
def _stamps(rng, n, slope_ns_per_us, offset_ns, burst_share):
    """n telemetry samples 20 ms apart: host stamps late by a loaded reader's delay (1 ms
    exponential, and a share of bursts of 5-60 ms that last several samples)."""
    b = np.arange(n, dtype=np.int64) * 20_000
    delay = rng.exponential(1e6, n)
    i = 0
    while i < n:
        if rng.random() < burst_share:
            k = int(rng.integers(2, 15))
            delay[i:i + k] += rng.uniform(5e6, 60e6) * np.linspace(1, 0.2, len(delay[i:i + k]))
            i += k
        i += 1
    return b, (offset_ns + slope_ns_per_us * b + delay).astype(np.int64)


def _least_squares_span(b, h, span_us):
    """The former map (a least-squares line moved down to the least-delayed sample)."""
    slope, _ = np.polyfit(b - b[0], h - h[0], 1)
    return slope * span_us


def test_the_clock_map_keeps_a_cycle_its_length_under_a_loaded_reader():
    """Issue 18: on the firmware-in-the-loop board under load a 3.2 s cycle came out 3.17 to
    3.22 s long, the least-squares slope tilted by the reader's delay bursts. The line under
    every stamp keeps it to well under a millisecond (both printed, per seed)."""
    from inchworm_lab.clocks import ClockSync
    worst = [0.0, 0.0]
    for seed in range(20):
        rng = np.random.default_rng(seed)
        b, h = _stamps(rng, 200, 1.0 + 40e-6, 7_000_000_000, 0.08)  # 4 s, board 40 ppm slow
        clock = ClockSync()
        for bi, hi in zip(b.tolist(), h.tolist(), strict=True):
            clock.add(clock.unwrap(bi), hi)
        true_span = 3_200_000 * (1.0 + 40e-6)
        err = abs(clock.to_host_ns(3_400_000) - clock.to_host_ns(200_000) - true_span)
        old = abs(_least_squares_span(b, h, 3_200_000) - true_span)
        worst = [max(worst[0], err), max(worst[1], old)]
        print(f"seed {seed}: span error {err / 1e6:.3f} ms (least squares {old / 1e6:.3f} ms)")
        assert err < 0.5e6, (seed, err)
    assert worst[0] < worst[1] / 4, worst


@given(st.lists(st.floats(0.0, 5e7), min_size=3, max_size=80),
       st.floats(-500e-6, 500e-6), st.integers(0, 10**12))
def test_the_clock_map_lies_under_every_stamp_and_is_exact_without_delay(delays, drift, t0):
    """The map never puts a sample before the board sent it (no host stamp earlier than
    mapped), and where the window's first and last samples came without delay it is the true
    line (whatever the delays between)."""
    from inchworm_lab.clocks import lower_line
    n = len(delays)
    b = np.arange(n, dtype=float) * 20_000.0
    d = np.array(delays)
    d[0] = d[-1] = 0.0
    slope_true = 1000.0 * (1.0 + drift)
    h = t0 + slope_true * b + d
    slope, intercept = lower_line(b - b[0], h - h[0])
    line = h[0] + intercept + slope * (b - b[0])
    assert np.all(h - line >= -1e-3 * max(1.0, float(np.abs(h - h[0]).max()) * 1e-12))
    assert slope == pytest.approx(slope_true, rel=1e-9)
    assert line[-1] == pytest.approx(h[-1], abs=1.0)
