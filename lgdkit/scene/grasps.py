"""Grasp labels from a part mask: the Grasp-Anything(++) procedure with exact mask geometry.

For a target part (mask ``P``) of an object (mask ``O``) in a segmentation where ``free`` marks pixels with
no object at all (table, background):

1. Sample candidate closing lines: a point inside ``P`` and an angle ``theta``; the grasp axis is
   ``d = (cos theta, -sin theta)`` (docs/architecture.md).
2. March from the point along ``+d`` and ``-d`` in half-pixel steps; each jaw contact is where the line
   leaves ``P`` (sub-pixel: halfway between the last inside and the first outside sample). The line must
   leave into free space: if it runs into another part, object or the image border, the jaw would collide
   and the candidate is dropped. The jaws' footprints (``h`` long, ``margin`` outside each contact) must
   also be free.
3. Contact normals ``n1, n2`` are the gradients of the part's smoothed signed distance field (outward).
   The angle between the closing force and the inward normal is ``alpha_i``: ``cos a1 = n1 . d`` at the
   ``+d`` contact, ``cos a2 = -n2 . d`` at the other.
4. Score with the paper's surrogate ``T~ = (cos a1 + cos a2) / R``. Our R is the normalised torque arm
   ``R = 1 + |c - m| / r``: ``c`` the grasp centre, ``m`` the object mask's centroid and ``r`` the radius of
   the disc of the object's area (so R = 1 at the centroid, 2 one object-radius away; gravity's torque
   about the grasp grows with that distance). A grasp is positive when both contacts are inside the
   friction cone (``alpha_i <= atan(mu)``) and ``T~ >= min_score``.
5. Sort positives by ``T~`` and keep them greedily unless their rectangle overlaps a kept one by IoU >
   ``nms_iou`` (exact polygon IoU, ``lgdkit.geometry.iou_matrix``).

The rectangle: centre = the contacts' midpoint (checked to lie in ``P``), ``w`` = contact distance +
2 * margin, ``h`` = jaw size in pixels, theta normalised to [-pi/2, pi/2).
Pixel coordinates are continuous (pixel (i, j) covers [i, i+1] x [j, j+1]), as in ``lgdkit.geometry``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lgdkit.geometry import iou_matrix, normalize_theta


@dataclass
class LabelConfig:
    """Labelling parameters (pixels unless named otherwise).

    jaw_px: jaw size ``h``; margin_px: clearance added on each side (``w = contact distance + 2 margin``);
    max_open_px: the gripper's largest opening (candidates wider than it are dropped); min_width_px: thinner
    contact distances are dropped (mask noise); candidates: closing lines sampled; max_grasps: kept at most;
    mu: friction coefficient of the cone test; min_score: the T~ threshold; nms_iou: overlap suppression
    among the ``nms_pool`` best positives;
    normal_sigma_px: smoothing of the signed distance field before taking normals.
    """

    jaw_px: float = 8.0
    margin_px: float = 3.0
    max_open_px: float = 40.0
    min_width_px: float = 2.0
    candidates: int = 300
    max_grasps: int = 50
    mu: float = 0.5
    min_score: float = 0.6
    nms_iou: float = 0.5
    nms_pool: int = 60
    normal_sigma_px: float = 1.0


@dataclass
class GraspLabels:
    """Labels of one target. grasps: float32 [N, 5]; score: float32 [N] (T~); contacts: float32 [N, 2, 2]
    (x, y of the +d and -d contacts); cos_alpha: float32 [N, 2]; n_candidates, n_positive: before NMS."""

    grasps: np.ndarray
    score: np.ndarray
    contacts: np.ndarray
    cos_alpha: np.ndarray
    n_candidates: int
    n_positive: int


def _empty(n_candidates: int = 0, n_positive: int = 0) -> GraspLabels:
    z = np.zeros
    return GraspLabels(z((0, 5), np.float32), z(0, np.float32), z((0, 2, 2), np.float32), z((0, 2), np.float32),
                       n_candidates, n_positive)


def _lookup(mask: np.ndarray, pts: np.ndarray, outside: bool = False) -> np.ndarray:
    """Mask values at continuous points ``[..., 2]``; points off the image give ``outside``."""
    H, W = mask.shape
    ix, iy = np.floor(pts[..., 0]).astype(np.int64), np.floor(pts[..., 1]).astype(np.int64)
    ok = (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H)
    out = np.full(ix.shape, outside, dtype=bool)
    out[ok] = mask[iy[ok], ix[ok]]
    return out


def _normals(part_mask: np.ndarray, sigma: float) -> tuple[np.ndarray, np.ndarray]:
    import cv2

    m = part_mask.astype(np.uint8)
    d_in = cv2.distanceTransform(m, cv2.DIST_L2, 5)
    d_out = cv2.distanceTransform(1 - m, cv2.DIST_L2, 5)
    sdf = (d_out - d_in).astype(np.float32)
    if sigma > 0:
        sdf = cv2.GaussianBlur(sdf, (0, 0), sigma)
    gy, gx = np.gradient(sdf)
    return gx.astype(np.float32), gy.astype(np.float32)


def _bilinear(img: np.ndarray, pts: np.ndarray) -> np.ndarray:
    import cv2

    # cv2.remap samples at integer = pixel centre; our continuous coords have centres at +0.5.
    p = (pts.reshape(-1, 1, 2) - 0.5).astype(np.float32)
    return cv2.remap(img, p[..., 0], p[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE).reshape(
        pts.shape[:-1])


def label_grasps(part_mask: np.ndarray, object_mask: np.ndarray, free_mask: np.ndarray | None,
                 rng: np.random.Generator, config: LabelConfig | None = None) -> GraspLabels:
    """Positive grasp rectangles on a target part (module docstring); masks are bool [H, W].

    part_mask: the target part; object_mask: the whole target object (for R); free_mask: pixels where a jaw
    may go (no object at all; None: everything outside ``object_mask``). Returns up to
    ``config.max_grasps`` grasps sorted by T~, highest first.
    """
    cfg = config or LabelConfig()
    part_mask = np.asarray(part_mask, bool)
    object_mask = np.asarray(object_mask, bool)
    free_mask = ~object_mask if free_mask is None else np.asarray(free_mask, bool)
    ys, xs = np.nonzero(part_mask)
    if len(xs) < 4:
        return _empty()
    n = cfg.candidates
    pick = rng.integers(len(xs), size=n)
    start = np.stack([xs[pick], ys[pick]], axis=1) + rng.uniform(0.0, 1.0, size=(n, 2))
    theta = rng.uniform(-np.pi / 2, np.pi / 2, size=n)
    d = np.stack([np.cos(theta), -np.sin(theta)], axis=1)

    step = 0.5
    t = np.arange(0.0, cfg.max_open_px + step, step)  # a contact beyond max_open cannot be a grasp anyway
    contacts_t = []
    for sgn in (1.0, -1.0):
        pts = start[:, None, :] + sgn * t[None, :, None] * d[:, None, :]
        inside = _lookup(part_mask, pts)
        first_out = np.argmax(~inside, axis=1)  # 0 if the start is outside (cannot happen) or never leaves
        never = inside.all(axis=1)
        first_out[never] = len(t) - 1
        tc = (t[np.maximum(first_out - 1, 0)] + t[first_out]) / 2.0
        tc[never] = np.inf
        contacts_t.append(tc)
    t1, t2 = contacts_t
    ok = np.isfinite(t1) & np.isfinite(t2)
    width = t1 + t2
    ok &= (width >= cfg.min_width_px) & (width + 2 * cfg.margin_px <= cfg.max_open_px)

    # The jaws travel from outside: the line beyond each contact, up to and including the jaw, must be free,
    # and so must the jaw's footprint (h long, perpendicular to d, at margin beyond the contact).
    perp = np.stack([-d[:, 1], d[:, 0]], axis=1)
    s_along = np.arange(0.0, cfg.margin_px + 1.0 + 1e-6, 0.5)
    s_perp = np.linspace(-cfg.jaw_px / 2, cfg.jaw_px / 2, max(int(cfg.jaw_px) + 1, 3))
    for sgn, tc in ((1.0, t1), (-1.0, t2)):
        tc_f = np.where(np.isfinite(tc), tc, 0.0)
        base = start + sgn * tc_f[:, None] * d
        line = base[:, None, :] + sgn * (0.25 + s_along[None, :, None]) * d[:, None, :]
        ok &= _lookup(free_mask, line).all(axis=1)
        jaw_c = base + sgn * (cfg.margin_px + 0.5) * d
        foot = jaw_c[:, None, :] + s_perp[None, :, None] * perp[:, None, :]
        ok &= _lookup(free_mask, foot).all(axis=1)
    idx = np.nonzero(ok)[0]
    if len(idx) == 0:
        return _empty(n, 0)
    start, d, theta, t1, t2 = start[idx], d[idx], theta[idx], t1[idx], t2[idx]
    c1 = start + t1[:, None] * d
    c2 = start - t2[:, None] * d
    centre = (c1 + c2) / 2.0
    in_part = _lookup(part_mask, centre)

    gx, gy = _normals(part_mask, cfg.normal_sigma_px)

    def unit_normal(p):
        v = np.stack([_bilinear(gx, p), _bilinear(gy, p)], axis=-1)
        return v / np.maximum(np.linalg.norm(v, axis=-1, keepdims=True), 1e-9)

    n1, n2 = unit_normal(c1), unit_normal(c2)
    cos1 = np.sum(n1 * d, axis=1)
    cos2 = -np.sum(n2 * d, axis=1)
    oy, ox = np.nonzero(object_mask)
    m = np.array([ox.mean() + 0.5, oy.mean() + 0.5]) if len(ox) else centre.mean(axis=0)
    r = np.sqrt(max(len(ox), 1) / np.pi)
    R = 1.0 + np.linalg.norm(centre - m, axis=1) / r
    score = (cos1 + cos2) / R
    cone = np.cos(np.arctan(cfg.mu))
    pos = in_part & (cos1 >= cone) & (cos2 >= cone) & (score >= cfg.min_score)
    n_pos = int(pos.sum())
    if n_pos == 0:
        return _empty(n, 0)
    order = np.nonzero(pos)[0][np.argsort(-score[pos], kind="stable")]
    w = t1 + t2 + 2 * cfg.margin_px
    g = np.stack([centre[:, 0], centre[:, 1], w, np.full_like(w, cfg.jaw_px), normalize_theta(theta)], axis=1)
    # Near-duplicates (same 3-pixel cell and 10-degree bin) first collapse to their best member, so the
    # exact-IoU suppression below runs on a small pool.
    cell = np.stack([np.floor(g[order, 0] / 3), np.floor(g[order, 1] / 3),
                     np.floor((g[order, 4] + np.pi / 2) / np.radians(10))], axis=1)
    _, first = np.unique(cell, axis=0, return_index=True)
    order = order[np.sort(first)][: cfg.nms_pool]
    iou = iou_matrix(g[order], g[order])  # one batched call; greedy suppression on the matrix
    keep: list[int] = []
    for a in range(len(order)):
        if keep and iou[a, keep].max() > cfg.nms_iou:
            continue
        keep.append(a)
        if len(keep) >= cfg.max_grasps:
            break
    k = order[np.array(keep)]
    return GraspLabels(
        grasps=g[k].astype(np.float32), score=score[k].astype(np.float32),
        contacts=np.stack([c1[k], c2[k]], axis=1).astype(np.float32),
        cos_alpha=np.stack([cos1[k], cos2[k]], axis=1).astype(np.float32), n_candidates=n, n_positive=n_pos,
    )
