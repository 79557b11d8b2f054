"""The backend contract (docs/robot.md), run on every registered backend: sim, fake, replay, and any other."""

import numpy as np
import pytest

from lgdkit.backends import Observation, available_robots, create_robot, load_profile
from lgdkit.errors import BackendError, InputError


def _sim_scene(robot):
    from lgdkit.scene.builder import sample_scene_spec
    from lgdkit.scene.camera import sample_camera

    rng = np.random.default_rng(3)
    robot.load_scene(sample_scene_spec(rng, (2, 2), "plain"), sample_camera(rng, 224, "plain"))


def _fake_recording(folder):
    """Three frames of the fake camera, written by the frame recorder (the replay backend's input)."""
    from lgdkit.backends.fake import FakeCamera
    from lgdkit.backends.replay import FrameRecorder

    with FrameRecorder(FakeCamera(load_profile("iiwa_2f85_sim")), folder) as cam:
        for _ in range(3):
            cam.observe()
    return folder


# What a backend needs before the contract can run on it: (arguments to create_robot, set-up once connected).
# A backend that needs nothing has no entry; one that cannot be built here (hardware) must say so in its entry.
_SETUP = {
    "sim": (lambda tmp: {}, _sim_scene),
    "replay": (lambda tmp: {"recording": _fake_recording(tmp / "rec")}, None),
}


@pytest.mark.parametrize("name", available_robots())
def test_backend_contract(name, tmp_path):
    make_args, ready = _SETUP.get(name, (lambda tmp: {}, None))
    check_contract(create_robot(name, **make_args(tmp_path)), ready)


def check_contract(robot, ready=None):
    """The contract of docs/robot.md §1a on a not-yet-connected robot; ``ready(robot)``: set-up once connected."""
    prof = robot.profile
    with pytest.raises(BackendError, match="not connected"):
        robot.arm.joint_state()
    with robot:
        assert robot.arm.is_connected and robot.gripper.is_connected and robot.camera.is_connected
        if ready is not None:
            ready(robot)
        assert isinstance(robot.ground_truth, bool)
        home = np.asarray(prof.arm.home_rad)
        st = robot.arm.joint_state()
        assert st.positions_rad.shape == (7,) and st.velocities_rad_s.shape == (7,)
        assert np.allclose(st.positions_rad, home, atol=1e-3)

        obs = robot.camera.observe()
        assert isinstance(obs, Observation)
        h, w = obs.depth_m.shape
        assert obs.rgb.shape == (h, w, 3) and obs.rgb.dtype == np.uint8
        assert obs.depth_m.dtype == np.float32 and 0.1 < float(np.median(obs.depth_m)) < 2.0
        assert obs.K.shape == (3, 3) and obs.K[2, 2] == 1.0
        R = obs.T_base_camera[:3, :3]
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-6) and np.linalg.det(R) == pytest.approx(1.0)
        # The camera looks down at the table in front of the robot.
        assert obs.T_base_camera[2, 2] < -0.8 and obs.T_base_camera[0, 3] > 0.2

        goal = home + np.array([0.2, 0.1, 0.0, -0.1, 0.0, -0.1, 0.3])
        traj = robot.arm.move_joints(goal)
        assert traj.duration_s > 0.1
        assert np.allclose(robot.arm.joint_positions(), goal, atol=0.01)
        T = robot.arm.tcp_pose()
        assert np.allclose(T[:3, 3], robot.arm.kinematics.fk(goal)[:3, 3], atol=0.01)
        robot.home()

        g = robot.gripper
        st = g.open()
        assert st.state == "reached" and g.width() == pytest.approx(prof.gripper.stroke_m, abs=2e-3)
        st = g.move(0.03)
        assert st.state == "reached" and st.width_m == pytest.approx(0.03, abs=2e-3)
        st = g.close(force_n=20.0)
        assert st.width_m < 2e-3 and st.state == "reached"
        assert g.status().faults == ()
        q = robot.arm.joint_positions()
        robot.wait(0.05)  # holding still: the arm stays where it is
        assert np.allclose(robot.arm.joint_positions(), q, atol=1e-3)
    assert not robot.arm.is_connected and not robot.camera.is_connected
    with pytest.raises(BackendError):
        robot.camera.observe()


class _MybotSdk:
    """A stand-in for the vendor SDK of docs/robot.md's worked example: perfect tracking, an instant gripper and
    a flat table 0.8 m in front of the camera."""

    def __init__(self, host):
        self.q, self.dq, self.t = None, None, 0.0
        self.width, self.target = 0.085, 0.085

    def connect(self):
        self.q = np.array(load_profile("iiwa_2f85_sim_fixed_camera").arm.home_rad)
        self.dq = np.zeros(7)

    def close(self):
        pass

    def joints(self):
        return self.q, self.dq

    def time(self):
        return self.t

    def servo_j(self, q, dq):
        self.q, self.dq, self.t = np.array(q), np.array(dq), self.t + 1 / 240

    def grip(self, width_m, speed_m_s, force_n):
        self.width = self.target = width_m

    def grip_state(self):
        return self.width, 0.0, False, self.target

    def frame(self):
        return np.zeros((48, 64, 3), np.uint8), np.full((48, 64), 0.8, np.float32)


def test_the_documented_example_backend_passes_the_contract(monkeypatch):
    import re
    import sys
    import types
    from pathlib import Path

    from lgdkit.backends import _FACTORIES

    doc = (Path(__file__).resolve().parent.parent / "docs" / "robot.md").read_text()
    section = doc[doc.index("## 1a. Adding a backend"):]
    code = re.search(r"```python\n(.*?)```", section, re.S).group(1)
    monkeypatch.setitem(sys.modules, "mybot", types.SimpleNamespace(Client=_MybotSdk))
    monkeypatch.setitem(_FACTORIES, "mybot", None)  # removed again after the test
    exec(compile(code, "docs/robot.md", "exec"), {"__name__": "docs_robot_example"})
    check_contract(create_robot("mybot", profile="iiwa_2f85_sim_fixed_camera"))


def test_registry_and_profiles(tmp_path):
    assert {"fake", "replay", "sim"} <= set(available_robots())
    with pytest.raises(InputError, match="Unknown robot backend 'ur5'"):
        create_robot("ur5")
    with pytest.raises(InputError, match="not found"):
        load_profile("no_such_robot")
    bad = tmp_path / "bad.toml"
    bad.write_text('[arm]\njoint_names = ["a"]\nhome_rad = [0.0]\nspeed = 3\n')
    with pytest.raises(InputError, match="Unknown key"):
        load_profile(bad)
    inverted = tmp_path / "inverted.toml"
    inverted.write_text('[arm]\njoint_names = ["a"]\nhome_rad = [0.0]\nposition_min_rad = [1.0]\n'
                        'position_max_rad = [-1.0]\nvelocity_max_rad_s = [1.0]\nacceleration_max_rad_s2 = [1.0]\n'
                        'jerk_max_rad_s3 = [1.0]\n')
    with pytest.raises(BackendError, match="inverted"):
        load_profile(inverted)


def test_sim_can_gripper_drives_the_fingers():
    robot = create_robot("sim", gripper="can")
    with robot:
        _sim_scene(robot)
        st = robot.gripper.move(0.04, speed_m_s=0.2)
        assert st.state == "reached" and st.width_m == pytest.approx(0.04, abs=2e-3)
        # The simulated fingers really moved (read from pybullet, not from the CAN status).
        assert robot.world.finger_state()[0] == pytest.approx(0.04, abs=2e-3)
        assert robot.gripper.device.commands_received >= 1
