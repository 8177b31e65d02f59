"""End to end on the synthetic set: train both stages a few steps → export →
onnxruntime matches PyTorch → goldens → eval table."""

import argparse
import json
import os

import numpy as np
import onnx
import pytest
import torch

from tools.train import NUM_HEADS, train
from tools.train.card import encode_depth, encode_rgb
from tools.train.data import load_samples
from tools.train.eval import evaluate, markdown
from tools.train.export import export_all, golden_input, run_onnx

TINY = ["--width", "8", "--depth", "10", "--batch", "10", "--device", "cpu"]


def _args(adder, argv):
    p = argparse.ArgumentParser()
    adder(p)
    return p.parse_args(argv)


@pytest.fixture(scope="module")
def trained(synth_dir, tmp_path_factory):
    out = str(tmp_path_factory.mktemp("run"))
    torch.set_num_threads(2)
    a = _args(
        train.add_pose_args,
        [
            "--data",
            synth_dir,
            "--out",
            out,
            "--epochs",
            "10",
            "--dim",
            "32",
            "--lr",
            "3e-3",
            "--warmup-steps",
            "2",
            "--no-jitter",
            "--no-blur",
        ]
        + TINY,
    )
    train.train_pose(a)
    d = _args(
        train.add_descriptor_args,
        ["--data", synth_dir, "--out", out, "--epochs", "2", "--pose", os.path.join(out, "pose.pt")]
        + TINY,
    )
    train.train_descriptor(d)
    written = export_all(out)
    return out, written


def test_pose_training_reduces_loss(trained):
    out, _ = trained
    ck = torch.load(os.path.join(out, "pose.pt"), weights_only=False)
    h = ck["history"]
    assert len(h) == 10
    assert h[-1]["train_loss"] < 0.7 * h[0]["train_loss"]
    assert "descriptor_training" in ck  # stage 2 kept training the pose net


def test_onnx_matches_pytorch_on_real_inputs(trained, synth_dir):
    out, written = trained
    assert written["pose"][2] < 1e-4 and written["depth"][2] < 1e-4
    s = load_samples(synth_dir, split="val", need_depth=True)
    pose, _ = train.load_pose(os.path.join(out, "pose.pt"))
    dnet, _ = train.load_depth_net(os.path.join(out, "depth.pt"))
    pose.eval()
    dnet.eval()
    x = encode_rgb(s.rgb[:5])
    got = run_onnx(os.path.join(out, "pose.onnx"), x)
    with torch.no_grad():
        p, d = pose(torch.from_numpy(x))
    assert got["pose"].shape == (5, NUM_HEADS, 19) and got["descriptor"].shape == (5, 32)
    assert np.abs(got["pose"] - p.numpy()).max() < 1e-4
    assert np.abs(got["descriptor"] - d.numpy()).max() < 1e-4
    z = encode_depth(s.depth[:7])
    got = run_onnx(os.path.join(out, "depth.onnx"), z)["descriptor"]
    with torch.no_grad():
        ref = dnet(torch.from_numpy(z)).numpy()
    assert got.shape == (7, 32) and np.abs(got - ref).max() < 1e-4


def test_cards_and_goldens(trained):
    out, _ = trained
    for kind, ch in (("pose", 3), ("depth", 1)):
        card = _json(os.path.join(out, f"{kind}.json"))
        assert card["kind"] == kind and card["input_size"] == 64 and card["descriptor_dim"] == 32
        assert card["training"]["device"] == "cpu" and card["training"]["steps"] > 0
        g = _json(os.path.join(out, f"{kind}.golden.json"))
        x = golden_input(g["input_shape"])
        assert g["input_shape"] == [2, ch, 64, 64]
        assert np.allclose(x.reshape(-1)[:8], g["input_first"])
        again = run_onnx(os.path.join(out, f"{kind}.onnx"), x)
        for name, o in g["outputs"].items():
            assert np.allclose(np.asarray(o["data"]).reshape(o["shape"]), again[name], atol=1e-5)
        m = onnx.load(os.path.join(out, f"{kind}.onnx"))
        assert [o.version for o in m.opset_import if o.domain in ("", "ai.onnx")] == [17]
        assert m.graph.input[0].name == "input"
        assert m.graph.input[0].type.tensor_type.shape.dim[0].dim_param == "batch"
    pose_card = _json(os.path.join(out, "pose.json"))
    assert pose_card["categories"][5] == "car" and len(pose_card["mean"]) == 3
    assert "corner_px_agnostic" in pose_card["validation"]["after_descriptor_stage"]
    assert _json(os.path.join(out, "depth.json"))["depth"]["scale"] > 0


