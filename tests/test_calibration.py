"""Calibration against synthetic ground truth: boards, detection, intrinsics, every hand-eye solver, the
results file and its loader, bad inputs, and the files backend (images rendered by an exact homography)."""

import csv
import json

import cv2
import numpy as np
import pytest

from lgdkit.calibration import (
    ALL_METHODS,
    BoardDetector,
    BoardSpec,
    calibrate,
    calibrate_camera,
    calibrate_intrinsics,
    calibrate_views,
    check_motion_diversity,
    estimate_board_pose,
    load_board_spec,
    load_calibration,
    load_intrinsics,
    make_board_image,
    save_calibration,
    solve_hand_eye,
)
from lgdkit.calibration.board import board_corners_m
from lgdkit.calibration.detect import project_points
from lgdkit.calibration.pipeline import POSE_CSV_COLUMNS, View
from lgdkit.calibration.se3 import inv_T, make_T, transform_error
from lgdkit.cli import main
from lgdkit.errors import CalibrationError, InputError
from lgdkit.se3 import R_to_quat_xyzw, quat_xyzw_to_R

SPEC = BoardSpec()
K_TRUE = np.array([[520.0, 0.0, 318.5], [0.0, 521.0, 241.2], [0.0, 0.0, 1.0]])
SIZE = (640, 480)


def rot(rng, max_deg):
    axis = rng.normal(size=3)
    return cv2.Rodrigues(axis / np.linalg.norm(axis) * np.radians(rng.uniform(0.3, 1.0) * max_deg))[0]


def board_in_camera(rng, spec=SPEC):
    """A board pose seen obliquely (15-40 deg) from 0.45-0.7 m, somewhere in the middle of the image."""
    axis = np.array([*rng.normal(size=2), 0.0])
    R = cv2.Rodrigues(axis / np.linalg.norm(axis) * np.radians(rng.uniform(15, 40)))[0]
    R = cv2.Rodrigues(np.array([0, 0, np.radians(rng.uniform(-30, 30))]))[0] @ R
    centre = np.array([spec.size_m[0] / 2, spec.size_m[1] / 2, 0.0])
    pos = np.array([rng.uniform(-0.06, 0.06), rng.uniform(-0.04, 0.04), rng.uniform(0.45, 0.7)])
    return make_T(R, pos - R @ centre)


def truth(mode, rng):
    """(X, Y) for a mode: see lgdkit.calibration.handeye's docstring."""
    if mode == "eye-to-hand":
        return make_T(rot(rng, 40), [1.1, 0.2, 0.7]), make_T(rot(rng, 10), [0.01, -0.1, 0.05])
    return make_T(rot(rng, 20), [0.06, 0.01, 0.03]), make_T(rot(rng, 10), [0.55, 0.05, 0.0])


def flange_pose(mode, X, Y, T_cb):
    """The flange pose that puts the board at ``T_cb`` in the camera."""
    return X @ T_cb @ inv_T(Y) if mode == "eye-to-hand" else Y @ inv_T(T_cb) @ inv_T(X)


def synthetic_views(mode, n=12, noise_px=0.2, seed=0, K=K_TRUE):
    """Projected corners with Gaussian pixel noise; returns (X, Y, T_base_flange, obj, img)."""
    rng = np.random.default_rng(seed)
    X, Y = truth(mode, rng)
    P = board_corners_m(SPEC).astype(np.float32)
    poses, obj, img = [], [], []
    for _ in range(n):
        T_cb = board_in_camera(rng)
        poses.append(flange_pose(mode, X, Y, T_cb))
        px = project_points(T_cb, P, K, np.zeros(5)) + rng.normal(scale=noise_px, size=(len(P), 2))
        obj.append(P)
        img.append(px.astype(np.float32))
    return X, Y, poses, obj, img


