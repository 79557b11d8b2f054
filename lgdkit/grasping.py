"""The grasp loop: observe -> detect -> 6-DoF grasp -> plan -> execute -> close -> lift -> verify.

One trial on the ``sim`` backend:

1. A scene of the data generator's library (``lgdkit.scene``; ``single``: one object, ``cluttered``: 5-8
   objects with same-category distractors) and its camera; the robot starts at home, out of view.
2. The prompt: the user's (the scene is sampled to contain the object it names, unambiguously) or, without
   one, drawn from the scene as the data generator does (an object-level instruction for a random object).
3. ``observe()`` -> ``detector.detect(rgb, prompt, depth)`` -> grasps ``[K, 6]`` (pixels, the
   docs/architecture.md convention), best first.
4. ``grasp_pose_from_rect``: the rectangle, the depth image, ``K`` and ``T_base_camera`` (from a calibration
   file with ``calib=``, else the simulator's ground truth; ``TrialResult.T_base_camera_source`` says which)
   give a top-down tool pose ``T_base_tcp`` and an opening width. Candidates are tried best first until one
   is reachable (IK within the joint limits, the tool inside the workspace).
5. Chained jerk-limited segments: home -> pre-grasp (12 cm above) -> grasp (slow, straight down) -> close
   -> lift 15 cm (slow) -> hold 2 s.
6. Verdict: success when the prompt's object is >= 10 cm above its start and still there after the 2 s
   hold; if another object is lifted instead the failure is ``wrong_object``. Other failures: ``no_grasp``
   (nothing detected), ``unreachable``, ``safety``, ``gripper``, ``missed`` (nothing lifted), ``dropped``.

Detectors follow a tiny protocol, ``detect(rgb, prompt, depth=None) -> np.ndarray [K, 6]``, with an optional
``prepare(observation, truth)`` called first (the oracle reads the simulator's ground truth there).
"""

from __future__ import annotations

import dataclasses
import json
import logging
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lgdkit.errors import (
    BackendError,
    GripperError,
    InputError,
    ModelFileError,
    NotAvailableError,
    SafetyError,
    UnreachableError,
)

log = logging.getLogger(__name__)

SCENES = {"single": (1, 1), "cluttered": (5, 8)}
LIFT_SUCCESS_M = 0.10
HOLD_S = 2.0
PRE_GRASP_HEIGHT_M = 0.12
LIFT_HEIGHT_M = 0.15
GRASP_DEPTH_M = 0.025
"""How far below the object's top the pad centres go (at most half the object's height)."""
OPEN_MARGIN_M = 0.012
"""Opening beyond the object's width at the grasp, each side together."""
FINGERTIP_BELOW_TCP_M = 0.010
"""The pads' tips are this far below the tool-centre point (robots/iiwa_2f85.urdf)."""
TABLE_CLEARANCE_M = 0.0007
PAD_WIDTH_M = 0.022
PAD_THICKNESS_M = 0.010
"""Pad size across the closing axis and along it (robots/iiwa_2f85.urdf)."""
JAW_COLLISION_MARGIN_M = 0.004
"""Seen points this far above a pad's tips inside its footprint mean the pad would land on them."""
MIN_OBJECT_HEIGHT_M = 0.006
"""A rectangle whose central depth is less than this above the table has nothing between the jaws."""
CAMERA_SIZE_PX = 224


# --------------------------------------------------------------------------------------------------------
# Geometry: image rectangle -> 6-DoF grasp
# --------------------------------------------------------------------------------------------------------


@dataclass
class GraspPose:
    """A top-down grasp in the robot base frame: ``T_base_tcp`` (z = approach, pointing down; x = closing
    axis), the opening ``width_m`` the object needs, and the image rectangle ``rect`` [6] it came from."""

    T_base_tcp: np.ndarray
    width_m: float
    rect: np.ndarray
    top_z_m: float


def _backproject(uv: np.ndarray, z: np.ndarray, K: np.ndarray, dist=None) -> np.ndarray:
    """Camera-frame points [N, 3] of continuous pixel coordinates [N, 2] (pixel i's centre at i + 0.5) at
    depths [N]. ``dist``: OpenCV distortion coefficients (a calibration's), removed before back-projection."""
    if dist is not None and np.any(np.asarray(dist, float) != 0):
        import cv2

        K_cv = np.asarray(K, np.float64).copy()
        K_cv[:2, 2] -= 0.5  # OpenCV puts pixel i's centre at i
        xy = cv2.undistortPoints((np.asarray(uv, np.float64) - 0.5).reshape(-1, 1, 2), K_cv,
                                 np.asarray(dist, np.float64)).reshape(-1, 2)
        return np.stack([xy[:, 0] * z, xy[:, 1] * z, np.asarray(z, np.float64) * np.ones(len(xy))], axis=1)
    x = (uv[:, 0] - K[0, 2]) / K[0, 0] * z
    y = (uv[:, 1] - K[1, 2]) / K[1, 1] * z
    return np.stack([x, y, z], axis=1)


