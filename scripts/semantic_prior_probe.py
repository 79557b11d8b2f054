"""Measure the "semantic prior from the backbone's ImageNet head" lever (issue 15) before building it.

    .venv/bin/python scripts/semantic_prior_probe.py DATA [--scenes N] [--tau T]

A ConSE bridge (Norouzi et al. 2014): EfficientNet-Lite0's own ImageNet head applied to every cell of its
stride-32 map gives class probabilities per cell; a prompt's object name is tied to the 1000 class names by
MiniLM sentence similarity (softmax at temperature ``tau``), so each cell gets P(named object). For every
scene of the native dataset DATA with at least two visible categories and each category in it, the named
object is "picked" when its mask holds the highest mean prior of the scene's categories (dense); the same
with each object's masked crop classified whole (crop, an upper bound that needs the masks). Prints both
per split (seen / new categories) beside chance (1 / the number of categories in the scene).

A prior that picks the named object less often than the model already does (1 - its wrong-object rate)
adds little as an input: that is what this probe decides.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
import torch
from torch.nn import functional as F

from lgdkit.data.native import decode_seg, read_seg
from lgdkit.data.realism import Lite0Classifier, imagenet_class_names, object_crop
from lgdkit.imageio import read_image
from lgdkit.model.text import TextEncoder

MIN_PX = 30


def dense_logits(clf: Lite0Classifier, x: torch.Tensor) -> torch.Tensor:
    """ImageNet logits of every stride-32 cell: ``[B, 1000, h, w]`` (the head's 1 x 1 layers, unpooled)."""
    t = clf.trunk
    x = F.relu6(t._bn0(t._conv_stem(x)))
    for block in t._blocks:
        x = block(x)
    x = F.relu6(clf._bn1(clf._conv_head(x)))
    return torch.einsum("bchw,kc->bkhw", x, clf._fc.weight) + clf._fc.bias.view(1, -1, 1, 1)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data")
    ap.add_argument("--scenes", type=int, default=150)
    ap.add_argument("--tau", type=float, default=0.05)
    args = ap.parse_args()
    root = Path(args.data)
    new = set(json.loads((root / "info.json").read_text())["category_split"]["new"])
    torch.set_num_threads(1)
    clf = Lite0Classifier().load_packaged_weights()
    text = TextEncoder.from_pretrained().eval()
    names = imagenet_class_names()
    with torch.no_grad():
        E = F.normalize(torch.cat([text.forward_batch(["a photo of a " + n for n in names[i:i + 100]])[2]
                                   for i in range(0, len(names), 100)]), dim=1)
    picked: dict[str, list] = {"seen": [], "new": []}
    scenes = [json.loads(line) for line in (root / "scenes.jsonl").open()][: args.scenes]
    for rec in scenes:
        rgb = read_image(root / rec["image"])
        obj = decode_seg(read_seg(root / rec["seg"]))[0]
        objs = [o for o in rec["objects"] if (obj == o["id"]).sum() >= MIN_PX]
        cats = sorted({o["category"] for o in objs})
        if len(cats) < 2:
            continue
        with torch.no_grad():
            P = dense_logits(clf, clf.preprocess(torch.from_numpy(rgb[None])))[0].softmax(0)
            crops = torch.stack([torch.from_numpy(object_crop(rgb, obj == o["id"])) for o in objs])
            Pc = clf(clf.preprocess(crops)).softmax(1)
            pe = F.normalize(text.forward_batch([c.replace("_", " ") for c in cats])[2], dim=1)
        for ci, c in enumerate(cats):
            w = ((E @ pe[ci]) / args.tau).softmax(0)
            m = torch.einsum("khw,k->hw", P, w)[None, None]
            m = F.interpolate(m, size=rgb.shape[:2], mode="bilinear", align_corners=False)[0, 0].numpy()
            dense: dict[str, float] = {}
            crop: dict[str, float] = {}
            for o, pc in zip(objs, Pc):
                k = o["category"]
                dense[k] = max(dense.get(k, -1.0), float(m[obj == o["id"]].mean()))
                crop[k] = max(crop.get(k, -1.0), float(pc @ w))
            picked["new" if c in new else "seen"].append(
                (max(dense, key=dense.get) == c, max(crop, key=crop.get) == c, 1.0 / len(cats)))
    for split, rows in picked.items():
        a = np.array(rows, dtype=np.float64).reshape(-1, 3)
        dense, crop, chance = a.mean(axis=0) if len(a) else (float("nan"),) * 3
        print(f"{split}: n {len(a)}  dense {dense:.3f}  crop {crop:.3f}  chance {chance:.3f}")


if __name__ == "__main__":
    main()
