"""Tiny ONNX models built with onnx.helper, for the real onnxruntime loading and inference paths."""

from __future__ import annotations

from pathlib import Path

import onnx
from onnx import TensorProto, helper


def constant_depth_model(path: Path, value: float) -> None:
    """A 1x1 convolution with zero weights and bias `value`: N x 3 x H x W in, N x 1 x H x W of `value` out."""
    weights = helper.make_tensor("w", TensorProto.FLOAT, [1, 3, 1, 1], [0.0, 0.0, 0.0])
    bias = helper.make_tensor("b", TensorProto.FLOAT, [1], [value])
    node = helper.make_node("Conv", ["image", "w", "b"], ["depth"])
    graph = helper.make_graph([node], "constant_depth",
                              [helper.make_tensor_value_info("image", TensorProto.FLOAT, [1, 3, 256, 256])],
                              [helper.make_tensor_value_info("depth", TensorProto.FLOAT, [1, 1, 256, 256])],
                              initializer=[weights, bias])
    onnx.save(helper.make_model(graph, opset_imports=[helper.make_opsetid("", 13)]), str(path))
