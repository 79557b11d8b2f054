import math
import os
import pickle
import re
import time

import cv2
import numpy as np
import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from lgdkit.data.formats import detect_format, open_dataset
from lgdkit.data.safe_load import load_npy, load_pickle_restricted, load_tensor_file
from lgdkit.errors import DataFormatError, InputError
from lgdkit.geometry import from_grasp_anything, from_jacquard, grasp_corners


class RunsCode:
    """A pickle payload that runs a shell command when unpickled."""

    def __init__(self, marker):
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def dump(path, obj):
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(pickle.dumps(obj))


def write_image(path, h, w, value=128):
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.full((h, w, 3), value, np.uint8))


def make_grasp_anything(root, with_split=True):
    """Two scenes; scene 'aa' names an apple and a knife; labels rows are (quality, x, y, w, h, theta_deg)."""
    for scene in ("aa", "bb"):
        write_image(root / "image" / f"{scene}.jpg", 416, 416)
    dump(root / "scene_description" / "aa.pkl", ("An apple and a knife on a table.", ["apple", "knife"]))
    dump(root / "scene_description" / "bb.pkl", ("A mug.", ["mug"]))
    labels = root / "grasp_label_positive"
    labels.mkdir(parents=True)
    torch.save(torch.tensor([[0.9, 100.0, 120.0, 40.0, 20.0, 30.0], [0.5, 10, 20, 30, 10, -90]]), labels / "aa_0.pt")
    torch.save(torch.tensor([[0.8, 300.0, 200.0, 60.0, 25.0, 0.0]]), labels / "aa_1.pt")
    torch.save(torch.zeros((0, 6)), labels / "bb_0.pt")
    mask = np.zeros((416, 416), np.uint8)
    mask[100:140, 80:120] = 1
    (root / "mask").mkdir()
    np.save(root / "mask" / "aa_0.npy", mask)
    if with_split:
        dump(root / "split" / "test" / "unseen.obj", ["aa_1"])
        dump(root / "split" / "test" / "seen.obj", ["aa_0", "bb_0"])
        dump(root / "split" / "grasp-anything" / "train" / "seen.obj", ["aa_0"])  # deeper, as officially


def test_grasp_anything(tmp_path):
    root = tmp_path / "grasp-anything"
    make_grasp_anything(root)
    assert detect_format(root) == "grasp-anything"
    ds = open_dataset(root)
    assert len(ds) == 3 and [ds.sample_id(i) for i in range(3)] == ["aa_0", "aa_1", "bb_0"]
    s = ds[0]
    assert s.prompt == "apple" and s.target.category == "apple" and s.split == "base"
    assert s.image == root / "image" / "aa.jpg" and s.image.is_absolute()
    # The angle convention is geometry's (tested there); the reader must apply it to the file's rows.
    rows = [[0.9, 100.0, 120.0, 40.0, 20.0, 30.0], [0.5, 10, 20, 30, 10, -90]]
    np.testing.assert_allclose(s.grasps, from_grasp_anything(rows), atol=1e-6)
    np.testing.assert_allclose(s.grasps[0, :4], [100, 120, 40, 20])
    assert abs(s.grasps[0, 4]) == pytest.approx(math.pi / 6) and s.grasps[1, 4] == pytest.approx(-math.pi / 2)
    assert ds.target_mask(s).sum() == 40 * 40
    assert ds[1].split == "new" and ds[1].prompt == "knife" and ds.target_mask(ds[1]) is None
    assert ds[2].grasps.shape == (0, 5)
    assert ds.index_of("bb_0") == 2
    with pytest.raises(InputError, match="no sample with id"):
        ds.index_of("zz_0")
    train = open_dataset(root, subset="train")
    assert [train.sample_id(i) for i in range(len(train))] == ["aa_0"]
    test = open_dataset(root, subset="test")
    assert len(test) == 3 and test[1].split == "new"
    with pytest.raises(DataFormatError, match="no split folder 'val'"):
        open_dataset(root, subset="val")


