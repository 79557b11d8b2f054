"""Robot profiles: one TOML file per setup in ``robots/`` (arm, workspace, gripper, CAN, camera, simulation).

``load_profile("iiwa_2f85_sim")`` reads ``robots/iiwa_2f85_sim.toml``; a path to any TOML file works too.
Each table of the file fills one dataclass below; unknown keys are refused so that a typo is not silently
ignored. Paths inside a profile (the URDF) are relative to the profile's directory.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import tomllib

from lgdkit.errors import BackendError, InputError


def robots_dir() -> Path:
    """The profile directory: ``$LGDKIT_ROBOTS_DIR`` or the repository's ``robots/``."""
    env = os.environ.get("LGDKIT_ROBOTS_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "robots"


@dataclass
class ArmConfig:
    """The arm: description, joints, limits (all per joint, radians) and motion settings."""

    urdf: str = "iiwa_2f85.urdf"
    """Robot description, relative to the profile directory."""
    joint_names: list[str] = field(default_factory=list)
    """Arm joints in command order."""
    tcp_link: str = "gripper_tcp"
    """Tool-centre-point link: z = approach direction, x = closing axis."""
    home_rad: list[float] = field(default_factory=list)
    """Home configuration (out of the camera's view)."""
    position_min_rad: list[float] = field(default_factory=list)
    position_max_rad: list[float] = field(default_factory=list)
    velocity_max_rad_s: list[float] = field(default_factory=list)
    acceleration_max_rad_s2: list[float] = field(default_factory=list)
    jerk_max_rad_s3: list[float] = field(default_factory=list)
    control_rate_hz: float = 240.0
    """Rate at which trajectories are sampled and streamed to the arm."""
    speed_scale: float = 0.6
    """Fraction of the limits used for free motion."""
    approach_speed_scale: float = 0.15
    """Fraction of the limits used for the last centimetres before contact and for the lift."""
    tracking_tolerance_rad: float = 0.05
    """An executed trajectory ending farther than this from its target is reported as a backend error."""


@dataclass
class WorkspaceConfig:
    """The box the tool-centre point must stay in, in the robot's base frame (metres)."""

    min_xyz_m: list[float] = field(default_factory=lambda: [0.2, -0.6, -0.02])
    max_xyz_m: list[float] = field(default_factory=lambda: [0.95, 0.6, 0.9])


@dataclass
class GripperConfig:
    """The parallel gripper."""

    stroke_m: float = 0.085
    """Maximum opening between the pads."""
    max_force_n: float = 100.0
    """Requests above this grip force are refused."""
    default_force_n: float = 40.0
    speed_m_s: float = 0.1
    """Default finger speed (opening rate)."""
    finger_joint_names: list[str] = field(default_factory=list)
    """Simulation only: the two prismatic finger joints (each moves half the width)."""
    settle_timeout_s: float = 2.0
    """Longest a move may take before it is reported as timed out."""


@dataclass
class CanConfig:
    """The CAN gripper (``lgdkit.backends.can_gripper``): any python-can interface."""

    interface: str = "virtual"
    """python-can interface: socketcan, pcan, kvaser, slcan, virtual, ..."""
    channel: str = "lgdkit-gripper"
    bitrate: int = 500_000
    node_id: int = 1
    """1..15; sets the frame ids (see the protocol in can_gripper.py)."""
    ack_timeout_s: float = 0.25
    """A command not acknowledged by a status frame within this raises GripperTimeoutError."""
    heartbeat_timeout_s: float = 0.5
    """No heartbeat for this long raises HeartbeatLostError."""
    fd: bool = False
    """CAN FD (python-can's ``fd``); the gripper's frames stay 8 bytes."""
    data_bitrate: int | None = None
    """CAN FD data-phase bitrate (python-can's ``data_bitrate``); None: the interface's default."""
    bus_options: dict = field(default_factory=dict)
    """More python-can ``Bus`` keyword arguments for this interface, passed as they are (TOML table
    ``[can.bus_options]``, e.g. ``receive_own_messages = false``, or pcan's ``f_clock_mhz = 80``)."""


@dataclass
class CameraConfig:
    """The camera. In the simulation, ``source = "scene"`` samples it like the data generator does."""

    source: str = "scene"
    width_px: int = 320
    height_px: int = 320
    T_base_camera: list[list[float]] | None = None
    """Fixed extrinsics (only for source = "fixed")."""
    K: list[list[float]] | None = None
    """Fixed intrinsics (only for source = "fixed")."""


@dataclass
class SimConfig:
    """pybullet settings."""

    time_step_s: float = 1.0 / 240.0
    solver_iterations: int = 150
    T_world_base: list[list[float]] | None = None
    """Robot base pose in the world (the scene library's table frame); identity if omitted."""
    base_xyz_m: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])
    """Shortcut for T_world_base when only a translation is needed."""


