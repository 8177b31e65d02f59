"""Checkpoints from exported networks (`python -m tools.train from-onnx`): a tiny trained pair
is exported, converted back, and the checkpoints compute what the ONNX files compute."""

import argparse
import os

import numpy as np
import pytest
import torch

from tools.train import from_onnx, train
from tools.train.__main__ import main as cli
from tools.train.card import encode_depth, encode_rgb
from tools.train.data import load_samples
from tools.train.export import export_all, file_checksum, golden_input, run_onnx

TINY = ["--width", "8", "--depth", "10", "--batch", "10", "--device", "cpu"]


def _args(adder, argv):
    p = argparse.ArgumentParser()
    adder(p)
    return p.parse_args(argv)


def _scramble_batchnorm(path, seed):
    """A few training steps leave BatchNorm near its initial state: give it arbitrary
    statistics and affine parameters, so that the fused convolutions are far from plain."""
    ck = torch.load(path, weights_only=False)
    net = (train.load_pose if "heads.weight" in ck["state"] else train.load_depth_net)(path)[0]
    g = torch.Generator().manual_seed(seed)
    with torch.no_grad():
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.copy_(torch.rand(m.num_features, generator=g) - 0.5)
                m.bias.copy_(torch.rand(m.num_features, generator=g) - 0.5)
                m.running_var.copy_(0.5 + torch.rand(m.num_features, generator=g))
                m.weight.copy_(0.5 + torch.rand(m.num_features, generator=g))
    ck["state"] = net.state_dict()
    torch.save(ck, path)


@pytest.fixture(scope="module")
def exported(synth_dir, tmp_path_factory):
    torch.set_num_threads(1)
    out = str(tmp_path_factory.mktemp("fo_run"))
    common = ["--data", synth_dir, "--out", out, "--max-steps", "3", "--no-blur"] + TINY
    train.train_pose(_args(train.add_pose_args, common + ["--epochs", "1", "--dim", "16"]))
    train.train_descriptor(
        _args(
            train.add_descriptor_args,
            common + ["--epochs", "1", "--pose", os.path.join(out, "pose.pt")],
        )
    )
    _scramble_batchnorm(os.path.join(out, "pose.pt"), 1)
    _scramble_batchnorm(os.path.join(out, "depth.pt"), 2)
    export_all(out)
    return out


@pytest.fixture(scope="module")
def converted(exported, synth_dir, tmp_path_factory):
    dest = str(tmp_path_factory.mktemp("fo_ck"))
    argv = ["--pose", os.path.join(exported, "pose.onnx")]
    argv += ["--depth", os.path.join(exported, "depth.onnx"), "--data", synth_dir]
    argv += ["--out", dest, "--samples", "24", "--threads", "1"]
    assert from_onnx.main(argv) == 0
    return dest


def test_checkpoints_compute_the_onnx_functions(exported, converted, synth_dir):
    s = load_samples(synth_dir, split="val", need_depth=True)
    pose, pck = train.load_pose(os.path.join(converted, "pose.pt"))
    dnet, dck = train.load_depth_net(os.path.join(converted, "depth.pt"))
    pose.eval()
    dnet.eval()
    x = encode_rgb(s.rgb[:9])
    ref = run_onnx(os.path.join(exported, "pose.onnx"), x, threads=1)
    with torch.no_grad():
        p, d = pose(torch.from_numpy(x))
    assert np.abs(ref["pose"] - p.numpy()).max() < 1e-4
    assert np.abs(ref["descriptor"] - d.numpy()).max() < 1e-4
    z = encode_depth(s.depth[:9])
    ref = run_onnx(os.path.join(exported, "depth.onnx"), z, threads=1)["descriptor"]
    with torch.no_grad():
        got = dnet(torch.from_numpy(z)).numpy()
    assert np.abs(ref - got).max() < 1e-4
    # The scrambled statistics are not the ones found again: BatchNorm really was re-created.
    orig = torch.load(os.path.join(exported, "pose.pt"), weights_only=False)
    assert pck["config"] == orig["config"] and pck["history"] == []
    k = "backbone.features.1.running_var"
    assert not torch.allclose(pck["state"][k], orig["state"][k])
    for ck, name in ((pck, "pose.onnx"), (dck, "depth.onnx")):
        info = ck["training"]["from_onnx"]
        assert info["checksum"] == file_checksum(os.path.join(exported, name))
        assert max(info["verification"]["max_abs_diff"].values()) < 1e-4
        assert info["bn_statistics"]["samples"] == 24


