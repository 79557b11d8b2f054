"""Procedural textures (numpy) and pybullet_data textures, named by strings so a scene spec stays JSON-able.

A texture name is either ``"proc/<kind>/<tone>/<seed>"`` (generated here; ``tone`` = ``grey`` for coloured
objects, where it only modulates brightness, or ``color`` for tables and backgrounds),
``"data/<path>"`` (a file inside ``pybullet_data``) or ``"asset/<file>"`` (a photographic surface of an
asset library, ``<library>/surfaces/<file>``, resolved against the library root the caller names).
``texture_file`` turns a name into a PNG path, generating and caching procedural ones under
``texture_cache_dir()``; ``load_texture`` loads it into a client.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from lgdkit.scene.colors import OBJECT_TEXTURE_RANGE

PROC_KINDS = ("noise", "wood", "stripes", "gradient", "checker", "dots", "marble")
# Procedural seeds are drawn from a small bank so workers hit the file cache.
PROC_SEEDS = 48
TEXTURE_PX = 128
DATA_TEXTURE_PX = 256
# pybullet_data images that look like table tops, floors and walls.
DATA_TEXTURES = (
    "table/table.png",
    "tray/tray.jpg",
    "checker_blue.png",
    "tex256.png",
    "jenga/jenga.png",
    "domino/domino.jpg",
    "roboschool/models_outdoor/stadium/stadium_grass.jpg",
)


def texture_cache_dir() -> Path:
    """Where generated texture PNGs live (in lgdkit's cache folder, ``lgdkit.cache.cache_root``)."""
    from lgdkit.cache import cache_root

    return cache_root() / "textures-v1"


def _smooth_noise(rng: np.random.Generator, n: int, cells: int) -> np.ndarray:
    import cv2

    coarse = rng.random((cells, cells)).astype(np.float32)
    return cv2.resize(coarse, (n, n), interpolation=cv2.INTER_CUBIC)


def _fractal(rng: np.random.Generator, n: int) -> np.ndarray:
    out = np.zeros((n, n), np.float32)
    for i, cells in enumerate((4, 8, 16, 32)):
        out += _smooth_noise(rng, n, cells) * 0.5**i
    out -= out.min()
    return out / max(float(out.max()), 1e-6)


def procedural_pattern(kind: str, seed: int, n: int = TEXTURE_PX) -> np.ndarray:
    """A grey pattern ``float32 [n, n]`` in [0, 1]."""
    rng = np.random.default_rng([PROC_KINDS.index(kind), seed])
    y, x = np.mgrid[0:n, 0:n].astype(np.float32) / n
    if kind == "noise":
        g = _fractal(rng, n)
    elif kind == "wood":
        warp = _fractal(rng, n)
        freq = rng.uniform(8, 20)
        g = 0.5 + 0.5 * np.sin(2 * np.pi * (freq * (y + 0.15 * warp) + 0.3 * x))
        g = 0.6 * g + 0.4 * _smooth_noise(rng, n, 64)
    elif kind == "stripes":
        ang = rng.uniform(0, np.pi)
        freq = rng.integers(3, 12)
        g = (np.sin(2 * np.pi * freq * (np.cos(ang) * x + np.sin(ang) * y)) > 0).astype(np.float32)
    elif kind == "gradient":
        ang = rng.uniform(0, 2 * np.pi)
        g = np.cos(ang) * x + np.sin(ang) * y
        g = (g - g.min()) / max(float(g.max() - g.min()), 1e-6)
    elif kind == "checker":
        k = int(rng.integers(2, 9))
        g = ((np.floor(x * k) + np.floor(y * k)) % 2).astype(np.float32)
    elif kind == "dots":
        k = int(rng.integers(4, 12))
        fx, fy = (x * k) % 1 - 0.5, (y * k) % 1 - 0.5
        g = (fx**2 + fy**2 < rng.uniform(0.04, 0.15)).astype(np.float32)
    elif kind == "marble":
        warp = _fractal(rng, n)
        g = 0.5 + 0.5 * np.sin(2 * np.pi * (rng.uniform(2, 6) * x + 4.0 * warp))
    else:  # pragma: no cover - names come from PROC_KINDS
        raise KeyError(kind)
    return g.astype(np.float32)


def procedural_image(kind: str, tone: str, seed: int, n: int = TEXTURE_PX) -> np.ndarray:
    """``uint8 [n, n, 3]`` RGB. ``grey`` tone stays within ``OBJECT_TEXTURE_RANGE``; ``color`` blends two hues."""
    g = procedural_pattern(kind, seed, n)
    if tone == "grey":
        lo, hi = OBJECT_TEXTURE_RANGE
        img = np.repeat((lo + (hi - lo) * g)[..., None], 3, axis=2)
    else:
        rng = np.random.default_rng([99, PROC_KINDS.index(kind), seed])
        c0, c1 = rng.uniform(0.15, 0.95, size=(2, 3))
        img = c0 * (1 - g[..., None]) + c1 * g[..., None]
    return np.clip(img * 255 + 0.5, 0, 255).astype(np.uint8)


def sample_texture_name(rng: np.random.Generator, tone: str, allow_data: bool = True) -> str:
    """A random texture name (procedural, or with ``allow_data`` sometimes a pybullet_data image)."""
    if allow_data and rng.random() < 0.3:
        return "data/" + DATA_TEXTURES[int(rng.integers(len(DATA_TEXTURES)))]
    kind = PROC_KINDS[int(rng.integers(len(PROC_KINDS)))]
    return f"proc/{kind}/{tone}/{int(rng.integers(PROC_SEEDS))}"


def texture_file(name: str, assets_root: str | None = None) -> Path:
    """PNG/JPG path for a texture name; procedural ones are generated once and cached (atomic write)."""
    import cv2

    from lgdkit.errors import InputError

    if name.startswith("asset/"):
        if not assets_root:
            raise InputError(f"texture {name!r} belongs to an asset library, and none is given.")
        path = Path(assets_root) / "surfaces" / name[len("asset/"):]
        if not path.is_file():
            raise InputError(f"texture {path} is missing from the asset library (rebuild it).")
        return path
    if name.startswith("data/"):
        # pybullet_data's images are up to 2048 px; loading those costs ~0.1 s each, so use a small copy.
        import pybullet_data

        rel = name[len("data/"):]
        path = texture_cache_dir() / ("data_" + rel.replace("/", "_").rsplit(".", 1)[0] + ".png")
        if not path.exists():
            src = cv2.imread(str(Path(pybullet_data.getDataPath()) / rel), cv2.IMREAD_COLOR)
            img = cv2.resize(src, (DATA_TEXTURE_PX, DATA_TEXTURE_PX), interpolation=cv2.INTER_AREA)
            _write_png(path, img)
        return path
    _, kind, tone, seed = name.split("/")
    path = texture_cache_dir() / f"{kind}_{tone}_{seed}.png"
    if not path.exists():
        _write_png(path, procedural_image(kind, tone, int(seed))[:, :, ::-1])
    return path


def _write_png(path: Path, bgr: np.ndarray) -> None:
    """Write atomically (workers may race to create the same cached file)."""
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(f".{os.getpid()}.tmp.png")
    cv2.imwrite(str(tmp), bgr)
    os.replace(tmp, path)


def load_texture(client, name: str, assets_root: str | None = None) -> int:
    """Load a texture into a pybullet client; returns its texture unique id."""
    return int(client.loadTexture(str(texture_file(name, assets_root))))
