"""Benchmarks that print their figures, measured side by side in one run (``lgdkit bench ...``).

``latency``: per-query latency of the eager model vs the TorchScript export (cached prompt), DDIM-S (and, on
request, the 1000-step DDPM sampler), the split between encoders, fusion and sampling, stream FPS with a fixed
prompt, and the artifact size. ``training``: training throughput (samples/s) of a preset on a dataset.
"""

from __future__ import annotations

import logging
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

log = logging.getLogger(__name__)


def _pct(xs: list, q: float) -> float:
    xs = sorted(xs)
    return float(xs[min(len(xs) - 1, int(round(q * (len(xs) - 1))))])


class _Progress:
    """Counts the timed calls of a benchmark on a terminal progress bar, and logs each stage as it starts
    (so a log file shows progress too)."""

    def __init__(self, total: int, enabled: bool = True):
        from lgdkit.logutil import progress

        self.bar = progress(total=total, desc="latency", unit="call", disable=not enabled or None)

    def stage(self, name: str, calls: int) -> None:
        log.info("latency: %s (%d calls)", name, calls)
        self.bar.set_description(f"latency: {name}")

    def tick(self) -> None:
        self.bar.update(1)

    def close(self) -> None:
        self.bar.close()


def _time(fn, runs: int, warmup: int = 1, tick=None) -> list:
    for _ in range(warmup):
        fn()
        if tick:
            tick()
    out = []
    for _ in range(runs):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) * 1e3)
        if tick:
            tick()
    return out


def bench_latency(model="default", runs: int = 5, steps: int | None = None, samples: int | None = None,
                  prompt: str = "grasp the red mug by its handle", image=None, threads: int | None = None,
                  text_weights: str | None = None, ddpm: bool = False, ddpm_runs: int = 1, warmup: int = 1,
                  show_progress: bool = True) -> dict:
    """Latency figures in milliseconds (p50/p95), all measured in this one call on this machine.

    Each figure is ``runs`` timed calls after ``warmup`` untimed ones. ``ddpm``: also time the 1000-step DDPM
    sampler (``ddpm_runs`` calls; 100x the DDIM-10 sampling time, minutes on a small CPU), else its figures
    are None."""
    from lgdkit.export import export_model, load_exported, sample_image
    from lgdkit.model.io import load_model

    if runs < 1 or warmup < 0 or ddpm_runs < 1:
        from lgdkit.errors import InputError

        raise InputError(f"--runs and --ddpm-runs must be at least 1 and --warmup at least 0 (got {runs}, "
                         f"{ddpm_runs}, {warmup}).")
    if threads:
        torch.set_num_threads(threads)
    m = load_model(model, text_weights=text_weights) if isinstance(model, str | Path) else model
    cfg = m.cfg
    steps = int(steps or cfg.steps)
    samples = int(samples or cfg.samples)
    img = sample_image(cfg.image_size) if image is None else image
    timg = torch.from_numpy(np.ascontiguousarray(img))
    cache = m.encode_prompt(prompt)
    core = m.core
    n = runs + warmup
    bar = _Progress(7 * n + runs + (ddpm_runs if ddpm else 0), show_progress)
    try:
        with torch.no_grad():
            bar.stage("eager, cached prompt", n)
            eager = _time(lambda: m.predict(img, prompt, samples=samples, steps=steps, prompt_cache=cache), runs,
                          warmup, bar.tick)
            m._prompt_cache.clear()
            bar.stage("eager, prompt encoded each call", n)
            eager_full = _time(lambda: (m._prompt_cache.clear(), m.predict(img, prompt, samples=samples,
                                                                          steps=steps)), runs, warmup, bar.tick)
            bar.stage("stages: text, vision, fusion, sampling", 4 * n)
            text = _time(lambda: core.encode_prompt(prompt), runs, warmup, bar.tick)
            lb, *_ = core.letterbox(timg)
            vision = _time(lambda: core.encode_image(lb), runs, warmup, bar.tick)
            patches = core.encode_image(lb)
            fusion = _time(lambda: core.head.fuse(patches, cache[0], cache[1]) if hasattr(core.head, "fuse")
                           else None, runs, warmup, bar.tick)
            sampling = _time(lambda: core.sample(patches, cache[0], cache[1], 0, steps, samples, False), runs,
                             warmup, bar.tick)
            ddpm_ms = None
            if ddpm:
                bar.stage("DDPM, 1000 steps", ddpm_runs)
                ddpm_ms = _time(lambda: core.sample(patches, cache[0], cache[1], 0, steps, samples, True),
                                ddpm_runs, 0, bar.tick)
            bar.stage("TorchScript export and its calls", n)
            with tempfile.TemporaryDirectory() as d:
                rep = export_model(m, Path(d) / "lgd.ts", steps=steps, samples=samples)
                ts, _ = load_exported(rep["artifact"])
                script = _time(lambda: ts(timg, prompt, 0), runs, warmup, bar.tick)
            # a stream: the prompt encoded once, one predict per frame
            bar.stage("stream", runs)
            frames = [np.roll(img, 3 * i, axis=1) for i in range(runs)]
            t0 = time.perf_counter()
            for f in frames:
                m.predict(f, prompt, samples=samples, steps=steps, prompt_cache=cache)
                bar.tick()
            fps = len(frames) / (time.perf_counter() - t0)
    finally:
        bar.close()
    sampling_only = max(0.0, statistics.median(sampling) - statistics.median(fusion))
    return {
        "threads": torch.get_num_threads(), "image_size": cfg.image_size, "samples": samples, "runs": runs,
        "eager_p50_ms": round(_pct(eager, 0.5), 1), "eager_p95_ms": round(_pct(eager, 0.95), 1),
        "eager_uncached_p50_ms": round(_pct(eager_full, 0.5), 1),
        "torchscript_p50_ms": round(_pct(script, 0.5), 1), "torchscript_p95_ms": round(_pct(script, 0.95), 1),
        "torchscript_includes_text_encoder": True,
        "ddim_steps": steps, "ddim_p50_ms": round(_pct(sampling, 0.5), 1),
        "ddpm1000_p50_ms": None if ddpm_ms is None else round(_pct(ddpm_ms, 0.5), 1),
        "ddim_speedup": None if ddpm_ms is None else round(_pct(ddpm_ms, 0.5) / max(_pct(sampling, 0.5), 1e-9), 1),
        "split_p50_ms": {"text_encoder": round(_pct(text, 0.5), 1), "vision_encoder": round(_pct(vision, 0.5), 1),
                         "fusion": round(_pct(fusion, 0.5), 1), "sampling": round(sampling_only, 1)},
        "stream_fps": round(fps, 1), "artifact_mb": rep["artifact_mb"], "export_max_abs_diff": rep["max_abs_diff"],
    }


def bench_training(data: str, preset: str = "cpu", steps: int = 30, batch_size: int = 64,
                   threads: int | None = None, overrides: dict | None = None) -> dict:
    """Training throughput (samples/s) of ``preset`` on ``data`` (features cached first, not timed)."""
    from lgdkit.train import TrainOptions, train

    with tempfile.TemporaryDirectory() as d:
        s = train(TrainOptions(data=data, out=str(Path(d) / "run"), preset=preset, max_steps=steps,
                               batch_size=batch_size, val_every=10**9, ckpt_every=10**9, progress=False,
                               threads=threads, model_overrides=overrides or {}))
    return {"preset": preset, "steps": steps, "batch_size": batch_size, "samples_per_s": s["samples_per_s"],
            "prepare_s": s["prepare_s"], "threads": torch.get_num_threads()}
