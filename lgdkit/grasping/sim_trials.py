"""Grasp trials: sim scenes judged by the simulator's ground truth, trials on any backend, ``bench sim``.

One sim trial (``run_trial``, on a ``SimRobot``):

1. A scene of the data generator's library (``lgdkit.scene``; ``single``: one object, ``cluttered``: 5-8
   objects with same-category distractors) and its camera; the robot starts at home, out of view.
2. The prompt: the user's (the scene is sampled to contain the object it names, unambiguously) or, without
   one, drawn from the scene as the data generator does (an object-level instruction for a random object).
3. ``lgdkit.grasping.loop.pick``: observe, detect, plan, execute, close, lift, hold (``T_base_camera`` from
   a calibration file with ``calib=``, else the simulator's; ``TrialResult.T_base_camera_source`` says
   which). A detector's ``prepare(observation, truth)`` gets the trial's target (the oracle reads it).
4. Verdict from ground truth: success when the prompt's object is >= 10 cm above its start and still there
   after the 2 s hold; if another object is lifted instead the failure is ``wrong_object``. Other failures:
   ``no_grasp`` (nothing detected), ``unreachable``, ``safety``, ``gripper``, ``execution``, ``missed``
   (nothing lifted), ``dropped``.

On a backend without ground truth (``Robot.ground_truth`` False: ``fake``, real robots) a trial is one
``pick`` of the user's prompt in whatever the camera sees; the gripper can say ``missed`` (it closed on
nothing) or ``dropped``; when it holds something, ``success`` is None and ``reason`` says why.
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

from lgdkit.errors import InputError, ModelFileError, NotAvailableError
from lgdkit.grasping.detectors import OracleDetector, Truth, make_detector
from lgdkit.grasping.loop import pick

log = logging.getLogger(__name__)

SCENES = {"single": (1, 1), "cluttered": (5, 8)}
LIFT_SUCCESS_M = 0.10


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



@dataclass
class TrialResult:
    trial: int
    seed: int
    scene: str
    prompt: str
    target: str
    success: bool | None
    """None: the backend cannot judge it (no ground truth); ``reason`` says what the gripper reported."""
    lifted: str | None
    """The object that ended lifted (``color category``), None if none."""
    failure: str | None
    grasp: list | None = None
    """The executed image rectangle (x, y, w, h, theta, score)."""
    T_base_camera_source: str = "sim ground truth"
    timings: dict = field(default_factory=dict)
    """Seconds: setup (scene + first observation), detect, plan, execute, total (wall); sim (simulated)."""
    reason: str | None = None
    """Why the verdict is what it is, where the simulator's ground truth did not give it, or the grasp loop's
    sentence for its failure (``unreachable``, ``execution``, ...: ``PickResult.error``)."""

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
    judged = [r.success for r in results if r.success is not None]
    out = {"summary": True, "trials": n,
           "success_rate": round(sum(judged) / len(judged), 4) if judged else None,
           "wrong_object_rate": round(fails.get("wrong_object", 0) / n, 4), "failures": fails,
           "mean_trial_s": round(float(np.mean([r.timings.get("total", 0.0) for r in results])), 3)}
    if len(judged) < n:
        out["unjudged"] = n - len(judged)  # success None: the backend could not tell (success_rate is over the rest)
    # every trial that did not succeed, so a benchmark's failures can be looked at
    out["failed_trials"] = [{"trial": r.trial, "prompt": r.prompt, "target": r.target, "failure": r.failure,
                             "lifted": r.lifted, "reason": r.reason} for r in results if r.success is not True]
    return out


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


def _lifted_objects(robot, start_z: dict) -> list[int]:
    return [i for i in robot.object_ids() if robot.object_position(i)[2] - start_z[i] >= LIFT_SUCCESS_M]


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
    from lgdkit.data.native import decode_seg

    obj = decode_seg(obs.extras["seg"])[0] == object_id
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
    prof = robot.profile
    labeller = OracleDetector(stroke_m=prof.gripper.stroke_m, fallback=False)

    def graspable(obs, object_id, part):
        labeller.prepare(obs, Truth(object_id, part))
        return len(labeller.detect(obs.rgb, "")) > 0

    for _ in range(20):
        spec, text, target, part_index = sample_trial_scene(rng, scene, prompt, assets=assets)
        robot.load_scene(spec, _camera_for(prof, rng, spec))
        if target not in robot.object_ids():
            continue
        obs = robot.camera.observe()
        if in_full_view(obs, target) and (prompt is not None or graspable(obs, target, part_index)):
            return spec, text, target, part_index, obs
        if prompt is not None:
            continue  # the user's object is cut by the image border: another scene
        for other in robot.object_ids():
            part = grasp_part_index(spec.object(other), categories)
            made = make_prompt(rng, spec, other, None) if other != target else None
            if made is not None and in_full_view(obs, other) and graspable(obs, other, part):
                return spec, made[0], other, part, obs
    raise InputError("Could not set up a scene with a graspable target for this seed.")



class _BoundTruth:
    """A detector with the trial's ground truth bound: ``prepare(observation)`` passes it on."""

    def __init__(self, detector, truth: Truth):
        self.detector, self.truth = detector, truth

    def prepare(self, obs) -> None:
        if hasattr(self.detector, "prepare"):
            self.detector.prepare(obs, self.truth)

    def detect(self, rgb, prompt, depth=None):
        return self.detector.detect(rgb, prompt, depth=depth)


