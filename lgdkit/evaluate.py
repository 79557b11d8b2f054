"""The paper's metric: a top-1 grasp succeeds if IoU > 0.25 with some ground-truth rectangle of the prompt's
target and |Δθ| < 30° (mod π). Reported on base ("seen") and new ("unseen") categories and their harmonic
mean H, plus two figures the paper does not report: the wrong-object rate (the top-1 centre lies on another
object than the target, read from the scene segmentation: a language-grounding failure) and the success on
held-out prompt templates (language generalisation), and top-1 / any-of-K success per source (the public
dataset a sample came from, ``Sample.source``). ``evaluate`` is ``lgdkit eval``.
"""

from __future__ import annotations

import copy
import hashlib
import logging
import time

import numpy as np
import torch

from lgdkit.data.native import decode_seg, read_seg
from lgdkit.errors import InputError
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
                     batch_size: int = 64, index: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Top-1 grasps [N, 6] (model-input pixels, score last) and all K samples [N, K, 5] (best first, both from
    ``LGDCore.decode``), for every prepared sample. ``index`` [N]: the samples' places in the whole dataset
    (default 0..N-1; a shard's are whole batches of it, ``lgdkit.shard``): a batch is the samples of one
    ``index // batch_size``, its noise seeded by ``seed`` + the batch's first place, so a shard computes
    exactly the batches one run does."""
    out = np.zeros((len(prep), 6), dtype=np.float32)
    every = np.zeros((len(prep), samples, 5), dtype=np.float32)
    index = np.arange(len(prep)) if index is None else np.asarray(index, dtype=np.int64)
    batch_of = index // batch_size
    for b_id in dict.fromkeys(batch_of.tolist()):
        idx = np.flatnonzero(batch_of == b_id)
        start = b_id * batch_size
        b = prep.batch(idx)
        prompts_tokens, mask = b["text_tokens"].to(model.device), b["text_mask"].to(model.device)
        with torch.no_grad():
            patches = model.batch_features(b)
            x0, scores, _ = model.core.sample(patches, prompts_tokens, mask, seed + start, steps, samples, ddpm)
            g = model.core.decode(x0, scores).cpu().numpy()  # [B, K, 6], best first
            out[idx] = g[:, 0]
            every[idx] = g[..., :5]
    return out, every


JAWS = ("model", "half-opening")
"""How a predicted rectangle's jaw size ``h`` is judged: "model" as predicted (lgdkit's labels draw the pads'
width), "half-opening" as the published Cornell and Jacquard figures judge it (GG-CNN's evaluation, kept by
GR-ConvNet, draws each predicted grasp with jaws half its opening: ``h = w / 2``)."""


def judged(grasps: np.ndarray, jaws: str) -> np.ndarray:
    """``grasps`` [..., 5+] as the paper's test sees them under the jaw convention ``jaws`` (``JAWS``)."""
    if jaws == "model":
        return grasps
    out = np.array(grasps, dtype=np.float64, copy=True)
    out[..., 3] = out[..., 2] / 2
    return out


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


def sample_outcomes(model, prep, reader, steps: int = 10, samples: int = 8, sampler: str = "ddim", seed: int = 0,
                    batch_size: int = 64, details: list | None = None,
                    index: np.ndarray | None = None, jaws: str = "model") -> tuple[list[dict], float]:
    """One outcome per prepared sample (from ``reader``) and the seconds the sampler took: everything the
    metric dict is made of (``summarize``), so shards of an evaluation combine exactly.

    Outcome: {"index" (the sample's place in the whole dataset: ``index`` [N], default 0..N-1), "split"
    ("base"/"new"), "success", "any_of_k", "source" (or None), "heldout" (a held-out template), "wrong_object"
    (None without a segmentation), "failure" (None on success), "grasp" (the top-1 [x, y, w, h, theta, score]
    in the original image's pixels, as predicted)}. ``details``: a list that gets one dict per sample:
    {"index" (in ``reader``), "success", "failure", "grasp"}. ``jaws``: the jaw convention of the test
    (``JAWS``)."""
    model.eval()
    t0 = time.perf_counter()
    top1, every = predict_prepared(model, prep, steps, samples, sampler == "ddpm", seed, batch_size,
                                   **({} if index is None else {"index": index}))
    elapsed = time.perf_counter() - t0
    outcomes = []
    seg_cache: dict = {}
    for i in range(len(prep)):
        scale, px, py = prep.letterbox[prep.image_index[i]]
        g = top1[i].astype(np.float64)
        grasp = [float(v) for v in ((g[0] - px) / scale, (g[1] - py) / scale, g[2] / scale, g[3] / scale, g[4], g[5])]
        place = int(i if index is None else index[i])
        outcomes.append(_outcome(reader, i, place, judged(top1[i, :5], jaws), judged(every[i], jaws),
                                 prep.gt_all[i], grasp, seg_cache))
        if details is not None:
            details.append({"index": i, "success": outcomes[-1]["success"], "failure": outcomes[-1]["failure"],
                            "grasp": grasp})
    return outcomes, elapsed


