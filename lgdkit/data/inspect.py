"""Looking at datasets: one sample drawn to a PNG, summary statistics, whole-dataset validation."""

from __future__ import annotations

import logging
from collections import Counter
from pathlib import Path

import numpy as np

from lgdkit.data.formats import open_dataset
from lgdkit.data.sample import Sample, SampleReader
from lgdkit.errors import InputError

log = logging.getLogger(__name__)

SHOW_MIN_SIDE_PX = 448
"""``show_sample`` enlarges smaller images by an integer factor to at least this size, so grasps are legible."""


def _reader(dataset, format: str | None) -> SampleReader:
    if isinstance(dataset, (str, Path)):
        return open_dataset(dataset, format=format)
    return dataset


def _pick(reader: SampleReader, index: int | None, id: str | None) -> int:
    if index is not None and id is not None:
        raise InputError("give a sample index or an id, not both.")
    if len(reader) == 0:
        raise InputError(f"the dataset at {reader.root} holds no samples.")
    if id is not None:
        return reader.index_of(id)
    index = 0 if index is None else int(index)
    if not -len(reader) <= index < len(reader):
        raise InputError(f"sample index {index} is out of range: the dataset holds {len(reader)} samples.")
    return index % len(reader)


def describe_target(sample: Sample) -> str:
    """e.g. "red mug (handle)", "knife", "" when the format has no targets."""
    t = sample.target
    words = " ".join(w for w in (t.color, t.category) if w)
    return f"{words} ({t.part})" if t.part else words


