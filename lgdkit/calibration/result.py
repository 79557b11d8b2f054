"""The calibration file: intrinsics + the camera-robot transform, with explicit frame names, and its loader.

A file (JSON) holds::

    kind "lgdkit-calibration", version 1, mode "eye-to-hand" | "eye-in-hand", robot_profile, flange_link,
    date (UTC ISO),
    image_size [width, height], K [3x3], dist [k1 k2 p1 p2 k3],
    T_base_camera (eye-to-hand) or T_flange_camera (eye-in-hand) [4x4, metres],
    T_flange_board or T_base_board [4x4], method, residuals {...}, methods {...}, views {...}, board {...}

``load_calibration`` refuses, with one sentence, a file that is not one of these, is internally inconsistent,
or was made for another robot profile or image size.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from lgdkit.calibration.handeye import MODES, frame_names
from lgdkit.calibration.se3 import is_rigid
from lgdkit.errors import CalibrationError, InputError
from lgdkit.jsonio import read_json

CALIBRATION_KIND = "lgdkit-calibration"
CALIBRATION_VERSION = 1


@dataclass
class CalibrationResult:
    """A camera-robot calibration. ``T`` is ``T_base_camera`` (eye-to-hand) or ``T_flange_camera`` (eye-in-hand)."""

    mode: str
    """``"eye-to-hand"`` (camera fixed, board on the flange) or ``"eye-in-hand"`` (camera on the flange)."""
    robot_profile: str
    """Name of the robot profile (``robots/<name>.toml``) the calibration was made with."""
    image_size: tuple[int, int]
    """(width, height) of the images the intrinsics are for, pixels."""
    K: np.ndarray
    """``float64 [3, 3]`` camera matrix, pixels."""
    dist: np.ndarray
    """``float64 [5]`` OpenCV distortion (k1, k2, p1, p2, k3)."""
    T: np.ndarray
    """``float64 [4, 4]`` the calibrated transform (metres), named by :attr:`transform_name`."""
    T_board: np.ndarray
    """``float64 [4, 4]`` where the board was: ``T_flange_board`` (eye-to-hand) or ``T_base_board`` (eye-in-hand)."""
    method: str
    """Solver that produced ``T`` (e.g. ``"park+refined"``)."""
    residuals: dict = field(default_factory=dict)
    """Reprojection and pose residuals (``reprojection_rms_px``, ``intrinsics_rms_px``, ``translation_rms_mm``,
    ``rotation_rms_deg``, ``per_view``)."""
    methods: dict = field(default_factory=dict)
    """Every hand-eye method tried and its difference from ``T`` (``translation_mm``, ``rotation_deg``)."""
    views: dict = field(default_factory=dict)
    """``used`` (count), ``skipped`` (list of ``{"view", "reason"}``)."""
    board: dict = field(default_factory=dict)
    """The board spec used."""
    date: str = ""
    """When the calibration was computed, UTC ISO 8601."""
    flange_link: str = ""
    """The robot link whose pose the views recorded as the "flange" (the sim backend: the profile's tcp_link)."""

    @property
    def transform_name(self) -> str:
        return frame_names(self.mode)[0]

    @property
    def board_transform_name(self) -> str:
        return frame_names(self.mode)[1]

    def T_base_camera(self, T_base_flange: np.ndarray | None = None) -> np.ndarray:
        """The camera's pose in the robot base: fixed (eye-to-hand), or at the given flange pose (eye-in-hand)."""
        if self.mode == "eye-to-hand":
            return self.T.copy()
        if T_base_flange is None:
            raise InputError("An eye-in-hand calibration needs the flange pose to give T_base_camera.")
        return np.asarray(T_base_flange, np.float64) @ self.T

    def to_dict(self) -> dict:
        return {
            "kind": CALIBRATION_KIND, "version": CALIBRATION_VERSION, "mode": self.mode,
            "robot_profile": self.robot_profile, "flange_link": self.flange_link, "date": self.date or now_iso(),
            "image_size": [int(self.image_size[0]), int(self.image_size[1])],
            "K": np.asarray(self.K).tolist(), "dist": np.asarray(self.dist).reshape(-1).tolist(),
            self.transform_name: np.asarray(self.T).tolist(),
            self.board_transform_name: np.asarray(self.T_board).tolist(),
            "method": self.method, "residuals": self.residuals, "methods": self.methods,
            "views": self.views, "board": self.board,
        }


def now_iso() -> str:
    return _dt.datetime.now(_dt.timezone.utc).replace(microsecond=0).isoformat()


def save_calibration(path: str | Path, result: CalibrationResult) -> Path:
    """Write ``result`` as JSON (re-read and validated before returning, so a written file always loads)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if not result.date:
        result.date = now_iso()
    path.write_text(json.dumps(result.to_dict(), indent=2) + "\n")
    load_calibration(path, expect_profile=result.robot_profile, expect_size=result.image_size)
    return path


def _matrix(d: dict, key: str, shape: tuple, where: str) -> np.ndarray:
    if key not in d:
        raise CalibrationError(f"{where} has no '{key}'.")
    try:
        a = np.asarray(d[key], dtype=np.float64)
    except (TypeError, ValueError):
        raise CalibrationError(f"{where}: '{key}' is not a numeric array.") from None
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise CalibrationError(f"{where}: '{key}' must be a finite {'x'.join(map(str, shape))} array, "
                               f"got shape {a.shape}.")
    return a


# A camera's focal length lies between these multiples of its image's larger side (a ~170-degree lens to a
# ~1-degree telephoto); distortion coefficients beyond MAX_DISTORTION describe no lens OpenCV can undistort.
FOCAL_RANGE = (0.05, 50.0)
MAX_DISTORTION = 50.0


def check_intrinsics(K: np.ndarray, dist: np.ndarray, image_size: tuple[int, int], where: str) -> None:
    """Refuse intrinsics no camera has: fx, fy in ``FOCAL_RANGE`` x the larger image side, the principal point
    inside the image, zero skew row entries, finite distortion within ``MAX_DISTORTION``."""
    w, h = image_size
    lo, hi = FOCAL_RANGE[0] * max(w, h), FOCAL_RANGE[1] * max(w, h)
    if not np.allclose(K[2], [0, 0, 1]) or K[1, 0] != 0 or K[2, 0] != 0:
        raise CalibrationError(f"{where}: K is not a camera matrix (last row 0 0 1, K[1][0] = 0).")
    for name, f in (("fx", K[0, 0]), ("fy", K[1, 1])):
        if not lo <= f <= hi:
            raise CalibrationError(f"{where}: {name} = {f:g} px is no camera's focal length for {w}x{h} images "
                                   f"(expected {lo:g} to {hi:g}).")
    for name, c, n in (("cx", K[0, 2], w), ("cy", K[1, 2], h)):
        if not 0.0 <= c <= n:
            raise CalibrationError(f"{where}: the principal point {name} = {c:g} px lies outside the {w}x{h} image.")
    if abs(K[0, 1]) > 0.1 * K[0, 0]:
        raise CalibrationError(f"{where}: the skew K[0][1] = {K[0, 1]:g} is not a camera's.")
    if not np.all(np.abs(dist) <= MAX_DISTORTION):
        raise CalibrationError(f"{where}: distortion coefficients {np.asarray(dist).tolist()} are beyond "
                               f"+-{MAX_DISTORTION:g}: no lens has them.")


def calibration_from_dict(d, where: str = "The calibration file") -> CalibrationResult:
    """Validate a parsed calibration file; raises :class:`CalibrationError` naming the first problem."""
    if not isinstance(d, dict) or d.get("kind") != CALIBRATION_KIND:
        raise CalibrationError(f"{where} is not an lgdkit calibration file (no kind '{CALIBRATION_KIND}').")
    if d.get("version") != CALIBRATION_VERSION:
        raise CalibrationError(f"{where} has version {d.get('version')!r}; this lgdkit reads version "
                               f"{CALIBRATION_VERSION}.")
    mode = d.get("mode")
    if mode not in MODES:
        raise CalibrationError(f"{where} has mode {mode!r}; expected eye-to-hand or eye-in-hand.")
    name, board_name = frame_names(mode)
    other = frame_names(MODES[1 - MODES.index(mode)])[0]
    if other in d:
        raise CalibrationError(f"{where} is {mode} but holds '{other}'; it is inconsistent.")
    profile = d.get("robot_profile")
    if not isinstance(profile, str) or not profile:
        raise CalibrationError(f"{where} has no robot_profile.")
    size = d.get("image_size")
    if (not isinstance(size, list) or len(size) != 2 or not all(isinstance(v, int) and v > 0 for v in size)):
        raise CalibrationError(f"{where}: image_size must be [width, height] in pixels, got {size!r}.")
    K = _matrix(d, "K", (3, 3), where)
    dist = _matrix(d, "dist", (5,), where)
    check_intrinsics(K, dist, (size[0], size[1]), where)
    T = _matrix(d, name, (4, 4), where)
    T_board = _matrix(d, board_name, (4, 4), where)
    for key, M in ((name, T), (board_name, T_board)):
        if not is_rigid(M):
            raise CalibrationError(f"{where}: '{key}' is not a rigid transform (orthonormal rotation, last row "
                                   "0 0 0 1).")
    if not math.isfinite(float(np.abs(T[:3, 3]).max())) or np.abs(T[:3, 3]).max() > 10.0:
        raise CalibrationError(f"{where}: '{name}' puts the camera over 10 m away; translations are metres.")
    for key in ("residuals", "methods", "views", "board"):
        if not isinstance(d.get(key, {}), dict):
            raise CalibrationError(f"{where}: '{key}' must be an object.")
    return CalibrationResult(
        mode=mode, robot_profile=profile, image_size=(size[0], size[1]), K=K, dist=dist, T=T, T_board=T_board,
        method=str(d.get("method", "")), residuals=d.get("residuals", {}), methods=d.get("methods", {}),
        views=d.get("views", {}), board=d.get("board", {}), date=str(d.get("date", "")),
        flange_link=str(d.get("flange_link", "")))


def load_calibration(path: str | Path, expect_profile: str | None = None,
                     expect_size: tuple[int, int] | None = None) -> CalibrationResult:
    """Read and validate a calibration file.

    ``expect_profile``: the robot profile in use; ``expect_size``: (width, height) of the camera's images.
    A file made for another profile or image size is refused (a transform for another robot, or intrinsics
    for another resolution, would silently send the gripper to the wrong place).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"Calibration file '{path}' does not exist (make one with 'lgdkit calibrate').")
    d = read_json(path, "Calibration file", CalibrationError)
    result = calibration_from_dict(d, where=f"Calibration file '{path}'")
    if expect_profile is not None and result.robot_profile != expect_profile:
        raise CalibrationError(f"Calibration file '{path}' is for robot profile '{result.robot_profile}', not "
                               f"'{expect_profile}'; calibrate this setup with 'lgdkit calibrate'.")
    if expect_size is not None and tuple(result.image_size) != tuple(int(v) for v in expect_size):
        w, h = result.image_size
        raise CalibrationError(f"Calibration file '{path}' is for {w}x{h} images, but the camera gives "
                               f"{int(expect_size[0])}x{int(expect_size[1])}; calibrate at this resolution.")
    return result


