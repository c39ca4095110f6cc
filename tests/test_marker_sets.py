"""Issue 18: with --count N, the N colour markers are chosen as a set (markers/choose.py), not
as the N strongest blobs; tested on real frames made at test time from the lab's three
(tests/made_frames.py: cropped, rescaled, relit, re-encoded, with distractors of the markers'
own colour pasted beside the body), against the hand-made reference centres moved with them.

On main before this change (the N strongest blobs; the colour range's blobs all kept) all nine
made frames failed: each with false positives (the distractor, noise), 9 of 72 markers missed;
after it, seven of nine pass; the eighth has the right eight but says the set is ambiguous
(a runner-up inside the margin), the ninth (4 of 72 missed) says so too.
"""

import json

import cv2
import made_frames as mf
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from inchworm_lab.camera.markers import MarkerSpec, detect
from inchworm_lab.camera.track import unused_kind
from inchworm_lab.cli import main

pytestmark = pytest.mark.skipif(not mf.REAL.exists(), reason="shared/data/real not present")

#: the matched centres' bounds on the made frames: JPEG 40 at 1080p moves the fitted centres
#: of 9-px squares by up to 1.2 px against the references (the unedited frames: 0.22-0.38 px
#: RMS, max under 1 px)
RMS_PX, MAX_PX = 0.65, 1.3
#: made frames the chooser does not yet get right and clear, but says so
#: (test_a_made_frame_is_right_or_says_it_is_ambiguous): the red frame at 1.5x with a blob
#: (the right eight, but a runner-up 3.9 above them, inside the margin of 4: the glow at the
#: ring's centre) and at 0.8x with a spot (its 3-px cores, 7 px apart, merge with their
#: neighbours at half maximum and read as part of a larger structure). Left visibly
#: unfinished (strict xfail: a fix makes them fail until this list is updated)
NOT_YET = {0, 2}


def _gate(m):
    return max(2.0, 1.5 * m.radius_px)


@pytest.fixture(scope="module")
def made():
    return mf.held_out()


@pytest.mark.parametrize("i", range(9))
def test_made_frames_give_n_of_n_at_the_references(made, i, tmp_path, capsys, request):
    """Each made frame through `markers --count 8 --json` from a file in tmp_path: the eight
    reference markers found one to one within the gate, no false positive, the set not
    ambiguous, matched centres within RMS_PX RMS and MAX_PX max."""
    if i in NOT_YET:
        request.applymarker(pytest.mark.xfail(strict=True, reason="issue 18: not yet"))
    m = made[i]
    path = tmp_path / f"made-{i}.png"
    cv2.imwrite(str(path), m.image)  # lossless: the frame as made
    capsys.readouterr()
    code = main(["markers", str(path), "--color", m.color, "--count", "8", "--json"])
    out = json.loads(capsys.readouterr().out)[path.name]
    n, err, fp = mf.matched(np.array(out["markers_px"]), m.centres_px, _gate(m))
    rms = float(np.sqrt(np.mean(err ** 2))) if len(err) else float("nan")
    print(f"{m.what}: {n}/8, {fp} false positives, RMS {rms:.3f} px, ambiguous "
          f"{out.get('ambiguous')}")
    assert n == 8 and fp == 0
    assert rms < RMS_PX and err.max() < MAX_PX
    assert out["ambiguous"] is None and code == 0


@pytest.mark.parametrize("i", range(9))
def test_a_made_frame_is_right_or_says_it_is_ambiguous(made, i):
    """Never silently wrong: on every made frame the chosen eight are the reference markers
    (no false positive), or the Detection says the set is ambiguous."""
    m = made[i]
    det = detect(m.image, MarkerSpec.parse(m.color, count=8))
    n, _, fp = mf.matched(det.centres_px, m.centres_px, _gate(m))
    assert (n == 8 and fp == 0 and det.count == 8) or getattr(det, "ambiguous", None), m.what