def _outcome(reader, i: int, place: int, top, every, gts, grasp: list, seg_cache: dict) -> dict:
    """The outcome of sample ``reader[i]`` (``sample_outcomes``): ``top`` [5] its top-1 grasp, ``every`` [K, 5]
    all K, ``gts`` [M, 5] every ground-truth grasp, in one frame (the paper's test is the same in any frame
    that scales both axes alike); ``grasp`` the top-1 [x, y, w, h, theta, score] in the original image's
    pixels, where the segmentation is read at its centre. ``seg_cache``: scene id -> object ids, filled here."""
    s = reader[i]
    ok = bool(grasp_success(top, gts))
    hit = wrong = None
    scenes = getattr(reader, "scenes", None)
    if scenes is not None and s.scene_id in scenes and s.target.object_id >= 0:
        if s.scene_id not in seg_cache:
            seg_cache[s.scene_id] = decode_seg(read_seg(reader.root / scenes[s.scene_id]["seg"]))[0]
        obj = seg_cache[s.scene_id]
        x = int(np.clip(grasp[0], 0, obj.shape[1] - 1))
        y = int(np.clip(grasp[1], 0, obj.shape[0] - 1))
        hit = int(obj[y, x])
        wrong = bool(hit >= 0 and hit != s.target.object_id)
    heldout = getattr(reader, "heldout_templates", None) or ()
    return {"index": place, "split": "base" if s.split == "base" else "new", "success": ok,
            "any_of_k": bool(success_any(every, gts).any()), "source": s.source,
            "heldout": bool(s.template is not None and s.template in heldout), "wrong_object": wrong,
            "failure": None if ok else failure_kind(top, gts, hit, s.target.object_id), "grasp": grasp}


def query_outcomes(model, reader, steps: int | None = None, samples: int | None = None, sampler: str = "ddim",
                   seed: int = 0, details: list | None = None, index: np.ndarray | None = None,
                   show_progress: bool = True, jaws: str = "model") -> tuple[list[dict], float]:
    """= ``sample_outcomes``, one query at a time through ``model.predict(image, prompt, ...)``, the API that
    ``lgdkit detect`` and the robot loop call: the image as read from its file, the prompt as text, the noise
    seed ``seed`` + the sample's place in the whole dataset, the grasps in the original image's pixels. Works
    for an eager model and for a TorchScript export (``lgdkit.load_model("lgd.ts")``) alike; with the same
    seeds they draw the same noise, so the two figures differ by the export's arithmetic only. The seconds
    returned are the predict() calls' (image decoding excluded)."""
    from lgdkit.imageio import read_image
    from lgdkit.logutil import progress

    index = np.arange(len(reader)) if index is None else np.asarray(index, dtype=np.int64)
    outcomes: list = []
    seg_cache: dict = {}
    elapsed = 0.0
    for i in progress(range(len(reader)), total=len(reader), desc="eval", unit="query",
                      disable=not show_progress or None):
        s = reader[i]
        image = read_image(s.image)
        t0 = time.perf_counter()
        g = np.asarray(model.predict(image, s.prompt, samples=samples, steps=steps, seed=seed + int(index[i]),
                                     sampler=sampler).grasps, dtype=np.float32)  # [K, 6], best first
        elapsed += time.perf_counter() - t0
        grasp = [float(v) for v in g[0].astype(np.float64)]
        outcomes.append(_outcome(reader, i, int(index[i]), judged(g[0, :5], jaws), judged(g[:, :5], jaws),
                                 np.asarray(s.grasps, np.float32).reshape(-1, 5), grasp, seg_cache))
        if details is not None:
            details.append({"index": i, "success": outcomes[-1]["success"], "failure": outcomes[-1]["failure"],
                            "grasp": grasp})
    return outcomes, elapsed


