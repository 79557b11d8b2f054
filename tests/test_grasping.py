"""The grasp loop: rectangle -> 6-DoF pose against synthetic ground truth, prompts, full sim trials."""

import json

import numpy as np
import pytest

from lgdkit.backends.config import load_profile
from lgdkit.errors import InputError, ModelFileError, NotAvailableError
from lgdkit.grasping import (
    GRASP_DEPTH_M,
    OracleDetector,
    TrialResult,
    Truth,
    flipped,
    grasp_pose_from_rect,
    parse_prompt,
    principal_axis_grasp,
    run_trial,
    run_trials,
    sample_trial_scene,
    summarize,
)
from lgdkit.scene.camera import intrinsics, look_at, project

STROKE_M = load_profile("iiwa_2f85_sim").gripper.stroke_m


def _raycast_box_scene(K, T_base_camera, W, H, box_lo, box_hi):
    """Depth (along the optical axis) of a table z = 0 with an axis-aligned box on it (its top face only)."""
    u, v = np.meshgrid(np.arange(W) + 0.5, np.arange(H) + 0.5)
    rays_c = np.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], np.ones_like(u)], axis=-1)
    R, o = T_base_camera[:3, :3], T_base_camera[:3, 3]
    rays = rays_c @ R.T  # base-frame direction per unit optical depth
    depth = np.empty((H, W), np.float32)
    t_top = (box_hi[2] - o[2]) / rays[..., 2]
    p_top = o + t_top[..., None] * rays
    on_top = np.all((p_top[..., :2] >= box_lo[:2]) & (p_top[..., :2] <= box_hi[:2]), axis=-1)
    depth[:] = (0.0 - o[2]) / rays[..., 2]
    depth[on_top] = t_top[on_top]
    return depth


@pytest.mark.parametrize("tilt", [0.0, 0.3])
def test_grasp_pose_from_rect_matches_synthetic_truth(tilt):
    W = H = 224
    K = intrinsics(W, H, 50.0)
    target = np.array([0.6, 0.05, 0.0])
    eye = target + 0.55 * np.array([-np.sin(tilt), 0.0, np.cos(tilt)])
    T_base_camera = look_at(eye, target, [1.0, 0.3, 0.0])
    box_lo, box_hi = np.array([0.57, 0.02, 0.0]), np.array([0.63, 0.08, 0.05])
    depth = _raycast_box_scene(K, T_base_camera, W, H, box_lo, box_hi)
    # A grasp across the box top along base x, drawn where the top's centre projects.
    cam = type("C", (), {"K": K, "T_world_camera": T_base_camera})
    centre, end = project(cam, np.array([[0.6, 0.05, 0.05], [0.64, 0.05, 0.05]]))
    d = end - centre
    theta = np.arctan2(-d[1], d[0])
    w = 2 * np.linalg.norm(d)
    pose = grasp_pose_from_rect([centre[0], centre[1], w, 10.0, theta, 1.0], depth, K, T_base_camera, STROKE_M)
    T = pose.T_base_tcp
    assert np.allclose(T[:2, 3], [0.6, 0.05], atol=0.004)
    assert T[2, 3] == pytest.approx(0.05 - GRASP_DEPTH_M, abs=0.004)
    assert pose.top_z_m == pytest.approx(0.05, abs=0.003)
    assert pose.width_m == pytest.approx(0.08, abs=0.004)
    assert np.allclose(T[:3, 2], [0, 0, -1], atol=1e-9)  # approach straight down
    assert abs(T[0, 0]) == pytest.approx(1.0, abs=0.01)  # closing along base x
    R = T[:3, :3]
    assert np.allclose(R @ R.T, np.eye(3), atol=1e-9) and np.linalg.det(R) == pytest.approx(1.0)
    assert np.allclose(flipped(T)[:3, 0], -T[:3, 0]) and np.allclose(flipped(T)[:3, 3], T[:3, 3])
    # A thin object: the pads stop at the floor given, not in the table.
    low = grasp_pose_from_rect([centre[0], centre[1], w, 10.0, theta], depth, K, T_base_camera, STROKE_M,
                               z_min_m=0.04)
    assert low.T_base_tcp[2, 3] == pytest.approx(0.04)


def test_principal_axis_closes_across_the_narrow_side():
    mask = np.zeros((100, 100), bool)
    mask[45:55, 20:80] = True  # a bar along x: close along y (theta = +-pi/2)
    g = principal_axis_grasp(mask, 8.0, 2.0)
    assert g[:2] == pytest.approx([50.0, 50.0], abs=0.6)
    assert abs(abs(g[4]) - np.pi / 2) < 1e-6 and g[2] == pytest.approx(14.0, abs=1.0)