def test_a_ninth_marker_like_spot_makes_the_set_ambiguous(tmp_path, capsys):
    """A spot like the markers (their size and colour) at the body's centre, where the 3x3 ring
    has none: eight of the nine are as good a set as any other eight, so the frame is
    ambiguous: the Detection says so, and `markers` warns and exits 1."""
    base = mf.reference("frame-1080p.jpg")
    m = mf.crop(base, 40 * base.radius_px)
    c, _ = mf.body_frame(m)
    m = mf.paste_disc(m, c, m.radius_px, what="ninth")
    det = detect(m.image, MarkerSpec.parse(m.color, count=8))
    assert det.ambiguous is not None and det.ambiguous.startswith("ambiguous marker set")
    path = tmp_path / "ninth.png"
    cv2.imwrite(str(path), m.image)
    capsys.readouterr()
    assert main(["markers", str(path), "--color", "blue", "--count", "8"]) == 1
    assert "ambiguous marker set" in capsys.readouterr().out
    # without the spot the same crop is clear
    clear = mf.crop(base, 40 * base.radius_px)
    assert detect(clear.image, MarkerSpec.parse("blue", count=8)).ambiguous is None


def test_fewer_credible_candidates_than_markers_is_ambiguous_not_the_strongest():
    """The frame cut through the leftmost markers: fewer than eight credible candidates, said
    so, and what is returned is only markers (none of the strongest non-markers made up to
    eight)."""
    base = mf.reference("frame-1080p.jpg")
    m = mf.crop(base, 40 * base.radius_px)
    x = int(m.centres_px[:, 0].min())
    img = np.ascontiguousarray(m.image[:, x + 1:])
    det = detect(img, MarkerSpec.parse("blue", count=8))
    assert det.count < 8 and "credible candidates for 8 markers" in det.ambiguous
    n, _, fp = mf.matched(det.centres_px, m.centres_px - (x + 1, 0), _gate(m))
    assert fp == 0 and n == det.count >= 5


def test_an_ambiguous_frame_is_an_unused_frame_of_its_own_kind():
    kind, value, _, _ = unused_kind("ambiguous marker set: another set of 8 scores 4.3 "
                                    "against the chosen 3.6 (margin 4)")
    assert kind == "ambiguous marker set" and value is None


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(angle=st.floats(0, 2 * np.pi), kind=st.sampled_from(["disc", "stripe"]),
       size=st.floats(1.7, 4.0), gap=st.floats(1.5, 6.0))
def test_a_distractor_anywhere_beside_the_body_does_not_fool_the_chooser(angle, kind, size, gap):
    """A distractor of the markers' colour pasted at a random place beside the 1080p body
    (a disc of 1.7-4 marker radii, or a stripe that wide, 1.5-6 radii from the nearest
    marker): the chosen eight are the reference markers, and the set is clear where the
    distractor is 2.5 radii or wider (a disc of 1.7 radii, 0.54 in log radius, 2.7 scales,
    may leave a runner-up within the margin: then it says so). The N strongest kept every
    disc."""
    base = mf.reference("frame-1080p.jpg")
    m = mf.crop(base, 30 * base.radius_px)
    r = m.radius_px
    if kind == "disc":
        m = mf.paste_disc(m, mf.beside(m, angle, gap, size), size * r)
    else:
        p = mf.beside(m, angle, gap, size / 2)
        c, _ = mf.body_frame(m)
        u = (p - c) / np.linalg.norm(p - c)
        t = np.array([-u[1], u[0]])
        m = mf.paste_stripe(m, p - 12 * r * t, p + 12 * r * t, size * r)
    det = detect(m.image, MarkerSpec.parse("blue", count=8))
    n, _, fp = mf.matched(det.centres_px, m.centres_px, _gate(m))
    assert n == 8 and fp == 0 and det.count == 8, m.what
    assert det.ambiguous is None or size < 2.5, (m.what, det.ambiguous)