def summarize(outcomes: list[dict]) -> dict:
    """The metric dict's figures from per-sample outcomes (``sample_outcomes``), in dataset order."""
    outcomes = sorted(outcomes, key=lambda o: o["index"])
    res: dict = {"base": [], "new": [], "heldout": [], "wrong": [], "wrong_base": [], "wrong_new": [], "any": []}
    failures = dict.fromkeys(FAILURES, 0)
    by_source: dict = {}  # source -> ([top-1 success], [some of the K succeeds])
    for o in outcomes:
        ok, split = o["success"], o["split"]
        res[split].append(ok)
        res["any"].append(o["any_of_k"])
        if o["source"] is not None:
            top, anyk = by_source.setdefault(o["source"], ([], []))
            top.append(ok)
            anyk.append(o["any_of_k"])
        if o["heldout"]:
            res["heldout"].append(ok)
        if o["wrong_object"] is not None:
            res["wrong"].append(o["wrong_object"])
            res["wrong_" + split].append(o["wrong_object"])
        if o["failure"] is not None:
            failures[o["failure"]] += 1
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
                           for name, (top, anyk) in sorted(by_source.items())}}


def score_prepared(model, prep, reader, steps: int = 10, samples: int = 8, sampler: str = "ddim", seed: int = 0,
                   batch_size: int = 64, details: list | None = None) -> dict:
    """Metric dict for a prepared dataset (``lgdkit.prepare.prepare``) whose samples come from ``reader``.

    ``details``: see ``sample_outcomes``."""
    outcomes, elapsed = sample_outcomes(model, prep, reader, steps, samples, sampler, seed, batch_size, details)
    return {**summarize(outcomes), "steps": steps if sampler == "ddim" else model.cfg.T,
            "samples": samples, "sampler": sampler, "ms_per_query": round(1e3 * elapsed / max(1, len(prep)), 2)}


