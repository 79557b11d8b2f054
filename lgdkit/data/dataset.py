"""A PyTorch ``Dataset`` over any reader: letterbox to the model size, augment, pad grasps, collate.

Every geometric step is an exact map on continuous pixel coordinates (``lgdkit.geometry``), applied to the
image, the target mask and the grasps alike: integer crop (zoom) -> letterbox -> flip -> rotation by a
multiple of 90 degrees. Colour jitter only touches pixel values, within bounds that keep a colour word true
(see ``Augment``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch

from lgdkit.data.sample import Sample, SampleReader
from lgdkit.errors import DataFormatError
from lgdkit.geometry import Letterbox


@dataclass
class Augment:
    """Training augmentations; each is drawn independently per sample (and per epoch, see ``set_epoch``)."""

    rotate90: bool = True
    """Rotate by 0, 90, 180 or 270 degrees (uniformly)."""
    flip: bool = True
    """Mirror left-right with probability 1/2 (with the rotations this gives all 8 square symmetries)."""
    zoom_min: float = 0.5
    """Crop a window of ``zoom`` times the image size, zoom uniform in [zoom_min, 1] (1 = no zoom); the window
    always holds the centre of at least one grasp; grasps whose centre leaves it (or comes within half a pixel
    of its edge) are dropped."""
    zoom_prob: float = 0.5
    """Probability of zooming at all."""
    brightness: float = 0.2
    """Pixel values scaled by a factor uniform in [1 - b, 1 + b]."""
    contrast: float = 0.2
    """Deviation from the mean grey scaled by a factor uniform in [1 - c, 1 + c]."""
    saturation: float = 0.2
    """HSV saturation scaled by a factor uniform in [1 - s, 1 + s]."""
    hue_deg: float = 5.0
    """HSV hue shifted by at most this many degrees. Colour words sit 25-60 degrees apart on the hue circle
    (red 0, orange ~30, yellow ~55, green ~120, blue ~220, purple ~280, pink ~330), so a band's boundary is at
    least ~12 degrees from its centre: +-5 keeps a rendered "red" red. Keep it below 10."""

    def __post_init__(self) -> None:
        if not 0 < self.zoom_min <= 1:
            raise ValueError("zoom_min must be in (0, 1]")
        if not 0 <= self.hue_deg <= 10:
            raise ValueError("hue_deg must be in [0, 10] degrees, or colour words stop being true")
        for name in ("brightness", "contrast", "saturation"):
            if not 0 <= getattr(self, name) < 0.5:
                raise ValueError(f"{name} must be in [0, 0.5)")


def colour_jitter(image: np.ndarray, rng: np.random.Generator, aug: Augment) -> np.ndarray:
    """uint8 [H, W, 3] RGB -> jittered copy (hue, saturation, brightness, contrast; bounds in ``aug``)."""
    import cv2

    if image.size == 0:
        return image.copy()
    x = image.astype(np.float32) / 255.0
    hsv = cv2.cvtColor(x, cv2.COLOR_RGB2HSV)  # H in degrees [0, 360), S and V in [0, 1]
    hsv[..., 0] = np.mod(hsv[..., 0] + rng.uniform(-aug.hue_deg, aug.hue_deg), 360.0)
    hsv[..., 1] = np.clip(hsv[..., 1] * rng.uniform(1 - aug.saturation, 1 + aug.saturation), 0, 1)
    x = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)
    x = x * rng.uniform(1 - aug.brightness, 1 + aug.brightness)
    mean = float(x.mean())
    x = (x - mean) * rng.uniform(1 - aug.contrast, 1 + aug.contrast) + mean
    return np.clip(np.rint(x * 255.0), 0, 255).astype(np.uint8)


def zoom_window(rng: np.random.Generator, hw: tuple[int, int], centres: np.ndarray,
                aug: Augment) -> tuple[int, int, int, int] | None:
    """The zoom step's integer window ``(x0, y0, w, h)`` in an image of size ``hw`` (H, W), or None when no
    zoom is drawn (probability ``1 - aug.zoom_prob``, or no grasp centre in ``centres`` [N, 2]): ``zoom``
    times the image size, ``zoom`` uniform in ``[aug.zoom_min, 1]``, placed so that one of the centres,
    drawn at random, lies at least half a pixel inside it (on a pixel, not on its edge)."""
    if not (len(centres) and rng.random() < aug.zoom_prob and aug.zoom_min < 1):
        return None
    h, w = hw
    z = rng.uniform(aug.zoom_min, 1.0)
    ch, cw = max(1, int(round(h * z))), max(1, int(round(w * z)))
    gx, gy = centres[rng.integers(len(centres))]
    gx, gy = min(max(float(gx), 0.5), w - 0.5), min(max(float(gy), 0.5), h - 0.5)
    x0 = int(rng.integers(max(0, math.ceil(gx + 0.5 - cw)), min(w - cw, math.floor(gx - 0.5)) + 1))
    y0 = int(rng.integers(max(0, math.ceil(gy + 0.5 - ch)), min(h - ch, math.floor(gy - 0.5)) + 1))
    return x0, y0, cw, ch


def _rot90_matrix(k: int, size: int) -> np.ndarray:
    """Affine [2, 3] of ``np.rot90(img, k)`` on a square ``size`` image (counter-clockwise on screen)."""
    from lgdkit.geometry import rotation_matrix

    return rotation_matrix(k * math.pi / 2, (size / 2, size / 2))


def _letterbox(image: np.ndarray, S: int, **kw) -> tuple[np.ndarray, Letterbox]:
    """``uint8 [H, W, C]`` -> the model's letterbox (``lgdkit.model.letterbox``) as ``uint8 [S, S, C]``, and
    its parameters for ``lgdkit.geometry``'s grasp mapping."""
    from lgdkit.model.letterbox import letterbox, letterbox_fit

    scale, nh, nw, pad_x, pad_y = letterbox_fit(image.shape[0], image.shape[1], S)
    boxed = letterbox(torch.from_numpy(np.ascontiguousarray(image)), S, **kw)[0][0]
    return np.ascontiguousarray(boxed.permute(1, 2, 0).numpy()), Letterbox(scale, pad_x, pad_y, (nh, nw))


