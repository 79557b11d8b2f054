"""Datasets: the native format (writer, reader, validation), readers for Grasp-Anything(++), Cornell and
Jacquard, safe loaders, a PyTorch ``Dataset`` with augmentation, and inspection. See docs/formats.md.

    from lgdkit.data import open_dataset, GraspDataset
    reader = open_dataset("data/sim")            # format auto-detected; reader[i] -> Sample
    train = GraspDataset(reader, image_size=224, augment=True)
"""

from lgdkit.data.formats import FORMATS, detect_format, open_dataset
from lgdkit.data.native import NativeDataset, NativeWriter, decode_seg, encode_seg
from lgdkit.data.sample import Sample, SampleReader, Target

__all__ = [
    "FORMATS", "detect_format", "open_dataset", "NativeDataset", "NativeWriter", "decode_seg", "encode_seg",
    "Sample", "SampleReader", "Target", "GraspDataset", "Augment", "collate_samples", "show_sample",
    "dataset_stats", "validate_dataset",
]

_LAZY = {  # these import torch / drawing code: only on first use
    "GraspDataset": "lgdkit.data.dataset", "Augment": "lgdkit.data.dataset",
    "collate_samples": "lgdkit.data.dataset", "show_sample": "lgdkit.data.inspect",
    "dataset_stats": "lgdkit.data.inspect", "validate_dataset": "lgdkit.data.inspect",
}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'lgdkit.data' has no attribute {name!r}")
