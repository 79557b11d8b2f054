"""The paper's metric: a top-1 grasp succeeds if IoU > 0.25 with some ground-truth rectangle of the prompt's
target and |Δθ| < 30° (mod π). Reported on base ("seen") and new ("unseen") categories and their harmonic
mean H, plus two figures the paper does not report: the wrong-object rate (the top-1 centre lies on another
object than the target, read from the scene segmentation: a language-grounding failure) and the success on
held-out prompt templates (language generalisation), and top-1 / any-of-K success per source (the public
dataset a sample came from, ``Sample.source``). ``evaluate`` is ``lgdkit eval``.
"""

from __future__ import annotations

import logging
import time

import numpy as np
import torch

from lgdkit.data.native import decode_seg, read_seg
from lgdkit.geometry import IOU_THRESHOLD, grasp_success, max_iou, success_any

log = logging.getLogger(__name__)


FAILURES = ("wrong_object", "no_object", "angle", "placement")
"""Why a top-1 grasp failed (``failure_kind``); ``failures`` in the metric dict gives each as a fraction of all
evaluated samples, so success + the four sum to 1."""


def harmonic(a: float | None, b: float | None) -> float | None:
    if a is None or b is None:
        return None
    return 0.0 if a + b == 0 else 2 * a * b / (a + b)


def _rate(x: list) -> float | None:
    return float(np.mean(x)) if x else None


