"""Subsets of a dataset reader and the train / validation split by scene (used by training and evaluation)."""

from __future__ import annotations

import numpy as np


def split_val(reader, fraction: float = 0.05, limit: int | None = 256, seed: int = 0):
    """Indices (train, val) split by scene (never the same image in both); at most ``limit`` val samples."""
    scene_of = [getattr(reader[i], "scene_id", None) or str(reader[i].image) for i in range(len(reader))]
    scenes = sorted(set(scene_of))
    rng = np.random.default_rng(seed)
    n_val = max(1, int(round(len(scenes) * fraction))) if len(scenes) > 1 else 0
    val_scenes = set(rng.choice(scenes, n_val, replace=False).tolist()) if n_val else set()
    val = [i for i, s in enumerate(scene_of) if s in val_scenes][:limit]
    train = [i for i, s in enumerate(scene_of) if s not in val_scenes]
    return train, val


class Subset:
    """The samples ``idx`` of ``reader``, in that order; every other attribute is the reader's."""

    def __init__(self, reader, idx):
        self.reader, self.idx, self.root = reader, list(idx), reader.root
        self.format_name = getattr(reader, "format_name", "")

    def __len__(self):
        return len(self.idx)

    def __getitem__(self, i):
        return self.reader[self.idx[i]]

    def __getattr__(self, name):
        return getattr(self.reader, name)
