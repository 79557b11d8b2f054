import json

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lgdkit.data.native import (
    MANIFEST_FILE,
    SCENES_FILE,
    NativeDataset,
    NativeWriter,
    decode_seg,
    encode_seg,
)
from lgdkit.errors import DataFormatError, InputError

INFO = {"generator_version": "test", "seed": 3, "image_size": [48, 64],
        "category_split": {"base": ["mug"], "new": ["knife"]}, "heldout_templates": ["t9"]}


def make_scene(k: int, h: int = 48, w: int = 64):
    """A scene with a mug (body, handle) and a knife; the mug handle fills a known rectangle."""
    rng = np.random.default_rng(k)
    rgb = rng.integers(0, 255, (h, w, 3), dtype=np.uint8)
    depth = rng.random((h, w), dtype=np.float32)
    obj = -np.ones((h, w), np.int32)
    part = -np.ones((h, w), np.int32)
    obj[5:20, 5:20], part[5:20, 5:20] = 0, 0      # mug body
    obj[8:14, 20:26], part[8:14, 20:26] = 0, 1    # mug handle
    obj[30:40, 30:60], part[30:40, 30:60] = 1, -1  # knife, no named part here
    scene = {
        "scene_id": f"s{k:04d}",
        "camera": {"K": np.eye(3), "T_world_camera": np.eye(4), "width": w, "height": h},
        "objects": [
            {"id": 0, "category": "mug", "color": "red", "size_word": None, "parts": ["body", "handle"],
             "pose": [0, 0, 0, 0, 0, 0, 1]},
            {"id": 1, "category": "knife", "color": "blue", "size_word": None, "parts": ["blade", "handle"],
             "pose": [0.1, 0, 0, 0, 0, 0, 1]},
        ],
    }
    samples = [
        {"prompt": "grasp the red mug by its handle", "split": "base", "template": "t1",
         "target": {"object_id": 0, "category": "mug", "color": "red", "part": "handle"},
         "grasps": np.array([[23.0, 11.0, 8.0, 4.0, 0.5], [22.5, 10.0, 7.0, 3.0, -1.0]], np.float32)},
        {"prompt": "hand me the knife", "split": "new", "template": "t9",
         "target": {"object_id": 1, "category": "knife", "color": "blue", "part": None},
         "grasps": np.array([[45.0, 35.0, 12.0, 5.0, 1.2]], np.float32)},
    ]
    return scene, rgb, depth, encode_seg(obj, part), samples, (obj, part)


def write(root, n, **kw):
    with NativeWriter(root, INFO, **kw) as w:
        for k in range(n):
            scene, rgb, depth, seg, samples, _ = make_scene(k)
            w.write_scene(scene, rgb, depth, seg, samples)


def test_seg_encoding_round_trip():
    rng = np.random.default_rng(0)
    obj = rng.integers(-1, 200, (30, 30))
    part = np.where(obj < 0, -1, rng.integers(-1, 15, (30, 30)))
    o2, p2 = decode_seg(encode_seg(obj, part))
    assert np.array_equal(o2, obj) and np.array_equal(p2, part)
    assert encode_seg(np.array([[-1, 0, 2]]), np.array([[-1, 3, 0]])).tolist() == [[0, 19, 48]]


def test_round_trip(tmp_path):
    import cv2

    write(tmp_path / "ds", 3)
    ds = NativeDataset(tmp_path / "ds")
    assert len(ds) == 6 and len(ds.scenes) == 3
    assert ds.info["counts"] == {"scenes": 3, "samples": 6, "samples_per_split": {"base": 3, "new": 3},
                                 "grasps": 9}
    assert ds.heldout_templates == ["t9"] and ds.category_split["new"] == ["knife"]
    scene, rgb, depth, seg, samples, (obj, part) = make_scene(1)
    s = ds[2]
    assert s.id == "s0001_00" and s.scene_id == "s0001" and s.image.is_absolute()
    assert s.prompt == samples[0]["prompt"] and s.target.part == "handle" and s.target.color == "red"
    assert s.split == "base" and s.template == "t1"
    np.testing.assert_allclose(s.grasps, samples[0]["grasps"], atol=1e-4)
    assert s.grasps.dtype == np.float32 and s.grasps.shape == (2, 5)
    assert np.array_equal(cv2.imread(str(s.image))[..., ::-1], rgb)  # PNG is lossless
    assert np.array_equal(np.load(s.depth), depth)
    assert np.array_equal(ds.target_mask(s), (obj == 0) & (part == 1))
    knife = ds[3]
    assert np.array_equal(ds.target_mask(knife), obj == 1)  # whole object when part is null
    assert ds.index_of("s0002_01") == 5
    assert ds.validate() == {"scenes": 3, "samples": 6}