def test_parse_prompt_and_scene_for_prompt():
    t = parse_prompt("Grasp the red mug by its handle")
    assert (t.category, t.color, t.size, t.part) == ("mug", "red", None, "handle")
    assert parse_prompt("pick up the small toy duck").category == "duck"
    assert parse_prompt("pick up the small toy duck").size == "small"
    with pytest.raises(InputError, match="names no object"):
        parse_prompt("grasp the unicorn")
    rng = np.random.default_rng(0)
    spec, prompt, target, part = sample_trial_scene(rng, "cluttered", "hand me the blue knife")
    assert len(spec.objects) >= 5
    obj = spec.object(target)
    assert (obj.category, obj.color) == ("knife", "blue")
    assert part == 1  # the knife's grasp part: its handle
    assert sum(o.category == "knife" and o.color == "blue" for o in spec.objects) == 1
    spec, prompt, target, part = sample_trial_scene(np.random.default_rng(1), "single", None)
    assert len(spec.objects) == 1 and target == spec.objects[0].id and prompt


def test_one_full_sim_trial_through_the_cli(capsys):
    from lgdkit.cli import main

    # A box, as the other oracle trials here: the red mug's seed-0 oracle grasp lifts the mug on an Intel
    # Sapphire Rapids machine and misses it on an AMD EPYC one (the physics' floating point differs by CPU).
    rc = main(["grasp", "--backend", "sim", "grasp the red box", "--detector", "oracle", "--json", "--frames", "2"])
    assert rc == 0
    lines = [json.loads(x) for x in capsys.readouterr().out.strip().splitlines()]
    trial, summary = lines
    assert trial["prompt"] == "grasp the red box" and trial["target"] == "red box"
    assert trial["success"] is True and trial["failure"] is None and trial["lifted"] == "red box"
    assert trial["T_base_camera_source"] == "sim ground truth"
    assert {"setup", "detect", "plan", "execute", "total", "sim"} <= set(trial["timings"])
    assert summary["summary"] is True and summary["success_rate"] == 1.0 and summary["trials"] == 1


class _WrongOracle(OracleDetector):
    """Ground-truth grasps for an object other than the prompt's."""

    def prepare(self, obs, truth):
        from lgdkit.scene.objects import CATEGORIES

        other = [i for i in self.world.object_ids() if i != truth.object_id][0]
        part = CATEGORIES[self.world.built.spec.object(other).category].grasp_part_index
        super().prepare(obs, Truth(other, part))


def test_lifting_another_object_is_wrong_object():
    from lgdkit.backends import create_robot

    robot = create_robot("sim")
    det = _WrongOracle(stroke_m=robot.profile.gripper.stroke_m)
    with robot:
        det.world = robot.world
        res = run_trial(robot, det, trial=0, seed=5, scene="cluttered")
    assert not res.success
    assert res.failure == "wrong_object"
    assert res.lifted and res.target not in res.lifted


def test_can_gripper_trial_and_recording(tmp_path):
    out = tmp_path / "trial.mp4"
    res = run_trials("pick up the box", scene="single", seed=1, detector="oracle", gripper="can", record=str(out))
    assert res[0].success, res[0]
    assert out.stat().st_size > 10_000


def test_model_detector_without_a_model_says_so(tmp_path):
    with pytest.raises((ModelFileError, NotAvailableError), match="--detector oracle|not available"):
        run_trials("grasp the red mug", detector="model", model=str(tmp_path / "no_such_model"))


def test_model_detector_adapter(monkeypatch):
    import lgdkit
    from lgdkit.grasping import ModelDetector

    calls = []

    class Pred:
        def __init__(self, grasps):
            self.grasps = grasps

    class StubModel:
        def predict(self, rgb, prompt, samples=8, steps=None, seed=0):
            calls.append((prompt, samples, seed))
            g = np.zeros((samples, 6), np.float32)
            g[:, 5] = np.arange(samples)  # worst first: the adapter must sort
            return Pred(g)

    monkeypatch.setattr(lgdkit, "load_model", lambda name, device="cpu": StubModel())
    det = ModelDetector("default", samples=4, seed=7)
    g = det.detect(np.zeros((8, 8, 3), np.uint8), "grasp the mug")
    det.detect(np.zeros((8, 8, 3), np.uint8), "grasp the mug")
    assert g.shape == (4, 6) and list(g[:, 5]) == [3, 2, 1, 0]
    assert calls == [("grasp the mug", 4, 7), ("grasp the mug", 4, 8)]


