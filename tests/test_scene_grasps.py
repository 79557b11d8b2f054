"""Mask-based grasp labels (lgdkit.scene.grasps): exact geometry on synthetic masks."""

import numpy as np

from lgdkit.geometry import grasp_corners, iou_matrix
from lgdkit.scene import LabelConfig, label_grasps


def _bar(H=200, W=200, x0=60, x1=140, y0=95, y1=105):
    m = np.zeros((H, W), bool)
    m[y0:y1, x0:x1] = True
    return m


def _inside(mask, pts):
    ix, iy = np.floor(pts[:, 0]).astype(int), np.floor(pts[:, 1]).astype(int)
    return mask[iy, ix]


def test_bar_grasps_close_across_it_with_contacts_on_its_edges():
    bar = _bar()
    cfg = LabelConfig(jaw_px=6, margin_px=3, max_open_px=40)
    lab = label_grasps(bar, bar, ~bar, np.random.default_rng(0), cfg)
    g = lab.grasps
    assert 5 <= len(g) <= cfg.max_grasps
    assert _inside(bar, g[:, :2]).all()
    # closing across a horizontal bar: the grasp axis is vertical (theta = -pi/2 after normalising)
    np.testing.assert_allclose(np.abs(np.cos(g[:, 4])), 0.0, atol=np.sin(np.radians(27)))
    ys = np.sort(lab.contacts[:, :, 1], axis=1)
    # each contact lies on the bar's boundary (y = 95 or 105 in continuous pixels) within half a pixel
    np.testing.assert_allclose(ys[:, 0], 95.0, atol=0.5)
    np.testing.assert_allclose(ys[:, 1], 105.0, atol=0.5)
    d = np.linalg.norm(lab.contacts[:, 0] - lab.contacts[:, 1], axis=1)
    np.testing.assert_allclose(g[:, 2], d + 2 * cfg.margin_px, atol=1e-4)
    np.testing.assert_allclose(g[:, 3], cfg.jaw_px)
    assert (lab.cos_alpha >= np.cos(np.arctan(cfg.mu)) - 1e-6).all()
    assert np.all(np.diff(lab.score) <= 1e-6)  # sorted by T~, best first
    iou = iou_matrix(g, g) - np.eye(len(g))
    assert iou.max() <= cfg.nms_iou + 1e-6  # NMS


def test_score_is_the_paper_surrogate_with_normalised_torque_arm():
    """T~ = (cos a1 + cos a2) / R with R = 1 + |c - centroid| / sqrt(area / pi)."""
    bar = _bar()
    lab = label_grasps(bar, bar, ~bar, np.random.default_rng(1), LabelConfig(min_score=0.0))
    ys, xs = np.nonzero(bar)
    centroid = np.array([xs.mean() + 0.5, ys.mean() + 0.5])
    R = 1 + np.linalg.norm(lab.grasps[:, :2] - centroid, axis=1) / np.sqrt(bar.sum() / np.pi)
    np.testing.assert_allclose(lab.score, lab.cos_alpha.sum(axis=1) / R, rtol=1e-5)
    # the best grasps are near the middle of the bar
    assert abs(lab.grasps[0, 0] - 100) < abs(lab.grasps[-1, 0] - 100) + 1e-6


def test_no_grasp_where_a_jaw_would_hit_a_neighbour_or_the_gripper_is_too_small():
    bar = _bar()
    neighbour = np.zeros_like(bar)
    neighbour[106:112, 60:100] = True  # touching the lower edge of the left half, inside the jaw margin
    free = ~(bar | neighbour)
    lab = label_grasps(bar, bar, free, np.random.default_rng(2), LabelConfig(jaw_px=6, margin_px=3))
    assert len(lab.grasps) > 0
    # no jaw (the rectangle's two short edges) may touch the neighbour; centres avoid its half of the bar
    c = grasp_corners(lab.grasps)
    s = np.linspace(0, 1, 15)[None, :, None]
    jaws = np.concatenate([c[:, 1:2] + s * (c[:, 2:3] - c[:, 1:2]), c[:, 3:4] + s * (c[:, 0:1] - c[:, 3:4])], 1)
    assert not _inside(neighbour, jaws.reshape(-1, 2)).any()
    assert (lab.grasps[:, 0] > 97).all()
    small = label_grasps(bar, bar, ~bar, np.random.default_rng(2), LabelConfig(max_open_px=12, margin_px=3))
    assert len(small.grasps) == 0  # 10 px + 2 * 3 px margin does not fit a 12 px opening


def test_part_next_to_another_part_of_the_same_object_is_grasped_only_where_free():
    """A handle (part) attached to a body: lines that run into the body are not grasps."""
    H = W = 160
    body = np.zeros((H, W), bool)
    yy, xx = np.mgrid[0:H, 0:W]
    body[(xx - 60) ** 2 + (yy - 80) ** 2 < 25**2] = True
    handle = np.zeros_like(body)
    handle[76:84, 84:110] = True
    handle &= ~body
    obj = body | handle
    lab = label_grasps(handle, obj, ~obj, np.random.default_rng(3), LabelConfig(jaw_px=4, margin_px=2))
    assert len(lab.grasps) >= 3
    assert _inside(handle, lab.grasps[:, :2]).all()
    # across the handle (vertical axis), never along it into the body
    assert (np.abs(np.sin(lab.grasps[:, 4])) > np.cos(np.radians(30))).all()
    assert (lab.grasps[:, 0] > 86).all()


def test_labels_are_deterministic_for_an_rng_and_empty_for_empty_masks():
    bar = _bar()
    a = label_grasps(bar, bar, ~bar, np.random.default_rng(9))
    b = label_grasps(bar, bar, ~bar, np.random.default_rng(9))
    np.testing.assert_array_equal(a.grasps, b.grasps)
    empty = np.zeros_like(bar)
    assert label_grasps(empty, empty, ~empty, np.random.default_rng(0)).grasps.shape == (0, 5)
