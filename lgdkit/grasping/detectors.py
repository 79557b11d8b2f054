"""Detectors for the grasp loop, and the fusion of several frames with the grasp tracker.

A detector follows a tiny protocol: ``detect(rgb, prompt, depth=None) -> np.ndarray [K, 6]`` (pixels, the
docs/architecture.md convention, best first) and, optionally, ``prepare(observation)`` called on each frame
first. ``ModelDetector`` runs an LGD model; ``OracleDetector`` labels the simulator's ground truth (its
``prepare(observation, truth)`` takes the trial's target: ``lgdkit.grasping.sim_trials`` binds it).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lgdkit.errors import InputError, NotAvailableError
from lgdkit.grasping.pose import PAD_WIDTH_M, feasible_grasps


@dataclass
class Truth:
    """Simulator ground truth for a trial's target: object id and the part the prompt means; ``table_z_m``:
    the table top in the robot's base frame (None: the oracle estimates it from the depth, as the loop does)."""

    object_id: int
    part_index: int
    table_z_m: float | None = None


class OracleDetector:
    """Ground-truth grasps: the data generator's labeller (``lgdkit.scene.grasps.label_grasps``) on the
    target part's mask in the simulator's segmentation; falls back to the part's principal axis.

    With a robot ``profile`` the oracle ranks a pool of ``pool`` labels (best T~ first) by what the grasp
    loop can execute top-down (``lgdkit.grasping.pose.feasible_grasps``: something between the jaws, the
    gripper landing on nothing the camera sees) and returns the first ``samples``: the labels are drawn on
    the 2-D mask, and the best of them may lie on the side of a tall object whose top the palm would hit."""

    name = "oracle"

    def __init__(self, *, stroke_m: float, samples: int = 8, seed: int = 0, fallback: bool = True,
                 profile=None, pool: int = 50):
        self.samples = samples
        self.seed = seed
        self.stroke_m = stroke_m
        self.fallback = fallback
        self.profile = profile
        self.pool = max(pool, samples)
        self._obs = None
        self._truth = None

    def prepare(self, obs, truth: Truth) -> None:
        """The trial's ground truth: ``obs.extras["seg"]`` (the sim's segmentation) and the target."""
        self._obs, self._truth = obs, truth

    def detect(self, rgb, prompt, depth=None) -> np.ndarray:
        from lgdkit.scene.grasps import LabelConfig, label_grasps

        if self._obs is None or self._truth is None or "seg" not in self._obs.extras:
            raise NotAvailableError("The oracle detector needs the simulator's ground truth (backend 'sim').")
        from lgdkit.data.native import decode_seg

        seg = self._obs.extras["seg"]
        objects, parts = decode_seg(seg)
        oid, part = self._truth.object_id, self._truth.part_index
        obj = objects == oid
        part_mask = obj & (parts == part)
        if part_mask.sum() < 4:
            part_mask = obj
        if obj.sum() < 4:
            return np.zeros((0, 6), np.float32)
        ys, xs = np.nonzero(obj)
        d = self._obs.depth_m[ys, xs]
        d = float(np.median(d[d > 0])) if np.any(d > 0) else 0.5
        px_per_m = self._obs.K[1, 1] / d
        cfg = LabelConfig(jaw_px=max(PAD_WIDTH_M * px_per_m, 3.0), margin_px=max(0.006 * px_per_m, 2.0),
                          max_open_px=(self.stroke_m - 0.004) * px_per_m,
                          max_grasps=self.samples if self.profile is None else self.pool)
        labels = label_grasps(part_mask=part_mask, object_mask=obj, rng=np.random.default_rng(self.seed),
                              free_mask=seg == 0, config=cfg)
        if len(labels.grasps):
            g = np.concatenate([labels.grasps, labels.score[:, None]], axis=1).astype(np.float32)
            if self.profile is not None:
                ok = feasible_grasps(self.profile, g, self._obs, self._truth.table_z_m)
                g = g[np.argsort(~ok, kind="stable")]
            return g[: self.samples]
        if not self.fallback:
            return np.zeros((0, 6), np.float32)
        return principal_axis_grasp(part_mask, cfg.jaw_px, cfg.margin_px)[None]


