"""Choosing the `count` markers of a colour frame as a set (issue 18), not as the `count`
strongest blobs.

Each candidate (the colour range's blobs; where they give no clear set, the matched filter's
peaks too) is measured alike on the colour score through a bandpass matched to its size
(`measure`): its radius (of the half-maximum region), contrast (peak over the window's median)
and hue, its roundness, and whether it stands alone: a candidate whose half-maximum region
reaches 6 radii out is part of a larger same-coloured structure (a cable, the tape, a patch
of the body) and not credible, nor is one inside a patch of its colour or elongated.

Among the credible candidates the set of `count` chosen is the one of least cost (`choose`):
for each member, its robust distance, in fixed scales (SCALES), from the set's median in
log radius, log contrast and hue, and in two soft terms of the body's geometry: its log
distance to its nearest neighbour in the set (markers are evenly spaced) and the angle its
two nearest neighbours make at it (alike along one smooth curve); plus its contrast's
shortfall, in noise sigmas, below the count-th strongest credible candidate (so that of two
like sets the stronger wins). Each distance is squared and clipped at CLIP scales, so that
one odd feature cannot outweigh the rest.

A set is *ambiguous* (`Choice.ambiguous`, then `Detection.ambiguous`) where fewer than
`count` candidates are credible, where another set costs less than AMBIGUOUS_MARGIN more, or
where the chosen set holds a member CLIP scales or more from the others in some term but the
turn angle (the best set there is holds one unlike the rest); the detector then still
returns its choice, and says so, instead of passing the strongest blobs as markers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np

from .spec import MarkerSpec, colour_score

#: a credible marker is round: the second moments' axis ratio of its half-maximum region (of
#: the bandpassed score, with each pixel's own extent) at most this: the reference markers
#: read 1.0-1.65 on the lab's frames and up to 1.9 rescaled 1.5x, a cable's pieces 3 and more
#: (colour.LEARN_MAX_ELONGATION is 1.8 on the unfiltered score)
MAX_ELONGATION = 2.2
#: ... and not inside a patch of its colour: the median over the eight sectors of a ring at
#: 2-2.5 radii of the (bandpassed) colour score over the surround, at most this share of the
#: marker's contrast (colour.LEARN_MIN_ISOLATION; the median, so that a neighbouring marker in
#: one or two sectors does not count; a structure the candidate touches or is part of is
#: caught by its half-maximum region reaching beyond 6 radii, `Candidate.touches`)
MAX_RING_SHARE = 0.5
#: the robust scale of each feature among one set of markers (log radius, log contrast, hue in
#: OpenCV units of 2 degrees, log nearest-neighbour distance, the angle at a marker between its
#: two nearest neighbours in degrees): the largest 1.4826 MAD the reference markers of the
#: lab's three real frames show, rounded (0.23, 0.35, 4.4, 0.04, 50: the 3x3 ring's corners
#: turn by 90 degrees, its sides by none), or more (test_marker_sets measures them)
SCALES = {"log_radius": 0.2, "log_contrast": 0.35, "hue": 6.0, "log_spacing": 0.25,
          "turn_deg": 50.0}
#: a member's distance from the set's median counts up to this many scales (a robust,
#: clipped quadratic: one odd feature cannot outweigh everything else)
CLIP = 3.0
#: a runner-up set within this much of the chosen set's cost (the sum of squared robust
#: distances, like a chi-square: 4 is one member two scales further out) makes the frame
#: ambiguous
AMBIGUOUS_MARGIN = 4.0
#: at most this many candidates (the strongest) enter the search, per marker wanted
POOL_PER_MARKER = 4


@dataclass(frozen=True)
class Candidate:
    x: float
    y: float
    radius_px: float
    contrast: float        # the colour score's peak over its surround (8-bit levels)
    hue: float             # OpenCV hue (0-179) of the region's mean colour
    elongation: float
    ring_share: float      # the median ring sector's score over the contrast
    touches: bool          # its half-maximum region reaches its window's edge

    @property
    def credible(self) -> bool:
        return (not self.touches and self.elongation <= MAX_ELONGATION
                and self.ring_share <= MAX_RING_SHARE and self.contrast > 0)

    def why_not(self) -> str:
        if self.touches:
            return "part of a larger structure of the colour (or cut by the frame's edge)"
        if self.ring_share > MAX_RING_SHARE:
            return (f"not isolated (the colour {self.ring_share:.2f} of its contrast on a "
                    f"ring at 2-2.5 radii > {MAX_RING_SHARE})")
        if self.elongation > MAX_ELONGATION:
            return f"not round (axis ratio {self.elongation:.2f} > {MAX_ELONGATION})"
        return "no contrast"


@dataclass(frozen=True)
class Choice:
    chosen: list[int]          # indices into the candidates, the chosen set
    cost: float
    runner_up_cost: float      # inf where no other set exists
    ambiguous: str | None


def bandpass_noise(image: np.ndarray, spec: MarkerSpec, centres: np.ndarray) -> float:
    """The robust noise sigma of the colour score through detect_small's bandpass (the median
    of its positive part, times 1.4826, as detect_small thresholds it), over the box that
    holds the candidates' centres and 32 px more each side (the frame's own noise where the
    markers are; a whole 1080p frame's two blurs would cost more than the choice)."""
    sig = max(0.5 * max(math.sqrt(spec.min_area_px / math.pi), 1.0), 0.7)
    h, w = image.shape[:2]
    c = np.asarray(centres, float).reshape(-1, 2)
    if len(c):
        x0, y0 = (max(int(v) - 32, 0) for v in c.min(axis=0))
        x1, y1 = (int(v) + 33 for v in c.max(axis=0))
        image = image[y0:min(y1, h), x0:min(x1, w)]
    score = colour_score(image, spec)
    bp = cv2.GaussianBlur(score, (0, 0), sig) - cv2.GaussianBlur(score, (0, 0), 4 * sig + 2)
    vals = bp[bp > 0]
    return float(np.median(vals) * 1.4826) if vals.size else 0.0


