"""The session's Foxglove-native channels beside the image: the body and markers in 3D, the
frames they live in, the camera's calibration and the run's log lines.

    /scene               foxglove.SceneUpdate        the ground, the fitted body, the markers
    /tf                  foxglove.FrameTransforms    world -> plane -> body, plane -> camera
    /camera/calibration  foxglove.CameraCalibration  the camera's intrinsics and distortion
    /log                 foxglove.Log                warnings, faults, how the run ended

Frames (Foxglove's 3D panel works in metres: every length here is the plane's mm / 1000):

    world   the ground: origin at the left foot of the first fitted frame, x along the ground
            (the plane mapping's x, the direction displacement is measured in), z up, away
            from the ground; its z = 0 plane is the ground (the layout's grid lies in it)
    plane   the locomotion plane as the pipeline oriented it (camera/ground.py): x, y (+y
            away from the ground) in the plane, z = x cross y; world -> plane is fixed at the
            first fitted frame (the ground line through its feet)
    body    the fitted pose: origin at the left foot, x along the foot-to-foot chord, y to
            the side the body bends to (model/shape_fit.py); plane -> body per fitted frame
    camera  the camera's optical frame (x right, y down, z forward, as OpenCV's and the
            images' frame_id): plane -> camera from the plane mapping's decomposition

The fitted body is a line strip in the body frame, the markers seen are spheres in the plane
frame (measured, not fitted), the ground a thin box in the world frame. Every message is
whole on its own (all entities, all transforms of the frame), so a viewer that seeks finds
everything in the last message before the time.
"""

from __future__ import annotations

import json

import numpy as np
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.FrameTransform_pb2 import FrameTransform
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3
from google.protobuf.timestamp_pb2 import Timestamp
from scipy.spatial.transform import Rotation

from .. import events as ev

WORLD, PLANE, BODY, CAMERA = "world", "plane", "body", "camera"
M_PER_MM = 1e-3
#: drawn sizes, m: the markers' diameter, the body line's width, the ground box
MARKER_M = 0.002
BODY_LINE_M = 0.0015
GROUND_M = (0.6, 0.15, 0.001)
#: the ground box runs this far behind the first foot (the rest is ahead of it)
GROUND_BEHIND_M = 0.15


