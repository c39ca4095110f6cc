import numpy as np
import pytest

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
