"""Augmented views of a native dataset, written as a dataset of their own (``lgdkit data augment``).

Training with a frozen backbone reads each image's cached features (``lgdkit.prepare``), so without this it
sees every image exactly as rendered, epoch after epoch. ``augment_dataset`` writes ``views`` views of every
scene that holds a sample. A view is the scene zoomed into (a window that holds a ground-truth grasp centre,
resized back to the image size), turned by a multiple of 90 degrees (square images only) and colour-jittered,
with the settings of ``lgdkit.data.dataset.Augment`` (its ``flip`` is not used: a mirror image shows mirrored
print and logos, which no photograph does, and no camera takes it). Its depth and segmentation go through the
same map (nearest-neighbour), every sample's grasps too (``lgdkit.geometry.transform_grasps``; a grasp whose
centre leaves the window is dropped, a sample left without grasps too), and the camera becomes the one that
takes the view: the zoom scales and shifts ``K``, the turn rolls the camera about its optical axis, so scene
points still project where the view shows them. Prompts are unchanged (they name no image direction). Train on
the union: ``lgdkit train --data SRC --data OUT``.

Each view is a function of (``seed``, scene id, view index), so a rerun repeats it, and the writer is
``NativeWriter``'s: kill-safe, and a rerun continues where a stopped run ended.
"""

from __future__ import annotations

import math
import zlib
from dataclasses import asdict
from pathlib import Path

import numpy as np

from lgdkit.data.dataset import Augment, colour_jitter, zoom_window
from lgdkit.errors import InputError

MAX_VIEWS = 16


def view_transform(rng: np.random.Generator, hw: tuple[int, int], centres: np.ndarray, aug: Augment) -> dict:
    """One view's draw for an image of size ``hw`` (H, W) whose grasp centres are ``centres`` [N, 2]:
    ``{"window": (x0, y0, cw, ch) or None, "k": quarter turns, "M": 3x3 affine, "R": 2x2 turn}``; ``M`` maps
    the source image's continuous pixel coordinates (pixel i's centre at i + 0.5) to the view's, ``R`` is its
    rotation part."""
    H, W = hw
    M = np.eye(3)
    window = zoom_window(rng, hw, centres, aug)
    if window is not None:
        x0, y0, cw, ch = window
        M = np.array([[W / cw, 0.0, -x0 * W / cw], [0.0, H / ch, -y0 * H / ch], [0.0, 0.0, 1.0]])
    k = int(rng.integers(4)) if aug.rotate90 and H == W else 0
    R = np.rint([[math.cos(k * math.pi / 2), math.sin(k * math.pi / 2)],
                 [-math.sin(k * math.pi / 2), math.cos(k * math.pi / 2)]])  # rotation_matrix's, exact
    turn = np.eye(3)
    turn[:2, :2], turn[:2, 2] = R, np.array([W / 2, H / 2]) - R @ np.array([W / 2, H / 2])
    return {"window": window, "k": k, "M": turn @ M, "R": R}


def view_camera(camera: dict, t: dict) -> dict:
    """The scene record's ``camera`` {K, T_world_camera, width, height} of the camera that takes the view
    ``t`` (``view_transform``): the view's pixel of a scene point is ``M`` applied to the source's. With the
    source's ``K`` = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]], the linear part of ``M`` times ``diag(fx, fy)``
    factors as ``diag(f') R`` (a quarter turn swaps fx and fy): the new ``K`` has focal lengths ``f'`` and
    principal point ``M (cx, cy)``, and the camera is rolled by ``R`` about its optical axis."""
    K = np.asarray(camera["K"], np.float64)
    M, R = t["M"], t["R"]
    D = M[:2, :2] @ K[:2, :2] @ R.T  # diagonal: M's linear part is R times a positive diagonal scale
    K_new = np.eye(3)
    K_new[0, 0], K_new[1, 1] = D[0, 0], D[1, 1]
    K_new[:2, 2] = M[:2, :2] @ K[:2, 2] + M[:2, 2]
    roll = np.eye(4)
    roll[:2, :2] = R.T  # camera-frame points of the new camera: R3 @ p, so T_world_camera' = T_world_camera R3^T
    out = dict(camera)
    out["K"] = K_new.tolist()
    out["T_world_camera"] = (np.asarray(camera["T_world_camera"], np.float64) @ roll).tolist()
    return out


def apply_view(image: np.ndarray, t: dict, nearest: bool = False) -> np.ndarray:
    """``image`` [H, W(, C)] through the view ``t`` of ``view_transform`` (crop, resize back, turn)."""
    import cv2

    H, W = image.shape[:2]
    out = image
    if t["window"] is not None:
        x0, y0, cw, ch = t["window"]
        out = cv2.resize(np.ascontiguousarray(out[y0:y0 + ch, x0:x0 + cw]), (W, H),
                         interpolation=cv2.INTER_NEAREST if nearest else cv2.INTER_LINEAR)
    if t["k"]:
        out = np.rot90(out, t["k"])
    return np.ascontiguousarray(out)


