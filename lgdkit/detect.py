"""Inference on images, folders, videos, cameras and batches of (image, prompt) pairs.

``detect(source, prompt, ...)`` and ``detect_batch(pairs_jsonl, ...)`` check their inputs, load the model
once and return an iterator of :class:`Detection` (one per image or frame), writing overlays as they go.
``lgdkit detect`` is a thin layer over them. Grasps are ``float32 [K, 6]`` (x, y, w, h, theta, score) in the
pixels of the original image, best first (docs/architecture.md).

On a stream (video file or camera) the prompt is encoded once, a Kalman filter
(:class:`lgdkit.tracking.GraspTracker`) follows the chosen grasp from frame to frame, and the processing
rate (FPS) is logged, printed and drawn on the annotated video.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

import lgdkit
from lgdkit import imageio
from lgdkit.errors import InputError
from lgdkit.tracking import GraspTracker, TrackerConfig

log = logging.getLogger(__name__)

MAX_PROMPT_CHARS = 1000
GRASP_KEYS = ("x", "y", "w", "h", "theta", "score")
# Depth at a grasp: median of the valid readings in a (2r+1)^2 window around its centre.
DEPTH_WINDOW_RADIUS_PX = 2
# How often a stream logs its frame rate.
FPS_LOG_EVERY_S = 2.0


def validate_prompt(prompt: Any) -> str:
    """The prompt, stripped; raises InputError when it is not text, holds no visible character (empty, or
    only spaces, control or zero-width characters, which the tokenizer drops), or is over MAX_PROMPT_CHARS."""
    if not isinstance(prompt, str):
        raise InputError(f"the prompt must be text, got {type(prompt).__name__}.")
    text = prompt.strip()
    if not has_visible_text(text):
        what = "empty" if not text else "made of invisible characters only (control, zero-width or spaces)"
        raise InputError(f'the prompt is {what}: say what to grasp, e.g. "grasp the knife by its handle".')
    if len(text) > MAX_PROMPT_CHARS:
        raise InputError(f"the prompt has {len(text)} characters; the limit is {MAX_PROMPT_CHARS}.")
    return text


def has_visible_text(text: str) -> bool:
    """Whether ``text`` holds a letter, digit, punctuation mark or symbol: something the tokenizer keeps
    (it drops control, format/zero-width and private-use characters and lone accents, and splits at spaces)."""
    import unicodedata

    return any(unicodedata.category(c)[0] in "LNPS" for c in text)


def _json_float(v: float) -> float:
    # The shortest decimal that round-trips the float32 (what the C++ runner prints too).
    return float(str(np.float32(v)))


def grasps_to_json(grasps: np.ndarray, depth_m: list | None = None) -> list[dict]:
    """``[K, 6]`` grasps -> ``[{"x", "y", "w", "h", "theta", "score"(, "depth_m")}, ...]``."""
    rows = []
    for i, g in enumerate(np.asarray(grasps, dtype=np.float32).reshape(-1, 6)):
        row = {k: _json_float(v) for k, v in zip(GRASP_KEYS, g, strict=True)}
        if depth_m is not None:
            row["depth_m"] = None if depth_m[i] is None else round(float(depth_m[i]), 4)
        rows.append(row)
    return rows


@dataclass
class Detection:
    """The result for one image or frame (``to_json()`` gives the ``--json`` object)."""

    source: str
    prompt: str
    model: str
    grasps: np.ndarray = field(default_factory=lambda: np.zeros((0, 6), np.float32))
    """float32 [K, 6] (x, y, w, h, theta, score) in original pixels, best first."""
    timing_ms: dict = field(default_factory=dict)
    attention: np.ndarray | None = None
    """float32 [H, W] in [0, 1]: the prompt's attention over the image (not in the JSON)."""
    id: Any = None
    """The query's id (batch mode)."""
    frame: int | None = None
    """Frame index (streams)."""
    tracked: np.ndarray | None = None
    """float32 [6]: the Kalman-filtered grasp (streams); None while the target is lost."""
    track_status: str | None = None
    fps: float | None = None
    depth_m: list | None = None
    """Depth at each grasp's centre (m), None where the depth map has no reading (with ``depth``)."""
    out_path: str | None = None
    error: str | None = None
    """Why this query failed (batch mode keeps going); grasps are then empty."""
    conf: float | None = None
    """The minimum score asked for (``conf``): ``grasps`` holds only those at or above it."""

    def to_json(self) -> dict:
        d: dict[str, Any] = {}
        if self.id is not None:
            d["id"] = self.id
        d.update(source=self.source, prompt=self.prompt, model=self.model)
        if self.error is not None:
            d["error"] = self.error
            return d
        d["grasps"] = grasps_to_json(self.grasps, self.depth_m)
        if self.conf is not None:
            d["conf"] = self.conf
        d["timing_ms"] = {k: round(float(v), 3) for k, v in self.timing_ms.items()}
        if self.frame is not None:
            d["frame"] = self.frame
            d["tracked"] = None if self.tracked is None else grasps_to_json(self.tracked)[0]
            d["track_status"] = self.track_status
            d["fps"] = None if self.fps is None else round(self.fps, 2)
        if self.out_path is not None:
            d["out"] = self.out_path
        return d


