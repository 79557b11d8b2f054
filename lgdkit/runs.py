"""Results folders of commands given no ``--out``: ``runs/<verb>/<name>``, numbered so that a new run never
lands in an old one (``runs/train/lgd``, ``runs/train/lgd2``, ...; ultralytics' habit). The commands print
where they wrote."""

from __future__ import annotations

import re
from pathlib import Path

RUNS_ROOT = Path("runs")


def _numbered(verb: str, name: str, root: Path) -> list[tuple[int, Path]]:
    base = root / verb
    if not base.is_dir():
        return []
    pattern = re.compile(re.escape(name) + r"(\d*)")
    out = []
    for p in base.iterdir():
        m = pattern.fullmatch(p.name)
        if m and not (m.group(1) or "").startswith("0"):
            out.append((int(m.group(1) or 1), p))
    return sorted(out)


def next_run_dir(verb: str, name: str, root: str | Path = RUNS_ROOT) -> Path:
    """``root/verb/name``, or ``name2``, ``name3``, ... : one past the highest that exists (not created)."""
    taken = _numbered(verb, name, Path(root))
    n = taken[-1][0] + 1 if taken else 1
    return Path(root) / verb / (name if n == 1 else f"{name}{n}")


def latest_run_dir(verb: str, name: str, root: str | Path = RUNS_ROOT) -> Path | None:
    """The highest-numbered existing ``root/verb/name*`` (what ``--resume`` without ``--out`` continues)."""
    taken = _numbered(verb, name, Path(root))
    return taken[-1][1] if taken else None