def run_trial(robot, detector, trial: int, seed: int, scene: str = "single", prompt: str | None = None,
              calib=None, recorder=None, frames: int = 1, assets=None) -> TrialResult:
    """One trial on a connected ``SimRobot`` (``create_robot("sim")``); see the module docstring.

    ``frames`` > 1: detect on that many frames and fuse them with ``lgdkit.tracking.GraspTracker``."""
    t_start = time.perf_counter()
    rng = np.random.default_rng([seed, trial])
    t = time.perf_counter()
    spec, text, target, part_index, obs = _setup_scene(robot, rng, scene, prompt, assets)
    setup_s = time.perf_counter() - t  # scene build, settle and the first observation
    start_z: dict = {}
    lifted_before: list = []
    lifted: list = []

    def on_stage(stage: str, res) -> None:
        nonlocal lifted_before, lifted
        if stage == "detected" and recorder is not None:
            from lgdkit.draw import draw_caption, draw_grasps

            g = res.grasps
            recorder.set_panel(draw_caption(draw_grasps(res.observation.rgb, g[:1]) if len(g) else res.observation.rgb,
                                            text))
            recorder.frame()
        elif stage == "executing":
            start_z.update({i: robot.object_position(i)[2] for i in robot.object_ids()})
        elif stage == "lifted":
            lifted_before = _lifted_objects(robot, start_z)
        elif stage == "held":
            lifted = _lifted_objects(robot, start_z)

    table_z = robot.table_z_base_m()
    picked = pick(robot, _BoundTruth(detector, Truth(target, part_index, table_z)), text, calib, frames=frames,
                  table_z_m=table_z, observation=obs, on_stage=on_stage)
    result = TrialResult(trial, seed, scene, text, _label(spec, target), False, None, picked.failure,
                         T_base_camera_source=picked.T_base_camera_source,
                         timings={"setup": setup_s, **picked.timings}, reason=picked.error)
    if picked.pose is not None:
        result.grasp = [round(float(v), 3) for v in picked.pose.rect]
    if picked.failure is None:
        result.lifted = ", ".join(_label(spec, i) for i in lifted) or None
        if target in lifted:
            result.success = True
        elif lifted:
            result.failure = "wrong_object"
        else:
            result.failure = "dropped" if target in lifted_before else "missed"
    result.timings["total"] = time.perf_counter() - t_start
    result.timings["sim"] = robot.time_s
    return result


def run_pick_trial(robot, detector, trial: int, seed: int, prompt: str, calib=None, frames: int = 1) -> TrialResult:
    """One trial on a backend without ground truth: ``pick`` the prompt's object in what the camera sees; the
    verdict is the gripper's (``PickResult.gripper_verdict``)."""
    t_start = time.perf_counter()
    picked = pick(robot, detector, prompt, calib, frames=frames)
    success, reason = picked.gripper_verdict()
    failure = picked.failure
    if failure is None and not robot.senses_grasp:
        success, reason = None, ("the grasp was planned and executed on recorded frames; the gripper is a "
                                 "stand-in, so nothing tells what it would have held")
    elif failure is None and success is False:
        failure = "missed" if not picked.closed.holding else "dropped"
    result = TrialResult(trial, seed, None, prompt, None, success, None, failure,
                         T_base_camera_source=picked.T_base_camera_source, timings=dict(picked.timings),
                         reason=reason)
    if picked.pose is not None:
        result.grasp = [round(float(v), 3) for v in picked.pose.rect]
    result.timings["total"] = time.perf_counter() - t_start
    return result


