"""The session's Foxglove-native channels (session/scene3d.py): every channel decodes with
Foxglove's own protobuf classes through the `mcap` reader with its CRCs checked, rerun's
checker accepts the file, the 3D scene is the frames' fitted body and markers in plane mm
(through the transforms, and through the camera's pose and intrinsics back to the pixels
the image annotations hold), the log says how the run ended, and the layout in recordings/
opens the sample session (every topic and field it names is in the file)."""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
from foxglove_schemas_protobuf.CameraCalibration_pb2 import CameraCalibration
from foxglove_schemas_protobuf.CompressedImage_pb2 import CompressedImage
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.reader import make_reader
from mcap.writer import Writer
from scipy.spatial.transform import Rotation

from inchworm_lab import events as ev
from inchworm_lab.camera.calibration import CameraCalibration as Calibration
from inchworm_lab.camera.ground import GroundOrientation, oriented
from inchworm_lab.session import scene3d
from inchworm_lab.session.reader import read_session
from inchworm_lab.session.repair import repair

ROOT = Path(__file__).resolve().parents[1]
SAMPLE = ROOT / "recordings" / "sample-simulated.mcap"
LAYOUT = ROOT / "recordings" / "foxglove-layout.json"
RERUN = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
FOXGLOVE = {"/camera/image": CompressedImage, "/camera/annotations": ImageAnnotations,
            "/scene": SceneUpdate, "/tf": FrameTransforms,
            "/camera/calibration": CameraCalibration, "/log": Log}


def _messages(path: Path) -> dict[str, list]:
    """Every message of the Foxglove channels, decoded with Foxglove's own classes, read
    through the index with every CRC validated; (log time, message) per topic."""
    out: dict[str, list] = {t: [] for t in FOXGLOVE}
    with open(path, "rb") as fh:
        reader = make_reader(fh, validate_crcs=True)
        summary = reader.get_summary()
        assert summary is not None
        for ch in summary.channels.values():
            if ch.topic in FOXGLOVE:
                assert summary.schemas[ch.schema_id].name == \
                    "foxglove." + FOXGLOVE[ch.topic].__name__
        for _, ch, m in reader.iter_messages():
            if ch.topic in FOXGLOVE:
                msg = FOXGLOVE[ch.topic]()
                msg.ParseFromString(m.data)
                out[ch.topic].append((m.log_time, msg))
    return out


@pytest.fixture(scope="module")
def sample():
    return _messages(SAMPLE), read_session(SAMPLE)


def _pose(tf) -> tuple[Rotation, np.ndarray]:
    q, t = tf.rotation, tf.translation
    return Rotation.from_quat([q.x, q.y, q.z, q.w]), np.array([t.x, t.y, t.z])


def _tree(msg: FrameTransforms) -> dict[tuple[str, str], tuple[Rotation, np.ndarray]]:
    return {(t.parent_frame_id, t.child_frame_id): _pose(t) for t in msg.transforms}


def _entity(scene: SceneUpdate, name: str):
    return next(e for e in scene.entities if e.id == name)


def _oriented_calibration(session) -> Calibration:
    cal = Calibration.from_dict(json.loads(session.metadata["session"]
                                           ["camera_calibration_json"]))
    ground = json.loads(session.metadata["session_end"]["ground_json"])
    return oriented(cal, GroundOrientation(bool(ground.get("flipped", False)), "data"))


