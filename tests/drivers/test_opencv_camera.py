"""OpenCVCamera on real cv2.VideoCapture replays (an MJPG video and a PNG sequence written here), a stand-in
capture for a device that drops out, and the calibration file reader."""

from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from agent.kernel.clock import SimClock
from drivers.cameras.opencv_config import OpenCVCameraConfig
from agent.kernel.config_error import ConfigError
from drivers.cameras.calibration import load_calibration
from drivers.cameras.opencv import OpenCVCamera
from agent.kernel.interfaces import DeviceError, Intrinsics

W, H = 64, 48
SMALL = Intrinsics(W, H, 60.0, 60.0, 31.5, 23.5)
LEVELS = [20, 60, 100, 140, 180, 220]


def _write_video(path: Path) -> None:
    writer = cv2.VideoWriter(str(path), cv2.VideoWriter_fourcc(*"MJPG"), 30.0, (W, H))
    assert writer.isOpened(), "this OpenCV build cannot write MJPG .avi"
    for level in LEVELS:
        writer.write(np.full((H, W, 3), level, np.uint8))
    writer.release()


def test_replays_a_video_file_in_order_stamped_by_the_clock_and_loops_at_its_end(tmp_path):
    video = tmp_path / "walk.avi"
    _write_video(video)
    clock = SimClock(100.0)
    with OpenCVCamera(str(video), W, H, intrinsics=SMALL, clock=clock) as cam:
        frames = []
        for _ in LEVELS:
            clock.sleep(0.5)
            frames.append(cam.read())
        looped = cam.read()
    assert [f.color.shape for f in frames] == [(H, W, 3)] * len(LEVELS)
    assert all(f.color.dtype == np.uint8 for f in frames)
    assert [f.color.mean() for f in frames] == pytest.approx(LEVELS, abs=4)  # MJPG is lossy
    assert looped.color.mean() == pytest.approx(LEVELS[0], abs=4)
    assert frames[0].stamp_s == 100.0  # the first frame was taken at connect
    assert [f.stamp_s for f in frames[1:]] == pytest.approx([101.0, 101.5, 102.0, 102.5, 103.0])
    assert frames[0].intrinsics == SMALL


def test_replays_an_image_sequence_exactly_and_makes_grey_images_bgr(tmp_path):
    rng = np.random.default_rng(3)
    images = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(3)]
    grey = rng.integers(0, 256, (H, W), dtype=np.uint8)
    for i, image in enumerate(images):
        cv2.imwrite(str(tmp_path / f"img_{i:03d}.png"), image)
    cv2.imwrite(str(tmp_path / "img_003.png"), grey)
    with OpenCVCamera(str(tmp_path / "img_%03d.png"), W, H, intrinsics=SMALL, clock=SimClock()) as cam:
        read = [cam.read().color for _ in range(4)]
    for got, want in zip(read, images):
        np.testing.assert_array_equal(got, want)
    np.testing.assert_array_equal(read[3], np.dstack([grey] * 3))


def test_a_frame_size_other_than_the_calibrated_one_is_a_clear_error(tmp_path):
    video = tmp_path / "small.avi"
    _write_video(video)
    cam = OpenCVCamera(str(video), 640, 480, intrinsics=Intrinsics.from_fov(640, 480, math.radians(60)))
    with pytest.raises(DeviceError, match=rf"{video} delivers 64x48 frames, but 640x480 was asked for"):
        cam.connect()


def test_a_device_that_does_not_open_is_a_clear_error(tmp_path):
    with pytest.raises(DeviceError, match="cannot be opened"):
        OpenCVCamera(str(tmp_path / "none.avi"), W, H, intrinsics=SMALL).connect()
    with pytest.raises(DeviceError, match="not connected"):
        OpenCVCamera(0, W, H, intrinsics=SMALL).read()


class _Capture:
    """Stands in for a USB camera: delivers `frames` frames, then its reads fail (the cable came out)."""

    def __init__(self, frames: int, opens: bool = True) -> None:
        self.frames, self.opens = frames, opens
        self.requested: dict[int, float] = {}

    def isOpened(self) -> bool:  # noqa: N802 - cv2.VideoCapture's name
        return self.opens

    def set(self, prop: int, value: float) -> bool:
        self.requested[prop] = value
        return True

    def read(self):
        if self.frames <= 0:
            return False, None
        self.frames -= 1
        return True, np.full((H, W, 3), 7, np.uint8)

    def release(self) -> None:
        self.opens = False


