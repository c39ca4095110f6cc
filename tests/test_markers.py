"""Marker detection on the lab's real frame and on synthetic spots with exact truth."""

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from inchworm_lab.camera.disc import paint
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


def _exact_disc(cx, cy, r=4.0, shape=(40, 40), fg=235.0, bg=25.0):
    """A disc composited with its exact pixel coverage, 8-bit."""
    img = np.full(shape, bg)
    paint(img, cx, cy, r, fg)
    return np.clip(np.round(img), 0, 255).astype(np.uint8)


@pytest.mark.parametrize("mode,lo,hi", [("centroid", 0.04, 0.12), ("refine", 0.0, 0.03),
                                        ("fit", 0.0, 0.003)])
def test_subpixel_modes_on_exact_discs(mode, lo, hi):
    """The thresholded centroid of an anti-aliased disc errs by ~0.07 px with the sub-pixel
    phase; the background-subtracted refinement brings it under 0.03 px, the disc fit to the
    8-bit quantisation's level (~0.001 px). Full frame and windows alike."""
    rng = np.random.default_rng(0)
    spec = MarkerSpec(brightness=160, subpixel=mode)
    errs, win_errs = [], []
    for _ in range(30):
        c = 20 + rng.uniform(-0.5, 0.5, 2)
        img = _exact_disc(*c)
        det = detect(img, spec)
        assert det.count == 1
        errs.append(det.centres_px[0] - c)
        px, found = detect_windows(img, spec, c[None] + 0.7, half_px=9)
        assert found[0]
        win_errs.append(px[0] - c)
    for e in (errs, win_errs):
        assert lo < np.sqrt(np.mean(np.sum(np.square(e), axis=1))) < hi


def test_disc_fit_on_colour_markers():
    """A blue disc over a grey floor: the colour intensity (S x V) is linear in the coverage,
    so the fit holds there too (the region path, not the grey fast path)."""
    rng = np.random.default_rng(1)
    errs = []
    for _ in range(10):
        c = 20 + rng.uniform(-0.5, 0.5, 2)
        img = np.full((40, 40, 3), 25.0)
        for ch, value in enumerate((255.0, 0.0, 0.0)):
            paint(img[..., ch], c[0], c[1], 4.0, value)
        bgr = np.clip(np.round(img), 0, 255).astype(np.uint8)
        det = detect(bgr, MarkerSpec.parse("blue", subpixel="fit"))
        assert det.count == 1
        errs.append(det.centres_px[0] - c)
    assert np.sqrt(np.mean(np.sum(np.square(errs), axis=1))) < 0.01


def test_unknown_subpixel_mode_is_refused():
    with pytest.raises(ValueError, match="subpixel"):
        MarkerSpec(brightness=160, subpixel="gaussian")


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_strided_scan_finds_what_the_contours_find(seed):
    """The compiled grey scan (every stride-th pixel, then flood fill) against OpenCV's
    contours on the same frame: same markers to rounding, same rejections, LEDs blanked."""
    from inchworm_lab.camera.markers.locate import _detect_contours, _detect_grey, scan_stride

    rng = np.random.default_rng(seed)
    img = np.full((240, 320), 30.0)
    truth = np.column_stack([np.linspace(30, 290, 7), 120 + rng.uniform(-20, 20, 7)])
    truth += rng.uniform(-0.5, 0.5, truth.shape)
    for x, y in truth:
        paint(img, x, y, 3.2, 220.0)
    img[20:22, 40:43] = 200.0      # too small (6 px)
    img[200:230, 20:60] = 200.0    # too large
    img[60:62, 100:140] = 200.0    # elongated
    paint(img, 250.0, 40.0, 5.0, 250.0)  # a lit LED, blanked
    frame = np.clip(np.round(img + rng.normal(0, 2, img.shape)), 0, 255).astype(np.uint8)
    spec = MarkerSpec(brightness=120, min_area_px=8, max_area_px=200, subpixel="centroid")
    assert scan_stride(spec) == 2
    leds = ((250.0, 40.0, 7.0),)
    fast = _detect_grey(frame, spec, 0, 0, leds)
    slow = _detect_contours(frame, spec, 0, 0, leds)
    assert fast.count == slow.count == 7
    assert np.allclose(fast.centres_px, slow.centres_px, atol=1e-9)
    assert np.allclose(fast.areas_px, slow.areas_px)
    assert (sorted(r["reason"].split(" (")[0] for r in fast.rejected)
            == sorted(r["reason"].split(" (")[0] for r in slow.rejected)
            == ["elongated", "too large", "too small"])
    # the public entry takes the scan for grey frames, also in a region of interest
    det = detect(frame, spec, roi=(100, 60, 200, 120), blank=leds)
    inside = (truth[:, 0] > 104) & (truth[:, 0] < 296)
    assert det.count == inside.sum()


