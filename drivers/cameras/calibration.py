"""Camera calibration files -> pinhole Intrinsics and distortion coefficients.

Two formats are read:
- OpenCV FileStorage YAML, as OpenCV's calibration tools write it: a `%YAML` header, `camera_matrix` and
  `distortion_coefficients` as `!!opencv-matrix`, `image_width`, `image_height`. Read with cv2.FileStorage.
- ROS camera_info YAML (camera_calibration, camera_info_manager): `image_width`, `image_height`,
  `camera_matrix: {rows: 3, cols: 3, data: [9 numbers]}`, `distortion_model`, `distortion_coefficients: {data}`.

Distortion follows OpenCV's model (4, 5, 8, 12 or 14 coefficients); ROS 'plumb_bob' and 'rational_polynomial' are
that model, fisheye ('equidistant') is not and is refused.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from agent.kernel.config_error import MISSING as MISSING
from agent.kernel.config_error import ConfigError
from agent.kernel.validation import read_yaml
from agent.kernel.interfaces import Intrinsics

OPENCV_DISTORTION_LENGTHS = (0, 4, 5, 8, 12, 14)
ROS_DISTORTION_MODELS = ("plumb_bob", "rational_polynomial")


def load_calibration(path: str | Path) -> tuple[Intrinsics, np.ndarray]:
    """(Intrinsics, distortion coefficients as a float64 vector). Errors are ConfigError naming file and key."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        raise ConfigError(str(path), "", MISSING, "calibration file not found") from None
    except OSError as exc:
        raise ConfigError(str(path), "", MISSING, f"calibration file cannot be read ({exc.strerror})") from None
    if text.lstrip().startswith("%YAML") or "!!opencv-matrix" in text:
        return _load_opencv(path)
    return _load_ros(path)


