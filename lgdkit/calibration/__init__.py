"""Camera and camera-robot calibration: ChArUco boards, intrinsics, hand-eye (eye-to-hand, eye-in-hand).

The API the CLI calls: :func:`write_board`, :func:`calibrate`, :func:`calibrate_camera`; the grasp loop calls
:func:`load_calibration`. Frames: ``T_<to>_<from>``, 4x4, metres; camera frame = OpenCV's.
"""

from __future__ import annotations

import logging
from pathlib import Path

import cv2

from lgdkit.calibration.board import BoardSpec, load_board_spec, make_board, make_board_image, save_board
from lgdkit.calibration.detect import BoardDetection, BoardDetector, estimate_board_pose
from lgdkit.calibration.handeye import ALL_METHODS, MODES, HandEyeSolution, check_motion_diversity, solve_hand_eye
from lgdkit.calibration.intrinsics import DISTORTION_MODELS, IntrinsicsResult, calibrate_intrinsics
from lgdkit.calibration.pipeline import (
    BackendRig,
    CalibrationRig,
    View,
    calibrate_views,
    collect_views,
    read_pose_csv,
    read_pose_targets,
    write_views,
)
from lgdkit.calibration.result import (
    CalibrationResult,
    load_calibration,
    load_intrinsics,
    save_calibration,
    save_intrinsics,
)
from lgdkit.errors import CalibrationError, InputError

log = logging.getLogger(__name__)

def write_board(out: str | Path, squares: tuple[int, int] = (7, 5), square_mm: float | None = None,
                marker_mm: float | None = None, dictionary: str = "DICT_5X5_100", px_per_mm: float = 10.0,
                paper: str | None = None) -> dict:
    """Write a printable ChArUco board PNG (its DPI in the file) and its spec JSON beside it; returns what was
    written, with ``check_square_mm``: what one square must measure on the print.

    ``paper`` ("a4", "letter"): the PNG is that whole page, portrait or landscape, with the board centred;
    without ``square_mm`` the squares are the largest that fit (whole 0.5 mm), the markers 3/4 of them.
    Defaults without ``paper``: 40 mm squares, 30 mm markers."""
    from lgdkit.calibration.board import fit_to_paper

    landscape = False
    if paper is not None:
        probe = BoardSpec(squares_x=squares[0], squares_y=squares[1], dictionary=dictionary)
        fit_mm, landscape = fit_to_paper(probe, paper)
        if square_mm is None:
            square_mm = fit_mm
        elif square_mm > fit_mm:
            raise InputError(f"{squares[0]} x {squares[1]} squares of {square_mm:g} mm do not fit on {paper}; at most "
                             f"{fit_mm:g} mm do (or omit --square-mm).")
    square_mm = 40.0 if square_mm is None else square_mm
    marker_mm = square_mm * 0.75 if marker_mm is None else marker_mm
    spec = BoardSpec(squares_x=squares[0], squares_y=squares[1], square_m=square_mm / 1000.0,
                     marker_m=marker_mm / 1000.0, dictionary=dictionary)
    png, spec_path = save_board(out, spec, px_per_mm, paper=paper, landscape=landscape)
    h, w = cv2.imread(str(png), cv2.IMREAD_GRAYSCALE).shape
    rep = {"image": str(png), "spec": str(spec_path), "pixels": [w, h], "px_per_mm": px_per_mm,
           "dpi": round(px_per_mm * 25.4, 1), "print_size_mm": [round(w / px_per_mm, 1), round(h / px_per_mm, 1)],
           "check_square_mm": square_mm, "board": spec.to_dict()}
    if paper is not None:
        rep["paper"] = f"{paper} {'landscape' if landscape else 'portrait'}"
    return rep


def _spec_from(board: str | Path | BoardSpec | None) -> BoardSpec:
    if isinstance(board, BoardSpec):
        return board
    if board is None:
        return BoardSpec()  # the default board (calib/board.json is this one); never a cwd-relative lookup
    return load_board_spec(board)