def test_eval_table(trained, synth_dir):
    out, _ = trained
    res = evaluate(os.path.join(out, "pose.onnx"), synth_dir, "test")
    assert set(res["specific"]) == {"car", "chair", "mean"}
    assert res["samples"] == res["specific"]["mean"]["n"] > 0
    for head in ("specific", "agnostic"):
        m = res[head]["mean"]
        assert 0.0 <= m["MedErr"] <= 180.0 and 0.0 <= m["Acc_pi_6"] <= 1.0
    md = markdown(res)
    assert "| category-specific |" in md and "| agnostic |" in md and "MedErr" in md


def _json(path):
    with open(path) as f:
        return json.load(f)


def test_cli_eval_writes_json(trained, synth_dir, tmp_path, capsys):
    from tools.train.__main__ import main

    out, _ = trained
    path = str(tmp_path / "eval.json")
    main(["eval", "--model", os.path.join(out, "pose.onnx"), "--data", synth_dir, "--json", path])
    assert "| category-specific |" in capsys.readouterr().out
    res = _json(path)
    assert res["specific"]["car"]["n"] > 0 and res["samples"] > 0


def test_descriptor_stage_continues_from_init_depth(trained, synth_dir, tmp_path):
    out, _ = trained
    before = torch.load(os.path.join(out, "depth.pt"), weights_only=False)
    d = _args(
        train.add_descriptor_args,
        [
            "--data",
            synth_dir,
            "--out",
            str(tmp_path),
            "--epochs",
            "1",
            "--max-steps",
            "1",
            "--lr",
            "1e-6",
            "--pose",
            os.path.join(out, "pose.pt"),
            "--init-depth",
            os.path.join(out, "depth.pt"),
            "--batch-negatives",
            "1",
        ]
        + TINY,
    )
    train.train_descriptor(d)
    after = torch.load(os.path.join(str(tmp_path), "depth.pt"), weights_only=False)
    assert after["training"]["init_depth"] == os.path.abspath(os.path.join(out, "depth.pt"))
    assert after["training"]["batch_negatives"] == 1.0
    assert after["config"] == before["config"]
    # One step at a tiny learning rate: the weights are the earlier net's, barely moved.
    w0, w1 = before["state"], after["state"]
    weights = [k for k in w0 if w0[k].is_floating_point() and "running" not in k]
    moved = max(float((w0[k] - w1[k]).abs().max()) for k in weights)
    assert 0 < moved < 1e-2


def test_pose_card_names_its_depth_network(trained):
    import zlib

    out, _ = trained
    with open(os.path.join(out, "pose.json")) as f:
        card = json.load(f)
    with open(os.path.join(out, "depth.onnx"), "rb") as f:
        b = f.read()
    # The format viewdex build-index records (embed::file_checksum).
    assert card["paired_depth"] == {
        "file": "depth.onnx",
        "checksum": f"crc32:{zlib.crc32(b):08x}:{len(b)}",
    }


