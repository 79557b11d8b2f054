"""Benchmarks that print their figures, measured side by side in one run (``lgdkit bench ...``).

``latency``: per-query latency of the eager model vs the TorchScript export (cached prompt), DDIM-S (and, on
request, the 1000-step DDPM sampler), the split between encoders, fusion and sampling with each stage's
achieved GFLOP/s against the machine's peak (a matmul probe in the same run), the TorchScript export at each
precision and over a short K x threads sweep, the C++ runner on the same export and input (when built), stream
FPS with a fixed prompt, and the artifact size.
``training``: training throughput (samples/s) of a preset on a dataset.
"""

from __future__ import annotations

import logging
import statistics
import tempfile
import time
from pathlib import Path
from typing import Tuple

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


WARMUP_CALLS = 2
"""Untimed calls before each figure, by default. TorchScript's profiling executor runs an entry point's first
call profiled and optimises its graph during the second (``torch._C._jit_get_num_profiled_runs()`` is 1);
both take several times a steady call (the default export, this AMD machine: 366 and 520 ms, then 72-85 ms;
docs/deployment.md, "Warm-up"), so the timed calls start after them."""


def _time(fn, runs: int, warmup: int = WARMUP_CALLS, tick=None) -> list:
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


def peak_gflops(dtype: torch.dtype = torch.float32, n: int = 1024, calls: int = 5) -> float:
    """This machine's matmul peak in GFLOP/s at the current thread count: the best of ``calls`` n x n x n
    products (a short probe, ~0.1 s in fp32 on two cores; bf16 uses AMX where the CPU has it)."""
    a = torch.randn(n, n).to(dtype)
    b = torch.randn(n, n).to(dtype)
    a @ b
    best = float("inf")
    for _ in range(calls):
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2 * n ** 3 / best / 1e9


def _flops(fn) -> int:
    """FLOPs of one call of ``fn`` (matmuls and convolutions, counted by torch's FlopCounterMode)."""
    from torch.utils.flop_counter import FlopCounterMode

    with FlopCounterMode(display=False) as counter:
        fn()
    return int(counter.get_total_flops())


def _interleaved(fns: dict, runs: int, warmup: int, tick=None) -> dict:
    """Time several callables round-robin (one call of each per round), so that they share whatever load the
    machine has: their ratios are fair even when the absolute figures drift. -> name: [ms, ...]."""
    out: dict = {k: [] for k in fns}
    for r in range(warmup + runs):
        for k, fn in fns.items():
            t0 = time.perf_counter()
            fn()
            if r >= warmup:
                out[k].append((time.perf_counter() - t0) * 1e3)
            if tick:
                tick()
    return out


def _p(xs: list) -> dict:
    return {"p50_ms": round(_pct(xs, 0.5), 1), "p95_ms": round(_pct(xs, 0.95), 1)}


