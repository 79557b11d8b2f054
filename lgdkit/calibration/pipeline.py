"""One calibration path for every setup: views (image + robot flange pose) -> detect -> intrinsics -> PnP ->
hand-eye -> :class:`~lgdkit.calibration.result.CalibrationResult`.

Views come from a rig (a robot that moves and a camera that captures: the pybullet sim, or a real backend) or
from files (a CSV of flange poses and a folder of images, for robots driven by another tool).
"""

from __future__ import annotations

import csv
import logging
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Protocol, Sequence

import cv2
import numpy as np

from lgdkit.calibration.board import BoardSpec
from lgdkit.calibration.detect import MIN_CORNERS, BoardDetector, estimate_board_pose
from lgdkit.calibration.handeye import MIN_HAND_EYE_VIEWS, check_mode, frame_names, solve_hand_eye
from lgdkit.calibration.intrinsics import DISTORTION_MODELS, calibrate_intrinsics
from lgdkit.calibration.result import CalibrationResult, now_iso
from lgdkit.calibration.se3 import is_rigid, make_T
from lgdkit.errors import BackendError, CalibrationError, InputError, UnreachableError
from lgdkit.logutil import progress
from lgdkit.se3 import R_to_quat_xyzw, quat_xyzw_to_R

log = logging.getLogger(__name__)

# Distortion terms (indices into k1, k2, p1, p2, k3) each model estimates; the joint refinement frees the same.
FREE_DIST = {"none": (), "radial": (0, 1), "standard": (0, 1, 2, 3), "full": (0, 1, 2, 3, 4)}
POSE_CSV_COLUMNS = ("image", "x_m", "y_m", "z_m", "qx", "qy", "qz", "qw")


@dataclass
class View:
    """One calibration view: an image and the robot's flange pose when it was taken."""

    image: np.ndarray
    """``uint8 [H, W, 3]`` RGB (or ``[H, W]`` gray)."""
    T_base_flange: np.ndarray
    """``float64 [4, 4]`` flange pose in the robot base frame, metres, as the robot reported it."""
    name: str = ""
    """How reports refer to the view (file name, or ``view_03``)."""


class CalibrationRig(Protocol):
    """What live calibration needs from a setup: a robot that moves and reports its flange, and a camera."""

    robot_profile: str

    def move_to(self, T_base_flange: np.ndarray) -> None:
        """Move the flange to a pose (raise :class:`~lgdkit.errors.UnreachableError` if it cannot)."""

    def flange_pose(self) -> np.ndarray:
        """The flange pose the robot reports now, 4x4 in the base frame."""

    def capture(self) -> np.ndarray:
        """One RGB image, ``uint8 [H, W, 3]``."""


def collect_views(rig: CalibrationRig, targets: Sequence[np.ndarray]) -> tuple[list[View], list[dict]]:
    """Move through ``targets`` (flange poses), capturing a view at each; unreachable targets are skipped.

    Returns (views, skipped) where skipped lists ``{"view", "reason"}``. The pose recorded is the one the
    robot reports after the move, not the target.
    """
    views, skipped = [], []
    for i, T in enumerate(progress(list(targets), desc="calibration views", unit="view")):
        name = f"view_{i:02d}"
        try:
            rig.move_to(T)
        except BackendError as err:
            log.warning("%s skipped: %s", name, err)
            skipped.append({"view": name, "reason": str(err)})
            continue
        views.append(View(image=rig.capture(), T_base_flange=np.asarray(rig.flange_pose(), np.float64), name=name))
    return views, skipped