def format_table(det: Detection) -> str:
    """A readable block for one image: header line, then one row per grasp."""
    head = f"{det.source}" if det.id is None else f"[{det.id}] {det.source}"
    if det.error is not None:
        return f"{head}: error: {det.error}"
    total = det.timing_ms.get("total")
    lines = [f'{head}  "{det.prompt}"  model={det.model}' + (f"  {total:.1f} ms" if total is not None else "")]
    if not len(det.grasps):
        lines.append("  (no grasps)" if det.conf is None else f"  (no grasp scores {det.conf:g} or more)")
        return "\n".join(lines)
    depth_col = det.depth_m is not None
    lines.append("     #        x        y        w        h    theta    score" + ("  depth_m" if depth_col else ""))
    for i, g in enumerate(det.grasps):
        row = f"  {i + 1:4d} {g[0]:8.1f} {g[1]:8.1f} {g[2]:8.1f} {g[3]:8.1f} {g[4]:8.3f} {g[5]:8.3f}"
        if depth_col:
            d = det.depth_m[i]
            row += "        -" if d is None else f" {d:8.3f}"
        lines.append(row)
    return "\n".join(lines)


def format_frame_line(det: Detection) -> str:
    """One line per stream frame: the tracked grasp, the raw count, the frame rate."""
    fps = "" if det.fps is None else f"  {det.fps:5.1f} FPS"
    if det.tracked is None:
        return f"frame {det.frame:5d}  {det.track_status:8s}  {len(det.grasps)} grasps{fps}"
    x, y, w, h, th, s = (float(v) for v in det.tracked)
    return (f"frame {det.frame:5d}  {det.track_status:8s}  x={x:7.1f} y={y:7.1f} w={w:6.1f} h={h:6.1f} "
            f"theta={th:6.3f} score={s:.3f}  {len(det.grasps)} grasps{fps}")


def depth_at(depth: np.ndarray, grasps: np.ndarray, radius_px: int = DEPTH_WINDOW_RADIUS_PX) -> list:
    """Median valid depth (m) around each grasp centre; None where there is no valid reading."""
    h, w = depth.shape
    out: list = []
    for g in np.asarray(grasps).reshape(-1, 6):
        cx, cy = int(round(float(g[0]))), int(round(float(g[1])))
        y0, x0 = max(0, cy - radius_px), max(0, cx - radius_px)
        win = depth[y0:min(h, cy + radius_px + 1), x0:min(w, cx + radius_px + 1)]
        valid = win[np.isfinite(win) & (win > 0)]
        out.append(float(np.median(valid)) if valid.size else None)
    return out


# ----------------------------------------------------------------------------------------------------------
# Model and drawing


def load(model: Any = "default", device: str = "auto", text_weights: str | None = None) -> tuple[Any, str]:
    """``(model, name)``: a name or path is loaded with :func:`lgdkit.load_model` on ``device`` (auto | cpu |
    cuda | cuda:N); a model object passes."""
    if not isinstance(model, str | os.PathLike):
        return model, str(getattr(model, "name", type(model).__name__))
    from lgdkit.device import resolve_device

    device = resolve_device(device)
    # Errors of the model file itself (missing, corrupted, wrong version) come from the loader.
    return lgdkit.load_model(str(model), device=device, text_weights=text_weights), str(model)


