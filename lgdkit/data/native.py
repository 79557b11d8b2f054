"""The native lgdkit dataset format: writer (kill-safe, resumable), reader and validator.

A dataset is one directory (documented in ``docs/formats.md``)::

    info.json        generator version, seed, category split, held-out templates, counts, image size
    scenes.jsonl     one line per scene: scene_id, image, depth, seg,
                     camera {K, T_world_camera, width, height},
                     objects [{id, category, color, size_word, parts, pose}]
    manifest.jsonl   one line per image x prompt sample: id, image, depth, prompt, target, split, grasps,
                     scene_id, template
    images/ depth/ seg/

Kill safety: a scene's files are written under temporary names and renamed into place; then its manifest
lines are appended in one write, flushed and fsynced, and only then its scenes.jsonl line, which commits the
scene. A scene without a scenes.jsonl line does not exist: on reopening, the writer cuts an unterminated
final line off either file and drops manifest lines of uncommitted scenes; the reader skips them too.
"""

from __future__ import annotations

import json
import logging
import math
import os
import re
from pathlib import Path

import numpy as np

from lgdkit import jsonio
from lgdkit.data.sample import Sample, SampleReader, Target
from lgdkit.errors import DataFormatError, InputError

log = logging.getLogger(__name__)

INFO_FILE = "info.json"
SCENES_FILE = "scenes.jsonl"
MANIFEST_FILE = "manifest.jsonl"
SPLITS = ("base", "new")

SEG_PARTS_PER_OBJECT = 16
"""Segmentation value = (object_id + 1) * 16 + part_index; 0 = nothing."""
SEG_NO_PART = SEG_PARTS_PER_OBJECT - 1
"""part_index -1 (an object pixel that belongs to no named part) is stored as 15: at most 15 named parts."""
SEG_MAX_OBJECT_ID = 65535 // SEG_PARTS_PER_OBJECT - 1

LOCK_FILE = ".lgdkit-write.lock"
"""Held (``flock``, exclusive) by the one process writing the dataset; the kernel drops it when that process
ends, however it ends."""
WRITER_NAMES = frozenset({INFO_FILE, SCENES_FILE, MANIFEST_FILE, "images", "depth", "seg", LOCK_FILE})
"""What the writer itself puts in a dataset folder (a folder holding only these is a dataset being started)."""

INFO_VOLATILE_KEYS = frozenset({"counts", "workers", "created", "elapsed_s", "scenes_requested"})
"""info.json keys that may differ between a run and the run that resumes it."""

_SAFE_ID = re.compile(r"^[A-Za-z0-9_.\-]+$")


# --------------------------------------------------------------------------------------------- segmentation
def encode_seg(object_id: np.ndarray, part_index: np.ndarray) -> np.ndarray:
    """Pack per-pixel object ids and part indices into the 16-bit segmentation value.

    object_id, part_index: int [H, W]; object_id -1 = nothing (table, background), part_index -1 = no named
    part. Returns uint16 [H, W]: 0 = nothing, else ``(object_id + 1) * 16 + part_index`` (part -1 -> 15).
    """
    obj = np.asarray(object_id, dtype=np.int64)
    part = np.asarray(part_index, dtype=np.int64)
    if obj.max(initial=-1) > SEG_MAX_OBJECT_ID or part.max(initial=-1) >= SEG_NO_PART:
        raise ValueError(f"segmentation holds object ids <= {SEG_MAX_OBJECT_ID}, parts < {SEG_NO_PART}")
    part = np.where(part < 0, SEG_NO_PART, part)
    value = (obj + 1) * SEG_PARTS_PER_OBJECT + part
    return np.where(obj < 0, 0, value).astype(np.uint16)


