"""Reader for the Cornell grasping dataset.

Layout: ``<root>/<folder>/pcdXXXXcpos.txt`` (positive rectangles: 4 lines "x y" per rectangle, one corner each,
in the order of ``geometry.grasp_corners``), ``pcdXXXXr.png`` (640 x 480 RGB), ``pcdXXXXd.tiff`` (depth,
optional). A rectangle with a NaN corner (they exist) is skipped. Split "base"; no language (prompt "") unless
the root holds a ``prompts.json`` sidecar naming each image's object (``lgdkit.data.sidecar``).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lgdkit.data.sample import GraspFileReader, Sample
from lgdkit.errors import DataFormatError

GRASP_GLOBS = ("pcd*cpos.txt", "*/pcd*cpos.txt")


def read_cornell_rectangles(path: Path) -> np.ndarray:
    """Grasps float32 [N, 5] from a ``pcd*cpos.txt``; rectangles with a NaN corner, or degenerate ones (zero
    width or height, e.g. four equal corners), are dropped."""
    from lgdkit.geometry import from_cornell, valid_grasps

    points = []
    for lineno, line in enumerate(Path(path).read_text().splitlines(), start=1):
        if not line.strip():
            continue
        parts = line.split()
        try:
            if len(parts) != 2:
                raise ValueError
            points.append((float(parts[0]), float(parts[1])))
        except ValueError:
            raise DataFormatError(f"{path.name} line {lineno}: expected 'x y', got {line.strip()[:40]!r}.") from None
    if len(points) % 4:
        raise DataFormatError(f"{path.name}: {len(points)} corner lines, not a multiple of 4 (4 per rectangle).")
    corners = np.asarray(points, dtype=np.float64).reshape(-1, 4, 2)
    keep = np.isfinite(corners).all(axis=(1, 2))
    g = from_cornell(corners[keep]) if keep.any() else np.zeros((0, 5), np.float32)
    return g[valid_grasps(g)]


class CornellDataset(GraspFileReader):
    """One sample per ``pcd*cpos.txt``; id = ``pcdXXXX``."""

    format_name = "cornell"
    grasp_globs = GRASP_GLOBS
    grasp_suffix = "cpos.txt"
    files_described = "Cornell grasp files (*/pcd*cpos.txt)"

    def __getitem__(self, i: int) -> Sample:
        path, stem = self._grasp_file(i)
        image = path.with_name(stem + "r.png")
        depth = path.with_name(stem + "d.tiff")
        if not image.is_file():
            raise DataFormatError(f"{image} is missing (the image of {path.name}).")
        return Sample(id=stem, image=image, **self._language(i), split="base",
                      grasps=read_cornell_rectangles(path), depth=depth if depth.is_file() else None,
                      scene_id=stem)
