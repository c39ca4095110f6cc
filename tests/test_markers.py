"""Marker detection on the lab's real frame and on synthetic spots with exact truth."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from inchworm_lab.camera.markers import MarkerSpec, detect, detect_windows
from inchworm_lab.cli import main

FRAME = (Path(__file__).resolve().parents[2] / "shared" / "data" / "real" / "msoro-top-view"
         / "frame-1080p.jpg")


@pytest.mark.skipif(not FRAME.exists(), reason="shared/data/real not present")
def test_real_frame_eight_blue_markers(tmp_path, capsys):
    image = cv2.imread(str(FRAME))
    det = detect(image, MarkerSpec.parse("blue"))
    assert det.count == 8
    c = det.centres_px
    # all on the red central body, about 20 px apart in a 3x3 ring without the centre
    assert np.all((c[:, 0] > 985) & (c[:, 0] < 1060) & (c[:, 1] > 550) & (c[:, 1] < 625))
    d = np.linalg.norm(c[:, None] - c[None], axis=-1) + np.eye(8) * 1e9
    assert 15 < d.min() and d.min(axis=1).max() < 30
    # a spec learned from those centres finds the same markers
    learned = MarkerSpec.learn(image, c, radius_px=2.0)
    again = detect(image, learned)
    assert again.count == 8 and np.max(np.abs(again.centres_px - c)) < 1.0
    # the command: JSON per file name, overlay written
    code = main(["markers", str(FRAME), "--count", "8", "--json", "--overlay", str(tmp_path)])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and len(out["frame-1080p.jpg"]["markers_px"]) == 8
    assert Path(out["frame-1080p.jpg"]["overlay"]).exists()


def _spots(truth, shape=(240, 320), sigma_px=1.6, peak=200.0, noise=2.0, seed=0):
    """Gaussian spots at exact sub-pixel centres on a dark background, 8-bit with noise."""
    rng = np.random.default_rng(seed)
    yy, xx = np.mgrid[0:shape[0], 0:shape[1]].astype(float)
    img = np.full(shape, 20.0)
    for x, y in truth:
        img += peak * np.exp(-((xx - x) ** 2 + (yy - y) ** 2) / (2 * sigma_px ** 2))
    img += rng.normal(0, noise, shape)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("noise", [2.0, 5.0])
def test_synthetic_subpixel_accuracy(noise):
    rng = np.random.default_rng(1)
    truth = np.column_stack([np.linspace(30, 290, 7) + rng.uniform(-0.5, 0.5, 7),
                             120 + rng.uniform(-20, 20, 7)])
    det = detect(_spots(truth, noise=noise), MarkerSpec(brightness=90, count=7))
    assert det.count == 7 and not det.rejected
    err = np.linalg.norm(det.centres_px - truth, axis=1)
    assert np.sqrt(np.mean(err ** 2)) < 0.1


def test_roi_mode_reports_full_frame_coordinates():
    truth = np.array([[100.3, 80.7], [200.6, 150.2]])
    img = _spots(truth)
    det = detect(img, MarkerSpec(brightness=90), roi=(180, 130, 50, 40))
    assert det.count == 1 and np.allclose(det.centres_px[0], truth[1], atol=0.1)


@pytest.mark.parametrize("value", [0, 255])
def test_black_and_saturated_frames(value):
    img = np.full((120, 160, 3), value, np.uint8)
    det = detect(img, MarkerSpec.parse("blue"))
    assert det.count == 0
    bright = detect(img[..., 0], MarkerSpec(brightness=90))
    assert bright.count == 0 or bright.rejected  # a saturated frame is one huge blob: rejected


def test_bad_colour_spec_is_a_clear_error():
    with pytest.raises(ValueError, match="use one of"):
        MarkerSpec.parse("purple-ish")


def test_window_mode_equals_the_full_search():
    """Per-marker windows around predictions give detect's centroids, in prediction order;
    a marker whose blob is cut by its window, or absent, is reported not found."""
    rng = np.random.default_rng(4)
    truth = np.column_stack([np.linspace(30, 290, 7), 120 + rng.uniform(-20, 20, 7)])
    img = _spots(truth, noise=3.0)
    spec = MarkerSpec(brightness=90)
    full = detect(img, spec).centres_px
    pred = truth + rng.uniform(-1.5, 1.5, truth.shape)
    px, found = detect_windows(img, spec, pred[::-1], half_px=8)
    assert found.all()
    np.testing.assert_allclose(px[::-1], full, atol=1e-9)
    # the vectorised numpy path (taken for colour or blanked windows) agrees with the
    # compiled grey one
    far = ((1e4, 1e4, 1.0),)
    px2, found2 = detect_windows(img[..., None].repeat(3, axis=2), spec, pred[::-1],
                                 half_px=8, blank=far)
    assert found2.all()
    np.testing.assert_allclose(px2, px, atol=1e-9)
    # a prediction 6 px off: the spot touches its 8-px window's edge -> not found
    off = pred.copy()
    off[2, 0] += 6.0
    px, found = detect_windows(img, spec, off, half_px=8)
    assert not found[2] and np.isnan(px[2]).all() and found[[0, 1, 3, 4, 5, 6]].all()
    # a window over empty background, and one over the image border
    px, found = detect_windows(img, spec, np.array([[160.0, 20.0], [2.0, 2.0]]), half_px=8)
    assert not found.any()
    # a blanked disc (an LED) hides the marker under it
    px, found = detect_windows(img, spec, pred, half_px=8, blank=((*truth[3], 6.0),))
    assert not found[3] and found[[0, 1, 2, 4, 5, 6]].all()


def test_blanked_discs_are_not_markers():
    truth = np.array([[100.3, 80.7], [200.6, 150.2]])
    det = detect(_spots(truth), MarkerSpec(brightness=90), blank=((200.6, 150.2, 7.0),))
    assert det.count == 1 and np.allclose(det.centres_px[0], truth[0], atol=0.1)


def _exact_disc(cx, cy, r=4.0, ss=16, shape=(40, 40), fg=235.0, bg=25.0):
    """A disc rendered by exact area sampling (16x16 subsamples per pixel), 8-bit."""
    h, w = shape
    yy, xx = (np.mgrid[0:h * ss, 0:w * ss] + 0.5) / ss - 0.5
    img = np.where((xx - cx) ** 2 + (yy - cy) ** 2 <= r * r, fg, bg)
    return np.clip(np.round(img.reshape(h, ss, w, ss).mean(axis=(1, 3))), 0, 255).astype(np.uint8)


def test_background_subtracted_refinement_removes_threshold_bias():
    """The thresholded centroid of an anti-aliased disc errs by ~0.07 px with the sub-pixel
    phase; the background-subtracted refinement brings it under 0.03 px (both paths)."""
    rng = np.random.default_rng(0)
    errs, win_errs = [], []
    for _ in range(30):
        c = 20 + rng.uniform(-0.5, 0.5, 2)
        img = _exact_disc(*c)
        det = detect(img, MarkerSpec(brightness=160))
        assert det.count == 1
        errs.append(det.centres_px[0] - c)
        px, found = detect_windows(img, MarkerSpec(brightness=160), c[None] + 0.7, half_px=9)
        assert found[0]
        win_errs.append(px[0] - c)
    for e in (errs, win_errs):
        assert np.sqrt(np.mean(np.sum(np.square(e), axis=1))) < 0.03
    # without it, the plain thresholded centroid
    plain = [detect(_exact_disc(*c), MarkerSpec(brightness=160, refine=False)).centres_px[0] - c
             for c in 20 + rng.uniform(-0.5, 0.5, (30, 2))]
    assert np.sqrt(np.mean(np.sum(np.square(plain), axis=1))) > 0.04
