"""Reader for the Cornell grasping dataset.

Layout: ``<root>/<folder>/pcdXXXXcpos.txt`` (positive rectangles: 4 lines "x y" per rectangle, one corner each,
in the order of ``geometry.grasp_corners``), ``pcdXXXXr.png`` (640 x 480 RGB), ``pcdXXXXd.tiff`` (depth,
optional). A rectangle with a NaN corner (they exist) is skipped. No language: prompt "" and split "base".
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from lgdkit.data.sample import Sample, SampleReader, Target
from lgdkit.errors import DataFormatError, InputError

GRASP_GLOBS = ("pcd*cpos.txt", "*/pcd*cpos.txt")


def read_cornell_rectangles(path: Path) -> np.ndarray:
    """Grasps float32 [N, 5] from a ``pcd*cpos.txt``; rectangles with a NaN corner are dropped."""
    from lgdkit.geometry import from_cornell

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
    return from_cornell(corners[keep]) if keep.any() else np.zeros((0, 5), np.float32)


class CornellDataset(SampleReader):
    """One sample per ``pcd*cpos.txt``; id = ``pcdXXXX``."""

    format_name = "cornell"

    def __init__(self, root):
        self.root = Path(root).absolute()
        if not self.root.is_dir():
            raise InputError(f"dataset directory {self.root} does not exist.")
        self._files = sorted({p for g in GRASP_GLOBS for p in self.root.glob(g)})
        if not self._files:
            raise DataFormatError(f"{self.root} holds no Cornell grasp files (*/pcd*cpos.txt).")

    def __len__(self) -> int:
        return len(self._files)

    def sample_id(self, i: int) -> str:
        return self._files[self._check_index(i)].name[: -len("cpos.txt")]

    def __getitem__(self, i: int) -> Sample:
        path = self._files[self._check_index(i)]
        stem = path.name[: -len("cpos.txt")]
        image = path.with_name(stem + "r.png")
        depth = path.with_name(stem + "d.tiff")
        if not image.is_file():
            raise DataFormatError(f"{image} is missing (the image of {path.name}).")
        return Sample(id=stem, image=image, prompt="", target=Target(object_id=-1, category=""), split="base",
                      grasps=read_cornell_rectangles(path), depth=depth if depth.is_file() else None,
                      scene_id=stem)
