"""Reader for the Jacquard dataset.

Layout: ``<root>/.../<name>_grasps.txt`` with lines ``x;y;theta_deg;w;h`` (1024 x 1024 pixels, theta clockwise
on screen, see ``geometry.from_jacquard``), beside ``<name>_RGB.png``, ``<name>_perfect_depth.tiff`` and
``<name>_mask.png`` (optional). Split "base"; no language (prompt "") unless the root holds a ``prompts.json``
sidecar naming each image's object (``lgdkit.data.sidecar``); the object mask is the target mask.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lgdkit.data.sample import GraspFileReader, Sample
from lgdkit.errors import DataFormatError

GRASP_GLOBS = ("*_grasps.txt", "*/*_grasps.txt", "*/*/*_grasps.txt")
SUFFIX = "_grasps.txt"


def read_jacquard_grasps(path: Path) -> np.ndarray:
    """Grasps float32 [N, 5] from a Jacquard ``*_grasps.txt``."""
    from lgdkit.geometry import from_jacquard, valid_grasps

    rows = []
    for lineno, line in enumerate(Path(path).read_text().splitlines(), start=1):
        if not line.strip():
            continue
        try:
            vals = [float(v) for v in line.strip().split(";")]
            if len(vals) != 5:
                raise ValueError
        except ValueError:
            raise DataFormatError(f"{path.name} line {lineno}: expected 'x;y;theta;w;h', "
                                  f"got {line.strip()[:40]!r}.") from None
        rows.append(vals)
    g = from_jacquard(np.asarray(rows, dtype=np.float64).reshape(-1, 5))
    return g[valid_grasps(g)]


class JacquardDataset(GraspFileReader):
    """One sample per ``*_grasps.txt``; id = the file name without ``_grasps.txt``."""

    format_name = "jacquard"
    grasp_globs = GRASP_GLOBS
    grasp_suffix = SUFFIX
    files_described = "Jacquard grasp files (*_grasps.txt)"

    def __getitem__(self, i: int) -> Sample:
        path, stem = self._grasp_file(i)
        image = path.with_name(stem + "_RGB.png")
        depth = path.with_name(stem + "_perfect_depth.tiff")
        mask = path.with_name(stem + "_mask.png")
        if not image.is_file():
            raise DataFormatError(f"{image} is missing (the image of {path.name}).")
        return Sample(id=stem, image=image, **self._language(i), split="base",
                      grasps=read_jacquard_grasps(path), depth=depth if depth.is_file() else None,
                      scene_id=stem, extra={"mask": mask} if mask.is_file() else {})

    def target_mask(self, sample: Sample) -> np.ndarray | None:
        import cv2

        path = sample.extra.get("mask")
        if path is None:
            return None
        from lgdkit.imageio import decode_unchanged

        m = decode_unchanged(path, "mask")  # behind the pixel cap, regular files only
        if m is None:
            raise DataFormatError(f"{path} is not a readable mask image.")
        if m.ndim == 3:
            m = cv2.cvtColor(m[:, :, :3], cv2.COLOR_BGR2GRAY)
        return m > 127