def evaluate(model="default", data: str = "", steps: int | None = None, samples: int | None = None,
             sampler: str | None = None, seed: int = 0, format: str | None = None, limit: int | None = None,
             empty_prompt: bool = False, text_weights: str | None = None, device: str = "cpu",
             show_progress: bool = True, out: str | None = None, shard: tuple | str | None = None,
             batch_size: int = 64, per_query: bool = False, precision: str = "fp32", jaws: str = "model") -> dict:
    """Evaluate ``model`` (a loaded LGD, 'default', a checkpoint path or a TorchScript export ``.ts``) on the
    dataset at ``data``.

    ``per_query``: run each query through ``model.predict`` (``query_outcomes``: what detect and the robot
    loop run, one query at a time) instead of the batched sampler over prepared features; a ``.ts`` export
    (a model with ``predict()`` only) is always evaluated so. Both modes seed the noise by the sample's place
    (batched: per batch), so a per-query figure of an export is comparable with the per-query figure of the
    eager model it came from, not with the batched one. ``precision`` (fp32 | bf16 | int8): evaluate the
    eager model with that precision's Linear layers and, in bf16, vision convolutions
    (``lgdkit.export.with_precision``, the arithmetic of ``lgdkit export --precision``), so a precision's
    accuracy cost is measured batched, on cached features (bf16's own: ``lgdkit.prepare`` keys them apart).
    ``jaws``: "model" (the rectangles as predicted) or "half-opening" (each predicted rectangle's jaw size
    taken as half its opening, the convention of the published Cornell and Jacquard figures; ``JAWS``).

    ``out``: a folder for the pictures (``lgdkit.figures``): ``failures.png`` (the top-1 outcome breakdown)
    and ``samples.png`` (the most confident successes and failures, their grasps drawn); ``figures`` in the
    result lists them. ``shard`` (K, N) or "K/N": evaluate only the batches ``b`` (of ``batch_size``
    samples, in dataset order) with ``b % N == K`` and return the shard's record {"shard", "settings",
    "outcomes", "elapsed_s"} instead of figures; ``merge_shards`` combines the N records into the figures of
    one run (every figure but ``ms_per_query`` is identical)."""
    from lgdkit.data.formats import open_dataset
    from lgdkit.data.split import Subset
    from lgdkit.prepare import prepare
    from lgdkit.shard import batch_in_shard, parse_shard

    if batch_size < 1:
        raise InputError("batch_size must be at least 1.")
    if jaws not in JAWS:
        raise InputError(f"Unknown jaw convention {jaws!r}; use one of {', '.join(JAWS)}.")
    shard = parse_shard(shard) if shard is not None else None
    if shard is not None and out is not None:
        raise InputError("--out draws the pictures of a whole run: give it to no shard (pictures of merged shards "
                         "are not drawn).")
    loaded_here = isinstance(model, str)
    if loaded_here:
        from lgdkit import load_model  # the one place a .ts export and a checkpoint are told apart

        name = model
        model = load_model(model, device=device, text_weights=text_weights)
    else:
        name = getattr(model, "model_dir", "in-memory")
    per_query = per_query or not hasattr(model, "core")  # a TorchScript export has predict() only
    if not hasattr(model, "core") and precision == "fp32":
        precision = getattr(model, "precision", precision)  # an export's own, reported below
    elif precision != "fp32":
        from lgdkit.export import with_precision

        if not hasattr(model, "core"):
            raise InputError(f"{name} is an export: its precision was chosen by `lgdkit export --precision`; "
                             "--precision applies to a checkpoint.")
        if not loaded_here:
            model = copy.deepcopy(model)  # the caller's model keeps its layers
        model.core = with_precision(model.core, precision)
    if per_query and empty_prompt:
        raise InputError("--empty-prompt is an ablation of the batched evaluation: it does not run query by query "
                         "(--per-query, or a .ts / .pt2 export).")
    reader = open_dataset(data, format)
    if limit:
        reader = Subset(reader, range(min(limit, len(reader))))
    # None: the model's own (an export's are the ones it was made with)
    steps, samples, sampler = steps or model.cfg.steps, samples or model.cfg.samples, sampler or model.cfg.sampler

    def outcomes_of(reader, index=None, details=None):
        if per_query:
            return query_outcomes(model, reader, steps, samples, sampler, seed, details, index, show_progress, jaws)
        prep = prepare(reader, model, empty_prompt=empty_prompt, seed=seed, show_progress=show_progress)
        return sample_outcomes(model, prep, reader, steps, samples, sampler, seed, batch_size, details, index, jaws)

    settings = {"model": str(name), "data": str(data), "steps": steps if sampler == "ddim" else model.cfg.T,
                "samples": samples, "sampler": sampler, "seed": seed, "empty_prompt": empty_prompt,
                "batch_size": batch_size, **({"per_query": True} if per_query else {}),
                **({"precision": precision} if precision != "fp32" else {}),
                **({"jaws": jaws} if jaws != "model" else {})}
    if shard is not None:
        n_total = len(reader)
        ids = hashlib.sha256("\n".join(reader[i].id for i in range(n_total)).encode()).hexdigest()
        index = np.array([i for i in range(n_total) if batch_in_shard(i, batch_size, shard)], dtype=np.int64)
        outcomes, elapsed = outcomes_of(Subset(reader, index.tolist()), index)
        return {"shard": {"index": shard[0], "count": shard[1]},
                "settings": {**settings, "sample_ids_sha256": ids, "n_samples": n_total}, "outcomes": outcomes,
                "elapsed_s": elapsed}
    details: list | None = [] if out is not None else None
    outcomes, elapsed = outcomes_of(reader, details=details)
    res = {**summarize(outcomes), **{k: settings[k] for k in ("steps", "samples", "sampler")},
           "ms_per_query": round(1e3 * elapsed / max(1, len(outcomes)), 2), "per_query": per_query}
    res.update(model=str(name), data=str(data), empty_prompt=empty_prompt, precision=precision, jaws=jaws)
    if out is not None:
        from lgdkit.figures import evaluation_figures

        res["figures"] = evaluation_figures(res, details, reader, out)
    return res