@dataclass
class RobotProfile:
    name: str
    directory: Path
    arm: ArmConfig
    workspace: WorkspaceConfig
    gripper: GripperConfig
    can: CanConfig
    camera: CameraConfig
    sim: SimConfig

    @property
    def urdf_path(self) -> str:
        return str((self.directory / self.arm.urdf).resolve())

    def joint_limits(self):
        from lgdkit.motion import JointLimits

        a = self.arm
        return JointLimits(np.array(a.position_min_rad, float), np.array(a.position_max_rad, float),
                           np.array(a.velocity_max_rad_s, float), np.array(a.acceleration_max_rad_s2, float),
                           np.array(a.jerk_max_rad_s3, float))

    def kinematics(self):
        """A fresh ``lgdkit.motion.Kinematics`` for this robot (close it when done)."""
        from lgdkit.motion import Kinematics

        return Kinematics(self.urdf_path, self.arm.joint_names, self.arm.tcp_link, self.joint_limits())

    def T_world_base(self) -> np.ndarray:
        if self.sim.T_world_base is not None:
            return np.asarray(self.sim.T_world_base, dtype=np.float64)
        T = np.eye(4)
        T[:3, 3] = self.sim.base_xyz_m
        return T


_SECTIONS = {"arm": ArmConfig, "workspace": WorkspaceConfig, "gripper": GripperConfig, "can": CanConfig,
             "camera": CameraConfig, "sim": SimConfig}


def _fill(cls, table: dict, where: str):
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise InputError(f"Unknown key(s) {', '.join(unknown)} in [{where}] of the robot profile.")
    return cls(**table)


def load_profile(name_or_path: str | os.PathLike = "iiwa_2f85_sim") -> RobotProfile:
    """Read a robot profile by name (``robots/NAME.toml``) or path and check its limits are consistent."""
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = robots_dir() / f"{name_or_path}.toml"
    if not path.is_file():
        raise InputError(f"Robot profile {path} not found (profiles live in {robots_dir()}).")
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except tomllib.TOMLDecodeError as err:
        raise InputError(f"Robot profile {path} is not valid TOML ({err}).") from None
    unknown = sorted(set(data) - set(_SECTIONS) - {"name"})
    if unknown:
        raise InputError(f"Unknown section(s) {', '.join(unknown)} in robot profile {path}.")
    parts = {k: _fill(cls, data.get(k, {}), k) for k, cls in _SECTIONS.items()}
    prof = RobotProfile(name=data.get("name", path.stem), directory=path.parent, **parts)
    _validate(prof, path)
    return prof


def _validate(prof: RobotProfile, path: Path) -> None:
    a = prof.arm
    n = len(a.joint_names)
    lists = {k: getattr(a, k) for k in ("home_rad", "position_min_rad", "position_max_rad", "velocity_max_rad_s",
                                         "acceleration_max_rad_s2", "jerk_max_rad_s3")}
    for key, val in lists.items():
        if len(val) != n:
            raise BackendError(f"Robot profile {path}: arm.{key} has {len(val)} values for {n} joints.")
    lo, hi = np.array(a.position_min_rad), np.array(a.position_max_rad)
    if n == 0 or np.any(lo >= hi):
        raise BackendError(f"Robot profile {path}: joint position limits are empty or inverted.")
    if not (np.all(np.array(a.home_rad) >= lo) and np.all(np.array(a.home_rad) <= hi)):
        raise BackendError(f"Robot profile {path}: the home pose is outside the joint limits.")
    if prof.gripper.max_force_n <= 0 or prof.gripper.default_force_n > prof.gripper.max_force_n:
        raise BackendError(f"Robot profile {path}: gripper default force exceeds its maximum.")