def principal_axis_grasp(mask: np.ndarray, jaw_px: float, margin_px: float) -> np.ndarray:
    """A grasp [6] across the mask's narrow direction at its centroid (score 0.5)."""
    ys, xs = np.nonzero(mask)
    pts = np.stack([xs + 0.5, ys + 0.5], axis=1)
    c = pts.mean(axis=0)
    cov = np.cov((pts - c).T) if len(pts) > 2 else np.eye(2)
    evals, evecs = np.linalg.eigh(cov)
    minor = evecs[:, 0]  # closing along the narrow direction
    extent = np.ptp((pts - c) @ minor) + 1.0
    theta = float(np.arctan2(-minor[1], minor[0]))
    theta = (theta + np.pi / 2) % np.pi - np.pi / 2
    return np.array([c[0], c[1], extent + 2 * margin_px, jaw_px, theta, 0.5], np.float32)


class ModelDetector:
    """An LGD model (``lgdkit.load_model``): ``predict(rgb, prompt, samples=K, steps=S, seed=...)``."""

    name = "model"

    def __init__(self, model: str = "default", samples: int | None = None, steps: int | None = None, seed: int = 0,
                 device: str = "cpu"):
        import lgdkit

        self.model = lgdkit.load_model(model, device=device)
        self.samples, self.steps, self.seed = samples, steps, seed
        self._calls = 0

    def detect(self, rgb, prompt, depth=None) -> np.ndarray:
        # A new (reproducible) noise seed per call, so fused frames are independent samples.
        pred = self.model.predict(rgb, prompt, samples=self.samples, steps=self.steps, seed=self.seed + self._calls)
        self._calls += 1
        g = np.asarray(pred.grasps, dtype=np.float32).reshape(-1, 6)
        return g[np.argsort(-g[:, 5], kind="stable")]


def make_detector(detector: str, *, stroke_m: float, model: str = "default", samples: int | None = None,
                  seed: int = 0, profile=None):
    """``stroke_m``: the gripper's (``profile.gripper.stroke_m``), the oracle's widest grasp; ``samples`` None:
    the model's own default K (the oracle keeps 8 candidates); ``profile``: the robot's, by which the oracle
    ranks its labels (``OracleDetector``)."""
    if detector == "oracle":
        return OracleDetector(samples=samples or 8, seed=seed, stroke_m=stroke_m, profile=profile)
    if detector == "model":
        return ModelDetector(model, samples=samples, seed=seed)
    raise InputError(f"Unknown detector '{detector}' (model, oracle).")



def detect_fused(detector, prompt: str, observe, frames: int = 1):
    """Detect on ``frames`` frames and fuse them: ``observe(k)`` returns frame k (an ``Observation``).

    One frame: its grasps. More: each frame's grasps go through ``lgdkit.tracking.GraspTracker``; the result
    is the tracker's fused grasp first, then the last frame's samples as fall-backs. Returns
    ``(grasps [K, 6] float32, the last observation)``.
    """
    grasps = np.zeros((0, 6), np.float32)
    tracker = fused = obs = None
    for k in range(max(int(frames), 1)):
        obs = observe(k)
        if hasattr(detector, "prepare"):
            detector.prepare(obs)
        grasps = np.asarray(detector.detect(obs.rgb, prompt, depth=obs.depth_m), dtype=np.float32).reshape(-1, 6)
        if frames > 1:
            from lgdkit.tracking import GraspTracker

            tracker = tracker or GraspTracker()
            fused = tracker.update(grasps if len(grasps) else None, obs.timestamp_s)
    if tracker is not None and fused is not None:
        grasps = np.concatenate([np.asarray(fused, np.float32).reshape(1, -1)[:, :6], grasps])
    return grasps, obs
