"""Hand-eye calibration, eye-to-hand and eye-in-hand, with every OpenCV solver and a joint refinement.

Both set-ups are one equation. For view i, with the measured board pose ``T_camera_board_i`` (PnP) and the
robot's ``T_base_flange_i``::

    T_camera_board_i = inv(X) @ M_i @ Y

    eye-to-hand (camera fixed, board on flange): X = T_base_camera,   M_i = T_base_flange_i,      Y = T_flange_board
    eye-in-hand (camera on flange, board fixed): X = T_flange_camera, M_i = inv(T_base_flange_i), Y = T_base_board

``cv2.calibrateHandEye`` (AX = XB) solves X given ``gripper2base = inv(M_i)``; ``cv2.calibrateRobotWorldHandEye``
(AX = ZB) solves both, with ``base2gripper = M_i``, ``gripper2cam = inv(X)``, ``base2world = inv(Y)``. Every
method is scored by the board-corner reprojection through the whole chain; the best one seeds a
Levenberg-Marquardt refinement of (X, Y) on that same reprojection error.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field

import cv2
import numpy as np

from lgdkit.calibration.se3 import inv_T, make_T, mean_transform, rotation_angle_deg, transform_error
from lgdkit.errors import CalibrationError

log = logging.getLogger(__name__)

MODES = ("eye-to-hand", "eye-in-hand")
HAND_EYE_METHODS = {
    "tsai": cv2.CALIB_HAND_EYE_TSAI,
    "park": cv2.CALIB_HAND_EYE_PARK,
    "horaud": cv2.CALIB_HAND_EYE_HORAUD,
    "andreff": cv2.CALIB_HAND_EYE_ANDREFF,
    "daniilidis": cv2.CALIB_HAND_EYE_DANIILIDIS,
}
ROBOT_WORLD_METHODS = {
    "shah": cv2.CALIB_ROBOT_WORLD_HAND_EYE_SHAH,
    "li": cv2.CALIB_ROBOT_WORLD_HAND_EYE_LI,
}
ALL_METHODS = tuple(HAND_EYE_METHODS) + tuple(ROBOT_WORLD_METHODS)
MIN_HAND_EYE_VIEWS = 5
MIN_ROTATION_DEG = 5.0
"""Relative rotations smaller than this carry no usable rotation-axis information."""
MIN_AXIS_SPREAD_DEG = 10.0
"""The relative-rotation axes must span at least this angle, else the motion is degenerate (one axis)."""


def frame_names(mode: str) -> tuple[str, str]:
    """(name of X, name of Y) for a mode: the transform the calibration is for, and the board's mounting."""
    check_mode(mode)
    return ("T_base_camera", "T_flange_board") if mode == "eye-to-hand" else ("T_flange_camera", "T_base_board")


def check_mode(mode: str) -> None:
    if mode not in MODES:
        raise CalibrationError(f"Unknown calibration mode '{mode}' (eye-to-hand or eye-in-hand).")


def robot_motions(T_base_flange: list[np.ndarray], mode: str) -> list[np.ndarray]:
    """The ``M_i`` of the module docstring."""
    check_mode(mode)
    return [np.asarray(T, np.float64) if mode == "eye-to-hand" else inv_T(np.asarray(T, np.float64))
            for T in T_base_flange]


