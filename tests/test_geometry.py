import math

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lgdkit import geometry as geo
from lgdkit.errors import InputError

FAST = settings(max_examples=60, deadline=None)

coord = st.floats(-200, 200, allow_nan=False)
size = st.floats(2, 80, allow_nan=False)
angle = st.floats(-2 * math.pi, 2 * math.pi, allow_nan=False)
grasp = st.tuples(coord, coord, size, size, angle).map(lambda t: np.array(t, dtype=np.float64))


@st.composite
def overlapping_pair(draw):
    """Two rectangles near each other (so that IoU is usually neither 0 nor 1)."""
    a = np.array([60.0, 60.0, draw(st.floats(6, 50)), draw(st.floats(6, 50)), draw(angle)])
    b = np.array(
        [60 + draw(st.floats(-25, 25)), 60 + draw(st.floats(-25, 25)), draw(st.floats(6, 50)),
         draw(st.floats(6, 50)), draw(angle)]
    )  # fmt: skip
    return a, b


def raster_iou(a: np.ndarray, b: np.ndarray, grid_px: int = 1200) -> float:
    """Independent reference: fill both rectangles with cv2.fillPoly on a fine grid and count pixels.

    The grid spans the pair's bounding box with ``grid_px`` pixels on its longer side, so small rectangles
    are rasterised as finely as large ones.
    """
    ca, cb = geo.grasp_corners(a), geo.grasp_corners(b)
    lo = np.minimum(ca.min(axis=0), cb.min(axis=0)) - 0.5
    hi = np.maximum(ca.max(axis=0), cb.max(axis=0)) + 0.5
    px_per_unit = grid_px / (hi - lo).max()
    shape = tuple(np.ceil((hi - lo)[::-1] * px_per_unit).astype(int) + 1)
    shift = 8
    masks = []
    for c in (ca, cb):
        # Continuous coordinates -> cv2 pixel-centre coordinates (-0.5), as 1/256-pixel fixed point.
        pts = np.round(((c - lo) * px_per_unit - 0.5) * (1 << shift)).astype(np.int32)
        m = np.zeros(shape, np.uint8)
        cv2.fillPoly(m, [pts], 1, lineType=cv2.LINE_8, shift=shift)
        masks.append(m.astype(bool))
    union = np.logical_or(*masks).sum()
    return float(np.logical_and(*masks).sum() / union) if union else 0.0


def render(g, shape, supersample: int = 8) -> np.ndarray:
    """Anti-aliased coverage ``float32 [H, W]`` of a grasp rectangle (filled at 8x, then area-averaged)."""
    k = supersample
    pts = np.round((geo.grasp_corners(g) * k - 0.5) * 256).astype(np.int32)
    m = np.zeros((shape[0] * k, shape[1] * k), np.float32)
    cv2.fillPoly(m, [pts], 1.0, lineType=cv2.LINE_8, shift=8)
    return cv2.resize(m, (shape[1], shape[0]), interpolation=cv2.INTER_AREA)