def test_mask_head_grafts_onto_the_pose_graph(trained, synth_dir, tmp_path):
    from tools.train import mask

    out, _ = trained
    dest = str(tmp_path / "masked")
    rc = mask.main(
        ["--pose", os.path.join(out, "pose.onnx"), "--data", synth_dir, "--val", synth_dir]
        + ["--out", dest, "--epochs", "3", "--batch", "16", "--lr", "5e-3"]
    )
    assert rc == 0
    m = onnx.load(os.path.join(dest, "pose.onnx"))
    assert [o.name for o in m.graph.output] == ["pose", "descriptor", "mask"]
    x = golden_input((2, 3, 64, 64))
    before = run_onnx(os.path.join(out, "pose.onnx"), x)
    after = run_onnx(os.path.join(dest, "pose.onnx"), x)
    # The pose and descriptor outputs are those of the network the head was grafted onto.
    for k in ("pose", "descriptor"):
        assert np.abs(before[k] - after[k]).max() <= 1e-5
    assert after["mask"].shape == (2, 1, 32, 32)
    with open(os.path.join(dest, "pose.json")) as f:
        card = json.load(f)
    assert card["mask"] == {"output": "mask", "size": 32}
    head = card["training"]["mask_head"]
    assert head["onnxruntime_vs_pytorch_max_abs_diff"] < 1e-4
    losses = [h["train_loss"] for h in head["history"]]
    assert losses[-1] < losses[0]
    with open(os.path.join(dest, "pose.golden.json")) as f:
        golden = json.load(f)
    assert set(golden["outputs"]) == {"pose", "descriptor", "mask"}
    # The depth partner travels along unchanged.
    assert os.path.exists(os.path.join(dest, "depth.onnx"))


def test_a_new_mask_head_replaces_a_grafted_one(trained, synth_dir, tmp_path):
    """A network that already carries a head (the shipped one) gets a new one:
    the old head is stripped first, so the graph has one mask output and the
    pose and descriptor outputs stay those of the network underneath."""
    from tools.train import mask

    out, _ = trained
    first, second = str(tmp_path / "first"), str(tmp_path / "second")
    common = ["--data", synth_dir, "--val", synth_dir, "--batch", "16", "--lr", "5e-3"]
    rc = mask.main(
        ["--pose", os.path.join(out, "pose.onnx"), "--out", first, "--epochs", "1"] + common
    )
    assert rc == 0
    grafted = onnx.load(os.path.join(first, "pose.onnx"))
    stripped = mask.strip_mask_head(grafted)
    assert [o.name for o in stripped.graph.output] == ["pose", "descriptor"]
    assert not any(i.name.startswith("maskhead/") for i in stripped.graph.initializer)
    again = ["--pose", os.path.join(first, "pose.onnx"), "--out", second, "--epochs", "2"]
    assert mask.main(again + ["--seed", "1"] + common) == 0
    m = onnx.load(os.path.join(second, "pose.onnx"))
    assert [o.name for o in m.graph.output] == ["pose", "descriptor", "mask"]
    x = golden_input((2, 3, 64, 64))
    base = run_onnx(os.path.join(out, "pose.onnx"), x)
    a = run_onnx(os.path.join(first, "pose.onnx"), x)
    b = run_onnx(os.path.join(second, "pose.onnx"), x)
    for k in ("pose", "descriptor"):
        assert np.abs(base[k] - b[k]).max() <= 1e-5
    assert np.abs(a["mask"] - b["mask"]).max() > 1e-3, "the head is a new one"


def test_a_deep_mirrored_head_records_itself_and_grafts_again(trained, synth_dir, tmp_path):
    """--rgb-branch deep --mirror: twice the crops (each and its mirror image),
    the branch named in mask.pt and the card, and --decoder rebuilds that
    branch from mask.pt to graft the same head again."""
    from tools.train import mask

    out, _ = trained
    pose = os.path.join(out, "pose.onnx")
    small, deep, again = (str(tmp_path / n) for n in ("small", "deep", "again"))
    common = ["--pose", pose, "--data", synth_dir, "--val", synth_dir, "--batch", "16"]
    assert mask.main(common + ["--out", small, "--epochs", "1"]) == 0
    assert mask.main(common + ["--out", deep, "--epochs", "2", "--rgb-branch", "deep", "--mirror"]) == 0
    cards = {}
    for d in (small, deep):
        with open(os.path.join(d, "pose.json")) as f:
            cards[d] = json.load(f)["training"]["mask_head"]
    assert cards[small]["rgb_branch"] == "small" and not cards[small]["mirror"]
    assert cards[deep]["rgb_branch"] == "deep" and cards[deep]["mirror"]
    assert cards[deep]["train_crops"] == 2 * cards[small]["train_crops"] > 0
    ck = torch.load(os.path.join(deep, "mask.pt"), map_location="cpu")
    assert ck["rgb_branch"] == "deep" and ck["mirror"]
    assert any(k.startswith("rgb8.") for k in ck["decoder"])
    assert mask.main(common + ["--out", again, "--decoder", os.path.join(deep, "mask.pt")]) == 0
    with open(os.path.join(again, "pose.json")) as f:
        regrafted = json.load(f)["training"]["mask_head"]
    assert regrafted["rgb_branch"] == "deep" and regrafted["mirror"]
    x = golden_input((2, 3, 64, 64))
    a = run_onnx(os.path.join(deep, "pose.onnx"), x)
    b = run_onnx(os.path.join(again, "pose.onnx"), x)
    assert np.abs(a["mask"] - b["mask"]).max() <= 1e-5
    s = run_onnx(os.path.join(small, "pose.onnx"), x)
    assert np.abs(a["mask"] - s["mask"]).max() > 1e-3
    with pytest.raises(ValueError):
        mask.MaskDecoder([16, 16, 32, 64], "huge")