def measure(image: np.ndarray, spec: MarkerSpec, centres: np.ndarray,
            radii: np.ndarray) -> list[Candidate]:
    """Each candidate (a centre and a first radius) measured on the colour score (of the BGR
    `image`, read only around the candidates): the region connected to its peak at half the
    peak's height over the window's median, in a window of 6 first radii (at least 8 px)
    each side."""
    h, w = image.shape[:2]
    out = []
    for (x, y), r0 in zip(np.asarray(centres, float), np.asarray(radii, float), strict=True):
        half = int(max(8, math.ceil(6 * max(r0, 1.0))))
        ix, iy = int(round(x)), int(round(y))
        x0, y0 = max(ix - half, 0), max(iy - half, 0)
        x1, y1 = min(ix + half + 1, w), min(iy + half + 1, h)
        # the score through the bandpass of detect_small, matched to this candidate's size
        # (a white-hot core that the score misses is filled, a glow around it removed)
        sig = max(0.5 * r0, 0.7)
        pad = int(math.ceil(3 * (4 * sig + 2)))
        bx0, by0 = max(x0 - pad, 0), max(y0 - pad, 0)
        big = colour_score(image[by0:min(y1 + pad, h), bx0:min(x1 + pad, w)], spec)
        bp = cv2.GaussianBlur(big, (0, 0), sig) - cv2.GaussianBlur(big, (0, 0), 4 * sig + 2)
        win = bp[y0 - by0:y1 - by0, x0 - bx0:x1 - bx0]
        px, py = ix - x0, iy - y0
        # the peak: the window's maximum within a radius of the centre
        pr = max(1, int(math.ceil(r0)))
        sub = win[max(py - pr, 0):py + pr + 1, max(px - pr, 0):px + pr + 1]
        if sub.size == 0:  # a centre off the image: not a candidate to choose
            out.append(Candidate(x, y, r0, 0.0, 0.0, math.inf, 1.0, True))
            continue
        k = int(np.argmax(sub))
        qy, qx = divmod(k, sub.shape[1])
        qy += max(py - pr, 0)
        qx += max(px - pr, 0)
        peak = float(win[qy, qx])
        bg = max(float(np.median(win)), 0.0)
        contrast = peak - bg
        if contrast <= 0:
            out.append(Candidate(x, y, r0, 0.0, 0.0, math.inf, 1.0, True))
            continue
        region = (win >= bg + 0.5 * contrast).astype(np.uint8)
        _, labels = cv2.connectedComponents(region, connectivity=8)
        own = labels == labels[qy, qx]
        ys, xs = np.nonzero(own)
        touches = bool(ys.min() == 0 or xs.min() == 0 or ys.max() == win.shape[0] - 1
                       or xs.max() == win.shape[1] - 1)
        area = float(len(ys))
        r = math.sqrt(area / math.pi)
        wts = win[ys, xs] - bg
        mx, my = float((wts * xs).sum() / wts.sum()), float((wts * ys).sum() / wts.sum())
        if len(ys) >= 3:
            cov = np.cov(np.stack([xs - mx, ys - my]), aweights=wts, bias=True)
            lo, hi = np.linalg.eigvalsh(cov)
            # a pixel's own extent (1/12 each way) keeps a 1-2 px region from reading as a line
            elong = math.sqrt((hi + 1 / 12) / (max(lo, 0.0) + 1 / 12))
        else:
            elong = 1.0
        yy, xx = np.mgrid[0:win.shape[0], 0:win.shape[1]]
        d = np.hypot(xx - mx, yy - my)
        rr = max(r, 1.0)
        ring = (d >= 2 * rr) & (d <= 2.5 * rr + 1)
        ang = np.arctan2(yy - my, xx - mx)[ring]
        vals = win[ring] - bg
        sectors = np.floor((ang + math.pi) / (2 * math.pi) * 8).astype(int) % 8
        n_s = np.bincount(sectors, minlength=8)
        sums = np.bincount(sectors, weights=vals, minlength=8)
        worst = float(np.median(sums[n_s > 0] / n_s[n_s > 0])) if n_s.any() else 0.0
        colour = image[y0:y1, x0:x1][own].reshape(-1, 3).mean(axis=0)
        hue = float(cv2.cvtColor(np.clip(colour, 0, 255).astype(np.uint8)[None, None],
                                 cv2.COLOR_BGR2HSV)[0, 0, 0])
        out.append(Candidate(x, y, r, contrast, hue, elong, max(worst, 0.0) / contrast,
                             touches))
    return out


