"""Readers for Grasp-Anything (object level) and Grasp-Anything++ (part-level instructions).

Layouts (REFERENCE.md section 2; docs/formats.md). Grasp-Anything, one directory::

    image/<scene>.jpg                         416 x 416 RGB
    scene_description/<scene>.pkl             pickled (scene_text: str, [object names])   ("prompt/" also read)
    grasp_label_positive/<scene>_<obj>.pt     float32 tensor [N, 6] (quality, x, y, w, h, theta_deg)
                                              ("positive_grasp/" also read)
    mask/<scene>_<obj>.npy                    object mask (optional)

Grasp-Anything++ adds, in its own directory (its images and scene descriptions come from the base set)::

    grasp_instructions/<scene>_<obj>_<part>.pkl   pickled str, e.g. "Lift apple by its skin."
    grasp_label_positive/<scene>_<obj>_<part>.pt  as above ("positive_grasp/" also read)
    part_mask/<scene>_<obj>_<part>.npy            uint8 {0, 1} part mask (optional)

Splits: pickled lists of object keys ``"<scene>_<obj>"`` under a split directory (``split_dir``, by default
``split/`` in the dataset directory, as in the official code's ``split/grasp-anything++/test/unseen.obj``):
keys in ``unseen*`` files are "new" (unseen category), everything else "base". ``subset="train"`` (or "test": the
first folder of that name at any depth under the split directory) keeps only the keys listed there. Every pickle goes
through the restricted unpickler and every ``.pt`` through ``torch.load(weights_only=True)``.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from lgdkit.data.safe_load import load_npy, load_pickle_restricted, load_tensor_file
from lgdkit.data.sample import Sample, SampleReader, Target
from lgdkit.errors import DataFormatError, InputError

LABEL_DIRS = ("grasp_label_positive", "positive_grasp")
DESCRIPTION_DIRS = ("scene_description", "prompt")
IMAGE_DIR = "image"
INSTRUCTION_DIR = "grasp_instructions"

# "Lift apple by its skin." / "Grasp the knife by the handle" -> the part named after "by its|the".
# Matched on the instruction without its final [.!] and spaces, from where its trailing run of part-name
# characters starts: the regex then never retries a long run from many places (linear time; the one-regex
# form "...([a-z][a-z \-]*?)\s*[.!]?\s*$" took cubic time on "by its a" + 20,000 spaces + "#").
_PART_RE = re.compile(r"\bby (?:its|the|their) ([a-z][a-z \-]*)$", re.IGNORECASE)
_PART_CHARS = re.compile(r"[a-z \-]*", re.IGNORECASE)


def instruction_part(instruction: str) -> str | None:
    """The part an instruction names after "by its / the / their" at its end, lower-cased; None if none."""
    text = instruction.strip()
    if text[-1:] in (".", "!"):
        text = text[:-1].rstrip()
    run = _PART_CHARS.match(text[::-1]).end()  # the trailing run of part-name characters
    m = _PART_RE.search(text, len(text) - run)
    return m.group(1).lower() if m else None


def _find_dir(root: Path, names) -> Path | None:
    for name in names:
        if (root / name).is_dir():
            return root / name
    return None


def _load_grasps(path: Path) -> np.ndarray:
    from lgdkit.geometry import from_grasp_anything, valid_grasps

    rows = load_tensor_file(path)
    try:
        import torch

        arr = rows.numpy() if isinstance(rows, torch.Tensor) else np.asarray(rows, dtype=np.float32)
    except (TypeError, ValueError):
        raise DataFormatError(f"{path} does not hold a [N, 6] grasp tensor.") from None
    if arr.size and (arr.ndim != 2 or arr.shape[1] != 6):
        raise DataFormatError(f"{path} holds an array of shape {list(arr.shape)}, expected [N, 6] rows "
                              "(quality, x, y, w, h, theta_deg).")
    g = from_grasp_anything(arr.reshape(-1, 6))
    return g[valid_grasps(g)]


def _load_key_lists(split_dir: Path | None, pattern: str) -> set[str] | None:
    """Union of the pickled key lists ``split_dir/**/<pattern>`` (.obj or .pkl); None when there are none."""
    if split_dir is None or not split_dir.is_dir():
        return None
    keys, found = set(), False
    for path in sorted(split_dir.glob(f"**/{pattern}")):
        if not path.is_file() or path.suffix not in (".obj", ".pkl"):
            continue
        obj = load_pickle_restricted(path)
        if not isinstance(obj, (list, tuple)) or not all(isinstance(k, str) for k in obj):
            raise DataFormatError(f"{path} must hold a list of object keys '<scene>_<obj>'.")
        keys.update(obj)
        found = True
    return keys if found else None


def _split_keys(dirs, subset: str | None) -> tuple[set[str], set[str] | None]:
    """(unseen object keys, keys of ``subset`` or None for all) from the first existing split directory."""
    split_dir = next((d for d in dirs if d is not None and d.is_dir()), None)
    if subset is not None:
        # split/<subset>/ or deeper, e.g. the official split/grasp-anything++/test/
        found = None if split_dir is None else next(
            (d for d in sorted(split_dir.glob(f"**/{subset}")) if d.is_dir()), None)
        if found is None:
            raise DataFormatError(f"no split folder '{subset}' (with pickled key lists) under "
                                  f"{split_dir or 'split/'}.")
        split_dir = found
        return _load_key_lists(split_dir, "unseen*") or set(), _load_key_lists(split_dir, "*") or set()
    return _load_key_lists(split_dir, "unseen*") or set(), None


def _read_description(desc_dir: Path, scene: str) -> tuple[str, list[str]]:
    path = desc_dir / f"{scene}.pkl"
    if not path.is_file():
        raise DataFormatError(f"{path} is missing (the scene description of '{scene}').")
    obj = load_pickle_restricted(path)
    if (not isinstance(obj, (list, tuple)) or len(obj) != 2 or not isinstance(obj[0], str)
            or not isinstance(obj[1], (list, tuple)) or not all(isinstance(n, str) for n in obj[1])):
        raise DataFormatError(f"{path} must hold (scene_text, [object names]).")
    return obj[0], list(obj[1])


class GraspAnythingDataset(SampleReader):
    """Grasp-Anything: one sample per ``grasp_label_positive/<scene>_<obj>.pt``; the prompt is the object's
    name from the scene description (the base set has no instructions), ``target.category`` the same.
    ``split_dir`` / ``subset``: see the module docstring."""

    format_name = "grasp-anything"
    _KEY_RE = re.compile(r"^(?P<scene>.+)_(?P<obj>\d+)$")

    def __init__(self, root, split_dir=None, subset: str | None = None):
        self.root = Path(root).absolute()
        if not self.root.is_dir():
            raise InputError(f"dataset directory {self.root} does not exist.")
        self.label_dir = _find_dir(self.root, LABEL_DIRS)
        self.desc_dir = _find_dir(self.root, DESCRIPTION_DIRS)
        self.image_dir = self.root / IMAGE_DIR
        if self.label_dir is None or self.desc_dir is None or not self.image_dir.is_dir():
            raise DataFormatError(f"{self.root} is not a Grasp-Anything directory (needs {IMAGE_DIR}/, "
                                  f"{' or '.join(DESCRIPTION_DIRS)}/ and {' or '.join(LABEL_DIRS)}/).")
        self._unseen, only = _split_keys([Path(split_dir) if split_dir else None, self.root / "split"], subset)
        self._keys = []
        for path in sorted(self.label_dir.glob("*.pt")):
            m = self._KEY_RE.match(path.stem)
            if m and (only is None or path.stem in only):
                self._keys.append((path.stem, m["scene"], int(m["obj"])))

    def __len__(self) -> int:
        return len(self._keys)

    def sample_id(self, i: int) -> str:
        return self._keys[self._check_index(i)][0]

    def __getitem__(self, i: int) -> Sample:
        key, scene, obj = self._keys[self._check_index(i)]
        text, names = _read_description(self.desc_dir, scene)
        if obj >= len(names):
            raise DataFormatError(f"{self.label_dir / (key + '.pt')}: object {obj} is not in the scene "
                                  f"description, which names {len(names)} objects.")
        mask = self.root / "mask" / f"{key}.npy"
        return Sample(
            id=key, image=self.image_dir / f"{scene}.jpg", prompt=names[obj],
            target=Target(object_id=obj, category=names[obj]),
            split="new" if key in self._unseen else "base",
            grasps=_load_grasps(self.label_dir / f"{key}.pt"), scene_id=scene,
            extra={"scene_text": text, **({"mask": mask} if mask.is_file() else {})},
        )

    def target_mask(self, sample: Sample) -> np.ndarray | None:
        path = sample.extra.get("mask")
        return None if path is None else load_npy(path).astype(bool)


class GraspAnythingPPDataset(SampleReader):
    """Grasp-Anything++: one sample per instruction ``grasp_instructions/<scene>_<obj>_<part>.pkl`` that has a
    positive label file. ``images_root`` is the base Grasp-Anything directory (with ``image/`` and the scene
    descriptions); by default the dataset directory itself, else a sibling directory that has them.
    ``target.part`` is read from the instruction ("... by its <part>"), None when it names none.
    ``split_dir`` / ``subset``: see the module docstring.
    """

    format_name = "grasp-anything++"
    _KEY_RE = re.compile(r"^(?P<scene>.+)_(?P<obj>\d+)_(?P<part>\d+)$")

    def __init__(self, root, images_root=None, split_dir=None, subset: str | None = None):
        self.root = Path(root).absolute()
        if not self.root.is_dir():
            raise InputError(f"dataset directory {self.root} does not exist.")
        self.instruction_dir = self.root / INSTRUCTION_DIR
        self.label_dir = _find_dir(self.root, LABEL_DIRS)
        if not self.instruction_dir.is_dir() or self.label_dir is None:
            raise DataFormatError(f"{self.root} is not a Grasp-Anything++ directory (needs {INSTRUCTION_DIR}/ "
                                  f"and {' or '.join(LABEL_DIRS)}/).")
        self.images_root = self._find_images_root(images_root)
        self.image_dir = self.images_root / IMAGE_DIR
        self.desc_dir = _find_dir(self.images_root, DESCRIPTION_DIRS)
        self._unseen, only = _split_keys(
            [Path(split_dir) if split_dir else None, self.root / "split", self.images_root / "split"], subset)
        self._keys = []
        for path in sorted(self.instruction_dir.glob("*.pkl")):
            m = self._KEY_RE.match(path.stem)
            if (m and (self.label_dir / f"{path.stem}.pt").is_file()
                    and (only is None or f"{m['scene']}_{m['obj']}" in only)):
                self._keys.append((path.stem, m["scene"], int(m["obj"]), int(m["part"])))

    def _find_images_root(self, images_root) -> Path:
        def usable(d: Path) -> bool:
            return (d / IMAGE_DIR).is_dir() and _find_dir(d, DESCRIPTION_DIRS) is not None

        if images_root is not None:
            d = Path(images_root).absolute()
            if not usable(d):
                raise DataFormatError(f"{d} has no {IMAGE_DIR}/ and scene descriptions "
                                      f"({' or '.join(DESCRIPTION_DIRS)}/): not a Grasp-Anything directory.")
            return d
        candidates = [self.root] + sorted(p for p in self.root.parent.iterdir() if p.is_dir() and p != self.root)
        for d in candidates:
            if usable(d):
                return d
        raise DataFormatError(f"Grasp-Anything++ at {self.root} needs the base Grasp-Anything images: none found "
                              "in it or beside it; pass images_root (the directory with image/).")

    def __len__(self) -> int:
        return len(self._keys)

    def sample_id(self, i: int) -> str:
        return self._keys[self._check_index(i)][0]

    def __getitem__(self, i: int) -> Sample:
        key, scene, obj, part = self._keys[self._check_index(i)]
        instruction = load_pickle_restricted(self.instruction_dir / f"{key}.pkl")
        if not isinstance(instruction, str):
            raise DataFormatError(f"{self.instruction_dir / (key + '.pkl')} must hold one instruction string.")
        text, names = _read_description(self.desc_dir, scene)
        if obj >= len(names):
            raise DataFormatError(f"{self.label_dir / (key + '.pt')}: object {obj} is not in the scene "
                                  f"description, which names {len(names)} objects.")
        mask = self.root / "part_mask" / f"{key}.npy"
        extra = {"scene_text": text, "part_index": part}
        if mask.is_file():
            extra["mask"] = mask
        return Sample(
            id=key, image=self.image_dir / f"{scene}.jpg", prompt=instruction.strip(),
            target=Target(object_id=obj, category=names[obj], part=instruction_part(instruction)),
            split="new" if f"{scene}_{obj}" in self._unseen else "base",
            grasps=_load_grasps(self.label_dir / f"{key}.pt"), scene_id=scene, extra=extra,
        )

    def target_mask(self, sample: Sample) -> np.ndarray | None:
        path = sample.extra.get("mask")
        return None if path is None else load_npy(path).astype(bool)