def test_resume_and_kill_safety(tmp_path):
    root = tmp_path / "ds"
    write(root, 2)
    # A killed run: the manifest lines of scene 2 and half of its scene line made it to disk.
    scene, rgb, depth, seg, samples, _ = make_scene(2)
    with open(root / MANIFEST_FILE, "a") as f:
        f.write(json.dumps({**samples[1], "id": "s0002_01", "image": "images/s0002.png", "depth": None,
                            "scene_id": "s0002", "grasps": samples[1]["grasps"].tolist()}) + "\n")
    with open(root / SCENES_FILE, "a") as f:
        f.write('{"scene_id": "s0002", "ima')
    ds = NativeDataset(root)  # the reader skips the unterminated line and the uncommitted samples
    assert len(ds) == 4 and set(ds.scenes) == {"s0000", "s0001"}
    with pytest.raises(DataFormatError, match=f"{SCENES_FILE} line 3: unterminated"):
        ds.validate()
    with NativeWriter(root, INFO) as w:  # resume: cleans up, then continues
        assert w.done_scene_ids() == {"s0000", "s0001"}
        w.write_scene(scene, rgb, depth, seg, samples)
    ds = NativeDataset(root)
    assert len(ds) == 6 and ds.validate()["scenes"] == 3
    assert ds.info["counts"]["samples"] == 6
    with pytest.raises(DataFormatError, match="different 'seed'"):
        NativeWriter(root, {**INFO, "seed": 4})
    with NativeWriter(root, INFO, resume=False) as w:
        assert w.done_scene_ids() == set()
    assert len(NativeDataset(root)) == 0


def test_validate_reports_first_bad_line(tmp_path):
    root = tmp_path / "ds"
    write(root, 3)
    lines = (root / MANIFEST_FILE).read_text().splitlines()
    bad = json.loads(lines[3])
    bad["grasps"][0] = bad["grasps"][0][:4]
    lines[3] = json.dumps(bad)
    bad2 = json.loads(lines[5])
    bad2["split"] = "seen"
    lines[5] = json.dumps(bad2)
    (root / MANIFEST_FILE).write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFormatError, match=r"manifest.jsonl line 4: grasps\[0\] must be a list of 5"):
        NativeDataset(root)
    lines[3] = "{not json"
    (root / MANIFEST_FILE).write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFormatError, match="manifest.jsonl line 4: not valid JSON"):
        NativeDataset(root)


def test_validate_cross_references(tmp_path):
    root = tmp_path / "ds"
    write(root, 2)
    lines = (root / MANIFEST_FILE).read_text().splitlines()
    bad = json.loads(lines[2])
    bad["target"]["part"] = "spout"
    lines[2] = json.dumps(bad)
    (root / MANIFEST_FILE).write_text("\n".join(lines) + "\n")
    with pytest.raises(DataFormatError, match="manifest.jsonl line 3: target.part 'spout'"):
        NativeDataset(root).validate()
    write(root, 2, resume=False)
    (root / "seg" / "s0001.png").unlink()
    with pytest.raises(DataFormatError, match="scenes.jsonl line 2: seg file seg/s0001.png does not exist"):
        NativeDataset(root).validate()