def _load_opencv(path: Path) -> tuple[Intrinsics, np.ndarray]:
    source = str(path)
    try:
        storage = cv2.FileStorage(source, cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as exc:  # a parse error surfaces as SystemError chained to cv2.error
        cause = exc.__cause__ or exc
        raise ConfigError(source, "", MISSING, f"not a valid OpenCV FileStorage YAML ({str(cause).strip()})") \
            from None
    try:
        if not storage.isOpened():
            raise ConfigError(source, "", MISSING, "OpenCV cannot open it as a FileStorage YAML")
        width = _opencv_int(storage, source, "image_width")
        height = _opencv_int(storage, source, "image_height")
        matrix = _opencv_matrix(storage, source, "camera_matrix")
        node = storage.getNode("distortion_coefficients")
        distortion = np.zeros(0) if node.empty() else _opencv_matrix(storage, source, "distortion_coefficients")
    finally:
        storage.release()
    return _intrinsics(matrix, width, height, source, "camera_matrix"), \
        _distortion(distortion, source, "distortion_coefficients")


def _opencv_int(storage: cv2.FileStorage, source: str, key: str) -> int:
    node = storage.getNode(key)
    if node.empty():
        raise ConfigError(source, key, MISSING, "missing key: expected the calibrated image size in pixels")
    if not node.isInt():
        raise ConfigError(source, key, node.string() or node.real(), "expected a whole number of pixels")
    return int(node.real())


def _opencv_matrix(storage: cv2.FileStorage, source: str, key: str) -> np.ndarray:
    node = storage.getNode(key)
    if node.empty():
        raise ConfigError(source, key, MISSING, "missing key: expected an !!opencv-matrix")
    matrix = node.mat()
    if matrix is None:
        raise ConfigError(source, key, MISSING, "expected an !!opencv-matrix (rows, cols, dt, data)")
    return np.asarray(matrix, dtype=np.float64)


def _load_ros(path: Path) -> tuple[Intrinsics, np.ndarray]:
    source = str(path)
    data = read_yaml(path)
    if not isinstance(data, dict):
        raise ConfigError(source, "", data, "expected a camera_info mapping (image_width, camera_matrix, ...)")
    width = _ros_int(data, source, "image_width")
    height = _ros_int(data, source, "image_height")
    matrix = _ros_matrix(data, source, "camera_matrix", required=True)
    model = data.get("distortion_model", "plumb_bob")
    if model not in ROS_DISTORTION_MODELS:
        raise ConfigError(source, "distortion_model", model,
                          f"expected one of {', '.join(ROS_DISTORTION_MODELS)} (OpenCV's pinhole model)")
    distortion = _ros_matrix(data, source, "distortion_coefficients", required=False)
    return _intrinsics(matrix.reshape(3, 3) if matrix.size == 9 else matrix, width, height, source,
                       "camera_matrix.data"), _distortion(distortion, source, "distortion_coefficients.data")


def _ros_int(data: dict, source: str, key: str) -> int:
    if key not in data:
        raise ConfigError(source, key, MISSING, "missing key: expected the calibrated image size in pixels")
    value = data[key]
    if not isinstance(value, int) or isinstance(value, bool):
        raise ConfigError(source, key, value, "expected a whole number of pixels")
    return value


def _ros_matrix(data: dict, source: str, key: str, *, required: bool) -> np.ndarray:
    if key not in data:
        if required:
            raise ConfigError(source, key, MISSING, "missing key: expected {rows, cols, data}")
        return np.zeros(0)
    node: Any = data[key]
    values = node.get("data") if isinstance(node, dict) else None
    if not isinstance(values, list) or not all(isinstance(v, (int, float)) and not isinstance(v, bool)
                                               for v in values):
        raise ConfigError(source, f"{key}.data", values if isinstance(node, dict) else node,
                          "expected a list of numbers")
    matrix = np.asarray(values, dtype=np.float64)
    rows, cols = node.get("rows"), node.get("cols")
    if rows is not None and cols is not None and rows * cols != matrix.size:
        raise ConfigError(source, f"{key}.data", values, f"expected rows x cols = {rows} x {cols} numbers")
    return matrix


def _intrinsics(matrix: np.ndarray, width: int, height: int, source: str, key: str) -> Intrinsics:
    for name, value in (("image_width", width), ("image_height", height)):
        if value <= 0:
            raise ConfigError(source, name, value, "expected a positive number of pixels")
    shown = matrix.ravel().tolist()
    if matrix.shape != (3, 3):
        raise ConfigError(source, key, shown, "expected a 3x3 camera matrix (9 numbers)")
    if not np.all(np.isfinite(matrix)):
        raise ConfigError(source, key, shown, "expected finite numbers")
    fx, fy, cx, cy, skew = matrix[0, 0], matrix[1, 1], matrix[0, 2], matrix[1, 2], matrix[0, 1]
    if fx <= 0 or fy <= 0:
        raise ConfigError(source, key, shown, "expected positive focal lengths fx (row 1) and fy (row 2)")
    if abs(skew) > 1e-6 * fx or matrix[1, 0] or matrix[2, 0] or matrix[2, 1] or not math.isclose(matrix[2, 2], 1.0):
        raise ConfigError(source, key, shown, "expected [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (no skew)")
    if not (0 <= cx <= width and 0 <= cy <= height):
        raise ConfigError(source, key, shown, f"the principal point ({cx:g}, {cy:g}) lies outside the "
                                              f"{width}x{height} image: is the image size right?")
    return Intrinsics(width, height, float(fx), float(fy), float(cx), float(cy))


def _distortion(coefficients: np.ndarray, source: str, key: str) -> np.ndarray:
    flat = np.asarray(coefficients, dtype=np.float64).ravel()
    if flat.size not in OPENCV_DISTORTION_LENGTHS:
        raise ConfigError(source, key, flat.tolist(), "expected 4, 5, 8, 12 or 14 coefficients")
    if not np.all(np.isfinite(flat)):
        raise ConfigError(source, key, flat.tolist(), "expected finite numbers")
    return flat
