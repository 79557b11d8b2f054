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
    source: str | None = None
    """The public dataset the sample came from (from a ``prompts.json`` sidecar); None where not given.
    ``lgdkit eval`` reports success per source."""
    extra: dict = field(default_factory=dict)
    """Format-specific fields (e.g. a Grasp-Anything++ part-mask path under "mask")."""

    def __post_init__(self) -> None:
        self.grasps = np.asarray(self.grasps, dtype=np.float32).reshape(-1, 5)


class SampleReader:
    """What every dataset reader offers: ``len(reader)``, ``reader[i] -> Sample``, ``reader.root``,
    ``reader.format_name``; ``index_of(id)`` and ``target_mask(sample)`` (None where the format has no masks).

    Subclasses set ``root`` and ``format_name`` and implement ``__len__``, ``__getitem__`` and ``sample_id``.
    """

    format_name = ""
    root: Path

    def __len__(self) -> int:
        raise NotImplementedError

    def __getitem__(self, i: int) -> Sample:
        raise NotImplementedError

    def sample_id(self, i: int) -> str:
        """The id of sample ``i`` without loading its labels."""
        raise NotImplementedError

    def index_of(self, sample_id: str) -> int:
        """Index of the sample with this id (InputError when there is none)."""
        from lgdkit.errors import InputError

        if not hasattr(self, "_index_by_id"):
            self._index_by_id = {self.sample_id(i): i for i in range(len(self))}
        try:
            return self._index_by_id[sample_id]
        except KeyError:
            raise InputError(f"no sample with id {sample_id!r} in {self.root}.") from None

    def target_mask(self, sample: Sample) -> np.ndarray | None:
        """bool [H, W] mask of the prompt's target in the sample's image, or None when unknown."""
        return None

    def _check_index(self, i: int) -> int:
        n = len(self)
        if not -n <= i < n:
            raise IndexError(f"sample index {i} out of range for a dataset of {n}")
        return i % n


class GraspFileReader(SampleReader):
    """A reader with one sample per grasp-label file below ``root`` (Cornell, Jacquard).

    Subclasses set ``grasp_globs`` (patterns relative to ``root``), ``grasp_suffix`` (the sample id is the
    file name without it), ``files_described`` (for the "holds no ..." error) and implement ``__getitem__``
    with ``**self._language(i)`` for the prompt, target and source: from ``root/prompts.json`` when there is
    one (``lgdkit.data.sidecar``; every sample must be named), else prompt "" and an unknown target.
    """

    grasp_globs: tuple[str, ...] = ()
    grasp_suffix = ""
    files_described = ""

    def __init__(self, root):
        from lgdkit.errors import DataFormatError, InputError

        self.root = Path(root).absolute()
        if not self.root.is_dir():
            raise InputError(f"dataset directory {self.root} does not exist.")
        self._files = sorted({p for g in self.grasp_globs for p in self.root.glob(g)})
        if not self._files:
            raise DataFormatError(f"{self.root} holds no {self.files_described}.")
        from lgdkit.data.sidecar import PromptSidecar

        sidecar = PromptSidecar.find(self.root, default_source=self.format_name)
        self._entries = None if sidecar is None else sidecar.entries([self.sample_id(i) for i in range(len(self))])

    def __len__(self) -> int:
        return len(self._files)

    def sample_id(self, i: int) -> str:
        return self._grasp_file(i)[1]

    def _language(self, i: int) -> dict:
        """``prompt``, ``target`` and ``source`` of sample ``i`` (keyword arguments of ``Sample``)."""
        entry = None if self._entries is None else self._entries[self._check_index(i)]
        if entry is None:
            return {"prompt": "", "target": Target(object_id=-1, category=""), "source": None}
        return {"prompt": entry.prompt, "target": Target(object_id=-1, category=entry.object),
                "source": entry.source}

    def _grasp_file(self, i: int) -> tuple[Path, str]:
        """The grasp file of sample ``i`` and its id (the file name without ``grasp_suffix``)."""
        path = self._files[self._check_index(i)]
        return path, path.name[: -len(self.grasp_suffix)]