def _rect_pixels(rect, shape, along_frac: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Integer pixel indices (rows, cols) whose centres lie in the rectangle (its central ``along_frac``
    along the grasp axis)."""
    x, y, w, h, th = (float(v) for v in rect[:5])
    H, W = shape
    r = int(np.ceil(0.5 * np.hypot(w, h))) + 1
    x0, x1 = max(int(x) - r, 0), min(int(x) + r + 1, W)
    y0, y1 = max(int(y) - r, 0), min(int(y) + r + 1, H)
    if x0 >= x1 or y0 >= y1:
        return np.zeros(0, int), np.zeros(0, int)
    jj, ii = np.meshgrid(np.arange(x0, x1), np.arange(y0, y1))
    du, dv = jj + 0.5 - x, ii + 0.5 - y
    a = du * np.cos(th) - dv * np.sin(th)  # along the axis (cos th, -sin th)
    b = du * np.sin(th) + dv * np.cos(th)  # across it
    m = (np.abs(a) <= along_frac * w / 2) & (np.abs(b) <= max(h, 2.0) / 2)
    return ii[m], jj[m]


def grasp_pose_from_rect(rect, depth_m: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray,
                         stroke_m: float = 0.085, z_min_m: float = 0.0, dist=None) -> GraspPose:
    """The 6-DoF top-down grasp for image rectangle ``rect`` (x, y, w, h, theta[, score]).

    The object's top is the 90th percentile height (base frame) of the depth points in the rectangle's
    central half; the table's is the 10th percentile over the whole rectangle (the jaws land beside the
    object). The pads go ``GRASP_DEPTH_M`` below the top (at most half the object's height), never lower
    than ``z_min_m``. The centre, closing axis and width come from casting the rectangle's centre and jaw
    points onto the horizontal plane of the object's top. Raises ``UnreachableError`` without valid depth.
    """
    rect = np.asarray(rect, dtype=np.float64)
    depth = np.asarray(depth_m, dtype=np.float64)
    R, t = T_base_camera[:3, :3], T_base_camera[:3, 3]

    def points(rows, cols):
        z = depth[rows, cols]
        ok = np.isfinite(z) & (z > 0)
        uv = np.stack([cols[ok] + 0.5, rows[ok] + 0.5], axis=1)
        return _backproject(uv, z[ok], K, dist) @ R.T + t

    inner = points(*_rect_pixels(rect, depth.shape, 0.5))
    whole = points(*_rect_pixels(rect, depth.shape, 1.0))
    if len(inner) < 3 or len(whole) < 3:
        raise UnreachableError("The grasp rectangle has no valid depth readings.")
    top_z = float(np.percentile(inner[:, 2], 90))
    table_z = float(np.percentile(whole[:, 2], 10))
    height = max(top_z - table_z, 0.0)
    z = max(top_z - min(GRASP_DEPTH_M, 0.5 * height), z_min_m)
    # Centre and jaw points: the rectangle's pixels cast onto the horizontal plane of the object's top.
    x, y, w, _, th = rect[:5]
    axis_px = np.array([np.cos(th), -np.sin(th)])
    uv = np.array([[x, y], [x, y] - axis_px * w / 2, [x, y] + axis_px * w / 2])
    rays = _backproject(uv, np.ones(3), K, dist) @ R.T
    if np.any(rays[:, 2] > -1e-3):
        raise UnreachableError("The camera looks too flat at the grasp to place it on the object.")
    P = t + rays * ((top_z - t[2]) / rays[:, 2])[:, None]
    width = float(np.linalg.norm(P[2] - P[1]))
    axis = P[2] - P[1]
    axis[2] = 0.0
    if np.linalg.norm(axis) < 1e-9:
        raise UnreachableError("The grasp axis is vertical in the base frame; a top-down grasp cannot close on it.")
    x_axis = axis / np.linalg.norm(axis)
    z_axis = np.array([0.0, 0.0, -1.0])
    y_axis = np.cross(z_axis, x_axis)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2] = x_axis, y_axis, z_axis
    T[:3, 3] = [P[0, 0], P[0, 1], z]
    return GraspPose(T, min(width, stroke_m), rect, top_z)


def depth_cloud(depth_m: np.ndarray, K: np.ndarray, T_base_camera: np.ndarray, dist=None) -> np.ndarray:
    """Base-frame points [N, 3] of every valid depth pixel."""
    depth = np.asarray(depth_m, dtype=np.float64)
    rows, cols = np.nonzero(np.isfinite(depth) & (depth > 0))
    uv = np.stack([cols + 0.5, rows + 0.5], axis=1)
    return _backproject(uv, depth[rows, cols], K, dist) @ T_base_camera[:3, :3].T + T_base_camera[:3, 3]


def jaws_collide(pose: GraspPose, cloud_base: np.ndarray, open_width_m: float, min_points: int = 3) -> bool:
    """Whether either open pad, coming straight down to the grasp, would land on something the camera sees:
    at least ``min_points`` points of ``cloud_base`` [N, 3] inside a pad's footprint (``PAD_THICKNESS_M``
    beyond the opening along the closing axis, ``PAD_WIDTH_M`` across it) higher than
    ``JAW_COLLISION_MARGIN_M`` above the pad tips. Points hidden from the camera are not checked."""
    T = pose.T_base_tcp
    rel = cloud_base - T[:3, 3]
    a = rel @ T[:3, 0]  # along the closing axis
    b = rel @ T[:3, 1]  # across it
    tip_z = T[2, 3] - FINGERTIP_BELOW_TCP_M
    half = open_width_m / 2
    in_pad = (np.abs(a) >= half) & (np.abs(a) <= half + PAD_THICKNESS_M) & (np.abs(b) <= PAD_WIDTH_M / 2)
    return int(np.count_nonzero(in_pad & (cloud_base[:, 2] > tip_z + JAW_COLLISION_MARGIN_M))) >= min_points


def order_poses(poses: list, cloud_base: np.ndarray, table_z_m: float, open_width) -> list:
    """Candidates in the order to try them: the detector's (best first), except that those with nothing
    between the jaws (the depth in the rectangle's centre is within ``MIN_OBJECT_HEIGHT_M`` of the table
    top ``table_z_m``) go last, and before them those whose jaws would come down on something
    (``jaws_collide`` with ``open_width(pose)``)."""
    return sorted(poses, key=lambda ps: (ps.top_z_m - table_z_m < MIN_OBJECT_HEIGHT_M,
                                         jaws_collide(ps, cloud_base, open_width(ps))))


def _open_width(prof, pose: GraspPose) -> float:
    return min(prof.gripper.stroke_m, pose.width_m + OPEN_MARGIN_M)


def flipped(T_base_tcp: np.ndarray) -> np.ndarray:
    """The same parallel-jaw grasp turned half a turn about the approach axis."""
    return T_base_tcp @ np.diag([-1.0, -1.0, 1.0, 1.0])


# --------------------------------------------------------------------------------------------------------
# Detectors
# --------------------------------------------------------------------------------------------------------


@dataclass
class Truth:
    """Simulator ground truth for a trial's target: object id and the part the prompt means."""

    object_id: int
    part_index: int