def test_a_dropped_device_is_reopened_until_the_timeout_then_reported():
    clock = SimClock()
    opened: list[_Capture] = []

    def factory(device):
        opened.append(_Capture(frames=2 if not opened else 0, opens=not opened))
        return opened[-1]

    with OpenCVCamera(2, W, H, intrinsics=SMALL, reconnect_timeout_s=2.0, clock=clock,
                      capture_factory=factory) as cam:
        cam.read()
        cam.read()
        with pytest.raises(DeviceError, match=r"camera 2 stopped delivering frames .* within 2 s; check the cable"):
            cam.read()
    assert clock.now() == pytest.approx(2.0, abs=0.11)
    assert len(opened) == pytest.approx(2.0 / 0.1 + 2, abs=1)  # one reopen every 0.1 s of the clock
    assert opened[0].requested == {cv2.CAP_PROP_FRAME_WIDTH: W, cv2.CAP_PROP_FRAME_HEIGHT: H,
                                   cv2.CAP_PROP_FPS: 30.0}


def test_a_device_that_comes_back_in_time_delivers_again():
    clock = SimClock()
    calls = []

    def factory(device):
        calls.append(clock.now())
        works = len(calls) == 1 or clock.now() >= 0.5  # the cable is plugged back in after half a second
        return _Capture(frames=1 if works else 0, opens=works)

    with OpenCVCamera("/dev/video0", W, H, intrinsics=SMALL, clock=clock, capture_factory=factory) as cam:
        cam.read()
        frame = cam.read()
    assert frame.color.shape == (H, W, 3) and frame.stamp_s >= 0.5


# -- calibration files ---------------------------------------------------------------------------------------------

K = np.array([[512.5, 0.0, 320.25], [0.0, 514.0, 239.75], [0.0, 0.0, 1.0]])
D = np.array([-0.28, 0.09, 0.001, -0.002, 0.0])


def _opencv_file(path: Path, matrix=K, distortion=D, width=640) -> Path:
    storage = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    storage.write("image_width", width)
    storage.write("image_height", 480)
    storage.write("camera_matrix", matrix)
    storage.write("distortion_coefficients", distortion.reshape(1, -1))
    storage.release()
    return path


ROS = """image_width: 640
image_height: 480
camera_name: front
camera_matrix:
  rows: 3
  cols: 3
  data: [512.5, 0.0, 320.25, 0.0, 514.0, 239.75, 0.0, 0.0, 1.0]
distortion_model: {model}
distortion_coefficients:
  rows: 1
  cols: 5
  data: [-0.28, 0.09, 0.001, -0.002, 0.0]
rectification_matrix: {{rows: 3, cols: 3, data: [1, 0, 0, 0, 1, 0, 0, 0, 1]}}
projection_matrix: {{rows: 3, cols: 4, data: [512.5, 0, 320.25, 0, 0, 514.0, 239.75, 0, 0, 0, 1, 0]}}
"""

EXPECTED = Intrinsics(640, 480, 512.5, 514.0, 320.25, 239.75)


def test_reads_an_opencv_filestorage_calibration(tmp_path):
    intrinsics, distortion = load_calibration(_opencv_file(tmp_path / "cam.yaml"))
    assert intrinsics == EXPECTED
    np.testing.assert_allclose(distortion, D)


def test_reads_an_opencv_1_0_header_as_older_opencv_wrote_it(tmp_path):
    path = _opencv_file(tmp_path / "cam.yaml")
    text = path.read_text().splitlines()
    path.write_text("\n".join(["%YAML:1.0"] + text[1:]) + "\n")
    assert load_calibration(path)[0] == EXPECTED


def test_reads_a_ros_camera_info_calibration(tmp_path):
    path = tmp_path / "front.yaml"
    path.write_text(ROS.format(model="plumb_bob"))
    intrinsics, distortion = load_calibration(path)
    assert intrinsics == EXPECTED
    np.testing.assert_allclose(distortion, D)


