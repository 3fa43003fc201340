"""Depth and normal sources: the frame's own depth, and ONNX networks (tiny real models built here, whose output is
a known function of their input, so every conversion can be checked exactly)."""

from __future__ import annotations

import math

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper

from agent.config import MonocularDepthConfig
from agent.perception.depth import FrameDepth, OnnxMonocularDepth, OnnxNormals
from agent.perception.models import ModelError
from agent.kernel.interfaces import Frame, Intrinsics

INTR = Intrinsics.from_fov(64, 48, math.radians(60))


def _frame(color: np.ndarray, depth=None, normals=None) -> Frame:
    return Frame(color, Intrinsics.from_fov(color.shape[1], color.shape[0], math.radians(60)), 0.0, depth, normals)


def _model(path, nodes, out_shape, in_shape=("n", 3, "h", "w"), initializers=()):
    x = helper.make_tensor_value_info("x", TensorProto.FLOAT, list(in_shape))
    y = helper.make_tensor_value_info("y", TensorProto.FLOAT, list(out_shape))
    graph = helper.make_graph(nodes, "g", [x], [y], initializer=list(initializers))
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), str(path))
    return path


def _red_channel_model(path, in_shape=("n", 3, "h", "w")):
    """y = x[:, 0:1]: the (normalised) red channel, N x 1 x H x W."""
    starts = helper.make_tensor("starts", TensorProto.INT64, [1], [0])
    ends = helper.make_tensor("ends", TensorProto.INT64, [1], [1])
    axes = helper.make_tensor("axes", TensorProto.INT64, [1], [1])
    return _model(path, [helper.make_node("Slice", ["x", "starts", "ends", "axes"], ["y"])], ["n", 1, "h", "w"],
                  in_shape, [starts, ends, axes])


def _identity_model(path):
    """y = x: the normalised RGB image as a 3-channel map."""
    return _model(path, [helper.make_node("Identity", ["x"], ["y"])], ["n", 3, "h", "w"])