def render_board(T_camera_board, K=K_TRUE, size=SIZE, spec=SPEC, px_per_mm=3.0):
    """Exact render of the printed board by a homography (an independent path from pybullet), RGB uint8."""
    src = make_board_image(spec, px_per_mm).astype(np.float32)
    ppm = px_per_mm * 1000.0
    A = np.array([[1 / ppm, 0, 0.5 / ppm - spec.margin_m], [0, 1 / ppm, 0.5 / ppm - spec.margin_m], [0, 0, 1]])
    H = K @ np.column_stack([T_camera_board[:3, 0], T_camera_board[:3, 1], T_camera_board[:3, 3]]) @ A
    scale = K[0, 0] / T_camera_board[2, 3] / ppm
    src = cv2.GaussianBlur(src, (0, 0), 0.5 / scale)  # anti-alias the down-scaling warp
    gray = np.clip(cv2.warpPerspective(src, H, size, flags=cv2.INTER_LINEAR, borderValue=110), 0, 255)
    return cv2.cvtColor(gray.astype(np.uint8), cv2.COLOR_GRAY2RGB)


# -- boards --------------------------------------------------------------------------------------------------
def test_board_spec_json_round_trip_and_bad_specs(tmp_path):
    spec = BoardSpec(squares_x=6, squares_y=4, square_m=0.03, marker_m=0.022, dictionary="DICT_4X4_50")
    assert BoardSpec.from_dict(json.loads(json.dumps(spec.to_dict()))) == spec
    with pytest.raises(InputError, match="smaller than"):
        BoardSpec(square_m=0.03, marker_m=0.03)
    with pytest.raises(InputError, match="Unknown ArUco dictionary"):
        BoardSpec(dictionary="DICT_NOPE")
    with pytest.raises(InputError, match="only 50"):
        BoardSpec(squares_x=12, squares_y=10, dictionary="DICT_4X4_50")
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"kind": "lgdkit-charuco-board", "squares_x": 7, "colour": "red"}))
    with pytest.raises(CalibrationError, match="unknown board fields"):
        load_board_spec(bad)


def test_cli_board_writes_printable_png_and_spec_that_detects(tmp_path):
    out = tmp_path / "board.png"
    assert main(["calibrate", "board", "--out", str(out), "--squares", "5x4", "--square-mm", "30",
                 "--marker-mm", "22", "--px-per-mm", "4"]) == 0
    spec = load_board_spec(tmp_path / "board.json")
    assert (spec.squares_x, spec.squares_y, spec.square_m, spec.marker_m) == (5, 4, 0.03, 0.022)
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    # 150 x 120 mm pattern + 10 mm margins at 4 px/mm.
    assert img.shape == (int(140 * 4), int(170 * 4))
    det = BoardDetector(spec).detect(img)
    assert len(det) == spec.n_corners
    # Corner positions match the spec's geometry: board (x, y) -> pixel (x + margin) * px_per_m - 0.5.
    expected = (board_corners_m(spec)[det.ids, :2] + spec.margin_m) * 4000.0 - 0.5
    assert np.abs(det.corners_px - expected).max() < 0.6


def test_detection_and_pose_on_exact_render():
    rng = np.random.default_rng(3)
    det = BoardDetector(SPEC)
    for _ in range(3):
        T_cb = board_in_camera(rng)
        d = det.detect(render_board(T_cb))
        assert det.usable(d) is None
        T_est, rms = estimate_board_pose(*det.object_image_points(d), K_TRUE, np.zeros(5))
        dt, dr = transform_error(T_est, T_cb)
        assert dt < 1.0 and dr < 0.2 and rms < 0.3
    blank = np.full((SIZE[1], SIZE[0], 3), 128, np.uint8)
    assert det.usable(det.detect(blank)) == "board not detected"


# -- intrinsics ----------------------------------------------------------------------------------------------
def test_intrinsics_recovered_and_bad_view_rejected():
    _, _, _, obj, img = synthetic_views("eye-to-hand", n=12, noise_px=0.2, seed=1)
    img[4] = img[4] + np.random.default_rng(0).normal(scale=4.0, size=img[4].shape).astype(np.float32)
    intr = calibrate_intrinsics(obj, img, SIZE, distortion="radial")
    assert [i for i, _ in intr.rejected] == [4]
    assert 4 not in intr.per_view_rms_px and len(intr.used) == 11
    assert np.abs(intr.K - K_TRUE).max() < 3.0
    assert intr.rms_px < 0.3
    with pytest.raises(CalibrationError, match="at least 4"):
        calibrate_intrinsics(obj[:3], img[:3], SIZE)