def calibrate(backend: str = "sim", mode: str = "eye-to-hand", n_views: int = 15, out: str | Path | None = None,
              seed: int = 0, board: str | Path | BoardSpec | None = None, poses: str | Path | None = None,
              images: str | Path | None = None, robot_profile: str | None = None, method: str = "auto",
              distortion: str = "radial", intrinsics: str | Path | None = None, joint_intrinsics: bool = True,
              min_views: int = 5, robot_backend: str = "sim", targets: str | Path | None = None,
              camera: int | None = None, settle_s: float = 0.5, save_views: str | Path | None = None) -> dict:
    """Run a camera-robot calibration and write its file; returns the file's content (+ ``out`` and, in sim,
    ``error_vs_truth``).

    ``backend``: ``"sim"`` (the lgdkit sim robot of profile ``robot_profile``, default ``iiwa_2f85_sim``,
    moves the board or camera through ``n_views`` generated poses) or ``"files"`` (``poses`` CSV + ``images``
    folder; ``robot_profile`` names the robot they come from) or ``"robot"`` (a live robot: the registered
    backend family ``robot_backend`` with profile ``robot_profile`` moves through the flange poses of the
    ``targets`` CSV; images from OpenCV camera index ``camera``, else from the robot's camera backend).
    ``intrinsics``: a file whose K / dist are used as they are (else they are calibrated from the same views).
    ``save_views``: also write the captured images and poses there (a CSV the files backend re-reads).
    With ``out``, a residuals figure (per-view reprojection and pose error) is written beside it
    (``<out stem>_residuals.png``, ``figure`` in the report).
    """
    if mode not in MODES:
        raise InputError(f"--mode must be eye-to-hand or eye-in-hand, got '{mode}'.")
    if method != "auto" and method not in ALL_METHODS:
        raise InputError(f"--method must be auto or one of {', '.join(ALL_METHODS)}, got '{method}'.")
    spec = _spec_from(board)
    kwargs = dict(method=method, distortion=distortion, joint_intrinsics=joint_intrinsics, min_views=min_views)
    truth = None
    if backend == "sim":
        from lgdkit.calibration.sim import SimCalibrationScene, error_vs_truth, generate_targets

        if n_views < min_views:
            raise InputError(f"--views must be at least {min_views}, got {n_views}.")
        # No board given: the sim board suited to the camera's size (a smaller board for a 224 px camera).
        with SimCalibrationScene(mode, None if board is None else spec,
                                 profile=robot_profile or "iiwa_2f85_sim") as scene:
            spec = scene.spec
            K = dist = None
            if intrinsics is not None:
                K, dist, _ = load_intrinsics(intrinsics, expect_size=(scene.camera.width, scene.camera.height))
            views, skipped = collect_views(scene, generate_targets(scene, n_views, seed=seed))
            if save_views is not None:
                write_views(views, save_views)
            result = calibrate_views(views, spec, mode, scene.robot_profile, K=K, dist=dist, skipped=skipped,
                                     flange_link=scene.pose_link, **kwargs)
            truth = error_vs_truth(result, scene.X, scene.camera.K)
    elif backend == "files":
        if poses is None or images is None:
            raise InputError("The files backend needs --poses CSV and --images DIR.")
        if not robot_profile:
            raise InputError("Name the robot profile the poses come from with --robot.")
        views = read_pose_csv(poses, images)
        K = dist = None
        if intrinsics is not None:
            K, dist, _ = load_intrinsics(intrinsics, expect_size=(views[0].image.shape[1], views[0].image.shape[0]))
        result = calibrate_views(views, spec, mode, robot_profile, K=K, dist=dist, **kwargs)
    elif backend == "robot":
        result = _calibrate_live(robot_backend, robot_profile, targets, camera, settle_s, save_views, intrinsics,
                                 spec, mode, kwargs)
    else:
        raise InputError(f"Unknown calibration backend '{backend}' (sim, files or robot).")
    report = result.to_dict()
    if out is not None:
        report["out"] = str(save_calibration(out, result))
        from lgdkit.figures import calibration_residuals

        figure = Path(report["out"]).with_name(Path(report["out"]).stem + "_residuals.png")
        report["figure"] = str(calibration_residuals(report, figure))
    if truth is not None:
        report["error_vs_truth"] = truth
    return report


