"""The pictures commands write beside their numbers: training curves, the evaluation's failure breakdown and
its worst / best samples, a calibration's residuals.

matplotlib (installed with filterpy, one of lgdkit's dependencies) is imported lazily with the Agg backend, so
no display is needed and importing lgdkit stays fast. Each function writes one PNG and returns its path.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, out: str | os.PathLike) -> Path:
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.with_name(out.name + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    _pyplot().close(fig)
    os.replace(tmp, out)  # a viewer never sees half a picture
    return out


def read_metrics(path: str | os.PathLike) -> tuple[list[dict], list[dict]]:
    """(training records, validation records) of a run's metrics.jsonl; a cut-off last line is skipped."""
    train, val = [], []
    for line in Path(path).read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:
            continue
        (val if "val" in rec else train).append(rec)
    return train, val


def training_curves(metrics: str | os.PathLike, out: str | os.PathLike) -> Path:
    """Loss terms, validation success (all / seen / unseen) and the learning rate against the step."""
    plt = _pyplot()
    train, val = read_metrics(metrics)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    ax = axes[0]
    steps = [r["step"] for r in train]
    keys = [k for k in (train[0] if train else {}) if k.startswith("l_") or k == "loss"]
    for k in keys:
        ys = [r.get(k) for r in train]
        if all(isinstance(y, int | float) for y in ys):
            ax.plot(steps, ys, label=k, lw=1.5 if k == "loss" else 1.0)
    ax.set(title="training loss", xlabel="step")
    if keys:
        ax.legend(fontsize=7)
    ax = axes[1]
    vsteps = [r["step"] for r in val]
    for k, style in (("success", "-o"), ("seen", "--"), ("unseen", ":")):
        ys = [r["val"].get(k) for r in val]
        if any(y is not None for y in ys):
            ax.plot(vsteps, [np.nan if y is None else y for y in ys], style, label=k, ms=3)
    ax.set(title="validation success (top-1)", xlabel="step", ylim=(0, 1))
    if val:
        ax.legend(fontsize=7)
    else:
        ax.text(0.5, 0.5, "no validation yet", ha="center", va="center", transform=ax.transAxes)
    ax = axes[2]
    ax.plot(steps, [r.get("lr") for r in train])
    ax.set(title="learning rate", xlabel="step")
    ax.ticklabel_format(axis="y", style="sci", scilimits=(0, 0))
    for a in axes:
        a.grid(alpha=0.3)
    fig.tight_layout()
    return _save(fig, out)


def failure_breakdown(res: dict, out: str | os.PathLike) -> Path:
    """Bars: top-1 success and why the rest failed (``lgdkit.evaluate.FAILURES``), as fractions of all
    samples, with the seen / unseen success beside them."""
    plt = _pyplot()
    names = ["success", *res["failures"]]
    values = [res["success"], *res["failures"].values()]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 3.8), gridspec_kw={"width_ratios": [3, 1.3]})
    colors = ["#2a9d4a"] + ["#c8553d", "#e09f3e", "#8d99ae", "#5c6b8a"][:len(values) - 1]
    bars = ax.bar([n.replace("_", " ") for n in names], values, color=colors)
    for b, v in zip(bars, values, strict=True):
        ax.annotate(f"{v:.3f}", (b.get_x() + b.get_width() / 2, v), ha="center", va="bottom", fontsize=8)
    ax.set(ylim=(0, 1.05), ylabel="fraction of samples", title="top-1 outcome (sums to 1)")
    split = [(k, res.get(k)) for k in ("seen", "unseen", "H")]
    bx.bar([k for k, _ in split], [0 if v is None else v for _, v in split], color="#457b9d")
    for i, (_, v) in enumerate(split):
        bx.annotate("-" if v is None else f"{v:.3f}", (i, 0 if v is None else v), ha="center", va="bottom",
                    fontsize=8)
    bx.set(ylim=(0, 1.05), title="success by split")
    fig.suptitle(f"{res.get('model', '')} on {res.get('data', '')} (n={res['n_seen'] + res['n_unseen']})",
                 fontsize=9)
    fig.tight_layout()
    return _save(fig, out)