class OracleDetector:
    """Ground-truth grasps: the data generator's labeller (``lgdkit.scene.grasps.label_grasps``) on the
    target part's mask in the simulator's segmentation; falls back to the part's principal axis."""

    name = "oracle"

    def __init__(self, samples: int = 8, seed: int = 0, stroke_m: float = 0.085, fallback: bool = True):
        self.samples = samples
        self.seed = seed
        self.stroke_m = stroke_m
        self.fallback = fallback
        self._obs = None
        self._truth = None

    def prepare(self, obs, truth: Truth) -> None:
        self._obs, self._truth = obs, truth

    def detect(self, rgb, prompt, depth=None) -> np.ndarray:
        from lgdkit.scene.grasps import LabelConfig, label_grasps

        if self._obs is None or self._truth is None or "seg" not in self._obs.extras:
            raise NotAvailableError("The oracle detector needs the simulator's ground truth (backend 'sim').")
        seg = self._obs.extras["seg"].astype(np.int64)
        oid, part = self._truth.object_id, self._truth.part_index
        obj = (seg // 16) == oid + 1
        part_mask = obj & (seg % 16 == part)
        if part_mask.sum() < 4:
            part_mask = obj
        if obj.sum() < 4:
            return np.zeros((0, 6), np.float32)
        ys, xs = np.nonzero(obj)
        d = self._obs.depth_m[ys, xs]
        d = float(np.median(d[d > 0])) if np.any(d > 0) else 0.5
        px_per_m = self._obs.K[1, 1] / d
        cfg = LabelConfig(jaw_px=max(PAD_WIDTH_M * px_per_m, 3.0), margin_px=max(0.006 * px_per_m, 2.0),
                          max_open_px=(self.stroke_m - 0.004) * px_per_m, max_grasps=self.samples)
        labels = label_grasps(part_mask=part_mask, object_mask=obj, rng=np.random.default_rng(self.seed),
                              free_mask=seg == 0, config=cfg)
        if len(labels.grasps):
            return np.concatenate([labels.grasps, labels.score[:, None]], axis=1).astype(np.float32)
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

        try:
            self.model = lgdkit.load_model(model, device=device)
        except ImportError:
            raise NotAvailableError("The LGD model loader is not available yet; use --detector oracle.") from None
        self.samples, self.steps, self.seed = samples, steps, seed
        self._calls = 0

    def detect(self, rgb, prompt, depth=None) -> np.ndarray:
        # A new (reproducible) noise seed per call, so fused frames are independent samples.
        pred = self.model.predict(rgb, prompt, samples=self.samples, steps=self.steps, seed=self.seed + self._calls)
        self._calls += 1
        g = np.asarray(pred.grasps, dtype=np.float32).reshape(-1, 6)
        return g[np.argsort(-g[:, 5], kind="stable")]


def make_detector(detector: str, model: str = "default", samples: int | None = None, seed: int = 0,
                  stroke_m: float = 0.085):
    """``samples`` None: the model's own default K (the oracle keeps 8 candidates)."""
    if detector == "oracle":
        return OracleDetector(samples=samples or 8, seed=seed, stroke_m=stroke_m)
    if detector == "model":
        return ModelDetector(model, samples=samples, seed=seed)
    raise InputError(f"Unknown detector '{detector}' (model, oracle).")


# --------------------------------------------------------------------------------------------------------
# Prompts and scenes
# --------------------------------------------------------------------------------------------------------


@dataclass
class PromptTarget:
    category: str
    color: str | None
    size: str | None
    part: str | None


def parse_prompt(prompt: str, categories: dict | None = None) -> PromptTarget:
    """The object category (longest noun match), colour, size and part words of a prompt; ``categories``:
    the scene library's (default: the procedural one; ``lgdkit.scene.assets.scene_categories``)."""
    from lgdkit.scene.colors import COLOR_NAMES
    from lgdkit.scene.objects import CATEGORIES
    from lgdkit.scene.prompts import SIZE_WORDS

    cats = categories if categories is not None else CATEGORIES

    text = " " + " ".join(re.findall(r"[a-z]+", prompt.lower())) + " "
    found = [(len(c.noun), name) for name, c in cats.items() if f" {c.noun} " in text]
    if not found:
        nouns = ", ".join(sorted(c.noun for c in cats.values()))
        raise InputError(f"The prompt names no object the simulation knows ({nouns}).")
    category = max(found)[1]
    words = set(text.split())
    colors = [c for c in COLOR_NAMES if c in words]
    sizes = [s for s in SIZE_WORDS if s in words]
    parts = [p for p in cats[category].parts if p.replace("_", " ") in text and p != category]
    return PromptTarget(category, colors[0] if colors else None, sizes[0] if sizes else None,
                        parts[0] if parts else None)


def sample_trial_scene(rng: np.random.Generator, scene: str, prompt: str | None, style: str = "randomized",
                       assets=None):
    """(SceneSpec, prompt, target object id, part index) for one trial; ``assets``: an ``AssetLibrary`` whose
    real objects join the scenes (as in ``lgdkit data generate --assets``)."""
    from lgdkit.scene.assets import grasp_part_index, scene_categories
    from lgdkit.scene.builder import assign_size_words, sample_scene_spec
    from lgdkit.scene.colors import COLOR_NAMES
    from lgdkit.scene.prompts import make_prompt, resolve_reference

    categories = scene_categories(assets)

    if scene not in SCENES:
        raise InputError(f"Unknown scene '{scene}' (single, cluttered).")
    n = SCENES[scene]
    pair = 0.0 if scene == "single" else 1.0
    if prompt is None:
        for _ in range(100):
            spec = sample_scene_spec(rng, n, style, pair_prob=pair, assets=assets)
            if not spec.objects or (scene == "cluttered" and len(spec.objects) < 5):
                continue
            ids = [o.id for o in spec.objects]
            target = int(ids[int(rng.integers(len(ids)))])
            made = make_prompt(rng, spec, target, None)
            if made is not None:
                return spec, made[0], target, grasp_part_index(spec.object(target), categories)
        raise InputError("Could not draw an unambiguous prompt for this scene seed.")
    want = parse_prompt(prompt, categories)
    cat = categories[want.category]
    for _ in range(200):
        spec = sample_scene_spec(rng, n, style, require_one_of=[want.category], pair_prob=pair, assets=assets)
        if not spec.objects or spec.objects[0].category != want.category:
            continue
        if scene == "cluttered" and len(spec.objects) < 5:
            continue
        target = spec.objects[0]
        if target.asset is not None and (want.part or (want.color and want.color != target.color)):
            continue  # a mesh asset is one part in its own colours: draw a procedural one (or another asset)
        part_index = cat.parts.index(want.part) if want.part else grasp_part_index(target, categories)
        if want.color:
            target.color = want.color
            for o in spec.objects[1:]:
                if o.category == want.category and o.color == want.color and not want.size:
                    o.color = str(rng.choice([c for c in COLOR_NAMES if c != want.color]))
        if want.size and len([o for o in spec.objects if o.category == want.category]) < 2:
            continue
        assign_size_words(spec.objects)
        if want.size and target.size_word != want.size:
            continue
        if resolve_reference(prompt, spec, want.category) == [target.id]:
            return spec, prompt, target.id, part_index
    raise InputError(f"Could not build a scene where '{prompt}' names exactly one object.")


# --------------------------------------------------------------------------------------------------------
# Trials
# --------------------------------------------------------------------------------------------------------


@dataclass
class TrialResult:
    trial: int
    seed: int
    scene: str
    prompt: str
    target: str
    success: bool
    lifted: str | None
    """The object that ended lifted (``color category``), None if none."""
    failure: str | None
    grasp: list | None = None
    """The executed image rectangle (x, y, w, h, theta, score)."""
    T_base_camera_source: str = "sim ground truth"
    timings: dict = field(default_factory=dict)
    """Seconds: setup (scene + first observation), detect, plan, execute, total (wall); sim (simulated)."""

    def to_json(self) -> dict:
        d = dataclasses.asdict(self)
        d["timings"] = {k: round(v, 3) for k, v in self.timings.items()}
        return d


def summarize(results: list[TrialResult]) -> dict:
    n = len(results)
    if n == 0:
        return {"summary": True, "trials": 0, "success_rate": 0.0}
    fails: dict[str, int] = {}
    for r in results:
        if r.failure:
            fails[r.failure] = fails.get(r.failure, 0) + 1
    return {"summary": True, "trials": n, "success_rate": round(sum(r.success for r in results) / n, 4),
            "wrong_object_rate": round(fails.get("wrong_object", 0) / n, 4), "failures": fails,
            "mean_trial_s": round(float(np.mean([r.timings.get("total", 0.0) for r in results])), 3)}


class _Recorder:
    """Renders a side view every few physics steps and writes it beside the annotated observation."""

    def __init__(self, path: str, world, every_steps: int = 30, size=(288, 216)):
        from lgdkit.imageio import VideoWriter
        from lgdkit.scene.camera import intrinsics, look_at

        self.world = world
        self.every = every_steps
        self.fps = 1.0 / (every_steps * world.profile.sim.time_step_s)
        self.writer = VideoWriter(path, self.fps)
        self.size = size
        self.panel = None
        self._k = 0
        self.view_K = intrinsics(size[0], size[1], 50.0)
        self.view_T = look_at([0.75, -1.25, 1.0], [-0.25, 0.0, 0.3], [0.0, 0.0, 1.0])
        world.step_callbacks.append(self._on_step)

    def set_panel(self, image: np.ndarray) -> None:
        import cv2

        h = self.size[1]
        self.panel = cv2.resize(image, (int(round(image.shape[1] * h / image.shape[0])), h))

    def _on_step(self, world) -> None:
        self._k += 1
        if self._k % self.every:
            return
        self.frame()

    def frame(self) -> None:
        from lgdkit.draw import side_by_side
        from lgdkit.scene.camera import CameraSpec, render

        cam = CameraSpec(self.view_K, self.view_T, self.size[0], self.size[1])
        rgb, _, _ = render(self.world.client, cam, None)
        self.writer.write(side_by_side(self.panel, rgb) if self.panel is not None else rgb)

    def close(self) -> None:
        if self._on_step in self.world.step_callbacks:
            self.world.step_callbacks.remove(self._on_step)
        self.writer.close()


def _label(spec, object_id: int) -> str:
    o = spec.object(object_id)
    return f"{o.color} {o.category}"


def _lifted_objects(world, start_z: dict) -> list[int]:
    return [i for i in world.object_ids() if world.object_position(i)[2] - start_z[i] >= LIFT_SUCCESS_M]


def _camera_for(prof, rng, spec):
    from lgdkit.scene.camera import CameraSpec, sample_camera

    if prof.camera.source == "fixed":
        return CameraSpec(np.asarray(prof.camera.K, float),
                          prof.T_world_base() @ np.asarray(prof.camera.T_base_camera, float),
                          prof.camera.width_px, prof.camera.height_px)
    return sample_camera(rng, (prof.camera.width_px, prof.camera.height_px), spec.style,
                         table_top_z=spec.table.top_z)


BORDER_PX = 2
"""A trial's target must not reach within this many pixels of the image border (``in_full_view``)."""


def in_full_view(obs, object_id: int, border_px: int = BORDER_PX) -> bool:
    """Whether the object is seen (its segmentation has pixels) and none of them lies within ``border_px``
    of the image border: the camera sees all of it, so the depth behind a grasp on it is all there.

    Trials whose target is cut by the image edge are resampled (the same for every detector): a grasp
    computed from part of an object lands on its cut edge, and the jaw beyond the border hits what the
    camera cannot see. This keeps the benchmark about grasping, not about the scene sampler's framing.
    """
    seg = obs.extras["seg"].astype(np.int64)
    obj = (seg // 16) == object_id + 1
    if not obj.any():
        return False
    b = border_px
    inner = np.zeros_like(obj)
    inner[b:-b, b:-b] = True
    return not np.any(obj & ~inner)


def _setup_scene(robot, rng, scene: str, prompt: str | None, assets=None):
    """Load a trial's scene; returns (spec, prompt, target id, part index, first observation).

    A drawn prompt (``prompt`` None) follows the data generator: a target whose part has no positive grasp
    label in the first view gets no prompt, and another object of the scene is tried (then another scene).
    Targets cut by the image border are never chosen (``in_full_view``), with or without a user's prompt.
    """
    from lgdkit.scene.assets import grasp_part_index, scene_categories
    from lgdkit.scene.prompts import make_prompt

    categories = scene_categories(assets)
    world, prof = robot.world, robot.profile
    labeller = OracleDetector(stroke_m=prof.gripper.stroke_m, fallback=False)

    def graspable(obs, object_id, part):
        labeller.prepare(obs, Truth(object_id, part))
        return len(labeller.detect(obs.rgb, "")) > 0

    for _ in range(20):
        spec, text, target, part_index = sample_trial_scene(rng, scene, prompt, assets=assets)
        world.load_scene(spec, _camera_for(prof, rng, spec))
        if target not in world.object_ids():
            continue
        obs = robot.camera.observe()
        if in_full_view(obs, target) and (prompt is not None or graspable(obs, target, part_index)):
            return spec, text, target, part_index, obs
        if prompt is not None:
            continue  # the user's object is cut by the image border: another scene
        for other in world.object_ids():
            part = grasp_part_index(spec.object(other), categories)
            made = make_prompt(rng, spec, other, None) if other != target else None
            if made is not None and in_full_view(obs, other) and graspable(obs, other, part):
                return spec, made[0], other, part, obs
    raise InputError("Could not set up a scene with a graspable target for this seed.")


def run_trial(robot, detector, trial: int, seed: int, scene: str = "single", prompt: str | None = None,
              calib=None, recorder=None, frames: int = 1, assets=None) -> TrialResult:
    """One trial on a connected sim ``Robot`` (``create_robot("sim")``); see the module docstring.

    ``frames`` > 1: detect on that many frames and fuse them with ``lgdkit.tracking.GraspTracker``."""
    world = robot.world
    prof = robot.profile
    t_start = time.perf_counter()
    timings: dict = {}
    rng = np.random.default_rng([seed, trial])
    t = time.perf_counter()
    spec, text, target, part_index, obs = _setup_scene(robot, rng, scene, prompt, assets)
    result = TrialResult(trial, seed, scene, text, _label(spec, target), False, None, None, timings=timings)
    source = obs.extras.get("T_base_camera_source", "backend")
    K, T_base_camera, dist = obs.K, obs.T_base_camera, None
    if calib is not None:
        # Calibration files hold OpenCV intrinsics (pixel i's centre at i); the loop's pixels are continuous
        # (centre at i + 0.5), so the principal point moves by half a pixel. Distortion is removed per point.
        K = np.asarray(calib.K, float).copy()
        K[:2, 2] += 0.5
        dist = np.asarray(calib.dist, float).reshape(-1)
        T_base_camera = calib.T_base_camera(robot.arm.kinematics.fk(robot.arm.joint_positions()))
        source = "calibration file"
    result.T_base_camera_source = source
    timings["setup"] = time.perf_counter() - t  # scene build, settle and the first observation

    t = time.perf_counter()
    grasps = np.zeros((0, 6), np.float32)
    tracker = None
    for k in range(max(int(frames), 1)):
        if k:  # another frame a little later (a real camera's next frame; the model samples anew)
            world.step(8)
            obs = robot.camera.observe()
        if hasattr(detector, "prepare"):
            detector.prepare(obs, Truth(target, part_index))
        grasps = np.asarray(detector.detect(obs.rgb, text, depth=obs.depth_m), dtype=np.float32).reshape(-1, 6)
        if frames > 1:
            from lgdkit.tracking import GraspTracker

            tracker = tracker or GraspTracker()
            fused = tracker.update(grasps if len(grasps) else None, obs.timestamp_s)
    if tracker is not None and fused is not None:
        # The tracker's fused grasp first, then the last frame's samples as fall-backs.
        grasps = np.concatenate([np.asarray(fused, np.float32).reshape(1, -1)[:, :6], grasps])
    timings["detect"] = time.perf_counter() - t
    if recorder is not None:
        from lgdkit.draw import draw_caption, draw_grasps

        recorder.set_panel(draw_caption(draw_grasps(obs.rgb, grasps[:1]) if len(grasps) else obs.rgb, text))
        recorder.frame()

    def finish(failure: str | None):
        result.failure = failure
        timings["total"] = time.perf_counter() - t_start
        timings["sim"] = world.time_s
        return result

    if len(grasps) == 0:
        return finish("no_grasp")

    t = time.perf_counter()
    arm, grip = robot.arm, robot.gripper
    ws = prof.workspace
    z_min = ws.min_xyz_m[2]
    table_z_base = float((world.T_base_world @ np.array([0, 0, spec.table.top_z, 1.0]))[2])
    z_min = max(z_min, table_z_base + FINGERTIP_BELOW_TCP_M + TABLE_CLEARANCE_M)
    plan = None
    last_err = None
    home = np.asarray(prof.arm.home_rad, float)
    cloud = depth_cloud(obs.depth_m, K, T_base_camera, dist)
    poses = []
    for g in grasps:
        try:
            poses.append(grasp_pose_from_rect(g, obs.depth_m, K, T_base_camera, prof.gripper.stroke_m, z_min,
                                              dist))
        except UnreachableError as err:
            last_err = err
    poses = order_poses(poses, cloud, table_z_base, lambda ps: _open_width(prof, ps))
    for pose in poses:
        for T in (pose.T_base_tcp, flipped(pose.T_base_tcp)):
            pre, lift = T.copy(), T.copy()
            pre[2, 3] += PRE_GRASP_HEIGHT_M
            lift[2, 3] += LIFT_HEIGHT_M
            try:
                to_pre = arm.plan_cartesian([pre], q_start=home)
                q_pre = to_pre.final_position
                down = arm.plan_cartesian([T], q_start=q_pre, speed_scale=prof.arm.approach_speed_scale,
                                          step_m=0.03)
                up = arm.plan_cartesian([lift], q_start=down.final_position,
                                        speed_scale=prof.arm.approach_speed_scale, step_m=0.03)
            except (UnreachableError, SafetyError) as err:
                last_err = err
                continue
            plan = (pose, to_pre, down, up)
            break
        if plan is not None:
            break
    timings["plan"] = time.perf_counter() - t
    if plan is None:
        log.info("trial %d: no reachable grasp (%s)", trial, last_err)
        return finish("unreachable")
    pose, to_pre, down, up = plan
    result.grasp = [round(float(v), 3) for v in pose.rect]

    t = time.perf_counter()
    start_z = {i: world.object_position(i)[2] for i in world.object_ids()}
    try:
        grip.open(_open_width(prof, pose))
        arm.execute(to_pre)
        arm.execute(down)
        grip.close(prof.gripper.default_force_n)
        arm.execute(up)
        lifted_before = _lifted_objects(world, start_z)
        world.step(int(round(HOLD_S / prof.sim.time_step_s)))
        lifted = _lifted_objects(world, start_z)
    except SafetyError as err:
        log.info("trial %d: %s", trial, err)
        return finish("safety")
    except GripperError as err:
        log.info("trial %d: %s", trial, err)
        return finish("gripper")
    except BackendError as err:
        log.info("trial %d: %s", trial, err)
        return finish("execution")
    finally:
        timings["execute"] = time.perf_counter() - t
    result.lifted = ", ".join(_label(spec, i) for i in lifted) or None
    if target in lifted:
        result.success = True
        return finish(None)
    if lifted:
        return finish("wrong_object")
    return finish("dropped" if target in lifted_before else "missed")


def run_trials(prompt: str | None = None, backend: str = "sim", scene: str = "single", seed: int = 0,
               trials: int = 1, detector: str = "model", model: str = "default", gripper: str = "sim",
               calib: str | None = None, record: str | None = None, gui: bool = False,
               profile: str = "iiwa_2f85_sim", samples: int | None = None, frames: int | None = None,
               on_trial=None, assets: str | None = None) -> list[TrialResult]:
    """Run ``trials`` grasp trials; ``on_trial(result)`` is called after each (the CLI prints JSON lines).

    ``prompt`` None: each trial draws its prompt from its scene. ``detector``: ``model`` (an LGD model,
    ``model`` = ``default`` or a checkpoint directory) or ``oracle`` (simulator ground truth). ``calib``: a
    calibration file (``lgdkit calibrate``) whose ``T_base_camera`` and ``K`` replace the ground truth.
    ``record``: an ``.mp4`` path for a video of every trial, the detected grasp drawn on the observation.
    ``frames``: frames fused by the grasp tracker per detection (default 3 for the model, 1 for the oracle).
    ``assets``: an asset library folder (``lgdkit data assets build``): its real objects join the scenes.
    """
    from lgdkit.backends import create_robot

    if backend != "sim":
        raise InputError(f"The grasp loop needs the simulated world to set scenes and judge trials; backend "
                         f"'{backend}' is not supported by 'lgdkit grasp' (use --backend sim).")
    if trials < 1:
        raise InputError("--trials must be at least 1.")
    if prompt is not None and not prompt.strip():
        raise InputError("The prompt is empty.")
    if scene not in SCENES:
        raise InputError(f"Unknown scene '{scene}' (single, cluttered).")
    library = None
    if assets is not None:
        from lgdkit.scene.assets import load_assets

        library = load_assets(str(Path(assets).expanduser().absolute()))
    robot = create_robot(backend, profile=profile, gripper=gripper, gui=gui)
    calib_result = None
    if calib is not None:
        from lgdkit.calibration.result import load_calibration

        if robot.profile.camera.source != "fixed":
            raise InputError(f"--calib needs a robot profile with a fixed camera (e.g. iiwa_2f85_sim_fixed_camera); "
                             f"'{robot.profile.name}' samples a new camera for every scene.")
        calib_result = load_calibration(calib, expect_profile=robot.profile.name,
                                        expect_size=(robot.profile.camera.width_px, robot.profile.camera.height_px))
        if calib_result.mode != "eye-to-hand":
            raise InputError("The sim grasp loop needs an eye-to-hand calibration (camera fixed).")
    try:
        det = make_detector(detector, model, samples=samples, seed=seed, stroke_m=robot.profile.gripper.stroke_m)
    except ModelFileError as err:
        raise ModelFileError(f"{err} Use --detector oracle to run the loop on ground-truth grasps.") from None
    results = []
    with robot:
        recorder = _Recorder(record, robot.world) if record else None
        try:
            for i in range(trials):
                n_frames = frames if frames is not None else (3 if detector == "model" else 1)
                res = run_trial(robot, det, i, seed, scene, prompt, calib_result, recorder, n_frames, library)
                log.info("trial %d: %s -> %s", i, res.prompt, "success" if res.success else res.failure)
                results.append(res)
                if on_trial is not None:
                    on_trial(res)
        finally:
            if recorder is not None:
                recorder.close()
                log.info("video written to %s", record)
    return results


def format_result(result: TrialResult) -> str:
    return json.dumps(result.to_json(), separators=(", ", ": "))


FIXED_CAMERA_PROFILE = "iiwa_2f85_sim_fixed_camera"


def bench_sim(trials: int = 30, seed: int = 0, model: str = "default", detectors=("oracle", "model"),
              gripper: str = "sim", profile: str | None = None, calib: str | None = None,
              scenes=("single", "cluttered"), samples: int | None = None, on_trial=None,
              assets: str | None = None) -> dict:
    """The paper's Table 4 in simulation: ``trials`` single-object and ``trials`` cluttered trials (fixed
    seeds: trial i of scene kind k uses the same scene for every detector), for each detector.

    ``calib``: a calibration file whose ``T_base_camera`` and ``K`` replace the simulator's; it needs a fixed
    camera, so ``profile`` defaults to ``iiwa_2f85_sim_fixed_camera`` then (else ``iiwa_2f85_sim``).
    ``assets``: an asset library folder whose real objects join the scenes.

    Returns ``{"trials", "seed", "profile", "gripper", "T_base_camera_source", "rows": [{"detector",
    "scene", "trials", "success_rate", "wrong_object_rate", "mean_trial_s", "failures"} | {"detector",
    "scene", "error"}]}``; a detector that cannot run (no model yet) gets an ``error`` row instead of
    stopping the benchmark.
    """
    if profile is None:
        profile = FIXED_CAMERA_PROFILE if calib is not None else "iiwa_2f85_sim"
    for det in detectors:
        if det not in ("oracle", "model"):
            raise InputError(f"Unknown detector '{det}' (model, oracle).")
    for scene in scenes:
        if scene not in SCENES:
            raise InputError(f"Unknown scene '{scene}' (single, cluttered).")
    rows = []
    for det in detectors:
        for scene in scenes:
            try:
                res = run_trials(None, scene=scene, seed=seed, trials=trials, detector=det, model=model,
                                 gripper=gripper, profile=profile, calib=calib, samples=samples,
                                 on_trial=on_trial, assets=assets)
            except (ModelFileError, NotAvailableError) as err:
                rows.append({"detector": det, "scene": scene, "error": str(err)})
                continue
            summary = summarize(res)
            rows.append({"detector": det, "scene": scene, **{k: v for k, v in summary.items() if k != "summary"}})
    return {"trials": trials, "seed": seed, "profile": profile, "gripper": gripper, "assets": assets,
            "T_base_camera_source": "calibration file" if calib else "sim ground truth", "rows": rows}