def test_a_head_that_sees_twice_the_crop(trained, synth_dir, tmp_path):
    """--input-size 128 on a 64-px pose network: the graph takes 128-px crops,
    pose and descriptor are the original's on the crop average-pooled to 64,
    the card says both sides, and stripping the head (or grafting a 64-px
    head on it) gives the original graph back."""
    from tools.train import mask

    from .synth import generate

    out, _ = trained
    pose = os.path.join(out, "pose.onnx")
    big = str(tmp_path / "synth128")
    generate(big, n_views=6, size=128)
    hi, back = str(tmp_path / "hi"), str(tmp_path / "back")
    common = ["--batch", "16", "--epochs", "1"]
    args = ["--pose", pose, "--out", hi, "--rgb-branch", "deep", "--input-size", "128"]
    assert mask.main(args + ["--data", big, "--val", big, "--lowres", "0.5"] + common) == 0
    m = onnx.load(os.path.join(hi, "pose.onnx"))
    assert [d.dim_value for d in m.graph.input[0].type.tensor_type.shape.dim[2:]] == [128, 128]
    with open(os.path.join(hi, "pose.json")) as f:
        card = json.load(f)
    assert card["input_size"] == 128 and card["pose_input_size"] == 64
    assert card["mask"] == {"output": "mask", "size": 32}
    assert card["training"]["mask_head"]["input_size"] == 128
    assert card["training"]["mask_head"]["lowres"] == 0.5
    x = golden_input((2, 3, 128, 128))
    pooled = x.reshape(2, 3, 64, 2, 64, 2).mean(axis=(3, 5))
    base = run_onnx(pose, pooled)
    got = run_onnx(os.path.join(hi, "pose.onnx"), x)
    for k in ("pose", "descriptor"):
        assert np.abs(base[k] - got[k]).max() <= 1e-5
    assert got["mask"].shape == (2, 1, 32, 32)
    # The head sees the whole crop: detail the pool averages away changes the mask only.
    y = x.copy()
    y[:, :, ::2, ::2] += 0.5
    y[:, :, 1::2, 1::2] -= 0.5
    moved = run_onnx(os.path.join(hi, "pose.onnx"), y)
    assert np.abs(moved["pose"] - got["pose"]).max() <= 1e-4
    assert np.abs(moved["mask"] - got["mask"]).max() > 1e-3
    stripped = mask.strip_mask_head(m)
    assert mask.input_side(stripped) == 64
    assert not any(n.output[0] == mask.POOLED_INPUT for n in stripped.graph.node)
    # A 64-px head grafted on the 128-px network: the card is the 64-px one again.
    common += ["--data", synth_dir, "--val", synth_dir]
    # Crops of another side than the head's are refused, naming the file.
    assert mask.main(args[:3] + [str(tmp_path / "x")] + args[4:] + common) == 2
    assert mask.main(["--pose", os.path.join(hi, "pose.onnx"), "--out", back] + common) == 0
    with open(os.path.join(back, "pose.json")) as f:
        card = json.load(f)
    assert card["input_size"] == 64 and "pose_input_size" not in card
    x64 = golden_input((2, 3, 64, 64))
    a, b = run_onnx(pose, x64), run_onnx(os.path.join(back, "pose.onnx"), x64)
    for k in ("pose", "descriptor"):
        assert np.abs(a[k] - b[k]).max() <= 1e-5
    # Not a whole multiple, or the small branch at twice the side: refused.
    bad = ["--pose", pose, "--out", str(tmp_path / "bad")] + common
    assert mask.main(bad + ["--rgb-branch", "deep", "--input-size", "96"]) == 2
    assert mask.main(bad + ["--input-size", "128"]) == 2