def test_training_mode_matches_on_the_statistics_batch(exported, synth_dir):
    """With batch statistics equal to the recorded ones (the same crops), training mode computes
    the ONNX function too: each BatchNorm is the fused convolution's, statistics aside."""
    inputs = from_onnx.load_inputs(synth_dir, 64, 16, depth=False)
    x = inputs["stats"]["rgb"]
    path = os.path.join(exported, "pose.onnx")
    net, pairs, biases, *_ = from_onnx.build_net(path, "pose")
    from_onnx.recreate_batchnorm(net, pairs, biases, x)
    ref = run_onnx(path, x.numpy(), threads=1)
    with torch.no_grad():
        p, d = net.train()(x)
    assert np.abs(ref["pose"] - p.numpy()).max() < 1e-4
    assert np.abs(ref["descriptor"] - d.numpy()).max() < 1e-4


def test_export_and_descriptor_stage_accept_them(exported, converted, synth_dir, tmp_path):
    again = str(tmp_path / "again")
    export_all(converted, again)
    for kind, ch in (("pose", 3), ("depth", 1)):
        x = golden_input((2, ch, 64, 64))
        a = run_onnx(os.path.join(exported, f"{kind}.onnx"), x, threads=1)
        b = run_onnx(os.path.join(again, f"{kind}.onnx"), x, threads=1)
        for k in a:
            assert np.abs(a[k] - b[k]).max() < 1e-4
    d = _args(
        train.add_descriptor_args,
        ["--data", synth_dir, "--out", str(tmp_path / "ft"), "--epochs", "1", "--max-steps", "1"]
        + ["--pose", os.path.join(converted, "pose.pt")]
        + ["--init-depth", os.path.join(converted, "depth.pt")]
        + TINY,
    )
    train.train_descriptor(d)
    assert os.path.exists(tmp_path / "ft" / "depth.pt")


def test_the_wrong_network_is_refused(exported, synth_dir, tmp_path, capsys):
    out = str(tmp_path / "out")
    pose, depth = (os.path.join(exported, f"{k}.onnx") for k in ("pose", "depth"))
    base = ["--data", synth_dir, "--out", out, "--samples", "8", "--threads", "1"]
    # A depth network given as the pose network (its card says so).
    assert from_onnx.main(["--pose", depth] + base) == 2
    err = capsys.readouterr().err
    assert depth in err and "not a pose network" in err
    # … also with the pose card: the graph has no pose output.
    card = os.path.join(exported, "pose.json")
    assert cli(["from-onnx", "--pose", depth, "--pose-card", card] + base) == 2
    err = capsys.readouterr().err
    assert depth in err and "not a pose network" in err
    # A pose network given as the depth network (it has a descriptor output): its first
    # convolution reads 3 channels, not 1.
    card = os.path.join(exported, "depth.json")
    assert from_onnx.main(["--depth", pose, "--depth-card", card] + base) == 2
    err = capsys.readouterr().err
    assert pose in err and "does not fit" in err and "(8, 3, 3, 3)" in err
    # Called as a function: a SystemExit naming the file.
    with pytest.raises(SystemExit, match="not a pose network"):
        from_onnx.build_net(depth, "pose", card)
    assert not os.path.exists(out)


def test_a_network_whose_head_sees_a_larger_crop_converts(exported, converted, synth_dir, tmp_path):
    """A pose network given a 128-px silhouette head (`mask --input-size 128`)
    converts to the checkpoint of its 64-px backbone, the very one its plain
    export gives, and the checkpoint names the file it was given."""
    from tools.train import mask

    from .synth import generate

    big, hi, dest = (str(tmp_path / n) for n in ("synth128", "hi", "ck"))
    generate(big, n_views=4, size=128)
    pose = os.path.join(exported, "pose.onnx")
    argv = ["--pose", pose, "--data", big, "--val", big, "--out", hi, "--epochs", "1"]
    assert mask.main(argv + ["--batch", "16", "--rgb-branch", "deep", "--input-size", "128"]) == 0
    given = os.path.join(hi, "pose.onnx")
    argv = ["--pose", given, "--data", synth_dir, "--out", dest, "--samples", "24"]
    assert from_onnx.main(argv + ["--threads", "1"]) == 0
    ck = torch.load(os.path.join(dest, "pose.pt"), weights_only=False)
    base = torch.load(os.path.join(converted, "pose.pt"), weights_only=False)
    assert ck["config"] == base["config"] and ck["config"]["input_size"] == 64
    for k, v in base["state"].items():
        assert torch.allclose(ck["state"][k], v), k
    fo = ck["training"]["from_onnx"]
    assert fo["file"] == os.path.abspath(given) and fo["checksum"] == file_checksum(given)
    assert fo["converted"]["checksum"] != fo["checksum"]