INTRINSICS_KIND = "lgdkit-camera-intrinsics"


def save_intrinsics(path: str | Path, K: np.ndarray, dist: np.ndarray, image_size: tuple[int, int],
                    extra: dict | None = None) -> Path:
    """Write a camera-only intrinsics file (``lgdkit calibrate intrinsics``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    d = {"kind": INTRINSICS_KIND, "version": CALIBRATION_VERSION, "date": now_iso(),
         "image_size": [int(image_size[0]), int(image_size[1])], "K": np.asarray(K).tolist(),
         "dist": np.asarray(dist).reshape(-1).tolist(), **(extra or {})}
    path.write_text(json.dumps(d, indent=2) + "\n")
    load_intrinsics(path)
    return path


def load_intrinsics(path: str | Path, expect_size: tuple[int, int] | None = None
                    ) -> tuple[np.ndarray, np.ndarray, tuple[int, int]]:
    """(K, dist, image_size) from an intrinsics file or a full calibration file."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"Intrinsics file '{path}' does not exist.")
    d = read_json(path, "Intrinsics file", CalibrationError)
    where = f"Intrinsics file '{path}'"
    if isinstance(d, dict) and d.get("kind") == CALIBRATION_KIND:
        r = calibration_from_dict(d, where)
        K, dist, size = r.K, r.dist, r.image_size
    elif isinstance(d, dict) and d.get("kind") == INTRINSICS_KIND:
        size = d.get("image_size")
        if not isinstance(size, list) or len(size) != 2 or not all(isinstance(v, int) and v > 0 for v in size):
            raise CalibrationError(f"{where}: image_size must be [width, height] in pixels.")
        K, dist = _matrix(d, "K", (3, 3), where), _matrix(d, "dist", (5,), where)
        size = (size[0], size[1])
        check_intrinsics(K, dist, size, where)
    else:
        raise CalibrationError(f"{where} is neither an lgdkit intrinsics file nor a calibration file.")
    if expect_size is not None and tuple(size) != tuple(expect_size):
        raise CalibrationError(f"{where} is for {size[0]}x{size[1]} images, but these are "
                               f"{expect_size[0]}x{expect_size[1]}.")
    return K, dist, (int(size[0]), int(size[1]))