def _features(cands: list[Candidate]) -> np.ndarray:
    """(M, 3): log radius, log contrast, hue (unwrapped about the candidates' circular mean
    on OpenCV's 0-180 circle, so red's hues either side of 0 are near)."""
    hue = np.array([c.hue for c in cands], float)
    ang = hue * (2 * np.pi / 180)
    mean = math.atan2(np.sin(ang).mean(), np.cos(ang).mean()) * 180 / (2 * np.pi)
    hue = (hue - mean + 90) % 180 - 90
    return np.column_stack([np.log([max(c.radius_px, 0.5) for c in cands]),
                            np.log([max(c.contrast, 1e-3) for c in cands]), hue])


_SC = np.array([SCALES["log_radius"], SCALES["log_contrast"], SCALES["hue"]])


def _member_costs(f: np.ndarray, short: np.ndarray, centre: np.ndarray) -> np.ndarray:
    """Each candidate's cost against a set centre: clipped squared robust distances of its
    features, plus its (clipped, squared) shortfall below the count-th strongest credible
    contrast in noise sigmas."""
    z = np.minimum(((f - centre) / _SC) ** 2, CLIP ** 2).sum(axis=1)
    return z + np.minimum(short, CLIP) ** 2


_TERMS = ("log radius", "log contrast", "hue", "contrast shortfall", "log spacing",
          "turn angle")


def _set_z(f: np.ndarray, short: np.ndarray, xy: np.ndarray, members: np.ndarray
           ) -> np.ndarray:
    """(S, N, 6) robust distances of each member of each of the S sets `members` (S, N), in
    scales, from its set's median (_TERMS): its features, its contrast shortfall, and its
    geometry within the set: the log distance to its nearest neighbour and the angle its two
    nearest neighbours make at it (markers along a smooth curve, evenly spaced, have like
    spacings and like angles: about 180 degrees along an open body, 135 around a ring of 8;
    the ends of an open body pay the same in every set that holds them)."""
    members = np.atleast_2d(members)
    s_, n = members.shape
    fm = f[members]                                           # (S, N, 3)
    z = np.zeros((s_, n, 6))
    z[..., :3] = (fm - np.median(fm, axis=1, keepdims=True)) / _SC
    z[..., 3] = short[members]
    if n >= 3:
        p = xy[members]                                       # (S, N, 2)
        d = np.linalg.norm(p[:, :, None] - p[:, None], axis=3) + np.diag(np.full(n, np.inf))
        near = np.argsort(d, axis=2)[..., :2]                 # (S, N, 2)
        nn = np.log(np.maximum(np.take_along_axis(d, near[..., :1], axis=2)[..., 0], 1e-3))
        z[..., 4] = (nn - np.median(nn, axis=1, keepdims=True)) / SCALES["log_spacing"]
        a = np.take_along_axis(p, near[..., :1].repeat(2, axis=2), axis=1) - p
        b = np.take_along_axis(p, near[..., 1:].repeat(2, axis=2), axis=1) - p
        cosang = (a * b).sum(axis=2) / np.maximum(
            np.linalg.norm(a, axis=2) * np.linalg.norm(b, axis=2), 1e-9)
        ang = np.degrees(np.arccos(np.clip(cosang, -1.0, 1.0)))
        z[..., 5] = (ang - np.median(ang, axis=1, keepdims=True)) / SCALES["turn_deg"]
    return z


def _set_costs(f: np.ndarray, short: np.ndarray, xy: np.ndarray, members: np.ndarray
               ) -> np.ndarray:
    """(S,) the cost of each set: its members' clipped squared robust distances, summed."""
    return np.minimum(_set_z(f, short, xy, members) ** 2, CLIP ** 2).sum(axis=(1, 2))