class _ExportStages(torch.nn.Module):
    """The export's stages one by one: the fp32 artifact's arithmetic (``lgdkit.export.with_precision``),
    scripted and frozen the way ``lgdkit export`` freezes it, with one entry point per stage, so that the
    split explains the TorchScript figure rather than the eager model's."""

    def __init__(self, core: torch.nn.Module, steps: int, samples: int):
        super().__init__()
        self.core = core
        self.steps = steps
        self.samples = samples

    @torch.jit.export
    def text(self, prompt: str) -> Tuple[torch.Tensor, torch.Tensor]:
        with torch.no_grad():
            return self.core.encode_prompt(prompt)

    @torch.jit.export
    def vision(self, images: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.core.encode_image(images)

    @torch.jit.export
    def fusion(self, patches: torch.Tensor, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.core.head.fuse(patches, tokens, mask)[0]

    @torch.jit.export
    def sampling(self, patches: torch.Tensor, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        with torch.no_grad():
            return self.core.sample(patches, tokens, mask, 0, self.steps, self.samples, False)[1]


STAGES = ("text", "vision", "fusion", "sampling")
SPLIT_KEYS = {"text": "text_encoder", "vision": "vision_encoder", "fusion": "fusion", "sampling": "sampling"}
"""The stages' names in the figures (``split_p50_ms``, ``torchscript_split_p50_ms``)."""


def export_stage_split(core, lb: torch.Tensor, prompt: str, steps: int, samples: int, runs: int, warmup: int,
                       tick=None) -> dict:
    """p50 ms of each stage of the fp32 export (``_ExportStages``), timed round-robin; sampling without the
    fusion it starts with, as in the eager split."""
    from lgdkit.export import with_precision

    stages = torch.jit.freeze(torch.jit.script(_ExportStages(with_precision(core, "fp32"), steps, samples).eval()),
                              preserved_attrs=list(STAGES))
    with torch.no_grad():
        tokens, mask = stages.text(prompt)
        patches = stages.vision(lb)
        times = _interleaved({"text": lambda: stages.text(prompt), "vision": lambda: stages.vision(lb),
                              "fusion": lambda: stages.fusion(patches, tokens, mask),
                              "sampling": lambda: stages.sampling(patches, tokens, mask)}, runs, warmup, tick)
    split = {SPLIT_KEYS[k]: _pct(times[k], 0.5) for k in STAGES}
    split["sampling"] = max(0.0, split["sampling"] - split["fusion"])
    return split


def bench_latency(model="default", runs: int = 5, steps: int | None = None, samples: int | None = None,
                  prompt: str = "grasp the red mug by its handle", image=None, threads: int | None = None,
                  text_weights: str | None = None, ddpm: bool = False, ddpm_runs: int = 1, warmup: int = WARMUP_CALLS,
                  show_progress: bool = True, precisions: tuple = ("fp32", "bf16", "int8"),
                  sweep_samples: tuple = (8,), sweep_threads: tuple = (1, 2), runner="auto") -> dict:
    """Latency figures in milliseconds (p50/p95), all measured in this one call on this machine.

    Each figure is ``runs`` timed calls after ``warmup`` untimed ones. ``ddpm``: also time the 1000-step DDPM
    sampler (``ddpm_runs`` calls; 100x the DDIM-10 sampling time, minutes on a small CPU), else its figures
    are None. ``torchscript_variants``: the export at each of ``precisions`` (K = the model's) and, in fp32, at
    each K of ``sweep_samples``, each timed with the prompt encoded per call and cached, at each thread count
    of ``sweep_threads``, round-robin so that the variants share the machine's load; ``best_threads`` is the
    count with the lowest fp32 p50 at the model's K. ``runner``: the C++ runner binary ("auto": the one built
    from the sources, ``make runner``, if any; None: none), timed in its own process (``--runs``) on the
    first precision's export at the model's K, the same image, prompt and seed, at each thread count:
    ``cpp_runner`` rows (None without a runner, ``cpp_runner_note`` says why)."""
    from lgdkit.export import PRECISIONS, built_runner, export_model, load_exported, runner_latency, sample_image
    from lgdkit.model.io import load_model

    if runs < 1 or warmup < 0 or ddpm_runs < 1:
        from lgdkit.errors import InputError

        raise InputError(f"--runs and --ddpm-runs must be at least 1 and --warmup at least 0 (got {runs}, "
                         f"{ddpm_runs}, {warmup}).")
    bad = [p for p in precisions if p not in PRECISIONS]
    if bad or not precisions or any(int(k) < 1 for k in sweep_samples) or any(int(t) < 1 for t in sweep_threads):
        from lgdkit.errors import InputError

        raise InputError(f"--precisions takes {', '.join(PRECISIONS)}, and --sweep-samples / --sweep-threads "
                         f"positive integers (got {', '.join(map(str, precisions))}; "
                         f"{', '.join(map(str, sweep_samples))}; {', '.join(map(str, sweep_threads))}).")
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
    variants = [(p, samples) for p in precisions] + [("fp32", int(k)) for k in sweep_samples
                                                     if int(k) != samples and "fp32" in precisions]
    threads_run = torch.get_num_threads()
    sweep_threads = tuple(dict.fromkeys([threads_run] + [int(t) for t in sweep_threads]))  # the run's first
    bar = _Progress(10 * n + runs + (ddpm_runs if ddpm else 0) + 2 * n * len(variants) * len(sweep_threads),
                    show_progress)
    try:
        with torch.no_grad():
            bar.stage("eager, cached prompt", n)
            eager = _time(lambda: m.predict(img, prompt, samples=samples, steps=steps, prompt_cache=cache), runs,
                          warmup, bar.tick)
            m.prompt_cache.clear()
            bar.stage("eager, prompt encoded each call", n)
            eager_full = _time(lambda: (m.prompt_cache.clear(), m.predict(img, prompt, samples=samples,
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
            flops = {"text_encoder": _flops(lambda: core.encode_prompt(prompt)),
                     "vision_encoder": _flops(lambda: core.encode_image(lb)),
                     "fusion": _flops(lambda: core.head.fuse(patches, cache[0], cache[1])
                                      if hasattr(core.head, "fuse") else None),
                     "sampling": _flops(lambda: core.sample(patches, cache[0], cache[1], 0, steps, samples, False))}
            flops["sampling"] = max(0, flops["sampling"] - flops["fusion"])
            bar.stage("stages of the fp32 export", 4 * n)
            ts_split = export_stage_split(core, lb, prompt, steps, samples, runs, warmup, bar.tick)
            peak = {"fp32": round(peak_gflops(torch.float32), 1)}
            if torch.ops.mkldnn._is_mkldnn_bf16_supported():
                peak["bf16"] = round(peak_gflops(torch.bfloat16), 1)
            bar.stage("TorchScript exports and their calls", 2 * n * len(variants) * len(sweep_threads))
            reports, table = {}, []
            with tempfile.TemporaryDirectory() as d:
                mods = {}
                for prec, k in variants:
                    rep = export_model(m, Path(d) / f"lgd_{prec}_{k}.ts", steps=steps, samples=k, precision=prec)
                    reports[(prec, k)] = rep
                    mods[(prec, k)] = load_exported(rep["artifact"])[0]
                fns = {}
                for key, ts in mods.items():
                    tok = ts.encode_prompt(prompt)
                    fns[key + ("prompt each call",)] = lambda ts=ts: ts(timg, prompt, 0)
                    fns[key + ("cached prompt",)] = lambda ts=ts, tok=tok: ts.infer_tokens(timg, tok[0], tok[1], 0)
                for th in sweep_threads:
                    torch.set_num_threads(th)
                    times = _interleaved(fns, runs, warmup, bar.tick)
                    for (prec, k, how), xs in times.items():
                        table.append({"precision": prec, "samples": k, "threads": th, "prompt": how, **_p(xs)})
                torch.set_num_threads(threads_run)
                exe = built_runner() if runner == "auto" else runner
                cpp, cpp_note = None, ("not asked for (runner None)" if runner is None else
                                       "no C++ runner built: make runner")
                if exe:
                    bar.stage("C++ runner", 0)
                    cpp = [{"precision": precisions[0], "samples": samples, "threads": th, "prompt": how, **fig}
                           for th in sweep_threads
                           for how, fig in runner_latency(exe, reports[(precisions[0], samples)]["artifact"], img,
                                                          prompt, th, runs, warmup).items()]
                    cpp_note = str(exe)
            rep = reports[(precisions[0], samples)]
            head = next(r for r in table if r["precision"] == rep["precision"] and r["samples"] == samples and
                        r["threads"] == threads_run and r["prompt"] == "prompt each call")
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
    split = {"text_encoder": _pct(text, 0.5), "vision_encoder": _pct(vision, 0.5), "fusion": _pct(fusion, 0.5),
             "sampling": sampling_only}
    fp32_k = [r for r in table if r["precision"] == "fp32" and r["samples"] == samples and
              r["prompt"] == "prompt each call"]
    return {
        "threads": torch.get_num_threads(), "image_size": cfg.image_size, "samples": samples, "runs": runs,
        "eager_p50_ms": round(_pct(eager, 0.5), 1), "eager_p95_ms": round(_pct(eager, 0.95), 1),
        "eager_uncached_p50_ms": round(_pct(eager_full, 0.5), 1),
        "torchscript_p50_ms": head["p50_ms"], "torchscript_p95_ms": head["p95_ms"],
        "torchscript_precision": rep["precision"],
        "torchscript_includes_text_encoder": True,
        "ddim_steps": steps, "ddim_p50_ms": round(_pct(sampling, 0.5), 1),
        "ddpm1000_p50_ms": None if ddpm_ms is None else round(_pct(ddpm_ms, 0.5), 1),
        "ddim_speedup": None if ddpm_ms is None else round(_pct(ddpm_ms, 0.5) / max(_pct(sampling, 0.5), 1e-9), 1),
        "split_p50_ms": {"text_encoder": round(_pct(text, 0.5), 1), "vision_encoder": round(_pct(vision, 0.5), 1),
                         "fusion": round(_pct(fusion, 0.5), 1), "sampling": round(sampling_only, 1)},
        "stage_gflop": {k: round(v / 1e9, 3) for k, v in flops.items()},
        "stage_gflops_per_s": {k: round(flops[k] / 1e6 / max(ms, 1e-6), 1) for k, ms in split.items()},
        "torchscript_split_p50_ms": {k: round(ms, 1) for k, ms in ts_split.items()},
        "torchscript_stage_gflops_per_s": {k: round(flops[k] / 1e6 / max(ms, 1e-6), 1) for k, ms in ts_split.items()},
        "peak_gflops_per_s": peak,
        "torchscript_variants": table,
        "best_threads": min(fp32_k, key=lambda r: r["p50_ms"])["threads"] if fp32_k else None,
        "cpp_runner": cpp, "cpp_runner_note": cpp_note,
        "exports": [{"precision": p, "samples": k, "artifact_mb": r["artifact_mb"],
                     "max_abs_diff": r["max_abs_diff"], "tolerance": r["tolerance"],
                     "max_abs_diff_vs_fp32": r["max_abs_diff_vs_fp32"]} for (p, k), r in reports.items()],
        "stream_fps": round(fps, 1), "artifact_mb": rep["artifact_mb"], "export_max_abs_diff": rep["max_abs_diff"],
    }


EXPORT_SUFFIXES = (".ts", ".pt2")
"""What ``bench_exports`` times: the files ``lgdkit.load_model`` opens as exports."""


def bench_exports(paths, runs: int = 5, warmup: int = WARMUP_CALLS, threads: int | None = None,
                  prompt: str = "grasp the red mug by its handle", image=None, show_progress: bool = True,
                  runner="auto") -> dict:
    """Latency of exports (``.ts`` TorchScript, ``.pt2`` AOTInductor), side by side in one run, through the
    ``predict()`` that detect, eval and the robot loop call (``lgdkit.load_model(path)``): each with the prompt
    encoded in every call (its ``prompt_cache`` cleared first) and cached, ``runs`` timed calls after
    ``warmup`` untimed ones, round-robin (one call of each per round, so they share the machine's load) on
    ``sample_image`` at the first export's image size, seed 0, the exports' own K and steps. Then the C++
    runner (``runner``: "auto" is the one built from the sources, ``make runner``; None: none) on each export
    in turn, in a process of its own on the same image and prompt (its timing mode, after the round-robin:
    not interleaved with it).
    -> {"threads", "runs", "warmup", "image_size", "prompt", "load_average": [start, end] (1-min),
    "exports": [{"model", "format", "precision", "samples", "steps", "artifact_mb", "prompt each call":
    {"p50_ms", "p95_ms"}, "cached prompt": {...}, "cpp_runner": {"prompt each call", "cached prompt"} or
    None}], "cpp_runner_note": why there are no runner figures, or None}."""
    import os

    from lgdkit import load_model
    from lgdkit.errors import InputError
    from lgdkit.export import built_runner, runner_latency, sample_image

    paths = [str(p) for p in paths]
    bad = [p for p in paths if not p.endswith(EXPORT_SUFFIXES)]
    if not paths or bad:
        raise InputError(f"bench latency of exports takes .ts / .pt2 files, not {', '.join(bad) or 'nothing'} "
                         "(a checkpoint is benchmarked on its own: --model DIR).")
    if runs < 1 or warmup < 0:
        raise InputError(f"--runs must be at least 1 and --warmup at least 0 (got {runs}, {warmup}).")
    if threads:
        torch.set_num_threads(threads)
    load_start = os.getloadavg()[0]
    models = [load_model(p) for p in paths]
    size = models[0].cfg.image_size
    img = sample_image(size) if image is None else image
    fns = {}
    for i, m in enumerate(models):
        m.predict(img, prompt)  # the prompt now cached
        fns[(i, "prompt each call")] = lambda m=m: (m.prompt_cache.clear(), m.predict(img, prompt))
        fns[(i, "cached prompt")] = lambda m=m: m.predict(img, prompt)
    bar = _Progress(len(fns) * (runs + warmup), show_progress)
    try:
        bar.stage("exports, round-robin", len(fns) * (runs + warmup))
        with torch.no_grad():
            times = _interleaved(fns, runs, warmup, bar.tick)
    finally:
        bar.close()
    exe = built_runner() if runner == "auto" else runner
    note = "not asked for (runner None)" if runner is None else None if exe else "no C++ runner built: make runner"
    rows = []
    for i, (p, m) in enumerate(zip(paths, models)):
        export = m.meta["export"]
        cpp = None if exe is None else runner_latency(exe, p, img, prompt, torch.get_num_threads(), runs, warmup)
        rows.append({"model": p, "format": "pt2" if p.endswith(".pt2") else "ts",
                     "precision": export.get("precision", "fp32"), "samples": m.cfg.samples, "steps": m.cfg.steps,
                     "artifact_mb": round(Path(p).stat().st_size / 2**20, 1),
                     "prompt each call": _p(times[(i, "prompt each call")]),
                     "cached prompt": _p(times[(i, "cached prompt")]), "cpp_runner": cpp})
    return {"threads": torch.get_num_threads(), "runs": runs, "warmup": warmup, "image_size": int(img.shape[0]),
            "prompt": prompt, "load_average": [round(load_start, 2), round(os.getloadavg()[0], 2)],
            "exports": rows, "cpp_runner_note": note}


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
