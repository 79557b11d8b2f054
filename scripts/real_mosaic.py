"""Real-image grounding benchmark: 2 x 2 mosaics of the real benchmark's photographs (docs/benchmarks.md, §7).

    python scripts/real_mosaic.py REAL_SET OUT --format cornell|jacquard --split-from DATA [--rounds R] [--seed S]

The real benchmark (scripts/real_bench.py) holds one object per image, so it cannot tell whether a model
grasps the object it was *asked* for. A mosaic puts four of its images, of four different object names, in
the quadrants of one picture (each letterboxed into a square quadrant at the source's resolution, up to
``QUADRANT`` pixels), with one sample per quadrant: the prompt of that image, its grasps moved into the
mosaic. The output is a native dataset (``lgdkit eval --data OUT``), whose segmentation marks each whole
quadrant as its image's object, so ``wrong_object_rate`` is the share of top-1 grasps centred in another
image's quadrant: the grounding error on real pixels. Each image is a target once per round (``--rounds``).

``--split-from DATA``: a native dataset whose ``category_split`` (its training categories, "base") decides
each name's split: a name whose category (spaces as underscores) is a base category is "base", else "new".
Deterministic for a given input and ``--seed``. A development set, like its source: never train on it.

``--format native`` mosaics a rendered dataset of one object per scene (``lgdkit data generate --objects 1 1``)
the same way: the control that tells the mosaic's own difficulty from the photographs'.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np

QUADRANT = 224
"""The largest side of a quadrant: Cornell's 224 x 224 pictures keep their pixels, Jacquard's 1024 shrink."""


def letterbox(rgb: np.ndarray, side: int) -> tuple[np.ndarray, float, float, float]:
    """-> (uint8 [side, side, 3], scale, pad_x, pad_y): ``rgb`` scaled to fit, centred, edges replicated."""
    h, w = rgb.shape[:2]
    s = side / max(h, w)
    nh, nw = max(1, round(h * s)), max(1, round(w * s))
    small = cv2.resize(rgb, (nw, nh), interpolation=cv2.INTER_AREA if s < 1 else cv2.INTER_LINEAR)
    px, py = (side - nw) // 2, (side - nh) // 2
    out = cv2.copyMakeBorder(small, py, side - nh - py, px, side - nw - px, cv2.BORDER_REPLICATE)
    return out, s, float(px), float(py)


def groups_of_four(names: list[str], rng: np.random.Generator) -> list[list[int]]:
    """Indices of ``names`` in groups of four distinct names, every index once (a shuffled greedy pass; the
    few left over, when names run out, join no group)."""
    order = list(rng.permutation(len(names)))
    groups: list[list[int]] = []
    open_: list[list[int]] = []
    for i in order:
        for g in open_:
            if all(names[j] != names[i] for j in g):
                g.append(i)
                if len(g) == 4:
                    groups.append(g)
                    open_.remove(g)
                break
        else:
            open_.append([i])
    return groups


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("real_set", type=Path, help="a real benchmark folder (scripts/real_bench.py OUT/<source>)")
    ap.add_argument("out", type=Path, help="the native dataset to write (must not exist)")
    ap.add_argument("--format", required=True, choices=["cornell", "jacquard", "native"])
    ap.add_argument("--split-from", type=Path, required=True, help="a native dataset naming the base categories")
    ap.add_argument("--rounds", type=int, default=2, help="how often each image is a target (default 2)")
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)

    from lgdkit.data.formats import open_dataset
    from lgdkit.errors import LgdkitError

    if not 1 <= args.rounds <= 20:
        sys.exit(f"--rounds must be 1-20, not {args.rounds}")
    if args.out.exists():
        sys.exit(f"{args.out} exists: choose a new folder")
    try:
        info = json.loads((args.split_from / "info.json").read_text())
        base = set(info["category_split"]["base"])
    except (OSError, ValueError, KeyError, TypeError):
        sys.exit(f"{args.split_from} has no readable info.json with a category_split")
    try:
        reader = open_dataset(args.real_set, format=args.format)
        samples = [reader[i] for i in range(len(reader))]
    except LgdkitError as exc:
        sys.exit(str(exc))
    names = [s.target.category for s in samples]
    if len(set(names)) < 4:
        sys.exit(f"{args.real_set} names {len(set(names))} objects: a mosaic needs 4 different ones")
    split = {n: "base" if n.replace(" ", "_") in base else "new" for n in set(names)}
    info_out = {"built_by": "scripts/real_mosaic.py", "source": args.format, "real_set": str(args.real_set),
                "seed": args.seed, "rounds": args.rounds, "image_size": 2 * QUADRANT,
                "category_split": {"base": sorted(n for n, s in split.items() if s == "base"),
                                   "new": sorted(n for n, s in split.items() if s == "new")}}
    try:
        n_scenes, n_samples = build(samples, names, split, args, info_out)
    except LgdkitError as exc:
        sys.exit(str(exc))
    print(f"{args.out}: {n_scenes} mosaics, {n_samples} samples "
          f"({sum(split[n] == 'base' for n in names)} of {len(names)} images of base categories)")
    return 0


def build(samples: list, names: list, split: dict, args, info_out: dict) -> tuple[int, int]:
    """Write the mosaics; -> (mosaics, samples)."""
    from lgdkit.data.native import NativeWriter, encode_seg
    from lgdkit.imageio import read_image

    Q = QUADRANT
    offsets = [(0, 0), (Q, 0), (0, Q), (Q, Q)]
    eye = [[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0], [0.0, 0.0, 0.0, 1.0]]
    n_scenes = n_samples = 0
    with NativeWriter(args.out, info_out, resume=False) as writer:
        for r in range(args.rounds):
            rng = np.random.default_rng([args.seed, r])
            for gi, group in enumerate(groups_of_four(names, rng)):
                rgb = np.zeros((2 * Q, 2 * Q, 3), np.uint8)
                obj = np.zeros((2 * Q, 2 * Q), np.int64)
                objects, recs = [], []
                for k, (i, (ox, oy)) in enumerate(zip(group, offsets)):
                    s = samples[i]
                    tile, scale, px, py = letterbox(read_image(s.image), Q)
                    rgb[oy:oy + Q, ox:ox + Q] = tile
                    obj[oy:oy + Q, ox:ox + Q] = k
                    g = np.asarray(s.grasps, np.float64).reshape(-1, 5).copy()
                    g[:, 0] = g[:, 0] * scale + px + ox
                    g[:, 1] = g[:, 1] * scale + py + oy
                    g[:, 2:4] *= scale
                    objects.append({"id": k, "category": names[i], "color": None, "size_word": None,
                                    "parts": [], "pose": [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]})
                    recs.append({"prompt": s.prompt, "split": split[names[i]], "grasps": g, "template": None,
                                 "target": {"object_id": k, "category": names[i], "color": None, "part": None},
                                 "source_sample": s.id})
                camera = {"K": [[float(Q), 0.0, float(Q)], [0.0, float(Q), float(Q)], [0.0, 0.0, 1.0]],
                          "T_world_camera": eye, "width": 2 * Q, "height": 2 * Q}
                seg = encode_seg(obj, np.full_like(obj, -1))
                writer.write_scene({"scene_id": f"r{r}_{gi:04d}", "camera": camera, "objects": objects},
                                   rgb, None, seg, recs)
                n_scenes += 1
                n_samples += len(recs)
    return n_scenes, n_samples


if __name__ == "__main__":
    sys.exit(main())
