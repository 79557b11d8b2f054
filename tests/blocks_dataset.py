"""A tiny native dataset written through NativeWriter: two coloured blocks per scene, the prompt names one.

Used by the model, training and evaluation tests (no pybullet needed, a few milliseconds per scene).
"""

from __future__ import annotations

import numpy as np

from lgdkit.data.native import NativeWriter, encode_seg

COLORS = {"red": (220, 30, 30), "blue": (30, 60, 220), "green": (30, 180, 60), "yellow": (230, 210, 40)}


def make_blocks_dataset(root, scenes: int = 6, size: int = 64, seed: int = 0, new_colors=("yellow",)) -> str:
    rng = np.random.default_rng(seed)
    info = {"generator_version": "test-blocks", "seed": seed, "image_size": size,
            "category_split": {"base": ["block"], "new": ["bar"]}, "heldout_templates": ["t_heldout"]}
    K = [[size, 0, size / 2], [0, size, size / 2], [0, 0, 1]]
    with NativeWriter(root, info, resume=False) as w:
        for s in range(scenes):
            rgb = np.full((size, size, 3), 150, np.uint8)
            obj = np.full((size, size), -1, np.int32)
            part = np.full((size, size), -1, np.int32)
            names = list(rng.choice(list(COLORS), 2, replace=False))
            objects, samples = [], []
            # two non-overlapping blocks: left and right halves
            for k, color in enumerate(names):
                cx = int(size * (0.27 if k == 0 else 0.73) + rng.integers(-3, 4))
                cy = int(size * 0.5 + rng.integers(-12, 13))
                hw, hh = size // 10, size // 5
                rgb[cy - hh:cy + hh, cx - hw:cx + hw] = COLORS[color]
                obj[cy - hh:cy + hh, cx - hw:cx + hw] = k
                part[cy - hh:cy + hh, cx - hw:cx + hw] = 0
                cat = "bar" if color in new_colors else "block"
                objects.append({"id": k, "category": cat, "color": color, "size_word": None, "parts": ["body"],
                                "pose": [0, 0, 0, 0, 0, 0, 1]})
                # grasps across the block's short side (theta = 0: jaws close along x)
                g = [[cx, cy + dy, 2 * hw + 6, 6, 0.0] for dy in (-hh // 2, 0, hh // 2)]
                samples.append({"prompt": f"grasp the {color} {cat}", "split": "new" if cat == "bar" else "base",
                                "target": {"object_id": k, "category": cat, "color": color, "part": None},
                                "grasps": g, "template": "t0"})
            w.write_scene({"scene_id": f"s{s:03d}", "camera": {"K": K, "T_world_camera": np.eye(4).tolist(),
                                                              "width": size, "height": size},
                           "objects": objects}, rgb, None, encode_seg(obj, part), samples)
    return str(root)