def _view_samples(samples: list, M: np.ndarray, hw: tuple[int, int], suffix: str) -> list:
    """The scene's sample records with their grasps mapped by ``M``; grasps whose centre leaves the image are
    dropped, and samples left without grasps."""
    from lgdkit.geometry import transform_grasps

    H, W = hw
    out = []
    for s in samples:
        g = transform_grasps(np.asarray(s["grasps"], np.float64).reshape(-1, 5), M)
        keep = (g[:, 0] >= 0.5) & (g[:, 0] <= W - 0.5) & (g[:, 1] >= 0.5) & (g[:, 1] <= H - 0.5)
        if not keep.any():
            continue
        rec = dict(s)
        rec["id"] = f"{s['id']}{suffix}"
        rec["grasps"] = g[keep]
        if "scores" in rec and len(rec["scores"]) == len(g):
            rec["scores"] = list(np.asarray(rec["scores"])[keep])
        out.append(rec)
    return out


def augment_dataset(src, out, views: int = 2, seed: int = 0, augment: Augment | None = None,
                    show_progress: bool = True) -> dict:
    """Write ``views`` augmented views of every scene of the native dataset ``src`` that holds a sample into
    the native dataset ``out`` (see the module docstring); a rerun continues a stopped one. Returns a summary:
    scenes and samples written now and in total, elapsed seconds."""
    import time

    from lgdkit.data.formats import detect_format
    from lgdkit.data.native import NativeDataset, NativeWriter, read_seg
    from lgdkit.imageio import read_image
    from lgdkit.logutil import progress

    if not 1 <= int(views) <= MAX_VIEWS:
        raise InputError(f"--views must be between 1 and {MAX_VIEWS}.")
    src_root, out_root = Path(src).absolute(), Path(out).absolute()
    if not src_root.is_dir():
        raise InputError(f"dataset directory {src_root} does not exist.")
    if detect_format(src_root) != "native":
        raise InputError(f"{src_root} is not a native lgdkit dataset: augmentation maps its depth, segmentation "
                         f"and camera too, which only the native format holds.")
    if out_root == src_root or src_root in out_root.parents:
        raise InputError("The augmented dataset must be written outside the source dataset's folder.")
    aug = augment or Augment()
    ds = NativeDataset(src_root)
    by_scene: dict = {}
    for i in range(len(ds)):
        s = ds[i]
        t = s.target
        by_scene.setdefault(s.scene_id, []).append({
            "id": s.id, "prompt": s.prompt, "split": s.split, "grasps": s.grasps, "template": s.template,
            "target": {"object_id": t.object_id, "category": t.category, "color": t.color, "part": t.part},
            **s.extra})
    info = {k: v for k, v in ds.info.items() if k not in ("format", "counts")}
    info["augmented_from"] = {"path": str(src_root), "views": int(views), "seed": int(seed),
                              "augment": asdict(aug), "source_counts": ds.info.get("counts")}
    t0 = time.perf_counter()
    new_scenes = new_samples = 0
    with NativeWriter(out_root, info, resume=True) as writer:
        done = writer.done_scene_ids()
        todo = {sid: [v for v in range(int(views)) if f"{sid}_a{v}" not in done] for sid in ds.scenes
                if sid in by_scene}
        todo = {sid: vs for sid, vs in todo.items() if vs}
        bar = progress(total=sum(len(vs) for vs in todo.values()), desc="augment", unit="view",
                       **({} if show_progress else {"disable": True}))
        for sid, vs in todo.items():  # each scene's files are read once for all of its views
            scene = ds.scenes[sid]
            samples = by_scene[sid]
            rgb = read_image(src_root / scene["image"])
            seg = read_seg(src_root / scene["seg"])
            depth = np.load(src_root / scene["depth"]).astype(np.float32) if scene.get("depth") else None
            H, W = rgb.shape[:2]
            centres = np.concatenate([np.asarray(s["grasps"], np.float64).reshape(-1, 5)[:, :2] for s in samples])
            for v in vs:
                rng = np.random.default_rng([int(seed), zlib.crc32(sid.encode()), v])
                t = view_transform(rng, (H, W), centres, aug)
                view_rgb = colour_jitter(apply_view(rgb, t), rng, aug)
                suffix = f"_a{v}"
                recs = _view_samples(samples, t["M"], (H, W), suffix)
                rec = {k: val for k, val in scene.items() if k not in ("image", "depth", "seg")}
                rec.update(scene_id=f"{sid}{suffix}", camera=view_camera(scene["camera"], t),
                           view={"of": sid, "window": t["window"], "quarter_turns": t["k"], "map": t["M"].tolist()})
                writer.write_scene(rec, view_rgb, None if depth is None else apply_view(depth, t, nearest=True),
                                   apply_view(seg, t, nearest=True), recs)
                new_scenes += 1
                new_samples += len(recs)
                bar.update(1)
        bar.close()
        counts = writer.counts
    return {"out_dir": str(out_root), "views": int(views), "scenes_written": new_scenes,
            "samples_written": new_samples, "scenes_total": counts["scenes"], "samples_total": counts["samples"],
            "elapsed_s": round(time.perf_counter() - t0, 1)}