# -- hand-eye ------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("mode", ["eye-to-hand", "eye-in-hand"])
@pytest.mark.parametrize("method", ALL_METHODS)
def test_every_solver_recovers_exact_synthetic(mode, method):
    X, Y, poses, obj, img = synthetic_views(mode, n=8, noise_px=0.0, seed=2)
    C = [estimate_board_pose(o, i, K_TRUE, np.zeros(5))[0] for o, i in zip(obj, img)]
    sol = solve_hand_eye(poses, C, mode, obj, img, K_TRUE, np.zeros(5), method=method, refine=False)
    assert sol.method == method
    dt, dr = transform_error(sol.X, X)
    assert dt < 0.05 and dr < 0.005
    dt, dr = transform_error(sol.Y, Y)
    assert dt < 0.05 and dr < 0.005
    assert sol.reprojection_rms_px < 0.01


@pytest.mark.parametrize("mode", ["eye-to-hand", "eye-in-hand"])
def test_noisy_synthetic_with_refinement_and_method_consistency(mode):
    X, Y, poses, obj, img = synthetic_views(mode, n=15, noise_px=0.25, seed=4)
    C = [estimate_board_pose(o, i, K_TRUE, np.zeros(5))[0] for o, i in zip(obj, img)]
    sol = solve_hand_eye(poses, C, mode, obj, img, K_TRUE, np.zeros(5))
    assert sol.method.endswith("+refined") and set(sol.methods) == set(ALL_METHODS)
    dt, dr = transform_error(sol.X, X)
    assert dt < 1.0 and dr < 0.05
    # The refinement minimises the chain's reprojection: no linear method does better.
    assert all(sol.reprojection_rms_px <= m["reprojection_rms_px"] + 1e-9 for m in sol.methods.values())
    assert 0.2 < sol.reprojection_rms_px < 0.4
    assert len(sol.per_view) == 15


def test_joint_intrinsics_refinement_recovers_principal_point():
    X, Y, poses, obj, img = synthetic_views("eye-in-hand", n=15, noise_px=0.2, seed=5)
    K0 = K_TRUE.copy()
    K0[0, 2] += 4.0  # a principal point 4 px off, as per-view calibration often leaves it
    K0[1, 2] -= 3.0
    C = [estimate_board_pose(o, i, K0, np.zeros(5))[0] for o, i in zip(obj, img)]
    sol = solve_hand_eye(poses, C, "eye-in-hand", obj, img, K0, np.zeros(5), refine_intrinsics=True,
                         free_dist=(0, 1))
    # 5 px off before; the robot poses pin it to about a pixel (0.2 px corner noise, 15 views).
    assert np.linalg.norm(sol.K[:2, 2] - K_TRUE[:2, 2]) < 1.5
    assert transform_error(sol.X, X)[1] < 0.15


def test_degenerate_motion_is_refused_with_the_reason():
    rng = np.random.default_rng(0)
    base = make_T(rot(rng, 30), [0.5, 0.0, 0.4])
    one_axis = [base @ make_T(np.array([0, 0, np.radians(a)]), [0.01 * k, 0, 0])
                for k, a in enumerate([0, 10, 25, 40, 60, 80])]
    with pytest.raises(CalibrationError, match="about one axis"):
        check_motion_diversity(one_axis)
    no_turn = [base @ make_T(np.eye(3), [0.05 * k, 0, 0]) for k in range(6)]
    with pytest.raises(CalibrationError, match="rotates at most 0.0 deg"):
        check_motion_diversity(no_turn)
    X, Y, poses, obj, img = synthetic_views("eye-to-hand", n=8, noise_px=0.0, seed=2)
    spread = check_motion_diversity(poses)
    assert spread["axis_spread_deg"] > 30
    # The solver itself refuses it, before any OpenCV method runs on it.
    C = [inv_T(X) @ T @ Y for T in one_axis]
    P = board_corners_m(SPEC)
    px = [project_points(c, P, K_TRUE, np.zeros(5)) for c in C]
    with pytest.raises(CalibrationError, match="Degenerate robot motion"):
        solve_hand_eye(one_axis, C, "eye-to-hand", [P] * 6, px, K_TRUE, np.zeros(5))


