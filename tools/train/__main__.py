"""python -m tools.train
{pose,descriptor,mask,average,from-onnx,export,eval,bench,pascal3d,shapenet,all} …"""

import argparse
import json
import os
import sys


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] in (
        "average",
        "from-onnx",
        "export",
        "eval",
        "bench",
        "pascal3d",
        "shapenet",
        "mask",
    ):
        mod = {
            "average": "average",
            "from-onnx": "from_onnx",
            "export": "export",
            "eval": "eval",
            "bench": "bench_onnx",
            "pascal3d": "pascal3d",
            "shapenet": "shapenet",
            "mask": "mask",
        }[argv[0]]
        import importlib

        rc = importlib.import_module(f"tools.train.{mod}").main(argv[1:])
        # Some mains return their results: only an int is an exit status.
        return rc if isinstance(rc, int) else 0
    from . import train

    ap = argparse.ArgumentParser(prog="python -m tools.train", description=__doc__)
    sub = ap.add_subparsers(dest="cmd", required=True)
    train.add_pose_args(sub.add_parser("pose", help="stage 1: pose network"))
    train.add_descriptor_args(sub.add_parser("descriptor", help="stage 2: depth network"))
    p = sub.add_parser("all", help="pose, descriptor, export and eval in one go")
    train.add_pose_args(p)
    p.add_argument("--desc-epochs", type=int, default=10)
    p.add_argument("--desc-width", type=int, default=None, help="depth net width (default --width)")
    p.add_argument(
        "--desc-depth",
        type=int,
        default=10,
        choices=[10, 18, 34],
        help="depth net ResNet depth (10 meets >= 300 images/s)",
    )
    p.add_argument("--test", help="annotations for eval (default: split 'test' of --data)")
    a = ap.parse_args(argv)
    if a.cmd == "pose":
        train.train_pose(a)
    elif a.cmd == "descriptor":
        train.train_descriptor(a)
    else:
        run_all(a)


def run_all(a):
    from . import train
    from .eval import evaluate, markdown
    from .export import export_all

    train.train_pose(a)
    d = argparse.Namespace(**vars(a))
    d.pose = os.path.join(a.out, "pose.pt")
    d.epochs = a.desc_epochs
    d.width = a.desc_width or a.width
    d.depth = a.desc_depth
    d.margin, d.pose_weight, d.freeze_pose = 1.0, 1.0, False
    train.train_descriptor(d)
    export_all(a.out)
    test = a.test or a.data
    res = evaluate(os.path.join(a.out, "pose.onnx"), test, "test")
    print(markdown(res))
    with open(os.path.join(a.out, "eval.json"), "w") as f:
        json.dump(res, f, indent=2)
    # Re-export so that the pose card carries the test figures.
    export_all(
        a.out,
        validation={"pose": {"test": {k: res[k] for k in ("specific", "agnostic", "samples")}}},
    )


if __name__ == "__main__":
    sys.exit(main())
