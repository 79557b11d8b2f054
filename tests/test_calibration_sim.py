"""Full calibrations in the pybullet sim: the lgdkit sim backend (Ruckig moves through its safety layer) and
the bare iiwa, the board rendered as a textured mesh, errors against the simulator's true transforms."""

import json

import numpy as np
import pytest

from lgdkit.calibration import load_calibration
from lgdkit.calibration.sim import SimCamera, run_sim_calibration
from lgdkit.cli import main


def test_cli_sim_eye_to_hand_on_the_backend(tmp_path, capsys):
    out = tmp_path / "sim.json"
    rc = main(["calibrate", "--backend", "sim", "--mode", "eye-to-hand", "--views", "7", "--out", str(out),
               "--json"])
    assert rc == 0
    report = json.loads(capsys.readouterr().out)
    err = report["error_vs_truth"]
    assert err["transform"] == "T_base_camera"
    assert err["translation_mm"] < 2.0 and err["rotation_deg"] < 0.2
    assert max(err[k] for k in ("fx_px", "fy_px", "cx_px", "cy_px")) < 2.0
    assert report["residuals"]["reprojection_rms_px"] < 0.5
    assert report["views"]["used"] >= 6
    assert report["robot_profile"] == "iiwa_2f85_sim" and report["flange_link"] == "gripper_tcp"
    # The file is what the grasp loop will read, for this profile and the sim camera's size.
    res = load_calibration(out, expect_profile="iiwa_2f85_sim", expect_size=(640, 480))
    assert np.allclose(res.T, report["T_base_camera"])
    # ... and beside it the residuals figure (per-view reprojection and pose error)
    import cv2

    assert report["figure"] == str(tmp_path / "sim_residuals.png")
    fig = cv2.imread(report["figure"])
    assert fig is not None and fig.shape[1] > fig.shape[0] and fig.std() > 10


def test_sim_eye_in_hand_on_the_bare_iiwa_small_camera():
    camera = SimCamera(width=480, height=360, fov_y_deg=40.0)
    res, err = run_sim_calibration("eye-in-hand", n_views=6, seed=3, camera=camera, floor=False, robot="iiwa")
    assert res.transform_name == "T_flange_camera" and res.robot_profile == "iiwa_sim"
    assert res.image_size == (480, 360)
    assert err["translation_mm"] < 2.0 and err["rotation_deg"] < 0.2
    assert res.residuals["reprojection_rms_px"] < 0.5
    # Every OpenCV method ran and they agree to within a few millimetres.
    assert len(res.methods["per_method"]) == 7
    assert res.methods["spread_from_chosen"]["max_translation_mm"] < 10.0


@pytest.mark.slow
def test_sim_calibrates_the_profiles_fixed_overhead_camera():
    """A profile with a fixed camera (source = "fixed") gets that camera calibrated, the board beside the
    gripper; candidate poses where the arm would hide the board are dropped before moving."""
    import dataclasses

    from lgdkit.backends.config import CameraConfig, load_profile
    from lgdkit.calibration.sim import look_at

    X = look_at([0.60, 0.05, 0.85], [0.55, 0.0, 0.0], up=(1.0, 0.0, 0.0))
    f = 180.0 / np.tan(np.radians(22.5))
    K = [[f, 0.0, 240.0], [0.0, f, 180.0], [0.0, 0.0, 1.0]]
    prof = dataclasses.replace(load_profile("iiwa_2f85_sim"), camera=CameraConfig(
        source="fixed", width_px=480, height_px=360, T_base_camera=X.tolist(), K=K))
    res, err = run_sim_calibration("eye-to-hand", n_views=6, seed=1, profile=prof, floor=False)
    assert res.image_size == (480, 360) and res.views["used"] == 6 and not res.views["skipped"]
    assert err["translation_mm"] < 2.0 and err["rotation_deg"] < 0.2
    assert abs(res.K[1, 1] - f) < 2.0


@pytest.mark.slow
def test_sim_calibrates_the_small_fixed_camera_profile():
    """The 224 px fixed camera of iiwa_2f85_sim_fixed_camera: the board suited to that size, targets that keep
    it large, in view and above the table, 4x supersampling; the board is found in nearly every view."""
    from lgdkit.calibration.sim import SMALL_CAMERA_BOARD

    res, err = run_sim_calibration("eye-to-hand", n_views=15, seed=0, spec=None,
                                   profile="iiwa_2f85_sim_fixed_camera")
    assert res.image_size == (224, 224) and res.board["dictionary"] == SMALL_CAMERA_BOARD.dictionary
    assert res.views["used"] >= 13
    assert err["translation_mm"] < 2.0 and err["rotation_deg"] < 0.2
    assert res.residuals["reprojection_rms_px"] < 0.5


def test_targets_for_a_small_camera_keep_the_board_large_in_view_and_above_the_table():
    from lgdkit.calibration.board import board_corners_m
    from lgdkit.calibration.detect import project_points
    from lgdkit.calibration.se3 import inv_T
    from lgdkit.calibration.sim import SimCalibrationScene, distance_range, generate_targets

    with SimCalibrationScene("eye-to-hand", None, profile="iiwa_2f85_sim_fixed_camera", floor=False) as scene:
        cam = scene.camera
        assert (cam.width, cam.height, cam.supersample) == (224, 224, 4)
        near, far = distance_range(scene.spec, cam)
        assert 0.25 < near < far < 0.6
        targets = generate_targets(scene, 6, seed=1)
        w, h = scene.spec.size_m
        m = scene.spec.margin_m
        outline = np.array([[-m, -m, 0], [w + m, -m, 0], [w + m, h + m, 0], [-m, h + m, 0]])
        for T_bf in targets:
            T_base_board = T_bf @ scene.Y
            assert (T_base_board[:3, :3] @ outline.T + T_base_board[:3, 3:])[2].min() >= 0.03
            px = project_points(inv_T(scene.X) @ T_base_board, board_corners_m(scene.spec), cam.K, np.zeros(5))
            assert px.min() >= 15 and px.max() <= 224 - 15
            assert np.ptp(px, axis=0).max() > 60  # large: a third of the image for the inner corners alone


def _printed_command(out: str, marker: str) -> list[str]:
    import shlex

    (line,) = [s for s in out.splitlines() if marker in s]
    argv = shlex.split(line.split(marker, 1)[1])
    assert argv[0] == "lgdkit"
    return argv[1:]


@pytest.mark.slow
def test_the_printed_next_commands_run_as_printed(tmp_path, capsys, monkeypatch):
    """calibrate (default sim profile) -> its hint -> that command -> its hint (lgdkit grasp --calib) runs."""
    monkeypatch.chdir(tmp_path)
    assert main(["calibrate", "--backend", "sim", "--views", "6", "--out", "c.json"]) == 0
    argv = _printed_command(capsys.readouterr().out, "run: ")
    assert main(argv) == 0  # the calibration lgdkit grasp can use
    argv = _printed_command(capsys.readouterr().out, "use it with: ")
    assert argv[0] == "grasp" and "--calib" in argv
    assert main(argv) == 0, capsys.readouterr().err
    assert "T_base_camera from calibration file" in capsys.readouterr().out


def test_no_grasp_hint_for_eye_in_hand():
    from lgdkit.cli.calibrate import next_step

    hint = next_step({"mode": "eye-in-hand", "robot_profile": "iiwa_2f85_sim_fixed_camera", "out": "c.json"})
    assert "cannot use it (an eye-in-hand calibration)" in hint
    hint = next_step({"mode": "eye-to-hand", "robot_profile": "some_robot_elsewhere", "out": "c.json"})
    assert "cannot use it" in hint