def test_too_few_views_is_refused():
    X, Y, poses, obj, img = synthetic_views("eye-to-hand", n=4, noise_px=0.0, seed=2)
    C = [estimate_board_pose(o, i, K_TRUE, np.zeros(5))[0] for o, i in zip(obj, img)]
    with pytest.raises(CalibrationError, match="at least 5 usable views, got 4"):
        solve_hand_eye(poses, C, "eye-to-hand", obj, img, K_TRUE, np.zeros(5))


# -- the pipeline on rendered images, the files backend ----------------------------------------------------
def rendered_views(mode, n, seed):
    rng = np.random.default_rng(seed)
    X, Y = truth(mode, rng)
    views = []
    for k in range(n):
        T_cb = board_in_camera(rng)
        views.append(View(render_board(T_cb), flange_pose(mode, X, Y, T_cb), f"img_{k:02d}.png"))
    return X, Y, views


def test_pipeline_skips_undetected_views_and_fails_below_minimum():
    X, _, views = rendered_views("eye-in-hand", 9, seed=6)
    blank = np.full_like(views[0].image, 120)
    views[2] = View(blank, views[2].T_base_flange, "img_02.png")
    res = calibrate_views(views, SPEC, "eye-in-hand", "test_robot")
    assert res.views["used"] == 8
    assert {"view": "img_02.png", "reason": "board not detected"} in res.views["skipped"]
    dt, dr = transform_error(res.T, X)
    assert dt < 2.0 and dr < 0.2
    assert res.residuals["reprojection_rms_px"] < 0.5
    few = [View(blank, v.T_base_flange, v.name) for v in views[:5]] + views[5:]
    with pytest.raises(CalibrationError, match=r"Only 4 of 9 views are usable .*img_00.png: board not detected"):
        calibrate_views(few, SPEC, "eye-in-hand", "test_robot")


def write_pose_csv(views, folder):
    folder.mkdir()
    with (folder / "poses.csv").open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(POSE_CSV_COLUMNS)
        for v in views:
            cv2.imwrite(str(folder / v.name), cv2.cvtColor(v.image, cv2.COLOR_RGB2BGR))
            w.writerow([v.name, *v.T_base_flange[:3, 3], *R_to_quat_xyzw(v.T_base_flange[:3, :3])])
    return folder / "poses.csv"


def test_files_backend_through_the_cli_and_the_loader(tmp_path, capsys, monkeypatch):
    X, _, views = rendered_views("eye-to-hand", 10, seed=7)
    poses = write_pose_csv(views, tmp_path / "shots")
    out = tmp_path / "calib.json"
    rc = main(["calibrate", "--poses", str(poses), "--images", str(tmp_path / "shots"), "--robot", "my_arm",
               "--out", str(out), "--json"])
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    assert report["out"] == str(out) and "T_base_camera" in report and "T_flange_camera" not in report
    res = load_calibration(out, expect_profile="my_arm", expect_size=SIZE)
    dt, dr = transform_error(res.T, X)
    assert dt < 2.0 and dr < 0.2
    assert np.abs(res.K - K_TRUE).max() < 3.0
    assert res.T_base_camera() is not res.T and np.allclose(res.T_base_camera(), res.T)
    # A file for another robot or another resolution is refused, by the CLI too (one line, exit 2).
    with pytest.raises(CalibrationError, match="robot profile 'my_arm', not 'iiwa_2f85_sim'"):
        load_calibration(out, expect_profile="iiwa_2f85_sim")
    with pytest.raises(CalibrationError, match="640x480 images, but the camera gives 320x320"):
        load_calibration(out, expect_size=(320, 320))
    # The same images with K fixed from the file (--intrinsics) agree; without --out the calibration is kept in
    # runs/calibrate/files, then files2.
    monkeypatch.chdir(tmp_path)
    for expect in ("files", "files2"):
        rc = main(["calibrate", "--poses", str(poses), "--images", str(tmp_path / "shots"), "--robot", "my_arm",
                   "--intrinsics", str(out), "--json"])
        assert rc == 0
        fixed = json.loads(capsys.readouterr().out)
        assert fixed["out"] == f"runs/calibrate/{expect}/calibration.json"
        assert (tmp_path / fixed["out"]).is_file() and (tmp_path / fixed["figure"]).is_file()
    assert transform_error(np.array(fixed["T_base_camera"]), X)[0] < 2.0


