"""The synthetic language-grasp data engine: pybullet tabletop scenes -> a native lgdkit dataset.

Each scene index ``i`` is generated from its own rng, ``np.random.default_rng([seed, i])``, in a freshly
reset pybullet client, so a dataset depends only on the seed (and settings), not on the worker count or on
resumption. Workers (a multiprocessing pool, one ``BulletClient`` each) build, settle and render scenes and
label grasps; the main process writes them in scene order through ``NativeWriter`` (atomic per scene), so a
killed run resumes where it stopped.

Per scene: 1-8 objects (library in ``lgdkit.scene``), an RGB-D camera, several prompts on different
objects/parts. Object-level prompts target the category's grasp part; the target's ``part`` field is always
the labelled part, and ``level`` says whether the prompt named it ("part") or only the object ("object").
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from lgdkit.backends.config import GripperConfig
from lgdkit.errors import InputError

log = logging.getLogger(__name__)

GENERATOR_VERSION = "lgdkit-synthetic-1"
SPLIT_CHOICES = ("all", "base", "new")
DISTRACTOR_CHOICES = ("split", "all")
MIN_SIZE_PX, MAX_SIZE_PX = 32, 2048
"""Image sides ``generate_dataset`` renders (pybullet's renderer allocates W x H buffers several times over)."""
MAX_OBJECTS = 12
"""The most objects ``generate_dataset`` puts in a scene (``SynthConfig.n_objects``); a scene may hold fewer
(an object that cannot be placed without overlap, or falls off the table while settling, is left out)."""


@dataclass
class SynthConfig:
    """Generation settings (all stored in info.json).

    size: image side in pixels; style: "randomized" or "plain"; split: which categories prompts may target;
    distractors: which categories the other objects of a scene come from: "split" (a base-split scene holds
    base categories only) or "all" (any category, as in Grasp-Anything++, whose training images hold
    unseen-category objects that no training prompt names; only matters for split "base");
    n_objects: inclusive range of objects per scene; prompts_per_scene: at most this many prompts;
    part_prompt_prob: chance of a part-level prompt for multi-part categories; heldout_prob: chance that a
    prompt uses a held-out template (for language-generalisation evaluation; trainers skip those);
    min_grasps: prompts with fewer positive labels are dropped; min_part_px: smallest visible target part;
    jaw_m, margin_m, max_open_m: the gripper, converted to pixels at the target's depth;
    category_split: {"base": [...], "new": [...]} (default: the library's fixed 70/30 split, with the asset
    library's categories in their own split); assets: root of a mesh asset library
    (``lgdkit.scene.assets``, "" = procedural objects only); asset_prob: the chance that an object of a
    category both libraries have is a mesh asset (asset-only categories always are); max_tilt_deg: the
    camera's largest tilt from straight down (oblique views show bottles and cans as people see them);
    camera_dist_m: the range of the camera's distance to the table centre (closer: larger objects in the frame);
    renderer: "tiny" (pybullet's TinyRenderer), "egl" (pybullet's OpenGL renderer via its EGL plugin) or
    "mitsuba" (Mitsuba 3's path tracer for RGB, ``lgdkit.scene.pathtracer``; depth and segmentation stay
    TinyRenderer's, pixel-aligned); the renderer draws nothing from the scene's rng, so the scenes, labels
    and prompts are the same for all three.
    """

    size: int = 224
    style: str = "randomized"
    split: str = "all"
    distractors: str = "split"
    n_objects: tuple = (1, 8)
    prompts_per_scene: int = 4
    part_prompt_prob: float = 0.5
    heldout_prob: float = 0.1
    min_grasps: int = 2
    min_part_px: int = 25
    jaw_m: float = 0.02
    margin_m: float = 0.008
    max_open_m: float = GripperConfig.stroke_m  # the default gripper profile's stroke
    category_split: dict = field(default_factory=dict)
    assets: str = ""
    asset_prob: float = 0.5
    max_tilt_deg: float = 25.0
    camera_dist_m: tuple = (0.38, 0.58)
    renderer: str = "tiny"


def _make_client():
    from lgdkit.bullet import new_client

    return new_client()


def _label_config(cfg: SynthConfig, px_per_m: float):
    from lgdkit.scene.grasps import LabelConfig

    return LabelConfig(jaw_px=max(cfg.jaw_m * px_per_m, 3.0), margin_px=max(cfg.margin_m * px_per_m, 1.5),
                       max_open_px=cfg.max_open_m * px_per_m)


def make_scene(client, seed: int, index: int, cfg: SynthConfig, keep: bool = False) -> dict:
    """Generate scene ``index`` of a dataset with ``seed``: returns the writer's inputs.

    ``{"scene": dict, "rgb": uint8 [H, W, 3], "depth": float32 [H, W], "seg": uint16 [H, W],
    "samples": [dict]}``; deterministic for (seed, index, cfg). With ``keep`` the scene stays built in
    ``client`` and the result also holds ``built``, ``camera`` and the noise-free ``depth_clean``. The "egl"
    renderer builds the scene in a client of its own (``camera.egl_client``), closed before returning (so
    ``keep`` needs another renderer).
    """
    if cfg.renderer != "egl":
        return _make_scene(client, seed, index, cfg, keep)
    if keep:
        raise ValueError("keep=True needs a renderer that draws in the caller's client (tiny or mitsuba)")
    from lgdkit.bullet import quiet_fds
    from lgdkit.scene.camera import egl_client

    own = egl_client()
    try:
        return _make_scene(own, seed, index, cfg, keep)
    finally:
        with quiet_fds():  # the EGL plugin says goodbye on stdout
            own.disconnect()


def _make_scene(client, seed: int, index: int, cfg: SynthConfig, keep: bool) -> dict:
    from lgdkit.data.native import decode_seg
    from lgdkit.scene import build_scene, make_prompt, render, sample_camera, sample_scene_spec, settle
    from lgdkit.scene.assets import grasp_part_index, load_assets, object_parts, scene_categories
    from lgdkit.scene.camera import apply_looks
    from lgdkit.scene.grasps import label_grasps

    rng = np.random.default_rng([seed, index])
    assets = load_assets(cfg.assets) if cfg.assets else None
    library = scene_categories(assets)
    split_of = {c: s for s, cats in cfg.category_split.items() for c in cats}
    targets = [c for c in library if cfg.split == "all" or split_of.get(c) == cfg.split]
    restricted = cfg.split == "base" and cfg.distractors == "split"
    pool = targets if restricted else list(library)
    client.resetSimulation()
    spec = sample_scene_spec(rng, tuple(cfg.n_objects), cfg.style, categories=pool,
                             require_one_of=targets if cfg.split != "all" and not restricted else None,
                             assets=assets, asset_prob=cfg.asset_prob)
    built = build_scene(client, spec)
    settle(client, built)
    camera = sample_camera(rng, cfg.size, cfg.style, table_top_z=spec.table.top_z, max_tilt_deg=cfg.max_tilt_deg,
                           dist_m=tuple(cfg.camera_dist_m))
    rgb, depth, seg = render(client, camera, built)

    obj_of_px, part_of_px = decode_seg(seg)
    free = seg == 0
    candidates = []  # (object, part index, level)
    for o in spec.objects:
        if o.category not in targets:
            continue
        parts = object_parts(o, library)
        if len(parts) > 1 and rng.random() < cfg.part_prompt_prob:
            candidates.append((o, int(rng.integers(len(parts))), "part"))
        else:
            candidates.append((o, grasp_part_index(o, library), "object"))
    order = rng.permutation(len(candidates))
    samples = []
    for k in order:
        if len(samples) >= cfg.prompts_per_scene:
            break
        o, part_idx, level = candidates[k]
        parts = object_parts(o, library)
        obj_mask = obj_of_px == o.id
        part_mask = obj_mask & (part_of_px == part_idx)
        if part_mask.sum() < cfg.min_part_px:
            continue
        heldout = rng.random() < cfg.heldout_prob
        prompt = make_prompt(rng, spec, o.id, parts[part_idx] if level == "part" else None,
                             "heldout" if heldout else "train")
        if prompt is None:
            continue
        z = float(np.median(depth[part_mask]))
        labels = label_grasps(part_mask, obj_mask, free, rng, _label_config(cfg, camera.pixels_per_metre(z)))
        if len(labels.grasps) < cfg.min_grasps:
            continue
        text, template = prompt
        samples.append({
            "id": f"{index:07d}_{len(samples):02d}",
            "prompt": text,
            "target": {"object_id": o.id, "category": o.category, "color": o.color, "part": parts[part_idx]},
            "split": split_of.get(o.category, "base"),
            "grasps": labels.grasps,
            "template": template,
            "level": level,
            "scores": np.round(labels.score, 4),
        })
    # The labels need only the segmentation and depth, so the path tracer runs after them, and only for a
    # scene that holds a sample: nothing reads the picture of one that does not (it keeps TinyRenderer's).
    path_traced = cfg.renderer == "mitsuba" and bool(samples)
    if path_traced:
        from lgdkit.scene.pathtracer import render_rgb

        rgb = render_rgb(client, camera, built, seed=spec.looks.seed)
    rgb, depth_noisy = apply_looks(rgb, depth, spec.looks)
    objects = [{
        "id": o.id, "category": o.category, "color": o.color, "size_word": o.size_word,
        "parts": list(object_parts(o, library)), "pose": built.object_pose(client, o.id),
        "accent_color": o.accent_color, "scale": round(o.scale, 4), **({"asset": o.asset} if o.asset else {}),
    } for o in spec.objects]
    scene = {
        "scene_id": f"{index:07d}",
        "camera": {"K": camera.K, "T_world_camera": camera.T_world_camera, "width": camera.width,
                   "height": camera.height},
        "objects": objects,
        "spec": spec.to_dict(),
        **({"rgb_renderer": "tiny"} if cfg.renderer == "mitsuba" and not path_traced else {}),
    }
    out = {"scene": scene, "rgb": rgb, "depth": depth_noisy, "seg": seg, "samples": samples}
    if keep:
        out.update(built=built, camera=camera, depth_clean=depth)
    return out


def measure_lift_rate(scenes: int, seed: int = 0, grasps_per_sample: int = 3, config: SynthConfig | None = None,
                      gripper=None) -> dict:
    """Execute the best ``grasps_per_sample`` labels of every sample of ``scenes`` generated scenes with a
    free-floating two-finger gripper (``lgdkit.scene.gripper.lift_test``); the scene is restored between
    trials. Returns {"trials", "lifted", "lift_rate", "per_level": {...}, "per_category": {...}}.
    """
    from lgdkit.scene import default_split
    from lgdkit.scene.gripper import lift_test

    cfg = config or SynthConfig()
    # The renderer changes no label; TinyRenderer keeps every scene in this one client.
    cfg = SynthConfig(**{**asdict(cfg), "renderer": "tiny",
                         "category_split": cfg.category_split or default_split()})
    client = _make_client()
    trials = lifted = 0
    per_level: dict[str, list[int]] = {}
    per_cat: dict[str, list[int]] = {}
    try:
        for i in range(scenes):
            res = make_scene(client, seed, i, cfg, keep=True)
            state = client.saveState()
            for s in res["samples"]:
                for g in s["grasps"][:grasps_per_sample]:
                    ok = lift_test(client, res["built"], res["camera"], res["depth_clean"], g,
                                   s["target"]["object_id"], gripper)
                    client.restoreState(state)
                    trials += 1
                    lifted += ok
                    for d, key in ((per_level, s["level"]), (per_cat, s["target"]["category"])):
                        d.setdefault(key, [0, 0])
                        d[key][0] += ok
                        d[key][1] += 1
            client.removeState(state)
    finally:
        client.disconnect()

    def rates(d):
        return {k: round(a / n, 3) for k, (a, n) in sorted(d.items())}

    return {"trials": trials, "lifted": lifted, "lift_rate": round(lifted / max(trials, 1), 3),
            "per_level": rates(per_level), "per_category": rates(per_cat)}


# One pybullet client per worker process (created by the pool initializer, never in the parent).
_WORKER_CLIENT = None


def _init_worker() -> None:
    global _WORKER_CLIENT
    _WORKER_CLIENT = _make_client()


def _work(args):
    seed, index, cfg = args
    return index, make_scene(_WORKER_CLIENT, seed, index, cfg)


def _info(seed: int, cfg: SynthConfig) -> dict:
    from lgdkit.scene import HELDOUT_TEMPLATES, TEMPLATES

    c = asdict(cfg)
    split = c.pop("category_split")
    extra = {}
    if cfg.assets:
        import hashlib

        from lgdkit.scene.assets import INDEX_FILE

        # The library's index pins its content: resuming with another library's meshes is refused.
        index = (Path(cfg.assets) / INDEX_FILE).read_bytes()
        extra["assets_sha256"] = hashlib.sha256(index).hexdigest()
    if cfg.renderer == "mitsuba":
        from lgdkit.scene.pathtracer import version

        extra["renderer_version"] = version()  # another Mitsuba draws other pixels: a resume with it is refused
    return {**extra,
        "generator_version": GENERATOR_VERSION, "format": "native", "seed": int(seed), "image_size": cfg.size,
        "style": cfg.style, "split": cfg.split, "category_split": split,
        "heldout_templates": sorted(HELDOUT_TEMPLATES), "templates": {**TEMPLATES, **HELDOUT_TEMPLATES},
        "config": c,
    }


def _fill_new_settings(info: dict) -> dict:
    """A dataset written before a ``SynthConfig`` setting existed was made with that setting's default: add
    it to the dataset's info (``NativeWriter``'s ``upgrade_info``), so that resuming compares like with like
    (another value is then refused instead of mixing two datasets)."""
    conf = info.get("config") if isinstance(info, dict) else None
    if not isinstance(conf, dict) or info.get("generator_version") != GENERATOR_VERSION:
        return info
    missing = {k: v for k, v in asdict(SynthConfig()).items() if k != "category_split" and k not in conf}
    return {**info, "config": {**conf, **missing}} if missing else info


def generate_dataset(out_dir, scenes: int, seed: int = 0, size: int = 224, workers: int = 1,
                     split: str = "all", style: str = "randomized", progress: bool = True,
                     config: SynthConfig | None = None, distractors: str | None = None,
                     assets: str | None = None, asset_prob: float | None = None,
                     max_tilt_deg: float | None = None, camera_dist_m: tuple | None = None,
                     shard: tuple | str | None = None, engine: str = "local", renderer: str | None = None,
                     n_objects: tuple | None = None) -> dict:
    """Generate (or continue) a synthetic dataset of ``scenes`` scenes in ``out_dir``.

    Deterministic for ``seed`` and the settings, independent of ``workers``; re-running with the same
    settings skips committed scenes (and a larger ``scenes`` extends the dataset). ``config`` overrides
    the defaults of ``SynthConfig`` (its size/style/split, and distractors, assets and asset_prob if given,
    are replaced by the arguments). ``shard`` (K, N) or "K/N": only the scene indices ``i`` with
    ``i % N == K`` (``lgdkit.shard``); the N shards' folders merge (``lgdkit.data.shards``) into the unsharded
    dataset, scene ids stay global. ``engine``: "local" (``workers`` processes here) or "ray" (Ray tasks on
    the cluster at RAY_ADDRESS, or a local Ray of ``workers`` CPUs; ``lgdkit.data.engines``). ``renderer``:
    one of ``lgdkit.scene.camera.RENDERERS`` (``SynthConfig.renderer``). ``n_objects``: (min, max) objects per
    scene (``SynthConfig.n_objects``, at most ``MAX_OBJECTS``). Returns a summary:
    scenes/samples written now and in total, grasps per sample, elapsed seconds, scenes per second.
    """
    from lgdkit.data.native import NativeWriter
    from lgdkit.logutil import progress as progress_bar
    from lgdkit.scene import STYLES
    from lgdkit.scene.assets import category_split, load_assets, scene_categories

    if split not in SPLIT_CHOICES:
        raise InputError(f"Unknown split {split!r}; use one of {', '.join(SPLIT_CHOICES)}.")
    if style not in STYLES:
        raise InputError(f"Unknown style {style!r}; use one of {', '.join(STYLES)}.")
    if scenes < 0 or workers < 1 or not MIN_SIZE_PX <= size <= MAX_SIZE_PX:
        raise InputError(f"Need scenes >= 0, workers >= 1 and an image size of {MIN_SIZE_PX} to {MAX_SIZE_PX} "
                         f"pixels (got scenes {scenes}, workers {workers}, size {size}).")
    if Path(out_dir).exists() and not Path(out_dir).is_dir():
        raise InputError(f"{out_dir} is a file; give a folder for the dataset.")
    cfg = config or SynthConfig()
    cfg = SynthConfig(**{**asdict(cfg), "size": int(size), "style": style, "split": split,
                         **({"distractors": distractors} if distractors is not None else {}),
                         **({"assets": assets} if assets is not None else {}),
                         **({"asset_prob": asset_prob} if asset_prob is not None else {}),
                         **({"max_tilt_deg": max_tilt_deg} if max_tilt_deg is not None else {}),
                         **({"camera_dist_m": tuple(camera_dist_m)} if camera_dist_m is not None else {}),
                         **({"renderer": renderer} if renderer is not None else {}),
                         **({"n_objects": tuple(n_objects)} if n_objects is not None else {})})
    if cfg.distractors not in DISTRACTOR_CHOICES:
        raise InputError(f"Unknown distractors {cfg.distractors!r}; use one of {', '.join(DISTRACTOR_CHOICES)}.")
    if not 0.0 <= cfg.asset_prob <= 1.0:
        raise InputError(f"asset_prob must be between 0 and 1, got {cfg.asset_prob}.")
    if not 0.0 <= cfg.max_tilt_deg <= 60.0:
        raise InputError(f"max_tilt_deg must be between 0 and 60 degrees, got {cfg.max_tilt_deg}.")
    n_obj = tuple(cfg.n_objects)
    if len(n_obj) != 2 or not all(isinstance(v, int) for v in n_obj) or not 1 <= n_obj[0] <= n_obj[1] <= MAX_OBJECTS:
        raise InputError(f"n_objects must be (min, max) whole numbers with 1 <= min <= max <= {MAX_OBJECTS}, got "
                         f"{list(cfg.n_objects)}.")
    dist = tuple(cfg.camera_dist_m)
    if len(dist) != 2 or not 0.15 <= dist[0] <= dist[1] <= 1.5:
        raise InputError(f"camera_dist_m must be (near, far) with 0.15 <= near <= far <= 1.5 m, got "
                         f"{list(cfg.camera_dist_m)}.")
    from lgdkit.scene.camera import RENDERERS

    if cfg.renderer not in RENDERERS:
        raise InputError(f"Unknown renderer {cfg.renderer!r}; use one of {', '.join(RENDERERS)}.")
    if cfg.renderer == "egl":  # say it before anything is written, not at the first scene
        from lgdkit.bullet import quiet_fds
        from lgdkit.scene.camera import egl_client

        probe = egl_client()
        with quiet_fds():
            probe.disconnect()
    assets = None
    if cfg.assets:
        cfg.assets = str(Path(cfg.assets).expanduser().absolute())
        assets = load_assets(cfg.assets)
    if not cfg.category_split:
        cfg.category_split = category_split(assets)
    unknown = sorted({c for cats in cfg.category_split.values() for c in cats} - set(scene_categories(assets)))
    if unknown or set(cfg.category_split) != {"base", "new"}:
        raise InputError(f"category_split must map 'base' and 'new' to known categories (unknown: {unknown}).")
    if split != "all" and not cfg.category_split[split]:
        raise InputError(f"The '{split}' category split is empty: no object could be a target.")
    from lgdkit.data.engines import ENGINES
    from lgdkit.data.shards import check_shard_resume
    from lgdkit.shard import parse_shard, scene_in_shard

    if engine not in ENGINES:
        raise InputError(f"Unknown engine {engine!r}; use one of {', '.join(ENGINES)}.")
    shard = parse_shard(shard) if shard is not None else None
    info = {**_info(seed, cfg), "workers": workers, "scenes_requested": scenes,
            **({"shard": {"index": shard[0], "count": shard[1]}} if shard else {})}
    check_shard_resume(out_dir, shard)
    t0 = time.perf_counter()
    n_new_scenes = n_new_samples = n_new_grasps = 0
    with NativeWriter(out_dir, info, resume=True, upgrade_info=_fill_new_settings) as writer:
        done = writer.done_scene_ids()
        todo = [i for i in range(scenes) if f"{i:07d}" not in done and scene_in_shard(i, shard)]
        bar = progress_bar(total=len(todo), desc="scenes", **({} if progress else {"disable": True}))

        def write(res):
            nonlocal n_new_scenes, n_new_samples, n_new_grasps
            writer.write_scene(res["scene"], res["rgb"], res["depth"], res["seg"], res["samples"])
            n_new_scenes += 1
            n_new_samples += len(res["samples"])
            n_new_grasps += sum(len(s["grasps"]) for s in res["samples"])
            bar.update(1)

        if engine == "ray":
            from lgdkit.data.engines import ray_scenes

            for res in ray_scenes(seed, todo, cfg, workers):
                write(res)
        elif workers == 1 or len(todo) <= 1:
            client = _make_client()
            try:
                for i in todo:
                    write(make_scene(client, seed, i, cfg))
            finally:
                client.disconnect()
        else:
            method = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
            with mp.get_context(method).Pool(workers, initializer=_init_worker) as pool:
                for _, res in pool.imap(_work, [(seed, i, cfg) for i in todo], chunksize=1):
                    write(res)
        bar.close()
        counts = writer.counts
    elapsed = time.perf_counter() - t0
    summary = {
        "out_dir": str(Path(out_dir).absolute()), "scenes_written": n_new_scenes, "samples_written": n_new_samples,
        "scenes_total": counts["scenes"], "samples_total": counts["samples"],
        "samples_per_split": counts["samples_per_split"],
        "grasps_per_sample": round(n_new_grasps / max(n_new_samples, 1), 2),
        "elapsed_s": round(elapsed, 2), "scenes_per_s": round(n_new_scenes / elapsed, 2) if elapsed > 0 else None,
        "workers": workers, "engine": engine, "renderer": cfg.renderer,
        **({"shard": f"{shard[0]}/{shard[1]}"} if shard else {}),
    }
    log.info("generated %d scenes (%d samples) in %.1f s", n_new_scenes, n_new_samples, elapsed)
    return summary
