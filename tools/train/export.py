"""ONNX export of both networks, their model cards (src/embed/card.rs) and
golden input/output files for the Rust inference tests.

Golden input (deterministic, no files needed): for the flat C-order index k of
an input tensor of shape [2, C, S, S], ``x[k] = float32(2·sin(0.013·k + 0.5))``
computed in float64. Outputs are onnxruntime's (Python, CPU) for that input.
"""

import argparse
import json
import os
import warnings
import zlib

import numpy as np
import torch

from . import CATEGORIES, HEAD_OUTPUTS, NUM_HEADS
from .card import make_card, write_card
from .train import load_depth_net, load_pose

GOLDEN_BATCH = 2
GOLDEN_FORMULA = "x[k] = float32(2*sin(0.013*k + 0.5)), k = flat C-order index"


def golden_input(shape):
    k = np.arange(int(np.prod(shape)), dtype=np.float64)
    return (2.0 * np.sin(0.013 * k + 0.5)).astype(np.float32).reshape(shape)


def export_onnx(net, path, channels, output_names):
    net = net.cpu().eval()
    S = net.cfg.input_size
    dummy = torch.from_numpy(golden_input((GOLDEN_BATCH, channels, S, S)))
    axes = {"input": {0: "batch"}}
    axes.update({n: {0: "batch"} for n in output_names})
    with warnings.catch_warnings():
        # the TorchScript exporter is deprecated but is the one that writes opset 17
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(
            net,
            (dummy,),
            path,
            dynamo=False,
            opset_version=17,
            input_names=["input"],
            output_names=output_names,
            dynamic_axes=axes,
        )


def run_onnx(path, x, threads=2):
    import onnxruntime as ort

    so = ort.SessionOptions()
    so.intra_op_num_threads = threads
    so.inter_op_num_threads = 1
    so.add_session_config_entry("session.intra_op.allow_spinning", "0")
    sess = ort.InferenceSession(path, so, providers=["CPUExecutionProvider"])
    names = [o.name for o in sess.get_outputs()]
    return dict(zip(names, sess.run(None, {"input": x})))


def write_golden(onnx_path, channels, size, torch_out):
    """Golden JSON beside the model; also checks onnxruntime against PyTorch."""
    x = golden_input((GOLDEN_BATCH, channels, size, size))
    outs = run_onnx(onnx_path, x)
    worst = 0.0
    for name, ref in torch_out.items():
        worst = max(worst, float(np.abs(outs[name] - ref).max()))
    golden = {
        "model": os.path.basename(onnx_path),
        "input_name": "input",
        "input_shape": list(x.shape),
        "input_formula": GOLDEN_FORMULA,
        "input_first": x.reshape(-1)[:8].tolist(),
        "outputs": {
            n: {"shape": list(v.shape), "data": v.reshape(-1).tolist()} for n, v in outs.items()
        },
        "max_abs_diff_vs_pytorch": worst,
    }
    path = os.path.splitext(onnx_path)[0] + ".golden.json"
    with open(path, "w") as f:
        json.dump(golden, f)
    return path, worst


def _val_summary(history):
    return history[-1].get("val", {}) if history else {}


def _note_averaging(ck, training, val):
    """For a `tools.train average` checkpoint: what was averaged, and the mean's own
    validation (the stage figures in ``val`` are of the last averaged checkpoint)."""
    if ck.get("averaged_from"):
        training["averaged_from"] = ck["averaged_from"]
        val["averaged_weights"] = ck.get("averaged_val", {})


