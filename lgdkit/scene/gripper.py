"""A free-floating two-finger gripper for checking grasp labels physically (close + lift).

``lift_test`` turns a 2D grasp rectangle into a top-down 3D grasp with the depth image and the camera, opens
the fingers to the rectangle's width, descends, closes with a force limit, lifts, and reports whether the
target object came up with it. The gripper is a base box moved by a fixed constraint and two prismatic box
fingers (position control, friction 1.5 with friction anchors), so it needs no robot.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lgdkit.se3 import rpy_to_quat_xyzw


@dataclass
class GripperConfig:
    """finger_half_m: finger box half sizes (x = thickness along the closing axis, y = jaw size, z = length);
    force_n: finger force limit; mu: finger friction; lift_m: how high to lift; success_lift_m: the object
    must rise at least this much; clearance_m: lowest finger tip height above the table."""

    finger_half_m: tuple = (0.005, 0.01, 0.02)
    force_n: float = 15.0
    mu: float = 1.5
    lift_m: float = 0.10
    success_lift_m: float = 0.05
    clearance_m: float = 0.001
    approach_m: float = 0.12


def _make_gripper(client, cfg: GripperConfig, pos, orn, half_open_m: float) -> tuple[int, int]:
    import pybullet as p

    fx, fy, fz = cfg.finger_half_m
    base_col = client.createCollisionShape(p.GEOM_BOX, halfExtents=[0.06, 0.015, 0.01])
    base_vis = client.createVisualShape(p.GEOM_BOX, halfExtents=[0.06, 0.015, 0.01], rgbaColor=[0.2, 0.2, 0.2, 1])
    f_col = client.createCollisionShape(p.GEOM_BOX, halfExtents=[fx, fy, fz])
    f_vis = client.createVisualShape(p.GEOM_BOX, halfExtents=[fx, fy, fz], rgbaColor=[0.6, 0.6, 0.6, 1])
    body = client.createMultiBody(
        baseMass=0.5, baseCollisionShapeIndex=base_col, baseVisualShapeIndex=base_vis, basePosition=pos,
        baseOrientation=orn, linkMasses=[0.05, 0.05], linkCollisionShapeIndices=[f_col, f_col],
        linkVisualShapeIndices=[f_vis, f_vis], linkPositions=[[0, 0, -0.01 - fz]] * 2,
        linkOrientations=[[0, 0, 0, 1]] * 2, linkInertialFramePositions=[[0, 0, 0]] * 2,
        linkInertialFrameOrientations=[[0, 0, 0, 1]] * 2, linkParentIndices=[0, 0],
        linkJointTypes=[p.JOINT_PRISMATIC] * 2, linkJointAxis=[[1, 0, 0], [-1, 0, 0]],
    )
    for j in (0, 1):
        client.resetJointState(body, j, half_open_m + fx)
        client.changeDynamics(body, j, lateralFriction=cfg.mu, frictionAnchor=True, spinningFriction=0.01)
    cid = client.createConstraint(body, -1, -1, -1, p.JOINT_FIXED, [0, 0, 0], [0, 0, 0], pos, childFrameOrientation=orn)
    return body, cid


def grasp_to_world(grasp, camera, depth: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Top-down 3D grasp of a rectangle: (centre on the visible surface [3], horizontal closing axis [3],
    opening width in metres)."""
    x, y, w, _, theta = (float(v) for v in grasp[:5])
    H, W = depth.shape
    z = float(depth[min(max(int(y), 0), H - 1), min(max(int(x), 0), W - 1)])
    K, T = camera.K, camera.T_world_camera

    def back(u, v):
        pc = np.array([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1], 1.0]) * z
        return T[:3, :3] @ pc + T[:3, 3]

    d = np.array([np.cos(theta), -np.sin(theta)])
    a, b = back(*(np.array([x, y]) + d * w / 2)), back(*(np.array([x, y]) - d * w / 2))
    axis = a - b
    axis[2] = 0.0
    width = float(np.linalg.norm(axis))
    return back(x, y), axis / max(width, 1e-9), width


def lift_test(client, built, camera, depth: np.ndarray, grasp, target_object_id: int,
              cfg: GripperConfig | None = None) -> bool:
    """Execute one grasp on a settled scene in ``client``; True when the target rises with the gripper."""
    import pybullet as p

    cfg = cfg or GripperConfig()
    top_z = built.spec.table.top_z
    centre, axis, width = grasp_to_world(grasp, camera, depth)
    fz = cfg.finger_half_m[2]
    # finger tips just above the table, or 4 cm below the surface seen at the grasp centre for tall objects
    tip_z = max(top_z + cfg.clearance_m, centre[2] - 0.04)
    base_z = tip_z + 2 * fz + 0.01
    orn = rpy_to_quat_xyzw((0.0, 0.0, float(np.arctan2(axis[1], axis[0])))).tolist()
    start = [float(centre[0]), float(centre[1]), base_z + cfg.approach_m]
    body, cid = _make_gripper(client, cfg, start, orn, width / 2 + 0.004)
    target = built.body_of[target_object_id]
    z0 = client.getBasePositionAndOrientation(target)[0][2]

    def hold(q):
        for j in (0, 1):
            client.setJointMotorControl2(body, j, p.POSITION_CONTROL, targetPosition=q, force=cfg.force_n,
                                         maxVelocity=0.2)

    def move(z_to, steps):
        z_from = client.getBasePositionAndOrientation(body)[0][2]
        for k in range(1, steps + 1):
            z = z_from + (z_to - z_from) * k / steps
            client.changeConstraint(cid, [start[0], start[1], z], orn, maxForce=300)
            client.stepSimulation()

    hold(width / 2 + 0.004 + cfg.finger_half_m[0])
    move(base_z, 120)
    hold(0.0)
    for _ in range(120):
        client.stepSimulation()
    move(base_z + cfg.lift_m, 150)
    for _ in range(60):
        client.stepSimulation()
    lifted = client.getBasePositionAndOrientation(target)[0][2] - z0 >= cfg.success_lift_m
    client.removeConstraint(cid)
    client.removeBody(body)
    return bool(lifted)
