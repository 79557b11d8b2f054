"""`pick` on backends without ground truth (the fake twin, recorded frames): the loop uses only the bases,
and the verdict is what the gripper can tell."""

import json

import numpy as np
import pytest

from lgdkit.backends import create_robot
from lgdkit.errors import BackendError, InputError, NotAvailableError
from lgdkit.grasping import PickResult, pick, run_trials, table_height_m

# The fake camera's box (lgdkit.backends.fake): centred in the 320 x 240 image, 18 px tall along the image's
# y (base x, 4 cm), 26 px wide along its x (base y, 6 cm). theta = pi/2 closes along the image's y.
ACROSS_THE_BOX = [160.0, 120.0, 26.0, 10.0, np.pi / 2, 0.9]
ON_THE_TABLE = [60.0, 60.0, 26.0, 10.0, np.pi / 2, 0.8]


class RectDetector:
    def __init__(self, *rects):
        self.rects = np.array(rects, np.float32).reshape(-1, 6)
        self.calls = 0

    def detect(self, rgb, prompt, depth=None):
        self.calls += 1
        return self.rects.copy()


@pytest.fixture
def stub_model(monkeypatch):
    """``lgdkit.load_model`` returns a model whose prediction is ``stub_model.rects`` (best first)."""
    import lgdkit

    class Pred:
        def __init__(self, grasps):
            self.grasps = grasps

    class Model:
        rects = [ACROSS_THE_BOX]

        def predict(self, rgb, prompt, samples=None, steps=None, seed=0):
            return Pred(np.array(self.rects, np.float32))

    model = Model()
    monkeypatch.setattr(lgdkit, "load_model", lambda name, device="cpu": model)
    return model


def test_pick_on_the_fake_robot_holds_the_box_and_does_not_claim_success():
    stages = []
    with create_robot("fake") as robot:
        res = pick(robot, RectDetector(ACROSS_THE_BOX), "grasp the red box",
                   on_stage=lambda stage, r: stages.append(stage))
        commands = len(robot.arm.commands)
    assert isinstance(res, PickResult) and res.failure is None
    assert stages == ["detected", "executing", "lifted", "held"]
    T = res.pose.T_base_tcp
    assert np.allclose(T[:2, 3], [0.6, 0.0], atol=0.003) and abs(T[0, 0]) == pytest.approx(1.0, abs=1e-6)
    assert 0.01 < T[2, 3] < 0.05  # between the table (z = 0) and the box top (0.05 m)
    assert res.closed.holding and res.held.width_m == pytest.approx(0.04, abs=1e-3)
    assert res.holding is True
    success, reason = res.gripper_verdict()
    assert success is None and "40.0 mm" in reason and "judge" in reason
    assert commands > 100  # the arm really moved: pre-grasp, down, lift


def test_an_arm_pushed_off_its_path_by_the_close_still_lifts_from_where_it_is():
    with create_robot("fake") as robot:
        tol = robot.profile.arm.tracking_tolerance_rad
        close = robot.gripper.close

        def close_and_push(force):  # the close turns the wrist (joint 7) by twice the tolerance
            out = close(force)
            q = robot.arm._q
            lo, hi = robot.arm.limits.position_min_rad[-1], robot.arm.limits.position_max_rad[-1]
            robot.arm._q = q + np.eye(len(q))[-1] * 2 * tol * (1 if hi - q[-1] > q[-1] - lo else -1)
            return out

        robot.gripper.close = close_and_push
        res = pick(robot, RectDetector(ACROSS_THE_BOX), "grasp the red box")
        lifted_tcp = robot.arm.tcp_pose()
    assert res.failure is None, res.error  # planned from the old start, the lift was refused ("safety")
    assert res.holding is True
    # the re-planned lift ends where the planned one would: above the grasp by the lift height
    assert lifted_tcp[2, 3] > res.pose.T_base_tcp[2, 3] + 0.05
    assert np.allclose(lifted_tcp[:3, :3], res.pose.T_base_tcp[:3, :3], atol=1e-3)  # and as it was planned


def test_pick_beside_the_box_closes_on_nothing_and_says_missed():
    with create_robot("fake") as robot:
        res = pick(robot, RectDetector(ON_THE_TABLE), "grasp the red box")
    assert res.failure is None and not res.closed.holding and res.holding is False
    success, reason = res.gripper_verdict()
    assert success is False and "nothing between the jaws" in reason


def test_pick_with_nothing_detected_does_not_move():
    with create_robot("fake") as robot:
        res = pick(robot, RectDetector(), "grasp the red box")
        assert robot.arm.commands == []
    assert res.failure == "no_grasp" and res.pose is None and res.holding is None