class GraspDataset(torch.utils.data.Dataset):
    """Samples of ``reader`` as model inputs.

    ``dataset[i]`` is a dict:

    - ``image``: uint8 tensor [3, S, S], RGB, letterboxed as the model does (``lgdkit.model.letterbox``:
      aspect kept, grey padding), S = ``image_size``;
    - ``grasps``: float32 [max_grasps, 5] (x, y, w, h, theta_rad) in letterboxed pixels, zero rows after the
      real ones; ``grasp_mask``: bool [max_grasps], True for real rows; ``num_grasps``: int, real rows;
    - ``prompt``: str, ``id``: str, ``index``: int, ``split``: str;
    - when the reader has target masks: ``target_mask`` bool [S, S] and ``has_target_mask`` bool (False and an
      all-False mask for a sample whose mask is missing).

    More than ``max_grasps`` grasps: the first ``max_grasps`` without augmentation, a random subset with it.
    ``augment``: False, True (``Augment()`` defaults) or an ``Augment``. Augmentation is a function of
    (``seed``, epoch, index), so runs repeat; call ``set_epoch`` to draw new ones each epoch.
    """

    def __init__(self, reader: SampleReader, image_size: int = 224, augment: bool | Augment = False,
                 seed: int = 0, max_grasps: int = 32):
        self.reader = reader
        self.image_size = int(image_size)
        self.augment = Augment() if augment is True else (augment or None)
        self.seed = int(seed)
        self.max_grasps = int(max_grasps)
        self.epoch = 0
        self.has_masks = type(reader).target_mask is not SampleReader.target_mask

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def __len__(self) -> int:
        return len(self.reader)

    def load(self, index: int) -> tuple[Sample, np.ndarray, np.ndarray | None]:
        """The sample, its RGB image uint8 [H, W, 3] and its target mask bool [H, W] (None if unknown)."""
        from lgdkit.imageio import read_image

        sample = self.reader[index]
        image = read_image(sample.image)
        mask = self.reader.target_mask(sample) if self.has_masks else None
        if mask is not None and mask.shape != image.shape[:2]:
            raise DataFormatError(f"the target mask of sample {sample.id} is {mask.shape[1]}x{mask.shape[0]}, "
                                  f"its image {image.shape[1]}x{image.shape[0]}.")
        return sample, image, mask

    def __getitem__(self, index: int) -> dict:
        from lgdkit.geometry import (
            crop_grasps,
            flip_grasps,
            grasps_to_letterbox,
            transform_grasps,
        )

        sample, image, mask = self.load(index)
        grasps = sample.grasps[:, :5].astype(np.float32)
        S = self.image_size
        rng = np.random.default_rng([self.seed, self.epoch, int(index)]) if self.augment else None
        aug = self.augment

        # 1. zoom: an integer crop holding at least one grasp centre; grasps whose centre leaves are dropped
        window = zoom_window(rng, image.shape[:2], grasps[:, :2], aug) if aug else None
        if window is not None:
            x0, y0, cw, ch = window
            image = image[y0 : y0 + ch, x0 : x0 + cw]
            mask = None if mask is None else mask[y0 : y0 + ch, x0 : x0 + cw]
            grasps = crop_grasps(grasps, x0, y0)
            inside = ((grasps[:, 0] >= 0.5) & (grasps[:, 0] <= cw - 0.5)
                      & (grasps[:, 1] >= 0.5) & (grasps[:, 1] <= ch - 0.5))
            grasps = grasps[inside]

        # 2. letterbox to S x S, the model's own (colour jitter on the picture only, not on the padding)
        boxed, params = _letterbox(image, S)
        if aug:
            (nh, nw), py, px = params.new_hw, params.pad_y, params.pad_x
            boxed[py : py + nh, px : px + nw] = colour_jitter(boxed[py : py + nh, px : px + nw], rng, aug)
        grasps = grasps_to_letterbox(grasps, params)
        if mask is not None:
            mask = _letterbox(mask[..., None].astype(np.uint8) * 255, S, pad_value=0.0)[0][..., 0] > 127

        # 3. flip and rotation by k * 90 degrees: exact on the square
        if aug and aug.flip and rng.random() < 0.5:
            boxed, grasps = boxed[:, ::-1], flip_grasps(grasps, (S, S), horizontal=True)
            mask = None if mask is None else mask[:, ::-1]
        if aug and aug.rotate90:
            k = int(rng.integers(4))
            if k:
                boxed, grasps = np.rot90(boxed, k), transform_grasps(grasps, _rot90_matrix(k, S))
                mask = None if mask is None else np.rot90(mask, k)

        n = len(grasps)
        if n > self.max_grasps:
            keep = np.sort(rng.choice(n, self.max_grasps, replace=False)) if aug else np.arange(self.max_grasps)
            grasps, n = grasps[keep], self.max_grasps
        padded = np.zeros((self.max_grasps, 5), np.float32)
        padded[:n] = grasps
        out = {
            "image": torch.from_numpy(np.ascontiguousarray(boxed.transpose(2, 0, 1))),
            "grasps": torch.from_numpy(padded),
            "grasp_mask": torch.arange(self.max_grasps) < n,
            "num_grasps": n,
            "prompt": sample.prompt,
            "id": sample.id,
            "index": int(index),
            "split": sample.split,
        }
        if self.has_masks:
            out["has_target_mask"] = mask is not None
            m = np.zeros((S, S), bool) if mask is None else np.ascontiguousarray(mask)
            out["target_mask"] = torch.from_numpy(m)
        return out


def collate_samples(items: list[dict]) -> dict:
    """Batch ``GraspDataset`` items: tensors stacked on a new first axis, ints/bools as tensors, strings as
    lists (``prompt``, ``id``, ``split``)."""
    if not items:
        raise ValueError("cannot collate an empty batch")
    keys = items[0].keys()
    if any(it.keys() != keys for it in items):
        raise ValueError("batch items have different keys (mixing datasets with and without target masks?)")
    batch = {}
    for key in keys:
        vals = [it[key] for it in items]
        if isinstance(vals[0], torch.Tensor):
            batch[key] = torch.stack(vals)
        elif isinstance(vals[0], bool):
            batch[key] = torch.tensor(vals, dtype=torch.bool)
        elif isinstance(vals[0], int):
            batch[key] = torch.tensor(vals, dtype=torch.long)
        else:
            batch[key] = list(vals)
    return batch
