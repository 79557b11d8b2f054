"""The ``fake`` backend: an in-memory twin of a robot for tests (no physics, no sleeping).

- ``FakeArm`` tracks every set-point perfectly and records what it was sent (``commands``).
- ``FakeGripper`` runs ``gripper_model.KinematicGripperModel``: fingers move at the commanded speed and stop
  on an object of width ``object_width_m`` when closing past it. In the fake robot that width comes from
  ``FakeBox``: closing with the tool centre inside the box, the fingers stop on its side.
- ``FakeCamera`` renders a synthetic 320x240 top-down view: a grey table plane (base z = 0) 0.7 m below the
  camera with the red ``FakeBox`` on it, exact depth and intrinsics.
- ``FakeRobot.wait`` advances the twin's clock without sleeping.

The fake robot has no ground truth of a trial's success (``Robot.ground_truth`` False), like a real one.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from lgdkit.backends import register_robot
from lgdkit.backends.base import (
    ArmBackend,
    CameraBackend,
    GripperBackend,
    GripperStatus,
    JointState,
    Observation,
    Robot,
)
from lgdkit.backends.config import RobotProfile
from lgdkit.backends.gripper_model import KinematicGripperModel, status_from_model
from lgdkit.errors import GripperTimeoutError, InputError


class FakeArm(ArmBackend):
    def __init__(self, profile: RobotProfile):
        super().__init__(profile)
        self._q = np.array(profile.arm.home_rad, dtype=np.float64)
        self._dq = np.zeros_like(self._q)
        self.time_s = 0.0
        self.commands: list[np.ndarray] = []

    def _read_state(self) -> JointState:
        return JointState(self._q.copy(), self._dq.copy(), self.time_s)

    def _command(self, q, dq) -> None:
        self._q = np.array(q, dtype=np.float64)
        self._dq = np.array(dq, dtype=np.float64)
        self.commands.append(self._q.copy())

    def _tick(self) -> None:
        self.time_s += self.dt_s


@dataclass(frozen=True)
class FakeBox:
    """The fake scene's one object: an axis-aligned box on the table (base frame, metres)."""

    centre_xy_m: tuple = (0.6, 0.0)
    size_m: tuple = (0.04, 0.06, 0.05)

    def width_between_jaws(self, T_base_tcp: np.ndarray) -> float | None:
        """The box's extent along the closing axis if the tool centre is inside it, else None."""
        p = np.asarray(T_base_tcp)[:3, 3]
        half = np.array(self.size_m) / 2
        inside = np.all(np.abs(p[:2] - self.centre_xy_m) <= half[:2]) and 0.0 <= p[2] <= self.size_m[2]
        if not inside:
            return None
        axis = np.asarray(T_base_tcp)[:3, 0]
        return float(abs(axis[0]) * self.size_m[0] + abs(axis[1]) * self.size_m[1])


class FakeGripper(GripperBackend):
    """``between_jaws()``: the width of what is between the pads when a move starts (None: nothing)."""

    def __init__(self, profile: RobotProfile, model: KinematicGripperModel | None = None, dt_s: float = 0.01,
                 between_jaws=None):
        super().__init__(profile)
        self.model = model or KinematicGripperModel(profile.gripper.stroke_m)
        self.dt_s = dt_s
        self.between_jaws = between_jaws

    def _move(self, width_m, speed_m_s, force_n) -> GripperStatus:
        if self.between_jaws is not None:
            self.model.object_width_m = self.between_jaws()
        self.model.apply(width_m, speed_m_s, force_n)
        for _ in range(int(self.cfg.settle_timeout_s / self.dt_s)):
            self.model.advance(self.dt_s)
            if self.model.read()[2]:
                return self._status()
        raise GripperTimeoutError(f"The gripper did not settle within {self.cfg.settle_timeout_s:.1f} s.")

    def _status(self) -> GripperStatus:
        w, f, settled = self.model.read()
        return GripperStatus(status_from_model(w, self.model.target_m, settled), w, f)


class FakeCamera(CameraBackend):
    """A synthetic view (320x240 by default) straight down from 0.7 m above the base-frame point (0.6, 0, 0)."""

    def __init__(self, profile: RobotProfile, width_px: int = 320, height_px: int = 240, box: FakeBox = FakeBox()):
        self.profile = profile
        self.box = box
        self.width_px, self.height_px = width_px, height_px
        f = 0.9 * width_px
        self.K = np.array([[f, 0, width_px / 2], [0, f, height_px / 2], [0, 0, 1.0]])
        # Camera z (forward) = base -z; camera x = base -y; camera y = base -x.
        self.T_base_camera = np.array([[0, -1, 0, 0.6], [-1, 0, 0, 0.0], [0, 0, -1, 0.7], [0, 0, 0, 1.0]])
        self.frames = 0

    def _observe(self) -> Observation:
        h, w = self.height_px, self.width_px
        depth = np.full((h, w), 0.7, np.float32)
        rgb = np.full((h, w, 3), 128, np.uint8)
        # The box at the image centre: its top 0.65 m from the camera, base y along the image's x.
        top_m = 0.7 - self.box.size_m[2]
        hw = int(round(self.box.size_m[1] / 2 / top_m * self.K[0, 0]))
        hh = int(round(self.box.size_m[0] / 2 / top_m * self.K[1, 1]))
        cy, cx = h // 2, w // 2
        depth[cy - hh:cy + hh, cx - hw:cx + hw] = top_m
        rgb[cy - hh:cy + hh, cx - hw:cx + hw] = (200, 30, 30)
        self.frames += 1
        return Observation(rgb, depth, self.K.copy(), self.T_base_camera.copy(), float(self.frames))


class FakeRobot(Robot):
    def wait(self, seconds: float) -> None:
        self.arm.time_s += seconds


@register_robot("fake")
def make_fake_robot(profile: RobotProfile, gripper: str | None = None, gui: bool = False, camera=None,
                    box: FakeBox | None = FakeBox(), **kwargs) -> Robot:
    """The fake arm and gripper with ``camera`` (default: ``FakeCamera`` of ``box``); the gripper closes on
    ``box`` (None: on nothing); ``gui`` is ignored (nothing to show)."""
    arm = FakeArm(profile)
    if gripper in (None, "fake", "sim"):
        jaws = (lambda: box.width_between_jaws(arm.tcp_pose())) if box is not None else None
        grip = FakeGripper(profile, between_jaws=jaws)
    elif gripper == "can":
        from lgdkit.backends.can_gripper import CanGripper

        grip = CanGripper(profile, **kwargs)
    else:
        raise InputError(f"Unknown gripper '{gripper}' (fake, can).")
    return FakeRobot(profile, arm, grip, camera if camera is not None else FakeCamera(profile, box=box or FakeBox()))
