"""Message builders and decoders for the recording channels.

Foxglove well-known schemas (protobuf, from ``foxglove-schemas-protobuf``) carry the data
Foxglove can display: ``foxglove.CompressedImage`` / ``foxglove.RawImage`` (camera, masks),
``foxglove.PoseInFrame`` (robot pose), ``foxglove.Grid`` (occupancy, h),
``foxglove.SceneUpdate`` (ball, robot, plan). The project's own records (commands,
planner diagnostics, ground truth) are JSON with a JSON Schema (``JSON_SCHEMAS``).

Grids: arrays use the :class:`go2_safety.config.ArenaConfig` convention (row 0 = largest
y); ``foxglove.Grid`` stores rows from the origin upward, so rows are flipped on write and
flipped back by :func:`grid_to_array`. Poses are planar: (x, y, yaw) [m, m, rad] in
``frame_id`` (default ``world``), z = 0.

Decoders accept both encodings a recording may use: protobuf message objects and JSON
dicts (Foxglove's JSON form: ``timestamp`` = {sec, nsec}, ``data`` base64). The image
messages and the time stamp helpers live in :mod:`go2_safety.image_messages` (perception's
frame sources use them too) and are re-exported here.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from foxglove_schemas_protobuf.CircleAnnotation_pb2 import CircleAnnotation
from foxglove_schemas_protobuf.Color_pb2 import Color
from foxglove_schemas_protobuf.CubePrimitive_pb2 import CubePrimitive
from foxglove_schemas_protobuf.Grid_pb2 import Grid
from foxglove_schemas_protobuf.ImageAnnotations_pb2 import ImageAnnotations
from foxglove_schemas_protobuf.LinePrimitive_pb2 import LinePrimitive
from foxglove_schemas_protobuf.PackedElementField_pb2 import PackedElementField
from foxglove_schemas_protobuf.Point2_pb2 import Point2
from foxglove_schemas_protobuf.Point3_pb2 import Point3
from foxglove_schemas_protobuf.PointsAnnotation_pb2 import PointsAnnotation
from foxglove_schemas_protobuf.Pose_pb2 import Pose
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.Quaternion_pb2 import Quaternion
from foxglove_schemas_protobuf.SceneEntity_pb2 import SceneEntity
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from foxglove_schemas_protobuf.SpherePrimitive_pb2 import SpherePrimitive
from foxglove_schemas_protobuf.Vector2_pb2 import Vector2
from foxglove_schemas_protobuf.Vector3_pb2 import Vector3

from go2_safety.errors import InputError, RecordingError
from go2_safety.image_messages import (  # the image messages (shared with perception.sources), re-exported
    IMAGE_MAGIC, IMAGE_SCHEMAS, check_image_bytes, compressed_image, compressed_image_data, data_bytes, decode_image,
    get_field, image_format, raw_image, timestamp, to_ns,
)


_NUM = {"type": "number"}


def _VEC(n: int) -> dict[str, Any]:
    return {"type": "array", "items": _NUM, "minItems": n, "maxItems": n}


#: JSON Schemas of the project's own channels (schema name -> schema). Units in descriptions.
JSON_SCHEMAS: dict[str, dict[str, Any]] = {
    "go2_safety.VelocityCommand": {
        "type": "object",
        "title": "go2_safety.VelocityCommand",
        "description": "body velocity command sent to the robot",
        "properties": {
            "vx": {**_NUM, "description": "[m/s] forward"},
            "vy": {**_NUM, "description": "[m/s] left"},
            "wz": {**_NUM, "description": "[rad/s] yaw rate"},
            "source": {"type": "string"},
        },
        "required": ["vx", "vy", "wz"],
    },
    "go2_safety.PlannerDiagnostics": {
        "type": "object",
        "title": "go2_safety.PlannerDiagnostics",
        "description": "one planner step",
        "properties": {
            "h": {**_NUM, "description": "safety value at the robot [m]"},
            "alpha": {**_NUM, "description": "DCBF decay [-]"},
            "solve_time_s": {**_NUM, "description": "[s]"},
            "status": {"type": "string", "description": "solver status"},
            "iterations": {"type": "integer"},
            "controller": {"type": "string"},
        },
        "required": ["h", "alpha", "solve_time_s", "status"],
    },
    "go2_safety.GroundTruth": {
        "type": "object",
        "title": "go2_safety.GroundTruth",
        "description": "simulator ground truth of one rendered frame (world frame, metres)",
        "properties": {
            "stamp": {**_NUM, "description": "[s] mid-exposure"},
            "ball_position": {**_VEC(3), "description": "[m] centre"},
            "ball_velocity": {**_VEC(3), "description": "[m/s]"},
            "ball_phase": {"type": "string", "description": "held | ramp | floor | stopped"},
            "ball_center_px": {**_VEC(2), "description": "[px] projection of the centre"},
            "ball_centroid_px": {"type": ["array", "null"], "items": _NUM, "description": "[px] drawn centroid"},
            "robot_pose": {**_VEC(3), "description": "x [m], y [m], yaw [rad]"},
            "robot_velocity": {**_VEC(3), "description": "vx, vy [m/s], wz [rad/s]"},
            "ball_robot_clearance": {**_NUM, "description": "[m] (< 0: contact)"},
        },
        "required": ["stamp", "ball_position", "ball_velocity", "robot_pose"],
    },
    "go2_safety.Event": {
        "type": "object",
        "title": "go2_safety.Event",
        "description": "a fault event: stop, re-arm, rejected message, source or peer loss (bridge.events.Event)",
        "properties": {
            "kind": {"type": "string", "description": "stop | rearm | rearm_refused | resume | rejected | "
                     "source_lost | source_back | peer_lost | peer_back"},
            "reason": {"type": "string", "description": "stable reason code (stale_command, lost_peer, camera, ...)"},
            "message": {"type": "string", "description": "one line with the details"},
            "origin": {"type": "string", "description": "guard | link | planner"},
            "t": {**_NUM, "description": "[s] monotonic clock of the emitting host"},
            "wall": {**_NUM, "description": "[s] Unix time at the emitting host"},
            "count": {"type": "integer", "description": "rejected: running count of this reason"},
        },
        "required": ["kind", "reason", "message", "origin", "t", "wall"],
    },
    "go2_safety.PoseError": {
        "type": "object",
        "title": "go2_safety.PoseError",
        "description": "the arena pose the planner used for a frame vs the simulator's truth (go2_safety.pose)",
        "properties": {
            "stamp": {**_NUM, "description": "[s] the frame's capture time"},
            "source": {"type": "string", "description": "natnet | aruco | zenoh | odometry | truth"},
            "pose_used": {**_VEC(3), "description": "x [m], y [m], yaw [rad], extrapolated to the stamp"},
            "pose_stamp": {**_NUM, "description": "[s] time the used pose is for"},
            "truth": {**_VEC(3), "description": "x [m], y [m], yaw [rad]"},
            "error_m": {**_NUM, "description": "[m] position error"},
            "yaw_error_rad": {**_NUM, "description": "[rad] heading error"},
        },
        "required": ["stamp", "source", "pose_used", "truth", "error_m"],
    },
    "go2_safety.PoseUsed": {
        "type": "object",
        "title": "go2_safety.PoseUsed",
        "description": "the arena pose a live run used for a frame (go2_safety.pose)",
        "properties": {
            "stamp": {**_NUM, "description": "[s] the frame's stamp"},
            "source": {"type": "string", "description": "natnet | aruco | zenoh | odometry"},
            "pose": {**_VEC(3), "description": "x [m], y [m], yaw [rad]"},
            "pose_stamp": {**_NUM, "description": "[s] on the link clock"},
            "measured_age_s": {**_NUM, "description": "[s] age of the newest pose measurement"},
        },
        "required": ["stamp", "source", "pose"],
    },
}
GENERIC_JSON_SCHEMA = "go2_safety.Json"


def check_json(topic: str, schema_name: str, obj: Any) -> None:
    """Raise RecordingError naming the channel if obj lacks a required key of its schema or is not an object."""
    schema = JSON_SCHEMAS.get(schema_name)
    if not isinstance(obj, dict):
        raise RecordingError(f"channel {topic!r}: a JSON message must be a mapping, got {type(obj).__name__}")
    if schema is None:
        return
    missing = [k for k in schema["required"] if k not in obj]
    if missing:
        raise RecordingError(f"channel {topic!r} ({schema_name}): missing required key(s) {missing}")


# --- helpers -------------------------------------------------------------------------
def _pose(x: float, y: float, z: float = 0.0, yaw: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z),
                orientation=Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)))


def _color(rgba: Sequence[float]) -> Color:
    r, g, b, a = rgba
    return Color(r=r, g=g, b=b, a=a)


# --- builders ------------------------------------------------------------------------
def pose_in_frame(stamp: float, x: float, y: float, yaw: float, frame_id: str = "world", z: float = 0.0) -> PoseInFrame:
    return PoseInFrame(timestamp=timestamp(stamp), frame_id=frame_id, pose=_pose(x, y, z, yaw))


_GRID_TYPES = {
    np.dtype(np.uint8): PackedElementField.UINT8, np.dtype(np.int8): PackedElementField.INT8,
    np.dtype(np.uint16): PackedElementField.UINT16, np.dtype(np.int16): PackedElementField.INT16,
    np.dtype(np.float32): PackedElementField.FLOAT32, np.dtype(np.float64): PackedElementField.FLOAT64,
}
_GRID_DTYPES = {v: k for k, v in _GRID_TYPES.items()}


def grid(stamp: float, array: np.ndarray, origin: tuple[float, float], resolution: float,
         field: str = "value", frame_id: str = "world") -> Grid:
    """2-D array (rows, cols), row 0 = largest y, cell edge resolution [m], lower-left corner origin [m] -> foxglove.Grid."""
    a = np.asarray(array)
    if a.ndim != 2 or a.dtype not in _GRID_TYPES:
        raise InputError(f"grid must be a 2-D array of {sorted(str(d) for d in _GRID_TYPES)}, got {a.dtype} {a.shape}")
    if not (resolution > 0 and math.isfinite(resolution)):
        raise InputError(f"grid resolution must be > 0 m, got {resolution}")
    rows, cols = a.shape
    data = np.ascontiguousarray(a[::-1]).astype(a.dtype.newbyteorder("<"), copy=False)
    return Grid(
        timestamp=timestamp(stamp), frame_id=frame_id, pose=_pose(origin[0], origin[1]), column_count=cols,
        cell_size=Vector2(x=resolution, y=resolution), row_stride=cols * a.itemsize, cell_stride=a.itemsize,
        fields=[PackedElementField(name=field, offset=0, type=_GRID_TYPES[a.dtype])], data=data.tobytes(),
    )


@dataclass(frozen=True)
class Sphere:
    id: str
    center: tuple[float, float, float]  # [m]
    radius: float  # [m]
    rgba: tuple[float, float, float, float] = (0.85, 0.1, 0.1, 1.0)


@dataclass(frozen=True)
class Box:
    id: str
    center: tuple[float, float, float]  # [m]
    size: tuple[float, float, float]  # length, width, height [m]
    yaw: float = 0.0  # [rad]
    rgba: tuple[float, float, float, float] = (0.25, 0.25, 0.27, 1.0)


@dataclass(frozen=True)
class Polyline:
    id: str
    points: np.ndarray  # (N, 2) or (N, 3) [m]
    rgba: tuple[float, float, float, float] = (0.1, 0.4, 0.95, 1.0)
    thickness: float = 0.02  # [m]


@dataclass(frozen=True)
class Spheres:
    """Any number of equal spheres in one entity (an empty one clears what the id showed before)."""

    id: str
    centers: np.ndarray  # (N, 3) [m]
    radius: float  # [m]
    rgba: tuple[float, float, float, float] = (0.85, 0.1, 0.1, 1.0)


def scene_update(stamp: float, items: Sequence[Sphere | Spheres | Box | Polyline],
                 frame_id: str = "world") -> SceneUpdate:
    """One foxglove.SceneEntity per item (its id names the entity; a later update with the same id replaces it)."""
    ts = timestamp(stamp)
    entities = []
    for it in items:
        ent = SceneEntity(timestamp=ts, frame_id=frame_id, id=it.id)
        if isinstance(it, Sphere):
            d = 2.0 * it.radius
            ent.spheres.append(SpherePrimitive(pose=_pose(*it.center), size=Vector3(x=d, y=d, z=d), color=_color(it.rgba)))
        elif isinstance(it, Spheres):
            d = 2.0 * it.radius
            for c in np.asarray(it.centers, dtype=float).reshape(-1, 3):
                ent.spheres.append(SpherePrimitive(pose=_pose(*c), size=Vector3(x=d, y=d, z=d), color=_color(it.rgba)))
        elif isinstance(it, Box):
            ent.cubes.append(CubePrimitive(pose=_pose(*it.center, yaw=it.yaw), size=Vector3(x=it.size[0], y=it.size[1], z=it.size[2]),
                                           color=_color(it.rgba)))
        elif isinstance(it, Polyline):
            pts = np.asarray(it.points, dtype=float)
            if pts.ndim != 2 or pts.shape[1] not in (2, 3):
                raise InputError(f"polyline {it.id!r}: points must have shape (N, 2) or (N, 3), got {pts.shape}")
            if pts.shape[1] == 2:
                pts = np.column_stack([pts, np.zeros(len(pts))])
            ent.lines.append(LinePrimitive(type=LinePrimitive.LINE_STRIP, pose=_pose(0, 0), thickness=it.thickness,
                                           points=[Point3(x=p[0], y=p[1], z=p[2]) for p in pts], color=_color(it.rgba)))
        else:
            raise InputError(f"scene items must be Sphere, Spheres, Box or Polyline, got {type(it).__name__}")
        entities.append(ent)
    return SceneUpdate(entities=entities)


@dataclass(frozen=True)
class ImageCircle:
    """A circle on an image: centre (u, v) and diameter [px]."""

    center: tuple[float, float]
    diameter: float
    rgba: tuple[float, float, float, float] = (1.0, 0.5, 0.0, 1.0)
    thickness: float = 2.0  # [px]


@dataclass(frozen=True)
class ImageLine:
    """A line strip (or single points with ``points_only``) on an image, (N, 2) pixels (u, v)."""

    points: np.ndarray
    rgba: tuple[float, float, float, float] = (0.1, 0.8, 0.3, 1.0)
    thickness: float = 2.0  # [px]
    points_only: bool = False


def image_annotations(stamp: float, items: Sequence[ImageCircle | ImageLine]) -> ImageAnnotations:
    """Overlays for the camera image (pixel coordinates of the image they annotate) as foxglove.ImageAnnotations."""
    ts = timestamp(stamp)
    msg = ImageAnnotations()
    for it in items:
        if isinstance(it, ImageCircle):
            msg.circles.append(CircleAnnotation(timestamp=ts, position=Point2(x=it.center[0], y=it.center[1]),
                                                diameter=it.diameter, thickness=it.thickness,
                                                outline_color=_color(it.rgba), fill_color=_color((0, 0, 0, 0))))
        elif isinstance(it, ImageLine):
            pts = np.asarray(it.points, dtype=float).reshape(-1, 2)
            kind = PointsAnnotation.POINTS if it.points_only else PointsAnnotation.LINE_STRIP
            msg.points.append(PointsAnnotation(timestamp=ts, type=kind, points=[Point2(x=u, y=v) for u, v in pts],
                                               outline_color=_color(it.rgba), thickness=it.thickness))
        else:
            raise InputError(f"image annotations must be ImageCircle or ImageLine, got {type(it).__name__}")
    return msg


# --- decoders (protobuf objects or Foxglove-JSON dicts) ---------------------------------
def _get(msg: Any, *path: str, default: Any = 0) -> Any:
    for name in path:
        msg = get_field(msg, name)
        if msg is None:
            return default
    return msg


def grid_to_array(msg: Any) -> tuple[np.ndarray, tuple[float, float], float]:
    """foxglove.Grid (protobuf or JSON, single field) -> (array (rows, cols), row 0 = largest y; origin (x, y) [m]; cell size [m])."""
    fields = list(_get(msg, "fields", default=[]))
    if len(fields) != 1:
        raise RecordingError(f"grid has {len(fields)} fields; only single-field grids are supported")
    kind = _get(fields[0], "type")
    kind = PackedElementField.NumericType.Value(kind) if isinstance(kind, str) else int(kind)
    dtype = _GRID_DTYPES.get(kind)
    if dtype is None:
        raise RecordingError(f"grid field type {kind} is not supported")
    data = data_bytes(_get(msg, "data", default=b""))
    cols, row_stride, cell_stride = int(_get(msg, "column_count")), int(_get(msg, "row_stride")), int(_get(msg, "cell_stride"))
    offset = int(_get(fields[0], "offset"))
    if cols <= 0 or cell_stride < offset + dtype.itemsize or row_stride < cols * cell_stride:
        raise RecordingError(f"grid layout is inconsistent: {cols} columns, cell stride {cell_stride}, row stride {row_stride}")
    rows = len(data) // row_stride
    raw = np.frombuffer(data, np.uint8)[: rows * row_stride].reshape(rows, row_stride)
    cells = raw[:, : cols * cell_stride].reshape(rows, cols, cell_stride)[..., offset: offset + dtype.itemsize]
    arr = np.ascontiguousarray(cells).view(dtype.newbyteorder("<")).reshape(rows, cols).astype(dtype)
    origin = (float(_get(msg, "pose", "position", "x")), float(_get(msg, "pose", "position", "y")))
    return arr[::-1].copy(), origin, float(_get(msg, "cell_size", "x"))


def pose_to_xyyaw(msg: Any) -> tuple[float, float, float]:
    """foxglove.PoseInFrame (protobuf or JSON) -> (x [m], y [m], yaw [rad]) (yaw: the quaternion's rotation about z)."""
    qx, qy, qz = (float(_get(msg, "pose", "orientation", k)) for k in ("x", "y", "z"))
    qw = float(_get(msg, "pose", "orientation", "w", default=1.0))
    yaw = math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
    return float(_get(msg, "pose", "position", "x")), float(_get(msg, "pose", "position", "y")), yaw