def test_writer_rejects_bad_samples(tmp_path):
    scene, rgb, depth, seg, samples, _ = make_scene(0)
    samples[0]["target"]["object_id"] = 7
    with NativeWriter(tmp_path / "ds", INFO) as w, pytest.raises(ValueError, match="object_id 7"):
        w.write_scene(scene, rgb, depth, seg, samples)
    assert len(NativeDataset(tmp_path / "ds")) == 0


CHILD = """
import sys
sys.path.insert(0, {tests!r})
from test_data_native import INFO, make_scene
from lgdkit.data.native import NativeWriter
with NativeWriter({root!r}, INFO) as w:
    for k in range(100000):
        if f"s{{k:04d}}" not in w.done_scene_ids():
            w.write_scene(*make_scene(k)[:5])
"""


def test_sigkill_mid_run_then_resume(tmp_path):
    import signal
    import subprocess
    import sys
    import time
    from pathlib import Path

    root = tmp_path / "ds"
    code = CHILD.format(tests=str(Path(__file__).parent), root=str(root))
    for round_ in range(2):  # kill twice at arbitrary moments, at least 3 new scenes in
        before = len(NativeDataset(root).scenes) if round_ else 0
        child = subprocess.Popen([sys.executable, "-c", code])
        deadline = time.time() + 30
        while time.time() < deadline:
            time.sleep(0.02)
            scenes = root / SCENES_FILE
            if scenes.exists() and scenes.read_bytes().count(b"\n") >= before + 3:
                break
        child.send_signal(signal.SIGKILL)
        child.wait()
        ds = NativeDataset(root)  # whatever the kill left, the reader sees whole scenes only
        assert len(ds.scenes) >= before + 3 and len(ds) == 2 * len(ds.scenes)
    with NativeWriter(root, INFO) as w:  # resume cleans up any half-written tail
        n = len(w.done_scene_ids())
        w.write_scene(*make_scene(n)[:5])
    ds = NativeDataset(root)
    assert ds.validate() == {"scenes": n + 1, "samples": 2 * (n + 1)}
    assert sorted(ds.scenes) == [f"s{k:04d}" for k in range(n + 1)]


# ------------------------------------------------------------------------------ paths stay inside the dataset
@pytest.fixture(scope="module")
def linked_root(tmp_path_factory):
    """A one-scene dataset with a symlink out of it (``images/out.png``, ``link/``) and one inside it (``in/``)."""
    base = tmp_path_factory.mktemp("linked")
    outside = base / "outside"
    outside.mkdir()
    (outside / "secret.png").write_bytes(b"x")
    root = base / "ds"
    write(root, 1)
    (root / "images" / "out.png").symlink_to(outside / "secret.png")
    (root / "link").symlink_to(outside, target_is_directory=True)
    (root / "in").symlink_to(root / "images", target_is_directory=True)
    return root


def leaves_root(parts: list[str]) -> bool:
    """Independent model of where a relative path leads: ``..`` above the root, or through a link out."""
    if parts and parts[0].startswith("/"):
        return True
    stack: list[str] = []
    for c in parts:
        if c == "..":
            if not stack:
                return True
            stack.pop()
        elif c in (".", ""):
            continue
        else:
            stack.append(c)
            if stack in (["link"], ["images", "out.png"], ["in", "out.png"]):
                return True
    return not stack  # the root itself is no file


def _with_path(root, key: str, value: str, where: str) -> None:
    name = SCENES_FILE if where == "scene" else MANIFEST_FILE
    lines = (root / name).read_text().splitlines()
    rec = json.loads(lines[0])
    rec[key] = value
    (root / name).write_text("\n".join([json.dumps(rec)] + lines[1:]) + "\n")


path_parts = st.lists(st.sampled_from(["images", "s0000.png", "..", ".", "link", "in", "out.png", "secret.png",
                                       "/etc", "depth", "x"]), min_size=1, max_size=6)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(parts=path_parts, key_where=st.sampled_from([("image", "scene"), ("seg", "scene"), ("depth", "scene"),
                                                     ("image", "manifest"), ("depth", "manifest")]))