@dataclass(frozen=True)
class _Run:
    """What every image, frame or query of one detect run shares: the model, how to sample, what to report
    and draw."""

    net: Any
    name: str
    samples: int | None
    steps: int | None
    seed: int | None
    top_k: int | None
    conf: float | None
    out_path: Path | None
    attention: bool

    def predict(self, image, prompt: str, top_k: int | None, encoding=None):
        """(prediction, timing_ms): the model's own timings, plus ``prompt_encode`` when the prompt was new to
        the model's ``prompt_cache`` (a model without one encodes it in every call, and reports it every time).
        ``encoding``: the prompt's, already encoded (a stream encodes it once)."""
        cache = getattr(self.net, "prompt_cache", None)
        new = encoding is None and (cache is None or prompt not in cache)
        t0 = time.perf_counter()
        if encoding is None:
            encoding = self.net.encode_prompt(prompt)
        encode_ms = (time.perf_counter() - t0) * 1e3
        pred = self.net.predict(image, prompt, samples=self.samples, steps=self.steps, seed=self.seed, top_k=top_k,
                                prompt_cache=encoding)
        timing = dict(getattr(pred, "timing_ms", {}) or {})
        if new:
            timing["prompt_encode"] = encode_ms
        return pred, timing

    def grasps(self, pred, top_k: int | None) -> np.ndarray:
        """The prediction's grasps [N, 6], the first ``top_k``, those scoring at least ``conf``."""
        return _confident(np.asarray(pred.grasps, dtype=np.float32).reshape(-1, 6)[:top_k], self.conf)


def _attention_for(pred, hw: tuple[int, int]) -> np.ndarray | None:
    att = getattr(pred, "attention", None)
    if att is None:
        return None
    att = np.asarray(att, dtype=np.float32)
    if att.shape != hw:  # a model may give it at its own resolution
        import cv2

        att = cv2.resize(att, (hw[1], hw[0]), interpolation=cv2.INTER_LINEAR)
    return att


def render_overlay(image: np.ndarray, det: Detection, attention: bool = False, max_grasps: int = 5) -> np.ndarray:
    """The picture ``--out`` writes: the grasps, the attention heat (``attention``), a caption below.

    On a stream the tracked grasp is drawn highlighted over the raw best few (thin, orange).
    """
    from lgdkit import draw

    img = image
    if attention and det.attention is not None:
        img = draw.overlay_heatmap(img, det.attention)
    if det.frame is not None:
        if len(det.grasps):
            img = draw.draw_grasps(img, det.grasps[:3], color=draw.OTHER_COLOR, thickness=1)
        if det.tracked is not None:
            img = draw.draw_grasps(img, det.tracked[None], color=draw.BEST_COLOR)
        best = det.tracked
    else:
        img = draw.draw_grasps(img, det.grasps, max_grasps=max_grasps)
        best = det.grasps[0] if len(det.grasps) else None
    caption = f'"{det.prompt}"' + ("" if best is None else f"  score {float(best[5]):.2f}")
    if det.frame is not None:
        caption += f"  {det.track_status}" + ("" if det.fps is None else f"  {det.fps:.1f} FPS")
    return draw.draw_caption(img, caption)


def _fit_height(img: np.ndarray, height: int) -> np.ndarray:
    """Crop or pad (dark, at the bottom) so every frame of an annotated video has the first one's height."""
    if img.shape[0] >= height:
        return img[:height]
    pad = np.full((height - img.shape[0],) + img.shape[1:], 24, np.uint8)
    return np.concatenate([img, pad], axis=0)


# ----------------------------------------------------------------------------------------------------------
# Images, folders, streams


def _check_counts(**counts) -> None:
    for flag, value in counts.items():
        if value is not None and int(value) < 1:
            raise InputError(f"--{flag.replace('_', '-')} must be at least 1, got {value}.")


def _check_conf(conf) -> float | None:
    if conf is None:
        return None
    try:
        value = float(conf)
    except (TypeError, ValueError):
        value = math.nan
    if not 0.0 <= value <= 1.0:
        raise InputError(f"--conf is a minimum score between 0 and 1, got {conf}.")
    return value


