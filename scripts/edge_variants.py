"""Side-by-side timings of the export's vision-encoder and sampler variants (docs/benchmarks.md §5, issue 19).

    python scripts/edge_variants.py [--model default] [--threads 1] [--runs 15]

One process, the default model's real weights, round-robin (one call of each variant per round, so that they
share whatever load the machine has: the ratios are fair when the absolute figures drift). Each variant is
scripted and frozen as the export does (``torch.jit.freeze``); printed: p50, p10 and min in ms, the p50 ratio to
the first variant of its group, and the largest difference from that variant's output.

- vision (``core.vision`` on the 224 px sample image): freezing's own conv-bn fold (what main exported), the
  explicit fold (``lgdkit.model.vision.fold_batch_norms``, this export), each channels-last and contiguous,
  the folded convolutions in bf16 (input cast in, features cast back; not shipped: see the docs), and
  ``torch.jit.optimize_for_inference`` on the export's variant (its artifact does not reload: not shipped);
- sampler (``LGDHead.generate``, DDIM 10, K = the model's, on that image's features and prompt): unfused vs
  ``Denoiser.fuse_for_inference``.
"""

from __future__ import annotations

import argparse
import copy
import time

import torch
from torch import Tensor, nn


class _Vision(nn.Module):
    def __init__(self, v: nn.Module, bf16: bool):
        super().__init__()
        self.v = v
        self.bf16 = bf16

    def forward(self, x: Tensor) -> Tensor:
        if self.bf16:
            return self.v(x.to(torch.bfloat16)).float()
        return self.v(x)


class _Sampler(nn.Module):
    def __init__(self, head: nn.Module, steps: int, samples: int):
        super().__init__()
        self.head = head
        self.steps = steps
        self.samples = samples

    def forward(self, patches: Tensor, tokens: Tensor, mask: Tensor) -> Tensor:
        x0, scores, attn = self.head.generate(patches, tokens, mask, 0, self.steps, self.samples, False)
        return torch.cat([x0.flatten(), scores.flatten()])


def _round_robin(fns: dict, args: tuple, runs: int) -> None:
    with torch.no_grad():
        ref = None
        outs = {}
        for k, f in fns.items():
            f(*args)
            outs[k] = f(*args).float()
            ref = outs[k] if ref is None else ref
        times = {k: [] for k in fns}
        for _ in range(runs):
            for k, f in fns.items():
                t0 = time.perf_counter()
                f(*args)
                times[k].append((time.perf_counter() - t0) * 1e3)
    base = None
    for k, xs in times.items():
        xs.sort()
        p50 = xs[len(xs) // 2]
        base = base or p50
        print(f"  {k:40s} p50 {p50:7.2f}  p10 {xs[len(xs) // 10]:7.2f}  min {xs[0]:7.2f} ms  "
              f"ratio {p50 / base:5.2f}  max |diff| {(outs[k] - ref).abs().max().item():.2e}", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", default="default")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--runs", type=int, default=15)
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    from lgdkit.export import sample_image
    from lgdkit.model.io import load_model
    from lgdkit.model.vision import fold_batch_norms

    m = load_model(a.model).eval()
    core = m.core
    lb, *_ = core.letterbox(torch.from_numpy(sample_image(core.S)))
    x = core.vision.preprocess(lb)

    def vision(fold: bool, channels_last: bool, bf16: bool = False, ofi: bool = False):
        v = copy.deepcopy(core.vision).eval()
        if fold:
            fold_batch_norms(v)
        if bf16:
            v.to(torch.bfloat16)
        if channels_last:
            v.to(memory_format=torch.channels_last)
        frozen = torch.jit.freeze(torch.jit.script(_Vision(v, bf16).eval()))
        return torch.jit.optimize_for_inference(frozen) if ofi else frozen

    print(f"vision encoder, {a.threads} thread(s), {a.runs} rounds:")
    _round_robin({"freeze's fold, channels-last (main)": vision(False, True),
                  "explicit fold, channels-last (this export)": vision(True, True),
                  "explicit fold, contiguous": vision(True, False),
                  "freeze's fold, contiguous": vision(False, False),
                  "explicit fold, channels-last, bf16 convs": vision(True, True, bf16=True),
                  "+ optimize_for_inference (does not reload)": vision(True, True, ofi=True)}, (x,), a.runs)
    with torch.no_grad():
        patches = core.encode_image(lb)
        tokens, mask = m.encode_prompt("grasp the red mug by its handle")

    def sampler(fused: bool):
        head = copy.deepcopy(core.head).eval()
        if fused:
            head.denoiser.fuse_for_inference()
        return torch.jit.freeze(torch.jit.script(_Sampler(head, m.cfg.steps, m.cfg.samples).eval()))

    print(f"sampler + ranking (DDIM {m.cfg.steps}, K = {m.cfg.samples}), {a.threads} thread(s), {a.runs} rounds:")
    _round_robin({"unfused (main)": sampler(False), "fuse_for_inference (this export)": sampler(True)},
                 (patches, tokens, mask), a.runs)


if __name__ == "__main__":
    main()
