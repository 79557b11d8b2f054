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