def decode_seg(seg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Unpack a 16-bit segmentation into (object_id int32 [H, W], part_index int32 [H, W]); -1 = none."""
    v = np.asarray(seg).astype(np.int32)
    obj = v // SEG_PARTS_PER_OBJECT - 1
    part = v % SEG_PARTS_PER_OBJECT
    part = np.where((v == 0) | (part == SEG_NO_PART), -1, part)
    obj = np.where(v == 0, -1, obj)
    return obj.astype(np.int32), part.astype(np.int32)


def read_seg(path: Path) -> np.ndarray:
    """Read a 16-bit segmentation PNG as uint16 [H, W]."""
    from lgdkit.imageio import decode_unchanged

    try:
        seg = decode_unchanged(path, "segmentation")
    except InputError as err:
        raise DataFormatError(str(err)) from None
    if seg is None or seg.ndim != 2 or seg.dtype != np.uint16:
        raise DataFormatError(f"{path} is not a readable 16-bit single-channel segmentation PNG.")
    return seg


# --------------------------------------------------------------------------------------------- json lines
def _to_json(obj):
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, Path):
        return str(obj)
    raise TypeError(f"{type(obj).__name__} is not JSON serialisable")


def _dumps(rec: dict) -> str:
    return json.dumps(rec, separators=(",", ":"), default=_to_json, allow_nan=False)


def _split_lines(data: bytes) -> tuple[list[bytes], bool]:
    """Lines of a JSONL file; the flag says the final line had no newline (a write cut short)."""
    if not data:
        return [], False
    lines = data.split(b"\n")
    truncated = lines[-1] != b""
    if not truncated:
        lines = lines[:-1]
    return lines, truncated


def _read_jsonl(path: Path, strict_tail: bool = False) -> tuple[list[tuple[int, dict]], int]:
    """Parse a JSONL file: [(line_number, record)] and the number of an unterminated final line (0 = none).

    A bad line raises DataFormatError naming the file and line number, except an unterminated final line
    (a killed writer), which is skipped with a warning unless ``strict_tail``.
    """
    if not path.is_file():
        raise DataFormatError(f"{path} is missing.")
    data = jsonio.read_bytes(path, path.name, DataFormatError, limit=None)
    jsonio.check_jsonl(data, path.name)
    lines, truncated = _split_lines(data)
    out: list[tuple[int, dict]] = []
    cut = 0
    for i, raw in enumerate(lines, start=1):
        if truncated and i == len(lines):
            if strict_tail:
                raise DataFormatError(f"{path.name} line {i}: unterminated last line (an interrupted run? "
                                      "re-run the generator to resume, which removes it).")
            log.warning("%s line %d: unterminated last line (interrupted write), skipped", path.name, i)
            cut = i
            break
        if not raw.strip():
            raise DataFormatError(f"{path.name} line {i}: empty line.")
        try:
            rec = json.loads(raw)
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            why = getattr(err, "msg", err)
            raise DataFormatError(f"{path.name} line {i}: not valid JSON ({why}).") from None
        if not isinstance(rec, dict):
            raise DataFormatError(f"{path.name} line {i}: expected a JSON object.")
        out.append((i, rec))
    return out, cut


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


# --------------------------------------------------------------------------------------------- record checks
def _is_num(x) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(x)


def _check_grasps(grasps) -> str | None:
    if not isinstance(grasps, list):
        return "'grasps' must be a list of [x, y, w, h, theta_rad]"
    for k, g in enumerate(grasps):
        if not isinstance(g, list) or len(g) != 5:
            return f"grasps[{k}] must be a list of 5 numbers [x, y, w, h, theta_rad]"
        if not all(_is_num(v) for v in g):
            return f"grasps[{k}] holds a value that is not a finite number"
        if g[2] <= 0 or g[3] <= 0:
            return f"grasps[{k}] has a non-positive w or h"
    return None


def _check_sample_record(rec: dict) -> str | None:
    """Structural check of one manifest record; returns the problem as text, or None."""
    for key, kind in (("id", str), ("image", str), ("prompt", str), ("split", str), ("scene_id", str)):
        if not isinstance(rec.get(key), kind):
            return f"'{key}' must be a string"
    if not _SAFE_ID.match(rec["id"]):
        return f"'id' {rec['id']!r} may only hold letters, digits, '_', '.' and '-'"
    if not rec["prompt"].strip():
        return "'prompt' is empty"
    if rec["split"] not in SPLITS:
        return f"'split' must be 'base' or 'new', not {rec['split']!r}"
    if rec.get("depth") is not None and not isinstance(rec["depth"], str):
        return "'depth' must be a string or null"
    if rec.get("template") is not None and not isinstance(rec["template"], str):
        return "'template' must be a string or null"
    t = rec.get("target")
    if not isinstance(t, dict):
        return "'target' must be an object {object_id, category, color, part}"
    if not isinstance(t.get("object_id"), int) or isinstance(t.get("object_id"), bool):
        return "'target.object_id' must be an integer"
    if not isinstance(t.get("category"), str):
        return "'target.category' must be a string"
    for key in ("color", "part"):
        if t.get(key) is not None and not isinstance(t[key], str):
            return f"'target.{key}' must be a string or null"
    return _check_grasps(rec.get("grasps"))


def _check_matrix(m, rows: int, cols: int) -> bool:
    return (isinstance(m, list) and len(m) == rows
            and all(isinstance(r, list) and len(r) == cols and all(_is_num(v) for v in r) for r in m))


def _check_scene_record(rec: dict) -> str | None:
    """Structural check of one scenes.jsonl record; returns the problem as text, or None."""
    for key in ("scene_id", "image", "seg"):
        if not isinstance(rec.get(key), str):
            return f"'{key}' must be a string"
    if not _SAFE_ID.match(rec["scene_id"]):
        return f"'scene_id' {rec['scene_id']!r} may only hold letters, digits, '_', '.' and '-'"
    if rec.get("depth") is not None and not isinstance(rec["depth"], str):
        return "'depth' must be a string or null"
    cam = rec.get("camera")
    if not isinstance(cam, dict):
        return "'camera' must be an object {K, T_world_camera, width, height}"
    if not _check_matrix(cam.get("K"), 3, 3):
        return "'camera.K' must be a 3x3 matrix of numbers"
    if not _check_matrix(cam.get("T_world_camera"), 4, 4):
        return "'camera.T_world_camera' must be a 4x4 matrix of numbers"
    for key in ("width", "height"):
        if not isinstance(cam.get(key), int) or cam[key] <= 0:
            return f"'camera.{key}' must be a positive integer"
    objs = rec.get("objects")
    if not isinstance(objs, list):
        return "'objects' must be a list"
    seen = set()
    for k, o in enumerate(objs):
        if not isinstance(o, dict):
            return f"objects[{k}] must be an object"
        oid = o.get("id")
        if not isinstance(oid, int) or isinstance(oid, bool) or not 0 <= oid <= SEG_MAX_OBJECT_ID:
            return f"objects[{k}].id must be an integer in [0, {SEG_MAX_OBJECT_ID}]"
        if oid in seen:
            return f"objects[{k}].id {oid} is used twice"
        seen.add(oid)
        if not isinstance(o.get("category"), str):
            return f"objects[{k}].category must be a string"
        for key in ("color", "size_word"):
            if o.get(key) is not None and not isinstance(o[key], str):
                return f"objects[{k}].{key} must be a string or null"
        parts = o.get("parts")
        if not isinstance(parts, list) or not all(isinstance(p, str) for p in parts):
            return f"objects[{k}].parts must be a list of names"
        if len(parts) > SEG_NO_PART:
            return f"objects[{k}] has {len(parts)} parts; the segmentation holds at most {SEG_NO_PART}"
        pose = o.get("pose")
        if not isinstance(pose, list) or len(pose) != 7 or not all(_is_num(v) for v in pose):
            return f"objects[{k}].pose must be 7 numbers [x, y, z, qx, qy, qz, qw]"
    return None


# --------------------------------------------------------------------------------------------- writer
class NativeWriter:
    """Writes a native dataset scene by scene; kill-safe and resumable. Use as a context manager.

    ``info`` is stored as info.json (at open, and again by ``close()`` with fresh ``counts``). Keys the
    reader understands: ``generator_version``, ``seed``, ``image_size``, ``style``, ``category_split``
    ({"base": [...], "new": [...]}), ``heldout_templates`` ([...]). With ``resume=True`` an existing dataset
    is continued (see ``done_scene_ids``); its info.json must agree with ``info`` on every key both have,
    except ``INFO_VOLATILE_KEYS``. With ``resume=False`` an existing dataset's index files are started afresh.
    ``image_format``: "png" (lossless) or "jpg" (quality ``jpeg_quality``; about 5x smaller).
    ``upgrade_info``: applied to an existing dataset's info.json before the comparison (a generator fills in
    the defaults of settings added since that dataset was written).

    One writer at a time: the writer holds an exclusive lock (``LOCK_FILE``) from opening to ``close()``,
    and a second writer of the same folder is refused with an InputError. A folder that is not an lgdkit
    dataset (a foreign info.json, or other files and no info.json) is refused before anything is written.
    """

    def __init__(self, root, info: dict, resume: bool = True, image_format: str = "png",
                 jpeg_quality: int = 95, upgrade_info=None):
        if image_format not in ("png", "jpg"):
            raise ValueError("image_format must be 'png' or 'jpg'")
        self.root = Path(root).absolute()
        self.info = {"format": "native", **info}
        self.image_format = image_format
        self.jpeg_quality = int(jpeg_quality)
        self._closed = True
        self._lock = lock_for_writing(self.root)
        try:
            check_writable_dataset(self.root)
            for sub in ("images", "depth", "seg"):
                (self.root / sub).mkdir(exist_ok=True)
            self._scenes_path = self.root / SCENES_FILE
            self._manifest_path = self.root / MANIFEST_FILE
            self._done: set[str] = set()
            self._sample_ids: set[str] = set()
            self._counts = {"scenes": 0, "samples": 0, "samples_per_split": {s: 0 for s in SPLITS}, "grasps": 0}
            if resume and self._scenes_path.exists():
                self._recover(upgrade_info)
            else:
                for p in (self._scenes_path, self._manifest_path):
                    p.write_bytes(b"")
            self._write_info()
            self._scenes_f = open(self._scenes_path, "ab")
            self._manifest_f = open(self._manifest_path, "ab")
        except BaseException:
            self._lock.close()
            raise
        self._closed = False

    # -- resume
    def _recover(self, upgrade_info) -> None:
        old_info_path = self.root / INFO_FILE
        if old_info_path.is_file():
            old = jsonio.read_json(old_info_path, "info file")
            if upgrade_info is not None:
                old = upgrade_info(old)
            for key in sorted(set(old) & set(self.info) - INFO_VOLATILE_KEYS):
                if json.loads(_dumps({"v": old[key]}))["v"] != json.loads(_dumps({"v": self.info[key]}))["v"]:
                    raise DataFormatError(
                        f"{self.root} was generated with a different '{key}' ({old[key]!r}); resuming would "
                        "mix two datasets: use another output directory or the same settings.")
        self._cut_tail(self._scenes_path)
        self._cut_tail(self._manifest_path)
        for _, rec in _read_jsonl(self._scenes_path)[0]:
            self._done.add(rec.get("scene_id"))
        self._counts["scenes"] = len(self._done)
        kept, dropped = [], 0
        data = jsonio.read_bytes(self._manifest_path, MANIFEST_FILE, DataFormatError, limit=None)
        jsonio.check_jsonl(data, MANIFEST_FILE)
        for lineno, raw in enumerate(_split_lines(data)[0], start=1):
            try:
                rec = json.loads(raw)
            except (json.JSONDecodeError, UnicodeDecodeError):
                raise DataFormatError(f"{self._manifest_path}: line {lineno} is not valid JSON; cannot "
                                      "resume (validate the dataset, or start a new one).") from None
            if rec.get("scene_id") not in self._done:
                dropped += 1
                continue
            kept.append(raw)
            self._count_sample(rec)
        if dropped:
            log.info("dropping %d manifest lines of a scene that was not committed", dropped)
            _atomic_write_bytes(self._manifest_path, b"".join(r + b"\n" for r in kept))
        if self._done:
            log.info("resuming %s: %d scenes already written", self.root, len(self._done))

    @staticmethod
    def _cut_tail(path: Path) -> None:
        if not path.exists():
            path.write_bytes(b"")
            return
        data = path.read_bytes()
        if data and not data.endswith(b"\n"):
            keep = data.rfind(b"\n") + 1
            log.info("%s: cutting an unterminated last line (interrupted write)", path.name)
            with open(path, "r+b") as f:
                f.truncate(keep)
                f.flush()
                os.fsync(f.fileno())

    def _count_sample(self, rec: dict) -> None:
        self._sample_ids.add(rec.get("id"))
        self._counts["samples"] += 1
        split = rec.get("split")
        if split in SPLITS:
            self._counts["samples_per_split"][split] += 1
        self._counts["grasps"] += len(rec.get("grasps") or [])

    def done_scene_ids(self) -> set[str]:
        """Ids of the scenes already committed (to skip when resuming)."""
        return set(self._done)

    # -- writing
    def write_scene(self, scene: dict, rgb: np.ndarray, depth: np.ndarray | None, seg: np.ndarray,
                    samples: list[dict]) -> None:
        """Write one scene and its samples, atomically.

        scene: the scenes.jsonl record without file names: ``scene_id``, ``camera`` {K, T_world_camera, width,
        height}, ``objects`` [{id, category, color, size_word, parts, pose}] (numpy arrays are fine).
        rgb: uint8 [H, W, 3] RGB. depth: float32 [H, W] metres or None. seg: uint16 [H, W] (``encode_seg``).
        samples: manifest records without ``image``/``depth``/``scene_id`` (filled in here): ``prompt``,
        ``target`` {object_id, category, color, part}, ``split``, ``grasps`` [N, 5], ``template``, and
        optionally ``id`` (default ``<scene_id>_<k>``).
        """
        import cv2

        if self._closed:
            raise ValueError("NativeWriter is closed")
        sid = scene.get("scene_id")
        if not isinstance(sid, str) or not _SAFE_ID.match(sid):
            raise ValueError(f"scene_id must be a file-name-safe string, not {sid!r}")
        if sid in self._done:
            raise ValueError(f"scene {sid!r} is already in {self.root}")
        rgb = np.asarray(rgb)
        if rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
            raise ValueError("rgb must be uint8 [H, W, 3]")
        h, w = rgb.shape[:2]
        seg = np.asarray(seg)
        if seg.dtype != np.uint16 or seg.shape != (h, w):
            raise ValueError("seg must be uint16 [H, W] matching rgb")
        if depth is not None and np.asarray(depth).shape != (h, w):
            raise ValueError("depth must be float32 [H, W] matching rgb")

        rec = dict(scene)
        rec["image"] = f"images/{sid}.{self.image_format}"
        rec["depth"] = f"depth/{sid}.npy" if depth is not None else None
        rec["seg"] = f"seg/{sid}.png"
        rec = json.loads(_dumps(rec))
        problem = _check_scene_record(rec)
        if problem:
            raise ValueError(f"scene {sid}: {problem}")
        objects = {o["id"]: o for o in rec["objects"]}

        lines = []
        ids = set()
        for k, s in enumerate(samples):
            m = dict(s)
            m.setdefault("id", f"{sid}_{k:02d}")
            m["image"], m["depth"], m["scene_id"] = rec["image"], rec["depth"], sid
            m.setdefault("template", None)
            m["grasps"] = np.round(np.asarray(m["grasps"], dtype=np.float64).reshape(-1, 5), 4)
            m = json.loads(_dumps(m))
            problem = _check_sample_record(m) or _check_against_scene(m, objects)
            if problem:
                raise ValueError(f"scene {sid}, sample {k}: {problem}")
            if m["id"] in self._sample_ids or m["id"] in ids:
                raise ValueError(f"sample id {m['id']!r} is used twice")
            ids.add(m["id"])
            lines.append(m)

        # 1. files under temporary names, renamed into place (a kill leaves no half-written file)
        if self.image_format == "png":
            ok, enc = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        else:
            ok, enc = cv2.imencode(".jpg", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR),
                                   [cv2.IMWRITE_JPEG_QUALITY, self.jpeg_quality])
        if not ok:
            raise ValueError("could not encode the image")
        _atomic_write_bytes(self.root / rec["image"], enc.tobytes())
        ok, enc = cv2.imencode(".png", seg)
        if not ok:
            raise ValueError("could not encode the segmentation")
        _atomic_write_bytes(self.root / rec["seg"], enc.tobytes())
        if depth is not None:
            import io

            buf = io.BytesIO()
            np.save(buf, np.asarray(depth, dtype=np.float32))
            _atomic_write_bytes(self.root / rec["depth"], buf.getvalue())

        # 2. manifest lines, then the scene line that commits them; each in one write, fsynced
        self._manifest_f.write("".join(_dumps(m) + "\n" for m in lines).encode())
        self._manifest_f.flush()
        os.fsync(self._manifest_f.fileno())
        self._scenes_f.write((_dumps(rec) + "\n").encode())
        self._scenes_f.flush()
        os.fsync(self._scenes_f.fileno())

        self._done.add(sid)
        self._counts["scenes"] += 1
        for m in lines:
            self._count_sample(m)

    def _write_info(self) -> None:
        info = dict(self.info)
        info["counts"] = json.loads(json.dumps(self._counts))
        text = json.dumps(info, indent=2, default=_to_json) + "\n"
        _atomic_write_bytes(self.root / INFO_FILE, text.encode())

    @property
    def counts(self) -> dict:
        return json.loads(json.dumps(self._counts))

    def close(self) -> None:
        """Close the index files and write info.json (atomically) with the counts."""
        if self._closed:
            return
        self._closed = True
        try:
            self._scenes_f.close()
            self._manifest_f.close()
            self._write_info()
            _fsync_dir(self.root)
        finally:
            self._lock.close()

    def __enter__(self) -> NativeWriter:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def lock_for_writing(root: Path):
    """Create ``root`` if needed and take the exclusive write lock on it; returns the open lock file (closing
    it releases the lock). InputError when ``root`` is not a folder or another process is writing it."""
    if root.exists() and not root.is_dir():
        raise InputError(f"{root} is a file; the dataset needs a folder (give a new or existing folder path).")
    try:
        root.mkdir(parents=True, exist_ok=True)
        f = open(root / LOCK_FILE, "a+")
    except OSError as err:
        raise InputError(f"cannot create the dataset folder {root}: {err.strerror or err}.") from None
    try:
        import fcntl
    except ImportError:  # no flock on this platform: one writer at a time is then up to the user
        return f
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.close()
        raise InputError(f"{root} is being written by another lgdkit process; wait for it to finish, or "
                         "write to another folder.") from None
    return f


def is_native_info(info) -> bool:
    """Whether a parsed info.json was written by lgdkit's native writer (it always records its counts)."""
    return (isinstance(info, dict) and isinstance(info.get("counts"), dict)
            and info.get("format", "native") == "native")


