"""Safety in the backend layer: requests outside the profile are refused; Ctrl-C stops the arm at rest."""

import numpy as np
import pytest

from lgdkit.backends import create_robot
from lgdkit.errors import SafetyError
from lgdkit.motion import JointTrajectory, plan_path


@pytest.fixture
def robot():
    r = create_robot("fake")
    with r:
        yield r


def _traj(q, dt):
    q = np.asarray(q, float)
    dq = np.gradient(q, dt, axis=0)
    return JointTrajectory(np.arange(len(q)) * dt, q, dq, np.zeros_like(q), dt)


def test_joint_position_limit_refused(robot):
    arm = robot.arm
    home = arm.joint_positions()
    goal = home.copy()
    goal[1] = 2.5  # the profile allows 2.059
    with pytest.raises(SafetyError, match="outside the joint position limits"):
        arm.move_joints(goal)
    q = np.linspace(home, goal, 2000)
    with pytest.raises(SafetyError, match="joint 2 would reach"):
        arm.execute(_traj(q, arm.dt_s))
    assert arm.commands == []


def test_velocity_limit_and_jumps_refused(robot):
    arm = robot.arm
    home = arm.joint_positions()
    goal = home + np.array([0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0])
    fast = _traj(np.linspace(home, goal, 20), arm.dt_s)  # 0.5 rad in 0.08 s
    with pytest.raises(SafetyError, match="joint 3 would move at"):
        arm.execute(fast)
    jump = JointTrajectory(np.arange(3) * arm.dt_s, np.stack([home, home, goal]), np.zeros((3, 7)),
                           np.zeros((3, 7)), arm.dt_s)
    with pytest.raises(SafetyError, match="joint 3 would jump"):
        arm.execute(jump)
    nan = _traj(np.linspace(home, home, 5), arm.dt_s)
    nan.positions_rad[2, 0] = np.nan
    with pytest.raises(SafetyError, match="NaN"):
        arm.execute(nan)
    off = np.array([0.2, 0.2, 0.2, 0.2, 0.2, -0.2, 0.2])
    elsewhere = plan_path([home + off, home + 2 * off], arm.limits, arm.dt_s)
    with pytest.raises(SafetyError, match="does not start at the arm's current"):
        arm.execute(elsewhere)
    assert arm.commands == []


def test_workspace_refused(robot):
    arm = robot.arm
    T = arm.tcp_pose()
    T[2, 3] = -0.05  # below the table top
    with pytest.raises(SafetyError, match="outside the workspace box"):
        arm.plan_cartesian([T])
    # A joint-space move whose tool would dive below the workspace floor is refused as a whole.
    goal = np.array([0.0, 1.2, 0.0, -1.2, 0.0, 0.5, 0.0])  # tool 2 cm below the table top
    assert arm.kinematics.fk(goal)[2, 3] < arm.profile.workspace.min_xyz_m[2]
    with pytest.raises(SafetyError, match="workspace"):
        arm.move_joints(goal)
    assert arm.commands == []


def test_a_straight_move_through_a_reconfiguration_is_refused_by_the_profiles_limit(robot):
    import dataclasses

    from lgdkit.errors import UnreachableError

    arm = robot.arm
    T = arm.tcp_pose()
    T[2, 3] -= 0.05
    assert len(arm.plan_cartesian([T], step_m=0.01)) > 1  # IK steps well within the default 1.5 rad
    arm.profile.arm = dataclasses.replace(arm.profile.arm, max_ik_jump_rad=1e-3)
    with pytest.raises(UnreachableError, match="reconfiguration"):
        arm.plan_cartesian([T], step_m=0.01)


def test_gripper_limits_refused(robot):
    g = robot.gripper
    with pytest.raises(SafetyError, match="grip force 120.0 N is outside"):
        g.close(force_n=120.0)
    with pytest.raises(SafetyError, match="outside its stroke"):
        g.move(0.09)
    with pytest.raises(SafetyError, match="speed"):
        g.move(0.04, speed_m_s=0.0)
    assert g.width() == pytest.approx(robot.profile.gripper.stroke_m)


