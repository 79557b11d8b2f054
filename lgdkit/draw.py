"""Drawing helpers for ``detect`` and ``data show``: grasp overlays, masks, heatmaps and captions.

Every function takes ``uint8 [H, W, 3]`` RGB (a ``[H, W]`` grey image is accepted and made RGB) and returns a
new image; the input is never modified. Grasps use the conventions of ``lgdkit.geometry`` (continuous pixel
coordinates, ``[N, 5]`` or scored ``[N, 6]``).
"""

from __future__ import annotations

import cv2
import numpy as np

from lgdkit.errors import InputError
from lgdkit.geometry import grasp_corners

BEST_COLOR = (0, 230, 0)
OTHER_COLOR = (255, 170, 0)
HALO_COLOR = (0, 0, 0)

_SHIFT = 4  # cv2 sub-pixel bits: vertices are drawn at 1/16-pixel precision
_FONT = cv2.FONT_HERSHEY_SIMPLEX


def _rgb_copy(image) -> np.ndarray:
    img = np.asarray(image)
    if img.dtype != np.uint8:
        raise InputError(f"Images to draw on must be uint8, not {img.dtype}.")
    if img.ndim == 2:
        return np.repeat(img[..., None], 3, axis=2)
    if img.ndim == 3 and img.shape[2] == 1:
        return np.repeat(img, 3, axis=2)
    if img.ndim != 3 or img.shape[2] != 3:
        raise InputError(f"Images to draw on must have shape [H, W, 3], not {list(img.shape)}.")
    return np.ascontiguousarray(img).copy()


def _score_color(s: float) -> tuple[int, int, int]:
    """Red (0) -> yellow (0.5) -> green (1)."""
    s = float(np.clip(s, 0.0, 1.0))
    if s < 0.5:
        return (230, int(round(60 + 340 * s)), 30)
    return (int(round(230 - 400 * (s - 0.5))), 230, 30)


def _fixed(points: np.ndarray) -> np.ndarray:
    """Continuous pixel coordinates -> cv2 pixel-centre coordinates in fixed point."""
    return np.round((np.asarray(points, np.float64) - 0.5) * (1 << _SHIFT)).astype(np.int32)


def _line(img, p, q, color, thickness):
    cv2.line(img, tuple(int(v) for v in p), tuple(int(v) for v in q), color, thickness, cv2.LINE_AA, _SHIFT)