def test_pose_csv_errors_are_one_sentence(tmp_path, capsys):
    _, _, views = rendered_views("eye-to-hand", 1, seed=8)
    poses = write_pose_csv(views, tmp_path / "shots")
    text = poses.read_text().splitlines()
    poses.write_text("\n".join([text[0], text[1].replace(text[1].split(",")[3], "oops", 1)]) + "\n")
    rc = main(["calibrate", "--poses", str(poses), "--images", str(tmp_path / "shots"), "--robot", "r"])
    err = capsys.readouterr().err
    assert rc == 2 and "line 2: a pose value is not a number" in err and err.count("\n") == 1
    poses.write_text("image,x,y\n")
    with pytest.raises(InputError, match="lacks columns"):
        calibrate(backend="files", poses=poses, images=tmp_path / "shots", robot_profile="r")


def test_intrinsics_only_from_a_folder(tmp_path):
    rng = np.random.default_rng(9)
    (tmp_path / "cam").mkdir()
    for k in range(8):
        cv2.imwrite(str(tmp_path / "cam" / f"{k}.png"), render_board(board_in_camera(rng)))
    cv2.imwrite(str(tmp_path / "cam" / "empty.png"), np.full((SIZE[1], SIZE[0]), 90, np.uint8))
    rep = calibrate_camera(tmp_path / "cam", tmp_path / "camera.json")
    assert rep["views"]["used"] == 8 and rep["views"]["skipped"][0]["view"] == "empty.png"
    K, dist, size = load_intrinsics(tmp_path / "camera.json")
    assert size == SIZE and np.abs(K - K_TRUE).max() < 3.0


# -- the results file ----------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def saved(tmp_path_factory):
    X, Y, poses, obj, img = synthetic_views("eye-in-hand", n=8, noise_px=0.1, seed=10)
    views = [View(render_board(inv_T(X) @ inv_T(p) @ Y), p, f"v{k}") for k, p in enumerate(poses)]
    res = calibrate_views(views, SPEC, "eye-in-hand", "iiwa_2f85_sim")
    path = save_calibration(tmp_path_factory.mktemp("calib") / "eih.json", res)
    return path, res, X


