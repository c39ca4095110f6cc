"""Markers on still images: to tune a marker spec on a lab's own pictures."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np

from ..camera.markers import MarkerSpec, MarkerSpecError, detect, draw_overlay, propose_colour


@dataclass(frozen=True)
class StillMarkers:
    image: str
    markers_px: np.ndarray               # (N, 2), ordered left to right; (0, 2) if unreadable
    count: int
    area_px: list[int] = field(default_factory=list)
    rejected: list[dict] = field(default_factory=list)
    error: str | None = None             # unreadable image
    warning: str | None = None           # not the expected count, or an ambiguous set
    overlay: str | None = None
    #: with a count, why the chosen set of markers is ambiguous (Detection.ambiguous)
    ambiguous: str | None = None

    @property
    def ok(self) -> bool:
        return self.error is None and self.warning is None


def markers_on_stills(images: list[str | Path], spec: MarkerSpec,
                      overlay_dir: str | Path | None = None) -> list[StillMarkers]:
    """Detect markers on each image; with `overlay_dir`, write an annotated copy of each
    (IMAGE-markers.png). An unreadable image gives an entry with `error`, never an
    exception, so one bad file does not lose the others' results."""
    out_dir = None if overlay_dir is None else Path(overlay_dir)
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
    results = []
    for path in images:
        image = cv2.imread(str(path), cv2.IMREAD_COLOR)
        name = Path(path).name
        if image is None:
            results.append(StillMarkers(name, np.empty((0, 2)), 0,
                                        error="not a readable image"))
            continue
        det = detect(image, spec)
        warning = None
        if spec.count is not None and det.count != spec.count:
            warning = f"expected {spec.count} markers, found {det.count}"
        if det.ambiguous is not None:
            warning = det.ambiguous if warning is None else f"{warning}; {det.ambiguous}"
        overlay = None
        if out_dir is not None:
            overlay = str(out_dir / (Path(path).stem + "-markers.png"))
            cv2.imwrite(overlay, draw_overlay(image, det))
        results.append(StillMarkers(name, det.centres_px.round(3), det.count,
                                    [int(a) for a in det.areas_px], det.rejected, None,
                                    warning, overlay, det.ambiguous))
    return results


@dataclass(frozen=True)
class ColourLearned:
    """markers --learn: the proposed colour (use it as --color), every named colour's showing
    on the frame, and the markers the proposed colour then finds."""

    image: str
    proposed_color: str
    candidates: list[dict]
    markers: StillMarkers


def learn_marker_colour(image: str | Path, count: int, min_area_px: int = 6,
                        max_area_px: int = 5000, subpixel: str = "fit",
                        overlay_dir: str | Path | None = None) -> ColourLearned:
    """Propose the marker colour from one frame (camera.markers.propose_colour), then detect
    with it (and write the overlay) as `markers --color` would."""
    img = cv2.imread(str(image), cv2.IMREAD_COLOR)
    if img is None:
        raise MarkerSpecError(f"{image}: not a readable image")
    prop = propose_colour(img, count, min_area_px, max_area_px)
    spec = MarkerSpec.parse(prop.colour, count=count, min_area_px=min_area_px,
                            max_area_px=max_area_px, subpixel=subpixel)
    found = markers_on_stills([image], spec, overlay_dir)[0]
    cands = [{"color": c.colour, "blobs": c.blobs, "marker_like": c.marker_like,
              "contrast": round(c.contrast, 1)} for c in prop.candidates]
    return ColourLearned(Path(image).name, prop.colour, cands, found)