def test_trial_with_a_calibration_file(tmp_path):
    from lgdkit.backends import load_profile
    from lgdkit.calibration.result import CalibrationResult, save_calibration

    prof = load_profile("iiwa_2f85_sim_fixed_camera")
    T = np.asarray(prof.camera.T_base_camera, float).copy()
    T[:3, 3] += [0.002, -0.001, 0.001]  # a calibration is never exact
    calib = CalibrationResult(mode="eye-to-hand", robot_profile=prof.name, image_size=(224, 224),
                              K=np.asarray(prof.camera.K, float), dist=np.zeros(5), T=T, T_board=np.eye(4),
                              method="test")
    path = save_calibration(tmp_path / "calib.json", calib)
    res = run_trials("pick up the box", seed=2, detector="oracle", profile=prof.name, calib=str(path))
    assert res[0].T_base_camera_source == "calibration file"
    assert res[0].success, res[0]
    with pytest.raises(InputError, match="fixed camera"):
        run_trials("pick up the box", detector="oracle", calib=str(path))


def test_gripper_collides_with_what_the_camera_sees_beside_the_grasp():
    from lgdkit.grasping import GraspPose, gripper_collides

    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])  # closing along base x, approach down
    T[:3, 3] = [0.6, 0.0, 0.02]
    pose = GraspPose(T, 0.04, np.zeros(6), 0.03)
    xs, ys = np.meshgrid(np.linspace(0.5, 0.7, 81), np.linspace(-0.1, 0.1, 81))
    table = np.stack([xs.ravel(), ys.ravel(), np.zeros(xs.size)], axis=1)
    assert not gripper_collides(pose, table, open_width_m=0.05)
    # A neighbour 3 cm tall just outside the opening, under the left pad's footprint (x in [0.625, 0.635]).
    neighbour = table[(np.abs(table[:, 0] - 0.63) < 0.004) & (np.abs(table[:, 1]) < 0.01)] + [0, 0, 0.03]
    assert gripper_collides(pose, np.concatenate([table, neighbour]), open_width_m=0.05)
    # The same object inside the opening is what the jaws close on, not a collision.
    assert not gripper_collides(pose, np.concatenate([table, neighbour - [0.02, 0, 0]]), open_width_m=0.05)
    # ... unless it stands taller than the fingers are long: then the palm comes down on it (the pads' tips are
    # at 1 cm, the palm's underside 5.5 cm above them, its footprint 11 x 6 cm): a 7 cm tall block under the
    # palm but outside both pads' footprints stops the palm; a 6 cm one, or one beside the palm, does not.
    block = table[(np.abs(table[:, 0] - 0.6) < 0.004) & (np.abs(table[:, 1] - 0.02) < 0.004)]
    assert gripper_collides(pose, np.concatenate([table, block + [0, 0, 0.07]]), open_width_m=0.05)
    assert not gripper_collides(pose, np.concatenate([table, block + [0, 0, 0.06]]), open_width_m=0.05)
    assert not gripper_collides(pose, np.concatenate([table, block + [0, 0.04, 0.07]]), open_width_m=0.05)


def test_candidates_over_bare_table_and_colliding_jaws_go_last():
    from lgdkit.grasping import GraspPose, order_poses

    table = np.stack([*np.meshgrid(np.linspace(0.5, 0.7, 81), np.linspace(-0.1, 0.1, 81)), np.zeros((81, 81))],
                     axis=-1).reshape(-1, 3)

    def pose(x, top_z):
        T = np.eye(4)
        T[:3, :3] = np.diag([1.0, -1.0, -1.0])
        T[:3, 3] = [x, 0.0, max(top_z - 0.02, 0.01)]
        return GraspPose(T, 0.03, np.array([x, 0, 0, 0, 0, 0]), top_z)

    bare, ok1, ok2 = pose(0.55, 0.003), pose(0.6, 0.04), pose(0.62, 0.05)
    # 6 cm tall: under the right pad of the grasp at 0.65, and at the palm's edge of the one at 0.62 but lower
    # than its underside (gripper_collides)
    post = table[(np.abs(table[:, 0] - 0.675) < 0.004) & (np.abs(table[:, 1]) < 0.01)] + [0, 0, 0.06]
    collide = pose(0.65, 0.05)  # its right pad (x in [0.67, 0.68]) comes down on the post at x = 0.675
    order = order_poses([bare, collide, ok1, ok2], np.concatenate([table, post]), 0.0, lambda p: 0.04)
    assert [p.rect[0] for p in order] == [0.6, 0.62, 0.65, 0.55]


