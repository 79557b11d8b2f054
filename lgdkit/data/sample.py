"""The one sample type every dataset reader yields (native, Grasp-Anything(++), Cornell, Jacquard)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np


@dataclass
class Target:
    """What the prompt refers to."""

    object_id: int
    """Id of the target object in its scene (``scenes.jsonl``); -1 where a format has no object ids."""
    category: str
    """Category name ("mug", "knife", ...); "" where unknown (Cornell, Jacquard)."""
    color: str | None = None
    """Colour word of the object (or of the target part), None where unknown."""
    part: str | None = None
    """Target part name ("handle"), or None for the whole object."""


@dataclass
class Sample:
    """One image x prompt sample with its ground-truth grasps."""

    id: str
    """Unique sample id within the dataset."""
    image: Path
    """Absolute path of the RGB image."""
    prompt: str
    """The instruction; "" for datasets without language (Cornell, Jacquard)."""
    target: Target
    split: str
    """"base" (seen categories) or "new" (unseen categories)."""
    grasps: np.ndarray
    """float32 [N, 5] ground-truth grasps (x, y, w, h, theta_rad) in pixels of ``image``."""
    depth: Path | None = None
    """Absolute path of the depth file (float32 metres), if any."""
    scene_id: str | None = None
    seg: Path | None = None
    """Absolute path of the scene's 16-bit segmentation PNG (native format), if any."""
    template: str | None = None
    """Prompt template id (native format); held-out ones are listed in info.json."""
    extra: dict = field(default_factory=dict)
    """Format-specific fields (e.g. a Grasp-Anything++ part-mask path under "mask")."""

    def __post_init__(self) -> None:
        self.grasps = np.asarray(self.grasps, dtype=np.float32).reshape(-1, 5)
