#!/usr/bin/env python3
"""Writes the tiny ONNX CNN and golden outputs the Rust inference tests use.

Usage: make_test_onnx.py OUT_DIR   (needs numpy, onnx, onnxruntime)
Model: input [N,3,16,16] → Conv 8×3×3 (pad 1) → Relu → Conv 8×3×3 stride 2
→ Relu → GlobalAveragePool → Flatten ("features", [N,8]) → Gemm ("output", [N,5]).
Dynamic batch, opset 17, weights from a fixed seed. Golden outputs are
onnxruntime's (Python) for a fixed input of batch 3.
"""
import json
import os
import sys

import numpy as np
import onnx
import onnxruntime as ort
from onnx import TensorProto, helper, numpy_helper


def main() -> int:
    out = sys.argv[1]
    os.makedirs(out, exist_ok=True)
    rng = np.random.default_rng(7)
    w1 = rng.normal(0, 0.3, (8, 3, 3, 3)).astype(np.float32)
    b1 = rng.normal(0, 0.1, (8,)).astype(np.float32)
    w2 = rng.normal(0, 0.3, (8, 8, 3, 3)).astype(np.float32)
    b2 = rng.normal(0, 0.1, (8,)).astype(np.float32)
    w3 = rng.normal(0, 0.3, (5, 8)).astype(np.float32)
    b3 = rng.normal(0, 0.1, (5,)).astype(np.float32)
    inits = [numpy_helper.from_array(a, n) for a, n in
             [(w1, "w1"), (b1, "b1"), (w2, "w2"), (b2, "b2"), (w3, "w3"), (b3, "b3")]]
    nodes = [
        helper.make_node("Conv", ["input", "w1", "b1"], ["c1"], pads=[1, 1, 1, 1]),
        helper.make_node("Relu", ["c1"], ["r1"]),
        helper.make_node("Conv", ["r1", "w2", "b2"], ["c2"], pads=[1, 1, 1, 1], strides=[2, 2]),
        helper.make_node("Relu", ["c2"], ["r2"]),
        helper.make_node("GlobalAveragePool", ["r2"], ["g"]),
        helper.make_node("Flatten", ["g"], ["features"]),
        helper.make_node("Gemm", ["features", "w3", "b3"], ["output"], transB=1),
    ]
    graph = helper.make_graph(
        nodes, "tiny_cnn",
        [helper.make_tensor_value_info("input", TensorProto.FLOAT, ["batch", 3, 16, 16])],
        [helper.make_tensor_value_info("features", TensorProto.FLOAT, ["batch", 8]),
         helper.make_tensor_value_info("output", TensorProto.FLOAT, ["batch", 5])],
        inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    path = os.path.join(out, "tiny_cnn.onnx")
    onnx.save(model, path)

    n = 3
    x = (np.sin(np.arange(n * 3 * 16 * 16, dtype=np.float64) * 0.37) * 0.8).astype(np.float32)
    x = x.reshape(n, 3, 16, 16)
    sess = ort.InferenceSession(path, providers=["CPUExecutionProvider"])
    feats, outs = sess.run(["features", "output"], {"input": x})
    golden = {
        "about": "onnxruntime (Python) outputs of tiny_cnn.onnx for input[i] = 0.8*sin(0.37*i), shape [3,3,16,16]",
        "onnxruntime_version": ort.__version__,
        "input_shape": [n, 3, 16, 16],
        "features": feats.ravel().tolist(),
        "output": outs.ravel().tolist(),
    }
    json.dump(golden, open(os.path.join(out, "tiny_cnn_golden.json"), "w"), indent=1)
    write_tiny_depth(out, rng)
    write_tiny_pose(out, rng)
    return 0


CATEGORIES = ["aeroplane", "bicycle", "boat", "bottle", "bus", "car", "chair",
              "diningtable", "motorbike", "sofa", "train", "tvmonitor"]


def write_tiny_pose(out, rng):
    """An untrained pose network with the shipped models' I/O: input
    [N,3,64,64] → "pose" [N,13,19] (sigmoid, so corners land inside the crop)
    and "descriptor" [N,32], plus its model card. For CLI/pipeline tests."""
    w1 = rng.normal(0, 0.3, (8, 3, 5, 5)).astype(np.float32)
    b1 = rng.normal(0, 0.1, (8,)).astype(np.float32)
    w2 = rng.normal(0, 0.05, (32, 8 * 16 * 16)).astype(np.float32)
    b2 = rng.normal(0, 0.1, (32,)).astype(np.float32)
    w3 = rng.normal(0, 0.3, (13 * 19, 32)).astype(np.float32)
    b3 = rng.normal(0, 0.1, (13 * 19,)).astype(np.float32)
    shape = np.array([-1, 13, 19], dtype=np.int64)
    inits = [numpy_helper.from_array(a, n) for a, n in
             [(w1, "w1"), (b1, "b1"), (w2, "w2"), (b2, "b2"), (w3, "w3"), (b3, "b3"),
              (shape, "shape")]]
    nodes = [
        helper.make_node("Conv", ["input", "w1", "b1"], ["c1"], pads=[2, 2, 2, 2], strides=[2, 2]),
        helper.make_node("Relu", ["c1"], ["r1"]),
        helper.make_node("AveragePool", ["r1"], ["p"], kernel_shape=[2, 2], strides=[2, 2]),
        helper.make_node("Flatten", ["p"], ["f"]),
        helper.make_node("Gemm", ["f", "w2", "b2"], ["descriptor"], transB=1),
        helper.make_node("Relu", ["descriptor"], ["d"]),
        helper.make_node("Gemm", ["d", "w3", "b3"], ["h"], transB=1),
        helper.make_node("Sigmoid", ["h"], ["hs"]),
        helper.make_node("Reshape", ["hs", "shape"], ["pose"]),
    ]
    graph = helper.make_graph(
        nodes, "tiny_pose",
        [helper.make_tensor_value_info("input", TensorProto.FLOAT, ["batch", 3, 64, 64])],
        [helper.make_tensor_value_info("pose", TensorProto.FLOAT, ["batch", 13, 19]),
         helper.make_tensor_value_info("descriptor", TensorProto.FLOAT, ["batch", 32])],
        inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, os.path.join(out, "tiny_pose.onnx"))
    card = {
        "kind": "pose", "input_size": 64, "channels": "rgb",
        "mean": [0.485, 0.456, 0.406], "std": [0.229, 0.224, 0.225],
        "descriptor_dim": 32, "categories": CATEGORIES,
        "outputs": {"pose": "[N, 13, 19] (untrained: random weights, for CLI tests)",
                    "descriptor": "[N, 32]"},
        "training": {"note": "none: weights drawn from a fixed seed by tools/make_test_onnx.py"},
        "validation": {},
    }
    json.dump(card, open(os.path.join(out, "tiny_pose.json"), "w"), indent=1)


def write_tiny_depth(out, rng):
    """An untrained depth-descriptor network with the shipped models' I/O:
    input [N,1,64,64] → "descriptor" [N,32], plus its model card. Real ONNX
    inference for pipeline tests (build-index), not a trained model."""
    w1 = rng.normal(0, 0.3, (8, 1, 5, 5)).astype(np.float32)
    b1 = rng.normal(0, 0.1, (8,)).astype(np.float32)
    w2 = rng.normal(0, 0.2, (16, 8, 3, 3)).astype(np.float32)
    b2 = rng.normal(0, 0.1, (16,)).astype(np.float32)
    w3 = rng.normal(0, 0.1, (32, 16 * 8 * 8)).astype(np.float32)
    b3 = rng.normal(0, 0.1, (32,)).astype(np.float32)
    inits = [numpy_helper.from_array(a, n) for a, n in
             [(w1, "w1"), (b1, "b1"), (w2, "w2"), (b2, "b2"), (w3, "w3"), (b3, "b3")]]
    nodes = [
        helper.make_node("Conv", ["input", "w1", "b1"], ["c1"], pads=[2, 2, 2, 2], strides=[2, 2]),
        helper.make_node("Relu", ["c1"], ["r1"]),
        helper.make_node("Conv", ["r1", "w2", "b2"], ["c2"], pads=[1, 1, 1, 1], strides=[2, 2]),
        helper.make_node("Relu", ["c2"], ["r2"]),
        helper.make_node("AveragePool", ["r2"], ["p"], kernel_shape=[2, 2], strides=[2, 2]),
        helper.make_node("Flatten", ["p"], ["f"]),
        helper.make_node("Gemm", ["f", "w3", "b3"], ["descriptor"], transB=1),
    ]
    graph = helper.make_graph(
        nodes, "tiny_depth",
        [helper.make_tensor_value_info("input", TensorProto.FLOAT, ["batch", 1, 64, 64])],
        [helper.make_tensor_value_info("descriptor", TensorProto.FLOAT, ["batch", 32])],
        inits)
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    model.ir_version = 8
    onnx.checker.check_model(model)
    onnx.save(model, os.path.join(out, "tiny_depth.onnx"))
    card = {
        "kind": "depth", "input_size": 64, "channels": "depth", "mean": [], "std": [],
        "depth": {"offset": 3.0, "scale": 0.5, "background": 2.0},
        "descriptor_dim": 32, "categories": [],
        "outputs": {"descriptor": "[N, 32] (untrained: random weights, for pipeline tests)"},
        "training": {"note": "none: weights drawn from a fixed seed by tools/make_test_onnx.py"},
        "validation": {},
    }
    json.dump(card, open(os.path.join(out, "tiny_depth.json"), "w"), indent=1)


if __name__ == "__main__":
    sys.exit(main())
