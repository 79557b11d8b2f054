import numpy as np
import pytest

from lgdkit import draw
from lgdkit.errors import InputError
from lgdkit.geometry import grasp_corners

GREY = 128


def canvas(h=120, w=160):
    return np.full((h, w, 3), GREY, np.uint8)


def pixel(img, xy):
    """The pixel containing the continuous point (x, y)."""
    return img[int(np.floor(xy[1])), int(np.floor(xy[0]))]


def jaw_midpoints(g):
    c = grasp_corners(np.asarray(g, float)[:5])
    return (c[1] + c[2]) / 2, (c[3] + c[0]) / 2


def test_draw_grasps_draws_jaws_and_leaves_input_alone():
    img = canvas()
    before = img.copy()
    g = np.array([[80, 60, 60, 20, 0.3]])
    out = draw.draw_grasps(img, g, thickness=3)
    np.testing.assert_array_equal(img, before)
    assert out is not img and out.shape == img.shape and out.dtype == np.uint8
    for m in jaw_midpoints(g[0]):
        np.testing.assert_array_equal(pixel(out, m), draw.BEST_COLOR)
    np.testing.assert_array_equal(pixel(out, (80, 60)), draw.BEST_COLOR)  # centre dot
    assert (out[5, 5] == GREY).all() and (out[60, 150] == GREY).all()  # far from the grasp


def test_best_grasp_is_highest_score_and_highlighted():
    g = np.array([[40, 40, 40, 14, 0.0, 0.2], [110, 70, 40, 14, 0.0, 0.9]])
    out = draw.draw_grasps(canvas(), g, thickness=3)
    best_jaw = jaw_midpoints(g[1])[0]
    other_jaw = jaw_midpoints(g[0])[0]
    # Scores colour red -> green: the best is green, the worst red.
    assert pixel(out, best_jaw)[1] > 200 and pixel(out, best_jaw)[0] < 60
    assert pixel(out, other_jaw)[0] > 200 and pixel(out, other_jaw)[1] < 100
    # The best grasp has a dark outline just outside its jaw.
    c = grasp_corners(g[1, :5])
    outside = best_jaw + (c[1] - c[0]) / np.linalg.norm(c[1] - c[0]) * 3.4
    assert pixel(out, outside).max() < GREY


def test_draw_grasps_options():
    g = np.array([[40, 40, 40, 14, 0.0], [110, 70, 40, 14, 0.5]])
    one = draw.draw_grasps(canvas(), g, max_grasps=1, thickness=3)
    assert (one[60:80, 95:125] == GREY).all()  # the second grasp is not drawn
    red = draw.draw_grasps(canvas(), g, color=(255, 0, 0), thickness=3)
    for gi in g:
        np.testing.assert_array_equal(pixel(red, jaw_midpoints(gi)[0]), (255, 0, 0))
    # Explicit scores reorder: the second grasp becomes the best (green).
    scored = draw.draw_grasps(canvas(), g, scores=[0.1, 0.8], thickness=3)
    assert pixel(scored, jaw_midpoints(g[1])[0])[1] > 200
    # Unscored: first is best (green), others orange.
    plain = draw.draw_grasps(canvas(), g, thickness=3)
    np.testing.assert_array_equal(pixel(plain, jaw_midpoints(g[1])[0]), draw.OTHER_COLOR)


def test_draw_grasps_edge_cases():
    img = canvas()
    np.testing.assert_array_equal(draw.draw_grasps(img, np.zeros((0, 5))), img)
    nan = np.array([[np.nan, 1, 2, 3, 0.0], [80, 60, 60, 20, 0.0]])
    out = draw.draw_grasps(img, nan)
    assert (out != GREY).any()
    grey = draw.draw_grasps(np.full((50, 60), 10, np.uint8), [30, 25, 20, 8, 0.0])
    assert grey.shape == (50, 60, 3)
    # Grasps partly outside the image are clipped, not an error.
    draw.draw_grasps(img, [[-10, -10, 80, 30, 0.5], [1e4, 5, 10, 10, 0]])
    with pytest.raises(InputError):
        draw.draw_grasps(img, np.zeros((2, 4)))
    with pytest.raises(InputError):
        draw.draw_grasps(img.astype(np.float32), [[1, 1, 5, 5, 0]])
    with pytest.raises(InputError):
        draw.draw_grasps(img, [[1, 1, 5, 5, 0]], scores=[1, 2])


