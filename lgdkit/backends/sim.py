"""The ``sim`` backend: pybullet (DIRECT, or GUI with ``gui=True``), the KUKA iiwa with a 2F-85-like gripper.

One ``SimWorld`` holds the private pybullet client (never the global one) with the robot (``robots/*.urdf``,
base at the profile's ``T_world_base``), the scene of the data generator (``lgdkit.scene``: table, objects)
and its camera model. ``SimArm``, ``SimGripper`` / ``SimCanGripper`` and ``SimCamera`` share it; the physics
advances only when one of them steps it (each arm control tick is one physics step, the gripper steps while
it moves, waiting code calls ``world.step``), so a trial is deterministic for a seed with the ``sim`` gripper.

``gripper="can"`` puts lgdkit's CAN protocol between the loop and the fingers: a ``SimulatedCanGripper``
answers on a private ``virtual`` channel and drives the simulated fingers; the driver (``CanGripper``) steps
the physics while it waits for the device. Ground truth for the oracle detector and for judging a trial is
in ``Observation.extras`` (``seg``) and ``SimRobot`` (scene, object poses, table, simulated time).
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import time
import uuid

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
from lgdkit.backends.can_gripper import CanGripper, SimulatedCanGripper
from lgdkit.backends.config import RobotProfile
from lgdkit.bullet import quiet_fds
from lgdkit.errors import BackendError, GripperTimeoutError, InputError
from lgdkit.motion import resolve_urdf
from lgdkit.se3 import R_to_quat_xyzw, pose_matrix

log = logging.getLogger(__name__)

ARM_FORCE_LIMIT_NM = 300.0  # the URDF's effort limit; pybullet's motors saturate there
ARM_POSITION_GAIN = 0.3
FINGER_SETTLE_BAND_M = 1e-3
FINGER_SETTLE_STEPS = 24


class _Settle:
    """Fingers have settled when their width stayed within a 1 mm band for 0.1 s (24 steps): contact
    chatter on a held object makes instantaneous velocities useless as a criterion."""

    def __init__(self):
        self.widths: list[float] = []

    def reset(self) -> None:
        self.widths.clear()

    def update(self, width_m: float) -> bool:
        self.widths.append(width_m)
        if len(self.widths) > FINGER_SETTLE_STEPS:
            del self.widths[0]
        return len(self.widths) == FINGER_SETTLE_STEPS and max(self.widths) - min(self.widths) < FINGER_SETTLE_BAND_M


class SimWorld:
    """The shared pybullet world (reference-counted ``connect`` / ``disconnect``)."""

    def __init__(self, profile: RobotProfile, gui: bool = False):
        self.profile = profile
        self.gui = gui
        self.client = None
        self.robot = None
        self.built = None
        self.camera = None
        self.time_s = 0.0
        self.step_callbacks: list = []
        self._users = 0
        self._lock = threading.RLock()
        self.T_world_base = profile.T_world_base()
        self.T_base_world = np.linalg.inv(self.T_world_base)

    # -- life cycle ---------------------------------------------------------------------------------------
    def connect(self) -> None:
        if self.client is None:
            from lgdkit.bullet import new_client

            if self.gui and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
                raise BackendError("--gui needs a display (DISPLAY is not set); run without --gui.")

            with quiet_fds(stderr=False):
                self.client = new_client(gui=self.gui)
                self.reset()
        self._users += 1

    def disconnect(self) -> None:
        self._users = max(self._users - 1, 0)
        if self._users == 0 and self.client is not None:
            self.client.disconnect()
            self.client = None

    def reset(self, home_rad=None) -> None:
        """Empty world with the robot at ``home_rad`` (the profile's home by default), gripper open."""
        c = self.client
        c.resetSimulation()
        c.setTimeStep(self.profile.sim.time_step_s)
        c.setPhysicsEngineParameter(numSolverIterations=self.profile.sim.solver_iterations)
        c.setGravity(0, 0, -9.81)
        self.built, self.camera = None, None
        self.time_s = 0.0
        self._load_robot()
        self.set_arm_state(self.profile.arm.home_rad if home_rad is None else home_rad)
        self.set_finger_width(self.profile.gripper.stroke_m)

    def _load_robot(self) -> None:
        import pybullet as p

        c = self.client
        urdf = resolve_urdf(self.profile.urdf_path)
        try:
            pos = self.T_world_base[:3, 3].tolist()
            orn = R_to_quat_xyzw(self.T_world_base[:3, :3]).tolist()
            self.robot = c.loadURDF(urdf, pos, orn, useFixedBase=True, flags=p.URDF_USE_INERTIA_FROM_FILE)
        finally:
            if urdf != self.profile.urdf_path:
                os.unlink(urdf)
        idx = {}
        for j in range(c.getNumJoints(self.robot)):
            info = c.getJointInfo(self.robot, j)
            idx[info[1].decode()] = j
        self.arm_joints = [idx[n] for n in self.profile.arm.joint_names]
        self.finger_joints = [idx[n] for n in self.profile.gripper.finger_joint_names]
        # Pads: high friction and friction anchors (also in the URDF; set here so it holds for any URDF).
        for j in self.finger_joints:
            c.changeDynamics(self.robot, j, lateralFriction=1.5, spinningFriction=0.005, frictionAnchor=1)
        # The fingers move symmetrically (like the 2F-85's linkage): a gear constraint keeps q_left = q_right,
        # so an object is centred between the pads instead of drifting sideways with both fingers.
        gear = c.createConstraint(self.robot, self.finger_joints[0], self.robot, self.finger_joints[1],
                                  jointType=p.JOINT_GEAR, jointAxis=[1, 0, 0], parentFramePosition=[0, 0, 0],
                                  childFramePosition=[0, 0, 0])
        c.changeConstraint(gear, gearRatio=-1, erp=0.2, maxForce=200)
        # Disable the default velocity motors so POSITION_CONTROL alone drives the joints.
        for j in self.arm_joints + self.finger_joints:
            c.setJointMotorControl2(self.robot, j, p.VELOCITY_CONTROL, force=0.0)

    # -- state --------------------------------------------------------------------------------------------
    def set_arm_state(self, q) -> None:
        """Teleport the arm (scene resets only) and hold it there."""
        for j, v in zip(self.arm_joints, q, strict=True):
            self.client.resetJointState(self.robot, j, float(v))
        self.command_arm(np.asarray(q, float), np.zeros(len(q)))

    def command_arm(self, q, dq) -> None:
        import pybullet as p

        n = len(self.arm_joints)
        self.client.setJointMotorControlArray(
            self.robot, self.arm_joints, p.POSITION_CONTROL, targetPositions=[float(v) for v in q],
            targetVelocities=[float(v) for v in dq], forces=[ARM_FORCE_LIMIT_NM] * n,
            positionGains=[ARM_POSITION_GAIN] * n, velocityGains=[1.0] * n)

    def arm_state(self) -> tuple[np.ndarray, np.ndarray]:
        st = self.client.getJointStates(self.robot, self.arm_joints)
        return np.array([s[0] for s in st]), np.array([s[1] for s in st])

    def set_finger_width(self, width_m: float) -> None:
        for j in self.finger_joints:
            self.client.resetJointState(self.robot, j, width_m / 2.0)
        self.command_fingers(width_m, self.profile.gripper.speed_m_s, self.profile.gripper.default_force_n)

    def command_fingers(self, width_m: float, speed_m_s: float, force_n: float) -> None:
        import pybullet as p

        for j in self.finger_joints:
            self.client.setJointMotorControl2(self.robot, j, p.POSITION_CONTROL, targetPosition=width_m / 2.0,
                                              force=float(force_n), maxVelocity=speed_m_s / 2.0, positionGain=0.5)

    def finger_state(self) -> tuple[float, float, float]:
        """(width_m, opening rate |d width / dt| m/s, applied motor force N)."""
        st = self.client.getJointStates(self.robot, self.finger_joints)
        width = float(sum(s[0] for s in st))
        speed = abs(float(sum(s[1] for s in st)))
        force = float(np.mean([abs(s[3]) for s in st]))
        return width, speed, force

    def step(self, n: int = 1) -> None:
        with self._lock:
            for _ in range(n):
                self.client.stepSimulation()
                self.time_s += self.profile.sim.time_step_s
                for cb in self.step_callbacks:
                    cb(self)

    # -- scene (lgdkit.scene) ----------------------------------------------------------------------------
    def load_scene(self, spec, camera) -> None:
        """Reset the world, build ``spec`` (a ``lgdkit.scene`` SceneSpec) with the robot at home, let it settle."""
        from lgdkit.scene.builder import build_scene, settle

        with quiet_fds(stderr=False):
            self.reset()
            self.built = build_scene(self.client, spec)
        self.camera = camera
        settle(self.client, self.built)
        self.time_s = 0.0

    def object_position(self, object_id: int) -> np.ndarray:
        """World position of a scene object's frame (its bounding-box centre)."""
        return np.asarray(self.built.object_pose(self.client, object_id)[:3])

    def object_ids(self) -> list[int]:
        return sorted(self.built.body_of) if self.built is not None else []

    def fingers_touch(self, object_id: int) -> int:
        """How many of the two fingers are in contact with the object."""
        body = self.built.body_of[object_id]
        return sum(bool(self.client.getContactPoints(self.robot, body, j)) for j in self.finger_joints)


class SimArm(ArmBackend):
    def __init__(self, profile: RobotProfile, world: SimWorld):
        super().__init__(profile)
        self.world = world

    def _connect(self) -> None:
        self.world.connect()

    def _disconnect(self) -> None:
        super()._disconnect()
        self.world.disconnect()

    def _read_state(self) -> JointState:
        q, dq = self.world.arm_state()
        return JointState(q, dq, self.world.time_s)

    def _command(self, q, dq) -> None:
        self.world.command_arm(q, dq)

    def _tick(self) -> None:
        self.world.step(1)

    def execute(self, traj, on_sample=None) -> None:
        super().execute(traj, on_sample)
        self.world.step(24)  # 0.1 s for the position controller to converge on the final set-point


class SimFingerPlant:
    """The simulated fingers as a plant for ``SimulatedCanGripper``: the device thread calls ``apply`` and
    ``read``; the main thread, stepping the physics, applies pending commands and publishes readings."""

    def __init__(self, world: SimWorld):
        self.world = world
        self._lock = threading.Lock()
        self._pending = None
        self._reading = (world.profile.gripper.stroke_m, 0.0, True)
        self._settle = _Settle()
        world.step_callbacks.append(self._on_step)

    def apply(self, target_m: float, speed_m_s: float, force_n: float) -> None:
        with self._lock:
            self._pending = (target_m, speed_m_s, force_n)
            self._reading = (self._reading[0], self._reading[1], False)

    def advance(self, dt_s: float) -> None:
        pass  # the physics advances in the main thread

    def read(self) -> tuple[float, float, bool]:
        with self._lock:
            return self._reading

    def _on_step(self, world: SimWorld) -> None:
        with self._lock:
            pending, self._pending = self._pending, None
        if pending is not None:
            world.command_fingers(*pending)
            self._settle.reset()
        width, _, force = world.finger_state()
        settled = self._settle.update(width)
        with self._lock:
            self._reading = (width, force, settled and self._pending is None)

    def detach(self) -> None:
        if self._on_step in self.world.step_callbacks:
            self.world.step_callbacks.remove(self._on_step)


class SimGripper(GripperBackend):
    """Drives the simulated fingers directly; a move steps the physics until the fingers settle."""

    def __init__(self, profile: RobotProfile, world: SimWorld):
        super().__init__(profile)
        self.world = world
        self._target_m = profile.gripper.stroke_m

    def _connect(self) -> None:
        self.world.connect()

    def _disconnect(self) -> None:
        self.world.disconnect()

    def _move(self, width_m, speed_m_s, force_n) -> GripperStatus:
        self._target_m = width_m
        self.world.command_fingers(width_m, speed_m_s, force_n)
        settle = _Settle()
        for _ in range(int(self.cfg.settle_timeout_s / self.profile.sim.time_step_s)):
            self.world.step(1)
            if settle.update(self.world.finger_state()[0]):
                return self._status(moving=False)
        raise GripperTimeoutError(f"The gripper did not settle within {self.cfg.settle_timeout_s:.1f} s.")

    def _status(self, moving: bool | None = None) -> GripperStatus:
        width, speed, force = self.world.finger_state()
        if moving is None:
            moving = speed >= 0.01  # chatter on a held object stays well below 1 cm/s on average
        if moving:
            state = "moving"
        else:
            state = "reached" if abs(width - self._target_m) < 1e-3 else "holding"
        return GripperStatus(state, width, force)


class SimCanGripper(CanGripper):
    """The CAN driver talking to a simulated CAN gripper device that drives the simulated fingers."""

    def __init__(self, profile: RobotProfile, world: SimWorld):
        self.world = world
        channel = f"lgdkit-sim-{uuid.uuid4().hex[:8]}"
        super().__init__(profile, idle=self._idle, channel=channel)
        self.device = None
        self._plant = None

    def _idle(self) -> None:
        if self.world.client is not None:
            self.world.step(2)
        time.sleep(0.0005)  # let the device thread run

    def _connect(self) -> None:
        self.world.connect()
        self._plant = SimFingerPlant(self.world)
        self.device = SimulatedCanGripper(self.channel, node_id=self.node_id, plant=self._plant,
                                          stroke_m=self.cfg.stroke_m).start()
        try:
            super()._connect()
        except BaseException:
            self._teardown()
            raise

    def _teardown(self) -> None:
        if self.device is not None:
            self.device.stop()
            self.device = None
        if self._plant is not None:
            self._plant.detach()
            self._plant = None

    def _disconnect(self) -> None:
        try:
            super()._disconnect()
        finally:
            self._teardown()
            self.world.disconnect()

    def rebind(self) -> None:
        """After ``world.reset()`` (a new scene) the plant's step callback must be registered again."""
        if self._plant is not None and self._plant._on_step not in self.world.step_callbacks:
            self.world.step_callbacks.append(self._plant._on_step)


class SimCamera(CameraBackend):
    """The data generator's camera model (``lgdkit.scene.camera``) placed by the current scene."""

    def __init__(self, profile: RobotProfile, world: SimWorld):
        self.profile = profile
        self.world = world

    def _connect(self) -> None:
        self.world.connect()

    def _disconnect(self) -> None:
        self.world.disconnect()

    def _observe(self) -> Observation:
        from lgdkit.scene.camera import apply_looks, render

        w = self.world
        if w.camera is None:
            raise InputError("The simulation has no camera yet: load a scene first (SimWorld.load_scene).")
        rgb, depth, seg = render(w.client, w.camera, w.built)
        if w.built is not None:
            rgb, depth = apply_looks(rgb, depth, w.built.spec.looks)
        T_base_camera = w.T_base_world @ np.asarray(w.camera.T_world_camera, float)
        return Observation(rgb, depth.astype(np.float32), np.asarray(w.camera.K, float), T_base_camera, w.time_s,
                           extras={"seg": seg, "T_base_camera_source": "sim ground truth"})


def world_pose(position, quaternion_xyzw) -> np.ndarray:
    return pose_matrix(position, quaternion_xyzw)


class SimRobot(Robot):
    """The simulated robot: the bases, plus what only a simulator has (``ground_truth`` is True).

    A scene to set (``load_scene``), the true object positions (``object_ids``, ``object_position``), the
    table top (``table_z_base_m``) and simulated time (``wait`` steps the physics, ``time_s``). ``world`` is
    the ``SimWorld`` itself, for what renders or steps it directly (the trial recorder, calibration).
    """

    ground_truth = True

    def __init__(self, profile: RobotProfile, arm, gripper, camera, world: SimWorld):
        super().__init__(profile, arm, gripper, camera)
        self.world = world

    def wait(self, seconds: float) -> None:
        self.world.step(int(round(seconds / self.profile.sim.time_step_s)))

    @property
    def time_s(self) -> float:
        return self.world.time_s

    def load_scene(self, spec, camera) -> None:
        """Reset the world to ``spec`` (a ``lgdkit.scene`` SceneSpec) seen by ``camera``, the robot at home."""
        self.world.load_scene(spec, camera)

    def object_ids(self) -> list[int]:
        return self.world.object_ids()

    def object_position(self, object_id: int) -> np.ndarray:
        """World position of a scene object (its bounding-box centre)."""
        return self.world.object_position(object_id)

    def table_z_base_m(self) -> float:
        """The current scene's table top, in the robot's base frame."""
        top = self.world.built.spec.table.top_z
        return float((self.world.T_base_world @ np.array([0.0, 0.0, top, 1.0]))[2])


@register_robot("sim")
def make_sim_robot(profile: RobotProfile, gripper: str | None = None, gui: bool = False, **kwargs) -> Robot:
    world = SimWorld(profile, gui=gui)
    if gripper in (None, "sim"):
        grip = SimGripper(profile, world)
    elif gripper == "can":
        grip = SimCanGripper(profile, world)
    else:
        raise InputError(f"Unknown gripper '{gripper}' for the sim backend (sim, can).")
    return SimRobot(profile, SimArm(profile, world), grip, SimCamera(profile, world), world)
