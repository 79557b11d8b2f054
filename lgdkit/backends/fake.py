"""The ``fake`` backend: an in-memory twin of a robot for tests (no physics, no sleeping).

- ``FakeArm`` tracks every set-point perfectly and records what it was sent (``commands``).
- ``FakeGripper`` runs ``KinematicGripperModel``: fingers move at the commanded speed and stop on an object
  of width ``object_width_m`` (if set) when closing past it. The simulated CAN gripper device uses the same
  model as its plant.
- ``FakeCamera`` renders a synthetic top-down view: a grey table plane 0.7 m below the camera with one red box
  on it, exact depth and intrinsics.
"""

from __future__ import annotations

import threading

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


class KinematicGripperModel:
    """A gripper plant: ``apply(target, speed, force)`` then ``advance(dt)``; thread-safe.

    Closing stops at ``object_width_m`` (an object between the pads) when the target is narrower; the
    force read back is then the commanded force.
    """

    def __init__(self, stroke_m: float = 0.085, width_m: float | None = None):
        self.stroke_m = stroke_m
        self.width_m = stroke_m if width_m is None else width_m
        self.target_m = self.width_m
        self.speed_m_s = 0.1
        self.command_force_n = 0.0
        self.object_width_m: float | None = None
        self._lock = threading.Lock()

    def apply(self, target_m: float, speed_m_s: float, force_n: float) -> None:
        with self._lock:
            self.target_m = float(np.clip(target_m, 0.0, self.stroke_m))
            self.speed_m_s = float(speed_m_s)
            self.command_force_n = float(force_n)

    def _stop_m(self) -> float:
        obj = self.object_width_m
        if obj is not None and self.target_m < obj <= self.width_m + 1e-9:
            return obj
        return self.target_m

    def advance(self, dt_s: float) -> None:
        with self._lock:
            step = self.speed_m_s * dt_s
            self.width_m += float(np.clip(self._stop_m() - self.width_m, -step, step))

    def read(self) -> tuple[float, float, bool]:
        """(width_m, force_n, settled): settled = no longer moving towards its target."""
        with self._lock:
            stop = self._stop_m()
            settled = abs(self.width_m - stop) < 1e-9
            on_object = settled and stop != self.target_m
            return self.width_m, (self.command_force_n if on_object else 0.0), settled


def status_from_model(width_m: float, target_m: float, force_n: float, settled: bool) -> str:
    if not settled:
        return "moving"
    return "reached" if abs(width_m - target_m) < 1e-3 else "holding"


class FakeGripper(GripperBackend):
    def __init__(self, profile: RobotProfile, model: KinematicGripperModel | None = None, dt_s: float = 0.01):
        super().__init__(profile)
        self.model = model or KinematicGripperModel(profile.gripper.stroke_m)
        self.dt_s = dt_s

    def _move(self, width_m, speed_m_s, force_n) -> GripperStatus:
        self.model.apply(width_m, speed_m_s, force_n)
        for _ in range(int(self.cfg.settle_timeout_s / self.dt_s)):
            self.model.advance(self.dt_s)
            if self.model.read()[2]:
                return self._status()
        raise GripperTimeoutError(f"The gripper did not settle within {self.cfg.settle_timeout_s:.1f} s.")

    def _status(self) -> GripperStatus:
        w, f, settled = self.model.read()
        return GripperStatus(status_from_model(w, self.model.target_m, f, settled), w, f)


class FakeCamera(CameraBackend):
    """A synthetic 640x480 view straight down from 0.7 m above the base-frame point (0.6, 0, 0)."""

    def __init__(self, profile: RobotProfile, width_px: int = 320, height_px: int = 240):
        self.profile = profile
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
        # A 6 x 4 x 5 cm box at the image centre (its top 0.65 m from the camera).
        hw = int(round(0.03 / 0.65 * self.K[0, 0]))
        hh = int(round(0.02 / 0.65 * self.K[1, 1]))
        cy, cx = h // 2, w // 2
        depth[cy - hh:cy + hh, cx - hw:cx + hw] = 0.65
        rgb[cy - hh:cy + hh, cx - hw:cx + hw] = (200, 30, 30)
        self.frames += 1
        return Observation(rgb, depth, self.K.copy(), self.T_base_camera.copy(), float(self.frames))


@register_robot("fake")
def make_fake_robot(profile: RobotProfile, gripper: str | None = None, **kwargs) -> Robot:
    arm = FakeArm(profile)
    if gripper in (None, "fake", "sim"):
        grip = FakeGripper(profile)
    elif gripper == "can":
        from lgdkit.backends.can_gripper import CanGripper

        grip = CanGripper(profile, **kwargs)
    else:
        raise InputError(f"Unknown gripper '{gripper}' (fake, can).")
    return Robot(profile, arm, grip, FakeCamera(profile))
