"""Marker detection on stills and frames, split the way trackpy splits it:

* spec.py: what a marker looks like (`MarkerSpec`: colour HSV ranges or a brightness
  threshold, sizes, the sub-pixel mode) and the pixel-level reading the detectors share;
* locate.py: finding the blobs (`detect`: a compiled strided scan for grey frames, external
  contours for colour, a matched filter for small coloured markers; `detect_windows`: the
  model-predicted windows of a tracked frame), every rejected blob reported with the reason;
* choose.py: with a count, on colour frames, the count markers chosen as a set (consistent
  size, contrast and hue, isolated, evenly spaced along the body) and an ambiguous set said
  so (`Detection.ambiguous`), rather than the count strongest blobs;
* refine.py: each centre measured by `MarkerSpec.subpixel` (intensity-weighted centroid,
  re-centring, or a least-squares disc fit at the noise limit; a blurred disc with blur);
* colour.py: proposing the colour from one frame (`markers --learn`);
* draw.py: the overlay.

Pixel convention: OpenCV's (x right, y down, the centre of the top-left pixel at (0, 0)).
"""

from .colour import ColourCandidate, ColourProposal, propose_colour
from .draw import draw_overlay
from .locate import choose_set, detect, detect_small, detect_windows, scan_stride
from .spec import (
    PRESETS,
    SUBPIXEL,
    Detection,
    MarkerSpec,
    MarkerSpecError,
    areas_for_radius,
    candidate_mask,
    colour_score,
)

__all__ = [
    "PRESETS", "SUBPIXEL", "ColourCandidate", "ColourProposal", "Detection", "MarkerSpec",
    "MarkerSpecError", "areas_for_radius", "candidate_mask", "choose_set", "colour_score",
    "detect",
    "detect_small", "detect_windows", "draw_overlay", "propose_colour", "scan_stride",
]