def test_result_file_round_trip_names_frames(saved):
    path, res, X = saved
    d = json.loads(path.read_text())
    assert d["mode"] == "eye-in-hand" and "T_flange_camera" in d and "T_base_board" in d
    assert "T_base_camera" not in d and d["robot_profile"] == "iiwa_2f85_sim"
    for key in ("date", "method", "residuals", "methods", "views", "board", "K", "dist", "image_size"):
        assert key in d
    back = load_calibration(path, expect_profile="iiwa_2f85_sim", expect_size=(640, 480))
    assert np.allclose(back.T, res.T) and np.allclose(back.K, res.K)
    T_bf = make_T(quat_xyzw_to_R([0.1, 0.9, 0.0, 0.2]), [0.5, 0.1, 0.6])
    assert np.allclose(back.T_base_camera(T_bf), T_bf @ back.T)
    with pytest.raises(InputError, match="needs the flange pose"):
        back.T_base_camera()


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.pop("K"), "has no 'K'"),
    (lambda d: d.update(K=[[1, 0], [0, 1]]), "'K' must be a finite 3x3"),
    (lambda d: d.update(kind="something"), "not an lgdkit calibration file"),
    (lambda d: d.update(version=99), "version 99"),
    (lambda d: d.update(mode="eye-on-table"), "mode 'eye-on-table'"),
    (lambda d: d.update(image_size=[640]), "image_size must be"),
    (lambda d: d["T_flange_camera"][0].__setitem__(0, 2.0), "not a rigid transform"),
    (lambda d: d.update(T_base_camera=np.eye(4).tolist()), "inconsistent"),
    (lambda d: d["T_flange_camera"][0].__setitem__(3, float("nan")), "finite 4x4"),
    # intrinsics no camera has (issue 16): a principal point far outside, a vanishing focal length, huge distortion
    (lambda d: d["K"][0].__setitem__(2, -5000.0), "principal point cx = -5000"),
    (lambda d: d["K"][1].__setitem__(2, 1e5), "principal point cy"),
    (lambda d: d["K"][0].__setitem__(0, 1e-9), "fx = 1e-09 px is no camera's focal length"),
    (lambda d: d["K"][1].__setitem__(1, 1e9), "fy = 1e\\+09 px"),
    (lambda d: d["K"][0].__setitem__(1, 500.0), "skew"),
    (lambda d: d.update(dist=[1e6, 0, 0, 0, 0]), "distortion coefficients"),
])
def test_malformed_calibration_files_are_refused(saved, tmp_path, edit, message):
    d = json.loads(saved[0].read_text())
    edit(d)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match=message):
        load_calibration(bad)


