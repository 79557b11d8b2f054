"""Turn a dataset into model-ready tensors once: letterboxed images (or cached backbone features), encoded
prompts and ground-truth grasps in model-input pixels. Training and evaluation share this path.

With a frozen backbone the features of every unique image are computed once and cached on disk in lgdkit's
cache folder (``lgdkit.cache.dataset_cache_dir``: ``$LGDKIT_CACHE`` or ``~/.cache/lgdkit``, never the dataset
folder; written atomically), so ablations and baselines on the same data reuse them.
Each cache lists its images (path and size) beside it: a subset of a cached set (a validation split) reads the
cache's rows, and a grown dataset encodes only its new images (its smaller caches, now covered, are removed).
Unique prompts are encoded once (MiniLM is frozen).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from lgdkit.cache import dataset_cache_dir
from lgdkit.logutil import progress

log = logging.getLogger(__name__)


@dataclass
class Prepared:
    """Model-ready view of a dataset (N samples, I unique images, P unique prompts, G grasps per sample)."""

    image_index: np.ndarray  # int [N] -> row of images/features
    prompt_index: np.ndarray  # int [N] -> row of prompt tokens
    grasps: torch.Tensor  # float [N, G, 5] model-input pixels (GT subsampled to G for training)
    grasp_mask: torch.Tensor  # bool [N, G]
    gt_all: list  # per sample: float32 [n, 5] every GT grasp, model-input pixels
    letterbox: np.ndarray  # float [I, 3]: scale, pad_x, pad_y of each image
    features: np.ndarray | None  # float16 [I, C, g, g] (memmap) when the backbone is frozen, its frozen prefix's
    # output [I, Cp, g', g'] when partially frozen (``prefix``)
    images: torch.Tensor | None  # uint8 [I, 3, S, S] otherwise
    prompt_tokens: torch.Tensor  # float16 [P, L, Dt]
    prompt_mask: torch.Tensor  # bool [P, L]
    prompts: list = field(default_factory=list)
    prefix: bool = False  # ``features`` holds the backbone prefix's output (vision_freeze=partial)

    def __len__(self) -> int:
        return len(self.image_index)

    def batch(self, idx: np.ndarray) -> dict:
        """The training batch of samples ``idx`` (see ``LGD.training_loss``)."""
        img = self.image_index[idx]
        out = {"grasps": self.grasps[idx], "grasp_mask": self.grasp_mask[idx]}
        if self.features is not None:
            out["prefix" if self.prefix else "patches"] = torch.from_numpy(
                np.ascontiguousarray(self.features[img])).float()
        else:
            out["image"] = self.images[torch.as_tensor(img)]
        p = torch.as_tensor(self.prompt_index[idx])
        mask = self.prompt_mask[p]
        L = int(mask.sum(1).max())
        out["text_tokens"] = self.prompt_tokens[p, :L].float()
        out["text_mask"] = mask[:, :L]
        return out


def _encoder_settings(model) -> list:
    cfg = model.cfg
    settings = [cfg.vision, cfg.vision_pretrained, cfg.vision_weights, cfg.vision_multi_scale, cfg.image_size]
    # settings added later join the key only when set, so the caches written before them keep their keys
    return (settings + (["fine"] if cfg.vision_fine else []) + (["partial"] if cfg.vision_freeze == "partial" else [])
            + (["bf16"] if getattr(model.core.vision, "bf16", False) else []))  # with_precision("bf16")


def _image_ids(image_paths: list) -> list:
    """[path, file size] of each image: what a feature cache is keyed and indexed by."""
    return [[str(p), os.path.getsize(p)] for p in image_paths]


def _cache_key(model, ids: list) -> str:
    """The cache file's key: the encoder settings and the images' ``_image_ids``."""
    h = hashlib.sha1()
    h.update(json.dumps(_encoder_settings(model)).encode())
    for p, size in ids:
        h.update(p.encode())
        h.update(str(size).encode())
    return h.hexdigest()[:16]


def _caches(root: Path, model) -> list:
    """[(side file, cache .npy, its images as [path, size] lists)] of the feature caches in ``root`` written
    with this model's encoder settings (each cache's ``.paths.json`` lists its images), newest first."""
    settings = _encoder_settings(model)
    sides = sorted(root.glob(f"features_{model.cfg.vision}_{model.cfg.image_size}_*.paths.json"),
                   key=lambda f: f.stat().st_mtime, reverse=True)
    out = []
    for side in sides:
        try:
            meta = json.loads(side.read_text())
        except (OSError, json.JSONDecodeError):
            continue
        if meta.get("encoder") == settings:
            out.append((side, side.with_name(side.name[: -len(".paths.json")] + ".npy"), meta.get("images", [])))
    return out


def _known_rows(root: Path, model) -> dict:
    """(image path, file size) -> (cache file, row) over the complete feature caches in ``root`` (``_caches``);
    the newest cache wins."""
    out: dict = {}
    for _, npy, images in _caches(root, model):
        if not npy.exists() or not npy.with_suffix(".letterbox.npy").exists():
            continue
        for row, (path, size) in enumerate(images):
            out.setdefault((path, size), (npy, row))
    return out


def _drop_superseded(root: Path, model, keep: Path, ids: list) -> None:
    """Delete the feature caches in ``root`` (``_caches``) whose every image is in ``ids``, the images of the
    cache ``keep`` just written: lookups prefer the newest cache, so they would never be read again (a grown
    dataset would otherwise keep every smaller copy of its features). A file another process still has open
    stays readable to it (POSIX); one that cannot be removed is left."""
    have = {tuple(i) for i in ids}
    for side, npy, images in _caches(root, model):
        if npy == keep or not all(tuple(i) in have for i in images):
            continue
        for f in (side, npy, npy.with_suffix(".letterbox.npy")):
            try:
                f.unlink(missing_ok=True)
            except OSError:
                pass
        log.info("removed %s: its images are all in %s", npy.name, keep.name)


def _load_letterboxed(model, path) -> tuple[torch.Tensor, tuple]:
    from lgdkit.imageio import read_image

    img = torch.from_numpy(read_image(path))
    lb, scale, px, py = model.core.letterbox(img)
    return lb[0], (scale, px, py)


def prepare(reader, model, max_grasps: int = 32, cache_dir: str | os.PathLike | None = None,
            empty_prompt: bool = False, batch_size: int = 32, seed: int = 0, show_progress: bool = True) -> Prepared:
    """Compute everything the model needs from ``reader`` (a dataset reader yielding ``Sample``).

    ``cache_dir``: where the feature and prompt caches go (default: ``lgdkit.cache.dataset_cache_dir``)."""
    rng = np.random.default_rng(seed)
    samples = [reader[i] for i in range(len(reader))]
    uniq: dict = {}
    image_index = np.array([uniq.setdefault(str(s.image), len(uniq)) for s in samples], dtype=np.int64)
    image_paths = list(uniq)
    prompts_all = ["" if empty_prompt else s.prompt for s in samples]
    puniq: dict = {}
    prompt_index = np.array([puniq.setdefault(p, len(puniq)) for p in prompts_all], dtype=np.int64)

    # letterbox parameters come from the image sizes alone. A frozen backbone's features are cached; of a
    # partially frozen one, the output of its frozen prefix (the trained rest runs in LGD.batch_features).
    frozen = model.cfg.vision_freeze in ("all", "partial")
    encode = model.image_prefix if model.cfg.vision_freeze == "partial" else model.core.encode_image
    features = images = None
    S = model.cfg.image_size
    lb = np.zeros((len(image_paths), 3), dtype=np.float64)
    cache_file = None
    reuse: dict = {}  # image -> (earlier cache file, row) whose features are copied instead of recomputed
    if frozen:
        root = Path(cache_dir) if cache_dir else dataset_cache_dir(reader.root)
        ids = _image_ids(image_paths)
        key = _cache_key(model, ids)
        cache_file = root / f"features_{model.cfg.vision}_{S}_{key}.npy"
        lb_file = cache_file.with_suffix(".letterbox.npy")
        if cache_file.exists() and lb_file.exists():
            features = np.load(cache_file, mmap_mode="r")
            lb = np.load(lb_file)
            log.info("using cached image features %s", cache_file)
        elif image_paths:
            known = _known_rows(root, model)
            where = [known.get(tuple(i)) for i in ids]
            files = {w[0] for w in where if w is not None}
            if len(files) == 1 and all(w is not None for w in where):  # a subset of one cache: read its rows
                src = files.pop()
                features = np.load(src, mmap_mode="r")
                lb = np.load(src.with_suffix(".letterbox.npy"))
                image_index = np.array([w[1] for w in where], dtype=np.int64)[image_index]
                log.info("using rows of cached image features %s", src)
            else:
                reuse = {i: w for i, w in enumerate(where) if w is not None}
    if features is None:
        feats = None

        def out_rows(shape):
            nonlocal feats
            if feats is None:
                root.mkdir(parents=True, exist_ok=True)
                tmp = cache_file.with_name(cache_file.name + ".tmp.npy")
                feats = np.lib.format.open_memmap(tmp, mode="w+", dtype=np.float16, shape=(len(image_paths),) + shape)
            return feats

        for src in sorted({w[0] for w in reuse.values()}):
            dst = np.array([i for i, w in reuse.items() if w[0] == src])
            rows = np.array([reuse[i][1] for i in dst])
            order = np.argsort(rows)  # read the memmap in file order, a chunk at a time
            dst, rows_sorted = dst[order], rows[order]
            src_feats = np.load(src, mmap_mode="r")
            out = out_rows(src_feats.shape[1:])
            for c in range(0, len(dst), 1024):
                out[dst[c:c + 1024]] = src_feats[rows_sorted[c:c + 1024]]
            lb[dst] = np.load(src.with_suffix(".letterbox.npy"))[rows_sorted]
        if reuse:
            log.info("reusing cached features of %d of %d images", len(reuse), len(image_paths))
        todo = [i for i in range(len(image_paths)) if i not in reuse]
        imgs = [] if not frozen else None
        it = range(0, len(todo), batch_size)
        for start in progress(it, desc="encoding images", disable=not show_progress or None):
            chunk = todo[start:start + batch_size]
            batch = []
            for j in chunk:
                t, params = _load_letterboxed(model, image_paths[j])
                batch.append(t)
                lb[j] = params
            x = torch.stack(batch)
            if frozen:
                with torch.no_grad():
                    f = encode(x.to(model.device)).cpu().numpy().astype(np.float16)
                out_rows(f.shape[1:])[chunk] = f
            else:
                imgs.append(x)
        if frozen:
            feats.flush()
            del feats
            np.save(cache_file.with_suffix(".letterbox.npy"), lb)
            os.replace(cache_file.with_name(cache_file.name + ".tmp.npy"), cache_file)
            side = cache_file.with_suffix(".paths.json")
            tmp = side.with_name(side.name + ".tmp")
            tmp.write_text(json.dumps({"encoder": _encoder_settings(model),
                                       "images": ids}))
            os.replace(tmp, side)
            _drop_superseded(root, model, cache_file, ids)
            features = np.load(cache_file, mmap_mode="r")
        else:
            images = torch.cat(imgs) if imgs else torch.zeros(0, 3, S, S, dtype=torch.uint8)

    # prompts: encode each unique prompt once (cached on disk beside the features: MiniLM is frozen)
    plist = list(puniq)
    key = [model.cfg.text, model.cfg.text_max_len, plist]
    precision = getattr(model.core, "precision", "fp32")  # lgdkit.export.with_precision: bf16/int8 text layers
    if precision != "fp32":
        key.append(precision)  # fp32 keeps the keys of the caches written before precisions existed
    h = hashlib.sha1(json.dumps(key).encode()).hexdigest()[:16]
    pcache = (Path(cache_dir) if cache_dir else dataset_cache_dir(reader.root)) / f"prompts_{h}.pt"
    if pcache.exists():
        d = torch.load(pcache, weights_only=True)
        prompt_tokens, prompt_mask = d["tokens"], d["mask"]
    else:
        prompt_tokens, prompt_mask = _encode_prompts(model, plist, show_progress)
        pcache.parent.mkdir(parents=True, exist_ok=True)
        tmp = pcache.with_name(pcache.name + ".tmp")
        torch.save({"tokens": prompt_tokens, "mask": prompt_mask}, tmp)
        os.replace(tmp, pcache)

    # ground truth in model-input pixels
    grasps = torch.zeros(len(samples), max_grasps, 5)
    gmask = torch.zeros(len(samples), max_grasps, dtype=torch.bool)
    gt_all = []
    for i, s in enumerate(samples):
        scale, px, py = lb[image_index[i]]
        g = s.grasps.astype(np.float64).copy()
        g[:, 0] = g[:, 0] * scale + px
        g[:, 1] = g[:, 1] * scale + py
        g[:, 2:4] *= scale
        g = g.astype(np.float32)
        gt_all.append(g)
        if len(g) > max_grasps:
            g = g[rng.choice(len(g), max_grasps, replace=False)]
        grasps[i, : len(g)] = torch.from_numpy(g)
        gmask[i, : len(g)] = True
    return Prepared(image_index, prompt_index, grasps, gmask, gt_all, lb, features, images, prompt_tokens,
                    prompt_mask, plist, prefix=model.cfg.vision_freeze == "partial")


def _encode_prompts(model, plist: list, show_progress: bool) -> tuple[torch.Tensor, torch.Tensor]:
    """-> float16 tokens [P, L, Dt], bool mask [P, L]."""
    toks, masks = [], []
    for start in progress(range(0, len(plist), 256), desc="encoding prompts", disable=not show_progress or None):
        t, m = model.encode_prompts(plist[start:start + 256])
        toks.append(t.cpu().half())
        masks.append(m.cpu())
    model.prompt_cache.clear()  # the prepared tensors hold them now
    L = max(t.shape[1] for t in toks) if toks else 1
    Dt = toks[0].shape[2] if toks else 1
    prompt_tokens = torch.zeros(len(plist), L, Dt, dtype=torch.float16)
    prompt_mask = torch.zeros(len(plist), L, dtype=torch.bool)
    row = 0
    for t, m in zip(toks, masks):
        prompt_tokens[row:row + t.shape[0], : t.shape[1]] = t
        prompt_mask[row:row + t.shape[0], : t.shape[1]] = m
        row += t.shape[0]
    return prompt_tokens, prompt_mask