def test_freeze_depth_keeps_the_depth_net_and_trains_the_pose_net(trained, synth_dir, tmp_path):
    out, _ = trained
    d = _args(
        train.add_descriptor_args,
        ["--data", synth_dir, "--out", str(tmp_path), "--epochs", "1", "--max-steps", "2",
         "--lr", "1e-3", "--pose", os.path.join(out, "pose.pt"),
         "--init-depth", os.path.join(out, "depth.pt"), "--batch-negatives", "1",
         "--freeze-depth", "--category-batches", "2", "--hard-negatives"]
        + TINY,
    )
    train.train_descriptor(d)
    ref = torch.load(os.path.join(out, "depth.pt"), weights_only=False)["state"]
    new = torch.load(os.path.join(str(tmp_path), "depth.pt"), weights_only=False)["state"]
    assert all(torch.equal(ref[k], new[k]) for k in ref)  # batch-norm statistics included
    p0 = torch.load(os.path.join(out, "pose.pt"), weights_only=False)["state"]
    p1 = torch.load(os.path.join(str(tmp_path), "pose.pt"), weights_only=False)["state"]
    assert any(not torch.equal(p0[k], p1[k]) for k in p0 if p0[k].is_floating_point())


def test_resize_pose_trains_a_64px_net_at_96px_against_the_64px_depth_net(
    trained, synth_dir, tmp_path
):
    """--resize-pose: the same weights at the crops' size (small stem kept), depth loaded at
    the depth net's 64 px; the export's cards say 96 and 64, and the pose graph runs at 96."""
    from .synth import generate

    out, _ = trained
    d96 = str(tmp_path / "q96")
    generate(d96, n_views=4, size=96)
    argv = ["--data", d96, "--out", str(tmp_path / "rp"), "--epochs", "1", "--max-steps", "2",
            "--pose", os.path.join(out, "pose.pt"), "--init-depth", os.path.join(out, "depth.pt")]
    with pytest.raises(SystemExit, match="--resize-pose"):
        train.train_descriptor(_args(train.add_descriptor_args, argv + TINY))
    train.train_descriptor(_args(train.add_descriptor_args, argv + ["--resize-pose"] + TINY))
    ck = torch.load(str(tmp_path / "rp" / "pose.pt"), weights_only=False)
    assert ck["config"]["input_size"] == 96 and ck["config"]["stem"] == "small"
    p0 = torch.load(os.path.join(out, "pose.pt"), weights_only=False)["state"]
    assert {k: v.shape for k, v in p0.items()} == {k: v.shape for k, v in ck["state"].items()}
    written = export_all(str(tmp_path / "rp"), str(tmp_path / "models"))
    cards = {k: json.load(open(str(tmp_path / "models" / f"{k}.json"))) for k in ("pose", "depth")}
    assert cards["pose"]["input_size"] == 96 and cards["depth"]["input_size"] == 64
    # The card's own config says 96 px and the small stem, so the card reloads as this net.
    assert cards["pose"]["training"]["config"]["input_size"] == 96
    assert cards["pose"]["training"]["config"]["stem"] == "small"
    no_init = argv[: argv.index("--init-depth")]
    for bad in (argv + ["--freeze-pose"], no_init):
        with pytest.raises(SystemExit, match="needs --init-depth"):
            train.train_descriptor(_args(train.add_descriptor_args, bad + ["--resize-pose"] + TINY))
    outs = run_onnx(written["pose"][0], golden_input((1, 3, 96, 96)))
    assert outs["pose"].shape == (1, NUM_HEADS, 19)