def test_feasible_grasps_refuse_what_a_top_down_gripper_cannot_hold():
    from types import SimpleNamespace

    from lgdkit.grasping import feasible_grasps

    prof = load_profile("iiwa_2f85_sim")
    W = H = 224
    K = intrinsics(W, H, 50.0)
    T_base_camera = look_at(np.array([0.6, 0.05, 0.55]), np.array([0.6, 0.05, 0.0]), [1.0, 0.3, 0.0])
    cam = type("C", (), {"K": K, "T_world_camera": T_base_camera})

    def depth_of(*boxes):
        return np.min([_raycast_box_scene(K, T_base_camera, W, H, np.array(lo), np.array(hi)) for lo, hi in boxes],
                      axis=0)

    def rect_across(x, y, z, half_m):  # closing along base x over (x, y) at height z
        centre, end = project(cam, np.array([[x, y, z], [x + half_m, y, z]]))
        d = end - centre
        return [centre[0], centre[1], 2 * np.linalg.norm(d), 10.0, np.arctan2(-d[1], d[0]), 1.0]

    block = ([0.57, 0.02, 0.0], [0.63, 0.08, 0.05])  # 6 x 6 x 5 cm
    sheet = ([0.57, 0.02, 0.0], [0.63, 0.08, 0.003])  # a 3 mm sheet: nothing between the jaws
    post = ([0.59, 0.07, 0.0], [0.61, 0.082, 0.12])  # 12 cm tall, beside the block's grasp: under the palm
    on_block = rect_across(0.6, 0.05, 0.05, 0.04)

    def feasible(depth, rects):
        obs = SimpleNamespace(depth_m=depth, K=K, T_base_camera=T_base_camera)
        return list(feasible_grasps(prof, np.array(rects, float), obs, 0.0))

    assert feasible(depth_of(block), [on_block]) == [True]
    assert feasible(depth_of(sheet), [rect_across(0.6, 0.05, 0.003, 0.04)]) == [False]
    # the post stands within the palm's footprint (6 cm across the closing axis) and outside the pads'
    assert feasible(depth_of(block, post), [on_block, rect_across(0.6, 0.03, 0.05, 0.04)]) == [False, True]
    no_depth = depth_of(block)
    no_depth[:] = 0.0  # no valid readings under the rectangle
    assert feasible(no_depth, [on_block]) == [False]


def test_the_oracle_with_a_robot_profile_puts_the_labels_it_could_execute_first(monkeypatch):
    from types import SimpleNamespace

    import lgdkit.grasping.detectors as detectors

    seg = np.zeros((120, 120), np.uint16)
    seg[40:80, 50:66] = (0 + 1) * 16  # object 0, part 0: a 16 x 40 px bar
    obs = SimpleNamespace(extras={"seg": seg}, depth_m=np.full((120, 120), 0.5, np.float32),
                          K=intrinsics(120, 120, 50.0), T_base_camera=np.eye(4))
    prof = load_profile("iiwa_2f85_sim")

    def labels(profile, feasible, samples=4):
        monkeypatch.setattr(detectors, "feasible_grasps", lambda prof, g, o, table_z: feasible(g))
        oracle = OracleDetector(stroke_m=STROKE_M, samples=samples, profile=profile)
        oracle.prepare(obs, Truth(0, 0, 0.0))
        return oracle.detect(None, "")

    everything = lambda g: np.ones(len(g), bool)  # noqa: E731
    pool = labels(None, everything, samples=50)  # the labeller's pool, best T~ first
    assert len(pool) >= 6 and np.all(np.diff(pool[:, 5]) <= 0)
    assert np.array_equal(labels(None, everything), pool[:4])
    assert np.array_equal(labels(prof, everything), pool[:4])  # all executable: the labeller's order
    # The two best cannot be executed: the next executable ones of the pool take their place.
    assert np.array_equal(labels(prof, lambda g: np.arange(len(g)) >= 2), pool[2:6])


def test_the_pre_grasp_floor_clears_the_tallest_thing_seen_not_a_few_stray_readings():
    from lgdkit.grasping.loop import TRANSFER_CLEARANCE_M, transfer_floor_z_m
    from lgdkit.grasping.pose import FINGERTIP_BELOW_TCP_M

    rng = np.random.default_rng(0)
    table = np.stack([rng.uniform(0.4, 0.8, 5000), rng.uniform(-0.2, 0.2, 5000), np.zeros(5000)], axis=1)
    post = np.stack([np.full(60, 0.6), np.full(60, 0.1), np.linspace(0.0, 0.27, 60)], axis=1)  # a 27 cm brush
    strays = np.array([[0.5, 0.0, 0.9]] * 5)  # flying pixels
    lift = TRANSFER_CLEARANCE_M + FINGERTIP_BELOW_TCP_M
    assert transfer_floor_z_m(table) == pytest.approx(lift)
    # the 10th highest point: the strays take five, so the post's fifth highest
    assert transfer_floor_z_m(np.concatenate([table, post, strays])) == pytest.approx(0.27 * 55 / 59 + lift)
    assert transfer_floor_z_m(np.zeros((0, 3))) == float("-inf")