def export_all(ckpt_dir, out_dir=None, validation=None):
    """Exports pose.pt and (if present) depth.pt from ``ckpt_dir`` into ``out_dir``."""
    out_dir = out_dir or ckpt_dir
    os.makedirs(out_dir, exist_ok=True)
    written = {}
    pose, pck = load_pose(os.path.join(ckpt_dir, "pose.pt"))
    pose.eval()
    S, D = pose.cfg.input_size, pose.cfg.descriptor_dim
    path = os.path.join(out_dir, "pose.onnx")
    export_onnx(pose, path, 3, ["pose", "descriptor"])
    with torch.no_grad():
        p, d = pose(torch.from_numpy(golden_input((GOLDEN_BATCH, 3, S, S))))
    gpath, worst = write_golden(path, 3, S, {"pose": p.numpy(), "descriptor": d.numpy()})
    training = dict(pck.get("training", {}))
    if "descriptor_training" in pck:
        training["descriptor_stage"] = pck["descriptor_training"]
    val = {"pose_stage": _val_summary(pck.get("history"))}
    if pck.get("descriptor_history"):
        val["after_descriptor_stage"] = _val_summary(pck["descriptor_history"])
    _note_averaging(pck, training, val)
    val.update((validation or {}).get("pose", {}))
    outputs = {
        "pose": {
            "shape": ["batch", NUM_HEADS, HEAD_OUTPUTS],
            "heads": CATEGORIES + ["agnostic"],
            "values": "u0/S, v0/S, …, u7/S, v7/S (corner order of src/pose/mod.rs), "
            "dx, dy, dz (box dimensions, longest side 1)",
        },
        "descriptor": {
            "shape": ["batch", D],
            "meaning": "pose net penultimate layer; compare by L2 with depth.onnx",
        },
    }
    card = make_card("pose", S, D, outputs, training, val)
    card["training"]["golden_max_abs_diff_vs_pytorch"] = worst
    pose_card = (os.path.join(out_dir, "pose.json"), card)
    write_card(*pose_card)
    written["pose"] = (path, gpath, worst)
    dck = os.path.join(ckpt_dir, "depth.pt")
    if os.path.exists(dck):
        dnet, dinfo = load_depth_net(dck)
        dnet.eval()
        S = dnet.cfg.input_size  # may differ from the pose net's (descriptor --resize-pose)
        path = os.path.join(out_dir, "depth.onnx")
        export_onnx(dnet, path, 1, ["descriptor"])
        with torch.no_grad():
            d = dnet(torch.from_numpy(golden_input((GOLDEN_BATCH, 1, S, S))))
        gpath, worst = write_golden(path, 1, S, {"descriptor": d.numpy()})
        outputs = {
            "descriptor": {
                "shape": ["batch", D],
                "meaning": "depth image descriptor; L2 to pose descriptor",
            }
        }
        training = dict(dinfo.get("training", {}))
        training["golden_max_abs_diff_vs_pytorch"] = worst
        val = {"descriptor_stage": _val_summary(dinfo.get("history"))}
        _note_averaging(dinfo, training, val)
        val.update((validation or {}).get("depth", {}))
        write_card(
            os.path.join(out_dir, "depth.json"), make_card("depth", S, D, outputs, training, val)
        )
        written["depth"] = (path, gpath, worst)
        # The pair: viewdex refuses an index embedded by any other depth network.
        pose_card[1]["paired_depth"] = {"file": "depth.onnx", "checksum": file_checksum(path)}
        write_card(*pose_card)
    return written


def file_checksum(path):
    """The checksum `viewdex build-index` records for a network (`crc32:<hex>:<bytes>`)."""
    with open(path, "rb") as f:
        b = f.read()
    return f"crc32:{zlib.crc32(b) & 0xFFFFFFFF:08x}:{len(b)}"


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m tools.train export", description=__doc__)
    ap.add_argument("--ckpt", required=True, help="folder with pose.pt (and depth.pt)")
    ap.add_argument("--out", help="output folder (default: --ckpt)")
    ap.add_argument(
        "--test-json",
        help="results of `python -m tools.train eval --json` to record in the pose card",
    )
    a = ap.parse_args(argv)
    validation = None
    if a.test_json:
        try:
            with open(a.test_json) as f:
                res = json.load(f)
            test = {k: res[k] for k in ("specific", "agnostic", "samples")}
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise SystemExit(f"{a.test_json}: not the JSON of `tools.train eval --json`: {e!r}")
        validation = {"pose": {"test": test}}
    for kind, (path, gpath, worst) in export_all(a.ckpt, a.out, validation).items():
        print(f"{kind}: {path}, golden {gpath}, max |onnxruntime − pytorch| = {worst:.2e}")


if __name__ == "__main__":
    main()