def render_sample(reader: SampleReader, index: int) -> np.ndarray:
    """uint8 [H', W', 3] RGB: the image (enlarged when small), target mask tinted, every ground-truth grasp
    drawn, and a caption with the prompt, id, target and split."""
    from lgdkit.draw import draw_caption, draw_grasps, overlay_mask
    from lgdkit.geometry import scale_grasps
    from lgdkit.imageio import read_image

    sample = reader[index]
    image = read_image(sample.image)
    mask = reader.target_mask(sample)
    factor = max(1, -(-SHOW_MIN_SIDE_PX // max(image.shape[:2])))
    if factor > 1:
        image = np.repeat(np.repeat(image, factor, axis=0), factor, axis=1)
        mask = None if mask is None else np.repeat(np.repeat(mask, factor, axis=0), factor, axis=1)
    if mask is not None:
        image = overlay_mask(image, mask)
    grasps = scale_grasps(sample.grasps, factor) if factor > 1 else sample.grasps
    if len(grasps):
        image = draw_grasps(image, grasps)
    details = [sample.id, describe_target(sample), sample.split, f"{len(sample.grasps)} grasps"]
    if sample.template:
        details.insert(2, f"template {sample.template}")
    prompt = f'"{sample.prompt}"' if sample.prompt else "(no prompt)"
    return draw_caption(image, prompt + "\n" + " | ".join(d for d in details if d))


def show_sample(dataset, index: int | None = None, id: str | None = None, out=None,
                format: str | None = None) -> Path:
    """Draw one sample (by ``index`` or ``id``; the first by default) to the PNG ``out``; returns its path.

    ``dataset``: a reader (``open_dataset``) or a dataset path (then ``format`` as in ``open_dataset``).
    """
    from lgdkit.imageio import write_image

    if out is None:
        raise InputError("show_sample needs an output PNG path (out=...).")
    reader = _reader(dataset, format)
    i = _pick(reader, index, id)
    path = write_image(out, render_sample(reader, i))
    log.info("wrote sample %d (%s) to %s", i, reader.sample_id(i), path)
    return Path(path)


def _summary(values: list[float]) -> dict:
    if not values:
        return {"mean": 0.0, "min": 0, "max": 0}
    return {"mean": round(float(np.mean(values)), 3), "min": min(values), "max": max(values)}


def dataset_stats(dataset, format: str | None = None) -> dict:
    """Counts and distributions over every sample of ``dataset`` (a reader or a path).

    Returns {"format", "samples", "scenes" (as ``validate`` counts them: with the scenes that have no sample),
    "scenes_without_samples", "per_split", "per_category", "per_part" ("(object)" = whole-object
    prompts), "per_color", "prompts_per_scene" {mean, min, max}, "grasps_per_sample" {mean, min, max},
    "grasps", "mean_prompt_words", "empty_prompts"}, plus "heldout_template_samples" where the dataset lists
    held-out templates. Count dicts are sorted by count, largest first.
    """
    from lgdkit.logutil import progress

    reader = _reader(dataset, format)
    split, cat, part, color = Counter(), Counter(), Counter(), Counter()
    per_scene: Counter = Counter()
    grasps, words = [], []
    heldout = set(getattr(reader, "heldout_templates", None) or [])
    heldout_n = 0
    for i in progress(range(len(reader)), desc="stats", unit="sample"):
        s = reader[i]
        split[s.split] += 1
        cat[s.target.category or "(unknown)"] += 1
        part[s.target.part or "(object)"] += 1
        color[s.target.color or "(none)"] += 1
        per_scene[s.scene_id or s.id] += 1
        grasps.append(int(len(s.grasps)))
        if s.prompt:
            words.append(len(s.prompt.split()))
        heldout_n += s.template in heldout
    # Scenes without a sample (no object could be named unambiguously) are scenes too, as validate counts them.
    for scene_id in getattr(reader, "scenes", None) or {}:
        per_scene.setdefault(scene_id, 0)
    stats = {
        "format": reader.format_name,
        "samples": len(reader),
        "scenes": len(per_scene),
        "scenes_without_samples": sum(1 for n in per_scene.values() if n == 0),
        "per_split": dict(split.most_common()),
        "per_category": dict(cat.most_common()),
        "per_part": dict(part.most_common()),
        "per_color": dict(color.most_common()),
        "prompts_per_scene": _summary(list(per_scene.values())),
        "grasps_per_sample": _summary(grasps),
        "grasps": int(sum(grasps)),
        "mean_prompt_words": round(float(np.mean(words)), 3) if words else 0.0,
        "empty_prompts": len(reader) - len(words),
    }
    if heldout:
        stats["heldout_template_samples"] = int(heldout_n)
    return stats


def format_stats(stats: dict) -> str:
    """``dataset_stats`` as a short human-readable report."""
    empty = stats.get("scenes_without_samples", 0)
    lines = [f"{stats['samples']} samples in {stats['scenes']} scenes ({stats['format']} format)"
             + (f"; {empty} scene{'s' if empty > 1 else ''} without a sample" if empty else "")]

    def counts(name: str, d: dict, top: int = 12) -> None:
        items = list(d.items())
        text = ", ".join(f"{k} {v}" for k, v in items[:top])
        more = f", ... ({len(items) - top} more)" if len(items) > top else ""
        lines.append(f"  {name:<20}{text}{more}")

    counts("split", stats["per_split"])
    counts("category", stats["per_category"])
    counts("part", stats["per_part"])
    counts("colour", stats["per_color"])
    for key, name in (("prompts_per_scene", "prompts/scene"), ("grasps_per_sample", "grasps/sample")):
        v = stats[key]
        lines.append(f"  {name:<20}mean {v['mean']:.2f}, min {v['min']}, max {v['max']}")
    lines.append(f"  {'prompt length':<20}{stats['mean_prompt_words']:.2f} words on average"
                 + (f" ({stats['empty_prompts']} samples without a prompt)" if stats["empty_prompts"] else ""))
    if "heldout_template_samples" in stats:
        lines.append(f"  {'held-out templates':<20}{stats['heldout_template_samples']} samples")
    return "\n".join(lines)


def validate_dataset(dataset, format: str | None = None) -> dict:
    """Check a whole dataset; raise DataFormatError at the first problem.

    Native datasets use ``NativeDataset.validate`` (file and line numbers); other formats load every
    sample's labels and check that its image exists. Returns {"format", "samples", ...}.
    """
    from lgdkit.logutil import progress

    reader = _reader(dataset, format)
    if hasattr(reader, "validate"):
        return {"format": reader.format_name, **reader.validate()}
    from lgdkit.errors import DataFormatError

    for i in progress(range(len(reader)), desc="validate", unit="sample"):
        s = reader[i]
        if not s.image.is_file():
            raise DataFormatError(f"sample {s.id}: image {s.image} does not exist.")
    return {"format": reader.format_name, "samples": len(reader)}