SHARD_SETTINGS_COMPARED = ("sample_ids_sha256", "n_samples", "model", "steps", "samples", "sampler", "seed",
                           "empty_prompt", "batch_size", "per_query", "precision", "jaws")
"""What the shards of one evaluation must agree on (the data folder's path may differ between machines)."""


def merge_shards(records: list) -> dict:
    """The metric dict of one run from the N shard records of ``evaluate(..., shard=...)`` (dicts, or paths
    of JSON files holding them). Raises InputError (one sentence) when they are not the complete, disjoint
    shards of one evaluation. ``ms_per_query`` is the shards' summed sampler time over all samples."""
    import json
    from pathlib import Path

    from lgdkit.shard import batch_in_shard, format_indices

    if not records:
        raise InputError("Give the shard JSON files to merge.")
    named = []
    for r in records:
        if isinstance(r, dict):
            named.append(("record", r))
            continue
        try:
            rec = json.loads(Path(r).read_text())
        except OSError as err:
            raise InputError(f"Cannot read shard file {r} ({err.strerror}).") from None
        except ValueError:
            raise InputError(f"{r} is not JSON: not a shard of 'lgdkit eval --shard'.") from None
        if not isinstance(rec, dict) or not {"shard", "settings", "outcomes"} <= set(rec):
            raise InputError(f"{r} is not a shard of 'lgdkit eval --shard' (no shard, settings and outcomes).")
        named.append((str(r), rec))
    first_name, first = named[0]
    count = first["shard"]["count"]
    by_index: dict = {}
    for name, rec in named:
        k, n = rec["shard"]["index"], rec["shard"]["count"]
        if n != count:
            raise InputError(f"{name} is shard {k}/{n}, but {first_name} is one of {count}: shards of different "
                             "splits cannot be merged.")
        for key in SHARD_SETTINGS_COMPARED:
            if rec["settings"].get(key) != first["settings"].get(key):
                raise InputError(f"{name} was evaluated with another '{key}' than {first_name} "
                                 f"({rec['settings'].get(key)!r} vs {first['settings'].get(key)!r}).")
        if k in by_index:
            raise InputError(f"Shard {k}/{count} is given twice ({by_index[k]} and {name}).")
        by_index[k] = name
    absent = [k for k in range(count) if k not in by_index]
    if absent:
        raise InputError(f"Shard{'s' if len(absent) > 1 else ''} {', '.join(f'{k}/{count}' for k in absent)} "
                         f"missing: give all {count} shard files.")
    settings = first["settings"]
    outcomes, seen = [], set()
    for name, rec in named:
        shard = (rec["shard"]["index"], count)
        for o in rec["outcomes"]:
            i = o["index"]
            if i in seen or not batch_in_shard(i, settings["batch_size"], shard):
                raise InputError(f"{name}: sample {i} is not of shard {shard[0]}/{count} or is given twice.")
            seen.add(i)
            outcomes.append(o)
    missing = sorted(set(range(settings["n_samples"])) - seen)
    if missing:
        raise InputError(f"Samples {format_indices(missing)} have no outcome (of {settings['n_samples']}).")
    elapsed = sum(float(rec.get("elapsed_s") or 0.0) for _, rec in named)
    return {**summarize(outcomes), "steps": settings["steps"], "samples": settings["samples"],
            "sampler": settings["sampler"], "ms_per_query": round(1e3 * elapsed / max(1, len(outcomes)), 2),
            "per_query": bool(settings.get("per_query")), "precision": settings.get("precision", "fp32"),
            "jaws": settings.get("jaws", "model"),
            "model": settings["model"], "data": settings["data"], "empty_prompt": settings["empty_prompt"]}
