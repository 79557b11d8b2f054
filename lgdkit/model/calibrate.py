"""Calibrating the learned ranking's score: P(success) that means what it says (``lgdkit eval --calibrate``).

The scorer (``score_head``) is trained to rank its K samples, and its sigmoid overstates the chance that the
top-1 succeeds (measured: mean score 0.83 against success 0.62 on a held-out set). Platt scaling fits
``P(success) = sigmoid(a * logit + c)`` to the top-1 logits and outcomes of a held-out dataset; ``a > 0``
keeps every ranking as it was. The two numbers are folded into the scorer's last linear layer
(``W <- a W``, ``b <- a b + c``), so the calibrated model is the same architecture, exports and scripts as
before, and ``--conf`` thresholds read as probabilities.
"""

from __future__ import annotations

import numpy as np
import torch

from lgdkit.errors import InputError

EPS = 1e-6


def fit_platt(logits: np.ndarray, success: np.ndarray, iters: int = 100, l2: float = 1e-3) -> tuple[float, float]:
    """(a, c) maximising the Bernoulli likelihood of ``success`` [N] under sigmoid(a * logits + c): Newton's
    method with step halving (the loss never rises) and a small ridge (all-success or all-failure sets still
    give finite numbers)."""
    x = np.asarray(logits, np.float64).reshape(-1)
    y = np.asarray(success, np.float64).reshape(-1)
    if x.size < 10 or x.size != y.size:
        raise InputError(f"calibrating the score needs at least 10 samples with outcomes, got {x.size}.")
    X = np.stack([x, np.ones_like(x)], 1)

    def loss(w):
        z = X @ w
        return float(np.sum(np.logaddexp(0.0, z) - y * z) + 0.5 * l2 * w @ w)

    w = np.array([1.0, 0.0])
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-(X @ w)))
        grad = X.T @ (p - y) + l2 * w
        hess = (X * (p * (1 - p))[:, None]).T @ X + l2 * np.eye(2)
        step = np.linalg.solve(hess, grad)
        t, now = 1.0, loss(w)
        while loss(w - t * step) > now and t > 1e-8:
            t /= 2
        w = w - t * step
        if np.abs(t * step).max() < 1e-9:
            break
    return float(w[0]), float(w[1])


def expected_calibration_error(prob: np.ndarray, success: np.ndarray, bins: int = 10) -> float:
    """The mean |success rate - mean probability| over equal-width probability bins, weighted by bin size."""
    prob, success = np.asarray(prob, float), np.asarray(success, float)
    idx = np.clip((prob * bins).astype(int), 0, bins - 1)
    return float(sum(abs(success[idx == b].mean() - prob[idx == b].mean()) * (idx == b).mean()
                     for b in range(bins) if (idx == b).any()))


def fold_into_scorer(model, a: float, c: float) -> None:
    """Rescale the scorer's last layer in place so its logits become ``a * logit + c``."""
    if not a > 0:
        raise InputError(f"a calibration slope of {a:g} would reverse the ranking; the scorer cannot be calibrated "
                         "on this set.")
    last = model.core.head.scorer.out[-1]
    with torch.no_grad():
        last.weight.mul_(a)
        last.bias.mul_(a).add_(c)


def calibrate(model="default", data: str = "", out: str = "", format: str | None = None, steps: int | None = None,
              samples: int | None = None, seed: int = 0, show_progress: bool = True) -> dict:
    """Fit the top-1 score of ``model`` to its outcomes on ``data`` (the paper's success test) and write the
    calibrated model to ``out``. Returns {"a", "c", "n", "success", "mean_score_before", "ece_before",
    "mean_score_after", "ece_after", "out"}; the figures are on ``data`` itself (check on another set)."""
    from lgdkit import load_model
    from lgdkit.data.formats import open_dataset
    from lgdkit.evaluate import predict_prepared
    from lgdkit.geometry import grasp_success
    from lgdkit.model.io import write_model_dir
    from lgdkit.prepare import prepare

    if not out:
        raise InputError("name the calibrated model's folder with --calibrate OUT.")
    name = model
    if isinstance(model, str):
        model = load_model(model)
    if not hasattr(model, "core"):
        raise InputError(f"{name} is a TorchScript export: calibrate the checkpoint it was exported from, then "
                         "export that.")
    if not (model.cfg.head == "lgd" and model.cfg.score_head):
        raise InputError(f"{name} has no learned ranking (score_head) to calibrate.")
    reader = open_dataset(data, format)
    prep = prepare(reader, model, show_progress=show_progress)
    top, _ = predict_prepared(model, prep, steps or model.cfg.steps, samples or model.cfg.samples, seed=seed)
    ok = np.array([grasp_success(top[i, :5], prep.gt_all[i]) for i in range(len(prep))], float)
    p = np.clip(top[:, 5].astype(np.float64), EPS, 1 - EPS)
    logit = np.log(p / (1 - p))
    a, c = fit_platt(logit, ok)
    after = 1.0 / (1.0 + np.exp(-(a * logit + c)))
    fold_into_scorer(model, a, c)
    write_model_dir(model, out, extra={"score_calibration": {"a": a, "c": c, "data": str(data), "n": int(ok.size)}})
    return {"a": round(a, 4), "c": round(c, 4), "n": int(ok.size), "success": round(float(ok.mean()), 4),
            "mean_score_before": round(float(p.mean()), 4), "ece_before": round(expected_calibration_error(p, ok), 4),
            "mean_score_after": round(float(after.mean()), 4),
            "ece_after": round(expected_calibration_error(after, ok), 4), "out": str(out)}