def test_ctrl_c_stops_the_arm_at_rest(robot):
    arm = robot.arm
    home = arm.joint_positions()
    goal = home + np.array([0.6, 0.0, 0.0, 0.0, 0.0, 0.0, 0.8])
    traj = plan_path([home, goal], arm.limits, arm.dt_s, speed_scale=0.5)
    stop_at = len(traj) // 3

    def interrupt(i):
        if i == stop_at:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        arm.execute(traj, on_sample=interrupt)
    sent = np.array(arm.commands)
    assert len(sent) > stop_at + 1  # the stop trajectory was streamed after the interrupt
    final = arm.joint_state()
    assert np.allclose(final.velocities_rad_s, 0.0, atol=1e-9)
    # Stopped short of the goal, past the interruption point, without a jump.
    moving = [0, 6]
    assert np.all(np.abs(final.positions_rad - goal)[moving] > 0.05)
    steps = np.abs(np.diff(sent, axis=0)) / arm.dt_s
    assert np.all(steps <= arm.limits.velocity_max_rad_s * 1.01)
    # The stop decelerated: it ended within a short distance of the interruption point.
    assert np.max(np.abs(final.positions_rad - traj.positions_rad[stop_at])) < 0.3


def _tool_down(x, y, z):
    T = np.eye(4)
    T[:3, :3] = np.diag([1.0, -1.0, -1.0])
    T[:3, 3] = (x, y, z)
    return T


def _place(arm, q):
    """Put the fake arm at joint angles q (its state; no trajectory)."""
    arm._q = np.array(q, dtype=np.float64)


def test_workspace_checked_at_every_sample(robot):
    """The reported case: 9 samples within the velocity limits dip the tool below the floor between the first
    and the last, the only two an every-8th-sample check looked at."""
    arm = robot.arm
    floor = arm.profile.workspace.min_xyz_m[2]
    q0 = arm.kinematics.ik(_tool_down(0.6, 0.0, floor + 0.012), arm.joint_positions())
    _place(arm, q0)
    # The joint-space direction that lowers the tool fastest, scaled to 90 % of a joint's speed limit.
    eps = 1e-6
    grad = np.array([(arm.kinematics.fk(q0 + eps * e)[2, 3] - arm.kinematics.fk(q0 - eps * e)[2, 3]) / (2 * eps)
                     for e in np.eye(7)])
    step = -grad / np.max(np.abs(grad) / (0.9 * arm.limits.velocity_max_rad_s * arm.dt_s))
    q = q0 + np.outer([0, 1, 2, 3, 4, 3, 2, 1, 0], step)
    z = [arm.kinematics.fk(qi)[2, 3] for qi in q]
    assert z[0] > floor and z[-1] > floor and min(z) < floor - 0.005  # dips more than 5 mm below the floor
    traj = JointTrajectory(np.arange(9) * arm.dt_s, q, np.gradient(q, arm.dt_s, axis=0), np.zeros_like(q),
                           arm.dt_s)
    n = len(arm.commands)
    with pytest.raises(SafetyError, match=r"at sample [1-7] of 9 .* outside the workspace box"):
        arm.execute(traj)
    assert len(arm.commands) == n  # nothing was sent


def test_workspace_checked_between_samples(robot):
    """Both samples inside the box, the motion between them not: the wrist swings the tool through its lowest
    point (tool-down) between two samples 0.2 s apart, 3 mm below the floor."""
    arm = robot.arm
    floor = arm.profile.workspace.min_xyz_m[2]
    q_mid = arm.kinematics.ik(_tool_down(0.6, 0.0, floor - 0.003), arm.joint_positions())
    swing = np.zeros(7)
    swing[5] = 0.3  # joint 6 tilts the tool about the wrist: its TCP is lowest when the tool points down
    q = np.stack([q_mid - swing, q_mid + swing])
    z = [arm.kinematics.fk(qi)[2, 3] for qi in q]
    assert min(z) > floor + 0.003
    _place(arm, q[0])
    dt = 0.2  # joint 6 at 3 rad/s, within its 3.14 rad/s
    traj = JointTrajectory(np.array([0.0, dt]), q, np.tile((q[1] - q[0]) / dt, (2, 1)), np.zeros_like(q), dt)
    with pytest.raises(SafetyError, match=r"between samples 0 and 1 of 2 .* leave the workspace box"):
        arm.check_trajectory(traj)
    # The same swing 10 mm higher is accepted: the bound is not so loose that it refuses motion near the floor.
    q_high = arm.kinematics.ik(_tool_down(0.6, 0.0, floor + 0.007), q_mid)
    q2 = np.stack([q_high - swing, q_high + swing])
    _place(arm, q2[0])
    assert min(arm.kinematics.fk(qi)[2, 3] for qi in q2) > floor + 0.01
    arm.check_trajectory(JointTrajectory(np.array([0.0, dt]), q2, np.tile((q2[1] - q2[0]) / dt, (2, 1)),
                                         np.zeros_like(q2), dt))
