"""Minimal ShapeNetCore lister (v1: <synset>/<id>/model.obj, v2:
<synset>/<id>/models/model_normalized.obj), e.g. to pick negative models.

Usage: python -m tools.train shapenet --root DIR [--category chair]
"""

import argparse
import json
import os

SYNSETS = {
    "aeroplane": "02691156",
    "bicycle": "02834778",
    "boat": "02858304",
    "bottle": "02876657",
    "bus": "02924116",
    "car": "02958343",
    "chair": "03001627",
    "diningtable": "04379243",
    "motorbike": "03790512",
    "sofa": "04256520",
    "train": "04468005",
    "tvmonitor": "03211117",
}
EXTRA_SYNSETS = {"boat": ["04530566"]}  # v2 has no 02858304; watercraft instead


def list_models(root, category=None):
    """[{category, synset, model_id, path, layout}] of the models found under root."""
    out = []
    cats = [category] if category else sorted(SYNSETS)
    for cat in cats:
        for syn in [SYNSETS[cat]] + EXTRA_SYNSETS.get(cat, []):
            d = os.path.join(root, syn)
            if not os.path.isdir(d):
                continue
            for mid in sorted(os.listdir(d)):
                for rel, layout in (("models/model_normalized.obj", "v2"), ("model.obj", "v1")):
                    p = os.path.join(d, mid, rel)
                    if os.path.isfile(p):
                        out.append(
                            {
                                "category": cat,
                                "synset": syn,
                                "model_id": mid,
                                "path": p,
                                "layout": layout,
                            }
                        )
                        break
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m tools.train shapenet", description=__doc__)
    ap.add_argument("--root", required=True)
    ap.add_argument("--category", choices=sorted(SYNSETS))
    a = ap.parse_args(argv)
    for m in list_models(a.root, a.category):
        print(json.dumps(m))


if __name__ == "__main__":
    main()