def check_motion_diversity(T_base_flange: list[np.ndarray], min_rotation_deg: float = MIN_ROTATION_DEG,
                           min_axis_spread_deg: float = MIN_AXIS_SPREAD_DEG) -> dict:
    """Refuse robot motions that cannot determine a hand-eye transform; return their spread otherwise.

    Hand-eye needs relative rotations about at least two non-parallel axes; a set of poses that only turns
    about one axis (or barely turns) leaves the translation along that axis unobservable. Returns
    ``{"max_rotation_deg", "axis_spread_deg"}``; raises :class:`CalibrationError` with the reason.
    """
    Rs = [np.asarray(T, np.float64)[:3, :3] for T in T_base_flange]
    axes, max_angle = [], 0.0
    for i in range(len(Rs)):
        for j in range(i + 1, len(Rs)):
            R_rel = Rs[i].T @ Rs[j]  # in the flange frame: the same axes whichever way the camera is mounted
            angle = rotation_angle_deg(R_rel)
            max_angle = max(max_angle, angle)
            if min_rotation_deg <= angle <= 180.0 - min_rotation_deg:
                rvec = cv2.Rodrigues(R_rel)[0].ravel()
                axes.append(rvec / np.linalg.norm(rvec))
    if max_angle < min_rotation_deg or len(axes) < 2:
        raise CalibrationError(
            f"Degenerate robot motion: the flange rotates at most {max_angle:.1f} deg between views (need "
            f"> {min_rotation_deg:g} deg about at least two different axes); tilt the flange between views.")
    A = np.stack(axes)
    # Largest angle between two axes (a sign-free comparison: an axis and its opposite are the same axis).
    cos = np.clip(np.abs(A @ A.T), 0.0, 1.0)
    spread = float(np.degrees(np.arccos(cos.min())))
    if spread < min_axis_spread_deg:
        raise CalibrationError(
            f"Degenerate robot motion: every rotation between views is about one axis (spread {spread:.1f} deg "
            f"< {min_axis_spread_deg:g} deg), so part of the hand-eye transform is unobservable; rotate the "
            "flange about at least two different axes.")
    return {"max_rotation_deg": max_angle, "axis_spread_deg": spread}


@dataclass
class HandEyeSolution:
    """Output of :func:`solve_hand_eye`."""

    mode: str
    X: np.ndarray
    """The calibrated transform: ``T_base_camera`` (eye-to-hand) or ``T_flange_camera`` (eye-in-hand)."""
    Y: np.ndarray
    """The board's mounting: ``T_flange_board`` (eye-to-hand) or ``T_base_board`` (eye-in-hand)."""
    K: np.ndarray
    """``[3, 3]`` camera matrix the solution is consistent with (refined jointly if asked)."""
    dist: np.ndarray
    """``[5]`` distortion the solution is consistent with."""
    method: str
    """The method that gave ``X`` (``"<seed>+refined"`` after the joint refinement)."""
    reprojection_rms_px: float
    """Board corners reprojected through the whole chain (robot pose, X, Y, K), RMS over all views."""
    per_view: list[dict]
    """Per view: ``reprojection_rms_px``, ``translation_mm`` and ``rotation_deg`` of predicted vs PnP board pose."""
    methods: dict[str, dict] = field(default_factory=dict)
    """Every method tried: its reprojection RMS and its difference from ``X`` (``translation_mm``, ``rotation_deg``)."""
    motion: dict = field(default_factory=dict)
    """Spread of the robot motion (:func:`check_motion_diversity`)."""

    @property
    def names(self) -> tuple[str, str]:
        return frame_names(self.mode)


def _split(Ts):
    return [T[:3, :3].copy() for T in Ts], [T[:3, 3].reshape(3, 1).copy() for T in Ts]