def _halves(left_bgr, right_bgr, h=48, w=64) -> np.ndarray:
    img = np.zeros((h, w, 3), np.uint8)
    img[:, : w // 2] = left_bgr
    img[:, w // 2:] = right_bgr
    return img


def _net_value(red: int, mean=0.5, std=0.5) -> float:
    """What the red-channel model outputs for a red level (RGB in [0, 1], minus mean, over std)."""
    return (red / 255.0 - mean) / std


# --- the frame's own depth --------------------------------------------------------------------------------------

def test_frame_depth_is_passed_through_as_float32():
    depth = np.full((48, 64), 3.5)
    d = FrameDepth("stereo").depth(_frame(np.zeros((48, 64, 3), np.uint8), depth))
    assert d.dtype == np.float32 and np.all(d == 3.5)


def test_frame_without_depth_is_a_clear_error():
    with pytest.raises(ValueError, match="carries no depth.*monocular"):
        FrameDepth("stereo").depth(_frame(np.zeros((48, 64, 3), np.uint8)))
    with pytest.raises(ValueError, match="depth is 10x10 but the colour image is 64x48"):
        FrameDepth().depth(_frame(np.zeros((48, 64, 3), np.uint8), np.ones((10, 10))))


# --- monocular depth networks ---------------------------------------------------------------------------------------

@pytest.fixture
def red_model(tmp_path):
    return _red_channel_model(tmp_path / "red.onnx")


def test_normalised_output_times_m(red_model):
    # the net's output for red 191 is (191/255 - 0.5)/0.5 = 0.498; for red 25 it is negative and clips to 0
    est = OnnxMonocularDepth(red_model, "normalized", scale_m=19.2, input_width=32, input_height=32)
    d = est.depth(_frame(_halves((0, 0, 191), (0, 0, 25))))
    assert d.shape == (48, 64) and d.dtype == np.float32
    assert d[:, :28] == pytest.approx(_net_value(191) * 19.2, abs=1e-4)
    assert np.all(d[:, 36:] == 0.0)


def test_metric_output_is_metres_and_non_positive_is_no_return(red_model):
    est = OnnxMonocularDepth(red_model, "metric", input_width=32, input_height=32)
    d = est.depth(_frame(_halves((0, 0, 230), (0, 0, 50))))
    assert d[:, :28] == pytest.approx(_net_value(230), abs=1e-4)
    assert np.all(np.isnan(d[:, 36:]))


def test_inverse_relative_output_with_calibration(red_model):
    # metres = 1 / (scale * out + shift); out = 0.8 -> 1 / (2 * 0.8 + 0.1)
    est = OnnxMonocularDepth(red_model, "inverse_relative", inverse_scale=2.0, inverse_shift=0.1, input_width=32,
                             input_height=32)
    red = int(round((0.8 * 0.5 + 0.5) * 255))
    d = est.depth(_frame(_halves((0, 0, red), (0, 0, 0))))
    assert d[:, :28] == pytest.approx(1.0 / (2.0 * _net_value(red) + 0.1), rel=1e-4)
    assert np.all(np.isinf(d[:, 36:]))  # 2 * (-1) + 0.1 < 0: no depth there


def test_input_is_rgb_normalised_with_the_configured_mean_and_std(red_model):
    cfg = MonocularDepthConfig(model="red.onnx", output="metric", input_width=32, input_height=32,
                               input_mean=(0.485, 0.456, 0.406), input_std=(0.229, 0.224, 0.225))
    est = OnnxMonocularDepth.from_config(cfg, red_model)
    d = est.depth(_frame(np.full((48, 64, 3), (10, 20, 250), np.uint8)))  # BGR: red is 250
    assert d == pytest.approx(np.full((48, 64), _net_value(250, 0.485, 0.229)), abs=1e-4)


def test_output_is_resized_back_to_the_frame(red_model):
    est = OnnxMonocularDepth(red_model, "metric", input_width=16, input_height=16)
    img = np.zeros((120, 200, 3), np.uint8)
    img[:, :, 2] = 255
    d = est.depth(_frame(img))
    assert d.shape == (120, 200)
    assert np.allclose(d, 1.0, atol=1e-5)


def test_a_fixed_input_size_must_match_the_config(tmp_path):
    path = _red_channel_model(tmp_path / "fixed.onnx", in_shape=(1, 3, 24, 40))
    assert OnnxMonocularDepth(path, "metric", input_width=40, input_height=24).depth(
        _frame(np.zeros((48, 64, 3), np.uint8))).shape == (48, 64)
    with pytest.raises(ModelError, match="takes 40x24 images but the config says 32x32"):
        OnnxMonocularDepth(path, "metric", input_width=32, input_height=32)


def test_a_corrupt_or_missing_model_is_a_clear_error(tmp_path):
    bad = tmp_path / "depth.onnx"
    bad.write_bytes(b"this is not onnx" * 20)
    with pytest.raises(ModelError, match=r"monocular depth model .*depth\.onnx: not a usable ONNX model"):
        OnnxMonocularDepth(bad)
    with pytest.raises(ModelError, match="file not found"):
        OnnxMonocularDepth(tmp_path / "absent.onnx")


def test_an_output_that_is_not_a_depth_map_is_refused(tmp_path):
    path = _identity_model(tmp_path / "rgb.onnx")  # 3 channels: not a depth map
    est = OnnxMonocularDepth(path, "metric", input_width=32, input_height=32)
    with pytest.raises(ModelError, match=r"output of shape \[1, 3, 32, 32\] is not a single map"):
        est.depth(_frame(np.zeros((48, 64, 3), np.uint8)))


def test_unknown_output_kind_is_refused(red_model):
    with pytest.raises(ValueError, match="expected metric, normalized or inverse_relative"):
        OnnxMonocularDepth(red_model, "disparity")


# --- normal networks ---------------------------------------------------------------------------------------------

def test_normal_network_output_is_renormalised_per_pixel(tmp_path):
    est = OnnxNormals(_identity_model(tmp_path / "n.onnx"), input_width=32, input_height=32)
    # BGR (255, 128, 0) -> RGB (0, 128, 255) -> [-1, 1]: (-1, 0.0039, 1)
    img = _halves((255, 128, 0), (128, 128, 128))
    n = est.normals(_frame(img))
    assert n.shape == (48, 64, 3)
    v = np.array([-1.0, 128 / 127.5 - 1.0, 1.0])
    assert n[5, 5] == pytest.approx(v / np.linalg.norm(v), abs=1e-4)
    # grey 128 is almost exactly 0 in every channel: still a direction; exact zeros are not
    assert n[5, 60] == pytest.approx(np.ones(3) / math.sqrt(3), abs=1e-3)
    zero = OnnxNormals(_model(tmp_path / "z.onnx", [helper.make_node("Sub", ["x", "x"], ["y"])],
                              ["n", 3, "h", "w"]), input_width=32, input_height=32)
    assert np.all(np.isnan(zero.normals(_frame(img))))


def test_a_normal_network_with_one_channel_is_refused(tmp_path):
    est = OnnxNormals(_red_channel_model(tmp_path / "one.onnx"), input_width=32, input_height=32)
    with pytest.raises(ModelError, match="3-channel map"):
        est.normals(_frame(np.zeros((48, 64, 3), np.uint8)))


def test_a_colourless_frame_is_refused(red_model):
    est = OnnxMonocularDepth(red_model, "metric", input_width=32, input_height=32)
    with pytest.raises(ValueError, match="H x W x 3"):
        est.depth(Frame(np.zeros((48, 64), np.uint8), INTR, 0.0))