def stamp(t_ns: int) -> Timestamp:
    return Timestamp(seconds=t_ns // 1_000_000_000, nanos=t_ns % 1_000_000_000)


def _quat(q) -> Quaternion:
    x, y, z, w = (float(v) for v in q)
    return Quaternion(x=x, y=y, z=z, w=w)


def _transform(t_ns: int, parent: str, child: str, xyz_m, q) -> FrameTransform:
    x, y, z = (float(v) for v in xyz_m)
    return FrameTransform(timestamp=stamp(t_ns), parent_frame_id=parent, child_frame_id=child,
                          translation=Vector3(x=x, y=y, z=z), rotation=_quat(q))


def world_to_plane(foot_x_mm: float, foot_y_mm: float, theta_rad: float
                   ) -> tuple[np.ndarray, np.ndarray]:
    """The plane frame in the world frame, from a fitted pose on the ground: (translation m,
    quaternion xyzw). Plane point p -> world: rot(p) + translation, so that the pose's foot
    is the world's origin and its chord the world's x axis."""
    rot = Rotation.from_euler("x", 90.0, degrees=True) * Rotation.from_euler("z", -theta_rad)
    foot = np.array([foot_x_mm, foot_y_mm, 0.0]) * M_PER_MM
    return -rot.apply(foot), rot.as_quat()


def body_in_plane(foot_x_mm: float, foot_y_mm: float, theta_rad: float
                  ) -> tuple[np.ndarray, np.ndarray]:
    """The body frame in the plane frame: (translation m, quaternion xyzw)."""
    return (np.array([foot_x_mm, foot_y_mm, 0.0]) * M_PER_MM,
            Rotation.from_euler("z", theta_rad).as_quat())


def curve_in_body(e: ev.Frame) -> np.ndarray:
    """The fitted body (M, 2) in its own frame, mm: the plane curve less the pose."""
    c, s = np.cos(e.theta_rad), np.sin(e.theta_rad)
    d = np.asarray(e.curve_mm, float).reshape(-1, 2) - [e.foot_x_mm, e.foot_y_mm]
    return d @ np.array([[c, -s], [s, c]])


class SceneState:
    """What the 3D channels carry from frame to frame: the ground, fixed at the first fitted
    frame, and the camera's intrinsics from the session's metadata."""

    def __init__(self) -> None:
        self.ground: tuple[float, float, float] | None = None   # the pose it was taken from
        self.intrinsics: dict | None = None

    def start(self, metadata: dict[str, str]) -> None:
        """The camera calibration the session records (as given: its intrinsics do not
        depend on which side of the plane is up)."""
        try:
            cal = json.loads(metadata.get("camera_calibration_json", "null"))
        except ValueError:
            cal = None
        if isinstance(cal, dict) and {"camera_matrix", "dist_coeffs", "image_size"} <= cal.keys():
            self.intrinsics = cal

    def transforms(self, e: ev.Frame) -> FrameTransforms:
        t = e.t_ns
        if self.ground is None and e.fit_ok:
            self.ground = (e.foot_x_mm, e.foot_y_mm, e.theta_rad)
        out = FrameTransforms()
        if self.ground is not None:
            out.transforms.append(_transform(t, WORLD, PLANE, *world_to_plane(*self.ground)))
        if len(e.camera_in_plane) == 7:
            xyz = np.array(e.camera_in_plane[:3]) * M_PER_MM
            out.transforms.append(_transform(t, PLANE, CAMERA, xyz, e.camera_in_plane[3:]))
        if e.fit_ok:
            out.transforms.append(_transform(
                t, PLANE, BODY, *body_in_plane(e.foot_x_mm, e.foot_y_mm, e.theta_rad)))
        return out

    def scene(self, e: ev.Frame) -> SceneUpdate:
        t = stamp(e.t_ns)
        up = SceneUpdate()
        if self.ground is not None:
            gx, gy, gz = GROUND_M
            up.entities.append(SceneEntity(
                timestamp=t, frame_id=WORLD, id="ground", frame_locked=True,
                cubes=[CubePrimitive(
                    pose=Pose(position=Vector3(x=gx / 2 - GROUND_BEHIND_M, y=0.0, z=-gz / 2),
                              orientation=Quaternion(w=1.0)),
                    size=Vector3(x=gx, y=gy, z=gz), color=Color(r=0.45, g=0.4, b=0.35, a=0.6))]))
        body = SceneEntity(timestamp=t, frame_id=BODY, id="body", frame_locked=True)
        if e.fit_ok and len(e.curve_mm):
            body.lines.append(LinePrimitive(
                type=LinePrimitive.Type.LINE_STRIP, pose=Pose(orientation=Quaternion(w=1.0)),
                thickness=BODY_LINE_M, scale_invariant=False,
                points=[Point3(x=float(x) * M_PER_MM, y=float(y) * M_PER_MM, z=0.0)
                        for x, y in curve_in_body(e)],
                color=Color(r=0.2, g=0.9, b=0.3, a=1.0)))
        up.entities.append(body)
        seen = e.markers_mm[np.isfinite(e.markers_mm[:, 0])] if len(e.markers_mm) else \
            np.empty((0, 2))
        up.entities.append(SceneEntity(
            timestamp=t, frame_id=PLANE, id="markers", frame_locked=True,
            spheres=[SpherePrimitive(
                pose=Pose(position=Vector3(x=float(x) * M_PER_MM, y=float(y) * M_PER_MM, z=0.0),
                          orientation=Quaternion(w=1.0)),
                size=Vector3(x=MARKER_M, y=MARKER_M, z=MARKER_M),
                color=Color(r=1.0, g=0.8, b=0.1, a=1.0)) for x, y in seen]))
        return up

    def calibration(self, e: ev.Frame) -> CameraCalibration | None:
        """The camera's intrinsics in the images' frame (None: the session has none)."""
        cal = self.intrinsics
        if cal is None:
            return None
        k = np.asarray(cal["camera_matrix"], float).reshape(3, 3)
        d = [float(v) for v in np.asarray(cal["dist_coeffs"], float).ravel()]
        p = np.column_stack([k, np.zeros(3)])
        model = "plumb_bob" if len(d) <= 5 else "rational_polynomial"  # OpenCV's order
        return CameraCalibration(
            timestamp=stamp(e.t_ns), frame_id=CAMERA, width=int(e.width), height=int(e.height),
            distortion_model=model, D=d, K=k.ravel().tolist(), R=np.eye(3).ravel().tolist(),
            P=p.ravel().tolist())


def log_message(e: ev.LogMessage) -> Log:
    return Log(timestamp=stamp(e.t_ns), level=Log.Level.ValueType(e.level), message=e.message,
               name=e.name)