def check_writable_dataset(root: Path) -> None:
    """Refuse to write into a folder that is not an lgdkit dataset: one whose info.json is not lgdkit's, or
    that holds other things and no info.json (a dataset being started holds only ``WRITER_NAMES``)."""
    info_path = root / INFO_FILE
    if info_path.exists() or info_path.is_symlink():
        what = f"{root} holds an {INFO_FILE} that is not an lgdkit dataset's"
        if not info_path.is_file():
            raise InputError(f"{what} (not a regular file); choose another folder.")
        try:
            info = jsonio.read_json(info_path, "info file", InputError)
        except InputError:
            raise InputError(f"{what} (not lgdkit JSON); choose another folder.") from None
        if not is_native_info(info):
            raise InputError(f"{what}; choose another folder, so that it is not overwritten.")
        return
    others = sorted(p.name for p in root.iterdir()
                    if p.name not in WRITER_NAMES and not (p.name.startswith(".") and ".tmp" in p.name))
    if others:
        raise InputError(f"{root} is not an lgdkit dataset (no {INFO_FILE}) and holds other files, e.g. "
                         f"{others[0]!r}; give an empty or new folder.")


def _check_against_scene(m: dict, objects: dict) -> str | None:
    t = m["target"]
    obj = objects.get(t["object_id"])
    if obj is None:
        return f"target.object_id {t['object_id']} is not an object of scene {m['scene_id']!r}"
    if obj["category"] != t["category"]:
        return f"target.category {t['category']!r} differs from the scene object's {obj['category']!r}"
    if t.get("part") is not None and t["part"] not in obj["parts"]:
        return f"target.part {t['part']!r} is not one of the object's parts {obj['parts']}"
    return None