def predict_prepared(model, prep, steps: int, samples: int, ddpm: bool = False, seed: int = 0,
                     batch_size: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """Top-1 grasps [N, 6] (model-input pixels, score last) and all K samples [N, K, 5], for every prepared
    sample."""
    out = np.zeros((len(prep), 6), dtype=np.float32)
    every = np.zeros((len(prep), samples, 5), dtype=np.float32)
    for start in range(0, len(prep), batch_size):
        idx = np.arange(start, min(len(prep), start + batch_size))
        b = prep.batch(idx)
        prompts_tokens, mask = b["text_tokens"].to(model.device), b["text_mask"].to(model.device)
        with torch.no_grad():
            patches = b["patches"].to(model.device) if "patches" in b else model.image_features(b["image"])
            x0, scores, _ = model.core.sample(patches, prompts_tokens, mask, seed + start, steps, samples, ddpm)
            g = model.core.codec.decode(x0)
            best = scores.argmax(dim=1)
            top = g[torch.arange(len(idx)), best]
            out[idx, :5] = top.cpu().numpy()
            out[idx, 5] = scores[torch.arange(len(idx)), best].cpu().numpy()
            every[idx] = g.cpu().numpy()
    return out, every


def failure_kind(top, gts, hit: int | None, target_id: int) -> str:
    """Why a top-1 grasp ``[5]`` failed the paper's test against ``gts [M, 5]``: "wrong_object" (its centre
    lies on another object: ``hit`` is the segmentation's object id there, None when unknown), "no_object"
    (on the background), "angle" (it overlaps some ground-truth rectangle with IoU > 0.25, but none within
    30°) or "placement" (on the target, but no ground-truth rectangle overlaps it enough)."""
    if hit is not None and hit >= 0 and hit != target_id:
        return "wrong_object"
    if hit is not None and hit < 0:
        return "no_object"
    return "angle" if max_iou(top, gts) > IOU_THRESHOLD else "placement"


def score_prepared(model, prep, reader, steps: int = 10, samples: int = 8, sampler: str = "ddim", seed: int = 0,
                   batch_size: int = 64, details: list | None = None) -> dict:
    """Metric dict for a prepared dataset (``lgdkit.prepare.prepare``) whose samples come from ``reader``.

    ``details``: a list that gets one dict per sample: {"index", "success", "failure" (None on success),
    "grasp" [x, y, w, h, theta, score] in the original image's pixels}."""
    model.eval()
    t0 = time.perf_counter()
    top1, every = predict_prepared(model, prep, steps, samples, sampler == "ddpm", seed, batch_size)
    elapsed = time.perf_counter() - t0
    heldout = set(getattr(reader, "heldout_templates", None) or [])
    scenes = getattr(reader, "scenes", None)
    seg_cache: dict = {}
    res: dict = {"base": [], "new": [], "heldout": [], "wrong": [], "wrong_base": [], "wrong_new": [], "any": []}
    failures = dict.fromkeys(FAILURES, 0)
    by_source: dict = {}  # source -> ([top-1 success], [some of the K succeeds])
    for i in range(len(prep)):
        s = reader[i]
        ok = grasp_success(top1[i, :5], prep.gt_all[i])
        split = "base" if s.split == "base" else "new"
        res[split].append(ok)
        any_ok = bool(success_any(every[i], prep.gt_all[i]).any())
        res["any"].append(any_ok)
        if s.source is not None:
            top, anyk = by_source.setdefault(s.source, ([], []))
            top.append(ok)
            anyk.append(any_ok)
        if s.template is not None and s.template in heldout:
            res["heldout"].append(ok)
        hit = None
        if scenes is not None and s.scene_id in scenes and s.target.object_id >= 0:
            if s.scene_id not in seg_cache:
                seg_cache[s.scene_id] = decode_seg(read_seg(reader.root / scenes[s.scene_id]["seg"]))[0]
            obj = seg_cache[s.scene_id]
            scale, px, py = prep.letterbox[prep.image_index[i]]
            x = int(np.clip((top1[i, 0] - px) / scale, 0, obj.shape[1] - 1))
            y = int(np.clip((top1[i, 1] - py) / scale, 0, obj.shape[0] - 1))
            hit = int(obj[y, x])
            wrong = hit >= 0 and hit != s.target.object_id
            res["wrong"].append(wrong)
            res["wrong_" + split].append(wrong)
        kind = None if ok else failure_kind(top1[i, :5], prep.gt_all[i], hit, s.target.object_id)
        if kind is not None:
            failures[kind] += 1
        if details is not None:
            scale, px, py = prep.letterbox[prep.image_index[i]]
            g = top1[i].astype(np.float64)
            grasp = [(g[0] - px) / scale, (g[1] - py) / scale, g[2] / scale, g[3] / scale, g[4], g[5]]
            details.append({"index": i, "success": bool(ok), "failure": kind, "grasp": [float(v) for v in grasp]})
    seen, unseen = _rate(res["base"]), _rate(res["new"])
    all_ok = res["base"] + res["new"]
    n = max(1, len(all_ok))
    return {"seen": seen, "unseen": unseen, "H": harmonic(seen, unseen), "success": _rate(all_ok) or 0.0,
            "n_seen": len(res["base"]), "n_unseen": len(res["new"]),
            "wrong_object_rate": _rate(res["wrong"]), "wrong_object_seen": _rate(res["wrong_base"]),
            "wrong_object_unseen": _rate(res["wrong_new"]), "heldout_templates": _rate(res["heldout"]),
            "n_heldout_templates": len(res["heldout"]), "any_of_k": _rate(res["any"]),
            "failures": {k: v / n for k, v in failures.items()},  # unrounded: printed figures round once
            "per_source": {name: {"n": len(top), "success": _rate(top), "any_of_k": _rate(anyk)}
                           for name, (top, anyk) in sorted(by_source.items())},
            "steps": steps if sampler == "ddim" else model.cfg.T,
            "samples": samples, "sampler": sampler, "ms_per_query": round(1e3 * elapsed / max(1, len(prep)), 2)}


def evaluate(model="default", data: str = "", steps: int | None = None, samples: int | None = None,
             sampler: str = "ddim", seed: int = 0, format: str | None = None, limit: int | None = None,
             empty_prompt: bool = False, text_weights: str | None = None, device: str = "cpu",
             show_progress: bool = True, out: str | None = None) -> dict:
    """Evaluate ``model`` (a loaded LGD, 'default' or a checkpoint path) on the dataset at ``data``.

    ``out``: a folder for the pictures (``lgdkit.figures``): ``failures.png`` (the top-1 outcome breakdown)
    and ``samples.png`` (the most confident successes and failures, their grasps drawn); ``figures`` in the
    result lists them."""
    from lgdkit.data.formats import open_dataset
    from lgdkit.data.split import Subset
    from lgdkit.prepare import prepare

    if isinstance(model, str):
        from lgdkit.model.io import load_model

        name = model
        model = load_model(model, device=device, text_weights=text_weights)
    else:
        name = getattr(model, "model_dir", "in-memory")
    reader = open_dataset(data, format)
    if limit:
        reader = Subset(reader, range(min(limit, len(reader))))
    prep = prepare(reader, model, empty_prompt=empty_prompt, seed=seed, show_progress=show_progress)
    details: list | None = [] if out is not None else None
    res = score_prepared(model, prep, reader, steps or model.cfg.steps, samples or model.cfg.samples, sampler,
                         seed, details=details)
    res.update(model=str(name), data=str(data), empty_prompt=empty_prompt)
    if out is not None:
        from lgdkit.figures import evaluation_figures

        res["figures"] = evaluation_figures(res, details, reader, prep, out)
    return res