class BackendRig:
    """A live rig from lgdkit's backend layer, for real robots (and any registered backend).

    ``arm``: an :class:`lgdkit.backends.ArmBackend` (its IK, Ruckig moves and safety checks; the "flange" is the
    profile's ``tcp_link``, the pose ``arm.tcp_pose()`` reports). ``camera``: a
    :class:`lgdkit.backends.CameraBackend` (``observe().rgb``) or anything with ``read()`` -> RGB, such as
    :class:`lgdkit.imageio.Camera` (an OpenCV capture). ``settle_s``: wait after each move (a real arm rings
    for a moment); ``flush_frames``: frames dropped before the one kept (OpenCV captures buffer old frames).
    """

    def __init__(self, arm, camera, robot_profile: str, settle_s: float = 0.0, flush_frames: int = 0):
        self.arm, self.camera, self.robot_profile = arm, camera, robot_profile
        self.settle_s, self.flush_frames = settle_s, flush_frames

    def move_to(self, T_base_flange: np.ndarray) -> None:
        T = np.asarray(T_base_flange, np.float64)
        try:
            q = self.arm.kinematics.ik(T, self.arm.joint_positions())
        except UnreachableError:  # not from here; from home (a different arm configuration), or give up
            q = self.arm.kinematics.ik(T, np.asarray(self.arm.profile.arm.home_rad, np.float64))
        self.arm.move_joints(q)
        if self.settle_s > 0:
            time.sleep(self.settle_s)

    def flange_pose(self) -> np.ndarray:
        return self.arm.tcp_pose()

    def capture(self) -> np.ndarray:
        if hasattr(self.camera, "observe"):
            return self.camera.observe().rgb
        frame = None
        for _ in range(self.flush_frames + 1):
            frame = self.camera.read()
        if frame is None:
            raise BackendError("The camera delivered no frame.")
        return frame


def read_pose_targets(targets_csv: str | Path) -> list[np.ndarray]:
    """Flange target poses (columns x_m, y_m, z_m, qx, qy, qz, qw; robot base frame) for a live calibration."""
    targets_csv = Path(targets_csv)
    if not targets_csv.is_file():
        raise InputError(f"Target pose file '{targets_csv}' does not exist.")
    out = []
    with targets_csv.open(newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in POSE_CSV_COLUMNS[1:] if c not in (reader.fieldnames or [])]
        if missing:
            raise InputError(f"Target pose file '{targets_csv}' lacks columns {', '.join(missing)}.")
        for line, row in enumerate(reader, start=2):
            out.append(_row_pose(row, targets_csv, line))
    if not out:
        raise InputError(f"Target pose file '{targets_csv}' has no poses.")
    return out


def _row_pose(row: dict, path: Path, line: int) -> np.ndarray:
    try:
        t = [float(row[c]) for c in ("x_m", "y_m", "z_m")]
        q = [float(row[c]) for c in ("qx", "qy", "qz", "qw")]
    except (TypeError, ValueError):
        raise InputError(f"Pose file '{path}' line {line}: a pose value is not a number.") from None
    if not np.all(np.isfinite(t + q)) or np.linalg.norm(q) < 1e-6:
        raise InputError(f"Pose file '{path}' line {line}: the pose is not finite or the quaternion is zero.")
    return make_T(quat_xyzw_to_R(q), t)