def test_overlay_mask():
    img = canvas()
    before = img.copy()
    mask = np.zeros(img.shape[:2], bool)
    mask[20:60, 30:90] = True
    out = draw.overlay_mask(img, mask, color=(255, 0, 0), alpha=0.5)
    np.testing.assert_array_equal(img, before)
    np.testing.assert_array_equal(out[40, 60], [192, 64, 64])  # inside: half grey, half red
    np.testing.assert_array_equal(out[100, 140], [GREY] * 3)  # outside
    assert out[20, 60, 0] > out[40, 60, 0] - 1  # the outline is at least as red as the tint
    np.testing.assert_array_equal(draw.overlay_mask(img, np.zeros((120, 160))), img)
    with pytest.raises(InputError):
        draw.overlay_mask(img, mask[:10])


def test_overlay_heatmap():
    img = canvas(64, 64)
    yy, xx = np.mgrid[:14, :14]
    heat = -((xx - 3.0) ** 2 + (yy - 10.0) ** 2) * 7.5 + 100  # any range; small map gets resized
    out = draw.overlay_heatmap(img, heat, alpha=0.6)
    assert out.shape == img.shape and out.dtype == np.uint8
    hot, cold = out[int(10.5 / 14 * 64), int(3.5 / 14 * 64)], out[0, 63]
    assert hot[0] > hot[2] + 40  # red end at the peak
    assert cold[2] > cold[0]  # blue end at the far corner
    jet = draw.overlay_heatmap(img, heat, colormap="jet")
    assert not np.array_equal(jet, out)
    flat = draw.overlay_heatmap(img, np.full((64, 64), 3.0))
    np.testing.assert_array_equal(flat[0, 0], flat[40, 40])
    with_nan = heat.copy()
    with_nan[0, 0] = np.nan
    assert draw.overlay_heatmap(img, with_nan).dtype == np.uint8
    with pytest.raises(InputError):
        draw.overlay_heatmap(img, np.zeros(5))
    with pytest.raises(InputError):
        draw.overlay_heatmap(img, heat, colormap="viridis-ish")


def test_draw_caption_grows_canvas_and_wraps():
    img = canvas(100, 200)
    img[0, 0] = (1, 2, 3)
    short = draw.draw_caption(img, "Grasp the red mug.")
    assert short.shape[1] == 200 and short.shape[0] > 100
    np.testing.assert_array_equal(short[:100], img)  # nothing covered
    bar = short[100:]
    assert (bar.max(axis=2) > 200).any()  # white text on the dark bar
    long = draw.draw_caption(img, "Pick up the small green toy car by its wheels, " * 4)
    assert long.shape[0] > short.shape[0] + 20  # wrapped onto several lines
    assert (long[100:, 190:].max(axis=2) < 60).all()  # nothing runs past the right margin
    top = draw.draw_caption(img, "hello", position="top")
    np.testing.assert_array_equal(top[-100:], img)
    word = draw.draw_caption(img, "x" * 300)  # a single over-long word is split, not clipped
    assert word.shape[0] > short.shape[0]
    np.testing.assert_array_equal(draw.draw_caption(img, "  "), img)
    assert draw.draw_caption(img, "caf\u00e9 \u2192 mug").shape[0] > 100
    with pytest.raises(InputError):
        draw.draw_caption(img, "x", position="left")


def test_side_by_side():
    a, b = canvas(50, 60), np.zeros((30, 40, 3), np.uint8)
    out = draw.side_by_side(a, b, gap=2)
    assert out.shape == (50, 102, 3)
    np.testing.assert_array_equal(out[:50, :60], a)
    np.testing.assert_array_equal(out[:30, 62:], b)
    assert (out[40, 70] == 255).all()
