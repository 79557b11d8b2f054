"""Abstract arm, gripper and camera backends; the safety layer every backend goes through.

A backend family implements the few ``_private`` hooks; the public methods here check every request against
the robot profile first and refuse what is outside it with ``SafetyError`` (one sentence):

- arm: joint position and velocity limits on every sample of a trajectory, the workspace box on the tool
  centre point at every sample and between samples (``check_workspace``), a finite trajectory starting where
  the arm is;
- gripper: width within the stroke, grip force at most ``max_force_n``, positive speed.

``ArmBackend.execute`` streams a trajectory at the control rate. Ctrl-C (``KeyboardInterrupt``) during a
motion brings the arm to rest along a jerk-limited stopping trajectory (``lgdkit.motion.plan_stop``), leaves
the gripper as it is (an object being held stays held) and re-raises, so the caller unwinds normally.
"""

from __future__ import annotations

import logging
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from lgdkit.backends.config import RobotProfile
from lgdkit.errors import BackendError, SafetyError, UnreachableError
from lgdkit.motion import JointTrajectory, plan_path, plan_stop

log = logging.getLogger(__name__)


@dataclass
class Observation:
    """One camera frame. ``rgb`` uint8 [H, W, 3]; ``depth_m`` float32 [H, W] metres (0 = no reading);
    ``K`` float64 [3, 3] intrinsics; ``T_base_camera`` float64 [4, 4] (OpenCV camera frame into the robot's
    base frame); ``timestamp_s`` wall clock (or simulated) time; ``extras``: backend-specific data (the sim
    adds ground truth: ``seg`` and the source of ``T_base_camera``)."""

    rgb: np.ndarray
    depth_m: np.ndarray
    K: np.ndarray
    T_base_camera: np.ndarray
    timestamp_s: float
    extras: dict = field(default_factory=dict)


@dataclass
class JointState:
    positions_rad: np.ndarray
    velocities_rad_s: np.ndarray
    timestamp_s: float


@dataclass
class GripperStatus:
    """``state``: idle, moving, reached (at the commanded width), holding (stopped on an object) or fault."""

    state: str
    width_m: float
    force_n: float = 0.0
    faults: tuple[str, ...] = ()

    @property
    def holding(self) -> bool:
        return self.state == "holding"


class _ConnectedWhileIn:
    """``with x:`` calls ``x.connect()`` on entry and ``x.disconnect()`` on exit (exceptions propagate)."""

    def __enter__(self):
        self.connect()
        return self

    def __exit__(self, *exc):
        self.disconnect()
        return False


class _Connectable(_ConnectedWhileIn):
    _connected = False

    def connect(self) -> None:
        if not self._connected:
            self._connect()
            self._connected = True

    def disconnect(self) -> None:
        if self._connected:
            try:
                self._disconnect()
            finally:
                self._connected = False

    @property
    def is_connected(self) -> bool:
        return self._connected

    def _require(self) -> None:
        if not self._connected:
            raise BackendError(f"{type(self).__name__} is not connected; call connect() or use 'with'.")

    def _connect(self) -> None:  # pragma: no cover - trivial default
        pass

    def _disconnect(self) -> None:  # pragma: no cover - trivial default
        pass


