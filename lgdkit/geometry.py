"""Grasp rectangles: corners, exact polygon IoU, the paper's success test, transforms, dataset conventions.

Conventions (docs/architecture.md):

- An array of grasps is ``float32 [N, 5]`` with columns ``(x, y, w, h, theta)``: centre in pixels (x right,
  y down), ``w`` = jaw opening along the grasp axis, ``h`` = jaw size, ``theta`` in radians, counter-clockwise
  as seen on screen (from +x towards -y), normalised to [-pi/2, pi/2). The grasp axis in pixel coordinates is
  ``u = (cos theta, -sin theta)``; the jaw direction is ``n = (sin theta, cos theta)``. A scored array is
  ``[N, 6]`` (score appended); functions here accept it and ignore or carry the score column.
- Pixel coordinates are continuous: the image covers ``[0, W] x [0, H]`` and pixel ``(i, j)`` is the unit
  square centred on ``(i + 0.5, j + 0.5)``. This is the convention of ``cv2.resize``, so resizing an image by
  ``(sx, sy)`` maps a grasp by ``scale_grasps(g, sx, sy)`` exactly, and a horizontal flip maps ``x -> W - x``.
  ``cv2.warpAffine`` puts pixel centres on integers instead: pass it ``cv2_warp_matrix(M)``.
- Corner order (``grasp_corners``): ``p0 -> p1`` runs along the opening axis ``u`` (length ``w``),
  ``p1 -> p2`` along the jaw direction ``n`` (length ``h``); the jaws are the edges ``p1-p2`` and ``p3-p0``.
  This is also the order of Cornell's ``pcd*cpos.txt`` rectangles.

Everything is numpy; arithmetic is float64 inside, grasp arrays come out as float32.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from lgdkit.errors import InputError

HALF_PI = math.pi / 2

# The paper's success test (IoU > 0.25 with some ground truth and |dtheta| < 30 deg modulo pi).
IOU_THRESHOLD = 0.25
ANGLE_THRESHOLD_RAD = math.pi / 6

# iou_matrix works on this many rectangle pairs at a time, bounding its temporary memory (~20 MB).
_PAIR_CHUNK = 32768


# ----------------------------------------------------------------------------------------------------------
# Angles


def normalize_theta(theta):
    """Wrap angles (radians) into [-pi/2, pi/2): a grasp is the same after a half turn.

    Keeps the shape; keeps float32/float64 (other inputs become float64); returns a float for a scalar.
    """
    arr = np.asarray(theta)
    dtype = arr.dtype if arr.dtype in (np.float32, np.float64) else np.float64
    out = (np.mod(arr.astype(np.float64) + HALF_PI, math.pi) - HALF_PI).astype(dtype)
    # np.mod can round up to exactly pi (tiny negative inputs), and casting to float32 can round up past
    # pi/2: fold those back so the interval stays half-open in the output dtype.
    out = np.where(out.astype(np.float64) >= HALF_PI, out - dtype.type(math.pi), out).astype(dtype)
    if np.ndim(theta) == 0:
        return float(out)
    return out


def angle_diff(a, b):
    """``|a - b|`` between grasp angles (radians) modulo pi, in [0, pi/2]. Broadcasts."""
    d = np.mod(np.abs(np.asarray(a, dtype=np.float64) - np.asarray(b, dtype=np.float64)), math.pi)
    out = np.minimum(d, math.pi - d)
    if np.ndim(out) == 0:
        return float(out)
    return out


# ----------------------------------------------------------------------------------------------------------
# Input checking


def _as_grasps(grasps, name: str = "grasps", min_cols: int = 5) -> tuple[np.ndarray, bool]:
    """Return ``(float64 [N, C], was_1d)`` with C >= 5, or raise InputError."""
    arr = np.asarray(grasps, dtype=np.float64)
    was_1d = arr.ndim == 1
    if was_1d:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] < min_cols:
        if arr.size == 0 and arr.ndim <= 2:
            return np.zeros((0, max(min_cols, arr.shape[-1] if arr.ndim == 2 else 5))), was_1d
        raise InputError(f"{name} must be an array of shape [N, 5] or [N, 6], not {list(np.shape(grasps))}.")
    return arr, was_1d


def _as_corners(corners, name: str = "corners") -> np.ndarray:
    arr = np.asarray(corners, dtype=np.float64)
    if arr.ndim == 2 and arr.shape == (4, 2):
        arr = arr[None]
    if arr.size == 0:
        return np.zeros((0, 4, 2))
    if arr.ndim != 3 or arr.shape[1:] != (4, 2):
        raise InputError(f"{name} must be an array of shape [N, 4, 2], not {list(np.shape(corners))}.")
    return arr


def _grasp_out(arr: np.ndarray, was_1d: bool) -> np.ndarray:
    out = arr.astype(np.float32)
    return out[0] if was_1d else out


def valid_grasps(grasps) -> np.ndarray:
    """Boolean ``[N]``: the row is finite and has a positive opening and jaw size (a usable rectangle)."""
    g, _ = _as_grasps(grasps)
    return np.isfinite(g[:, :5]).all(axis=1) & (g[:, 2] > 0) & (g[:, 3] > 0)


# ----------------------------------------------------------------------------------------------------------
# The grasp type


@dataclass(frozen=True)
class Grasp:
    """One grasp rectangle in pixels and radians (see module docstring); ``theta`` is normalised."""

    x: float
    y: float
    w: float
    h: float
    theta: float

    def __post_init__(self):
        for field in ("x", "y", "w", "h"):
            object.__setattr__(self, field, float(getattr(self, field)))
        object.__setattr__(self, "theta", normalize_theta(float(self.theta)))

    def as_array(self) -> np.ndarray:
        """``float32 [5]`` = (x, y, w, h, theta)."""
        return np.array([self.x, self.y, self.w, self.h, self.theta], dtype=np.float32)

    @classmethod
    def from_array(cls, a) -> Grasp:
        """From a ``[5]`` (or scored ``[6]``) row."""
        a = np.asarray(a, dtype=np.float64).reshape(-1)
        if a.shape[0] < 5:
            raise InputError(f"A grasp needs 5 values (x, y, w, h, theta), got {a.shape[0]}.")
        return cls(*(float(v) for v in a[:5]))

    def corners(self) -> np.ndarray:
        """``[4, 2]`` corner points (x, y), in ``grasp_corners`` order."""
        return grasp_corners(np.array([[self.x, self.y, self.w, self.h, self.theta]]))[0]


# ----------------------------------------------------------------------------------------------------------
# Corners


def grasp_corners(grasps) -> np.ndarray:
    """Corner points ``float64 [N, 4, 2]`` (x, y) of ``[N, 5]`` grasps (``[4, 2]`` for one ``[5]`` grasp).

    Order: ``p0 = c - u w/2 - n h/2``, ``p1 = c + u w/2 - n h/2``, ``p2 = c + u w/2 + n h/2``,
    ``p3 = c - u w/2 + n h/2`` with ``u = (cos theta, -sin theta)`` (opening axis) and
    ``n = (sin theta, cos theta)`` (jaw direction). So ``p0 -> p1`` is along the opening ``w`` and the two
    jaws are the edges ``p1-p2`` and ``p3-p0``.
    """
    g, was_1d = _as_grasps(grasps)
    x, y, w, h, t = (g[:, i] for i in range(5))
    c, s = np.cos(t), np.sin(t)
    u = np.stack([c, -s], axis=-1) * (w / 2)[:, None]
    n = np.stack([s, c], axis=-1) * (h / 2)[:, None]
    ctr = np.stack([x, y], axis=-1)
    corners = np.stack([ctr - u - n, ctr + u - n, ctr + u + n, ctr - u + n], axis=1)
    return corners[0] if was_1d else corners


def grasps_from_corners(corners) -> np.ndarray:
    """Grasps ``float32 [N, 5]`` from corner points ``[N, 4, 2]`` in ``grasp_corners`` order.

    Tolerates hand-labelled quadrilaterals that are not exact rectangles: the centre is the corners' mean,
    ``w`` and ``h`` average the two opposite edges, and theta follows the mean opening-edge direction
    ``(p1 - p0) + (p2 - p3)``. Exact rectangles round-trip exactly (up to float32).
    """
    p = _as_corners(corners)
    ctr = p.mean(axis=1)
    e_open = (p[:, 1] - p[:, 0]) + (p[:, 2] - p[:, 3])
    w = (np.linalg.norm(p[:, 1] - p[:, 0], axis=-1) + np.linalg.norm(p[:, 2] - p[:, 3], axis=-1)) / 2
    h = (np.linalg.norm(p[:, 2] - p[:, 1], axis=-1) + np.linalg.norm(p[:, 3] - p[:, 0], axis=-1)) / 2
    theta = normalize_theta(np.arctan2(-e_open[:, 1], e_open[:, 0]))
    return np.stack([ctr[:, 0], ctr[:, 1], w, h, theta], axis=-1).astype(np.float32)


# ----------------------------------------------------------------------------------------------------------
# Exact convex-polygon IoU (batched Sutherland-Hodgman clipping + shoelace)


def _signed_areas(poly: np.ndarray, count: np.ndarray | None = None) -> np.ndarray:
    """Shoelace signed areas of ``[P, K, 2]`` polygons whose first ``count[p]`` vertices are used."""
    p, k = poly.shape[:2]
    if count is None:
        nxt = np.roll(poly, -1, axis=1)
        return 0.5 * np.sum(poly[..., 0] * nxt[..., 1] - nxt[..., 0] * poly[..., 1], axis=1)
    idx = np.arange(k)[None, :]
    valid = idx < count[:, None]
    nxt_idx = (idx + 1) % np.maximum(count, 1)[:, None]
    nxt = np.take_along_axis(poly, nxt_idx[..., None], axis=1)
    cross = poly[..., 0] * nxt[..., 1] - nxt[..., 0] * poly[..., 1]
    return 0.5 * np.sum(np.where(valid, cross, 0.0), axis=1)


def _intersection_areas(subject: np.ndarray, clip: np.ndarray) -> np.ndarray:
    """Areas of ``subject[p] & clip[p]``, convex polygons ``[P, K, 2]`` and ``[P, M, 2]``, any orientation."""
    n_pairs = subject.shape[0]
    if n_pairs == 0:
        return np.zeros(0)
    clip_area = _signed_areas(clip)
    # Orient every clip polygon so that "inside" is cross(edge, point - start) >= 0.
    orient = np.where(clip_area < 0, -1.0, 1.0)
    poly = subject.copy()
    count = np.full(n_pairs, subject.shape[1])
    rows = np.arange(n_pairs)[:, None]
    for j in range(clip.shape[1]):
        q0 = clip[:, j][:, None, :]
        edge = (clip[:, (j + 1) % clip.shape[1]] - clip[:, j])[:, None, :]
        k = poly.shape[1]
        idx = np.arange(k)[None, :]
        valid = idx < count[:, None]
        d = orient[:, None] * (edge[..., 0] * (poly[..., 1] - q0[..., 1]) - edge[..., 1] * (poly[..., 0] - q0[..., 0]))
        nxt_idx = (idx + 1) % np.maximum(count, 1)[:, None]
        d_next = np.take_along_axis(d, nxt_idx, axis=1)
        p_next = np.take_along_axis(poly, nxt_idx[..., None], axis=1)
        inside, inside_next = d >= 0, d_next >= 0
        emit_cur = valid & inside
        crossing = valid & (inside != inside_next)
        denom = np.where(crossing, d - d_next, 1.0)
        t = np.where(crossing, d / denom, 0.0)
        inter = poly + t[..., None] * (p_next - poly)
        n_emit = emit_cur.astype(np.int64) + crossing
        start = np.cumsum(n_emit, axis=1) - n_emit
        new_count = n_emit.sum(axis=1)
        width = max(int(new_count.max()), 1)
        out = np.zeros((n_pairs, width + 1, 2))  # the last slot absorbs writes that are not emitted
        pos_cur = np.where(emit_cur, start, width)
        pos_int = np.where(crossing, start + emit_cur, width)
        out[rows, pos_cur] = poly
        out[rows, pos_int] = inter
        poly, count = out[:, :width], new_count
    area = np.abs(_signed_areas(poly, count))
    area[count < 3] = 0.0
    area[np.abs(clip_area) <= 1e-12] = 0.0
    return area


def _iou_from_polys(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """IoU of paired convex polygons ``[P, K, 2]`` and ``[P, M, 2]``."""
    inter = _intersection_areas(a, b)
    union = np.abs(_signed_areas(a)) + np.abs(_signed_areas(b)) - inter
    with np.errstate(divide="ignore", invalid="ignore"):
        iou = np.where(union > 1e-12, inter / union, 0.0)
    return np.clip(iou, 0.0, 1.0)


def polygon_iou(poly_a, poly_b) -> float:
    """Exact IoU of two convex polygons ``[k, 2]`` and ``[m, 2]`` (vertices in order, either orientation)."""
    a = np.asarray(poly_a, dtype=np.float64)
    b = np.asarray(poly_b, dtype=np.float64)
    for name, p in (("poly_a", a), ("poly_b", b)):
        if p.ndim != 2 or p.shape[1] != 2 or p.shape[0] < 3:
            raise InputError(f"{name} must be an array of at least 3 points of shape [k, 2], not {list(p.shape)}.")
    return float(_iou_from_polys(a[None], b[None])[0])


def grasp_iou(a, b) -> float:
    """Exact IoU of two grasp rectangles ``[5]`` (theta is ignored beyond the rectangles' shapes)."""
    return float(iou_matrix(np.asarray(a).reshape(1, -1), np.asarray(b).reshape(1, -1))[0, 0])


def iou_matrix(a, b) -> np.ndarray:
    """Exact IoU ``float64 [N, M]`` between grasps ``a [N, 5]`` and ``b [M, 5]``.

    Pairs whose circumscribed circles do not meet are 0 without clipping; the rest are clipped in chunks.
    """
    ga, _ = _as_grasps(a, "a")
    gb, _ = _as_grasps(b, "b")
    out = np.zeros((ga.shape[0], gb.shape[0]))
    if out.size == 0:
        return out
    ca, cb = grasp_corners(ga[:, :5]), grasp_corners(gb[:, :5])
    ra = 0.5 * np.hypot(ga[:, 2], ga[:, 3])
    rb = 0.5 * np.hypot(gb[:, 2], gb[:, 3])
    dist = np.hypot(ga[:, None, 0] - gb[None, :, 0], ga[:, None, 1] - gb[None, :, 1])
    ii, jj = np.nonzero(dist < ra[:, None] + rb[None, :])
    for s in range(0, ii.shape[0], _PAIR_CHUNK):
        i, j = ii[s : s + _PAIR_CHUNK], jj[s : s + _PAIR_CHUNK]
        out[i, j] = _iou_from_polys(ca[i], cb[j])
    return out


# ----------------------------------------------------------------------------------------------------------
# The paper's success test


def success_matrix(
    preds, gts, iou_threshold: float = IOU_THRESHOLD, angle_threshold_rad: float = ANGLE_THRESHOLD_RAD
) -> np.ndarray:
    """Boolean ``[N, M]``: pred i matches gt j (IoU > iou_threshold and angle_diff < angle_threshold_rad)."""
    gp, _ = _as_grasps(preds, "preds")
    gg, _ = _as_grasps(gts, "gts")
    out = np.zeros((gp.shape[0], gg.shape[0]), dtype=bool)
    if out.size == 0:
        return out
    close = angle_diff(gp[:, None, 4], gg[None, :, 4]) < angle_threshold_rad
    rows = np.nonzero(close.any(axis=1))[0]
    cols = np.nonzero(close.any(axis=0))[0]
    if rows.size:
        iou = iou_matrix(gp[rows], gg[cols])
        out[np.ix_(rows, cols)] = (iou > iou_threshold) & close[np.ix_(rows, cols)]
    return out


def success_any(
    preds, gts, iou_threshold: float = IOU_THRESHOLD, angle_threshold_rad: float = ANGLE_THRESHOLD_RAD
) -> np.ndarray:
    """Boolean ``[N]``: each prediction succeeds against at least one ground-truth rectangle."""
    return success_matrix(preds, gts, iou_threshold, angle_threshold_rad).any(axis=1)


def grasp_success(
    pred, gts, iou_threshold: float = IOU_THRESHOLD, angle_threshold_rad: float = ANGLE_THRESHOLD_RAD
) -> bool:
    """The paper's test for one predicted grasp ``[5]``: IoU > 0.25 and |dtheta| < 30 deg (modulo pi) with
    ANY single ground-truth rectangle of ``gts [M, 5]``. No ground truth means failure."""
    return bool(success_any(np.asarray(pred).reshape(1, -1), gts, iou_threshold, angle_threshold_rad)[0])


def max_iou(pred, gts, angle_threshold_rad: float | None = None) -> float:
    """Best IoU of one grasp ``[5]`` with ``gts [M, 5]``; with ``angle_threshold_rad`` only among gts whose
    angle is within it (as the field's evaluators report). 0 when there is none."""
    gp, _ = _as_grasps(np.asarray(pred).reshape(1, -1), "pred")
    gg, _ = _as_grasps(gts, "gts")
    if gg.shape[0] == 0:
        return 0.0
    iou = iou_matrix(gp, gg)[0]
    if angle_threshold_rad is not None:
        iou = np.where(angle_diff(gp[0, 4], gg[:, 4]) < angle_threshold_rad, iou, 0.0)
    return float(iou.max())


# ----------------------------------------------------------------------------------------------------------
# Transforms


def transform_grasps(grasps, M) -> np.ndarray:
    """Map grasps ``[N, 5]`` (or scored ``[N, 6]``, score kept) through a 2-D affine ``M [2, 3]`` on pixel
    coordinates, ``p' = M[:, :2] @ p + M[:, 2]``.

    The centre maps exactly; the opening axis ``w u`` maps to ``A (w u)``, which gives the new theta and
    ``w``. For rotations, flips, uniform scales and translations the result is the exact image rectangle. A
    non-uniform scale turns a rotated rectangle into a parallelogram: then ``h`` is its height perpendicular
    to the new axis (area and opening kept). A mirror (det < 0) mirrors theta, e.g. a horizontal flip maps
    theta to -theta.
    """
    g, was_1d = _as_grasps(grasps)
    M = np.asarray(M, dtype=np.float64)
    if M.shape == (3, 3):
        M = M[:2]
    if M.shape != (2, 3):
        raise InputError(f"An affine transform must have shape [2, 3], not {list(M.shape)}.")
    A, b = M[:, :2], M[:, 2]
    out = g.copy()
    out[:, 0:2] = g[:, 0:2] @ A.T + b
    c, s = np.cos(g[:, 4]), np.sin(g[:, 4])
    axis = np.stack([c, -s], axis=-1) @ A.T  # image of the unit opening axis
    axis_len = np.linalg.norm(axis, axis=-1)
    out[:, 2] = g[:, 2] * axis_len
    with np.errstate(divide="ignore", invalid="ignore"):
        out[:, 3] = np.where(axis_len > 0, g[:, 3] * abs(np.linalg.det(A)) / axis_len, 0.0)
    out[:, 4] = normalize_theta(np.arctan2(-axis[:, 1], axis[:, 0]))
    return _grasp_out(out, was_1d)


def scale_grasps(grasps, sx: float, sy: float | None = None) -> np.ndarray:
    """Grasps after resizing the image by ``(sx, sy)`` (``sy`` defaults to ``sx``), as ``cv2.resize`` does."""
    sy = sx if sy is None else sy
    return transform_grasps(grasps, np.array([[sx, 0.0, 0.0], [0.0, sy, 0.0]]))


def crop_grasps(grasps, x0: float, y0: float) -> np.ndarray:
    """Grasps in a crop whose top-left corner is ``(x0, y0)`` in the original image (``image[y0:, x0:]``)."""
    return transform_grasps(grasps, np.array([[1.0, 0.0, -x0], [0.0, 1.0, -y0]]))


def flip_grasps(grasps, image_hw: tuple[int, int], horizontal: bool = True) -> np.ndarray:
    """Grasps after ``np.fliplr`` (``horizontal``) or ``np.flipud`` of an image of size ``(H, W)``."""
    h, w = image_hw
    M = np.array([[-1.0, 0.0, w], [0.0, 1.0, 0.0]]) if horizontal else np.array([[1.0, 0.0, 0.0], [0.0, -1.0, h]])
    return transform_grasps(grasps, M)


def rotation_matrix(angle_rad: float, center: tuple[float, float], scale: float = 1.0) -> np.ndarray:
    """Affine ``[2, 3]`` rotating by ``angle_rad`` counter-clockwise on screen about ``center`` (x, y).

    The same matrix as ``cv2.getRotationMatrix2D(center, degrees(angle_rad), scale)``, so a grasp's theta
    grows by ``angle_rad``. Warp the image with ``cv2.warpAffine(img, cv2_warp_matrix(M), (W, H))``.
    """
    a, b = scale * math.cos(angle_rad), scale * math.sin(angle_rad)
    cx, cy = center
    return np.array([[a, b, (1 - a) * cx - b * cy], [-b, a, b * cx + (1 - a) * cy]])


def rotate_grasps(grasps, angle_rad: float, center: tuple[float, float], scale: float = 1.0) -> np.ndarray:
    """Grasps after rotating the image by ``angle_rad`` (counter-clockwise on screen) about ``center``."""
    return transform_grasps(grasps, rotation_matrix(angle_rad, center, scale))


def cv2_warp_matrix(M) -> np.ndarray:
    """The matrix to give ``cv2.warpAffine`` for an affine ``M`` in this module's continuous coordinates.

    ``cv2.warpAffine`` puts pixel centres on integers; here they sit at ``+0.5``. Conjugating by that
    half-pixel shift makes the warped image and ``transform_grasps(g, M)`` agree exactly.
    """
    M = np.asarray(M, dtype=np.float64)[:2]
    A, b = M[:, :2], M[:, 2]
    half = np.array([0.5, 0.5])
    return np.concatenate([A, (b + A @ half - half)[:, None]], axis=1)


# ----------------------------------------------------------------------------------------------------------
# Letterbox: the grasp mapping of the model's letterbox (the image side is ``lgdkit.model.letterbox``)


class Letterbox(NamedTuple):
    """``x_dst = scale * x_src + pad_x`` (same for y); ``new_hw`` = resized image size before padding (the
    parameters ``lgdkit.model.letterbox.letterbox_fit`` gives)."""

    scale: float
    pad_x: int
    pad_y: int
    new_hw: tuple[int, int]


def letterbox_matrix(params: Letterbox) -> np.ndarray:
    """Affine ``[2, 3]`` from source pixels to letterboxed pixels."""
    s = params.scale
    return np.array([[s, 0.0, params.pad_x], [0.0, s, params.pad_y]])


def grasps_to_letterbox(grasps, params: Letterbox) -> np.ndarray:
    """Source-image grasps -> grasps in the letterboxed square."""
    return transform_grasps(grasps, letterbox_matrix(params))


def grasps_from_letterbox(grasps, params: Letterbox) -> np.ndarray:
    """Grasps in the letterboxed square -> source-image grasps."""
    s = params.scale
    return transform_grasps(grasps, np.array([[1 / s, 0.0, -params.pad_x / s], [0.0, 1 / s, -params.pad_y / s]]))


# ----------------------------------------------------------------------------------------------------------
# Dataset conventions


def _from_clockwise_deg_rows(rows, what: str, n_cols: int, xywh_cols: tuple[int, int, int, int],
                             theta_deg_col: int) -> np.ndarray:
    """Label rows ``[N, n_cols]`` whose angle is in degrees clockwise on screen -> grasps float32 ``[N, 5]``
    (``theta = -radians(theta_deg)``, normalised); ``what`` names the rows in the shape error."""
    r = np.asarray(rows, dtype=np.float64)
    if r.size == 0:
        return np.zeros((0, 5), dtype=np.float32)
    if r.ndim != 2 or r.shape[1] != n_cols:
        raise InputError(f"{what} must have shape [N, {n_cols}], not {list(r.shape)}.")
    theta = normalize_theta(-np.deg2rad(r[:, theta_deg_col]))
    return np.stack([r[:, c] for c in xywh_cols] + [theta], axis=-1).astype(np.float32)


def from_grasp_anything(rows) -> np.ndarray:
    """Grasp-Anything(++) label rows ``[N, 6] = (quality, x, y, w, h, theta_deg)`` -> grasps ``[N, 5]``.

    The quality column is dropped; ``w`` is the opening along the axis, ``h`` the jaw size.

    Angle derivation. The public decoder builds ``Grasp(center=[y, x], angle=-theta_deg / 180 * pi,
    length=w, width=h)`` and draws its opening axis from ``(x - w/2 cos a, y + w/2 sin a)`` to
    ``(x + w/2 cos a, y - w/2 sin a)``: the axis direction in (x, y) pixels is ``(cos a, -sin a)`` with
    ``a = -theta_deg * pi / 180``. Our axis is ``(cos theta, -sin theta)``, so ``theta = -radians(theta_deg)``
    (then normalised). "Image-row convention" there refers to its ``[row, col]`` point order, not to another
    angle sense: the file's ``theta_deg`` itself is measured clockwise on screen (from +x towards +y), and
    the sign flip turns it into our counter-clockwise angle.
    """
    return _from_clockwise_deg_rows(rows, "Grasp-Anything labels", 6, xywh_cols=(1, 2, 3, 4), theta_deg_col=5)


def to_grasp_anything(grasps, quality: float = 1.0) -> np.ndarray:
    """Grasps ``[N, 5]`` -> Grasp-Anything rows ``float32 [N, 6] = (quality, x, y, w, h, theta_deg)``."""
    g, _ = _as_grasps(grasps)
    q = np.full(g.shape[0], quality)
    return np.stack([q, g[:, 0], g[:, 1], g[:, 2], g[:, 3], -np.rad2deg(g[:, 4])], axis=-1).astype(np.float32)


def from_jacquard(rows) -> np.ndarray:
    """Jacquard rows ``[N, 5] = (x, y, theta_deg, w, h)`` (``*_grasps.txt``, ``x;y;theta;opening;jaw size``)
    -> grasps ``[N, 5]``.

    Jacquard's angle is clockwise on screen like Grasp-Anything's (the field's loader negates it the same
    way), so ``theta = -radians(theta_deg)``.
    """
    return _from_clockwise_deg_rows(rows, "Jacquard grasps", 5, xywh_cols=(0, 1, 3, 4), theta_deg_col=2)


def to_jacquard(grasps) -> np.ndarray:
    """Grasps ``[N, 5]`` -> Jacquard rows ``float32 [N, 5] = (x, y, theta_deg, w, h)``."""
    g, _ = _as_grasps(grasps)
    return np.stack([g[:, 0], g[:, 1], -np.rad2deg(g[:, 4]), g[:, 2], g[:, 3]], axis=-1).astype(np.float32)


def from_cornell(corners) -> np.ndarray:
    """Cornell rectangles ``[N, 4, 2]`` of (x, y) points, in file order (4 lines "x y" per rectangle in
    ``pcd*cpos.txt``) -> grasps ``[N, 5]``.

    In the field's reference loader the edge from the first to the second point is the gripper's opening
    (its "length", along the grasp axis) and the angle is ``atan2(-(y1 - y0), x1 - x0)``, counter-clockwise
    on screen: exactly our ``grasp_corners`` order and angle, so this is ``grasps_from_corners``. Rows with
    NaN corners (they exist in the files) come out as NaN rows: filter them with ``valid_grasps``.
    """
    return grasps_from_corners(corners)


def to_cornell(grasps) -> np.ndarray:
    """Grasps ``[N, 5]`` -> Cornell corner points ``[N, 4, 2]`` (x, y) in file order."""
    return grasp_corners(grasps)