def test_grasp_anything_pp_with_base_images_beside_it(tmp_path):
    base = tmp_path / "grasp-anything"
    make_grasp_anything(base)
    pp = tmp_path / "grasp-anything++"
    dump(pp / "grasp_instructions" / "aa_0_0.pkl", "Lift apple by its skin.")
    dump(pp / "grasp_instructions" / "aa_1_1.pkl", "Grasp the knife by the handle")
    dump(pp / "grasp_instructions" / "bb_0_0.pkl", "Pick up the mug.")
    dump(pp / "grasp_instructions" / "bb_0_1.pkl", "A label file is missing for this one.")
    labels = pp / "positive_grasp"  # the official code's folder name
    labels.mkdir()
    for key in ("aa_0_0", "aa_1_1", "bb_0_0"):
        torch.save(torch.tensor([[1.0, 200.0, 210.0, 50.0, 20.0, -45.0]]), labels / f"{key}.pt")
    (pp / "part_mask").mkdir()
    np.save(pp / "part_mask" / "aa_1_1.npy", np.ones((416, 416), np.uint8))
    assert detect_format(pp) == "grasp-anything++"
    ds = open_dataset(pp)
    assert len(ds) == 3 and ds.images_root == base
    a, k, m = ds[0], ds[1], ds[2]
    assert a.prompt == "Lift apple by its skin." and a.target.part == "skin" and a.target.category == "apple"
    assert k.target.part == "handle" and k.target.category == "knife" and k.split == "new"
    assert m.target.part is None and m.split == "base" and m.image == base / "image" / "bb.jpg"
    np.testing.assert_allclose(a.grasps, from_grasp_anything([[1.0, 200.0, 210.0, 50.0, 20.0, -45.0]]))
    assert ds.target_mask(k).all() and ds.target_mask(a) is None
    with pytest.raises(DataFormatError, match="no image/ and scene descriptions"):
        open_dataset(pp, images_root=tmp_path)
    (tmp_path / "hidden").mkdir()
    base.rename(tmp_path / "hidden" / "ga")
    with pytest.raises(DataFormatError, match="needs the base Grasp-Anything images"):
        open_dataset(pp)
    assert len(open_dataset(pp, images_root=tmp_path / "hidden" / "ga")) == 3


def test_malicious_pickle_is_refused(tmp_path):
    marker = tmp_path / "pwned"
    bad = tmp_path / "evil.pkl"
    bad.write_bytes(pickle.dumps(RunsCode(marker)))
    with pytest.raises(DataFormatError, match=r"refused to load .*evil\.pkl.*refers to posix\.system"):
        load_pickle_restricted(bad)
    assert not marker.exists()
    # ... also inside a dataset: the reader refuses it with the file's name.
    root = tmp_path / "ga"
    make_grasp_anything(root, with_split=False)
    (root / "scene_description" / "aa.pkl").write_bytes(pickle.dumps(RunsCode(marker)))
    with pytest.raises(DataFormatError, match="aa.pkl"):
        open_dataset(root)[0]
    assert not marker.exists()
    # Non-plain objects that run no code are refused too; plain data loads.
    dump(tmp_path / "set.pkl", {1, 2})
    with pytest.raises(DataFormatError, match="set.pkl"):
        load_pickle_restricted(tmp_path / "set.pkl")
    dump(tmp_path / "ok.pkl", ("text", ["a", "b"], {"k": [1, 2.5, None, True]}))
    assert load_pickle_restricted(tmp_path / "ok.pkl") == ("text", ["a", "b"], {"k": [1, 2.5, None, True]})
    (tmp_path / "junk.pkl").write_bytes(b"\x80\x04junk")
    with pytest.raises(DataFormatError, match="junk.pkl is not a readable pickle"):
        load_pickle_restricted(tmp_path / "junk.pkl")


def test_malicious_tensor_file_is_refused(tmp_path):
    marker = tmp_path / "pwned"
    bad = tmp_path / "evil.pt"
    torch.save({"grasps": torch.zeros(2, 6), "payload": RunsCode(marker)}, bad)
    with pytest.raises(DataFormatError, match=r"refused to load .*evil\.pt"):
        load_tensor_file(bad)
    assert not marker.exists()
    torch.save(torch.ones(3, 6), tmp_path / "ok.pt")
    assert load_tensor_file(tmp_path / "ok.pt").shape == (3, 6)
    np.save(tmp_path / "obj.npy", np.array([{"a": 1}], dtype=object))
    with pytest.raises(DataFormatError, match="obj.npy"):
        load_npy(tmp_path / "obj.npy")