def test_every_channel_decodes_with_foxglove_classes_and_rerun_accepts_the_file(sample):
    msgs, session = sample
    n = len(session.frames)
    assert n > 20
    for topic in ("/camera/image", "/camera/annotations", "/scene", "/tf",
                  "/camera/calibration"):
        assert len(msgs[topic]) == n, topic  # one per frame
    assert msgs["/log"], "the run's end is in the log"
    proc = subprocess.run([RERUN, "mcap", "check", str(SAMPLE)], capture_output=True,
                          text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


def test_the_scene_is_the_fitted_body_and_markers_in_plane_mm(sample):
    """The body's line (in the body frame, through plane -> body) and the markers' spheres
    (in the plane frame) are the frame's fitted body and markers in plane mm: the pixels the
    session records for them, mapped into the plane as the run oriented it; the body frame
    sits at the fitted pose."""
    msgs, session = sample
    cal = _oriented_calibration(session)
    checked = 0
    for frame, (_, tf), (_, scene) in zip(session.frames, msgs["/tf"], msgs["/scene"],
                                          strict=True):
        tree = _tree(tf)
        body = _entity(scene, "body")
        if not frame.fit_ok:
            assert not body.lines and ("plane", "body") not in tree
            continue
        rot, t = tree[("plane", "body")]
        assert body.frame_id == "body"
        assert t * 1e3 == pytest.approx([frame.foot_x_mm, frame.foot_y_mm, 0.0], abs=1e-9)
        assert rot.as_euler("xyz")[2] == pytest.approx(frame.theta_rad, abs=1e-12)
        pts = np.array([[p.x, p.y, p.z] for p in body.lines[0].points])
        in_plane = (rot.apply(pts) + t) * 1e3
        assert np.abs(in_plane[:, 2]).max() < 1e-9
        want = cal.pixels_to_plane_mm(frame.curve_px)
        assert np.abs(in_plane[:, :2] - want).max() < 1e-3  # mm (undistortion's iterations)
        markers = _entity(scene, "markers")
        assert markers.frame_id == "plane"
        seen = frame.markers_px[np.isfinite(frame.markers_px[:, 0])]
        spheres = np.array([[s.pose.position.x, s.pose.position.y] for s in markers.spheres])
        assert len(spheres) == len(seen)
        assert np.abs(spheres * 1e3 - cal.pixels_to_plane_mm(seen)).max() < 1e-3
        checked += 1
    assert checked > 0.9 * len(session.frames)


def test_the_camera_pose_and_intrinsics_project_the_scene_onto_the_annotations(sample):
    """plane -> camera and /camera/calibration put the 3D body where the image's annotation
    line is: the camera frame is the images' (x right, y down, z forward)."""
    msgs, session = sample
    frame_ids = {m.frame_id for _, m in msgs["/camera/image"]}
    assert frame_ids == {"camera"}
    for frame, (_, tf), (_, scene), (_, cal) in zip(
            session.frames, msgs["/tf"], msgs["/scene"], msgs["/camera/calibration"],
            strict=True):
        if not frame.fit_ok:
            continue
        tree = _tree(tf)
        r_body, t_body = tree[("plane", "body")]
        r_cam, t_cam = tree[("plane", "camera")]
        pts = np.array([[p.x, p.y, p.z] for p in _entity(scene, "body").lines[0].points])
        in_camera = r_cam.inv().apply(r_body.apply(pts) + t_body - t_cam)
        assert (in_camera[:, 2] > 0).all()  # in front of the camera
        assert cal.frame_id == "camera" and (cal.width, cal.height) == (frame.width,
                                                                        frame.height)
        px, _ = cv2.projectPoints(in_camera, np.zeros(3), np.zeros(3),
                                  np.array(cal.K).reshape(3, 3), np.array(cal.D))
        assert np.abs(px.reshape(-1, 2) - frame.curve_px).max() < 1e-6


def test_the_world_frame_is_the_ground_under_the_first_fitted_frame(sample):
    msgs, session = sample
    first = next(f for f in session.frames if f.fit_ok)
    trees = [_tree(m) for _, m in msgs["/tf"]]
    world = [tr[("world", "plane")] for tr in trees if ("world", "plane") in tr]
    assert len(world) == len(trees) - session.frames.index(first)  # from it on, fixed
    rot, t = world[0]
    assert all(np.allclose(r.as_quat(), rot.as_quat()) and np.allclose(x, t)
               for r, x in world)
    # its left foot is the world's origin, its chord the world's x, the body's y is up
    r_body, t_body = trees[session.frames.index(first)][("plane", "body")]
    assert rot.apply(t_body) + t == pytest.approx([0, 0, 0], abs=1e-12)
    assert (rot * r_body).apply([1.0, 0, 0]) == pytest.approx([1, 0, 0], abs=1e-12)
    assert (rot * r_body).apply([0, 1.0, 0]) == pytest.approx([0, 0, 1], abs=1e-12)
    ground = _entity(msgs["/scene"][-1][1], "ground")
    assert ground.frame_id == "world"
    top = ground.cubes[0].pose.position.z + ground.cubes[0].size.z / 2
    assert top == pytest.approx(0.0, abs=1e-12)


def test_the_log_says_how_the_run_ended(sample):
    msgs, session = sample
    logs = [m for _, m in msgs["/log"]]
    end = logs[-1]
    assert end.name == "run" and end.level == Log.Level.INFO
    assert end.message.startswith("run ended: ok") and "1 cycles" in end.message
    # read back as the run's events, in order
    lines = session.of(ev.LogMessage)
    assert [(e.level, e.name, e.message) for e in lines] == \
        [(int(m.level), m.name, m.message) for m in logs]


def _without(path: Path, out: Path, topics: set[str]) -> Path:
    """A copy of a session without some channels: a file from before they were written."""
    with open(path, "rb") as fh, open(out, "wb") as dst:
        reader = make_reader(fh)
        w = Writer(dst)
        w.start()
        summary = reader.get_summary()
        schema_ids = {sid: w.register_schema(s.name, s.encoding, s.data)
                      for sid, s in summary.schemas.items()}
        channel_ids = {cid: w.register_channel(c.topic, c.message_encoding,
                                               schema_ids[c.schema_id], dict(c.metadata))
                       for cid, c in summary.channels.items() if c.topic not in topics}
        for rec in reader.iter_metadata():
            w.add_metadata(rec.name, dict(rec.metadata))
        for _, ch, m in reader.iter_messages(log_time_order=False):
            if ch.id in channel_ids:
                w.add_message(channel_ids[ch.id], m.log_time, m.data, m.publish_time,
                              m.sequence)
        w.finish()
    return out


def test_files_without_the_foxglove_channels_read_as_before(tmp_path, capsys):
    """A session written before /scene, /tf, /camera/calibration and /log reads back to the
    same frames and cycles (and `replay` takes it)."""
    from inchworm_lab.cli import main

    old = _without(SAMPLE, tmp_path / "old.mcap",
                   {"/scene", "/tf", "/camera/calibration", "/log"})
    a, b = read_session(SAMPLE), read_session(old)
    assert b.whole and not b.of(ev.LogMessage)
    assert [(f.index, f.a_left, f.foot_x_mm) for f in a.frames] == \
        [(f.index, f.a_left, f.foot_x_mm) for f in b.frames]
    assert a.cycles == b.cycles
    assert main(["replay", str(old), "--quiet"]) == 0


def test_a_repaired_file_keeps_the_foxglove_channels(tmp_path):
    data = SAMPLE.read_bytes()
    killed = tmp_path / "killed.mcap"
    killed.write_bytes(data[: int(len(data) * 0.7)])
    out = tmp_path / "repaired.mcap"
    r = repair(killed, out)
    msgs = _messages(out)
    frames = read_session(out).frames
    assert r.frames == len(frames) > 0
    assert len(msgs["/scene"]) == len(msgs["/tf"]) == len(frames)
    proc = subprocess.run([RERUN, "mcap", "check", str(out)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr


# -- the layout -------------------------------------------------------------------------------
def _panels(node) -> list[str]:
    if isinstance(node, str):
        return [node]
    assert set(node) >= {"direction", "first", "second"}
    return _panels(node["first"]) + _panels(node["second"])


def _named_paths(config: dict) -> list[str]:
    """Every topic or message path a panel's config names."""
    out = []
    for panel, c in config.items():
        kind = panel.split("!", 1)[0]
        if kind == "Image":
            m = c["imageMode"]
            out += [m["imageTopic"], m["calibrationTopic"], *m["annotations"]]
        elif kind == "3D":
            out += list(c["topics"])
        elif kind == "Plot":
            out += [p["value"] for p in c["paths"]]
        elif kind == "RosOut":
            out.append(c["topicToRender"])
        else:
            raise AssertionError(f"a panel the test does not know: {panel}")
    return out


def test_the_layout_opens_the_sample_session():
    """recordings/foxglove-layout.json parses, its tree holds exactly its panels, and every
    topic and message field it names is in the sample session (by the channel's schema)."""
    doc = json.loads(LAYOUT.read_text())
    assert set(doc) >= {"configById", "layout"}
    panels = _panels(doc["layout"])
    assert sorted(panels) == sorted(doc["configById"])
    kinds = {p.split("!")[0] for p in panels}
    assert kinds == {"Image", "3D", "Plot", "RosOut"}
    with open(SAMPLE, "rb") as fh:
        summary = make_reader(fh).get_summary()
    schema = {c.topic: summary.schemas[c.schema_id].name for c in summary.channels.values()}
    from inchworm_lab.session.reader import DECODERS
    classes = {**DECODERS, **FOXGLOVE}
    paths = _named_paths(doc["configById"])
    assert "/fit.a_left" in paths and "/fit.foot_x_mm" in paths and "/log" in paths
    for path in paths:
        m = re.fullmatch(r"(/[\w/]+)((?:\.\w+)*)", path)
        assert m, path
        topic, fields = m.group(1), [f for f in m.group(2).split(".") if f]
        assert topic in schema, f"{path}: the session has no {topic}"
        msg = classes[topic]()
        assert schema[topic] == msg.DESCRIPTOR.full_name
        for f in fields:
            assert f in msg.DESCRIPTOR.fields_by_name, f"{path}: {topic} has no {f}"
    image = doc["configById"]["Image!inchworm-camera"]["imageMode"]
    assert schema[image["imageTopic"]] == "foxglove.CompressedImage"
    assert all(schema[t] == "foxglove.ImageAnnotations" for t in image["annotations"])
    three_d = doc["configById"]["3D!inchworm-body"]
    assert three_d["followTf"] in {"world", "plane", "body", "camera"}


# -- the geometry's parts ----------------------------------------------------------------------
@settings(deadline=None)  # a loaded machine: no per-example time limit
@given(st.floats(-0.6, 0.6), st.floats(-0.6, 0.6), st.floats(-np.pi, np.pi),
       st.floats(-80, 80), st.floats(-80, 80), st.floats(150, 600), st.floats(300, 2000),
       st.floats(-1e3, 1e3).filter(lambda s: abs(s) > 1e-3), st.booleans())
def test_the_camera_pose_is_recovered_from_the_plane_mapping(rx, ry, rz, tx, ty, tz, f,
                                                             scale, flipped):
    """A camera anywhere in front of the plane: its pose from the homography (any scale,
    either sign, the height axis flipped or not) maps plane points to the camera frame where
    the intrinsics and distortion project them to the pixels plane_mm_to_pixels gives."""
    rot = Rotation.from_euler("xyz", [rx, ry, rz])
    k = np.array([[f, 0, 320.0], [0, f * 1.01, 240.0], [0, 0, 1]])
    d = np.array([-0.03, 0.05, 0.001, -0.001, 0.0])
    r = rot.as_matrix()
    g = k @ np.column_stack([r[:, 0], r[:, 1], [tx, ty, tz]])
    cal = Calibration((640, 480), k, d, 0.0, {}, [], {}, (0, 0), 0.0,
                      np.linalg.inv(g) * scale)
    cal = oriented(cal, GroundOrientation(flipped, "given"))
    pose = cal.camera_in_plane()
    assert pose is not None
    axes, centre = pose
    assert np.allclose(axes.T @ axes, np.eye(3), atol=1e-9) and np.linalg.det(axes) > 0
    pts = np.array([[0.0, 0.0], [40.0, 5.0], [-20.0, 30.0], [10.0, -25.0]])
    in_camera = (np.column_stack([pts, np.zeros(4)]) - centre) @ axes
    assert (in_camera[:, 2] > 0).all()
    px, _ = cv2.projectPoints(in_camera, np.zeros(3), np.zeros(3), k, d)
    assert np.abs(px.reshape(-1, 2) - cal.plane_mm_to_pixels(pts)).max() < 1e-6 * \
        max(1.0, np.abs(px).max())


@settings(deadline=None)
@given(st.floats(-500, 500), st.floats(-500, 500), st.floats(-0.5, 0.5))
def test_world_to_plane_puts_the_pose_at_the_origin_on_the_ground(x, y, theta):
    t, q = scene3d.world_to_plane(x, y, theta)
    rot = Rotation.from_quat(q)
    foot = rot.apply(np.array([x, y, 0.0]) * 1e-3) + t
    assert foot == pytest.approx([0, 0, 0], abs=1e-12)
    along = rot.apply([np.cos(theta), np.sin(theta), 0.0])   # the chord: world x
    up = rot.apply([-np.sin(theta), np.cos(theta), 0.0])     # the body's +y: world z
    assert along == pytest.approx([1, 0, 0], abs=1e-12)
    assert up == pytest.approx([0, 0, 1], abs=1e-12)
