"""Camera calibration from checkerboard views (OpenCV), with a quality gate and the pixel-to-mm
mapping of the locomotion plane.

Intrinsics do not depend on the square size; the plane mapping does, and comes from one view of
a board lying in the locomotion plane (`plane_view`): a homography from undistorted pixels to
mm in that plane. Without it the metric scale is reported as unknown, never guessed.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import tomli_w

from ..errors import InchwormError
from ..progress import SILENT, Progress

MAX_RMS_PX = 0.5        # quality gate: overall reprojection RMS
MAX_VIEW_RMS_PX = 1.0   # a view above this (or 3x the median) is rejected as an outlier
MIN_VIEWS = 5


class CalibrationError(InchwormError, ValueError):
    """Calibration impossible with the given views; says why."""


@dataclass
class CameraCalibration:
    image_size: tuple[int, int]            # (width, height) px
    camera_matrix: np.ndarray              # 3x3
    dist_coeffs: np.ndarray                # OpenCV order k1 k2 p1 p2 k3
    rms_px: float
    per_view_rms_px: dict[str, float]
    views_used: list[str]
    views_rejected: dict[str, str]         # file -> reason
    board: tuple[int, int]
    square_mm: float
    plane_homography: np.ndarray | None = None  # undistorted px -> mm in the locomotion plane
    plane_view: str | None = None
    notes: list[str] = field(default_factory=list)

    @property
    def passed(self) -> bool:
        return (self.rms_px <= MAX_RMS_PX and len(self.views_used) >= MIN_VIEWS
                and max(self.per_view_rms_px.values()) <= MAX_VIEW_RMS_PX)

    def as_dict(self) -> dict:
        return {
            "passed": self.passed, "rms_px": self.rms_px,
            "camera_matrix": self.camera_matrix.tolist(),
            "dist_coeffs": self.dist_coeffs.ravel().tolist(),
            "image_size": list(self.image_size), "board": list(self.board),
            "square_mm": self.square_mm, "views_used": self.views_used,
            "views_rejected": self.views_rejected, "per_view_rms_px": self.per_view_rms_px,
            "plane_homography": None if self.plane_homography is None
            else self.plane_homography.tolist(),
            "plane_view": self.plane_view,
            "mm_per_px_at_centre": self.mm_per_px(),
            "notes": self.notes,
        }

    def mm_per_px(self) -> float | None:
        """Scale of the locomotion plane at the image centre (None when unknown)."""
        if self.plane_homography is None:
            return None
        c = np.array([[self.image_size[0] / 2, self.image_size[1] / 2]])
        pts = np.array([c[0], c[0] + [1.0, 0.0]])
        mm = cv2.perspectiveTransform(pts[None], self.plane_homography)[0]
        return float(np.linalg.norm(mm[1] - mm[0]))

    def pixels_to_plane_mm(self, px: np.ndarray) -> np.ndarray:
        """Distorted image pixels (N, 2) -> mm in the locomotion plane."""
        if self.plane_homography is None:
            raise CalibrationError("this calibration has no locomotion-plane view: the "
                                   "metric scale is unknown (calibrate with --plane-view)")
        und = cv2.undistortPoints(np.asarray(px, np.float64).reshape(-1, 1, 2),
                                  self.camera_matrix, self.dist_coeffs, P=self.camera_matrix)
        return cv2.perspectiveTransform(und, self.plane_homography).reshape(-1, 2)

    def plane_mm_to_pixels(self, mm: np.ndarray) -> np.ndarray:
        """mm in the locomotion plane (N, 2) -> distorted image pixels (the inverse of
        pixels_to_plane_mm)."""
        if self.plane_homography is None:
            raise CalibrationError("this calibration has no locomotion-plane view")
        h_inv = np.linalg.inv(self.plane_homography)
        pts = np.asarray(mm, np.float64).reshape(-1, 1, 2)
        und = cv2.perspectiveTransform(pts, h_inv).reshape(-1, 2)
        k, d = self.camera_matrix, self.dist_coeffs.ravel()
        norm = (und - k[:2, 2]) / [k[0, 0], k[1, 1]]
        obj = np.column_stack([norm, np.ones(len(norm))])
        px, _ = cv2.projectPoints(obj, np.zeros(3), np.zeros(3), k, d)
        return px.reshape(-1, 2)

    def camera_in_plane(self) -> tuple[np.ndarray, np.ndarray] | None:
        """The camera's pose in the locomotion plane's frame (x, y in the plane, z = x cross
        y), from the plane mapping and the intrinsics (the homography's decomposition):
        (R, c) with R (3, 3) the camera's optical axes (x right, y down, z forward) as columns
        in plane coordinates and c (3,) its centre, mm; None without a plane mapping. A plane
        point p maps to the camera's frame as R.T @ (p - c), which the camera matrix and the
        distortion then project to the pixels `plane_mm_to_pixels` gives."""
        if self.plane_homography is None:
            return None
        b = np.linalg.inv(self.camera_matrix) @ np.linalg.inv(self.plane_homography)
        scale = 2.0 / (np.linalg.norm(b[:, 0]) + np.linalg.norm(b[:, 1]))
        if b[2, 2] * scale < 0:  # the plane lies in front of the camera (z > 0)
            scale = -scale
        r1, r2, t = b[:, 0] * scale, b[:, 1] * scale, b[:, 2] * scale
        u, _, vt = np.linalg.svd(np.column_stack([r1, r2, np.cross(r1, r2)]))
        rot = u @ vt  # the nearest rotation: plane -> camera
        if np.linalg.det(rot) < 0:
            rot = u @ np.diag([1.0, 1.0, -1.0]) @ vt
        return rot.T, -rot.T @ t

    # -- TOML -----------------------------------------------------------------------------
    def to_toml(self, path: str | Path) -> None:
        d = self.as_dict()
        table = {key: d[key] for key in ("passed", "rms_px", "image_size", "board", "square_mm",
                                         "camera_matrix", "dist_coeffs", "views_used",
                                         "plane_view", "plane_homography")
                 if d[key] is not None}
        table["views_rejected"] = dict(self.views_rejected)
        table["per_view_rms_px"] = dict(self.per_view_rms_px)
        text = tomli_w.dumps({"camera": table})
        Path(path).write_text("# Camera calibration written by inchworm-lab calibrate-camera\n"
                              + text, encoding="utf-8")

    @classmethod
    def from_toml(cls, path: str | Path) -> CameraCalibration:
        import tomllib
        try:
            c = tomllib.loads(Path(path).read_text(encoding="utf-8"))["camera"]
        except FileNotFoundError:
            raise CalibrationError(f"camera calibration not found: {path}") from None
        except (OSError, UnicodeDecodeError) as exc:
            raise CalibrationError(f"{path}: cannot read the camera calibration: {exc}") from None
        except (KeyError, TypeError, tomllib.TOMLDecodeError) as exc:
            raise CalibrationError(f"{path} is not a camera calibration: {exc}") from None
        return cls.from_dict(c, str(path))

    @classmethod
    def from_dict(cls, c: dict, where: str = "<dict>") -> CameraCalibration:
        """From `as_dict()`'s form (a TOML table, or a session file's metadata)."""
        try:
            h = c.get("plane_homography")
            return cls(tuple(c["image_size"]), np.array(c["camera_matrix"], float),
                       np.array(c["dist_coeffs"], float), float(c["rms_px"]),
                       dict(c.get("per_view_rms_px", {})), list(c["views_used"]),
                       dict(c.get("views_rejected", {})), tuple(c["board"]),
                       float(c["square_mm"]), None if h is None else np.array(h, float),
                       c.get("plane_view"))
        except (KeyError, ValueError, TypeError, AttributeError) as exc:
            raise CalibrationError(f"{where} is not a camera calibration: {exc}") from None


def find_board(gray: np.ndarray, board: tuple[int, int]) -> np.ndarray | None:
    """Sub-pixel inner corners (N, 2) of a checkerboard, or None when not found."""
    ok, corners = cv2.findChessboardCornersSB(gray, board, flags=cv2.CALIB_CB_ACCURACY)
    return corners.reshape(-1, 2).astype(np.float32) if ok else None


def board_points(board: tuple[int, int], square_mm: float) -> np.ndarray:
    cols, rows = board
    obj = np.zeros((cols * rows, 3), np.float32)
    obj[:, :2] = np.mgrid[0:cols, 0:rows].T.reshape(-1, 2) * square_mm
    return obj


def calibrate(images: list[str | Path], board: tuple[int, int], square_mm: float,
              plane_view: str | Path | None = None, progress: Progress = SILENT
              ) -> CameraCalibration:
    """Detect the board in every image, reject unreadable, board-less and outlier views, and
    calibrate; see CameraCalibration.passed for the quality gate."""
    if square_mm <= 0:
        raise CalibrationError("--square-mm must be > 0")
    obj = board_points(board, square_mm)
    found: dict[str, np.ndarray] = {}
    rejected: dict[str, str] = {}
    size = None
    task = progress.task("checkerboard views", len(images), "views")
    for path in images:
        name = str(path)
        gray = cv2.imread(name, cv2.IMREAD_GRAYSCALE)
        task.advance()
        if gray is None:
            rejected[name] = "not a readable image"
            continue
        if size is None:
            size = gray.shape[::-1]
        elif gray.shape[::-1] != size:
            rejected[name] = f"size {gray.shape[::-1]} differs from {size}"
            continue
        corners = find_board(gray, board)
        if corners is None:
            rejected[name] = f"no {board[0]}x{board[1]} checkerboard found"
            continue
        found[name] = corners
    task.close()
    if size is None:
        raise CalibrationError("no readable image among the views: "
                               + "; ".join(f"{Path(k).name}: {v}" for k, v in rejected.items()))
    while True:
        if len(found) < MIN_VIEWS:
            raise CalibrationError(
                f"only {len(found)} usable views (need {MIN_VIEWS}); rejected: "
                + "; ".join(f"{Path(k).name}: {v}" for k, v in rejected.items()))
        names = list(found)
        rms, k, d, rvecs, tvecs = cv2.calibrateCamera(
            [obj] * len(names), [found[n] for n in names], size, None, None)
        per_view = {}
        for n, r, t in zip(names, rvecs, tvecs, strict=True):
            proj, _ = cv2.projectPoints(obj, r, t, k, d)
            per_view[n] = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - found[n]) ** 2,
                                                       axis=1))))
        med = float(np.median(list(per_view.values())))
        worst = max(per_view, key=lambda name: per_view[name])
        if per_view[worst] > max(MAX_VIEW_RMS_PX, 3 * med) and len(found) > MIN_VIEWS:
            rejected[worst] = (f"outlier: reprojection RMS {per_view[worst]:.3f} px against "
                               f"median {med:.3f} px")
            del found[worst]
            continue
        break
    cal = CameraCalibration(tuple(size), k, d, float(rms), per_view, names, rejected, board,
                            square_mm)
    if plane_view is not None:
        gray = cv2.imread(str(plane_view), cv2.IMREAD_GRAYSCALE)
        corners = None if gray is None else find_board(gray, board)
        if corners is None:
            raise CalibrationError(f"{plane_view}: no checkerboard found for the plane view")
        und = cv2.undistortPoints(corners.reshape(-1, 1, 2).astype(np.float64), k, d, P=k)
        h, _ = cv2.findHomography(und.reshape(-1, 2), obj[:, :2].astype(np.float64))
        cal.plane_homography, cal.plane_view = h, str(plane_view)
    else:
        cal.notes.append("no --plane-view: the pixel-to-mm scale of the locomotion plane is "
                         "unknown")
    return cal
