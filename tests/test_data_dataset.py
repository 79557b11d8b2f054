import math

import cv2
import numpy as np
import pytest
import torch

from lgdkit.data.dataset import Augment, GraspDataset, collate_samples, colour_jitter
from lgdkit.data.sample import Sample, SampleReader, Target
from lgdkit.geometry import grasp_corners
from lgdkit.imageio import read_image
from lgdkit.model.letterbox import PAD_VALUE, letterbox

GRASPS = np.array([[60.0, 50.0, 50.0, 14.0, 0.4], [125.0, 90.0, 30.0, 10.0, -1.0], [30.0, 100.0, 24.0, 8.0, 1.3]],
                  np.float32)


class RectReader(SampleReader):
    """One 120 x 160 image per sample with every grasp drawn as a filled white rectangle on dark grey."""

    format_name = "test"

    def __init__(self, root, n=2, grasps=GRASPS):
        self.root = root
        self.grasps = grasps
        img = np.full((120, 160, 3), 40, np.uint8)
        self.mask = np.zeros((120, 160), np.uint8)
        for c in grasp_corners(grasps):
            # fillPoly puts pixel centres on integers; geometry's continuous coordinates put them at +0.5
            poly = np.round((c - 0.5) * 16).astype(np.int32)
            cv2.fillPoly(img, [poly], (230, 230, 230), shift=4)
            cv2.fillPoly(self.mask, [poly], 1, shift=4)
        self.path = root / "rect.png"
        cv2.imwrite(str(self.path), img)
        self.n = n

    def __len__(self):
        return self.n

    def sample_id(self, i):
        return f"s{i}"

    def __getitem__(self, i):
        i = self._check_index(i)
        return Sample(id=f"s{i}", image=self.path, prompt=f"prompt {i}", target=Target(0, "box"),
                      split="base", grasps=self.grasps)

    def target_mask(self, sample):
        return self.mask.astype(bool)


def check_consistent(item):
    """Every real grasp lies on its drawn rectangle: centre and points along the opening axis inside the
    bright mask, points beyond the jaws (across the axis) outside it."""
    img = item["image"].numpy().transpose(1, 2, 0)
    mask = item["target_mask"].numpy()
    S = mask.shape[0]
    for x, y, w, h, t in item["grasps"][item["grasp_mask"]].numpy():
        u = np.array([math.cos(t), -math.sin(t)])
        n = np.array([math.sin(t), math.cos(t)])
        c = np.array([x, y])
        on_picture = (img[int(y), int(x)] != PAD_VALUE).any()
        assert 0 <= x < S and 0 <= y < S and on_picture, "a grasp centre left the picture"
        for p in (c, c + 0.35 * w * u, c - 0.35 * w * u):
            px = (int(p[1]), int(p[0]))
            # a zoom may cut a rectangle: check only points inside the picture (padding is exactly PAD_VALUE)
            if 0 <= p[0] < S and 0 <= p[1] < S and (img[px] != PAD_VALUE).any():
                assert mask[px], (p, (x, y, w, h, t))
                assert img[px].mean() > 120
        for p in (c + (h / 2 + 2.5) * n, c - (h / 2 + 2.5) * n):
            if 0 <= p[0] < S and 0 <= p[1] < S:
                assert not mask[int(p[1]), int(p[0])], (p, (x, y, w, h, t))


def test_letterbox_without_augmentation(tmp_path):
    ds = GraspDataset(RectReader(tmp_path), image_size=96, max_grasps=4)
    item = ds[0]
    assert item["image"].shape == (3, 96, 96) and item["image"].dtype == torch.uint8
    assert item["grasps"].shape == (4, 5) and item["grasp_mask"].tolist() == [True, True, True, False]
    # 160 x 120 -> 96 x 72, padded by 12 rows top and bottom
    np.testing.assert_allclose(item["grasps"][0].numpy(), [36.0, 42.0, 30.0, 8.4, 0.4], atol=1e-4)
    assert (item["image"][:, :12] == PAD_VALUE).all() and (item["image"][:, -12:] == PAD_VALUE).all()
    # the model's own letterbox, pixel for pixel (what train, predict and export feed the model)
    model_input = letterbox(torch.from_numpy(read_image(ds.reader.path)), 96)[0][0]
    assert torch.equal(item["image"], model_input)
    assert not item["target_mask"][:12].any() and item["target_mask"][12:-12].any()
    assert item["prompt"] == "prompt 0" and item["split"] == "base" and item["has_target_mask"]
    check_consistent(item)


def test_augmentations_keep_grasps_on_the_drawn_rectangles(tmp_path):
    ds = GraspDataset(RectReader(tmp_path, n=40), image_size=112, augment=Augment(zoom_prob=0.7), seed=3)
    kept, rotated = [], set()
    for i in range(len(ds)):
        item = ds[i]
        check_consistent(item)
        kept.append(int(item["num_grasps"]))
        rotated.update(round(float(t), 3) for t in item["grasps"][item["grasp_mask"], 4])
    assert min(kept) >= 1 and min(kept) < 3  # zoom drops grasps that leave, never all of them
    # grasp 0 (theta 0.4) under flips and quarter turns takes all four orientations modulo pi
    assert {-1.171, -0.4, 0.4, 1.171} <= rotated
    a, b = ds[5], ds[5]
    assert torch.equal(a["image"], b["image"]) and torch.equal(a["grasps"], b["grasps"])  # repeatable
    ds.set_epoch(1)
    assert not torch.equal(ds[5]["image"], a["image"])


def test_max_grasps_and_collate(tmp_path):
    many = np.tile(GRASPS, (4, 1))
    ds = GraspDataset(RectReader(tmp_path, n=3, grasps=many), image_size=64, max_grasps=5)
    batch = collate_samples([ds[0], ds[1], ds[2]])
    assert batch["image"].shape == (3, 3, 64, 64) and batch["grasps"].shape == (3, 5, 5)
    assert batch["grasp_mask"].all() and batch["num_grasps"].tolist() == [5, 5, 5]
    assert batch["prompt"] == ["prompt 0", "prompt 1", "prompt 2"] and batch["index"].tolist() == [0, 1, 2]
    assert batch["target_mask"].shape == (3, 64, 64) and batch["target_mask"].dtype == torch.bool
    loader = torch.utils.data.DataLoader(ds, batch_size=2, collate_fn=collate_samples)
    assert [b["image"].shape[0] for b in loader] == [2, 1]


def test_colour_jitter_keeps_hue_within_bound():
    rng = np.random.default_rng(0)
    img = np.zeros((8, 8, 3), np.uint8)
    img[..., 0] = 220  # a saturated red
    img[..., 1] = 30
    img[..., 2] = 30
    aug = Augment()
    hue0 = cv2.cvtColor(img.astype(np.float32) / 255, cv2.COLOR_RGB2HSV)[0, 0, 0]
    for _ in range(50):
        out = colour_jitter(img, rng, aug)
        hue = cv2.cvtColor(out.astype(np.float32) / 255, cv2.COLOR_RGB2HSV)[0, 0, 0]
        d = abs((hue - hue0 + 180) % 360 - 180)
        assert d <= aug.hue_deg + 1.0
    with pytest.raises(ValueError, match="colour words"):
        Augment(hue_deg=30)