def test_in_full_view_rejects_targets_cut_by_the_border():
    from lgdkit.grasping import in_full_view

    seg = np.zeros((50, 50), np.uint16)
    seg[10:20, 10:20] = (0 + 1) * 16  # object 0 inside
    seg[30:40, 48:50] = (1 + 1) * 16 + 1  # object 1 touches the right border
    obs = type("O", (), {"extras": {"seg": seg}})
    assert in_full_view(obs, 0)
    assert not in_full_view(obs, 1)
    assert not in_full_view(obs, 2)  # not seen at all


def test_bench_sim_rows_and_a_model_that_cannot_load(capsys):
    from lgdkit.cli import main

    rc = main(["bench", "sim", "--trials", "1", "--scenes", "single", "--detectors", "oracle,model",
               "--model", "/nonexistent/model"])
    assert rc == 0
    out = capsys.readouterr().out
    oracle = [line for line in out.splitlines() if line.strip().startswith("oracle")]
    model = [line for line in out.splitlines() if line.strip().startswith("model")]
    assert len(oracle) == 1 and "1.00" in oracle[0], out
    assert len(model) == 1 and "not run" in model[0], out
    assert main(["bench", "sim", "--trials", "1", "--detectors", "oracle,magic"]) == 2
    assert "Unknown detector 'magic'" in capsys.readouterr().err


def test_backprojection_removes_a_calibrations_distortion():
    import cv2

    from lgdkit.grasping.pose import _backproject

    K = intrinsics(224, 224, 50.0)
    dist = np.array([0.05, -0.2, 0.001, -0.001, 0.0])
    pts = np.array([[0.05, -0.03, 0.5], [-0.1, 0.08, 0.6], [0.0, 0.0, 0.4]])
    K_cv = K.copy()
    K_cv[:2, 2] -= 0.5
    uv_cv, _ = cv2.projectPoints(pts, np.zeros(3), np.zeros(3), K_cv, dist)
    uv = uv_cv.reshape(-1, 2) + 0.5  # continuous pixel coordinates
    assert np.allclose(_backproject(uv, pts[:, 2], K, dist), pts, atol=1e-5)
    assert not np.allclose(_backproject(uv, pts[:, 2], K), pts, atol=1e-4)  # ignoring it would be wrong


def test_grasp_loop_with_the_committed_calibration_file():
    from pathlib import Path

    from lgdkit.calibration.result import load_calibration

    path = Path(__file__).resolve().parent.parent / "calib" / "sim_fixed_camera.json"
    calib = load_calibration(path, expect_profile="iiwa_2f85_sim_fixed_camera", expect_size=(224, 224))
    assert calib.mode == "eye-to-hand"
    res = run_trials("pick up the box", seed=2, detector="oracle", profile="iiwa_2f85_sim_fixed_camera",
                     calib=str(path))
    assert res[0].T_base_camera_source == "calibration file"
    assert res[0].success, res[0]  # the committed calibration (0.5 mm, docs/calibration.md)


def test_one_trial_with_the_embedded_default_model():
    res = run_trials("grasp the red mug", scene="single", seed=0, detector="model", model="default")
    assert len(res) == 1 and res[0].prompt == "grasp the red mug"
    assert res[0].success or res[0].failure  # a verdict either way, judged by the simulator


def test_summary_lists_each_failed_trial_with_the_loops_sentence():
    ok = TrialResult(0, 0, "single", "grasp the mug", "red mug", True, "red mug", None)
    blocked = TrialResult(1, 0, "single", "grasp the pen holder", "black pen_holder", False, None, "execution",
                          reason="The arm ended 0.104 rad from its target (blocked or overloaded?).")
    unjudged = TrialResult(2, 0, "single", "grasp the cup", "", None, None, None, reason="holding something")
    s = summarize([ok, blocked, unjudged])
    assert [t["trial"] for t in s["failed_trials"]] == [1, 2]
    assert s["failed_trials"][0] == {"trial": 1, "prompt": "grasp the pen holder", "target": "black pen_holder",
                                     "failure": "execution", "lifted": None,
                                     "reason": "The arm ended 0.104 rad from its target (blocked or overloaded?)."}
    assert s["failures"] == {"execution": 1} and s["unjudged"] == 1
