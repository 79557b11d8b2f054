"""ChArUco detection and board pose (OpenCV 5 API: ``CharucoDetector.detectBoard``, ``matchImagePoints``)."""

from __future__ import annotations

import logging
from dataclasses import dataclass

import cv2
import numpy as np

from lgdkit.calibration.board import BoardSpec, make_board
from lgdkit.calibration.se3 import make_T

log = logging.getLogger(__name__)

MIN_CORNERS = 6
"""Fewest ChArUco corners a view needs to count (a homography needs 4; 6 leaves some redundancy)."""


@dataclass
class BoardDetection:
    """The ChArUco corners found in one image."""

    corners_px: np.ndarray
    """``float32 [N, 2]`` corner positions, pixels (x right, y down)."""
    ids: np.ndarray
    """``int32 [N]`` ChArUco corner ids (index into :func:`~lgdkit.calibration.board.board_corners_m`)."""
    image_size: tuple[int, int]
    """(width, height) of the image, pixels."""

    def __len__(self) -> int:
        return int(self.ids.shape[0])


def to_gray(image: np.ndarray) -> np.ndarray:
    """``uint8 [H, W]`` from an RGB ``[H, W, 3]`` or grayscale image."""
    image = np.asarray(image)
    if image.dtype != np.uint8:
        raise ValueError(f"images must be uint8, got {image.dtype}")
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY)
    if image.ndim != 2:
        raise ValueError(f"an image must be [H, W] or [H, W, 3], got shape {image.shape}")
    return image


class BoardDetector:
    """Detects one board in images; build once, call per image (the OpenCV detector is reused)."""

    def __init__(self, spec: BoardSpec):
        self.spec = spec
        self.board = make_board(spec)
        self._detector = cv2.aruco.CharucoDetector(self.board)

    def detect(self, image: np.ndarray) -> BoardDetection:
        """Corners found in ``image`` (RGB or gray uint8); zero corners when the board is not seen."""
        gray = to_gray(image)
        corners, ids, _, _ = self._detector.detectBoard(gray)
        size = (gray.shape[1], gray.shape[0])
        if ids is None or len(ids) == 0:
            return BoardDetection(np.zeros((0, 2), np.float32), np.zeros((0,), np.int32), size)
        return BoardDetection(np.asarray(corners, np.float32).reshape(-1, 2),
                              np.asarray(ids, np.int32).reshape(-1), size)

    def usable(self, det: BoardDetection, min_corners: int = MIN_CORNERS) -> str | None:
        """``None`` if ``det`` can be used for calibration, else the reason (one phrase)."""
        if len(det) == 0:
            return "board not detected"
        if len(det) < min_corners:
            return f"only {len(det)} board corners detected (need {min_corners})"
        if self.board.checkCharucoCornersCollinear(det.ids.reshape(-1, 1)):
            return "the detected corners are collinear"
        return None

    def object_image_points(self, det: BoardDetection) -> tuple[np.ndarray, np.ndarray]:
        """Matched (board points ``float32 [N, 3]`` metres, image points ``float32 [N, 2]`` pixels)."""
        obj, img = self.board.matchImagePoints(det.corners_px.reshape(-1, 1, 2), det.ids.reshape(-1, 1))
        return np.asarray(obj, np.float32).reshape(-1, 3), np.asarray(img, np.float32).reshape(-1, 2)


def estimate_board_pose(obj_m: np.ndarray, img_px: np.ndarray, K: np.ndarray, dist: np.ndarray
                        ) -> tuple[np.ndarray, float]:
    """``T_camera_board`` (4x4) from matched points by PnP, and its reprojection RMS in pixels.

    IPPE (exact for planar targets) gives the start, Levenberg-Marquardt refines it.
    """
    obj = np.asarray(obj_m, np.float64).reshape(-1, 1, 3)
    img = np.asarray(img_px, np.float64).reshape(-1, 1, 2)
    ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_IPPE)
    if not ok:
        ok, rvec, tvec = cv2.solvePnP(obj, img, K, dist, flags=cv2.SOLVEPNP_ITERATIVE)
    if not ok:
        raise ValueError("solvePnP failed")
    rvec, tvec = cv2.solvePnPRefineLM(obj, img, K, dist, rvec, tvec)
    proj, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    rms = float(np.sqrt(np.mean(np.sum((proj.reshape(-1, 2) - img.reshape(-1, 2)) ** 2, axis=1))))
    return make_T(cv2.Rodrigues(rvec)[0], tvec.ravel()), rms


def project_points(T_camera_points: np.ndarray, points: np.ndarray, K: np.ndarray, dist: np.ndarray
                   ) -> np.ndarray:
    """Pixels ``[N, 2]`` of ``points`` ``[N, 3]`` given in a frame whose pose in the camera is the 4x4 argument."""
    rvec = cv2.Rodrigues(np.asarray(T_camera_points[:3, :3], np.float64))[0]
    tvec = np.asarray(T_camera_points[:3, 3], np.float64)
    proj, _ = cv2.projectPoints(np.asarray(points, np.float64).reshape(-1, 1, 3), rvec, tvec, K, dist)
    return proj.reshape(-1, 2)
