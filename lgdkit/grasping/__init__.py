"""The grasp loop: observe -> detect -> 6-DoF grasp -> plan -> execute -> close -> lift -> verify.

- ``pose``: pure geometry (image rectangle + depth + ``K`` + ``T_base_camera`` -> 6-DoF top-down grasp);
- ``detectors``: the LGD model, the simulator's oracle, and the fusion of frames by the grasp tracker;
- ``loop``: ``pick(robot, detector, prompt, calib) -> PickResult`` on any backend (the bases only);
- ``sim_trials``: sim scenes, the verdict from the simulator's ground truth, the video recorder,
  ``run_trials`` (what ``lgdkit grasp`` runs, on every backend) and ``bench_sim``.
"""

from lgdkit.grasping.detectors import (
    ModelDetector,
    OracleDetector,
    Truth,
    detect_fused,
    make_detector,
    principal_axis_grasp,
)
from lgdkit.grasping.loop import HOLD_S, LIFT_HEIGHT_M, PRE_GRASP_HEIGHT_M, PickResult, pick
from lgdkit.grasping.pose import (
    GRASP_DEPTH_M,
    GraspPose,
    depth_cloud,
    feasible_grasps,
    flipped,
    grasp_pose_from_rect,
    gripper_collides,
    open_width_m,
    order_poses,
    table_height_m,
    top_down_feasible,
)
from lgdkit.grasping.sim_trials import (
    SCENES,
    TrialResult,
    bench_sim,
    in_full_view,
    parse_prompt,
    run_pick_trial,
    run_trial,
    run_trials,
    sample_trial_scene,
    summarize,
)

__all__ = ["GRASP_DEPTH_M", "HOLD_S", "LIFT_HEIGHT_M", "PRE_GRASP_HEIGHT_M", "SCENES", "GraspPose", "ModelDetector",
           "OracleDetector", "PickResult", "TrialResult", "Truth", "bench_sim", "depth_cloud", "detect_fused",
           "feasible_grasps", "flipped", "grasp_pose_from_rect", "gripper_collides", "in_full_view", "make_detector",
           "open_width_m", "order_poses", "parse_prompt", "pick", "principal_axis_grasp", "run_pick_trial",
           "run_trial", "run_trials", "sample_trial_scene", "summarize", "table_height_m", "top_down_feasible"]