def test_calibration_errors_name_the_file_and_the_key(tmp_path):
    ros = tmp_path / "fisheye.yaml"
    ros.write_text(ROS.format(model="equidistant"))
    with pytest.raises(ConfigError, match=rf"{ros}: distortion_model = 'equidistant'"):
        load_calibration(ros)
    ros.write_text(ROS.format(model="plumb_bob").replace("image_height: 480\n", ""))
    with pytest.raises(ConfigError, match=rf"{ros}: image_height: missing key"):
        load_calibration(ros)
    ros.write_text(ROS.format(model="plumb_bob").replace("0.0, 0.0, 1.0]", "0.0, 1.0]"))
    with pytest.raises(ConfigError, match=r"camera_matrix.data = .*rows x cols = 3 x 3"):
        load_calibration(ros)
    skewed = _opencv_file(tmp_path / "skew.yaml", matrix=K + np.array([[0, 3.0, 0], [0, 0, 0], [0, 0, 0]]))
    with pytest.raises(ConfigError, match=rf"{skewed}: camera_matrix = .*no skew"):
        load_calibration(skewed)
    wrong_size = _opencv_file(tmp_path / "size.yaml", width=320)
    with pytest.raises(ConfigError, match="principal point .* outside the 320x480 image"):
        load_calibration(wrong_size)
    with pytest.raises(ConfigError, match="calibration file not found"):
        load_calibration(tmp_path / "missing.yaml")
    broken = tmp_path / "broken.yaml"
    broken.write_text("%YAML:1.0\n---\ncamera_matrix: !!opencv-matrix\n  rows: 3\n  cols: [\n")
    with pytest.raises(ConfigError, match=rf"{broken}: not a valid OpenCV FileStorage YAML"):
        load_calibration(broken)


def test_the_calibrated_distortion_is_removed_from_every_frame(tmp_path):
    k = np.array([[100.0, 0.0, 80.0], [0.0, 100.0, 60.0], [0.0, 0.0, 1.0]])
    d = np.array([-0.3, 0.08, 0.0, 0.0, 0.0])
    storage = cv2.FileStorage(str(tmp_path / "cal.yaml"), cv2.FILE_STORAGE_WRITE)
    for key, value in (("image_width", 160), ("image_height", 120), ("camera_matrix", k),
                       ("distortion_coefficients", d)):
        storage.write(key, value)
    storage.release()
    # a point at normalised (0.5, 0.3): the pinhole image has it at (130, 90); the lens moves it inward
    (u, v), = cv2.projectPoints(np.array([[0.5, 0.3, 1.0]]), np.zeros(3), np.zeros(3), k, d)[0][:, 0]
    assert math.hypot(u - 130, v - 90) > 5
    image = np.zeros((120, 160, 3), np.uint8)
    cv2.circle(image, (round(u), round(v)), 2, (255, 255, 255), -1)
    cv2.imwrite(str(tmp_path / "dot_000.png"), image)
    with OpenCVCamera(str(tmp_path / "dot_%03d.png"), 160, 120, calibration_file=tmp_path / "cal.yaml") as cam:
        frame = cam.read()
    ys, xs = np.nonzero(frame.color[:, :, 0] > 128)
    assert (xs.mean(), ys.mean()) == pytest.approx((130 + (round(u) - u), 90 + (round(v) - v)), abs=1.0)


def test_from_config_reads_intrinsics_calibration_or_field_of_view(tmp_path):
    _opencv_file(tmp_path / "cam.yaml")
    cam = OpenCVCamera.from_config(OpenCVCameraConfig(driver="opencv", width=640, height=480, device="1",
                                                calibration_file="cam.yaml"), tmp_path)
    assert cam.device == 1 and cam.intrinsics == EXPECTED
    cam = OpenCVCamera.from_config(OpenCVCameraConfig(driver="opencv", width=640, height=480, hfov_deg=90.0), tmp_path)
    assert cam.intrinsics.fx == pytest.approx(320.0)
    cam = OpenCVCamera.from_config(OpenCVCameraConfig(driver="opencv", width=640, height=480, fx=500.0, fy=501.0,
                                                cx=320.0, cy=240.0, device="/dev/video2"), tmp_path)
    assert cam.device == "/dev/video2" and cam.intrinsics == Intrinsics(640, 480, 500.0, 501.0, 320.0, 240.0)
    with pytest.raises(ValueError, match="calibration .* is for 640x480 images, but 320x240 was asked for"):
        OpenCVCamera.from_config(OpenCVCameraConfig(driver="opencv", width=320, height=240, calibration_file="cam.yaml"),
                                 tmp_path)
