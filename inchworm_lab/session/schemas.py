"""The session file's message schemas: Foxglove's well-known protobuf schemas where one fits
(camera frames, image annotations), and the project's own protobuf messages for the rest, so
that Foxglove and rerun's MCAP importer both decode every channel without plugins.

The project's messages are defined here as a protobuf FileDescriptorProto (no protoc step):
flat records of numbers and strings, one per event type, whose fields rerun and Foxglove plot.
"""

from __future__ import annotations

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

PACKAGE = "inchworm"
F = descriptor_pb2.FieldDescriptorProto

#: message name -> [(field, type)], in field-number order
MESSAGES: dict[str, list[tuple[str, int]]] = {
    "ShapeFit": [
        ("timestamp_ns", F.TYPE_INT64), ("frame_index", F.TYPE_INT64), ("ok", F.TYPE_BOOL),
        ("a_left", F.TYPE_DOUBLE), ("a_right", F.TYPE_DOUBLE),
        ("sigma_a_left", F.TYPE_DOUBLE), ("sigma_a_right", F.TYPE_DOUBLE),
        ("foot_x_mm", F.TYPE_DOUBLE), ("foot_y_mm", F.TYPE_DOUBLE), ("theta_rad", F.TYPE_DOUBLE),
        ("residual_rms_mm", F.TYPE_DOUBLE), ("markers_seen", F.TYPE_INT32),
        ("dropped_before", F.TYPE_INT32), ("publish_ns", F.TYPE_INT64),
        ("width", F.TYPE_INT32), ("height", F.TYPE_INT32),
        ("sigma_foot_x_mm", F.TYPE_DOUBLE),   # 0 in files written before it was recorded
    ],
    "Markers": [
        ("timestamp_ns", F.TYPE_INT64), ("frame_index", F.TYPE_INT64),
        ("x_px", F.TYPE_DOUBLE), ("y_px", F.TYPE_DOUBLE),        # repeated (NaN: not seen)
        ("curve_x_px", F.TYPE_DOUBLE), ("curve_y_px", F.TYPE_DOUBLE),  # repeated
    ],
    "BoardTelemetry": [
        ("timestamp_ns", F.TYPE_INT64), ("board_us", F.TYPE_INT64), ("cycle", F.TYPE_INT32),
        ("phase_ms", F.TYPE_INT32), ("duty_left", F.TYPE_INT32), ("duty_right", F.TYPE_INT32),
        ("led_left", F.TYPE_INT32), ("led_right", F.TYPE_INT32), ("faults", F.TYPE_INT32),
    ],
    "LedEdge": [
        ("timestamp_ns", F.TYPE_INT64), ("board_us", F.TYPE_INT64), ("led", F.TYPE_INT32),
        ("level", F.TYPE_INT32),
    ],
    "BoardCommand": [
        ("timestamp_ns", F.TYPE_INT64), ("name", F.TYPE_STRING), ("args_json", F.TYPE_STRING),
    ],
    "TwinState": [
        ("timestamp_ns", F.TYPE_INT64), ("a_left", F.TYPE_DOUBLE), ("a_right", F.TYPE_DOUBLE),
        ("foot_x_mm", F.TYPE_DOUBLE),
    ],
    "CycleSummary": [
        ("timestamp_ns", F.TYPE_INT64), ("cycle", F.TYPE_INT32), ("start_ns", F.TYPE_INT64),
        ("end_ns", F.TYPE_INT64), ("measured_mm", F.TYPE_DOUBLE),
        ("predicted_open_loop_mm", F.TYPE_DOUBLE), ("predicted_measured_a_mm", F.TYPE_DOUBLE),
        ("twin_mm", F.TYPE_DOUBLE), ("complete", F.TYPE_BOOL),
    ],
    "ControlStep": [
        ("timestamp_ns", F.TYPE_INT64), ("cycle", F.TYPE_INT32), ("controller", F.TYPE_STRING),
        ("frozen", F.TYPE_BOOL), ("reason", F.TYPE_STRING),
        ("gain_left", F.TYPE_DOUBLE), ("gain_right", F.TYPE_DOUBLE),
        ("rms_error_left", F.TYPE_DOUBLE), ("rms_error_right", F.TYPE_DOUBLE),
        ("peak_error_left", F.TYPE_DOUBLE), ("peak_error_right", F.TYPE_DOUBLE),
        ("coil_left_gain", F.TYPE_DOUBLE), ("coil_left_tau_heat_s", F.TYPE_DOUBLE),
        ("coil_left_tau_cool_s", F.TYPE_DOUBLE), ("coil_right_gain", F.TYPE_DOUBLE),
        ("coil_right_tau_heat_s", F.TYPE_DOUBLE), ("coil_right_tau_cool_s", F.TYPE_DOUBLE),
        ("command", F.TYPE_INT32),          # repeated: the gait sent, or none
    ],
}
REPEATED = {("Markers", "x_px"), ("Markers", "y_px"), ("Markers", "curve_x_px"),
            ("Markers", "curve_y_px"), ("ControlStep", "command")}


def _build():
    fd = descriptor_pb2.FileDescriptorProto(name="inchworm/session.proto", package=PACKAGE,
                                            syntax="proto3")
    for name, fields in MESSAGES.items():
        m = fd.message_type.add(name=name)
        for number, (fname, ftype) in enumerate(fields, start=1):
            label = F.LABEL_REPEATED if (name, fname) in REPEATED else F.LABEL_OPTIONAL
            m.field.add(name=fname, number=number, type=ftype, label=label)
    pool = descriptor_pool.Default()
    try:
        file = pool.FindFileByName(fd.name)
    except KeyError:
        file = pool.Add(fd)
        file = pool.FindFileByName(fd.name)
    return {name: message_factory.GetMessageClass(file.message_types_by_name[name])
            for name in MESSAGES}


CLASSES = _build()
ShapeFit = CLASSES["ShapeFit"]
Markers = CLASSES["Markers"]
BoardTelemetry = CLASSES["BoardTelemetry"]
LedEdgeMsg = CLASSES["LedEdge"]
BoardCommand = CLASSES["BoardCommand"]
TwinStateMsg = CLASSES["TwinState"]
CycleSummaryMsg = CLASSES["CycleSummary"]
ControlStepMsg = CLASSES["ControlStep"]