def test_cornell_skips_nan_rectangles(tmp_path):
    folder = tmp_path / "cornell" / "01"
    write_image(folder / "pcd0100r.png", 480, 640)
    g = np.array([[320.0, 240.0, 60.0, 20.0, 0.3], [100.0, 80.0, 40.0, 15.0, -1.0]])
    corners = grasp_corners(g)
    lines = [f"{x:.3f} {y:.3f}" for x, y in corners[0]]
    lines += ["NaN NaN"] + [f"{x:.3f} {y:.3f}" for x, y in corners[1][1:]]  # a rectangle with a NaN corner
    lines += [f"{x:.3f} {y:.3f}" for x, y in corners[1]]
    (folder / "pcd0100cpos.txt").write_text("\n".join(lines) + "\n")
    write_image(folder / "pcd0101r.png", 480, 640)
    (folder / "pcd0101cpos.txt").write_text("1 2\n3 4\nfive 6\n7 8\n")
    root = tmp_path / "cornell"
    assert detect_format(root) == "cornell"
    ds = open_dataset(root)
    assert len(ds) == 2
    s = ds[0]
    assert s.id == "pcd0100" and s.prompt == "" and s.split == "base" and s.depth is None
    np.testing.assert_allclose(s.grasps, g, atol=2e-3)
    with pytest.raises(DataFormatError, match="pcd0101cpos.txt line 3"):
        ds[1]


def test_jacquard(tmp_path):
    folder = tmp_path / "jacquard" / "Jacquard_Dataset_0" / "1a2b"
    write_image(folder / "0_1a2b_RGB.png", 1024, 1024)
    (folder / "0_1a2b_grasps.txt").write_text("512.5;400.0;-30.0;80.0;20\n512.5;400.0;90;80.0;40\n")
    mask = np.zeros((1024, 1024), np.uint8)
    mask[300:500, 400:600] = 255
    cv2.imwrite(str(folder / "0_1a2b_mask.png"), mask)
    root = tmp_path / "jacquard"
    assert detect_format(root) == "jacquard"
    ds = open_dataset(root)
    s = ds[0]
    assert len(ds) == 1 and s.id == "0_1a2b" and s.prompt == "" and s.split == "base"
    np.testing.assert_allclose(s.grasps, from_jacquard([[512.5, 400, -30, 80, 20], [512.5, 400, 90, 80, 40]]))
    np.testing.assert_allclose(s.grasps[:, :4], [[512.5, 400, 80, 20], [512.5, 400, 80, 40]])
    assert ds.target_mask(s).sum() == 200 * 200


def test_unknown_layout_and_missing_path(tmp_path):
    (tmp_path / "stuff").mkdir()
    (tmp_path / "stuff" / "readme.txt").write_text("hi")
    with pytest.raises(DataFormatError, match="not a dataset lgdkit knows"):
        open_dataset(tmp_path / "stuff")
    with pytest.raises(InputError, match="does not exist"):
        open_dataset(tmp_path / "missing")
    with pytest.raises(DataFormatError, match="not a Grasp-Anything directory"):
        open_dataset(tmp_path / "stuff", format="grasp-anything")


# ------------------------------------------------------------------------------ readers with bounded time
def test_shared_reference_pickle_is_checked_in_linear_time(tmp_path, deadline):
    x = "leaf"
    for _ in range(60):  # 2^60 paths through a few hundred bytes
        x = [x, x]
    dump(tmp_path / "shared.pkl", x)
    assert (tmp_path / "shared.pkl").stat().st_size < 1000
    t0 = time.perf_counter()
    with deadline(10):
        obj = load_pickle_restricted(tmp_path / "shared.pkl")
    assert time.perf_counter() - t0 < 1.0 and obj[0] is obj[1]
    for _ in range(60):  # 120 levels: too deep, however it is shared
        x = [x, x]
    dump(tmp_path / "deep.pkl", x)
    t0 = time.perf_counter()
    with deadline(10), pytest.raises(DataFormatError, match="nests too deeply"):
        load_pickle_restricted(tmp_path / "deep.pkl")
    assert time.perf_counter() - t0 < 1.0
    loop = []
    loop.append(loop)
    dump(tmp_path / "loop.pkl", loop)
    with pytest.raises(DataFormatError, match="holds itself"):
        load_pickle_restricted(tmp_path / "loop.pkl")