# --------------------------------------------------------------------------------------------- reader
class NativeDataset(SampleReader):
    """Reads a native dataset directory. ``ds[i]`` is a ``Sample``; ``ds.scenes`` maps scene_id -> record.

    Opening parses both index files and stops at the first malformed line (DataFormatError with the file
    name and line number); an unterminated final line or manifest lines of an uncommitted scene (a killed
    writer) are skipped with a warning. ``validate()`` checks more (files exist, cross-references).
    """

    format_name = "native"

    def __init__(self, root):
        self.root = Path(root).absolute()
        if not self.root.is_dir():
            raise InputError(f"dataset directory {self.root} does not exist.")
        info_path = self.root / INFO_FILE
        if not info_path.is_file():
            raise DataFormatError(f"{self.root} has no {INFO_FILE}: not a native lgdkit dataset.")
        self.info = jsonio.read_json(info_path, "info file")
        if not isinstance(self.info, dict):
            raise DataFormatError(f"{info_path}: expected a JSON object.")
        self.scenes: dict[str, dict] = {}
        self._scene_lines: dict[str, int] = {}
        self._real_root = self.root.resolve()
        self._inside_cache: dict[str, bool] = {}
        scene_recs, _ = _read_jsonl(self.root / SCENES_FILE)
        for lineno, rec in scene_recs:
            problem = _check_scene_record(rec) or self._outside(rec, ("image", "depth", "seg"))
            if problem:
                raise DataFormatError(f"{SCENES_FILE} line {lineno}: {problem}.")
            if rec["scene_id"] in self.scenes:
                raise DataFormatError(
                    f"{SCENES_FILE} line {lineno}: scene_id {rec['scene_id']!r} is used twice.")
            self.scenes[rec["scene_id"]] = rec
            self._scene_lines[rec["scene_id"]] = lineno
        self._records: list[dict] = []
        self._lines: list[int] = []
        self.uncommitted = 0
        manifest_recs, _ = _read_jsonl(self.root / MANIFEST_FILE)
        for lineno, rec in manifest_recs:
            problem = _check_sample_record(rec) or self._outside(rec, ("image", "depth"))
            if problem:
                raise DataFormatError(f"{MANIFEST_FILE} line {lineno}: {problem}.")
            if rec["scene_id"] not in self.scenes:
                self.uncommitted += 1
                continue
            rec["grasps"] = np.asarray(rec["grasps"], dtype=np.float32).reshape(-1, 5)
            self._records.append(rec)
            self._lines.append(lineno)
        if self.uncommitted:
            log.warning("%s: %d samples of uncommitted scenes skipped (an interrupted run)",
                        MANIFEST_FILE, self.uncommitted)
        self._by_id = {rec["id"]: i for i, rec in enumerate(self._records)}

    def _outside(self, rec: dict, keys) -> str | None:
        """The problem when a file path of ``rec`` leads outside the dataset folder (absolute, through
        ``..``, or through a symlink to elsewhere), else None. Every path is resolved once."""
        for key in keys:
            rel = rec.get(key)
            if rel is None:
                continue
            ok = self._inside_cache.get(rel)
            if ok is None:
                try:
                    real = (self._real_root / rel).resolve()
                    ok = real.is_relative_to(self._real_root) and real != self._real_root
                except (OSError, RuntimeError, ValueError):  # a symlink loop, a NUL byte
                    ok = False
                self._inside_cache[rel] = ok
            if not ok:
                return f"'{key}' path {rel!r} leads outside the dataset folder"
        return None

    def __len__(self) -> int:
        return len(self._records)

    def sample_id(self, i: int) -> str:
        return self._records[self._check_index(i)]["id"]

    def __getitem__(self, i: int) -> Sample:
        rec = self._records[self._check_index(i)]
        t = rec["target"]
        scene = self.scenes[rec["scene_id"]]
        known = {"id", "image", "depth", "prompt", "target", "split", "grasps", "scene_id", "template"}
        return Sample(
            id=rec["id"], image=self.root / rec["image"], prompt=rec["prompt"],
            target=Target(object_id=t["object_id"], category=t["category"], color=t.get("color"),
                          part=t.get("part")),
            split=rec["split"], grasps=rec["grasps"].copy(),
            depth=self.root / rec["depth"] if rec.get("depth") else None,
            scene_id=rec["scene_id"], seg=self.root / scene["seg"], template=rec.get("template"),
            extra={k: v for k, v in rec.items() if k not in known},
        )

    def index_of(self, sample_id: str) -> int:
        """Index of the sample with this id (InputError if there is none)."""
        try:
            return self._by_id[sample_id]
        except KeyError:
            raise InputError(f"no sample with id {sample_id!r} in {self.root}.") from None

    @property
    def category_split(self) -> dict:
        return self.info.get("category_split") or {}

    @property
    def heldout_templates(self) -> list:
        return list(self.info.get("heldout_templates") or [])

    def target_mask(self, sample: Sample) -> np.ndarray:
        """bool [H, W]: the target part's pixels, or the whole object's when ``target.part`` is None."""
        scene = self.scenes[sample.scene_id]
        obj_id, part_idx = decode_seg(read_seg(self.root / scene["seg"]))
        mask = obj_id == sample.target.object_id
        if sample.target.part is not None:
            obj = next(o for o in scene["objects"] if o["id"] == sample.target.object_id)
            mask &= part_idx == obj["parts"].index(sample.target.part)
        return mask

    def validate(self) -> dict:
        """Check the whole dataset; raise DataFormatError at the first bad line (file name + line number).

        Beyond what opening checks: no unterminated or uncommitted lines, every referenced file exists,
        sample ids are unique, each sample's image is its scene's, each target names an object (and part) of
        its scene. Returns a summary {"scenes": n, "samples": n}.
        """
        _read_jsonl(self.root / SCENES_FILE, strict_tail=True)
        _read_jsonl(self.root / MANIFEST_FILE, strict_tail=True)
        for sid, rec in self.scenes.items():
            where = f"{SCENES_FILE} line {self._scene_lines[sid]}"
            for key in ("image", "seg", "depth"):
                if rec.get(key) and not (self.root / rec[key]).is_file():
                    raise DataFormatError(f"{where}: {key} file {rec[key]} does not exist.")
        if self.uncommitted:
            for lineno, rec in _read_jsonl(self.root / MANIFEST_FILE)[0]:
                if rec["scene_id"] not in self.scenes:
                    raise DataFormatError(
                        f"{MANIFEST_FILE} line {lineno}: scene_id {rec['scene_id']!r} has no line in "
                        f"{SCENES_FILE} (an interrupted run? re-run the generator to resume).")
        seen: dict[str, int] = {}
        for rec, lineno in zip(self._records, self._lines, strict=True):
            where = f"{MANIFEST_FILE} line {lineno}"
            if rec["id"] in seen:
                raise DataFormatError(
                    f"{where}: sample id {rec['id']!r} is already used on line {seen[rec['id']]}.")
            seen[rec["id"]] = lineno
            scene = self.scenes[rec["scene_id"]]
            if rec["image"] != scene["image"]:
                raise DataFormatError(
                    f"{where}: image {rec['image']} differs from its scene's {scene['image']}.")
            if not (self.root / rec["image"]).is_file():
                raise DataFormatError(f"{where}: image file {rec['image']} does not exist.")
            if rec.get("depth") and not (self.root / rec["depth"]).is_file():
                raise DataFormatError(f"{where}: depth file {rec['depth']} does not exist.")
            problem = _check_against_scene(rec, {o["id"]: o for o in scene["objects"]})
            if problem:
                raise DataFormatError(f"{where}: {problem}.")
        return {"scenes": len(self.scenes), "samples": len(self._records)}
