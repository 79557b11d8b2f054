"""The grasp loop on any robot: observe -> detect -> 6-DoF grasp -> plan -> execute -> close -> lift -> hold.

``pick(robot, detector, prompt, calib)`` uses only what every backend has (``lgdkit.backends.base``): the
arm (joint state, Cartesian planning, execution behind the safety checks), the gripper (open, close, status),
the camera (``observe``) and ``Robot.wait``. It judges only what a real robot can measure: the gripper's
width and state after closing and again after the lift and hold. Whether the prompt's object is the one in
the gripper needs a judge that sees the world (the simulator's ground truth, ``sim_trials``); without one
``PickResult.holding`` is the gripper's word and nothing more.

1. At home (moved there if the arm is elsewhere), ``observe()`` -> ``detector.detect(rgb, prompt, depth)``
   -> grasps ``[K, 6]`` best first (``frames`` > 1: fused by the grasp tracker, ``detect_fused``).
2. ``grasp_pose_from_rect`` with the observation's ``K`` and ``T_base_camera`` (or a calibration file's)
   gives top-down tool poses; candidates are tried best first (``order_poses``), each also turned half a
   turn, until one is reachable (IK within the joint limits, the tool inside the workspace).
3. Chained jerk-limited segments: home -> pre-grasp (12 cm above the grasp, and high enough that the pads'
   tips pass 3 cm over the tallest thing the camera sees, ``transfer_floor_z_m``) -> grasp (slow, straight
   down) -> close -> lift 15 cm (slow) -> hold 2 s.

Failures: ``no_grasp`` (nothing detected), ``unreachable``, ``safety``, ``gripper`` (a gripper error),
``execution`` (another backend error); with a completed motion, ``failure`` is None and the gripper checks
say what they can.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np

from lgdkit.errors import BackendError, GripperError, SafetyError, UnreachableError
from lgdkit.grasping.detectors import detect_fused
from lgdkit.grasping.pose import (
    FINGERTIP_BELOW_TCP_M,
    GraspPose,
    depth_cloud,
    flipped,
    grasp_pose_from_rect,
    lowest_tcp_z_m,
    open_width_m,
    order_poses,
    table_height_m,
)

log = logging.getLogger(__name__)

HOLD_S = 2.0
PRE_GRASP_HEIGHT_M = 0.12
TRANSFER_CLEARANCE_M = 0.03
"""The pre-grasp pose keeps the pads' tips at least this far above the tallest thing the camera sees
(``transfer_floor_z_m``), so the move there from home passes over the scene."""
LIFT_HEIGHT_M = 0.15
FRAME_INTERVAL_S = 1.0 / 30.0
"""Time between the frames fused for one detection (a camera's next frame)."""


@dataclass
class PickResult:
    """What one ``pick`` did and what the robot itself could tell about it.

    ``failure``: None when the motion ran to the end, else ``no_grasp``, ``unreachable``, ``safety``,
    ``gripper`` or ``execution`` (``error``: the sentence). ``grasps``: the detections ``[K, 6]`` (best
    first); ``pose``: the executed grasp. ``closed``: the gripper's status after closing; ``held``: after the
    lift and hold (None if it could not be read). ``holding``: the gripper reports it holds something after
    the hold (None before the motion completed). ``timings``: seconds of detect, plan and execute (wall).
    """

    prompt: str
    failure: str | None = None
    error: str | None = None
    grasps: np.ndarray = field(default_factory=lambda: np.zeros((0, 6), np.float32))
    observation: object = None
    pose: GraspPose | None = None
    T_base_camera_source: str = "backend"
    closed: object = None
    held: object = None
    timings: dict = field(default_factory=dict)

    @property
    def holding(self) -> bool | None:
        if self.failure is not None or self.closed is None:
            return None
        return bool(self.closed.holding and self.held is not None and self.held.holding)

    def gripper_verdict(self) -> tuple[bool | None, str]:
        """(success, reason) from the gripper alone: False when it closed on nothing or lost what it held,
        None when it holds something (a gripper cannot tell which object that is)."""
        if self.failure is not None:
            return False, self.error or self.failure
        if not self.closed.holding:
            return False, f"the gripper closed to {self.closed.width_m * 1000:.1f} mm: nothing between the jaws"
        if self.held is None or not self.held.holding:
            return False, "the gripper held something after closing but not after the lift"
        return None, (f"the gripper holds something {self.held.width_m * 1000:.1f} mm wide after the lift "
                      f"({self.held.force_n:.1f} N); whether it is the prompt's object needs a judge that sees it")


def camera_model(robot, obs, calib=None):
    """``(K, T_base_camera, dist, source)`` for the loop's geometry: the observation's, or a calibration
    file's (``lgdkit calibrate``). Calibration files hold OpenCV intrinsics (pixel i's centre at i); the
    loop's pixels are continuous (centre at i + 0.5), so the principal point moves by half a pixel;
    distortion is removed per point."""
    if calib is None:
        return obs.K, obs.T_base_camera, None, obs.extras.get("T_base_camera_source", "backend")
    K = np.asarray(calib.K, float).copy()
    K[:2, 2] += 0.5
    dist = np.asarray(calib.dist, float).reshape(-1)
    T_base_camera = calib.T_base_camera(robot.arm.kinematics.fk(robot.arm.joint_positions()))
    return K, T_base_camera, dist, "calibration file"


def pick(robot, detector, prompt: str, calib=None, *, frames: int = 1, table_z_m: float | None = None,
         observation=None, on_stage=None) -> PickResult:
    """Grasp what ``prompt`` names and lift it, on a connected ``Robot``; see the module docstring.

    ``calib``: a ``CalibrationResult`` whose ``K`` and ``T_base_camera`` replace the camera's. ``table_z_m``:
    the table top in the base frame (the pads stay above it); None: estimated from the depth image
    (``table_height_m``). ``observation``: the first frame, if the caller already has it. ``on_stage(stage,
    result)`` is called at ``detected``, ``executing`` (before the first motion), ``lifted`` and ``held``.
    """
    prof = robot.profile
    arm, grip = robot.arm, robot.gripper
    result = PickResult(prompt)
    timings = result.timings
    home = np.asarray(prof.arm.home_rad, float)
    if observation is None:
        if np.max(np.abs(arm.joint_positions() - home)) > prof.arm.tracking_tolerance_rad:
            robot.home()
        observation = robot.camera.observe()

    def notify(stage: str) -> None:
        if on_stage is not None:
            on_stage(stage, result)

    K, T_base_camera, dist, result.T_base_camera_source = camera_model(robot, observation, calib)
    t = time.perf_counter()

    def observe(k: int):
        if k == 0:
            return observation
        robot.wait(FRAME_INTERVAL_S)  # another frame a little later (the model samples anew)
        return robot.camera.observe()

    grasps, obs = detect_fused(detector, prompt, observe, frames)
    result.grasps, result.observation = grasps, obs
    timings["detect"] = time.perf_counter() - t
    notify("detected")
    if len(grasps) == 0:
        result.failure, result.error = "no_grasp", "nothing was detected"
        return result

    t = time.perf_counter()
    cloud = depth_cloud(obs.depth_m, K, T_base_camera, dist)
    if table_z_m is None:
        table_z_m = table_height_m(cloud)
    z_min = lowest_tcp_z_m(prof, table_z_m)
    plan, last_err = _plan(arm, prof, grasps, obs.depth_m, K, T_base_camera, dist, z_min, cloud, table_z_m)
    timings["plan"] = time.perf_counter() - t
    if plan is None:
        log.info("no reachable grasp (%s)", last_err)
        result.failure, result.error = "unreachable", str(last_err) if last_err else "no candidate was reachable"
        return result
    result.pose, to_pre, down, up = plan

    t = time.perf_counter()
    notify("executing")
    try:
        grip.open(open_width_m(result.pose, prof.gripper.stroke_m))
        arm.execute(to_pre)
        arm.execute(down)
        result.closed = grip.close(prof.gripper.default_force_n)
        arm.execute(lift_from_here(arm, prof, up))
        notify("lifted")
        robot.wait(HOLD_S)
        notify("held")
    except SafetyError as err:
        result.failure, result.error = "safety", str(err)
    except GripperError as err:
        result.failure, result.error = "gripper", str(err)
    except BackendError as err:
        result.failure, result.error = "execution", str(err)
    finally:
        timings["execute"] = time.perf_counter() - t
    if result.failure is not None:
        log.info("%s", result.error)
        return result
    try:
        result.held = grip.status()
    except GripperError as err:
        log.info("gripper status after the hold: %s", err)
    return result


def lift_from_here(arm, prof, up):
    """The planned lift ``up``, or, when closing on the object has pushed the arm further than its tracking
    tolerance from where the lift starts (a heavy or wedged object), the same straight lift re-planned from
    where the arm is, so that the loop lifts instead of refusing a trajectory that no longer starts at it."""
    here = arm.joint_positions()
    if np.max(np.abs(here - up.positions_rad[0])) <= prof.arm.tracking_tolerance_rad:
        return up
    return arm.plan_cartesian([arm.kinematics.fk(up.final_position)], q_start=here,
                              speed_scale=prof.arm.approach_speed_scale, step_m=0.03)


def transfer_floor_z_m(cloud_base: np.ndarray, rank: int = 10) -> float:
    """The lowest tool-centre height at which the pads' tips clear the scene by ``TRANSFER_CLEARANCE_M``: its
    ``rank``-th highest seen point (a few stray depth readings above the scene do not count) plus the
    clearance and the tips' offset below the tool-centre point. -inf with no points."""
    if len(cloud_base) == 0:
        return float("-inf")
    k = len(cloud_base) - min(rank, len(cloud_base))  # the rank-th highest, in ascending order
    top = float(np.partition(cloud_base[:, 2], k)[k])
    return top + TRANSFER_CLEARANCE_M + FINGERTIP_BELOW_TCP_M


def _plan(arm, prof, grasps, depth_m, K, T_base_camera, dist, z_min: float, cloud, table_z_m: float):
    """The first reachable candidate: ``((pose, to_pre, down, up), None)`` or ``(None, last error)``."""
    home = np.asarray(prof.arm.home_rad, float)
    last_err = None
    poses = []
    for g in grasps:
        try:
            poses.append(grasp_pose_from_rect(g, depth_m, K, T_base_camera, prof.gripper.stroke_m, z_min, dist))
        except UnreachableError as err:
            last_err = err
    stroke = prof.gripper.stroke_m
    floor_z = transfer_floor_z_m(cloud)
    for pose in order_poses(poses, cloud, table_z_m, lambda ps: open_width_m(ps, stroke)):
        for T in (pose.T_base_tcp, flipped(pose.T_base_tcp)):
            pre, lift = T.copy(), T.copy()
            pre[2, 3] = max(T[2, 3] + PRE_GRASP_HEIGHT_M, floor_z)
            lift[2, 3] += LIFT_HEIGHT_M
            slow = prof.arm.approach_speed_scale
            try:
                to_pre = arm.plan_cartesian([pre], q_start=home)
                down = arm.plan_cartesian([T], q_start=to_pre.final_position, speed_scale=slow, step_m=0.03)
                up = arm.plan_cartesian([lift], q_start=down.final_position, speed_scale=slow, step_m=0.03)
            except (UnreachableError, SafetyError) as err:
                last_err = err
                continue
            return (pose, to_pre, down, up), None
    return None, last_err
