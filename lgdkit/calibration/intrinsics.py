"""Camera intrinsics from ChArUco views (``cv2.calibrateCamera``), with per-view error and bad-view rejection."""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from lgdkit.errors import CalibrationError

log = logging.getLogger(__name__)

# Which distortion coefficients (k1, k2, p1, p2, k3) are estimated; the others are held at zero.
DISTORTION_MODELS = {
    "none": cv2.CALIB_FIX_K1 | cv2.CALIB_FIX_K2 | cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
    "radial": cv2.CALIB_FIX_K3 | cv2.CALIB_ZERO_TANGENT_DIST,
    "standard": cv2.CALIB_FIX_K3,
    "full": 0,
}

MIN_INTRINSICS_VIEWS = 4


@dataclass
class IntrinsicsResult:
    """Output of :func:`calibrate_intrinsics`. View indices refer to the list passed in."""

    K: np.ndarray
    """``float64 [3, 3]`` camera matrix (fx, fy, cx, cy in pixels; OpenCV pixel centres)."""
    dist: np.ndarray
    """``float64 [5]`` distortion (k1, k2, p1, p2, k3), OpenCV's model."""
    image_size: tuple[int, int]
    """(width, height), pixels."""
    rms_px: float
    """Reprojection RMS over all corners of the used views, pixels."""
    per_view_rms_px: dict[int, float]
    """Reprojection RMS of each used view, pixels."""
    std_K: dict[str, float] = field(default_factory=dict)
    """Standard deviations of fx, fy, cx, cy from OpenCV's covariance, pixels."""
    rejected: list[tuple[int, str]] = field(default_factory=list)
    """(view index, reason) for views dropped as outliers."""

    @property
    def used(self) -> list[int]:
        return sorted(self.per_view_rms_px)


def _calibrate(obj, img, image_size, flags, K0=None):
    return cv2.calibrateCameraExtended(obj, img, image_size, K0, None, flags=flags)


def calibrate_intrinsics(obj_points: list[np.ndarray], img_points: list[np.ndarray], image_size: tuple[int, int],
                         distortion: str = "standard", max_view_rms_px: float = 1.0, outlier_factor: float = 3.0,
                         min_views: int = MIN_INTRINSICS_VIEWS) -> IntrinsicsResult:
    """Calibrate K and distortion from matched board points, dropping bad views one at a time.

    ``obj_points[i]``: ``[N_i, 3]`` board points (metres); ``img_points[i]``: ``[N_i, 2]`` pixels. A view is
    rejected when its RMS exceeds both ``max_view_rms_px`` and ``outlier_factor`` times the median view RMS
    (the worst first, then re-solve), never leaving fewer than ``min_views``.
    """
    if distortion not in DISTORTION_MODELS:
        raise CalibrationError(f"Unknown distortion model '{distortion}' (one of {', '.join(DISTORTION_MODELS)}).")
    if len(obj_points) < min_views:
        raise CalibrationError(f"Intrinsics need at least {min_views} usable board views, got {len(obj_points)}.")
    flags = DISTORTION_MODELS[distortion]
    keep = list(range(len(obj_points)))
    rejected: list[tuple[int, str]] = []
    while True:
        obj = [np.asarray(obj_points[i], np.float32).reshape(-1, 1, 3) for i in keep]
        img = [np.asarray(img_points[i], np.float32).reshape(-1, 1, 2) for i in keep]
        rms, K, dist, _, _, std_intr, _, per_view = _calibrate(obj, img, tuple(image_size), flags)
        per_view = np.asarray(per_view).reshape(-1)
        worst = int(np.argmax(per_view))
        limit = max(max_view_rms_px, outlier_factor * float(np.median(per_view)))
        if per_view[worst] <= limit or len(keep) <= min_views:
            break
        reason = f"reprojection {per_view[worst]:.2f} px > {limit:.2f} px"
        log.warning("view %d rejected for intrinsics: %s", keep[worst], reason)
        rejected.append((keep[worst], reason))
        keep.pop(worst)
    if not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CalibrationError("Camera calibration diverged: vary the board's tilt and position between views.")
    std = np.asarray(std_intr).reshape(-1)
    return IntrinsicsResult(
        K=np.asarray(K, np.float64), dist=np.asarray(dist, np.float64).reshape(-1)[:5],
        image_size=(int(image_size[0]), int(image_size[1])), rms_px=float(rms),
        per_view_rms_px={i: float(e) for i, e in zip(keep, per_view)},
        std_K={k: float(v) for k, v in zip(("fx", "fy", "cx", "cy"), std[:4])}, rejected=rejected)