def test_track_takes_an_ambiguous_frame_as_unusable_with_that_reason(tmp_path, capsys):
    """A colour scene whose first three frames hold an eighth marker-like spot (a copy of the
    last marker, one spacing beyond it along the body): seven of the eight are as good a set
    as another seven, so those frames are not fitted, for the reason "ambiguous marker set";
    the rest are tracked as usual."""
    folder = tmp_path / "red"
    assert main(["synth", str(folder), "--cycles", "1", "--fps", "4", "--quiet", "--json",
                 "--marker-color", "red"]) == 0
    truth = json.loads((folder / "truth.json").read_text())
    frames = sorted(folder.glob("frame*.png"))
    for i in range(3):
        img = cv2.imread(str(frames[i]))
        pts = np.array(truth["markers_px"][i], float)
        pts = pts[np.argsort(pts[:, 0])]
        src, step = pts[-1], pts[-1] - pts[-2]
        h = 6
        sx, sy = (int(round(v)) for v in src)
        dx, dy = (int(round(v)) for v in src + step)
        img[dy - h:dy + h + 1, dx - h:dx + h + 1] = img[sy - h:sy + h + 1, sx - h:sx + h + 1]
        cv2.imwrite(str(frames[i]), img)
    leds = [f"{x:.3f},{y:.3f},{r:.3f}" for x, y, r in truth["leds_px"]]
    capsys.readouterr()
    main(["track", str(folder), "--fps", str(truth["fps"]), "--leds", *leds, "--color", "red",
          "--json", "--quiet"])
    out = json.loads(capsys.readouterr().out)
    kinds = {u["kind"]: u["frames"] for u in out["unusable_frames"]}
    assert kinds.get("ambiguous marker set") == 3, out["unusable_frames"]
    assert out["fits_failed"] == 3


def test_doctor_warns_of_an_ambiguous_marker_set():
    """`doctor`'s marker check on a colour frame whose set is ambiguous (the ninth spot):
    a warning that says so, with the fix; the clear frame is OK."""
    from inchworm_lab.experiment.doctor import OK, WARN, _Checks, _marker_check

    base = mf.reference("frame-1080p.jpg")
    clear = mf.crop(base, 40 * base.radius_px)
    c, _ = mf.body_frame(clear)
    spot = mf.paste_disc(clear, c, clear.radius_px, what="ninth")
    spec = MarkerSpec.parse("blue", count=8)
    for m, status in ((clear, OK), (spot, WARN)):
        out = _Checks()
        _marker_check(out, m.image, spec, 8, ())
        check = out.items[-1]
        assert check.status == status, check
        assert ("ambiguous marker set" in check.summary) == (status == WARN)
        assert check.data["found"] == 8


def test_the_scales_cover_the_reference_markers_own_spread(capsys):
    """choose.SCALES against the robust spread (1.4826 MAD) the reference markers of the lab's
    three frames show in each term, measured as the chooser measures them: each scale within
    15% of the largest spread or above it (the scales are that spread, rounded up, or more),
    and every reference marker credible."""
    from inchworm_lab.camera.markers import choose

    worst = np.zeros(5)
    for name in mf.NAMES:
        m = mf.reference(name)
        cands = choose.measure(m.image, MarkerSpec.parse(m.color), m.centres_px,
                               np.full(8, m.radius_px))
        assert all(c.credible for c in cands), [c for c in cands if not c.credible]
        f = choose._features(cands)
        z = choose._set_z(f, np.zeros(8), m.centres_px, np.arange(8))[0]
        # back from scales to each term's own units
        units = np.array([choose.SCALES[k] for k in
                          ("log_radius", "log_contrast", "hue", "log_spacing", "turn_deg")])
        spread = 1.4826 * np.median(np.abs(z[:, [0, 1, 2, 4, 5]]), axis=0) * units
        print(name, dict(zip(("log radius", "log contrast", "hue", "log spacing", "turn"),
                             spread.round(3).tolist(), strict=True)))
        worst = np.maximum(worst, spread)
    assert np.all(units >= 0.85 * worst), (units, worst)
