"""Where lgdkit keeps what it can recompute: ``$LGDKIT_CACHE``, else ``$XDG_CACHE_HOME/lgdkit``, else
``~/.cache/lgdkit``. Never inside a dataset folder (which may be read-only, shared, or under version control).

    features/<dataset name>-<hash of its absolute path>/   image features and encoded prompts (lgdkit.prepare)
    textures-v1/                                          generated scene textures (lgdkit.scene.textures)

Deleting the folder is always safe.
"""

from __future__ import annotations

import hashlib
import os
import re
from pathlib import Path

ENV = "LGDKIT_CACHE"


def cache_root() -> Path:
    """lgdkit's cache folder (created by whoever writes into it)."""
    if os.environ.get(ENV):
        return Path(os.environ[ENV]).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    return (Path(xdg).expanduser() if xdg else Path.home() / ".cache") / "lgdkit"


def dataset_cache_dir(dataset_root: str | os.PathLike) -> Path:
    """The cache folder of one dataset: its name (readable) and a hash of its absolute path (unique)."""
    root = Path(dataset_root).absolute()
    digest = hashlib.sha1(str(root).encode()).hexdigest()[:12]
    name = re.sub(r"[^A-Za-z0-9._-]+", "_", root.name).strip("._") or "dataset"
    return cache_root() / "features" / f"{name}-{digest}"