class ArmBackend(_Connectable, ABC):
    """A joint-position-controlled arm. Subclasses implement ``_read_state``, ``_command`` and ``_tick``."""

    def __init__(self, profile: RobotProfile):
        self.profile = profile
        self.limits = profile.joint_limits()
        self.dt_s = 1.0 / profile.arm.control_rate_hz
        self._kin = None
        self._last_command = None  # (q, dq, ddq) of the last streamed sample

    # -- hooks -------------------------------------------------------------------------------------------
    @abstractmethod
    def _read_state(self) -> JointState: ...

    @abstractmethod
    def _command(self, q: np.ndarray, dq: np.ndarray) -> None:
        """Send one position (+ feed-forward velocity) set-point."""

    @abstractmethod
    def _tick(self) -> None:
        """Wait one control period (real time on hardware, one physics step in the sim)."""

    # -- public API ---------------------------------------------------------------------------------------
    @property
    def kinematics(self):
        if self._kin is None:
            self._kin = self.profile.kinematics()
        return self._kin

    def _disconnect(self) -> None:
        if self._kin is not None:
            self._kin.close()
            self._kin = None

    def joint_state(self) -> JointState:
        self._require()
        return self._read_state()

    def joint_positions(self) -> np.ndarray:
        return self.joint_state().positions_rad

    def tcp_pose(self) -> np.ndarray:
        """``T_base_tcp`` at the current joint positions."""
        return self.kinematics.fk(self.joint_positions())

    def check_pose(self, T_base_tcp: np.ndarray) -> None:
        """Refuse a tool pose outside the workspace box."""
        p = np.asarray(T_base_tcp)[:3, 3]
        lo, hi = np.array(self.profile.workspace.min_xyz_m), np.array(self.profile.workspace.max_xyz_m)
        if not np.all(np.isfinite(p)) or np.any(p < lo - 1e-6) or np.any(p > hi + 1e-6):
            raise SafetyError(f"Refused: the tool position ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m is outside "
                              f"the workspace box {lo.tolist()}..{hi.tolist()} m.")

    def check_trajectory(self, traj: JointTrajectory) -> None:
        """Refuse a trajectory that leaves the joint, speed or workspace limits (``SafetyError``)."""
        q, dq = traj.positions_rad, traj.velocities_rad_s
        if q.ndim != 2 or q.shape[1] != self.limits.dof or dq.shape != q.shape:
            raise SafetyError(f"Refused: a trajectory for this arm has {self.limits.dof} joints per sample.")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(dq))):
            raise SafetyError("Refused: the trajectory contains NaN or infinite values.")
        lo, hi = self.limits.position_min_rad, self.limits.position_max_rad
        bad = np.argwhere((q < lo - 1e-6) | (q > hi + 1e-6))
        if len(bad):
            i, j = bad[0]
            raise SafetyError(f"Refused: joint {j + 1} would reach {q[i, j]:.3f} rad, outside its limits "
                              f"[{lo[j]:.3f}, {hi[j]:.3f}] rad.")
        vmax = self.limits.velocity_max_rad_s
        bad = np.argwhere(np.abs(dq) > vmax * (1 + 1e-6))
        if len(bad):
            i, j = bad[0]
            raise SafetyError(f"Refused: joint {j + 1} would move at {abs(dq[i, j]):.3f} rad/s, above its "
                              f"limit of {vmax[j]:.3f} rad/s.")
        # Implied speed between samples too, so a trajectory cannot jump while claiming zero velocity.
        if len(q) > 1:
            jump = np.abs(np.diff(q, axis=0)) / traj.dt_s
            bad = np.argwhere(jump > vmax * 1.05 + 1e-6)
            if len(bad):
                i, j = bad[0]
                raise SafetyError(f"Refused: joint {j + 1} would jump {abs(q[i + 1, j] - q[i, j]):.3f} rad in "
                                  f"one control period, faster than its limit of {vmax[j]:.3f} rad/s.")
        here = self.joint_positions()
        if np.max(np.abs(q[0] - here)) > self.profile.arm.tracking_tolerance_rad:
            raise SafetyError("Refused: the trajectory does not start at the arm's current joint positions.")
        self.check_workspace(q, traj.dt_s)

    def check_workspace(self, q: np.ndarray, dt_s: float) -> None:
        """Refuse joint samples ``q`` ``[N, dof]`` that take the tool-centre point out of the workspace box, at
        a sample or between two.

        Every sample's TCP is checked. Between samples i and i+1 the arm moves along the straight joint-space
        line, and the TCP strays from the straight segment between their TCP positions by at most
        ``Kinematics.chord_deviation_bound_m`` (a bound of second order in the step: micrometres at the
        control rate). The box is convex, so that segment, widened by the bound, stays inside the box when
        both ends lie that far inside it.
        """
        P = self.kinematics.tcp_positions(q)
        lo, hi = np.array(self.profile.workspace.min_xyz_m), np.array(self.profile.workspace.max_xyz_m)
        box = f"the workspace box {lo.tolist()}..{hi.tolist()} m"
        out = ~np.all(np.isfinite(P), axis=1) | np.any((P < lo - 1e-6) | (P > hi + 1e-6), axis=1)
        if np.any(out):
            i = int(np.argmax(out))
            x, y, z = P[i]
            raise SafetyError(f"Refused: the tool would reach ({x:.3f}, {y:.3f}, {z:.3f}) m at sample {i} of "
                              f"{len(q)} (t = {i * dt_s:.3f} s), outside {box}.")
        if len(q) < 2:
            return
        dev = self.kinematics.chord_deviation_bound_m(np.diff(q, axis=0))[:, None]
        seg_lo, seg_hi = np.minimum(P[:-1], P[1:]) - dev, np.maximum(P[:-1], P[1:]) + dev
        out = np.any((seg_lo < lo - 1e-6) | (seg_hi > hi + 1e-6), axis=1)
        if np.any(out):
            k = int(np.argmax(out))
            raise SafetyError(f"Refused: between samples {k} and {k + 1} of {len(q)} (t = {k * dt_s:.3f} s) the "
                              f"tool can stray {dev[k, 0] * 1000:.2f} mm from the straight line, and leave {box}.")

    def execute(self, traj: JointTrajectory, on_sample=None) -> None:
        """Stream ``traj`` at the control rate after the safety checks.

        ``on_sample(i)`` is called after each streamed sample (recording, tests). Ctrl-C stops the arm along
        a jerk-limited stop and re-raises ``KeyboardInterrupt``.
        """
        self._require()
        if abs(traj.dt_s - self.dt_s) > 1e-9:
            raise SafetyError(f"Refused: trajectory sampled every {traj.dt_s:.4f} s, the arm runs at "
                              f"{self.dt_s:.4f} s.")
        self.check_trajectory(traj)
        i = 0
        try:
            for i in range(len(traj)):
                self._last_command = (traj.positions_rad[i], traj.velocities_rad_s[i], traj.accelerations_rad_s2[i])
                self._command(traj.positions_rad[i], traj.velocities_rad_s[i])
                self._tick()
                if on_sample is not None:
                    on_sample(i)
        except KeyboardInterrupt:
            log.warning("interrupted at sample %d of %d: stopping the arm", i, len(traj))
            self.stop()
            raise
        final = self._read_state().positions_rad
        err = float(np.max(np.abs(final - traj.final_position)))
        if err > self.profile.arm.tracking_tolerance_rad:
            raise BackendError(f"The arm ended {err:.3f} rad from its target (blocked or overloaded?).")

    def stop(self) -> None:
        """Bring the arm to rest from its last commanded state (jerk-limited), then hold position."""
        if self._last_command is None:
            return
        q, dq, ddq = self._last_command
        stop = plan_stop(q, dq, ddq, self.limits, self.dt_s)
        for k in range(len(stop)):
            qk = np.clip(stop.positions_rad[k], self.limits.position_min_rad, self.limits.position_max_rad)
            self._command(qk, stop.velocities_rad_s[k])
            self._tick()
        self._last_command = (stop.positions_rad[-1], np.zeros(self.limits.dof), np.zeros(self.limits.dof))

    def move_joints(self, q_goal, speed_scale: float | None = None) -> JointTrajectory:
        """Plan from the current position to ``q_goal`` and execute; returns the executed trajectory."""
        scale = self.profile.arm.speed_scale if speed_scale is None else speed_scale
        q_goal = np.asarray(q_goal, dtype=np.float64)
        if not self.limits.contains(q_goal, tol=1e-6):
            raise SafetyError("Refused: the goal configuration is outside the joint position limits.")
        traj = plan_path([self.joint_positions(), q_goal], self.limits, self.dt_s, scale)
        self.execute(traj)
        return traj

    def plan_cartesian(self, poses: list[np.ndarray], q_start=None, speed_scale: float | None = None,
                       step_m: float = 0.0) -> JointTrajectory:
        """IK for each tool pose ``T_base_tcp`` (optionally subdivided every ``step_m`` along the straight
        line between poses), chained point-to-point segments. Raises ``SafetyError`` or ``UnreachableError``."""
        q = self.joint_positions() if q_start is None else np.asarray(q_start, dtype=np.float64)
        scale = self.profile.arm.speed_scale if speed_scale is None else speed_scale
        targets = []
        prev = self.kinematics.fk(q)
        for T in poses:
            self.check_pose(T)
            n = 1
            if step_m > 0:
                n = max(1, int(np.ceil(np.linalg.norm(T[:3, 3] - prev[:3, 3]) / step_m)))
            for k in range(1, n + 1):
                Tk = T.copy()
                Tk[:3, 3] = prev[:3, 3] + (T[:3, 3] - prev[:3, 3]) * k / n
                targets.append(Tk)
            prev = T
        waypoints = [q]
        for T in targets:
            qk = self.kinematics.ik(T, waypoints[-1])
            if np.max(np.abs(qk - waypoints[-1])) > self.profile.arm.max_ik_jump_rad and step_m > 0:
                raise UnreachableError("The straight-line move needs a large reconfiguration of the arm.")
            waypoints.append(qk)
        return plan_path(np.array(waypoints), self.limits, self.dt_s, scale)