def run_trials(prompt: str | None = None, backend: str = "sim", scene: str = "single", seed: int = 0,
               trials: int = 1, detector: str = "model", model: str = "default", gripper: str | None = None,
               calib: str | None = None, record: str | None = None, gui: bool = False,
               profile: str = "iiwa_2f85_sim", samples: int | None = None, frames: int | None = None,
               on_trial=None, assets: str | None = None, record_frames: str | None = None,
               replay: str | None = None) -> list[TrialResult]:
    """Run ``trials`` grasp trials; ``on_trial(result)`` is called after each (the CLI prints JSON lines).

    ``backend``: any registered robot backend (``lgdkit.backends.available_robots``). With ground truth (the
    sim) each trial builds a scene and the simulator judges it; without, each trial picks the prompt's object
    in front of the camera and the gripper says what it can (``run_pick_trial``); ``scene``, ``assets`` and
    ``record`` need the sim. ``prompt`` None (sim only): each trial draws its prompt from its scene.
    ``detector``: ``model`` (an LGD model, ``model`` = ``default`` or a checkpoint directory) or ``oracle``
    (simulator ground truth). ``gripper``: the backend's own (None) or ``can``. ``calib``: a calibration file
    (``lgdkit calibrate``) whose ``T_base_camera`` and ``K`` replace the camera's. ``record``: an ``.mp4`` path
    for a video of every trial, the detected grasp drawn on the observation. ``record_frames``: a folder the
    camera's frames are written to (``lgdkit.backends.replay``), to play back with the ``replay`` backend;
    ``replay``: the recording that backend plays.
    ``frames``: frames fused by the grasp tracker per detection (default 3 for the model, 1 for the oracle).
    ``assets``: an asset library folder (``lgdkit data assets build``): its real objects join the scenes.
    """
    from lgdkit.backends import create_robot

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
    extra = {}
    if replay is not None:
        if backend != "replay":
            raise InputError("--replay goes with --backend replay.")
        extra["recording"] = replay
    robot = create_robot(backend, profile=profile, gripper=gripper, gui=gui, **extra)
    if not robot.ground_truth:
        if prompt is None:
            raise InputError(f"Backend '{backend}' has no scene to draw a prompt from; give the prompt.")
        if record or library is not None:
            raise InputError("--record and --assets need the simulated world (--backend sim).")
        if detector == "oracle":
            raise NotAvailableError(f"The oracle detector needs the simulator's ground truth; backend '{backend}' "
                                    f"has none (use --detector model).")
    calib_result = None
    if calib is not None:
        from lgdkit.calibration.result import load_calibration

        if robot.profile.camera.source != "fixed":
            raise InputError(f"--calib needs a robot profile with a fixed camera (e.g. iiwa_2f85_sim_fixed_camera); "
                             f"'{robot.profile.name}' samples a new camera for every scene.")
        calib_result = load_calibration(calib, expect_profile=robot.profile.name,
                                        expect_size=(robot.profile.camera.width_px, robot.profile.camera.height_px))
        if calib_result.mode != "eye-to-hand":
            raise InputError("The grasp loop needs an eye-to-hand calibration (camera fixed).")
    try:
        det = make_detector(detector, stroke_m=robot.profile.gripper.stroke_m, model=model, samples=samples,
                            seed=seed, profile=robot.profile)
    except ModelFileError as err:
        raise ModelFileError(f"{err} Use --detector oracle to run the loop on ground-truth grasps.") from None
    if record_frames is not None:
        from lgdkit.backends.replay import FrameRecorder

        robot.camera = FrameRecorder(robot.camera, record_frames)
    n_frames = frames if frames is not None else (3 if detector == "model" else 1)
    results = []
    with robot:
        recorder = _Recorder(record, robot.world) if record else None
        try:
            for i in range(trials):
                if robot.ground_truth:
                    res = run_trial(robot, det, i, seed, scene, prompt, calib_result, recorder, n_frames, library)
                else:
                    res = run_pick_trial(robot, det, i, seed, prompt, calib_result, n_frames)
                log.info("trial %d: %s -> %s", i, res.prompt,
                         {True: "success", None: "not judged"}.get(res.success, res.failure))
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

    Returns ``{"trials", "seed", "profile", "gripper", "assets", "assets_version" (the library's version, None
    without one), "T_base_camera_source", "rows": [{"detector",
    "scene", "trials", "success_rate", "wrong_object_rate", "mean_trial_s", "failures", "failed_trials"} |
    {"detector", "scene", "error"}]}`` (``failed_trials``: {"trial", "prompt", "target", "failure", "lifted",
    "reason"} of each trial that did not succeed); a detector that cannot run (no model yet) gets an
    ``error`` row instead of stopping the benchmark.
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
    version = None
    if assets is not None:
        from lgdkit.scene.assets import load_assets

        version = load_assets(assets).version  # the masses differ between versions (docs/formats.md)
    return {"trials": trials, "seed": seed, "profile": profile, "gripper": gripper, "assets": assets,
            "assets_version": version,
            "T_base_camera_source": "calibration file" if calib else "sim ground truth", "rows": rows}