def assert_same_blob(a: np.ndarray, b: np.ndarray, centre_tol_px: float = 0.15, min_overlap: float = 0.9):
    """Two coverage images show the same rectangle: centroid (continuous coordinates), area and overlap."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)

    def centroid(m):
        ys, xs = np.mgrid[: m.shape[0], : m.shape[1]] + 0.5
        return np.array([(xs * m).sum(), (ys * m).sum()]) / m.sum()

    np.testing.assert_allclose(centroid(a), centroid(b), atol=centre_tol_px)
    assert a.sum() == pytest.approx(b.sum(), rel=0.03)
    assert np.minimum(a, b).sum() / np.maximum(a, b).sum() > min_overlap


def same_grasps(a, b, tol=1e-3):
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    np.testing.assert_allclose(a[..., :4], b[..., :4], atol=tol, rtol=tol)
    assert np.all(geo.angle_diff(a[..., 4], b[..., 4]) < tol)


# ---------------------------------------------------------------------------------------------- angles


@FAST
@given(st.floats(-1e4, 1e4, allow_nan=False))
def test_normalize_theta_range_and_equivalence(t):
    n = geo.normalize_theta(t)
    assert -math.pi / 2 <= n < math.pi / 2
    assert geo.angle_diff(n, t) < 1e-9
    for dtype in (np.float32, np.float64):
        arr = geo.normalize_theta(np.array([t, -t], dtype=dtype))
        assert arr.dtype == dtype and arr.shape == (2,)
        assert np.all(arr.astype(np.float64) < math.pi / 2) and np.all(arr.astype(np.float64) >= -math.pi / 2)


def test_normalize_theta_boundaries():
    assert geo.normalize_theta(math.pi / 2) == pytest.approx(-math.pi / 2)
    assert geo.normalize_theta(-math.pi / 2) == pytest.approx(-math.pi / 2)
    assert geo.normalize_theta(-1e-20) < math.pi / 2
    assert geo.normalize_theta(math.pi) == pytest.approx(0.0, abs=1e-12)
    t32 = geo.normalize_theta(np.float32([np.pi / 2, -np.pi / 2, np.pi, -1e-9]))
    assert np.all(t32.astype(np.float64) < np.pi / 2)


@FAST
@given(angle, angle)
def test_angle_diff_properties(a, b):
    d = geo.angle_diff(a, b)
    assert 0 <= d <= math.pi / 2 + 1e-12
    assert d == pytest.approx(geo.angle_diff(b, a), abs=1e-9)
    assert geo.angle_diff(a, a + math.pi) == pytest.approx(0, abs=1e-9)
    assert geo.angle_diff(a, b + 3 * math.pi) == pytest.approx(d, abs=1e-9)


def test_angle_diff_values():
    assert geo.angle_diff(0.1, -0.1) == pytest.approx(0.2)
    assert geo.angle_diff(math.radians(85), math.radians(-85)) == pytest.approx(math.radians(10))
    np.testing.assert_allclose(geo.angle_diff(np.zeros(3), [0.0, math.pi / 2, math.pi]), [0, math.pi / 2, 0])


# ---------------------------------------------------------------------------------------------- corners


def test_corner_order_follows_the_convention():
    c = geo.grasp_corners([10, 20, 4, 2, 0.0])
    np.testing.assert_allclose(c, [[8, 19], [12, 19], [12, 21], [8, 21]])
    # theta = +90 deg: the opening axis points up on screen (towards -y).
    c = geo.grasp_corners([10, 20, 4, 2, math.pi / 2])
    np.testing.assert_allclose(c[1] - c[0], [0, -4], atol=1e-12)
    np.testing.assert_allclose(c[2] - c[1], [2, 0], atol=1e-12)


@FAST
@given(grasp)
def test_corners_edges_and_round_trip(g):
    c = geo.grasp_corners(g)
    t = g[4]
    np.testing.assert_allclose(c[1] - c[0], g[2] * np.array([math.cos(t), -math.sin(t)]), atol=1e-9)
    assert np.linalg.norm(c[2] - c[1]) == pytest.approx(g[3])
    np.testing.assert_allclose(c.mean(axis=0), g[:2], atol=1e-9)
    back = geo.grasps_from_corners(c[None])[0]
    same_grasps(back, g, tol=1e-4 * max(1, np.abs(g[:2]).max()))
    assert -math.pi / 2 <= back[4] < math.pi / 2


def test_grasp_dataclass():
    g = geo.Grasp(1, 2, 30, 10, 4.0)
    assert -math.pi / 2 <= g.theta < math.pi / 2
    assert geo.angle_diff(g.theta, 4.0) < 1e-9
    a = g.as_array()
    assert a.dtype == np.float32 and a.shape == (5,)
    assert geo.Grasp.from_array(a) == geo.Grasp(*a.tolist())
    assert geo.Grasp.from_array([1, 2, 3, 4, 0.5, 0.9]).theta == pytest.approx(0.5)
    np.testing.assert_allclose(g.corners(), geo.grasp_corners(a), atol=1e-4)
    with pytest.raises(InputError):
        geo.Grasp.from_array([1, 2, 3])


def test_bad_shapes_raise_input_error():
    with pytest.raises(InputError):
        geo.grasp_corners(np.zeros((3, 4)))
    with pytest.raises(InputError):
        geo.grasps_from_corners(np.zeros((3, 3, 2)))
    with pytest.raises(InputError):
        geo.polygon_iou(np.zeros((2, 2)), np.zeros((4, 2)))
    with pytest.raises(InputError):
        geo.transform_grasps(np.zeros((1, 5)), np.eye(2))
    with pytest.raises(InputError):
        geo.from_grasp_anything(np.zeros((2, 5)))


def test_empty_inputs():
    assert geo.grasp_corners(np.zeros((0, 5))).shape == (0, 4, 2)
    assert geo.iou_matrix(np.zeros((0, 5)), np.zeros((3, 5))).shape == (0, 3)
    assert geo.success_any(np.zeros((2, 5)) + 1, np.zeros((0, 5))).tolist() == [False, False]
    assert not geo.grasp_success([1, 1, 5, 5, 0], np.zeros((0, 5)))
    assert geo.from_grasp_anything(np.zeros((0, 6))).shape == (0, 5)


def test_valid_grasps():
    g = np.array([[1, 1, 5, 5, 0], [np.nan, 1, 5, 5, 0], [1, 1, 0, 5, 0], [1, 1, 5, 5, np.inf]])
    assert geo.valid_grasps(g).tolist() == [True, False, False, False]


# ---------------------------------------------------------------------------------------------- IoU


def test_polygon_iou_known_values():
    sq = np.array([[0, 0], [2, 0], [2, 2], [0, 2]], float)
    assert geo.polygon_iou(sq, sq) == pytest.approx(1)
    assert geo.polygon_iou(sq, sq + 1) == pytest.approx(1 / 7)
    assert geo.polygon_iou(sq, sq[::-1] + 1) == pytest.approx(1 / 7)  # orientation does not matter
    assert geo.polygon_iou(sq, sq + [2, 0]) == pytest.approx(0, abs=1e-12)  # touching edges
    assert geo.polygon_iou(sq, sq + 5) == 0
    assert geo.polygon_iou(sq, sq * 2) == pytest.approx(0.25)  # containment
    tri = np.array([[0, 0], [2, 0], [0, 2]], float)
    assert geo.polygon_iou(sq, tri) == pytest.approx(0.5)
    # Octagon from two squares rotated by 45 deg: area of the intersection is the regular octagon's.
    r = math.sqrt(2)
    diamond = np.array([[1 + r, 1], [1, 1 + r], [1 - r, 1], [1, 1 - r]])
    octagon = 8 * math.tan(math.pi / 8)  # regular octagon with inradius 1
    assert geo.polygon_iou(sq, diamond) == pytest.approx(octagon / (8 - octagon))


def test_degenerate_rectangles_have_zero_iou():
    assert geo.grasp_iou([10, 10, 0, 5, 0], [10, 10, 0, 5, 0]) == 0
    assert geo.grasp_iou([10, 10, 5, 5, 0], [10, 10, 5, 0, 0]) == 0


@FAST
@given(grasp, grasp)
def test_iou_symmetric_bounded_and_self_one(a, b):
    ab, ba = geo.grasp_iou(a, b), geo.grasp_iou(b, a)
    assert 0 <= ab <= 1
    assert ab == pytest.approx(ba, abs=1e-9)
    assert geo.grasp_iou(a, a) == pytest.approx(1, abs=1e-9)


@FAST
@given(overlapping_pair(), st.floats(-500, 500), st.floats(-500, 500))
def test_iou_theta_plus_pi_and_translation_invariance(pair, dx, dy):
    a, b = pair
    iou = geo.grasp_iou(a, b)
    b_flipped = b + [0, 0, 0, 0, math.pi]
    assert geo.grasp_iou(a, b_flipped) == pytest.approx(iou, abs=1e-9)
    shift = np.array([dx, dy, 0, 0, 0])
    assert geo.grasp_iou(a + shift, b + shift) == pytest.approx(iou, abs=1e-7)


@settings(max_examples=80, deadline=None)
@given(overlapping_pair())
def test_exact_iou_agrees_with_rasterised_iou(pair):
    a, b = pair
    assert abs(geo.grasp_iou(a, b) - raster_iou(a, b)) < 0.02


def test_iou_matrix_matches_pairwise_polygon_iou():
    rng = np.random.default_rng(0)
    a = np.column_stack([rng.uniform(0, 100, (40, 2)), rng.uniform(5, 50, (40, 2)), rng.uniform(-3, 3, 40)])
    b = np.column_stack([rng.uniform(0, 100, (30, 2)), rng.uniform(5, 50, (30, 2)), rng.uniform(-3, 3, 30)])
    m = geo.iou_matrix(a, b)
    assert m.shape == (40, 30)
    expected = np.array([[geo.polygon_iou(geo.grasp_corners(p), geo.grasp_corners(q)) for q in b] for p in a])
    np.testing.assert_allclose(m, expected, atol=1e-9)
    assert (m > 0).mean() > 0.2  # the sample exercises overlapping pairs, not only the early-out
    # A scored [N, 6] array is accepted; the score column does not matter.
    np.testing.assert_allclose(geo.iou_matrix(np.column_stack([a, np.ones(40)]), b), m)


def test_iou_matrix_chunking(monkeypatch):
    rng = np.random.default_rng(1)
    a = np.column_stack([rng.uniform(0, 50, (20, 2)), rng.uniform(5, 30, (20, 2)), rng.uniform(-3, 3, 20)])
    full = geo.iou_matrix(a, a)
    monkeypatch.setattr(geo, "_PAIR_CHUNK", 7)
    np.testing.assert_allclose(geo.iou_matrix(a, a), full)


# ---------------------------------------------------------------------------------------------- success


def test_success_iou_threshold_is_strict():
    gt = np.array([[50, 50, 10, 10, 0.0]])
    # Two 10x10 squares shifted by d along the axis: IoU = (10 - d) / (10 + d); 0.25 at d = 6.
    assert geo.grasp_iou([56, 50, 10, 10, 0], gt[0]) == pytest.approx(0.25)
    assert geo.grasp_success([55.9, 50, 10, 10, 0], gt)
    assert not geo.grasp_success([56.1, 50, 10, 10, 0], gt)
    # IoU = 0.2 at d = 20/3.
    assert geo.grasp_success([56.5, 50, 10, 10, 0], gt, iou_threshold=0.2)
    assert not geo.grasp_success([56.8, 50, 10, 10, 0], gt, iou_threshold=0.2)


def test_success_angle_threshold_modulo_pi():
    gt = np.array([[50, 50, 40, 40, math.radians(80)]])  # a square: IoU stays high under rotation
    assert geo.grasp_success([50, 50, 40, 40, math.radians(-71)], gt)  # 29 deg apart modulo pi
    assert not geo.grasp_success([50, 50, 40, 40, math.radians(-69)], gt)  # 31 deg apart
    assert geo.grasp_success([50, 50, 40, 40, math.radians(80 + 180)], gt)
    assert geo.grasp_success([50, 50, 40, 40, math.radians(-69)], gt, angle_threshold_rad=math.radians(32))


def test_success_needs_one_single_ground_truth():
    pred = np.array([50, 50, 20, 10, 0.0])
    # Each gt covers a different half of the prediction: IoU 1/3 with each ... but one gt is rotated away.
    gts = np.array([[45, 50, 10, 10, 0.0], [55, 50, 10, 10, 1.2]])
    iou = geo.iou_matrix(pred[None], gts)[0]
    assert iou[0] > 0.25 and iou[1] > 0.25
    assert geo.grasp_success(pred, gts)  # the first gt passes both tests
    gts_bad = np.array([[45, 50, 10, 10, 1.2], [80, 50, 10, 10, 0.0]])  # angle ok only where IoU is 0
    assert not geo.grasp_success(pred, gts_bad)
    sm = geo.success_matrix(np.stack([pred, pred + [30, 0, 0, 0, 0]]), gts_bad)
    assert sm.tolist() == [[False, False], [False, True]]
    assert geo.success_any(np.stack([pred, pred + [30, 0, 0, 0, 0]]), gts_bad).tolist() == [False, True]


def test_max_iou():
    gts = np.array([[50, 50, 10, 10, 0.0], [52, 50, 10, 10, 1.0]])
    pred = [50, 50, 10, 10, 0.0]
    assert geo.max_iou(pred, gts) == pytest.approx(1.0)
    assert geo.max_iou([52, 50, 10, 10, 1.0], gts, angle_threshold_rad=0.1) == pytest.approx(1.0)
    assert geo.max_iou(pred, gts[1:], angle_threshold_rad=0.1) == 0.0
    assert geo.max_iou(pred, np.zeros((0, 5))) == 0.0


# ---------------------------------------------------------------------------------------------- transforms


@st.composite
def similarity(draw):
    a = draw(st.floats(-math.pi, math.pi))
    s = draw(st.floats(0.2, 5))
    mirror = draw(st.booleans())
    A = s * np.array([[math.cos(a), math.sin(a)], [-math.sin(a), math.cos(a)]])
    if mirror:
        A = A @ np.diag([-1.0, 1.0])
    return np.column_stack([A, [draw(st.floats(-300, 300)), draw(st.floats(-300, 300))]])


@FAST
@given(grasp, similarity())
def test_transform_matches_transformed_corners_for_similarities(g, M):
    out = geo.transform_grasps(g[None], M)[0]
    corners = geo.grasp_corners(g) @ M[:, :2].T + M[:, 2]
    from_corners = geo.grasps_from_corners(corners[None])[0]
    scale = max(1.0, np.abs(corners).max())
    same_grasps(out, from_corners, tol=2e-5 * scale)
    assert geo.polygon_iou(geo.grasp_corners(out), corners) == pytest.approx(1, abs=1e-4)


@FAST
@given(grasp, st.floats(0.2, 5), st.floats(0.2, 5), st.floats(-100, 100), st.floats(-100, 100))
def test_transform_non_uniform_scale_keeps_centre_axis_area(g, sx, sy, tx, ty):
    M = np.array([[sx, 0, tx], [0, sy, ty]])
    out = geo.transform_grasps(g, M).astype(np.float64)
    c = geo.grasp_corners(g) @ M[:, :2].T + M[:, 2]
    axis = c[1] - c[0]
    tol = 1e-4 * max(1, np.abs(c).max())
    np.testing.assert_allclose(out[:2], c.mean(axis=0), atol=tol)
    assert out[2] == pytest.approx(np.linalg.norm(axis), rel=1e-4)
    assert geo.angle_diff(out[4], math.atan2(-axis[1], axis[0])) < 1e-5
    area = abs(geo._signed_areas(c[None])[0])
    assert out[2] * out[3] == pytest.approx(area, rel=1e-4)
    scaled = geo.scale_grasps(g, sx, sy).astype(np.float64)
    np.testing.assert_allclose(scaled[:2], out[:2] - [tx, ty], atol=tol)
    np.testing.assert_allclose(scaled[2:4], out[2:4], rtol=1e-5)


def test_transform_keeps_score_and_dtype():
    g = np.array([[10, 20, 30, 5, 0.2, 0.7]], np.float32)
    out = geo.crop_grasps(g, 4, 5)
    assert out.dtype == np.float32 and out.shape == (1, 6)
    np.testing.assert_allclose(out, [[6, 15, 30, 5, 0.2, 0.7]], atol=1e-6)
    one = geo.crop_grasps(g[0, :5], 4, 5)
    assert one.shape == (5,)


def test_flips_mirror_theta():
    g = np.array([[30, 40, 20, 10, 0.4], [5, 7, 8, 3, -1.2]])
    fh = geo.flip_grasps(g, (100, 120), horizontal=True)
    np.testing.assert_allclose(fh[:, 0], 120 - g[:, 0], atol=1e-5)
    np.testing.assert_allclose(fh[:, 1], g[:, 1], atol=1e-5)
    assert np.all(geo.angle_diff(fh[:, 4], -g[:, 4]) < 1e-6)
    fv = geo.flip_grasps(g, (100, 120), horizontal=False)
    np.testing.assert_allclose(fv[:, 1], 100 - g[:, 1], atol=1e-5)
    assert np.all(geo.angle_diff(fv[:, 4], -g[:, 4]) < 1e-6)
    same_grasps(geo.flip_grasps(fh, (100, 120)), g, tol=1e-5)


@pytest.mark.parametrize("horizontal", [True, False])
def test_flip_matches_flipped_image(horizontal):
    shape = (90, 130)
    g = np.array([31.3, 40.7, 40, 14, 0.6])
    img = render(g, shape)
    flipped = np.fliplr(img) if horizontal else np.flipud(img)
    assert_same_blob(flipped, render(geo.flip_grasps(g, shape, horizontal), shape))


def test_rotation_matches_cv2_and_warped_image():
    M = geo.rotation_matrix(0.3, (10, 20), 1.5)
    np.testing.assert_allclose(M, cv2.getRotationMatrix2D((10, 20), math.degrees(0.3), 1.5))
    # Rotating the image by +a counter-clockwise on screen adds a to theta.
    out = geo.rotate_grasps([50, 50, 20, 10, 0.1], 0.5, (64, 48))
    assert out[4] == pytest.approx(0.6, abs=1e-6)
    shape = (96, 128)
    g = np.array([50.2, 40.6, 36, 12, 0.4])
    M = geo.rotation_matrix(math.radians(70), (64, 48), 1.2)
    warped = cv2.warpAffine(render(g, shape), geo.cv2_warp_matrix(M), shape[::-1], flags=cv2.INTER_LINEAR)
    assert_same_blob(warped, render(geo.transform_grasps(g, M), shape), centre_tol_px=0.2)


def test_scale_matches_resized_image():
    g = np.array([40.3, 30.1, 30, 10, -0.7])
    img = render(g, (80, 100))
    resized = cv2.resize(img, (250, 120), interpolation=cv2.INTER_LINEAR)
    # A non-uniform scale shears the rotated rectangle into a parallelogram; the grasp stays a rectangle of
    # the same centre, axis and area, so the overlap is a little lower.
    scaled = render(geo.scale_grasps(g, 2.5, 1.5), (120, 250))
    assert_same_blob(resized, scaled, centre_tol_px=0.2, min_overlap=0.85)
    smaller = cv2.resize(img, (50, 60), interpolation=cv2.INTER_AREA)
    assert_same_blob(smaller, render(geo.scale_grasps(g, 0.5, 0.75), (60, 50)))


def test_crop_matches_cropped_image():
    g = np.array([40.3, 30.1, 30, 10, -0.7])
    img = render(g, (80, 100))
    assert_same_blob(img[7:, 12:], render(geo.crop_grasps(g, 12, 7), (73, 88)), centre_tol_px=1e-3)


# ---------------------------------------------------------------------------------------------- letterbox


def _letterbox_params(hw, S):
    from lgdkit.model.letterbox import letterbox_fit

    scale, nh, nw, pad_x, pad_y = letterbox_fit(hw[0], hw[1], S)
    return geo.Letterbox(scale, pad_x, pad_y, (nh, nw))


@pytest.mark.parametrize("hw", [(480, 640), (640, 480), (224, 224), (100, 37)])
def test_letterbox_params_and_round_trip(hw):
    p = _letterbox_params(hw, 224)
    assert max(p.new_hw) == 224
    assert p.pad_x * 2 + p.new_hw[1] in (224, 223) and p.pad_y * 2 + p.new_hw[0] in (224, 223)
    assert p.scale == pytest.approx(224 / max(hw))
    g = np.array([[hw[1] * 0.3, hw[0] * 0.6, 20, 8, 0.9]])
    same_grasps(geo.grasps_from_letterbox(geo.grasps_to_letterbox(g, p), p), g, tol=1e-4)
    # The four image corners land on the resized area's corners.
    corners = np.array([[0, 0, 1, 1, 0], [hw[1], hw[0], 1, 1, 0]], float)
    mapped = geo.grasps_to_letterbox(corners, p)
    np.testing.assert_allclose(mapped[0, :2], [p.pad_x, p.pad_y], atol=1e-4)
    np.testing.assert_allclose(mapped[1, :2], [p.pad_x + p.new_hw[1], p.pad_y + p.new_hw[0]], atol=0.51)


def test_model_letterbox_image_matches_grasps():
    """The model's letterbox (the one image letterbox) and geometry's grasp mapping agree."""
    import torch

    from lgdkit.model.letterbox import PAD_VALUE, letterbox

    g = np.array([300.0, 200.0, 120, 40, 0.5])
    img = np.round(render(g, (480, 640)) * 255).astype(np.uint8)[..., None].repeat(3, axis=2)
    out, scale, pad_x, pad_y = letterbox(torch.from_numpy(img), 224)
    out = out[0].permute(1, 2, 0).numpy()
    p = _letterbox_params(img.shape[:2], 224)
    assert (scale, pad_x, pad_y) == (p.scale, p.pad_x, p.pad_y)
    assert out.shape == (224, 224, 3) and out.dtype == np.uint8
    assert (out[: p.pad_y] == PAD_VALUE).all() and (out[p.pad_y + p.new_hw[0] :] == PAD_VALUE).all()
    picture = out[p.pad_y : p.pad_y + p.new_hw[0], :, 0] / 255.0
    assert_same_blob(picture, render(geo.grasps_to_letterbox(g, p), (224, 224))[p.pad_y : p.pad_y + p.new_hw[0]])
    gray = letterbox(torch.from_numpy(img[..., :1]), 224, pad_value=7.0)[0]
    assert gray.shape == (1, 1, 224, 224) and gray[0, 0, 0, 0] == 7


# ---------------------------------------------------------------------------------------------- datasets


def test_grasp_anything_follows_the_public_decoder():
    # The public decoder: a = -theta_deg * pi / 180; axis end points (x -/+ w/2 cos a, y +/- w/2 sin a).
    q, x, y, w, h, theta_deg = 0.3, 173.0, 84.2, 139.2, 27.7, 32.5
    a = -math.radians(theta_deg)
    end1 = np.array([x - w / 2 * math.cos(a), y + w / 2 * math.sin(a)])
    end2 = np.array([x + w / 2 * math.cos(a), y - w / 2 * math.sin(a)])
    g = geo.from_grasp_anything([[q, x, y, w, h, theta_deg]])[0]
    np.testing.assert_allclose(g[:4], [x, y, w, h], rtol=1e-6)
    c = geo.grasp_corners(g)
    np.testing.assert_allclose(c[1] - c[0], end2 - end1, atol=1e-3)
    # A positive file angle turns the axis clockwise on screen (towards +y): it points down-right.
    assert (end2 - end1)[1] > 0
    assert g[4] == pytest.approx(-math.radians(32.5), abs=1e-6)
    assert geo.from_grasp_anything([[q, x, y, w, h, 155.9]])[0, 4] == pytest.approx(math.radians(24.1), abs=1e-5)


@FAST
@given(st.lists(grasp, min_size=1, max_size=5))
def test_dataset_conversions_round_trip(gs):
    g = np.stack(gs)
    tol = 1e-4 * max(1, np.abs(g[:, :4]).max())
    ga = geo.to_grasp_anything(g, quality=0.5)
    assert ga.shape == (len(gs), 6) and np.all(ga[:, 0] == 0.5)
    same_grasps(geo.from_grasp_anything(ga), g, tol=tol)
    same_grasps(geo.from_jacquard(geo.to_jacquard(g)), g, tol=tol)
    same_grasps(geo.from_cornell(geo.to_cornell(g)), g, tol=tol)


def test_jacquard_angle_and_columns():
    g = geo.from_jacquard([[512.0, 400.0, 30.0, 60.0, 20.0]])[0]
    np.testing.assert_allclose(g[:4], [512, 400, 60, 20])
    c = geo.grasp_corners(g)
    axis = (c[1] - c[0]) / 60
    # Jacquard's +30 deg points the axis 30 deg clockwise on screen: towards +x and +y.
    np.testing.assert_allclose(np.abs(axis), [math.cos(math.radians(30)), math.sin(math.radians(30))], atol=1e-6)
    assert axis[0] * axis[1] > 0


def test_cornell_first_edge_is_the_opening():
    # Points as the lines of pcd*cpos.txt ("x y"): first edge 20 px along +x, second 10 px along +y.
    rect = np.array([[[10, 10], [30, 10], [30, 20], [10, 20]]], float)
    np.testing.assert_allclose(geo.from_cornell(rect)[0], [20, 15, 20, 10, 0], atol=1e-6)
    # First edge up-right on screen: the reference loader's angle atan2(-dy, dx) = +45 deg.
    tilted = np.array([[[0, 0], [10, -10], [15, -5], [5, 5]]], float)
    g = geo.from_cornell(tilted)[0]
    assert g[4] == pytest.approx(math.pi / 4, abs=1e-6)
    assert g[2] == pytest.approx(10 * math.sqrt(2)) and g[3] == pytest.approx(5 * math.sqrt(2))
    # Hand-labelled quadrilaterals are a little off: the result is the nearby rectangle.
    noisy = rect + np.array([[[0.4, -0.3], [-0.2, 0.1], [0.3, 0.2], [-0.1, -0.4]]])
    out = geo.from_cornell(noisy)[0]
    np.testing.assert_allclose(out[:4], [20, 15, 20, 10], atol=0.5)
    assert abs(out[4]) < 0.03
    assert not geo.valid_grasps(geo.from_cornell(np.full((1, 4, 2), np.nan)))[0]
