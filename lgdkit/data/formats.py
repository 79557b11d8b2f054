"""Dataset layouts: auto-detection and one ``open_dataset`` for all of them."""

from __future__ import annotations

from pathlib import Path

from lgdkit.data.sample import SampleReader
from lgdkit.errors import DataFormatError, InputError

FORMATS = ("native", "grasp-anything", "grasp-anything++", "cornell", "jacquard")


def detect_format(path) -> str:
    """The layout of the dataset directory ``path`` (one of ``FORMATS``).

    native: ``info.json`` + ``manifest.jsonl``; grasp-anything++: ``grasp_instructions/``; grasp-anything:
    ``image/`` with ``grasp_label_positive/`` (or ``positive_grasp/``); cornell: ``pcd*cpos.txt`` files (in
    the directory or one level down); jacquard: ``*_grasps.txt`` files (up to two levels down).
    """
    from lgdkit.data import cornell, grasp_anything, jacquard, native

    root = Path(path)
    if not root.exists():
        raise InputError(f"dataset path {root} does not exist.")
    if not root.is_dir():
        raise InputError(f"dataset path {root} is not a directory.")
    if (root / native.INFO_FILE).is_file() and (root / native.MANIFEST_FILE).is_file():
        return "native"
    if (root / grasp_anything.INSTRUCTION_DIR).is_dir():
        return "grasp-anything++"
    if (root / grasp_anything.IMAGE_DIR).is_dir() and any(
            (root / d).is_dir() for d in grasp_anything.LABEL_DIRS):
        return "grasp-anything"
    if any(next(root.glob(g), None) for g in cornell.GRASP_GLOBS):
        return "cornell"
    if any(next(root.glob(g), None) for g in jacquard.GRASP_GLOBS):
        return "jacquard"
    raise DataFormatError(
        f"{root} is not a dataset lgdkit knows: expected native (info.json + manifest.jsonl), Grasp-Anything "
        "(image/ + grasp_label_positive/), Grasp-Anything++ (grasp_instructions/), Cornell (pcd*cpos.txt) "
        "or Jacquard (*_grasps.txt); see docs/formats.md.")


def open_dataset(path, format: str | None = None, **kwargs) -> SampleReader:
    """A reader for the dataset at ``path``: ``len(reader)``, ``reader[i] -> Sample``.

    ``format``: one of ``FORMATS``, auto-detected when None. ``kwargs`` go to the reader (e.g.
    ``images_root`` for Grasp-Anything++).
    """
    root = Path(path)
    if not root.exists():
        raise InputError(f"dataset path {root} does not exist.")
    fmt = format or detect_format(root)
    if fmt == "native":
        from lgdkit.data.native import NativeDataset as reader
    elif fmt == "grasp-anything":
        from lgdkit.data.grasp_anything import GraspAnythingDataset as reader
    elif fmt == "grasp-anything++":
        from lgdkit.data.grasp_anything import GraspAnythingPPDataset as reader
    elif fmt == "cornell":
        from lgdkit.data.cornell import CornellDataset as reader
    elif fmt == "jacquard":
        from lgdkit.data.jacquard import JacquardDataset as reader
    else:
        raise InputError(f"unknown dataset format {fmt!r}; choose one of {', '.join(FORMATS)}.")
    return reader(root, **kwargs)
