"""The OAK driver's host side with real depthai objects (ImgFrame, MessageQueue, CalibrationHandler), no device."""

from __future__ import annotations

import datetime
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from agent.kernel.clock import SimClock
from drivers.cameras.oak_config import OakCameraConfig
from drivers.cameras.oak import (OakCamera, OakStreams, TimestampPairing, color_to_bgr, depth_to_metres,
                                 intrinsics_from_calibration)
from agent.kernel.interfaces import DeviceError, Intrinsics

dai = pytest.importorskip("depthai")

W, H = 8, 6
INTRINSICS = Intrinsics(W, H, 7.0, 7.0, 3.5, 2.5)


def _img_frame(data: np.ndarray, kind, width: int, height: int, stamp_s: float = 0.0):
    frame = dai.ImgFrame()
    frame.setData(np.ascontiguousarray(data).view(np.uint8).ravel())
    frame.setWidth(width)
    frame.setHeight(height)
    frame.setType(kind)
    frame.setTimestamp(datetime.timedelta(seconds=stamp_s))
    return frame


def _color(level: int, stamp_s: float):
    return _img_frame(np.full((H, W, 3), level, np.uint8), dai.ImgFrame.Type.BGR888i, W, H, stamp_s)


def _depth(millimetres: int, stamp_s: float):
    return _img_frame(np.full((H, W), millimetres, np.uint16), dai.ImgFrame.Type.RAW16, W, H, stamp_s)


def test_a_bgr_frame_comes_out_unchanged():
    image = np.random.default_rng(1).integers(0, 256, (H, W, 3), dtype=np.uint8)
    out = color_to_bgr(_img_frame(image, dai.ImgFrame.Type.BGR888i, W, H))
    assert out.dtype == np.uint8
    np.testing.assert_array_equal(out, image)