def _confident(grasps: np.ndarray, conf: float | None) -> np.ndarray:
    """The grasps scoring at least ``conf`` (all of them when None); none is a normal answer."""
    return grasps if conf is None else grasps[grasps[:, 5] >= conf]


def _check_out(out, kind: str) -> Path | None:
    if out is None:
        return None
    p = Path(out)
    if kind == "image" and p.suffix.lower() not in imageio.IMAGE_EXTENSIONS:
        raise InputError(f"--out {p}: for an image SOURCE give a picture path (.png, .jpg, ...).")
    if kind in ("folder", "batch") and p.suffix.lower() in imageio.IMAGE_EXTENSIONS + imageio.VIDEO_EXTENSIONS:
        raise InputError(f"--out {p}: for a {kind} give a folder; one overlay per image is written into it.")
    if kind in ("video", "camera") and p.suffix.lower() not in imageio.VIDEO_CODECS:
        raise InputError(f"--out {p}: for a {kind} give a video path ending in .mp4 (mp4v) or .avi (MJPG).")
    return p


def detect(source: str | os.PathLike | None = None, prompt: str = "", *, model: Any = "default",
           camera: int | None = None, top_k: int | None = None, samples: int | None = None,
           steps: int | None = None, seed: int | None = 0, depth: str | os.PathLike | None = None,
           out: str | os.PathLike | None = None, attention: bool = False, device: str = "cpu",
           text_weights: str | None = None, max_frames: int | None = None,
           tracker_config: TrackerConfig | None = None, conf: float | None = None) -> Iterator[Detection]:
    """Grasps for ``prompt`` on an image file, a folder of images, a video file or camera ``camera``.

    ``model`` is "default", a checkpoint path, or an already loaded model. ``samples``/``steps`` default to
    the model's config. ``out``: a picture (image), a folder (folder) or a .mp4/.avi (stream). ``depth``: a
    depth map for a single image; each grasp then carries the depth at its centre. ``conf``: report only grasps
    scoring at least this (0-1; the default model's score is its learned P(success)); an image where none does
    gets an empty list, a normal outcome. Inputs, the output path
    and the model are checked and loaded before this returns; the iterator yields one Detection per image
    or frame (``max_frames`` stops a stream early).
    """
    prompt = validate_prompt(prompt)
    _check_counts(top_k=top_k, samples=samples, steps=steps, max_frames=max_frames)
    conf = _check_conf(conf)
    t_open = time.perf_counter()
    src = imageio.Source(source, camera)
    open_ms = (time.perf_counter() - t_open) * 1e3  # a single image is decoded here, to fail early
    try:
        out_path = _check_out(out, src.kind)
        if attention and out_path is None:
            raise InputError("--attention draws the attention map on the --out picture; give --out PATH.")
        depth_map = None
        if depth is not None:
            if src.kind != "image":
                raise InputError("--depth goes with a single image SOURCE (one depth map per image).")
            depth_map = imageio.read_depth(depth)
            if depth_map.shape != src.image.shape[:2]:
                raise InputError(f"the depth map is {depth_map.shape[1]}x{depth_map.shape[0]} but the image is "
                                 f"{src.image.shape[1]}x{src.image.shape[0]}; they must match.")
        net, name = load(model, device, text_weights)
    except BaseException:
        src.close()
        raise
    run = _Run(net, name, samples, steps, seed, top_k, conf, out_path, attention)
    if src.is_stream:
        return _run_stream(src, prompt, run, GraspTracker(tracker_config), max_frames)
    return _run_images(src, prompt, run, depth_map, open_ms)