def test_pick_moves_home_first_and_estimates_the_table():
    with create_robot("fake") as robot:
        home = np.asarray(robot.profile.arm.home_rad)
        robot.arm.move_joints(home + np.array([0.2, 0.1, 0.0, -0.1, 0.0, -0.1, 0.3]))
        res = pick(robot, RectDetector(ACROSS_THE_BOX), "grasp the red box")
        obs = robot.camera.observe()
    assert res.failure is None and res.holding
    from lgdkit.grasping import depth_cloud

    assert table_height_m(depth_cloud(obs.depth_m, obs.K, obs.T_base_camera)) == pytest.approx(0.0, abs=1e-6)


def test_grasp_cli_on_the_fake_backend_end_to_end(capsys, stub_model):
    from lgdkit.cli import main

    rc = main(["grasp", "--backend", "fake", "grasp the red box", "--json"])
    assert rc == 0
    trial, summary = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
    assert trial["success"] is None and trial["failure"] is None and trial["target"] is None
    assert "40.0 mm" in trial["reason"]
    assert trial["grasp"][:2] == pytest.approx(ACROSS_THE_BOX[:2], abs=1e-3)
    assert summary["success_rate"] is None and summary["unjudged"] == 1
    stub_model.rects = [ON_THE_TABLE]
    assert main(["grasp", "--backend", "fake", "grasp the red box"]) == 0
    out = capsys.readouterr().out
    assert "failure: missed" in out and "success rate 0.00 over 1 trial(s)" in out


def test_backends_without_ground_truth_refuse_what_needs_it():
    with pytest.raises(NotAvailableError, match="ground truth; backend 'fake'"):
        run_trials("grasp the red box", backend="fake", detector="oracle")
    with pytest.raises(InputError, match="give the prompt"):
        run_trials(None, backend="fake", detector="model")
    with pytest.raises(InputError, match="--replay goes with --backend replay"):
        run_trials("grasp the box", backend="sim", detector="oracle", replay="somewhere")


def test_recorded_frames_play_back_to_the_same_grasp(tmp_path, stub_model):
    rec = tmp_path / "rec"
    live = run_trials("grasp the red box", backend="fake", detector="model", frames=2, record_frames=str(rec))
    played = run_trials("grasp the red box", backend="replay", replay=str(rec), detector="model", frames=2)
    assert live[0].grasp == played[0].grasp and live[0].failure is played[0].failure is None
    assert played[0].T_base_camera_source == "recording rec"
    # The replayed gripper closes on nothing real: no verdict, and it says why.
    assert played[0].success is None and "stand-in" in played[0].reason
    lines = (rec / "frames.jsonl").read_text().splitlines()
    assert len(lines) == 2 and set(json.loads(lines[0])) == {"rgb", "depth", "K", "T_base_camera", "timestamp_s"}

    from lgdkit.backends.fake import FakeCamera
    from lgdkit.backends.replay import ReplayCamera

    cam = FakeCamera(create_robot("fake").profile)
    with cam, ReplayCamera(cam.profile, rec) as replay:
        a, b = cam.observe(), replay.observe()
        assert np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth_m, b.depth_m)
        assert np.array_equal(a.K, b.K) and np.array_equal(a.T_base_camera, b.T_base_camera)
        replay.observe()
        with pytest.raises(BackendError, match="no more frames"):
            replay.observe()


def test_replay_reads_a_16_bit_millimetre_depth_and_refuses_broken_recordings(tmp_path):
    import cv2

    from lgdkit.backends.replay import ReplayCamera
    from lgdkit.imageio import write_image

    prof = create_robot("fake").profile
    with pytest.raises(InputError, match="not a frame recording"):
        ReplayCamera(prof, tmp_path)
    rgb = np.zeros((30, 40, 3), np.uint8)
    write_image(tmp_path / "c.png", rgb)
    cv2.imwrite(str(tmp_path / "d.png"), np.full((30, 40), 650, np.uint16))
    entry = {"rgb": "c.png", "depth": "d.png", "K": np.eye(3).tolist(), "T_base_camera": np.eye(4).tolist()}
    (tmp_path / "frames.jsonl").write_text(json.dumps(entry) + "\n")
    with ReplayCamera(prof, tmp_path, loop=True) as cam:
        for _ in range(2):
            assert cam.observe().depth_m == pytest.approx(np.full((30, 40), 0.65, np.float32))
    (tmp_path / "frames.jsonl").write_text(json.dumps({"rgb": "c.png"}) + "\n")
    with pytest.raises(InputError, match="Line 1 .* not a frame entry"):
        ReplayCamera(prof, tmp_path)
    with pytest.raises(InputError, match="needs a frame recording"):
        create_robot("replay")
