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