def write_views(views: Sequence[View], folder: str | Path) -> Path:
    """Save views as images + ``poses.csv`` (the format :func:`read_pose_csv` reads); returns the CSV path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "poses.csv"
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(POSE_CSV_COLUMNS)
        for k, v in enumerate(views):
            name = v.name if v.name.endswith(".png") else f"{v.name or f'view_{k:02d}'}.png"
            img = v.image if v.image.ndim == 2 else cv2.cvtColor(v.image, cv2.COLOR_RGB2BGR)
            if not cv2.imwrite(str(folder / name), img):
                raise InputError(f"Cannot write '{folder / name}'.")
            T = np.asarray(v.T_base_flange, np.float64)
            w.writerow([name, *(f"{x:.9f}" for x in T[:3, 3]), *(f"{x:.9f}" for x in R_to_quat_xyzw(T[:3, :3]))])
    return path


def read_pose_csv(poses_csv: str | Path, images_dir: str | Path) -> list[View]:
    """Views from a CSV of flange poses (columns :data:`POSE_CSV_COLUMNS`: image file name relative to
    ``images_dir``, position in metres, quaternion x y z w, all in the robot base frame) and its images."""
    poses_csv, images_dir = Path(poses_csv), Path(images_dir)
    if not poses_csv.is_file():
        raise InputError(f"Pose file '{poses_csv}' does not exist.")
    if not images_dir.is_dir():
        raise InputError(f"Image folder '{images_dir}' does not exist.")
    views = []
    with poses_csv.open(newline="") as f:
        reader = csv.DictReader(f)
        missing = [c for c in POSE_CSV_COLUMNS if c not in (reader.fieldnames or [])]
        if missing:
            raise InputError(f"Pose file '{poses_csv}' lacks columns {', '.join(missing)} (needs "
                             f"{','.join(POSE_CSV_COLUMNS)}).")
        for line, row in enumerate(reader, start=2):
            T = _row_pose(row, poses_csv, line)
            image_path = images_dir / row["image"]
            from lgdkit.imageio import read_image

            try:
                rgb = read_image(image_path)  # regular files under the pixel cap only
            except InputError as err:
                raise InputError(f"Pose file '{poses_csv}' line {line}: {err}") from None
            views.append(View(rgb, T, row["image"]))
    if not views:
        raise InputError(f"Pose file '{poses_csv}' has no poses.")
    return views


def _reject_pnp_outliers(rms: dict[int, float], max_view_rms_px: float, factor: float = 3.0) -> list[int]:
    median = float(np.median(list(rms.values())))
    limit = max(max_view_rms_px, factor * median)
    return [i for i, e in rms.items() if e > limit]


def calibrate_views(views: Sequence[View], spec: BoardSpec, mode: str, robot_profile: str,
                    K: np.ndarray | None = None, dist: np.ndarray | None = None, distortion: str = "radial",
                    method: str = "auto", refine: bool = True, joint_intrinsics: bool = True,
                    min_views: int = MIN_HAND_EYE_VIEWS, max_view_rms_px: float = 1.0,
                    skipped: Sequence[dict] = (), flange_link: str = "") -> CalibrationResult:
    """Calibrate intrinsics (unless ``K`` is given) and the camera-robot transform from ``views``.

    Views whose board is not detected (or too partly) are skipped with the reason and logged; fewer than
    ``min_views`` usable views is an error. ``distortion``: which terms to estimate (``radial`` = k1, k2).
    ``joint_intrinsics``: when K is estimated here, refine it together with the hand-eye transform (the robot
    poses pin the principal point far better than free per-view board poses).
    """
    check_mode(mode)
    if distortion not in DISTORTION_MODELS:
        raise CalibrationError(f"Unknown distortion model '{distortion}' (one of {', '.join(DISTORTION_MODELS)}).")
    if not views:
        raise CalibrationError("No calibration views were captured.")
    sizes = {(v.image.shape[1], v.image.shape[0]) for v in views}
    if len(sizes) != 1:
        raise CalibrationError(f"The views have different image sizes {sorted(sizes)}; use one camera mode.")
    image_size = sizes.pop()
    detector = BoardDetector(spec)
    skipped = [dict(s) for s in skipped]
    n_total = len(views) + len(skipped)  # views given plus targets the rig could not reach
    used, obj_pts, img_pts, poses, n_corners = [], [], [], [], {}
    for v in views:
        if not is_rigid(v.T_base_flange, tol=1e-3):
            raise CalibrationError(f"The flange pose of {v.name} is not a rigid transform.")
        det = detector.detect(v.image)
        reason = detector.usable(det, MIN_CORNERS)
        if reason:
            log.warning("%s skipped: %s", v.name, reason)
            skipped.append({"view": v.name, "reason": reason})
            continue
        o, i = detector.object_image_points(det)
        used.append(v.name)
        n_corners[v.name] = len(det)
        obj_pts.append(o)
        img_pts.append(i)
        poses.append(np.asarray(v.T_base_flange, np.float64))

    def _require(n_needed: int, what: str) -> None:
        if len(used) < n_needed:
            why = "; ".join(f"{s['view']}: {s['reason']}" for s in skipped[:4])
            raise CalibrationError(f"Only {len(used)} of {len(views)} views are usable for {what} (need "
                                   f"{n_needed}){': ' + why if why else ''}.")

    _require(min_views, "calibration")
    intrinsics_rms = None
    if K is None:
        intr = calibrate_intrinsics(obj_pts, img_pts, image_size, distortion=distortion,
                                    max_view_rms_px=max_view_rms_px)
        K, dist, intrinsics_rms = intr.K, intr.dist, intr.rms_px
        drop = [i for i, _ in intr.rejected]
        for i, reason in intr.rejected:
            skipped.append({"view": used[i], "reason": f"outlier for intrinsics ({reason})"})
        keep = [i for i in range(len(used)) if i not in drop]
        used, obj_pts, img_pts, poses = ([seq[i] for i in keep] for seq in (used, obj_pts, img_pts, poses))
        joint = joint_intrinsics
        log.info("intrinsics: fx %.1f fy %.1f cx %.1f cy %.1f px, RMS %.3f px over %d views",
                 K[0, 0], K[1, 1], K[0, 2], K[1, 2], intrinsics_rms, len(used))
    else:
        K = np.asarray(K, np.float64)
        dist = np.zeros(5) if dist is None else np.asarray(dist, np.float64).reshape(-1)
        joint = False
    board_poses, pnp_rms = [], {}
    for k, (o, i) in enumerate(zip(obj_pts, img_pts)):
        T_cb, rms = estimate_board_pose(o, i, K, dist)
        board_poses.append(T_cb)
        pnp_rms[k] = rms
    drop = _reject_pnp_outliers(pnp_rms, max_view_rms_px)
    for k in drop:
        skipped.append({"view": used[k], "reason": f"board pose reprojection {pnp_rms[k]:.2f} px is an outlier"})
    keep = [k for k in range(len(used)) if k not in drop]
    used, obj_pts, img_pts, poses, board_poses = (
        [seq[k] for k in keep] for seq in (used, obj_pts, img_pts, poses, board_poses))
    _require(min_views, "hand-eye calibration")
    sol = solve_hand_eye(poses, board_poses, mode, obj_pts, img_pts, K, dist, method=method, refine=refine,
                         refine_intrinsics=joint, free_dist=FREE_DIST[distortion], min_views=min_views)
    per_view = [{"view": name, "corners": n_corners[name], **pv} for name, pv in zip(used, sol.per_view)]
    residuals = {
        "reprojection_rms_px": sol.reprojection_rms_px,
        "intrinsics_rms_px": intrinsics_rms,
        "pnp_rms_px": float(np.sqrt(np.mean([pnp_rms[k] ** 2 for k in keep]))),
        "translation_rms_mm": float(np.sqrt(np.mean([p["translation_mm"] ** 2 for p in sol.per_view]))),
        "rotation_rms_deg": float(np.sqrt(np.mean([p["rotation_deg"] ** 2 for p in sol.per_view]))),
        "motion": sol.motion,
        "per_view": per_view,
    }
    consistency = {
        "max_translation_mm": max(m["translation_mm"] for m in sol.methods.values()),
        "max_rotation_deg": max(m["rotation_deg"] for m in sol.methods.values()),
    }
    return CalibrationResult(
        mode=mode, robot_profile=robot_profile, image_size=image_size, K=sol.K, dist=sol.dist, T=sol.X,
        T_board=sol.Y, method=sol.method, residuals=residuals,
        methods={"per_method": sol.methods, "spread_from_chosen": consistency},
        views={"total": n_total, "used": len(used), "skipped": skipped},
        board=asdict(spec), date=now_iso(), flange_link=flange_link)


__all__ = ["View", "CalibrationRig", "BackendRig", "collect_views", "read_pose_csv", "read_pose_targets",
           "write_views", "calibrate_views", "frame_names", "POSE_CSV_COLUMNS", "FREE_DIST"]
