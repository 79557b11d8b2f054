"""scripts/real_mosaic.py: four real images of four different objects per mosaic, each sample's grasps moved
with its image, the segmentation marking whole quadrants, every image a target once per round."""

import importlib.util
import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from lgdkit.data.formats import open_dataset
from lgdkit.data.native import decode_seg, read_seg
from lgdkit.geometry import grasp_corners
from lgdkit.imageio import read_image

_spec = importlib.util.spec_from_file_location(
    "real_mosaic", Path(__file__).resolve().parent.parent / "scripts" / "real_mosaic.py")
real_mosaic = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(real_mosaic)

NAMES = {"pcd0100": "mug", "pcd0101": "remote control", "pcd0102": "shoe", "pcd0103": "mug",
         "pcd0104": "banana", "pcd0105": "sunglasses"}


def _cornell(root: Path, size: int) -> dict:
    """A Cornell-format folder: one image per name (a distinct flat colour each), two grasps each."""
    rng = np.random.default_rng(0)
    grasps = {}
    (root / "01").mkdir(parents=True)
    for k, sid in enumerate(NAMES):
        rgb = np.full((size, size, 3), 40 * k + 10, np.uint8)
        cv2.imwrite(str(root / "01" / f"{sid}r.png"), rgb)
        g = np.column_stack([rng.uniform(40, size - 40, (2, 2)), [30.0, 40.0], [10.0, 12.0], [0.3, -1.0]])
        grasps[sid] = g
        lines = [f"{x:.3f} {y:.3f}" for rect in grasp_corners(g) for x, y in rect]
        (root / "01" / f"{sid}cpos.txt").write_text("\n".join(lines) + "\n")
    (root / "prompts.json").write_text(json.dumps({"template": "grasp the {object}", "objects": NAMES}))
    return grasps


@pytest.mark.parametrize("size", [224, 448])
def test_mosaics_move_each_image_and_its_grasps_into_its_quadrant(tmp_path, size):
    grasps = _cornell(tmp_path / "real", size)
    split_from = tmp_path / "train"
    split_from.mkdir()
    (split_from / "info.json").write_text(json.dumps({"category_split": {"base": ["mug", "shoe"], "new": []}}))
    out = tmp_path / "mosaic"
    assert real_mosaic.main([str(tmp_path / "real"), str(out), "--format", "cornell",
                             "--split-from", str(split_from), "--rounds", "3"]) == 0
    ds = open_dataset(out)
    ds.validate()
    Q = real_mosaic.QUADRANT
    scale = Q / size
    per_round: dict = {}
    for i in range(len(ds)):
        s = ds[i]
        scene = ds.scenes[s.scene_id]
        names = [o["category"] for o in scene["objects"]]
        assert len(set(names)) == 4  # four different objects
        obj = decode_seg(read_seg(ds.root / scene["seg"]))[0]
        k = s.target.object_id
        ox, oy = (k % 2) * Q, (k // 2) * Q
        assert (obj[oy:oy + Q, ox:ox + Q] == k).all()
        src = s.extra["source_sample"]
        assert s.prompt == f"grasp the {NAMES[src]}" and s.target.category == NAMES[src]
        assert s.split == ("base" if NAMES[src] in ("mug", "shoe") else "new")
        want = grasps[src].copy()
        want[:, :4] *= scale
        want[:, 0] += ox
        want[:, 1] += oy
        np.testing.assert_allclose(np.sort(s.grasps, 0), np.sort(want, 0), atol=0.02)
        # the grasps' centres lie on the target's quadrant, and its pixels are the source image's
        for x, y in s.grasps[:, :2]:
            assert obj[int(y), int(x)] == k
        tile = read_image(s.image)[oy:oy + Q, ox:ox + Q]
        assert np.abs(tile.astype(int) - 40 * list(NAMES).index(src) - 10).max() <= 1
        per_round.setdefault(s.scene_id.split("_")[0], []).append(src)
    assert len(per_round) == 3
    for srcs in per_round.values():  # six images, two named "mug": one group of four per round
        assert len(srcs) == 4 and len(set(srcs)) == 4


def test_bad_input_is_one_line(tmp_path):
    _cornell(tmp_path / "real", 224)
    (tmp_path / "train").mkdir()
    (tmp_path / "train" / "info.json").write_text(json.dumps({"category_split": {"base": ["mug"], "new": []}}))
    with pytest.raises(SystemExit, match="category_split"):
        real_mosaic.main([str(tmp_path / "real"), str(tmp_path / "out"), "--format", "cornell",
                          "--split-from", str(tmp_path / "nothing")])
    (tmp_path / "out").mkdir()
    with pytest.raises(SystemExit, match="exists"):
        real_mosaic.main([str(tmp_path / "real"), str(tmp_path / "out"), "--format", "cornell",
                          "--split-from", str(tmp_path)])
    with pytest.raises(SystemExit, match="rounds"):
        real_mosaic.main([str(tmp_path / "real"), str(tmp_path / "o2"), "--format", "cornell",
                          "--split-from", str(tmp_path), "--rounds", "0"])
    (tmp_path / "real" / "01" / "pcd0102r.png").write_bytes(b"not a png")
    with pytest.raises(SystemExit, match="pcd0102r.png"):
        real_mosaic.main([str(tmp_path / "real"), str(tmp_path / "o3"), "--format", "cornell",
                          "--split-from", str(tmp_path / "train")])


def test_native_renders_mosaic_too(tmp_path):
    """``--format native``: the rendered control, one object per scene, its sample's grasps and split."""
    from lgdkit.data.native import NativeWriter, encode_seg

    src = tmp_path / "renders"
    cats = ["mug", "drill", "shoe", "kettle"]
    eye = [[1.0, 0, 0, 0], [0, 1.0, 0, 0], [0, 0, 1.0, 0], [0, 0, 0, 1.0]]
    with NativeWriter(src, {"category_split": {"base": cats[:2], "new": cats[2:]}}) as w:
        for k, c in enumerate(cats):
            obj = np.full((224, 224), -1)
            obj[80:140, 80:140] = 0
            w.write_scene({"scene_id": f"s{k}", "camera": {"K": [[200.0, 0, 112], [0, 200.0, 112], [0, 0, 1]],
                                                           "T_world_camera": eye, "width": 224, "height": 224},
                           "objects": [{"id": 0, "category": c, "color": "red", "size_word": None,
                                        "parts": ["body"], "pose": [0, 0, 0, 0, 0, 0, 1.0]}]},
                          np.full((224, 224, 3), 30 * k, np.uint8), None, encode_seg(obj, np.zeros_like(obj)),
                          [{"prompt": f"grasp the {c}", "split": "base", "grasps": [[110.0, 100.0, 30, 10, 0.5]],
                            "target": {"object_id": 0, "category": c, "color": "red", "part": None}}])
    split_from = tmp_path / "train"
    split_from.mkdir()
    (split_from / "info.json").write_text(json.dumps({"category_split": {"base": ["mug", "shoe"], "new": []}}))
    assert real_mosaic.main([str(src), str(tmp_path / "out"), "--format", "native", "--split-from",
                             str(split_from), "--rounds", "1"]) == 0
    ds = open_dataset(tmp_path / "out")
    assert len(ds) == 4 and len(ds.scenes) == 1
    for i in range(4):
        s = ds[i]
        k = s.target.object_id
        want = [110.0 + (k % 2) * 224, 100.0 + (k // 2) * 224, 30, 10, 0.5]
        np.testing.assert_allclose(s.grasps[0], want, atol=1e-3)
        assert s.split == ("base" if s.target.category in ("mug", "shoe") else "new")