def _set_cost(f: np.ndarray, short: np.ndarray, xy: np.ndarray, members: np.ndarray) -> float:
    return float(_set_costs(f, short, xy, np.asarray(members)[None])[0])


def choose(cands: list[Candidate], count: int, noise: float) -> Choice:
    """The set of `count` credible candidates of least cost (module docstring): searched from
    every credible candidate as a seed and from the count strongest, each by alternating the
    set's median and its `count` cheapest members until the set stays, then by single swaps.
    `noise` is the robust noise sigma of the bandpassed colour score (levels): a member's
    shortfall below the count-th strongest credible contrast counts in those sigmas."""
    cred = [i for i, c in enumerate(cands) if c.credible]
    if len(cred) < count:
        return Choice(cred, math.inf, math.inf,
                      f"ambiguous marker set: {len(cred)} credible candidates for {count} "
                      "markers")
    cred.sort(key=lambda i: -cands[i].contrast)
    # one blob seen twice (two peaks of one marker, a peak and its blob) is one candidate:
    # the stronger, where the two discs overlap
    kept: list[int] = []
    for i in cred:
        a = cands[i]
        if all(math.hypot(a.x - cands[j].x, a.y - cands[j].y)
               > a.radius_px + cands[j].radius_px for j in kept):
            kept.append(i)
    cred = kept[:POOL_PER_MARKER * count]
    if len(cred) < count:
        return Choice(cred, math.inf, math.inf,
                      f"ambiguous marker set: {len(cred)} credible candidates for {count} "
                      "markers")
    sub = [cands[i] for i in cred]
    f = _features(sub)
    xy = np.array([(c.x, c.y) for c in sub], float)
    contrast = np.array([c.contrast for c in sub])
    short = np.maximum(np.sort(contrast)[::-1][count - 1] - contrast, 0.0) / max(noise, 1e-6)
    if len(sub) == count:
        cost = _set_cost(f, short, xy, np.arange(count))
        return Choice(cred, cost, math.inf,
                      _ambiguity(f, short, xy, np.arange(count), sub, cost, math.inf, count))
    seen: dict[tuple[int, ...], float] = {}
    seeds = [np.arange(count)] + [np.array([j]) for j in range(len(sub))]
    for seed in seeds:
        members = seed
        for _ in range(10):
            centre = np.median(f[members], axis=0)
            nxt = np.sort(np.argsort(_member_costs(f, short, centre), kind="stable")[:count])
            if len(nxt) == len(members) and np.array_equal(nxt, members):
                break
            members = nxt
        key = tuple(int(v) for v in members)
        if key not in seen:
            seen[key] = _set_cost(f, short, xy, members)
    # then single swaps from the best set while they lower its cost; the runner-up is the best
    # of every other set seen (all sets one swap from the chosen among them)
    best: tuple[int, ...] = min(seen, key=seen.__getitem__)
    while True:
        swaps = {tuple(sorted(best[:out_i] + (in_j,) + best[out_i + 1:]))
                 for out_i in range(count) for in_j in set(range(len(sub))) - set(best)}
        new_sets = sorted(swaps - seen.keys())
        if new_sets:
            costs = _set_costs(f, short, xy, np.array(new_sets))
            seen.update(zip(new_sets, map(float, costs), strict=True))
        lowest = min(seen, key=seen.__getitem__)
        if lowest == best:
            break
        best = lowest
    cost = seen[best]
    runner = min((v for k, v in seen.items() if k != best), default=math.inf)
    return Choice([cred[i] for i in best], cost, runner,
                  _ambiguity(f, short, xy, np.array(best), sub, cost, runner, count))


def _ambiguity(f, short, xy, best, sub, cost, runner, count) -> str | None:
    """Why the chosen set is ambiguous: a runner-up within AMBIGUOUS_MARGIN of it, or a member
    CLIP scales or more from the rest in some term (the best there is holds a candidate
    unlike the others: fewer than count markers are there to choose from)."""
    if runner - cost < AMBIGUOUS_MARGIN:
        return (f"ambiguous marker set: another set of {count} scores {runner:.1f} against "
                f"the chosen {cost:.1f} (margin {AMBIGUOUS_MARGIN:g})")
    # the turn angle is left out here: the two ends of an open body read near 0 degrees
    # where the rest read near 180, in every set that holds them
    z = np.abs(_set_z(f, short, xy, best)[0])[:, :5]
    i, t = np.unravel_index(int(np.argmax(z)), z.shape)
    if z[i, t] >= CLIP:
        c = sub[best[i]]
        return (f"ambiguous marker set: the best set of {count} holds one at ({c.x:.1f}, "
                f"{c.y:.1f}) {z[i, t]:.1f} robust scales from the others' {_TERMS[t]}")
    return None
