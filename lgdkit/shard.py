"""Shards: one job split into N parts that any scheduler can run (a Slurm job array, Kubernetes indexed Jobs,
several shells), then merged into exactly what one run would have made.

The rules (``docs/scaling.md``):

- data generation: shard K of N generates the scene indices ``i`` with ``i % N == K``;
- evaluation: shard K of N evaluates the batches ``b`` (consecutive ``batch_size`` samples in dataset order)
  with ``b % N == K``, so that every batch, and the sampler noise seeded by its start, is that of one run.
"""

from __future__ import annotations

import re

from lgdkit.errors import InputError

_SHARD = re.compile(r"^\s*(\d+)\s*/\s*(\d+)\s*$")


def parse_shard(text) -> tuple[int, int]:
    """``"K/N"`` (or a ``(K, N)`` pair) -> (K, N) with 0 <= K < N; InputError otherwise."""
    if isinstance(text, (tuple, list)) and len(text) == 2:
        text = f"{text[0]}/{text[1]}"
    m = _SHARD.match(str(text))
    if not m or not 0 <= int(m.group(1)) < int(m.group(2)):
        raise InputError(f"--shard must be K/N with 0 <= K < N (e.g. 0/4), not {text!r}.")
    return int(m.group(1)), int(m.group(2))


def scene_in_shard(index: int, shard: tuple[int, int] | None) -> bool:
    """Whether scene ``index`` belongs to ``shard`` (K, N): ``index % N == K``; every scene without a shard."""
    return shard is None or index % shard[1] == shard[0]


def batch_in_shard(index: int, batch_size: int, shard: tuple[int, int] | None) -> bool:
    """Whether sample ``index`` (in dataset order) belongs to ``shard``: its batch ``index // batch_size``
    is K modulo N."""
    return shard is None or (index // batch_size) % shard[1] == shard[0]


def format_indices(indices, limit: int = 12) -> str:
    """Sorted integers as ranges, ``"3, 7-9, 12"``; past ``limit`` ranges, ``"... (n in all)"``."""
    xs = sorted(set(int(i) for i in indices))
    runs: list[str] = []
    start = prev = None
    for x in xs + [None]:
        if start is not None and (x is None or x != prev + 1):
            runs.append(str(start) if start == prev else f"{start}-{prev}")
            start = None
        if x is not None and start is None:
            start = x
        prev = x
    text = ", ".join(runs[:limit])
    return text + (f", ... ({len(xs)} in all)" if len(runs) > limit else "")