def test_any_path_leading_out_of_the_dataset_is_refused(linked_root, parts, key_where):
    key, where = key_where
    backup = {n: (linked_root / n).read_bytes() for n in (SCENES_FILE, MANIFEST_FILE)}
    try:
        _with_path(linked_root, key, "/".join(parts), where)
        if leaves_root(parts):
            with pytest.raises(DataFormatError, match=f"'{key}' path .* leads outside the dataset folder"):
                NativeDataset(linked_root)
        else:
            NativeDataset(linked_root)
    finally:
        for n, data in backup.items():
            (linked_root / n).write_bytes(data)


@pytest.mark.parametrize("value", ["/etc/passwd", "../../etc/passwd", "images/out.png", "link/secret.png"])
def test_absolute_dotdot_and_symlinked_paths_are_refused_before_show(linked_root, value, tmp_path):
    from lgdkit.data.inspect import show_sample

    backup = (linked_root / MANIFEST_FILE).read_bytes()
    try:
        _with_path(linked_root, "image", value, "manifest")
        with pytest.raises(DataFormatError, match="leads outside the dataset folder"):
            show_sample(linked_root, index=0, out=tmp_path / "s.png")
    finally:
        (linked_root / MANIFEST_FILE).write_bytes(backup)


# ------------------------------------------------------------------------------ one writer, our folders only
def test_a_second_writer_is_refused_while_the_first_holds_the_lock(tmp_path):
    root = tmp_path / "ds"
    with NativeWriter(root, INFO) as w:
        w.write_scene(*make_scene(0)[:5])
        with pytest.raises(InputError, match="being written by another lgdkit process"):
            NativeWriter(root, INFO)
        with pytest.raises(InputError, match="being written"):
            NativeWriter(root, INFO, resume=False)  # would have emptied the index files under the writer
    with NativeWriter(root, INFO) as w:  # released by close()
        w.write_scene(*make_scene(1)[:5])
    assert NativeDataset(root).validate() == {"scenes": 2, "samples": 4}


HOLDER = """
import sys, time
sys.path.insert(0, {tests!r})
from test_data_native import INFO
from lgdkit.data.native import NativeWriter
w = NativeWriter({root!r}, INFO)
print("locked", flush=True)
time.sleep(60)
"""


def test_the_lock_goes_with_a_killed_writer(tmp_path):
    import signal
    import subprocess
    import sys
    from pathlib import Path

    root = tmp_path / "ds"
    child = subprocess.Popen([sys.executable, "-c", HOLDER.format(tests=str(Path(__file__).parent), root=str(root))],
                             stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "locked"
        with pytest.raises(InputError, match="being written by another lgdkit process"):
            NativeWriter(root, INFO)
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait()
    with NativeWriter(root, INFO) as w:  # the kernel dropped the dead writer's lock
        w.write_scene(*make_scene(0)[:5])


@pytest.mark.parametrize("setup, message", [
    (lambda r: (r / "info.json").write_text('{"name": "my project", "version": 3}'), "not an lgdkit dataset's"),
    (lambda r: (r / "info.json").write_text("not json"), "not an lgdkit dataset's"),
    (lambda r: (r / "thesis.tex").write_text("years of work"), "not an lgdkit dataset"),
])
def test_a_folder_that_is_not_an_lgdkit_dataset_is_refused_untouched(tmp_path, setup, message):
    root = tmp_path / "mine"
    root.mkdir()
    setup(root)
    before = {p.name: p.read_bytes() for p in root.iterdir()}
    with pytest.raises(InputError, match=message):
        NativeWriter(root, INFO)
    after = {p.name: p.read_bytes() for p in root.iterdir() if p.name != ".lgdkit-write.lock"}
    assert after == before


def test_a_file_as_the_dataset_folder_is_one_line(tmp_path):
    (tmp_path / "afile").write_text("x")
    with pytest.raises(InputError, match="is a file"):
        NativeWriter(tmp_path / "afile", INFO)
    with pytest.raises(InputError, match="cannot create the dataset folder"):
        NativeWriter(tmp_path / "afile" / "ds", INFO)
