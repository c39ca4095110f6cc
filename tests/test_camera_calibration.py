"""Camera calibration on the lab's real 640x480 checkerboard views (shared/data/real)."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from inchworm_lab.camera.calibration import (
    CalibrationError,
    CameraCalibration,
    board_points,
    calibrate,
    find_board,
)
from inchworm_lab.cli import main

REAL = Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "checkerboard-640x480"
VIEWS = sorted(REAL.glob("*.png"))
pytestmark = pytest.mark.skipif(len(VIEWS) != 20, reason="shared/data/real not present")


@pytest.fixture(scope="module")
def cal():
    return calibrate(VIEWS, (6, 9), 25.0, plane_view=VIEWS[0])


def test_real_views_all_detected_and_accurate(cal):
    assert len(cal.views_used) == 20 and not cal.views_rejected
    assert cal.rms_px <= 0.2 and cal.passed
    assert max(cal.per_view_rms_px.values()) <= 0.2
    k = cal.camera_matrix
    assert 600 < k[0, 0] < 1200 and abs(k[0, 0] - k[1, 1]) / k[0, 0] < 0.01  # square pixels
    assert abs(k[0, 2] - 320) < 40 and abs(k[1, 2] - 240) < 40


def test_plane_mapping_reproduces_the_board(cal):
    gray = cv2.imread(str(VIEWS[0]), cv2.IMREAD_GRAYSCALE)
    corners = find_board(gray, (6, 9))
    mm = cal.pixels_to_plane_mm(corners)
    np.testing.assert_allclose(mm, board_points((6, 9), 25.0)[:, :2], atol=0.5)


def test_toml_round_trip(cal, tmp_path):
    f = tmp_path / "camera.toml"
    cal.to_toml(f)
    back = CameraCalibration.from_toml(f)
    np.testing.assert_allclose(back.camera_matrix, cal.camera_matrix)
    np.testing.assert_allclose(back.dist_coeffs.ravel(), cal.dist_coeffs.ravel())
    assert back.passed and back.mm_per_px() == pytest.approx(cal.mm_per_px())


def test_bad_views_are_rejected_with_reasons(tmp_path):
    junk = tmp_path / "notes.png"
    junk.write_text("not an image")
    black = tmp_path / "black.png"
    cv2.imwrite(str(black), np.zeros((480, 640), np.uint8))
    cal = calibrate([*VIEWS[:6], junk, black], (6, 9), 25.0)
    assert cal.views_rejected[str(junk)] == "not a readable image"
    assert "no 6x9 checkerboard" in cal.views_rejected[str(black)]
    assert len(cal.views_used) == 6 and cal.plane_homography is None
    with pytest.raises(CalibrationError, match="metric scale is unknown"):
        cal.pixels_to_plane_mm(np.zeros((1, 2)))


def test_too_few_views(tmp_path):
    with pytest.raises(CalibrationError, match="only 2 usable views"):
        calibrate(VIEWS[:2], (6, 9), 25.0)


def test_cli_json(capsys, tmp_path):
    out = tmp_path / "cam.toml"
    code = main(["calibrate-camera", *map(str, VIEWS[:8]), "--board", "6x9", "--square-mm",
                 "20", "--output", str(out), "--json"])
    d = json.loads(capsys.readouterr().out)
    assert code == 0 and d["passed"] and d["rms_px"] <= 0.2
    assert np.array(d["camera_matrix"]).shape == (3, 3) and len(d["dist_coeffs"]) == 5
    assert len(d["views_used"]) == 8 and d["views_rejected"] == {}
    assert out.exists()