class GripperBackend(_Connectable, ABC):
    """A parallel gripper. Subclasses implement ``_move`` and ``_status``."""

    def __init__(self, profile: RobotProfile):
        self.profile = profile
        self.cfg = profile.gripper

    @abstractmethod
    def _move(self, width_m: float, speed_m_s: float, force_n: float) -> GripperStatus:
        """Move to ``width_m`` (stopping on an object at ``force_n``) and return when it has settled."""

    @abstractmethod
    def _status(self) -> GripperStatus: ...

    def check(self, width_m: float, speed_m_s: float, force_n: float) -> None:
        if not np.isfinite(width_m) or width_m < -1e-9 or width_m > self.cfg.stroke_m + 1e-9:
            raise SafetyError(f"Refused: gripper width {width_m * 1000:.1f} mm is outside its stroke "
                              f"0-{self.cfg.stroke_m * 1000:.0f} mm.")
        if not np.isfinite(force_n) or force_n <= 0 or force_n > self.cfg.max_force_n:
            raise SafetyError(f"Refused: grip force {force_n:.1f} N is outside (0, {self.cfg.max_force_n:.0f}] N.")
        if not np.isfinite(speed_m_s) or speed_m_s <= 0:
            raise SafetyError(f"Refused: gripper speed {speed_m_s} m/s must be positive.")

    def move(self, width_m: float, speed_m_s: float | None = None, force_n: float | None = None) -> GripperStatus:
        self._require()
        speed = self.cfg.speed_m_s if speed_m_s is None else float(speed_m_s)
        force = self.cfg.default_force_n if force_n is None else float(force_n)
        self.check(float(width_m), speed, force)
        return self._move(float(width_m), speed, force)

    def open(self, width_m: float | None = None, speed_m_s: float | None = None) -> GripperStatus:
        return self.move(self.cfg.stroke_m if width_m is None else width_m, speed_m_s)

    def close(self, force_n: float | None = None, speed_m_s: float | None = None) -> GripperStatus:
        return self.move(0.0, speed_m_s, force_n)

    def width(self) -> float:
        return self.status().width_m

    def status(self) -> GripperStatus:
        self._require()
        return self._status()