def _run_images(src, prompt: str, run: _Run, depth_map, open_ms: float) -> Iterator[Detection]:
    with src:
        for source_name, (t_read_ms, image) in _timed(src):
            if src.kind == "image":  # decoded when the source was opened: that was the read
                t_read_ms = open_ms
            t0 = time.perf_counter()
            pred, model_ms = run.predict(image, prompt, run.top_k)
            grasps = run.grasps(pred, run.top_k)
            timing = {"read": t_read_ms, **model_ms}
            timing["total"] = t_read_ms + (time.perf_counter() - t0) * 1e3
            det = Detection(source_name, prompt, run.name, grasps, timing, _attention_for(pred, image.shape[:2]),
                            conf=run.conf)
            if depth_map is not None:
                det.depth_m = depth_at(depth_map, grasps)
            if run.out_path is not None:
                # a.jpg -> a_jpg.png, so a.jpg and a.png in one folder do not overwrite each other.
                stem = Path(source_name).name.replace(".", "_")
                target = run.out_path if src.kind == "image" else run.out_path / f"{stem}.png"
                imageio.write_image(target, render_overlay(image, det, run.attention))
                det.out_path = str(target)
            yield det


def _timed(frames):
    """(name, (read_ms, frame)) for each item of an iterable of (name, frame)."""
    it = iter(frames)
    while True:
        t0 = time.perf_counter()
        try:
            name, frame = next(it)
        except StopIteration:
            return
        yield name, ((time.perf_counter() - t0) * 1e3, frame)


def _run_stream(src, prompt: str, run: _Run, tracker: GraspTracker, max_frames: int | None) -> Iterator[Detection]:
    t_enc = time.perf_counter()
    encoding = run.net.encode_prompt(prompt)  # the prompt is encoded once, before the first frame
    log.info("prompt encoded in %.1f ms; streaming from %s", (time.perf_counter() - t_enc) * 1e3, src.name)
    writer = None
    t_start = last_log = prev = time.perf_counter()
    ema_dt = None
    n = 0
    try:
        with src:
            for i, (_, (t_read_ms, frame)) in enumerate(_timed(src)):
                if max_frames is not None and i >= max_frames:
                    break
                t0 = time.perf_counter()
                # The tracker chooses among all samples (above --conf); --top-k only trims what is reported.
                pred, model_ms = run.predict(frame, prompt, None, encoding)
                grasps = run.grasps(pred, None)
                # Video time comes from the file's frame rate; a camera's from the wall clock.
                t_s = i / src.fps if src.kind == "video" else t0 - t_start
                tracked = tracker.update(grasps, t_s)
                # The frame period: from the previous frame to this one, drawing and writing included.
                now = time.perf_counter()
                dt, prev = now - prev, now
                ema_dt = dt if ema_dt is None else 0.9 * ema_dt + 0.1 * dt
                fps = 1.0 / ema_dt if ema_dt > 0 else math.inf
                timing = {"read": t_read_ms, **model_ms}
                timing["total"] = t_read_ms + (now - t0) * 1e3
                det = Detection(src.name, prompt, run.name, grasps[:run.top_k], timing,
                                _attention_for(pred, frame.shape[:2]), frame=i, tracked=tracked,
                                track_status=tracker.status, fps=fps, conf=run.conf)
                if run.out_path is not None:
                    picture = render_overlay(frame, det, run.attention)
                    if writer is None:
                        writer = imageio.VideoWriter(run.out_path, src.fps)
                        video_h = picture.shape[0]
                    writer.write(_fit_height(picture, video_h))
                    det.out_path = str(run.out_path)
                n += 1
                if now - last_log >= FPS_LOG_EVERY_S:  # debug: the caller prints every frame, FPS included
                    log.debug("frame %d: %.1f FPS (%s)", i, fps, tracker.status)
                    last_log = now
                yield det
        if n == 0 and max_frames != 0:
            raise InputError(f"{src.name} delivered no frames OpenCV can decode.")
    finally:
        if writer is not None:
            writer.close()
        elapsed = time.perf_counter() - t_start
        if n:
            log.info("%d frames in %.1f s (%.1f FPS overall)%s", n, elapsed, n / max(elapsed, 1e-9),
                     f"; wrote {run.out_path}" if writer is not None else "")


# ----------------------------------------------------------------------------------------------------------
# Batch


@dataclass
class Query:
    """One line of a batch file."""

    id: Any
    image: Path
    prompt: str
    line: int