def _solve_method(method: str, M: list[np.ndarray], C: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """(X, Y) by one OpenCV method."""
    R_c, t_c = _split(C)
    if method in HAND_EYE_METHODS:
        R_g, t_g = _split([inv_T(m) for m in M])
        R_x, t_x = cv2.calibrateHandEye(R_g, t_g, R_c, t_c, method=HAND_EYE_METHODS[method])
        X = make_T(R_x, t_x)
        Y = mean_transform([inv_T(m) @ X @ c for m, c in zip(M, C)])
        return X, Y
    R_b, t_b = _split(M)
    R_w, t_w, R_z, t_z = cv2.calibrateRobotWorldHandEye(R_c, t_c, R_b, t_b, method=ROBOT_WORLD_METHODS[method])
    return inv_T(make_T(R_z, t_z)), inv_T(make_T(R_w, t_w))


def _predict(X, Y, M):
    X_inv = inv_T(X)
    return [X_inv @ m @ Y for m in M]


def _reprojection(X, Y, M, obj, img, K, dist) -> np.ndarray:
    """Stacked pixel residuals of every corner of every view through the chain."""
    res = []
    for T_cb, o, i in zip(_predict(X, Y, M), obj, img):
        rvec = cv2.Rodrigues(T_cb[:3, :3])[0]
        proj, _ = cv2.projectPoints(np.asarray(o, np.float64).reshape(-1, 1, 3), rvec, T_cb[:3, 3], K, dist)
        res.append((proj.reshape(-1, 2) - np.asarray(i, np.float64).reshape(-1, 2)).ravel())
    return np.concatenate(res)


def _perturb(T, d):
    return T @ make_T(d[:3], d[3:])


def _unpack(X, Y, K, dist, p, free_dist):
    """Apply a parameter step: 6 + 6 twists for X and Y, then (if present) fx, fy, cx, cy and free dist terms."""
    X_new, Y_new = _perturb(X, p[:6]), _perturb(Y, p[6:12])
    if p.size == 12:
        return X_new, Y_new, K, dist
    K_new = K.copy()
    K_new[0, 0] += p[12]
    K_new[1, 1] += p[13]
    K_new[0, 2] += p[14]
    K_new[1, 2] += p[15]
    dist_new = dist.copy()
    dist_new[list(free_dist)] += p[16:]
    return X_new, Y_new, K_new, dist_new


def _refine(X, Y, M, obj, img, K, dist, refine_intrinsics: bool = False, free_dist=(), iterations: int = 50):
    """Levenberg-Marquardt on (X, Y) and optionally K and the free distortion terms, numeric Jacobian.

    With the robot poses known, this is a bundle adjustment with 12 (+4 + len(free_dist)) unknowns instead of
    6 per view: it pins the principal point far better than per-view PnP extrinsics do.
    """
    K, dist = np.asarray(K, np.float64).copy(), np.asarray(dist, np.float64).reshape(-1).copy()
    n = 12 + (4 + len(free_dist) if refine_intrinsics else 0)
    # Step sizes: radians / metres for the twists, pixels for K, unitless for distortion.
    eps = np.full(n, 1e-6)
    eps[12:16] = 1e-4
    lam = 1e-3
    r = _reprojection(X, Y, M, obj, img, K, dist)
    cost = float(r @ r)
    for _ in range(iterations):
        J = np.empty((r.size, n))
        for k in range(n):
            d = np.zeros(n)
            d[k] = eps[k]
            Xd, Yd, Kd, dd = _unpack(X, Y, K, dist, d, free_dist)
            J[:, k] = (_reprojection(Xd, Yd, M, obj, img, Kd, dd) - r) / eps[k]
        H, g = J.T @ J, J.T @ r
        while True:
            step = -np.linalg.solve(H + lam * np.diag(np.diag(H) + 1e-12), g)
            X_new, Y_new, K_new, dist_new = _unpack(X, Y, K, dist, step, free_dist)
            r_new = _reprojection(X_new, Y_new, M, obj, img, K_new, dist_new)
            cost_new = float(r_new @ r_new)
            if cost_new < cost:
                lam = max(lam / 10.0, 1e-9)
                break
            lam *= 10.0
            if lam > 1e8:
                return X, Y, K, dist
        converged = cost - cost_new < 1e-10 * max(cost, 1e-12)
        X, Y, K, dist, r, cost = X_new, Y_new, K_new, dist_new, r_new, cost_new
        if converged:
            break
    return X, Y, K, dist


def _rms(r: np.ndarray) -> float:
    """RMS pixel distance of stacked (dx, dy) residuals."""
    return float(np.sqrt(np.mean(np.sum(r.reshape(-1, 2) ** 2, axis=1))))


def solve_hand_eye(T_base_flange: list[np.ndarray], T_camera_board: list[np.ndarray], mode: str,
                   obj_points: list[np.ndarray], img_points: list[np.ndarray], K: np.ndarray, dist: np.ndarray,
                   method: str = "auto", refine: bool = True, refine_intrinsics: bool = False,
                   free_dist: tuple[int, ...] = (), min_views: int = MIN_HAND_EYE_VIEWS) -> HandEyeSolution:
    """Solve X (and Y) from paired robot and board poses; see the module docstring for the frames.

    ``obj_points[i]`` / ``img_points[i]``: the view's matched board corners (metres / pixels), used to score
    methods and to refine. ``method``: ``"auto"`` (the lowest reprojection of :data:`ALL_METHODS`) or one name.
    ``refine_intrinsics``: the refinement also adjusts fx, fy, cx, cy and the distortion terms whose indices
    (into k1, k2, p1, p2, k3) are in ``free_dist``; the solution's ``K`` / ``dist`` are the ones it ends with.
    Raises :class:`CalibrationError` for too few views or degenerate motion.
    """
    check_mode(mode)
    n = len(T_base_flange)
    if n != len(T_camera_board) or n != len(obj_points) or n != len(img_points):
        raise ValueError("robot poses, board poses and points must have one entry per view")
    if n < min_views:
        raise CalibrationError(f"Hand-eye calibration needs at least {min_views} usable views, got {n}.")
    if method != "auto" and method not in ALL_METHODS:
        raise CalibrationError(f"Unknown hand-eye method '{method}' (auto or one of {', '.join(ALL_METHODS)}).")
    motion = check_motion_diversity(T_base_flange)
    M = robot_motions(T_base_flange, mode)
    C = [np.asarray(T, np.float64) for T in T_camera_board]

    candidates: dict[str, tuple[np.ndarray, np.ndarray, float]] = {}
    for name in ALL_METHODS:
        try:
            X, Y = _solve_method(name, M, C)
        except cv2.error as err:
            log.warning("hand-eye method %s failed: %s", name, err)
            continue
        if not (np.all(np.isfinite(X)) and np.all(np.isfinite(Y))):
            log.warning("hand-eye method %s returned non-finite values", name)
            continue
        candidates[name] = (X, Y, _rms(_reprojection(X, Y, M, obj_points, img_points, K, dist)))
    if not candidates:
        raise CalibrationError("Every hand-eye solver failed on these views; check the robot poses match the images.")
    if method == "auto":
        seed = min(candidates, key=lambda k: candidates[k][2])
    elif method in candidates:
        seed = method
    else:
        raise CalibrationError(f"The hand-eye method '{method}' failed on these views; try --method auto.")
    X, Y, _ = candidates[seed]
    chosen = seed
    K, dist = np.asarray(K, np.float64), np.asarray(dist, np.float64).reshape(-1)
    if refine:
        X, Y, K, dist = _refine(X, Y, M, obj_points, img_points, K, dist, refine_intrinsics, free_dist)
        chosen = f"{seed}+refined"
    r_all = _reprojection(X, Y, M, obj_points, img_points, K, dist)
    per_view = []
    for m, T_pred, T_meas, o, i in zip(M, _predict(X, Y, M), C, obj_points, img_points):
        r = _reprojection(X, Y, [m], [o], [i], K, dist)
        dt, dr = transform_error(T_pred, T_meas)
        per_view.append({"reprojection_rms_px": _rms(r), "translation_mm": dt, "rotation_deg": dr})
    methods = {}
    for name, (Xm, _, rms) in candidates.items():
        dt, dr = transform_error(Xm, X)
        methods[name] = {"reprojection_rms_px": rms, "translation_mm": dt, "rotation_deg": dr}
    return HandEyeSolution(mode=mode, X=X, Y=Y, K=K, dist=dist, method=chosen, reprojection_rms_px=_rms(r_all),
                           per_view=per_view, methods=methods, motion=motion)
