"""A run recorder: what the robot saw, planned, commanded and measured, as an MCAP file with the ROS 2 profile.

The file opens in Foxglove and plays with `ros2 bag play` without plugins: standard ROS 2 message types, CDR
encoded, each schema carrying its full .msg text (`agent.app.ros2_schemas`). Writing never blocks the caller: every
call puts one item on a bounded queue drained by a single writer thread, and an item that finds the queue full is
dropped and counted. The writer cuts the data into zstd-compressed chunks of about `chunk_size` bytes and flushes each
one to the OS as it is finished, so a process killed mid-run leaves a file readable up to its last complete chunk
(`read_recording` reads such a file). Camera frames stop once the file would grow past `max_bytes`; the small topics
go on, so the end of a long run keeps its odometry, commands and events.

Topics (the rate is the caller's: odometry and commands come from the control loop, images from the camera):

| topic | type |
| --- | --- |
| /camera/image/compressed | sensor_msgs/msg/CompressedImage (PNG: lossless, so a replay sees the run's pixels) |
| /camera/camera_info | sensor_msgs/msg/CameraInfo |
| /camera/depth | sensor_msgs/msg/Image (32FC1, metres) |
| /camera/normals | sensor_msgs/msg/Image (32FC3, unit normals in the optical frame; the simulator's frames) |
| /camera/annotations | visualization_msgs/msg/ImageMarker (all boxes of one frame in one LINE_LIST) |
| /gope/detections | std_msgs/msg/String (JSON: boxes, labels, matched) |
| /odom | nav_msgs/msg/Odometry |
| /tf, /tf_static | tf2_msgs/msg/TFMessage |
| /cmd_vel | geometry_msgs/msg/Twist |
| /gope/plan | nav_msgs/msg/Path |
| /gope/viewpoint, /sim/true_pose | geometry_msgs/msg/PoseStamped |
| /gope/events | std_msgs/msg/String (JSON) |
| /rosout | rcl_interfaces/msg/Log |
"""

from __future__ import annotations

import functools
import io
import json
import math
import os
import queue
import struct
import threading
from collections.abc import Iterator, Sequence
from typing import Any, Callable

import cv2
import numpy as np
from mcap.exceptions import EndOfFile
from mcap.opcode import Opcode
from mcap.reader import make_reader
from mcap.writer import CompressionType
from mcap_ros2.decoder import DecoderFactory
from mcap_ros2.writer import Writer as Ros2Writer

from agent.app import ros2_schemas

BASE_FRAME = "base_link"
ODOM_FRAME = "odom"
MAP_FRAME = "map"
CAMERA_FRAME = "camera_optical"
LOGGER_NAME = "gope"

LOG_INFO = 20
LOG_WARN = 30
IMAGE_MARKER_LINE_LIST = 2
BOX_LINE_PX = 2.0
MATCHED_COLOR = {"r": 0.0, "g": 1.0, "b": 0.0, "a": 1.0}
OTHER_COLOR = {"r": 1.0, "g": 0.55, "b": 0.0, "a": 1.0}

# base_link (x forward, y left, z up) -> camera_optical (z forward, x right, y down): the optical frame's axes in
# base coordinates are the columns of [[0, 0, 1], [-1, 0, 0], [0, -1, 0]], this quaternion (x, y, z, w).
OPTICAL_IN_BASE = (-0.5, 0.5, -0.5, 0.5)

_STOP = object()
_MCAP_MAGIC_LEN = 8
_RECORD_HEADER = struct.Struct("<BQ")  # every MCAP record starts with its opcode and its length


class RecordingError(RuntimeError):
    """The writer thread failed on at least one message; the file holds what was written before and after it."""


def yaw_quaternion(yaw: float) -> dict[str, float]:
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2.0), "w": math.cos(yaw / 2.0)}


def _quaternion_product(a: Sequence[float], b: Sequence[float]) -> tuple[float, float, float, float]:
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    )


def camera_mount_quaternion(yaw: float) -> dict[str, float]:
    """Rotation base_link -> camera_optical for a camera looking along the base's x axis turned by `yaw` (left +)."""
    q_yaw = (0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0))
    x, y, z, w = _quaternion_product(q_yaw, OPTICAL_IN_BASE)
    return {"x": x, "y": y, "z": z, "w": w}


def stamp_ns(stamp_s: float) -> int:
    """Seconds on the run's clock as MCAP log time. MCAP and ROS time are unsigned from the epoch of that clock."""
    if not math.isfinite(stamp_s) or stamp_s < 0.0:
        raise ValueError(f"stamp must be finite and non-negative, got {stamp_s}")
    return round(stamp_s * 1e9)


