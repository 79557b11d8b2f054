"""Colour names and their albedos, chosen so that each stays recognisable under the lighting we allow.

The albedos are linear RGB in [0, 1] as given to pybullet's ``rgbaColor``. Procedural textures on coloured
objects only modulate brightness (grey values in ``OBJECT_TEXTURE_RANGE``), and the randomised lighting keeps
the light close to white, so the rendered hue is the named one. ``nearest_color_name`` classifies a rendered
pixel colour; the tests use it to check that every colour survives the randomised looks.
"""

from __future__ import annotations

import numpy as np

# name -> albedo (linear RGB). Order matters only for reproducible sampling.
COLORS: dict[str, tuple[float, float, float]] = {
    "red": (0.85, 0.07, 0.07),
    "green": (0.10, 0.62, 0.15),
    "blue": (0.08, 0.22, 0.90),
    "yellow": (0.95, 0.85, 0.08),
    "orange": (1.00, 0.45, 0.02),
    "purple": (0.48, 0.12, 0.68),
    "pink": (1.00, 0.50, 0.75),
    "white": (0.95, 0.95, 0.95),
    "black": (0.06, 0.06, 0.06),
    "brown": (0.42, 0.24, 0.10),
    "grey": (0.48, 0.48, 0.48),
}

COLOR_NAMES: tuple[str, ...] = tuple(COLORS)

# Grey-level range of procedural textures laid over a coloured object: enough to look like a material,
# too little to change the colour word.
OBJECT_TEXTURE_RANGE = (0.78, 1.0)


def rgba(name: str, alpha: float = 1.0) -> list[float]:
    """``[r, g, b, a]`` for pybullet's ``rgbaColor``."""
    return [*COLORS[name], alpha]


def _lab(rgb01: np.ndarray) -> np.ndarray:
    import cv2

    arr = np.clip(np.asarray(rgb01, np.float32).reshape(-1, 1, 3), 0.0, 1.0)
    return cv2.cvtColor(arr, cv2.COLOR_RGB2Lab).reshape(-1, 3)


def _reference_lab() -> np.ndarray:
    # What a top face of each albedo looks like under our mid lighting (shading factor ~0.8 in 8-bit sRGB
    # terms: pybullet writes albedo * shading straight into the 8-bit buffer, no gamma).
    albedo = np.array([COLORS[n] for n in COLOR_NAMES], np.float32)
    return _lab(albedo * 0.8)


def nearest_color_name(rgb_uint8) -> str:
    """Colour name whose rendered appearance is nearest (CIE Lab, lightness half-weighted) to an RGB pixel."""
    lab = _lab(np.asarray(rgb_uint8, np.float32) / 255.0)[0]
    ref = _reference_lab()
    d = (ref - lab) * np.array([0.5, 1.0, 1.0], np.float32)
    return COLOR_NAMES[int(np.argmin((d**2).sum(axis=1)))]