def test_not_json_and_missing_files(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{ not json")
    with pytest.raises(CalibrationError, match="not valid JSON"):
        load_calibration(bad)
    with pytest.raises(InputError, match="does not exist"):
        load_calibration(tmp_path / "none.json")


# -- a live rig on lgdkit's backend layer (the fake robot: Ruckig moves, profile kinematics, safety checks) --
class HomographyCamera:
    """A camera on the flange of ``arm`` (``read()`` like lgdkit.imageio.Camera) seeing a board fixed in base."""

    def __init__(self, arm, X, Y):
        self.arm, self.X, self.Y = arm, X, Y

    def read(self):
        return render_board(inv_T(self.X) @ inv_T(self.arm.tcp_pose()) @ self.Y)


def test_backend_rig_on_the_fake_robot_and_saved_views(tmp_path):
    from lgdkit.backends import create_robot
    from lgdkit.calibration.pipeline import BackendRig, collect_views, read_pose_csv, write_views

    rng = np.random.default_rng(11)
    robot = create_robot("fake", "iiwa_2f85_sim")
    with robot:
        kin, home = robot.arm.kinematics, np.asarray(robot.profile.arm.home_rad)
        X = make_T(cv2.Rodrigues(np.array([0.0, 0.0, 0.3]))[0], [0.05, 0.0, 0.02])  # T_tcp_camera
        T_cb0 = board_in_camera(np.random.default_rng(0))
        Y = kin.fk(home) @ X @ T_cb0  # the board where the camera sees it from home
        targets = []
        while len(targets) < 8:
            lim = robot.arm.limits
            q = np.clip(home + rng.uniform(-0.25, 0.25, size=7), lim.position_min_rad + 0.05,
                        lim.position_max_rad - 0.05)
            T = kin.fk(q)
            px = project_points(inv_T(X) @ inv_T(T) @ Y, board_corners_m(SPEC), K_TRUE, np.zeros(5))
            if px.min() > 20 and px[:, 0].max() < SIZE[0] - 20 and px[:, 1].max() < SIZE[1] - 20:
                targets.append(T)
        rig = BackendRig(robot.arm, HomographyCamera(robot.arm, X, Y), robot.profile.name)
        views, skipped = collect_views(rig, targets)
    assert len(views) == 8 and not skipped
    for v, T in zip(views, targets):
        assert transform_error(v.T_base_flange, T)[0] < 1.0  # the arm got there (its reported pose is used)
    res = calibrate_views(views, SPEC, "eye-in-hand", rig.robot_profile, flange_link="gripper_tcp")
    dt, dr = transform_error(res.T, X)
    assert dt < 2.0 and dr < 0.2
    # Saved views re-read by the files backend give the same calibration.
    again = calibrate_views(read_pose_csv(write_views(views, tmp_path / "v"), tmp_path / "v"), SPEC,
                            "eye-in-hand", rig.robot_profile)
    assert transform_error(again.T, res.T)[0] < 0.05


def _png_dpi(path) -> float:
    import struct

    data = path.read_bytes()
    i = data.index(b"pHYs")
    x, y, unit = struct.unpack(">IIB", data[i + 4:i + 13])
    assert unit == 1 and x == y  # pixels per metre
    return x * 0.0254


@pytest.mark.parametrize("paper, page_mm, square_mm", [("a4", (297, 210), 38.0), ("letter", (279.4, 215.9), 37.0)])
def test_board_on_paper_fits_the_page_and_carries_its_dpi(tmp_path, capsys, paper, page_mm, square_mm):
    out = tmp_path / "board.png"
    assert main(["calibrate", "board", "--out", str(out), "--paper", paper, "--px-per-mm", "4"]) == 0
    text = capsys.readouterr().out
    assert f"one square must measure {square_mm:g} mm" in text and "larger than A4" not in text
    img = cv2.imread(str(out), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (round(page_mm[1] * 4), round(page_mm[0] * 4))  # the whole page, landscape
    assert _png_dpi(out) == pytest.approx(4 * 25.4, abs=0.01)
    spec = load_board_spec(tmp_path / "board.json")
    assert spec.square_m == square_mm / 1000 and spec.marker_m == pytest.approx(0.75 * square_mm / 1000)
    assert len(BoardDetector(spec).detect(img)) == spec.n_corners
    # a square measured on the page (pixels / px_per_mm) is the printed size
    det = BoardDetector(spec).detect(img)
    ids = {int(i): c for i, c in zip(det.ids, det.corners_px, strict=True)}
    assert abs(np.linalg.norm(ids[1] - ids[0]) / 4 - square_mm) < 0.3


def test_board_without_paper_has_dpi_and_says_it_is_too_large_for_a_home_printer(tmp_path, capsys):
    out = tmp_path / "board.png"
    assert main(["calibrate", "board", "--out", str(out), "--px-per-mm", "2"]) == 0
    text = capsys.readouterr().out
    assert "300 x 220 mm at 50.8 dpi" in text and "one square must measure 40 mm" in text
    assert "--paper a4" in text
    assert _png_dpi(out) == pytest.approx(50.8, abs=0.01)
    assert main(["calibrate", "board", "--out", str(out), "--paper", "a4", "--square-mm", "45"]) == 2
    assert "at most 38 mm" in capsys.readouterr().err


def test_intrinsics_files_with_impossible_cameras_are_refused(tmp_path):
    from lgdkit.calibration.result import load_intrinsics, save_intrinsics

    K = np.array([[600.0, 0, 320], [0, 600.0, 240], [0, 0, 1]])
    good = save_intrinsics(tmp_path / "good.json", K, np.zeros(5), (640, 480))
    assert np.allclose(load_intrinsics(good)[0], K)
    for bad_K, dist, message in ((np.array([[600.0, 0, -5000], [0, 600, 240], [0, 0, 1]]), np.zeros(5), "cx"),
                                 (np.array([[1e-9, 0, 320], [0, 600, 240], [0, 0, 1]]), np.zeros(5), "fx"),
                                 (K, np.array([1e6, 0, 0, 0, 0]), "distortion")):
        with pytest.raises(CalibrationError, match=message):
            save_intrinsics(tmp_path / "bad.json", bad_K, dist, (640, 480))
