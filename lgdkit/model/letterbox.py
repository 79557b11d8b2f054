"""The letterbox: any image -> the model's S x S square, aspect kept, centred, grey padding.

The one implementation: the model's pre-processing (``LGDCore``, so train, predict, export and the C++ runner),
the feature caches (``lgdkit.prepare``) and ``GraspDataset`` all call it. Scriptable. The grasp mapping of the
same parameters is ``lgdkit.geometry`` (``Letterbox``, ``grasps_to_letterbox``).
"""

from typing import Tuple

import torch
import torch.nn.functional as F
from torch import Tensor

PAD_VALUE = 114.0
"""The grey of the padding (0-255), the value the shipped default model was trained and evaluated with."""


def letterbox_fit(H: int, W: int, S: int) -> Tuple[float, int, int, int, int]:
    """``(scale, new_h, new_w, pad_x, pad_y)`` that fit an ``H x W`` image into an ``S`` square, centred:
    ``x_dst = scale * x_src + pad_x`` (same for y); the image is resized to ``new_h x new_w`` first. The
    rounding of the shorter side shifts its far edge by at most half a pixel, the only error in the mapping."""
    scale = float(S) / float(max(H, W))
    nh = max(1, min(S, int(round(H * scale))))
    nw = max(1, min(S, int(round(W * scale))))
    return scale, nh, nw, (S - nw) // 2, (S - nh) // 2


def letterbox(image: Tensor, S: int, pad_value: float = PAD_VALUE) -> Tuple[Tensor, float, float, float]:
    """``[H, W, C]`` (uint8, or any dtype holding 0-255) -> ``uint8 [1, C, S, S]``, scale, pad_x, pad_y.

    Resized with bilinear interpolation (antialiased when shrinking), padded with ``pad_value``."""
    H, W = int(image.shape[0]), int(image.shape[1])
    scale, nh, nw, pad_x, pad_y = letterbox_fit(H, W, S)
    x = image.permute(2, 0, 1).unsqueeze(0).float()
    if nh != H or nw != W:
        x = F.interpolate(x, size=[nh, nw], mode="bilinear", align_corners=False, antialias=True)
    canvas = torch.full([1, int(image.shape[2]), S, S], pad_value, device=image.device)
    canvas[:, :, pad_y:pad_y + nh, pad_x:pad_x + nw] = x
    return canvas.round().clamp(0, 255).to(torch.uint8), scale, float(pad_x), float(pad_y)