def _calibrate_live(robot_backend, robot_profile, targets, camera, settle_s, save_views, intrinsics, spec, mode,
                    kwargs) -> CalibrationResult:
    from lgdkit.backends import create_robot
    from lgdkit.imageio import Camera

    if targets is None:
        raise InputError("A live calibration needs --targets CSV (flange poses x_m,y_m,z_m,qx,qy,qz,qw).")
    poses = read_pose_targets(targets)
    robot = create_robot(robot_backend, robot_profile or "iiwa_2f85_sim")
    cam = Camera(camera) if camera is not None else None
    try:
        with robot:
            rig = BackendRig(robot.arm, cam if cam is not None else robot.camera, robot.profile.name,
                             settle_s=settle_s, flush_frames=3 if cam is not None else 0)
            views, skipped = collect_views(rig, poses)
    finally:
        if cam is not None:
            cam.close()
    if save_views is not None:
        write_views(views, save_views)
    K = dist = None
    if intrinsics is not None and views:
        K, dist, _ = load_intrinsics(intrinsics, expect_size=(views[0].image.shape[1], views[0].image.shape[0]))
    return calibrate_views(views, spec, mode, robot.profile.name, K=K, dist=dist, skipped=skipped,
                           flange_link=robot.profile.arm.tcp_link, **kwargs)


def calibrate_camera(images: str | Path, out: str | Path | None = None, board: str | Path | BoardSpec | None = None,
                     distortion: str = "radial", min_views: int = 4) -> dict:
    """Intrinsics only, from a folder of board images (``*.png``, ``*.jpg``); writes an intrinsics file."""
    images = Path(images)
    if not images.is_dir():
        raise InputError(f"Image folder '{images}' does not exist.")
    files = sorted(f for f in images.iterdir() if f.suffix.lower() in (".png", ".jpg", ".jpeg", ".bmp"))
    if not files:
        raise InputError(f"Image folder '{images}' has no .png/.jpg images.")
    spec = _spec_from(board)
    detector = BoardDetector(spec)
    obj, img, names, skipped, sizes = [], [], [], [], set()
    for f in files:
        from lgdkit.imageio import read_image

        gray = cv2.cvtColor(read_image(f), cv2.COLOR_RGB2GRAY)  # one line for an unreadable or oversized file
        sizes.add((gray.shape[1], gray.shape[0]))
        det = detector.detect(gray)
        reason = detector.usable(det)
        if reason:
            log.warning("%s skipped: %s", f.name, reason)
            skipped.append({"view": f.name, "reason": reason})
            continue
        o, i = detector.object_image_points(det)
        obj.append(o)
        img.append(i)
        names.append(f.name)
    if len(sizes) != 1:
        raise CalibrationError(f"The images in '{images}' have different sizes {sorted(sizes)}.")
    if len(obj) < min_views:
        raise CalibrationError(f"Only {len(obj)} of {len(files)} images show the board usably (need {min_views}).")
    size = sizes.pop()
    intr = calibrate_intrinsics(obj, img, size, distortion=distortion, min_views=min_views)
    skipped += [{"view": names[i], "reason": f"outlier ({why})"} for i, why in intr.rejected]
    extra = {"rms_px": intr.rms_px, "std_px": intr.std_K, "distortion": distortion,
             "per_view_rms_px": {names[i]: e for i, e in intr.per_view_rms_px.items()},
             "views": {"total": len(files), "used": len(intr.per_view_rms_px), "skipped": skipped},
             "board": spec.to_dict()}
    report = {"image_size": list(size), "K": intr.K.tolist(), "dist": intr.dist.tolist(), **extra}
    if out is not None:
        report["out"] = str(save_intrinsics(out, intr.K, intr.dist, size, extra))
    return report


__all__ = [
    "BoardSpec", "make_board", "make_board_image", "save_board", "load_board_spec", "write_board",
    "BoardDetection", "BoardDetector", "estimate_board_pose",
    "IntrinsicsResult", "calibrate_intrinsics", "DISTORTION_MODELS",
    "HandEyeSolution", "solve_hand_eye", "check_motion_diversity", "ALL_METHODS", "MODES",
    "View", "CalibrationRig", "BackendRig", "collect_views", "read_pose_csv", "read_pose_targets", "write_views",
    "calibrate_views",
    "CalibrationResult", "save_calibration", "load_calibration", "save_intrinsics", "load_intrinsics",
    "calibrate", "calibrate_camera",
]