plain = st.recursive(st.none() | st.booleans() | st.integers() | st.text(max_size=3),
                     lambda inner: st.lists(inner, max_size=3) | st.tuples(inner, inner)
                     | st.dictionaries(st.text(max_size=2), inner, max_size=3), max_leaves=20)


@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(obj=plain, bad=st.sampled_from([None, {1, 2}, b"bytes", 1j]), share=st.booleans())
def test_restricted_pickle_keeps_plain_data_and_refuses_anything_else(tmp_path, obj, bad, share):
    wrapped = [obj, obj] if share else obj
    dump(tmp_path / "p.pkl", wrapped)
    assert load_pickle_restricted(tmp_path / "p.pkl") == wrapped
    if bad is not None:
        dump(tmp_path / "b.pkl", [obj, {"k": [bad]}])
        with pytest.raises(DataFormatError, match="refused|holds a"):
            load_pickle_restricted(tmp_path / "b.pkl")


OLD_PART_RE = re.compile(r"\bby (?:its|the|their) ([a-z][a-z \-]*?)\s*[.!]?\s*$", re.IGNORECASE)


@settings(max_examples=500, deadline=None)
@given(st.lists(st.sampled_from(["by", " ", "its", "the", "their", "handle", "a", "-", ".", "!", "#", "\t", "K",
                                 "Lift", "x_", "3"]), max_size=14).map("".join))
def test_instruction_part_matches_the_old_rule_on_ordinary_text(text):
    from lgdkit.data.grasp_anything import instruction_part

    m = OLD_PART_RE.search(text.strip())
    assert instruction_part(text) == (m.group(1).lower() if m else None)


@pytest.mark.parametrize("text", ["Lift apple by its a" + " " * 20_000 + "#", "by its a " * 5000 + "#",
                                  "by the " + "a-" * 20_000 + "!", "by its " * 10_000])
def test_instruction_part_is_linear_on_adversarial_text(text, deadline):
    from lgdkit.data.grasp_anything import instruction_part

    t0 = time.perf_counter()
    with deadline(10):
        instruction_part(text)
    assert time.perf_counter() - t0 < 0.1


def test_cornell_drops_degenerate_rectangles(tmp_path):
    folder = tmp_path / "cornell" / "01"
    write_image(folder / "pcd0100r.png", 480, 640)
    g = np.array([[320.0, 240.0, 60.0, 20.0, 0.3]])
    lines = [f"{x:.3f} {y:.3f}" for x, y in grasp_corners(g)[0]]
    lines += ["100 80"] * 4  # four equal corners: w = h = 0
    lines += ["100 80", "140 80", "140 80", "100 80"]  # zero jaw size
    (folder / "pcd0100cpos.txt").write_text("\n".join(lines) + "\n")
    s = open_dataset(tmp_path / "cornell")[0]
    np.testing.assert_allclose(s.grasps, g, atol=2e-3)


def test_jacquard_mask_and_calibration_images_go_through_the_pixel_cap(tmp_path):
    """Masks and calibration images are read like every image: header first, one line over the cap (issue 16)."""
    import struct
    import zlib

    from lgdkit.calibration import calibrate_camera
    from lgdkit.errors import InputError

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)

    huge = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", 50000, 50000, 8, 0, 0, 0, 0)) + \
        chunk(b"IDAT", b"") + chunk(b"IEND", b"")
    folder = tmp_path / "jacquard" / "obj"
    write_image(folder / "0_obj_RGB.png", 64, 64)
    (folder / "0_obj_grasps.txt").write_text("32;32;0;20;8\n")
    (folder / "0_obj_mask.png").write_bytes(huge)
    ds = open_dataset(tmp_path / "jacquard")
    with pytest.raises(InputError, match="50000x50000"):
        ds.target_mask(ds[0])
    (tmp_path / "views").mkdir()
    (tmp_path / "views" / "view0.png").write_bytes(huge)
    with pytest.raises(InputError, match="50000x50000"):
        calibrate_camera(tmp_path / "views")