def draw_grasps(
    image,
    grasps,
    color: tuple[int, int, int] | None = None,
    thickness: int = 2,
    scores=None,
    max_grasps: int | None = None,
) -> np.ndarray:
    """Grasp rectangles over ``image``: the two jaws as thick lines, the rectangle thin, a dot at the centre.

    ``grasps`` is ``[N, 5]`` or scored ``[N, 6]`` (the last column is used as ``scores`` when none are given).
    With scores, grasps are drawn best first and coloured red -> yellow -> green by score (min-max over the
    drawn ones); without, the first grasp is taken as the best. ``color`` forces one colour for all. The best
    grasp is always highlighted (thicker, dark outline, drawn on top). ``max_grasps`` keeps the best ones.
    """
    out = _rgb_copy(image)
    g = np.asarray(grasps, dtype=np.float64)
    if g.size == 0:
        return out
    if g.ndim == 1:
        g = g[None]
    if g.ndim != 2 or g.shape[1] not in (5, 6):
        raise InputError(f"Grasps to draw must have shape [N, 5] or [N, 6], not {list(g.shape)}.")
    if scores is None and g.shape[1] == 6:
        scores = g[:, 5]
    if scores is not None:
        scores = np.asarray(scores, dtype=np.float64).reshape(-1)
        if scores.shape[0] != g.shape[0]:
            raise InputError(f"Got {scores.shape[0]} scores for {g.shape[0]} grasps.")
        order = np.argsort(-scores, kind="stable")
        g, scores = g[order], scores[order]
    if max_grasps is not None:
        g = g[: max(int(max_grasps), 0)]
        scores = None if scores is None else scores[: g.shape[0]]
    finite = np.isfinite(g[:, :5]).all(axis=1)
    if not finite.any():
        return out

    if scores is not None:
        lo, hi = np.nanmin(scores[finite]), np.nanmax(scores[finite])
        norm = (scores - lo) / (hi - lo) if hi > lo else np.ones_like(scores)
    thin = max(1, thickness // 2)
    corners = grasp_corners(g[:, :5])
    # Draw from the worst to the best so the best ends on top.
    for i in reversed(range(g.shape[0])):
        if not finite[i]:
            continue
        best = i == 0
        if color is not None:
            c = tuple(int(v) for v in color)
        elif scores is not None:
            c = _score_color(norm[i])
        else:
            c = BEST_COLOR if best else OTHER_COLOR
        p = _fixed(corners[i])
        centre = _fixed(g[i, :2])
        jaw_t = thickness + 1 if best else thickness
        if best:  # a dark outline keeps the best grasp readable on any background
            cv2.polylines(out, [p], True, HALO_COLOR, thin + 2, cv2.LINE_AA, _SHIFT)
            _line(out, p[1], p[2], HALO_COLOR, jaw_t + 2)
            _line(out, p[3], p[0], HALO_COLOR, jaw_t + 2)
        cv2.polylines(out, [p], True, c, thin, cv2.LINE_AA, _SHIFT)
        _line(out, p[1], p[2], c, jaw_t)
        _line(out, p[3], p[0], c, jaw_t)
        radius = (max(2, thickness + (1 if best else 0))) << _SHIFT
        cv2.circle(out, tuple(int(v) for v in centre), radius, c, -1, cv2.LINE_AA, _SHIFT)
    return out


def overlay_mask(image, mask, color: tuple[int, int, int] = (255, 0, 0), alpha: float = 0.45) -> np.ndarray:
    """Tint the pixels of ``mask [H, W]`` (bool, or nonzero) with ``color`` and outline the region."""
    out = _rgb_copy(image)
    m = np.asarray(mask)
    if m.shape != out.shape[:2]:
        raise InputError(f"The mask is {list(m.shape)} but the image is {list(out.shape[:2])}.")
    m = m.astype(bool)
    if not m.any():
        return out
    tint = np.asarray(color, dtype=np.float32)
    out[m] = np.round((1 - alpha) * out[m].astype(np.float32) + alpha * tint).astype(np.uint8)
    contours, _ = cv2.findContours(m.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    cv2.drawContours(out, contours, -1, tuple(int(v) for v in color), 1, cv2.LINE_AA)
    return out


def overlay_heatmap(image, heat, alpha: float = 0.5, colormap: str = "turbo") -> np.ndarray:
    """Blend a colour-mapped ``heat [h, w]`` (any range; resized to the image if smaller, e.g. a 14x14
    attention map) over ``image``. Values are min-max normalised; NaN counts as the minimum; a constant
    map shows as the colormap's low end. ``colormap``: "turbo" or "jet"."""
    out = _rgb_copy(image)
    h = np.asarray(heat, dtype=np.float64)
    if h.ndim != 2 or h.size == 0:
        raise InputError(f"A heatmap must be a 2-D array, not of shape {list(h.shape)}.")
    maps = {"turbo": cv2.COLORMAP_TURBO, "jet": cv2.COLORMAP_JET}
    if colormap not in maps:
        raise InputError(f"Unknown colormap {colormap!r}; use one of {sorted(maps)}.")
    finite = np.isfinite(h)
    if finite.any():
        lo, hi = h[finite].min(), h[finite].max()
        h = np.where(finite, h, lo)
        h = (h - lo) / (hi - lo) if hi > lo else np.zeros_like(h)
    else:
        h = np.zeros_like(h)
    if h.shape != out.shape[:2]:
        h = cv2.resize(h.astype(np.float32), (out.shape[1], out.shape[0]), interpolation=cv2.INTER_LINEAR)
    u8 = np.round(np.clip(h, 0, 1) * 255).astype(np.uint8)
    colored = cv2.cvtColor(cv2.applyColorMap(u8, maps[colormap]), cv2.COLOR_BGR2RGB)
    return cv2.addWeighted(out, 1 - alpha, colored, alpha, 0.0)


def _wrap(text: str, max_width_px: int, scale: float, thickness: int) -> list[str]:
    """Greedy word wrap of ``text`` to ``max_width_px`` as rendered; words too long alone are split."""

    def fits(s: str) -> bool:
        return cv2.getTextSize(s, _FONT, scale, thickness)[0][0] <= max_width_px

    lines: list[str] = []
    for para in text.splitlines() or [""]:
        line = ""
        for word in para.split():
            while not fits(word):  # split an over-long word at the longest prefix that fits
                cut = max(1, next((k for k in range(len(word) - 1, 0, -1) if fits(word[:k])), 1))
                if line:
                    lines.append(line)
                    line = ""
                lines.append(word[:cut])
                word = word[cut:]
            candidate = f"{line} {word}" if line else word
            if fits(candidate):
                line = candidate
            else:
                lines.append(line)
                line = word
        lines.append(line)
    return lines


def draw_caption(
    image,
    text: str,
    position: str = "bottom",
    font_scale: float | None = None,
    text_color: tuple[int, int, int] = (255, 255, 255),
    bar_color: tuple[int, int, int] = (24, 24, 24),
) -> np.ndarray:
    """A caption bar above (``position="top"``) or below the image; the canvas grows so nothing is covered.

    Long text wraps to the image width; newlines start new lines. The font scales with the image width unless
    ``font_scale`` is given. OpenCV's fonts are ASCII: other characters show as ``?``.
    """
    if position not in ("top", "bottom"):
        raise InputError(f"Caption position must be 'top' or 'bottom', not {position!r}.")
    img = _rgb_copy(image)
    text = "".join(ch if 32 <= ord(ch) < 127 or ch == "\n" else "?" for ch in str(text))
    if not text.strip():
        return img
    width = img.shape[1]
    scale = font_scale if font_scale is not None else float(np.clip(width / 640 * 0.6, 0.35, 1.2))
    thick = 1 if scale < 0.8 else 2
    margin = max(4, int(round(8 * scale / 0.6)))
    lines = _wrap(text, max(1, width - 2 * margin), scale, thick)
    (_, text_h), baseline = cv2.getTextSize("Ag", _FONT, scale, thick)
    line_h = text_h + baseline + max(2, int(round(4 * scale)))
    bar = np.empty((2 * margin + line_h * len(lines), width, 3), np.uint8)
    bar[:] = bar_color
    for k, line in enumerate(lines):
        y = margin + k * line_h + text_h
        cv2.putText(bar, line, (margin, y), _FONT, scale, tuple(int(v) for v in text_color), thick, cv2.LINE_AA)
    return np.concatenate([bar, img] if position == "top" else [img, bar], axis=0)


def side_by_side(*images, gap: int = 4, background: tuple[int, int, int] = (255, 255, 255)) -> np.ndarray:
    """Images left to right on one canvas (heights may differ: shorter ones are padded at the bottom)."""
    imgs = [_rgb_copy(im) for im in images]
    if not imgs:
        raise InputError("side_by_side needs at least one image.")
    height = max(im.shape[0] for im in imgs)
    width = sum(im.shape[1] for im in imgs) + gap * (len(imgs) - 1)
    out = np.empty((height, width, 3), np.uint8)
    out[:] = background
    x = 0
    for im in imgs:
        out[: im.shape[0], x : x + im.shape[1]] = im
        x += im.shape[1] + gap
    return out
