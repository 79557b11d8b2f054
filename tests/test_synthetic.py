"""The synthetic data engine (lgdkit.data.synthetic): labels vs masks, prompts, determinism, resumption."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from lgdkit.data.native import NativeDataset, decode_seg, read_seg
from lgdkit.data.synthetic import GENERATOR_VERSION, SynthConfig, generate_dataset
from lgdkit.scene import CATEGORIES, HELDOUT_TEMPLATES, TEMPLATES, SceneSpec, default_split, label_grasps
from lgdkit.scene.prompts import resolve_reference

SEED = 3


def _files(root: Path) -> dict:
    return {str(p.relative_to(root)): p.read_bytes() for p in sorted(root.rglob("*"))
            if p.is_file() and p.name != "info.json"}


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("synth") / "ref"
    summary = generate_dataset(out, 4, seed=SEED, workers=1, progress=False)
    assert summary["scenes_written"] == 4 and summary["samples_total"] >= 6
    return out


def test_info_json_records_version_seed_split_and_heldout_templates(reference):
    info = json.loads((reference / "info.json").read_text())
    assert info["generator_version"] == GENERATOR_VERSION and info["seed"] == SEED
    assert info["image_size"] == 224 and info["style"] == "randomized"
    assert info["category_split"] == default_split()
    assert info["heldout_templates"] == sorted(HELDOUT_TEMPLATES)
    assert set(info["templates"]) == set(TEMPLATES) | set(HELDOUT_TEMPLATES)


def test_labels_lie_on_the_target_part_and_prompts_name_one_object(reference):
    ds = NativeDataset(reference)
    ds.validate()
    split = default_split()
    assert len(ds) >= 6
    for i in range(len(ds)):
        s = ds[i]
        scene = ds.scenes[s.scene_id]
        spec = SceneSpec.from_dict(scene["spec"])
        assert resolve_reference(s.prompt, spec, s.target.category) == [s.target.object_id], s.prompt
        assert s.split == ("base" if s.target.category in split["base"] else "new")
        assert s.target.part in CATEGORIES[s.target.category].parts
        assert SynthConfig().min_grasps <= len(s.grasps) <= 50
        mask = ds.target_mask(s)
        ix, iy = np.floor(s.grasps[:, 0]).astype(int), np.floor(s.grasps[:, 1]).astype(int)
        assert mask[iy, ix].all(), "a ground-truth centre outside the target part"
        if s.extra["level"] == "object":
            assert s.target.part == CATEGORIES[s.target.category].grasp_part


def test_contacts_found_on_rendered_masks_are_on_the_part_boundary(reference):
    ds = NativeDataset(reference)
    checked = 0
    for i in range(min(len(ds), 6)):
        s = ds[i]
        obj, _ = decode_seg(read_seg(s.seg))
        part = ds.target_mask(s)
        lab = label_grasps(part, obj == s.target.object_id, obj < 0, np.random.default_rng(i))
        pad = np.pad(part, 1)
        for c in lab.contacts.reshape(-1, 2):
            ix, iy = int(np.floor(c[0])), int(np.floor(c[1]))
            win = pad[iy:iy + 3, ix:ix + 3]  # 3x3 neighbourhood of the contact pixel
            assert win.any() and not win.all(), "a contact away from the part boundary"
            checked += 1
    assert checked >= 20


def test_same_dataset_with_two_workers_and_after_resuming(reference, tmp_path):
    out = tmp_path / "two"
    first = generate_dataset(out, 2, seed=SEED, workers=2, progress=False)
    assert first["scenes_written"] == 2
    before = {p: (out / p).stat().st_mtime_ns for p in _files(out) if p.startswith("images/")}
    second = generate_dataset(out, 4, seed=SEED, workers=2, progress=False)
    assert second["scenes_written"] == 2 and second["scenes_total"] == 4
    assert {p: (out / p).stat().st_mtime_ns for p in before} == before  # the first scenes are untouched
    assert _files(out) == _files(reference)  # byte-identical: images, depth, seg, both index files
    again = generate_dataset(out, 4, seed=SEED, workers=1, progress=False)
    assert again["scenes_written"] == 0


def test_a_killed_run_resumes_into_the_same_dataset(reference, tmp_path):
    out = tmp_path / "killed"
    code = (f"from lgdkit.data.synthetic import generate_dataset; "
            f"generate_dataset({str(out)!r}, 200, seed={SEED}, workers=1, progress=False)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})
    scenes = out / "scenes.jsonl"
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and (not scenes.exists() or scenes.read_bytes().count(b"\n") < 1):
            time.sleep(0.05)
        time.sleep(0.15)  # usually mid-way through a later scene
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    n_done = scenes.read_bytes().count(b"\n")
    assert 1 <= n_done < 200
    NativeDataset(out)  # readable as it was left
    generate_dataset(out, max(n_done, 4), seed=SEED, workers=1, progress=False)
    ds = NativeDataset(out)
    ds.validate()
    ref = {json.loads(line)["scene_id"]: line for line in (reference / "scenes.jsonl").read_text().splitlines()}
    got = {json.loads(line)["scene_id"]: line for line in scenes.read_text().splitlines()}
    assert set(ref) <= set(got)
    for sid, line in ref.items():
        assert got[sid] == line


def test_split_restricts_targets_to_unseen_categories(tmp_path):
    summary = generate_dataset(tmp_path / "new", 2, seed=1, workers=1, split="new", style="plain",
                               progress=False)
    ds = NativeDataset(tmp_path / "new")
    assert summary["samples_total"] == len(ds) >= 1
    new = set(default_split()["new"])
    assert all(ds[i].split == "new" and ds[i].target.category in new for i in range(len(ds)))


def test_distractors_all_puts_unprompted_unseen_objects_into_base_scenes(tmp_path):
    new = set(default_split()["new"])
    cats = {}
    for distractors in ("split", "all"):
        out = tmp_path / distractors
        generate_dataset(out, 6, seed=7, workers=1, split="base", style="plain", distractors=distractors,
                         progress=False)
        ds = NativeDataset(out)
        assert len(ds) >= 1 and all(ds[i].split == "base" and ds[i].target.category not in new
                                    for i in range(len(ds)))
        scenes = [json.loads(line) for line in (out / "scenes.jsonl").read_text().splitlines()]
        cats[distractors] = [{o["category"] for o in s["objects"]} for s in scenes]
        assert all(c - new for c in cats[distractors])  # every scene has something a prompt may target
        assert json.loads((out / "info.json").read_text())["config"]["distractors"] == distractors
    assert not any(c & new for c in cats["split"])
    assert any(c & new for c in cats["all"])


def test_a_dataset_from_before_a_setting_existed_resumes_with_its_default(reference, tmp_path):
    out = tmp_path / "old"
    generate_dataset(out, 2, seed=SEED, workers=1, progress=False)
    info = json.loads((out / "info.json").read_text())
    del info["config"]["distractors"]  # as written before the setting existed
    (out / "info.json").write_text(json.dumps(info))
    with pytest.raises(Exception, match="different 'config'"):
        generate_dataset(out, 4, seed=SEED, workers=1, progress=False, distractors="all")
    generate_dataset(out, 4, seed=SEED, workers=1, progress=False)
    assert _files(out) == _files(reference)
    assert json.loads((out / "info.json").read_text())["config"]["distractors"] == "split"


def test_lift_rate_replays_the_labels_of_generated_scenes(reference):
    from lgdkit.data.synthetic import measure_lift_rate

    n_first = sum(1 for line in (reference / "manifest.jsonl").read_text().splitlines()
                  if json.loads(line)["scene_id"] == "0000000")
    result = measure_lift_rate(1, seed=SEED, grasps_per_sample=1)
    assert result["trials"] == n_first >= 1
    assert result["lift_rate"] >= 0.5  # deterministic; labels of this scene mostly lift (0.83 over 30 scenes)


def test_bad_settings_are_input_errors(tmp_path):
    from lgdkit.data.synthetic import SynthConfig
    from lgdkit.errors import InputError

    for kwargs in ({"split": "seen"}, {"style": "fancy"}, {"workers": 0}, {"distractors": "some"},
                   {"config": SynthConfig(category_split={"base": ["mug"], "new": ["unicorn"]})},
                   {"split": "new", "config": SynthConfig(category_split={"base": ["mug"], "new": []})}):
        with pytest.raises(InputError):
            generate_dataset(tmp_path / "bad", 1, progress=False, **kwargs)


def test_objects_sets_how_many_objects_a_scene_holds_and_is_checked(tmp_path, capsys):
    import json

    from lgdkit.cli import main
    from lgdkit.data.synthetic import MAX_OBJECTS

    assert main(["data", "generate", str(tmp_path / "c"), "--scenes", "4", "--seed", "3", "--objects", "5", "8",
                 "--quiet"]) == 0
    counts = [len(json.loads(line)["objects"]) for line in (tmp_path / "c" / "scenes.jsonl").read_text().splitlines()]
    assert len(counts) == 4 and all(c <= 8 for c in counts) and sum(counts) / 4 >= 4.5  # (1-8 averages 4.5)
    info = json.loads((tmp_path / "c" / "info.json").read_text())
    assert info["config"]["n_objects"] == [5, 8]
    capsys.readouterr()
    for bad in (["0", "3"], ["4", "2"], ["1", str(MAX_OBJECTS + 1)]):
        assert main(["data", "generate", str(tmp_path / "bad"), "--scenes", "1", "--objects", *bad]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "n_objects" in err[0], err
    assert not (tmp_path / "bad").exists()


def test_output_and_size_are_checked_before_any_work(tmp_path, capsys):
    from lgdkit.cli import main

    (tmp_path / "afile").write_text("mine")
    t0 = time.perf_counter()
    for argv, message in ((["afile", "--scenes", "2"], "is a file"),
                          (["afile/sub", "--scenes", "2"], "cannot create the dataset folder"),
                          (["big", "--scenes", "2", "--size", "100000"], "32 to 2048"),
                          (["tiny", "--scenes", "2", "--size", "8"], "32 to 2048")):
        assert main(["data", "generate", str(tmp_path / argv[0])] + argv[1:]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and "\n" not in err
    assert time.perf_counter() - t0 < 5
    assert (tmp_path / "afile").read_text() == "mine" and not (tmp_path / "big").exists()


def test_two_generates_into_one_folder_the_second_is_refused(tmp_path, capsys):
    from lgdkit.cli import main

    out = tmp_path / "ds"
    code = (f"from lgdkit.data.synthetic import generate_dataset; "
            f"generate_dataset({str(out)!r}, 200, seed={SEED}, workers=1, progress=False)")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                            env={**os.environ, "OMP_NUM_THREADS": "1"})
    try:
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not (out / "info.json").exists():
            time.sleep(0.05)
        assert main(["data", "generate", str(out), "--scenes", "3", "--seed", str(SEED)]) == 2
        err = capsys.readouterr().err.strip()
        assert "being written by another lgdkit process" in err and "\n" not in err
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    generate_dataset(out, 3, seed=SEED, workers=1, progress=False)  # the lock went with the killed writer
    assert NativeDataset(out).validate()["scenes"] >= 3
