"""A detection drawn over its frame (`markers --overlay`)."""

from __future__ import annotations

import cv2
import numpy as np

from .spec import Detection


def draw_overlay(image: np.ndarray, det: Detection) -> np.ndarray:
    out = image.copy() if image.ndim == 3 else cv2.cvtColor(image, cv2.COLOR_GRAY2BGR)
    for i, (x, y) in enumerate(det.centres_px):
        cv2.circle(out, (int(round(x)), int(round(y))), 6, (0, 255, 0), 1, cv2.LINE_AA)
        cv2.putText(out, str(i), (int(x) + 7, int(y) - 7), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    (0, 255, 0), 1, cv2.LINE_AA)
    for r in det.rejected:
        x, y = r["centre_px"]
        cv2.drawMarker(out, (int(round(x)), int(round(y))), (0, 0, 255), cv2.MARKER_TILTED_CROSS,
                       8, 1)
    return out