class CameraBackend(_Connectable, ABC):
    @abstractmethod
    def _observe(self) -> Observation: ...

    def observe(self) -> Observation:
        self._require()
        return self._observe()


class Robot(_ConnectedWhileIn):
    """An arm, a gripper and a camera that connect and disconnect together (``with Robot(...) as r:``).

    ``ground_truth``: whether the backend knows the world's true state (the simulator, ``SimRobot``); a
    robot without it cannot judge whether it grasped the right object, only what its gripper reports.
    """

    ground_truth = False
    senses_grasp = True
    """Whether the gripper's readings tell what it closed on (False where the fingers close on nothing real,
    as on the ``replay`` backend: the frames are recorded, the gripper is a stand-in)."""

    def __init__(self, profile: RobotProfile, arm: ArmBackend, gripper: GripperBackend, camera: CameraBackend):
        self.profile, self.arm, self.gripper, self.camera = profile, arm, gripper, camera

    def connect(self) -> None:
        done = []
        try:
            for part in (self.arm, self.gripper, self.camera):
                part.connect()
                done.append(part)
        except BaseException:
            for part in reversed(done):
                part.disconnect()
            raise

    def disconnect(self) -> None:
        for part in (self.camera, self.gripper, self.arm):
            try:
                part.disconnect()
            except Exception as err:  # disconnect everything even if one part fails
                log.warning("disconnecting %s failed: %s", type(part).__name__, err)

    def home(self) -> None:
        self.arm.move_joints(self.profile.arm.home_rad)

    def wait(self, seconds: float) -> None:
        """Let ``seconds`` pass with the robot holding still (real time here; a twin advances its own clock)."""
        time.sleep(seconds)


def rate_sleeper(dt_s: float):
    """A ``tick`` for real hardware: sleeps until the next multiple of ``dt_s`` (no drift)."""
    next_t = [time.monotonic()]

    def tick():
        next_t[0] += dt_s
        delay = next_t[0] - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        else:
            next_t[0] = time.monotonic()

    return tick