def sample_grid(tiles: list[np.ndarray], captions: list[str], out: str | os.PathLike, title: str = "",
                cols: int = 4) -> Path:
    """RGB tiles (any sizes) in a grid with one caption under each."""
    plt = _pyplot()
    rows = max(1, -(-len(tiles) // cols))
    fig, axes = plt.subplots(rows, cols, figsize=(3.2 * cols, 3.4 * rows), squeeze=False)
    for ax in axes.flat:
        ax.axis("off")
    for ax, tile, cap in zip(axes.flat, tiles, captions, strict=False):
        ax.imshow(tile)
        ax.set_title(cap, fontsize=7)
    if title:
        fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    return _save(fig, out)


def calibration_residuals(report: dict, out: str | os.PathLike) -> Path:
    """Per view: the reprojection error (RMS px) of the calibrated model, and how far that view's pose
    (robot pose x hand-eye transform x board pose) lands from the consensus (mm, degrees); skipped views are
    listed with their reason."""
    plt = _pyplot()
    r = report["residuals"]
    per = r.get("per_view") or []
    names = [v["view"] for v in per]
    x = np.arange(len(per))
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(12, 4))
    ax.bar(x, [v["reprojection_rms_px"] for v in per], color="#457b9d")
    ax.axhline(r["reprojection_rms_px"], color="#c8553d", lw=1, label=f"all views {r['reprojection_rms_px']:.3f} px")
    ax.set(ylabel="reprojection RMS (px)", title="reprojection error per view")
    ax.legend(fontsize=8)
    w = 0.4
    bx.bar(x - w / 2, [v["translation_mm"] for v in per], w, color="#2a9d4a", label="translation (mm)")
    cx = bx.twinx()
    cx.bar(x + w / 2, [v["rotation_deg"] for v in per], w, color="#e09f3e", label="rotation (deg)")
    bx.set(ylabel="translation (mm)", title="pose residual per view (robot x hand-eye x board)")
    cx.set_ylabel("rotation (deg)")
    bx.legend(handles=bx.patches[:1] + cx.patches[:1], labels=["translation (mm)", "rotation (deg)"], fontsize=8)
    for a in (ax, bx):
        a.set_xticks(x)
        a.set_xticklabels(names, rotation=60, fontsize=7)
    skipped = report.get("views", {}).get("skipped", [])
    if skipped:
        text = "; ".join(f"{s['view']}: {s['reason']}" for s in skipped[:4]) + (" ..." if len(skipped) > 4 else "")
        fig.text(0.01, 0.01, f"skipped {text}", fontsize=7)
    fig.suptitle(f"{report['mode']} calibration, {report['views']['used']} of {report['views']['total']} views, "
                 f"method {report['method']}", fontsize=9)
    fig.tight_layout(rect=(0, 0.04 if skipped else 0, 1, 1))
    return _save(fig, out)


def evaluation_figures(res: dict, details: list, reader, out_dir: str | os.PathLike,
                       per_side: int = 4) -> dict:
    """``lgdkit eval --out DIR``: ``failures.png`` (:func:`failure_breakdown`) and ``samples.png``, the
    ``per_side`` most confident successes (best) and most confident failures (worst: the score was high and
    the grasp wrong), each with its ground-truth grasps (thin, orange), the top-1 grasp (green: success, red:
    failure) and its prompt, score and outcome. -> {"failures": path, "samples": path}."""
    from lgdkit.draw import draw_grasps
    from lgdkit.imageio import read_image

    out_dir = Path(out_dir)
    paths = {"failures": str(failure_breakdown(res, out_dir / "failures.png"))}
    ranked = sorted(details, key=lambda d: -d["grasp"][5])
    best = [d for d in ranked if d["success"]][:per_side]
    worst = [d for d in ranked if not d["success"]][:per_side]
    tiles, captions = [], []
    for d in best + worst:
        s = reader[d["index"]]
        img = read_image(s.image)
        if len(s.grasps):
            img = draw_grasps(img, np.asarray(s.grasps)[:, :5], color=(255, 170, 0), thickness=1)
        img = draw_grasps(img, np.asarray([d["grasp"][:5]]), color=(0, 200, 0) if d["success"] else (230, 30, 30))
        outcome = "success" if d["success"] else d["failure"].replace("_", " ")
        prompt = s.prompt if len(s.prompt) <= 40 else s.prompt[:37] + "..."
        tiles.append(img)
        captions.append(f'"{prompt}"\n{outcome}, score {d["grasp"][5]:.2f}')
    title = (f"best {len(best)} (confident successes), then worst {len(worst)} (confident failures); "
             "orange: ground truth")
    paths["samples"] = str(sample_grid(tiles, captions, out_dir / "samples.png", title=title, cols=per_side))
    return paths
