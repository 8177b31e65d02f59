"""The EfficientNet-Lite0 backbone: shapes, ImageNet weights loaded by name, a
mismatched file refused, ONNX export equal to PyTorch, and the ResNet default unchanged."""

import argparse

import numpy as np
import pytest
import torch

from tools.train import HEAD_OUTPUTS, NUM_HEADS, train
from tools.train.export import export_onnx, run_onnx
from tools.train.models import DepthNet, EffLiteBackbone, NetConfig, PoseNet


def _lite(size=64):
    return NetConfig(size, 16, 18, 128, arch="effnet-lite0")


def test_shapes_and_parameter_count():
    net = PoseNet(_lite()).eval()
    pose, d = net(torch.zeros(2, 3, 64, 64))
    assert pose.shape == (2, NUM_HEADS, HEAD_OUTPUTS) and d.shape == (2, 128)
    # EfficientNet-Lite0 without its classifier: 3.37 M parameters (published: 4.65 M with it)
    n = sum(p.numel() for p in net.backbone.parameters())
    assert 3.3e6 < n < 3.5e6, n
    assert DepthNet(_lite())(torch.zeros(1, 1, 64, 64)).shape == (1, 128)


def test_imagenet_weights_load_by_name(tmp_path):
    # A file with the published key names and shapes (random values) plus the classifier.
    src = EffLiteBackbone(3, _lite())
    sd = {k: torch.randn_like(v) if v.dtype.is_floating_point else v for k, v in src.state_dict().items()}
    sd["_fc.weight"] = torch.zeros(1000, 1280)
    sd["_fc.bias"] = torch.zeros(1000)
    path = tmp_path / "lite0.pth"
    torch.save(sd, path)
    net = PoseNet(_lite())
    net.backbone.load_imagenet(str(path))
    got = net.backbone.state_dict()
    assert all(torch.equal(got[k], sd[k]) for k in got)
    # The depth network's 1-channel stem takes the mean over the RGB filters.
    dn = DepthNet(_lite())
    dn.backbone.load_imagenet(str(path))
    assert torch.allclose(dn.backbone._conv_stem.weight, sd["_conv_stem.weight"].mean(1, keepdim=True))
    # A file of another network is refused, naming what is wrong.
    del sd["_blocks.3._depthwise_conv.weight"]
    torch.save(sd, path)
    with pytest.raises(ValueError, match="_blocks.3._depthwise_conv.weight"):
        PoseNet(_lite()).backbone.load_imagenet(str(path))


def test_onnx_export_matches_torch(tmp_path):
    net = PoseNet(_lite()).eval()
    x = torch.randn(2, 3, 64, 64)
    with torch.no_grad():
        pose, d = net(x)
    path = str(tmp_path / "pose.onnx")
    export_onnx(net, path, 3, ["pose", "descriptor"])
    out = run_onnx(path, x.numpy().astype(np.float32))
    np.testing.assert_allclose(out["pose"], pose.numpy(), atol=1e-4)
    np.testing.assert_allclose(out["descriptor"], d.numpy(), atol=1e-4)


def test_resnet_stays_the_default():
    p = argparse.ArgumentParser()
    train.add_pose_args(p)
    a = p.parse_args(["--data", "x", "--out", "y"])
    assert a.arch == "resnet" and a.pretrained is None and a.max_minutes == 0
    assert NetConfig().arch == "resnet"
    # Checkpoints written before the field existed load with the default.
    cfg = {"input_size": 64, "width": 8, "depth": 10, "descriptor_dim": 16}
    assert NetConfig(**cfg).arch == "resnet"


def test_rgb_input_is_rescaled_to_what_the_weights_expect():
    # The card's encoding (v/255 − mean)/std, undone to the weights' (v − 127)/128.
    from tools.train.card import encode_rgb

    b = EffLiteBackbone(3, _lite())
    v = np.random.default_rng(1).integers(0, 256, (2, 8, 8, 3)).astype(np.uint8)
    x = torch.from_numpy(encode_rgb(v))
    got = x * b.in_scale + b.in_shift
    want = (torch.from_numpy(v.astype(np.float32)).permute(0, 3, 1, 2) - 127) / 128
    assert torch.allclose(got, want, atol=1e-5)
    assert not EffLiteBackbone(1, _lite()).rgb
