"""Shards of one synthetic generation (``lgdkit data generate --shard K/N``) and their merge.

Shard K of N holds the scene indices ``i`` with ``i % N == K`` (``lgdkit.shard``), with their global ids, in a
folder of its own (any machine may write it). ``merge_shards`` checks that the folders are the N shards of one
generation (same info.json settings but the shard and the volatile keys, every K once, no scene twice, every
scene of ``range(scenes_requested)`` present) and writes their union, scenes in index order, into a
temporary folder beside ``out``, validates it and renames it into place: the merged dataset's files are the
shards' files (hard links where possible, else copies) and its index lines the shards' lines, so it is the
dataset one unsharded run with the same seed and settings writes.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

from lgdkit.data.native import (
    INFO_FILE,
    INFO_VOLATILE_KEYS,
    MANIFEST_FILE,
    SCENES_FILE,
    SPLITS,
    NativeDataset,
    _atomic_write_bytes,
    _fsync_dir,
    _split_lines,
    lock_for_writing,
)
from lgdkit.errors import DataFormatError, InputError
from lgdkit.shard import format_indices

SHARD_KEY = "shard"


def _describe(shard) -> str:
    return "an unsharded dataset" if shard is None else f"shard {shard['index']}/{shard['count']}"


def check_shard_resume(out_dir, shard: tuple[int, int] | None) -> None:
    """Refuse to continue a dataset in ``out_dir`` made with another ``--shard`` (or without one)."""
    path = Path(out_dir) / INFO_FILE
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError):
        return  # no dataset yet, or a broken one: the writer says so
    if not isinstance(info, dict) or not (Path(out_dir) / SCENES_FILE).exists():
        return
    new = {"index": shard[0], "count": shard[1]} if shard else None
    if info.get(SHARD_KEY) != new:
        raise DataFormatError(f"{out_dir} holds {_describe(info.get(SHARD_KEY))}, not {_describe(new)}; resuming "
                              "would mix two datasets: use another output directory or the same --shard.")


def _settings(info: dict) -> dict:
    return {k: v for k, v in info.items() if k not in INFO_VOLATILE_KEYS and k != SHARD_KEY}


def _committed_lines(root: Path) -> tuple[list[tuple[str, bytes]], dict[str, list[bytes]]]:
    """[(scene_id, scenes.jsonl line)] and {scene_id: [manifest lines]} of a validated dataset."""
    scenes = [(json.loads(raw)["scene_id"], raw) for raw in _split_lines((root / SCENES_FILE).read_bytes())[0]]
    manifest: dict[str, list[bytes]] = {}
    for raw in _split_lines((root / MANIFEST_FILE).read_bytes())[0]:
        manifest.setdefault(json.loads(raw)["scene_id"], []).append(raw)
    return scenes, manifest


def _place(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)  # the shards' files are never rewritten in place (writers rename): sharing is safe
    except OSError:
        shutil.copyfile(src, dst)


def merge_shards(out, shard_dirs) -> dict:
    """Merge the N shard folders ``shard_dirs`` into a new dataset ``out``; returns a summary
    {"out_dir", "shards", "scenes", "samples"}. Raises DataFormatError (one sentence) when the folders are not
    the complete, disjoint shards of one generation; ``out`` is then left as it was."""
    dirs = [Path(d) for d in shard_dirs]
    out = Path(out)
    if not dirs:
        raise InputError("Give the shard folders to merge.")
    if out.exists() and (not out.is_dir() or any(out.iterdir())):
        raise InputError(f"{out} exists and is not empty; merge writes a new dataset.")
    for d in dirs:
        if not d.is_dir():
            raise InputError(f"Shard folder {d} does not exist.")
    locks = []  # no generator may write a shard while it is merged
    try:
        for d in dict.fromkeys(d.absolute() for d in dirs):
            locks.append(lock_for_writing(d))
        return _merge_locked(out, dirs)
    finally:
        for f in locks:
            f.close()


def _merge_locked(out: Path, dirs: list) -> dict:
    opened = []
    for d in dirs:
        ds = NativeDataset(d)
        try:
            ds.validate()
        except DataFormatError as err:
            raise DataFormatError(f"{d}: {err}") from None
        shard = ds.info.get(SHARD_KEY)
        if not isinstance(shard, dict):
            raise DataFormatError(f"{d} is not a shard: its {INFO_FILE} has no 'shard' (made without --shard).")
        opened.append((d, ds, shard))

    first_dir, first, first_shard = opened[0]
    count = first_shard["count"]
    ref = _settings(first.info)
    by_index: dict[int, Path] = {}
    for d, ds, shard in opened:
        if shard["count"] != count:
            raise DataFormatError(f"{d} is shard {shard['index']}/{shard['count']}, but {first_dir} is one of "
                                  f"{count}: shards of different splits cannot be merged.")
        settings = _settings(ds.info)
        for key in sorted(set(ref) | set(settings)):
            if settings.get(key) != ref.get(key):
                raise DataFormatError(f"{d} was generated with another '{key}' than {first_dir} "
                                      f"({settings.get(key)!r} vs {ref.get(key)!r}): not shards of one generation.")
        if shard["index"] in by_index:
            raise DataFormatError(f"Shard {shard['index']}/{count} is given twice ({by_index[shard['index']]} and "
                                  f"{d}): its scenes would be merged twice.")
        by_index[shard["index"]] = d
    absent_shards = [k for k in range(count) if k not in by_index]
    if absent_shards:
        raise DataFormatError(f"Shard{'s' if len(absent_shards) > 1 else ''} "
                              f"{', '.join(f'{k}/{count}' for k in absent_shards)} missing: give all {count} shard "
                              f"folders (got {', '.join(f'{k}/{count}' for k in sorted(by_index))}).")

    owner: dict[int, tuple[Path, bytes]] = {}
    lines: dict[int, list[bytes]] = {}
    for d, _ds, shard in opened:
        scenes, manifest = _committed_lines(d)
        for sid, raw in scenes:
            if not sid.isdigit():
                raise DataFormatError(f"{d}: scene id {sid!r} is not a scene index: not a generated shard.")
            i = int(sid)
            if i in owner:
                raise DataFormatError(f"Scene {sid} is in both {owner[i][0]} and {d}: duplicate scenes.")
            if i % count != shard["index"]:
                raise DataFormatError(f"{d} holds scene {sid}, which belongs to shard {i % count}/{count}, not "
                                      f"{shard['index']}/{count}: duplicate or misplaced scenes.")
            owner[i] = (d, raw)
            lines[i] = manifest.get(sid, [])
    requested = max(int(ds.info.get("scenes_requested") or 0) for _, ds, _ in opened)
    absent = [i for i in range(requested) if i not in owner]
    if absent:
        shards = sorted({i % count for i in absent})
        raise DataFormatError(f"Scene indices {format_indices(absent)} are absent (of 0-{requested - 1}); resume "
                              f"shard{'s' if len(shards) > 1 else ''} {', '.join(f'{k}/{count}' for k in shards)} "
                              "with the same command to finish them.")

    info = {k: v for k, v in first.info.items() if k not in (SHARD_KEY, "counts")}
    info["scenes_requested"] = requested
    counts = {"scenes": len(owner), "samples": 0, "samples_per_split": {s: 0 for s in SPLITS}, "grasps": 0}
    tmp = out.absolute().parent / f".{out.name}.merge-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    lock = None
    try:
        lock = lock_for_writing(tmp)  # the dataset's lock file, as every writer leaves one
        for sub in ("images", "depth", "seg"):
            (tmp / sub).mkdir(parents=True)
        scene_lines, manifest_lines = [], []
        for i in sorted(owner):
            d, raw = owner[i]
            rec = json.loads(raw)
            for key in ("image", "depth", "seg"):
                if rec.get(key):
                    _place(d / rec[key], tmp / rec[key])
            scene_lines.append(raw + b"\n")
            for m in lines[i]:
                manifest_lines.append(m + b"\n")
                sample = json.loads(m)
                counts["samples"] += 1
                counts["samples_per_split"][sample["split"]] += 1
                counts["grasps"] += len(sample["grasps"])
        _atomic_write_bytes(tmp / MANIFEST_FILE, b"".join(manifest_lines))
        _atomic_write_bytes(tmp / SCENES_FILE, b"".join(scene_lines))
        info["counts"] = counts
        _atomic_write_bytes(tmp / INFO_FILE, (json.dumps(info, indent=2) + "\n").encode())
        for sub in ("images", "depth", "seg", "."):
            _fsync_dir(tmp / sub)
        NativeDataset(tmp).validate()
        if out.is_dir():
            out.rmdir()  # empty (checked above): the rename below needs the name free
        os.rename(tmp, out)
        _fsync_dir(out.absolute().parent)
    finally:
        if lock is not None:
            lock.close()
        shutil.rmtree(tmp, ignore_errors=True)
    return {"out_dir": str(out.absolute()), "shards": count, "scenes": counts["scenes"],
            "samples": counts["samples"]}