def test_scan_survives_saturated_and_black_frames():
    spec = MarkerSpec(brightness=160, min_area_px=8, max_area_px=200)
    white = np.full((120, 160), 255, np.uint8)
    det = detect(white, spec)
    assert det.count == 0 and det.rejected[0]["reason"].startswith("too large")
    assert detect(np.zeros((120, 160), np.uint8), spec).count == 0
    # and the scratch it keeps is left clean: the next frame sees its markers
    img = np.full((120, 160), 30.0)
    paint(img, 80.3, 60.6, 3.0, 220.0)
    again = detect(np.round(img).astype(np.uint8), spec)
    assert again.count == 1


def test_stale_compiled_kernels_are_dropped_when_a_source_they_compile_in_changes(tmp_path):
    """numba keys a cached kernel on its own file: the marker kernels (locate.py, refine.py)
    compile refine's and disc.py's in, so one stamp of all those sources decides."""
    from inchworm_lab.model.kernels import cache as numba_cache

    pkg = tmp_path / "markers"
    pkg.mkdir()
    (pkg / "locate.py").write_text("x = 1\n")
    callee = tmp_path / "disc.py"
    callee.write_text("y = 1\n")
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    ours = ["locate._scan_grey-10.py311.nbi", "locate._scan_grey-10.py311.1.nbc",
            "refine._subpixel-3.py311.nbi"]
    kept = cache / "other.f-1.py311.nbi"
    for name in ours:
        (cache / name).write_text("")
    kept.write_text("")
    stamp = numba_cache.sources_stamp(pkg, callee)
    assert numba_cache.drop_stale(cache, stamp, ["locate", "refine"])  # no stamp: dropped
    assert sorted(p.name for p in cache.iterdir()) == sorted([kept.name, numba_cache.STAMP])
    (cache / ours[0]).write_text("")
    assert not numba_cache.drop_stale(cache, numba_cache.sources_stamp(pkg, callee),
                                      ["locate", "refine"])  # unchanged: kept
    assert (cache / ours[0]).exists()
    callee.write_text("y = 2\n")  # the callee in another file changed: dropped again
    assert numba_cache.drop_stale(cache, numba_cache.sources_stamp(pkg, callee),
                                  ["locate", "refine"])
    assert not (cache / ours[0]).exists() and kept.exists()
    (cache / ours[0]).write_text("")
    (pkg / "locate.py").write_text("x = 2\n")  # and so does any file of the package
    assert numba_cache.drop_stale(cache, numba_cache.sources_stamp(pkg, callee),
                                  ["locate", "refine"])


def test_the_marker_kernels_cache_is_stamped_with_their_sources():
    from pathlib import Path

    from inchworm_lab.camera import disc
    from inchworm_lab.camera.markers import locate, refine
    from inchworm_lab.model.kernels import cache as numba_cache

    locate._check_kernel_cache()
    dirs = numba_cache.cache_dirs(numba_cache.dispatchers(locate, refine))
    want = numba_cache.sources_stamp(Path(locate.__file__).parent, Path(disc.__file__))
    assert dirs and all((d / numba_cache.STAMP).read_text() == want for d in dirs)


def test_windows_without_a_prediction_find_nothing_there():
    truth = np.array([[40.2, 30.7], [90.6, 50.1]])
    img = np.full((100, 140), 25.0)
    for x, y in truth:
        paint(img, x, y, 3.5, 220.0)
    frame = np.round(img).astype(np.uint8)
    pred = truth.copy()
    pred[1] = np.nan
    for mode in ("fit", "centroid"):
        spec = MarkerSpec(brightness=120, subpixel=mode)
        px, found = detect_windows(frame, spec, pred, half_px=8)
        assert found.tolist() == [True, False] and np.isnan(px[1]).all()
        assert np.allclose(px[0], truth[0], atol=0.1)


def test_disc_fit_under_optical_blur_is_no_worse_than_the_refinement_by_much():
    """The fit models a sharp disc: under a Gaussian blur of 0.5-1 px (a real lens) it is
    biased like the refinement is (docs/model.md section 8). A guard on how much."""
    import cv2
    rng = np.random.default_rng(3)
    for blur, bound in ((0.5, 0.03), (1.0, 0.06)):
        errs = []
        for _ in range(20):
            c = 32 + rng.uniform(-0.5, 0.5, 2)
            img = np.full((64, 64), 90.0)
            paint(img, c[0], c[1], 3.0, 235.0)
            frame = np.round(cv2.GaussianBlur(img, (0, 0), blur)).astype(np.uint8)
            errs.append(detect(frame, MarkerSpec(brightness=160)).centres_px[0] - c)
        assert np.sqrt(np.mean(np.sum(np.square(errs), axis=1))) < bound


