"""Weight averaging of checkpoints (`python -m tools.train average`)."""

import json
import os

import torch

from tools.train.__main__ import main as cli
from tools.train.average import main
from tools.train.export import export_all
from tools.train.models import DepthNet, NetConfig, PoseNet

CFG = NetConfig(input_size=32, width=8, depth=10, descriptor_dim=16)


def _save(folder, seed, steps):
    os.makedirs(folder, exist_ok=True)
    torch.manual_seed(seed)
    for name, net in (("pose.pt", PoseNet(CFG)), ("depth.pt", DepthNet(CFG))):
        for m in net.modules():
            if isinstance(m, torch.nn.BatchNorm2d):
                m.running_mean.uniform_(-1, 1)
                m.num_batches_tracked.fill_(steps)
        ck = {"config": CFG.to_dict(), "state": net.state_dict(), "history": []}
        torch.save(ck, os.path.join(folder, name))


def test_mean_of_weights_and_stats_last_counters(tmp_path):
    a, b, out = (str(tmp_path / n) for n in ("a", "b", "avg"))
    _save(a, 1, 10)
    _save(b, 2, 20)
    assert main([a, b, "--out", out]) == 0
    for name in ("pose.pt", "depth.pt"):
        sa, sb, so = (
            torch.load(os.path.join(d, name), weights_only=False)["state"] for d in (a, b, out)
        )
        differ = 0
        for k in so:
            if so[k].is_floating_point():
                torch.testing.assert_close(so[k], (sa[k] + sb[k]) / 2)
                differ += not torch.equal(sa[k], sb[k])
            else:
                assert torch.equal(so[k], sb[k])
        assert differ > len(so) // 3  # the two runs' weights and statistics differ
        ck = torch.load(os.path.join(out, name), weights_only=False)
        assert ck["averaged_from"] == [os.path.join(a, name), os.path.join(b, name)]
    # The averaged pair exports, and the cards say what was averaged.
    export_all(out)
    with open(os.path.join(out, "pose.json")) as f:
        card = json.load(f)
    assert card["training"]["averaged_from"][1] == os.path.join(b, "pose.pt")


def test_other_architectures_are_refused(tmp_path, capsys):
    a, b = str(tmp_path / "a"), str(tmp_path / "b")
    _save(a, 1, 1)
    os.makedirs(b)
    other = NetConfig(input_size=32, width=16, depth=10, descriptor_dim=16)
    for name, net in (("pose.pt", PoseNet(other)), ("depth.pt", DepthNet(other))):
        torch.save({"config": other.to_dict(), "state": net.state_dict()}, os.path.join(b, name))
    assert main([a, b, "--out", str(tmp_path / "avg")]) == 2
    assert "pose.pt: config" in capsys.readouterr().err
    assert not os.path.exists(tmp_path / "avg" / "pose.pt")


def test_missing_checkpoint_is_named(tmp_path, capsys):
    a = str(tmp_path / "a")
    _save(a, 1, 1)
    os.remove(os.path.join(a, "depth.pt"))
    b = str(tmp_path / "b")
    _save(b, 2, 1)
    assert main([a, b, "--out", str(tmp_path / "avg")]) == 2
    assert os.path.join(a, "depth.pt") in capsys.readouterr().err
    # The same through `python -m tools.train`, whose status is the command's.
    assert cli(["average", a, b, "--out", str(tmp_path / "avg")]) == 2


def test_a_checkpoint_from_before_the_stem_field_averages_with_a_new_one(tmp_path):
    """Configs are compared as NetConfigs: one saved before `stem` existed means "auto"."""
    a, b, out = (str(tmp_path / n) for n in ("a", "b", "avg"))
    _save(a, 1, 10)
    _save(b, 2, 20)
    for name in ("pose.pt", "depth.pt"):
        p = os.path.join(a, name)
        ck = torch.load(p, weights_only=False)
        ck["config"].pop("stem")
        torch.save(ck, p)
    assert main([a, b, "--out", out]) == 0