def read_pairs(path: str | os.PathLike) -> list[Query]:
    """Parse a batch file: one JSON object per line, ``{"image": path, "prompt": str, "id": ...}``.

    Relative image paths resolve against the file's folder; a missing ``id`` becomes the line number.
    Every line is checked (JSON, keys, prompt, the image exists) before any is run.
    """
    from lgdkit import jsonio

    p = Path(path)
    data = jsonio.read_bytes(p, "batch file", InputError, limit=None)
    jsonio.check_jsonl(data, f"batch file {p}", InputError)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError:
        raise InputError(f"batch file {p} is not UTF-8 text.") from None
    queries: list[Query] = []
    stems: dict[str, tuple[Any, int]] = {}
    for n, line in enumerate(text.split("\n"), start=1):
        if not line.strip():
            continue
        try:
            obj = json.loads(line)
        except json.JSONDecodeError as err:
            raise InputError(f"{p}:{n}: not valid JSON ({err.msg}).") from None
        if not isinstance(obj, dict) or not isinstance(obj.get("image"), str) or "prompt" not in obj:
            raise InputError(f'{p}:{n}: each line needs {{"image": path, "prompt": text, "id": ...}}.')
        try:
            prompt = validate_prompt(obj["prompt"])
        except InputError as err:
            raise InputError(f"{p}:{n}: {err}") from None
        image = Path(obj["image"]).expanduser()
        if not image.is_absolute():
            image = p.parent / image
        if not image.is_file():
            raise InputError(f"{p}:{n}: image not found, or not a regular file: {image}")
        qid = obj.get("id", n)
        stem = _safe_stem(qid)
        if stem in stems:  # the overlays are named by id: two queries would write one file
            other, m = stems[stem]
            same = (f"is already used on line {m}" if other == qid
                    else f"and {other!r} (line {m}) name the same overlay file")
            raise InputError(f"{p}:{n}: id {qid!r} {same}; give every query its own id.")
        stems[stem] = (qid, n)
        queries.append(Query(qid, image, prompt, n))
    if not queries:
        raise InputError(f"batch file {p} holds no queries.")
    return queries


def _safe_stem(value: Any) -> str:
    return re.sub(r"[^A-Za-z0-9._-]+", "_", str(value)).strip("._") or "query"


def detect_batch(pairs: str | os.PathLike, *, model: Any = "default", top_k: int | None = None,
                 samples: int | None = None, steps: int | None = None, seed: int | None = 0,
                 out: str | os.PathLike | None = None, attention: bool = False, device: str = "cpu",
                 text_weights: str | None = None, conf: float | None = None) -> Iterator[Detection]:
    """Run every query of a batch file (see :func:`read_pairs`) with the model loaded once.

    Yields one Detection per query, in file order, with its ``id``. An image that exists but cannot be
    decoded gives a Detection with ``error`` set, and the batch goes on. ``out``: a folder of overlays
    named by id.
    """
    queries = read_pairs(pairs)
    _check_counts(top_k=top_k, samples=samples, steps=steps)
    conf = _check_conf(conf)
    out_path = _check_out(out, "batch")
    if attention and out_path is None:
        raise InputError("--attention draws the attention map on the --out pictures; give --out FOLDER.")
    net, name = load(model, device, text_weights)
    return _run_batch(queries, _Run(net, name, samples, steps, seed, top_k, conf, out_path, attention))


def _run_batch(queries: list[Query], run: _Run) -> Iterator[Detection]:
    for q in queries:
        t0 = time.perf_counter()
        try:
            image = imageio.read_image(q.image)
        except InputError as err:
            log.warning("query %s: %s", q.id, err)
            yield Detection(str(q.image), q.prompt, run.name, id=q.id, error=str(err))
            continue
        t_read_ms = (time.perf_counter() - t0) * 1e3
        pred, model_ms = run.predict(image, q.prompt, run.top_k)
        grasps = run.grasps(pred, run.top_k)
        timing = {"read": t_read_ms, **model_ms}
        timing["total"] = (time.perf_counter() - t0) * 1e3
        det = Detection(str(q.image), q.prompt, run.name, grasps, timing, _attention_for(pred, image.shape[:2]),
                        id=q.id, conf=run.conf)
        if run.out_path is not None:
            target = run.out_path / f"{_safe_stem(q.id)}.png"
            imageio.write_image(target, render_overlay(image, det, run.attention))
            det.out_path = str(target)
        yield det