def test_an_nv12_frame_becomes_bgr():
    # 2x2 blocks of one colour, so 4:2:0 chroma subsampling loses nothing but rounding
    blocks = np.random.default_rng(2).integers(30, 220, (H // 2, W // 2, 3), dtype=np.uint8)
    image = blocks.repeat(2, axis=0).repeat(2, axis=1)
    i420 = cv2.cvtColor(image, cv2.COLOR_BGR2YUV_I420).ravel()  # Y plane, then U plane, then V plane
    y, u, v = i420[:W * H], i420[W * H:W * H * 5 // 4], i420[W * H * 5 // 4:]
    nv12 = np.concatenate([y, np.stack([u, v], axis=1).ravel()])  # NV12: Y plane, then interleaved U V
    out = color_to_bgr(_img_frame(nv12, dai.ImgFrame.Type.NV12, W, H))
    assert out.shape == (H, W, 3)
    assert np.abs(out.astype(int) - image.astype(int)).max() <= 4


def test_depth_millimetres_become_metres_with_inf_for_no_return():
    mm = np.array([[0, 1000, 2500], [65535, 1, 0]], np.uint16)
    depth = depth_to_metres(_img_frame(mm, dai.ImgFrame.Type.RAW16, 3, 2))
    assert depth.dtype == np.float32
    np.testing.assert_array_equal(depth, np.array([[np.inf, 1.0, 2.5], [65.535, 0.001, np.inf]], np.float32))


def test_a_depth_frame_of_another_type_is_refused():
    with pytest.raises(DeviceError, match="GRAY8, expected RAW16"):
        depth_to_metres(_img_frame(np.zeros((H, W), np.uint8), dai.ImgFrame.Type.GRAY8, W, H))


def _queues():
    return dai.MessageQueue("color", 8, False), dai.MessageQueue("depth", 8, False)


def test_colour_is_paired_with_the_nearest_depth_in_time_and_stale_frames_are_dropped():
    clock = SimClock(50.0)
    color_q, depth_q = _queues()
    streams = OakStreams(color_q, depth_q, INTRINSICS, clock, pair_tolerance_s=1 / 60)
    for level, t in ((10, 1.000), (20, 1.033), (30, 1.066)):
        color_q.send(_color(level, t))
    for mm, t in ((1005, 1.005), (1040, 1.040)):
        depth_q.send(_depth(mm, t))
    # 1.066 has no depth within 1/60 s yet; 1.033 pairs with 1.040; 1.000 and 1.005 are older: dropped
    frame = streams.read()
    assert frame.color[0, 0, 0] == 20 and frame.depth_m[0, 0] == pytest.approx(1.040)
    assert frame.stamp_s == 50.0 and frame.intrinsics == INTRINSICS
    depth_q.send(_depth(1070, 1.070))
    frame = streams.read()
    assert frame.color[0, 0, 0] == 30 and frame.depth_m[0, 0] == pytest.approx(1.070)


def test_frames_that_can_never_pair_are_dropped():
    pairing = TimestampPairing(tolerance_s=0.01)
    pairing.add([_color(1, 1.0), _color(2, 1.1)], [_depth(1500, 1.5)])
    assert pairing.pop() is None  # both colour frames are too old for any future depth
    pairing.add([_color(3, 1.502)], [])
    color, depth = pairing.pop()
    assert color.getCvFrame()[0, 0, 0] == 3 and depth.getFrame()[0, 0] == 1500


def test_a_stream_that_stops_is_a_clear_error_after_the_timeout():
    clock = SimClock()
    color_q, depth_q = _queues()
    streams = OakStreams(color_q, depth_q, INTRINSICS, clock, pair_tolerance_s=0.01, frame_timeout_s=1.0)
    color_q.send(_color(10, 1.0))  # colour keeps coming, depth does not
    with pytest.raises(DeviceError, match="OAK stopped delivering colour and depth .* 1 s; check the USB cable"):
        streams.read()
    assert clock.now() == pytest.approx(1.0, abs=0.01)


def test_colour_only_takes_the_newest_frame():
    color_q, _ = _queues()
    streams = OakStreams(color_q, None, INTRINSICS, SimClock(), pair_tolerance_s=0.01)
    for level in (10, 20, 30):
        color_q.send(_color(level, level / 100))
    frame = streams.read()
    assert frame.color[0, 0, 0] == 30 and frame.depth_m is None


def test_frames_of_the_wrong_size_are_refused():
    color_q, depth_q = _queues()
    streams = OakStreams(color_q, depth_q, INTRINSICS, SimClock(), pair_tolerance_s=0.01)
    color_q.send(_color(10, 1.0))
    depth_q.send(_img_frame(np.zeros((3, 4), np.uint16), dai.ImgFrame.Type.RAW16, 4, 3, 1.0))
    with pytest.raises(DeviceError, match="depth frame is 4x3, not aligned to the 8x6 colour image"):
        streams.read()


def test_a_closed_queue_means_the_device_stopped():
    color_q, depth_q = _queues()
    streams = OakStreams(color_q, depth_q, INTRINSICS, SimClock(), pair_tolerance_s=0.01)
    color_q.close()
    with pytest.raises(DeviceError, match="the device stopped"):
        streams.read()


def test_intrinsics_are_scaled_from_the_factory_calibration():
    calibration = dai.CalibrationHandler()
    k = [[1000.0, 0.0, 650.0], [0.0, 1002.0, 470.0], [0.0, 0.0, 1.0]]
    calibration.setCameraIntrinsics(dai.CameraBoardSocket.CAM_A, k, 1280, 960)
    got = intrinsics_from_calibration(calibration, 640, 480)
    assert (got.width, got.height) == (640, 480)
    assert (got.fx, got.fy, got.cx, got.cy) == pytest.approx((500.0, 501.0, 325.0, 235.0), abs=1e-3)
    with pytest.raises(DeviceError, match="no usable factory calibration for the colour camera CAM_A"):
        intrinsics_from_calibration(dai.CalibrationHandler(), 640, 480)


def test_connect_without_a_device_is_a_clear_error():
    if dai.Device.getAllAvailableDevices():
        pytest.skip("an OAK is attached")
    camera = OakCamera(640, 480, 30.0, stereo=True, clock=SimClock())
    with pytest.raises(DeviceError, match="no OAK device found; check USB"):
        camera.connect()
    with pytest.raises(DeviceError, match="not connected"):
        camera.read()


def test_without_depthai_the_message_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "depthai", None)
    with pytest.raises(DeviceError, match=r"needs the 'oak' extra: pip install -e '\.\[oak\]'"):
        OakCamera(640, 480).connect()


def test_from_config():
    camera = OakCamera.from_config(OakCameraConfig(driver="oak", width=640, height=400, fps=15.0), stereo=False)
    assert (camera.width, camera.height, camera.fps, camera.stereo) == (640, 400, 15.0, False)
    with pytest.raises(TypeError, match="fx"):  # the OAK reads its intrinsics from the device: no such key
        OakCameraConfig(driver="oak", width=640, height=480, fx=1.0, fy=1.0, cx=1.0, cy=1.0)


def test_depthais_start_up_warnings_do_not_reach_stdout():
    code = ("import sys; from drivers.cameras.oak import import_depthai; import_depthai(); "
            "sys.stdout.write('only this')")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                          cwd=Path(__file__).resolve().parents[2])
    assert done.returncode == 0, done.stderr
    assert done.stdout == "only this"