@pytest.mark.skipif(not FRAME.exists(), reason="shared/data/real not present")
@pytest.mark.parametrize("name", ["frame-640x480-red.jpg", "frame-640x480-blue.jpg",
                                  "frame-1080p.jpg"])
def test_the_lab_s_real_frames_give_eight_of_eight_against_reference_centres(capsys, name):
    """Issue 11: real webcam frames nobody here made (dark, JPEG 4:2:0, marker cores of 3-5 px
    at 640x480): `markers --count 8` with the right colour finds all eight and nothing else,
    each within a pixel of the hand-made reference centres (tests/data)."""
    ref = json.loads((Path(__file__).parent / "data" / "msoro_reference_centres.json")
                     .read_text())["frames"][name]
    capsys.readouterr()
    code = main(["markers", str(FRAME.parent / name), "--color", ref["color"],
                 "--count", "8", "--json"])
    found = np.array(json.loads(capsys.readouterr().out)[name]["markers_px"])
    truth = np.array(ref["centres_px"])
    assert code == 0 and found.shape == (8, 2)
    d = np.linalg.norm(found[:, None] - truth[None], axis=2)
    nearest = d.argmin(axis=1)
    assert sorted(nearest) == list(range(8))  # one to one: no false positive, none missed
    err = d[np.arange(8), nearest]
    rms = float(np.sqrt(np.mean(err ** 2)))
    print(f"{name}: 8/8, RMS {rms:.3f} px, max {err.max():.3f} px against the references")
    assert err.max() < 1.0 and rms < 0.45


@pytest.mark.skipif(not FRAME.exists(), reason="shared/data/real not present")
@pytest.mark.parametrize("name", ["frame-640x480-red.jpg", "frame-640x480-blue.jpg",
                                  "frame-1080p.jpg"])
def test_learn_proposes_each_real_frame_s_marker_colour(capsys, name):
    """Issue 11, `markers --learn`: on the real frames (where a yellow cable, red and yellow
    limbs and a red body also carry colour), the proposed colour is the markers', and its
    eight markers are the reference ones (strict JSON)."""
    ref = json.loads((Path(__file__).parent / "data" / "msoro_reference_centres.json")
                     .read_text())["frames"][name]
    capsys.readouterr()
    code = main(["markers", str(FRAME.parent / name), "--learn", "--count", "8", "--json"])
    out = json.loads(capsys.readouterr().out,
                     parse_constant=lambda c: pytest.fail(f"not JSON: {c}"))
    assert code == 0 and out["proposed_color"] == ref["color"], out["candidates"]
    found = np.array(out["markers"]["markers_px"])
    d = np.linalg.norm(found[:, None] - np.array(ref["centres_px"])[None], axis=2)
    assert sorted(d.argmin(axis=1)) == list(range(8)) and d.min(axis=1).max() < 1.0


@pytest.mark.parametrize("colour", ["green", "red", "blue"])
def test_learn_proposes_the_colour_of_a_rendered_scene(tmp_path, colour):
    """On a rendered colour scene (noise 2 levels, where another colour's score has noise
    peaks of up to 4.4 levels in the marker-like shape): the scene's colour, its seven
    markers at the truth."""
    from inchworm_lab.camera.markers import propose_colour
    out = tmp_path / colour
    assert main(["synth", str(out), "--cycles", "1", "--fps", "1", "--noise", "2",
                 "--marker-color", colour, "--quiet", "--json"]) == 0
    truth = json.loads((out / "truth.json").read_text())
    i = 6  # mid-gait, the body arched
    prop = propose_colour(cv2.imread(str(sorted(out.glob("frame*.png"))[i])), 7)
    assert prop.colour == colour
    t = np.array(truth["markers_px"][i])
    np.testing.assert_allclose(prop.centres_px, t[np.argsort(t[:, 0])], atol=0.1)
    assert all(c.contrast == 0 for c in prop.candidates if c.colour != colour)


@pytest.mark.skipif(not FRAME.exists(), reason="shared/data/real not present")
def test_learn_on_a_frame_without_markers_says_what_each_colour_showed(capsys):
    """A real checkerboard view (no markers): one line naming every colour's showing."""
    board = sorted((FRAME.parents[1] / "checkerboard-640x480").glob("*.png"))[0]
    capsys.readouterr()
    assert main(["markers", str(board), "--learn", "--count", "7"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no colour shows 7 round, isolated markers" in err[0]
    assert all(c in err[0] for c in ("blue:", "green:", "yellow:", "red:"))
    assert main(["markers", str(board), "--learn"]) == 2  # --count is needed