def _ros_time(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}


def _header(ns: int, frame_id: str) -> dict[str, Any]:
    return {"stamp": _ros_time(ns), "frame_id": frame_id}


def _pose(x: float, y: float, yaw: float) -> dict[str, Any]:
    return {"position": {"x": float(x), "y": float(y), "z": 0.0}, "orientation": yaw_quaternion(float(yaw))}


def _json_value(value: Any) -> Any:
    """numpy scalars and arrays, which `fields` often carry, as JSON; anything else as its text."""
    if hasattr(value, "tolist"):
        return value.tolist()
    return str(value)


class RunRecorder:
    """Records one run into `path`. Use as a context manager, or call `close()`; `dropped`, `bytes_written` and
    `capped` are there for the caller's report. `max_bytes` caps camera frames (compressed image, camera info,
    depth) against the bytes on disk plus the frames still in the open chunk; `queue_size` bounds the items waiting
    for the writer (a camera item holds a copy of its image, so this also bounds the memory the queue can take)."""

    def __init__(
        self,
        path: str | os.PathLike[str],
        *,
        max_bytes: int = 1 << 30,
        queue_size: int = 256,
        chunk_size: int = 1 << 20,
        image_format: str = "png",
        wait_when_full: bool = False,
    ) -> None:
        if image_format not in ("png", "jpeg"):
            raise ValueError(f"image_format must be 'png' or 'jpeg', got {image_format!r}")
        self._path = os.fspath(path)
        self.image_format = image_format
        # On a simulated clock nothing runs in real time, so the caller may wait for the disk and nothing is lost.
        self.wait_when_full = wait_when_full
        self.max_bytes = max_bytes
        self._file = open(self._path, "wb")
        # zstd: mcap requires zstandard, so it is there wherever mcap is, and Foxglove and rosbag2 both read it.
        self._writer = Ros2Writer(self._file, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._file.flush()
        self._schemas: dict[str, Any] = {}
        self._queue: queue.Queue[Any] = queue.Queue(maxsize=queue_size)
        self._lock = threading.Lock()
        self._closed = False
        self._dropped = 0
        self._bytes_written = self._file.tell()
        self._capped = False
        self._frames_pending = 0  # frame bytes added since the file last grew, i.e. still in the open chunk
        self._error: BaseException | None = None
        self._failures = 0
        # A daemon: a recorder its owner forgot to close must not keep the process alive; its file stays readable.
        self._thread = threading.Thread(target=self._run, name="gope-recorder", daemon=True)
        self._thread.start()

    @property
    def dropped(self) -> int:
        """Messages not recorded because the queue was full (or the recorder already closed)."""
        return self._dropped

    @property
    def bytes_written(self) -> int:
        """Bytes in the file so far: complete chunks while recording, the whole file after `close()`."""
        return self._bytes_written

    @property
    def capped(self) -> bool:
        """True once camera frames stopped because the file reached `max_bytes`."""
        return self._capped

    def __enter__(self) -> RunRecorder:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def close(self) -> None:
        """Write what is queued, then the summary and footer; join the writer thread. A second call does nothing.
        Raises `RecordingError` if the writer failed on any message."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
        self._queue.put(_STOP)  # may wait for the writer, which only ever waits for the disk
        self._thread.join()
        try:
            self._writer.finish()
        except Exception as exc:
            self._fail(exc)
        self._file.close()
        self._bytes_written = os.path.getsize(self._path)
        if self._error is not None:
            raise RecordingError(
                f"{self._failures} message(s) could not be recorded to {self._path}: {self._error!r}"
            ) from self._error

    # -- what the run records ---------------------------------------------------------------------------------------

    def camera(self, stamp_s: float, color_bgr: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> None:
        """A colour frame (uint8, H x W x 3 BGR or H x W grey) and the pinhole intrinsics it was taken with."""
        image = np.asarray(color_bgr)
        if image.dtype != np.uint8 or not (image.ndim == 2 or (image.ndim == 3 and image.shape[2] == 3)):
            raise ValueError(f"camera frame must be uint8 HxW or HxWx3, got {image.dtype} {image.shape}")
        # A copy: the caller's buffer may be reused for the next frame before the writer gets to this one.
        self._submit(self._write_camera, stamp_ns(stamp_s), image.copy(), float(fx), float(fy), float(cx), float(cy))

    def depth(self, stamp_s: float, depth_m: np.ndarray) -> None:
        """A depth map in metres, H x W, stored bit for bit as float32: NaN and +/-inf keep their REP 118 meanings."""
        depth = np.asarray(depth_m)
        if depth.ndim != 2:
            raise ValueError(f"depth must be HxW, got shape {depth.shape}")
        self._submit(self._write_float_image, "/camera/depth", "32FC1", stamp_ns(stamp_s),
                     np.array(depth, dtype="<f4", order="C", copy=True))

    def normals(self, stamp_s: float, normals: np.ndarray) -> None:
        """Per-pixel unit normals, H x W x 3, stored bit for bit as float32."""
        normals = np.asarray(normals)
        if normals.ndim != 3 or normals.shape[2] != 3:
            raise ValueError(f"normals must be HxWx3, got shape {normals.shape}")
        self._submit(self._write_float_image, "/camera/normals", "32FC3", stamp_ns(stamp_s),
                     np.array(normals, dtype="<f4", order="C", copy=True))

    def odometry(self, stamp_s: float, x: float, y: float, yaw: float, v: float, w: float) -> None:
        """The odometry pose in "odom" and the body velocities (v forward m/s, w counter-clockwise rad/s)."""
        self._submit(self._write_odometry, stamp_ns(stamp_s), float(x), float(y), float(yaw), float(v), float(w))

    def static_camera_mount(self, stamp_s: float, x: float, y: float, z: float, yaw: float) -> None:
        """Where the camera sits on the base (metres, in base_link) and how far it is turned left of forward."""
        ns = stamp_ns(stamp_s)
        transform = {
            "header": _header(ns, BASE_FRAME),
            "child_frame_id": CAMERA_FRAME,
            "transform": {
                "translation": {"x": float(x), "y": float(y), "z": float(z)},
                "rotation": camera_mount_quaternion(float(yaw)),
            },
        }
        self._submit(self._write, "/tf_static", "tf2_msgs/msg/TFMessage", ns, {"transforms": [transform]})

    def cmd_vel(self, stamp_s: float, v: float, w: float) -> None:
        twist = {"linear": {"x": float(v), "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": float(w)}}
        self._submit(self._write, "/cmd_vel", "geometry_msgs/msg/Twist", stamp_ns(stamp_s), twist)

    def path(self, stamp_s: float, poses: Sequence[tuple[float, float, float]], frame: str = ODOM_FRAME) -> None:
        """The planned path as (x, y, yaw) poses in `frame`."""
        ns = stamp_ns(stamp_s)
        message = {
            "header": _header(ns, frame),
            "poses": [{"header": _header(ns, frame), "pose": _pose(x, y, yaw)} for x, y, yaw in poses],
        }
        self._submit(self._write, "/gope/plan", "nav_msgs/msg/Path", ns, message)

    def viewpoint(self, stamp_s: float, x: float, y: float, yaw: float, frame: str = ODOM_FRAME) -> None:
        """The viewpoint the planner chose, in `frame`."""
        self._submit_pose("/gope/viewpoint", stamp_s, x, y, yaw, frame)

    def true_pose(self, stamp_s: float, x: float, y: float, yaw: float) -> None:
        """The simulator's ground truth, in "map"."""
        self._submit_pose("/sim/true_pose", stamp_s, x, y, yaw, MAP_FRAME)

    def detections(
        self,
        stamp_s: float,
        boxes: Sequence[Sequence[Sequence[float]]],
        labels: Sequence[str],
        matched: int | None,
    ) -> None:
        """Text boxes found in the frame of `stamp_s` (4-point polygons in pixels), their labels and which one, if
        any, matched the goal. Give the frame's own stamp: Foxglove's "sync annotations" pairs them by stamp."""
        polygons = [[(float(px), float(py)) for px, py in box] for box in boxes]
        if any(len(polygon) != 4 for polygon in polygons):
            raise ValueError("each box must have 4 points")
        if len(labels) != len(polygons):
            raise ValueError(f"{len(polygons)} boxes but {len(labels)} labels")
        if matched is not None and not 0 <= matched < len(polygons):
            raise ValueError(f"matched index {matched} is not one of the {len(polygons)} boxes")
        ns = stamp_ns(stamp_s)
        self._submit(self._write_detections, ns, polygons, matched)
        summary = json.dumps({"boxes": polygons, "labels": list(labels), "matched": matched})
        self._submit(self._write, "/gope/detections", "std_msgs/msg/String", ns, {"data": summary})

    def event(self, stamp_s: float, kind: str, message: str, fields: dict[str, Any]) -> None:
        """A run event: one JSON object on /gope/events for tools, the message on /rosout for Foxglove's Log panel."""
        ns = stamp_ns(stamp_s)
        # Serialised now, so later changes to the caller's dict do not reach the file.
        data = json.dumps({"stamp": stamp_s, "kind": kind, "message": message, "fields": fields}, default=_json_value)
        self._submit(self._write, "/gope/events", "std_msgs/msg/String", ns, {"data": data})
        self._submit(self._write_log, ns, LOG_INFO, message)

    # -- caller side ------------------------------------------------------------------------------------------------

    def _submit_pose(self, topic: str, stamp_s: float, x: float, y: float, yaw: float, frame: str) -> None:
        ns = stamp_ns(stamp_s)
        message = {"header": _header(ns, frame), "pose": _pose(x, y, yaw)}
        self._submit(self._write, topic, "geometry_msgs/msg/PoseStamped", ns, message)

    def _submit(self, write: Callable[..., None], *args: Any) -> None:
        # The lock only orders this against close(); put_nowait never waits, so neither does the caller.
        with self._lock:
            if not self._closed:
                try:
                    self._queue.put(functools.partial(write, *args), block=self.wait_when_full)
                    return
                except queue.Full:
                    pass
            self._dropped += 1

    # -- writer thread ----------------------------------------------------------------------------------------------

    def _run(self) -> None:
        while True:
            item = self._queue.get()
            if item is _STOP:
                return
            try:
                item()
                # To the OS after every message: a chunk finished by this one is then on disk even if we die next.
                self._file.flush()
            except Exception as exc:  # one bad message must not stop the thread: the queue would fill for good
                self._fail(exc)
            self._note_file_size()

    def _fail(self, exc: BaseException) -> None:
        self._failures += 1
        if self._error is None:
            self._error = exc

    def _note_file_size(self) -> None:
        size = self._file.tell()
        if size != self._bytes_written:
            self._bytes_written = size
            self._frames_pending = 0

    def _write(self, topic: str, type_name: str, ns: int, message: dict[str, Any]) -> None:
        schema = self._schemas.get(type_name)
        if schema is None:
            schema = self._writer.register_msgdef(type_name, ros2_schemas.full_text(type_name))
            self._schemas[type_name] = schema
        self._writer.write_message(topic, schema, message, log_time=ns, publish_time=ns)

    def _admit_frame(self, ns: int, size: int) -> bool:
        """Whether a camera frame of about `size` bytes still fits under the cap; the first refusal caps the
        recording and logs it once."""
        if self._capped:
            return False
        if self._bytes_written + self._frames_pending + size <= self.max_bytes:
            self._frames_pending += size
            return True
        self._capped = True
        self._write_log(ns, LOG_WARN, f"recording size cap of {self.max_bytes} bytes reached: camera frames are no "
                                      "longer recorded, the other topics go on")
        return False

    def _write_log(self, ns: int, level: int, text: str) -> None:
        log = {"stamp": _ros_time(ns), "level": level, "name": LOGGER_NAME, "msg": text, "file": "", "function": "",
               "line": 0}
        self._write("/rosout", "rcl_interfaces/msg/Log", ns, log)

    def _write_camera(self, ns: int, image: np.ndarray, fx: float, fy: float, cx: float, cy: float) -> None:
        ok, encoded = cv2.imencode("." + self.image_format.replace("jpeg", "jpg"), image)
        if not ok:
            raise ValueError(f"{self.image_format} encoding failed for a {image.shape} frame")
        data = encoded.tobytes()
        if not self._admit_frame(ns, len(data)):
            return
        height, width = image.shape[:2]
        header = _header(ns, CAMERA_FRAME)
        self._write("/camera/image/compressed", "sensor_msgs/msg/CompressedImage", ns,
                    {"header": header, "format": self.image_format, "data": data})
        info = {
            "header": header,
            "height": height,
            "width": width,
            "distortion_model": "plumb_bob",
            "d": [0.0] * 5,
            "k": [fx, 0.0, cx, 0.0, fy, cy, 0.0, 0.0, 1.0],
            "r": [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0],
            "p": [fx, 0.0, cx, 0.0, 0.0, fy, cy, 0.0, 0.0, 0.0, 1.0, 0.0],
            "binning_x": 0,
            "binning_y": 0,
            "roi": {"x_offset": 0, "y_offset": 0, "height": 0, "width": 0, "do_rectify": False},
        }
        self._write("/camera/camera_info", "sensor_msgs/msg/CameraInfo", ns, info)

    def _write_float_image(self, topic: str, encoding: str, ns: int, values: np.ndarray) -> None:
        data = values.tobytes()
        if not self._admit_frame(ns, len(data)):
            return
        height, width = values.shape[:2]
        image = {"header": _header(ns, CAMERA_FRAME), "height": height, "width": width, "encoding": encoding,
                 "is_bigendian": 0, "step": width * 4 * (values.shape[2] if values.ndim == 3 else 1), "data": data}
        self._write(topic, "sensor_msgs/msg/Image", ns, image)

    def _write_odometry(self, ns: int, x: float, y: float, yaw: float, v: float, w: float) -> None:
        pose = _pose(x, y, yaw)
        odometry = {
            "header": _header(ns, ODOM_FRAME),
            "child_frame_id": BASE_FRAME,
            "pose": {"pose": pose, "covariance": [0.0] * 36},
            # Odometry's twist is in the child frame, base_link: forward speed on x, turn rate about z.
            "twist": {"twist": {"linear": {"x": v, "y": 0.0, "z": 0.0}, "angular": {"x": 0.0, "y": 0.0, "z": w}},
                      "covariance": [0.0] * 36},
        }
        self._write("/odom", "nav_msgs/msg/Odometry", ns, odometry)
        transform = {"header": _header(ns, ODOM_FRAME), "child_frame_id": BASE_FRAME,
                     "transform": {"translation": pose["position"], "rotation": pose["orientation"]}}
        self._write("/tf", "tf2_msgs/msg/TFMessage", ns, {"transforms": [transform]})

    def _write_detections(self, ns: int, polygons: list[list[tuple[float, float]]], matched: int | None) -> None:
        # One LINE_LIST for the whole frame, one colour per segment: Foxglove shows only the latest message of an
        # annotation topic, so one marker per box would leave just the last box on screen.
        points, colors = [], []
        for index, polygon in enumerate(polygons):
            color = MATCHED_COLOR if index == matched else OTHER_COLOR
            for corner in range(4):
                for px, py in (polygon[corner], polygon[(corner + 1) % 4]):
                    points.append({"x": px, "y": py, "z": 0.0})
                colors.append(color)
        marker = {
            "header": _header(ns, CAMERA_FRAME),
            "ns": "detections",
            "id": 0,
            "type": IMAGE_MARKER_LINE_LIST,
            "action": 0,
            "position": {"x": 0.0, "y": 0.0, "z": 0.0},
            "scale": BOX_LINE_PX,
            "outline_color": OTHER_COLOR,
            "filled": 0,
            "fill_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0},
            "lifetime": {"sec": 0, "nanosec": 0},
            "points": points,
            "outline_colors": colors,
        }
        self._write("/camera/annotations", "visualization_msgs/msg/ImageMarker", ns, marker)


# -- reading ------------------------------------------------------------------------------------------------------


class _CompleteRecords:
    """A read-only, non-seekable view of an MCAP file cut after its last complete record. Non-seekable makes
    `make_reader` choose the streaming reader, which needs no summary or footer (the seeking one reads the footer
    first and so fails on a file whose writer was killed); the cut makes it stop cleanly at the end of the last
    chunk rather than on half a record."""

    def __init__(self, stream: io.BufferedReader) -> None:
        self._stream = stream
        self._left = _complete_length(stream)
        stream.seek(0)

    def seekable(self) -> bool:
        return False

    def read(self, size: int = -1) -> bytes:
        size = self._left if size < 0 else min(size, self._left)
        data = self._stream.read(size)
        self._left -= len(data)
        return data


def _complete_length(stream: io.BufferedReader) -> int:
    """Bytes up to the end of the last complete top-level record (the whole file once the footer is there)."""
    size = os.fstat(stream.fileno()).st_size
    if size < _MCAP_MAGIC_LEN:
        return 0
    end = _MCAP_MAGIC_LEN
    while end + _RECORD_HEADER.size <= size:
        stream.seek(end)
        opcode, length = _RECORD_HEADER.unpack(stream.read(_RECORD_HEADER.size))
        record_end = end + _RECORD_HEADER.size + length
        if record_end > size:
            break
        if opcode == Opcode.FOOTER:  # with the closing magic if all of it is there
            return record_end + _MCAP_MAGIC_LEN if record_end + _MCAP_MAGIC_LEN <= size else record_end
        end = record_end
    return end


def read_recording(path: str | os.PathLike[str],
                   topics: Sequence[str] | None = None) -> Iterator[tuple[str, int, Any]]:
    """(topic, log_time_ns, decoded message) for every message in the file (or on `topics`), in the order written.
    Reads a file whose recorder was killed up to its last complete chunk."""
    with open(path, "rb") as stream:
        reader = make_reader(_CompleteRecords(stream), decoder_factories=[DecoderFactory()])
        try:
            for _schema, channel, message, decoded in reader.iter_decoded_messages(topics=topics,
                                                                                   log_time_order=False):
                yield channel.topic, message.log_time, decoded
        except EndOfFile:  # the cut end of an unfinished file
            return
