"""Robot profiles: one TOML file per setup in ``robots/`` (arm, workspace, gripper, CAN, camera, simulation).

``load_profile("iiwa_2f85_sim")`` reads ``robots/iiwa_2f85_sim.toml``; a path to any TOML file works too.
Each table of the file fills one dataclass below; unknown keys are refused so that a typo is not silently
ignored. Paths inside a profile (the URDF) are relative to the profile's directory.

Every value is checked when a section is built (from a file, in code, or by ``dataclasses.replace``;
sections are frozen, so a checked value is not reassigned later), by one mechanism: each field declares its
type through its annotation and its range through ``limit(...)``
(``gt``/``ge``/``lt``/``le``, a length, a matrix shape, allowed choices). Numbers must be finite; a wrong
type, a NaN, an out-of-range value or a list of the wrong length is a ``BackendError`` of one sentence that
names the key (``gripper.stroke_m must be a number ..., got '85 mm'``). Rules that tie fields together (the
workspace box has a positive volume, ``0 < default_force_n <= max_force_n``, per-joint lists as long as
``joint_names``, home within the joint limits) live in each section's ``_check``; ``RobotProfile`` checks
what spans sections and files: the URDF exists, names the arm joints (revolute, on the chain to the TCP
link), the TCP link and the finger joints (prismatic).
"""

from __future__ import annotations

import dataclasses
import math
import os
import types
import typing
import xml.etree.ElementTree as ET
from dataclasses import MISSING, dataclass, field
from pathlib import Path
from typing import ClassVar

import numpy as np
import tomllib

from lgdkit.errors import BackendError, InputError


def robots_dir() -> Path:
    """The profile directory: ``$LGDKIT_ROBOTS_DIR`` or the repository's ``robots/``."""
    env = os.environ.get("LGDKIT_ROBOTS_DIR")
    return Path(env) if env else Path(__file__).resolve().parents[2] / "robots"


# --------------------------------------------------------------------------------------------------------
# The checking mechanism: types from the annotations, ranges from limit(...)
# --------------------------------------------------------------------------------------------------------


def limit(default=MISSING, *, factory=MISSING, gt=None, ge=None, lt=None, le=None, length=None, shape=None,
          choices=None, nonempty=False):
    """A dataclass field with a declared range, checked by ``_Section.__post_init__``.

    ``gt``/``ge``/``lt``/``le`` bound a number or every number of a list; ``length`` fixes a list's length,
    ``shape`` a matrix's (rows, columns); ``choices`` the allowed strings; ``nonempty`` refuses "" and [].
    """
    meta = {"gt": gt, "ge": ge, "lt": lt, "le": le, "length": length, "shape": shape, "choices": choices,
            "nonempty": nonempty}
    if factory is not MISSING:
        return field(default_factory=factory, metadata=meta)
    return field(default=default, metadata=meta)


def _show(value) -> str:
    if isinstance(value, float):
        return _fmt(value) if not float(value).is_integer() else repr(value)
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _fmt(v: float) -> str:
    """A number as a person writes it: 1000000, 0.085, nan, 1e+300 (long integers cut)."""
    if isinstance(v, int):
        text = str(v)
        return text if len(text) <= 20 else text[:17] + "..."
    if math.isfinite(v) and float(v).is_integer() and abs(v) < 1e15:
        return str(int(v))
    return f"{v:g}"


def _range_text(meta: dict) -> str:
    parts = []
    for key, op in (("gt", ">"), ("ge", ">="), ("lt", "<"), ("le", "<=")):
        if meta.get(key) is not None:
            parts.append(f"{op} {_fmt(meta[key])}")
    return " and ".join(parts)


def _number(value, key: str, meta: dict, integer: bool = False) -> float | int:
    rng = _range_text(meta)
    kind = ("an integer" if integer else "a number") + (" " + rng if rng else "")
    ok_type = isinstance(value, int) if integer else isinstance(value, (int, float))
    if isinstance(value, bool) or not ok_type:
        raise BackendError(f"{key} must be {kind}, got {_show(value)}.")
    try:
        value = int(value) if integer else float(value)
    except OverflowError:  # an int too large for a float
        value = math.inf
    if not integer and not math.isfinite(value):
        raise BackendError(f"{key} must be a finite number{' ' + rng if rng else ''}, got {_fmt(value)}.")
    bad = ((meta.get("gt") is not None and not value > meta["gt"])
           or (meta.get("ge") is not None and not value >= meta["ge"])
           or (meta.get("lt") is not None and not value < meta["lt"])
           or (meta.get("le") is not None and not value <= meta["le"]))
    if bad:
        raise BackendError(f"{key} must be {rng}, got {_fmt(value)}.")
    return value


def _coerce(value, tp, key: str, meta: dict):
    """``value`` as the annotated type ``tp`` (ints accepted where floats are expected), or BackendError."""
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if origin in (typing.Union, types.UnionType) and type(None) in args:
        if value is None:
            return None
        (tp,) = [a for a in args if a is not type(None)]
        origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is bool:
        if not isinstance(value, bool):
            raise BackendError(f"{key} must be true or false, got {_show(value)}.")
        return value
    if tp is dict:  # options passed on as they are: plain TOML scalars under string keys
        ok = isinstance(value, dict) and all(
            isinstance(k, str) and isinstance(v, (str, int, float, bool)) and not (isinstance(v, float) and v != v)
            for k, v in value.items())
        if not ok:
            raise BackendError(f"{key} must be a table of plain values (strings, numbers, booleans), got "
                               f"{_show(value)}.")
        return dict(value)
    if tp is float:
        return _number(value, key, meta)
    if tp is int:
        return _number(value, key, meta, integer=True)
    if tp is str:
        if not isinstance(value, str):
            raise BackendError(f"{key} must be a string, got {_show(value)}.")
        if meta.get("nonempty") and not value.strip():
            raise BackendError(f"{key} must not be empty.")
        if meta.get("choices") and value not in meta["choices"]:
            raise BackendError(f"{key} must be one of {', '.join(meta['choices'])}, got {_show(value)}.")
        return value
    if origin is list:
        (item,) = args
        if typing.get_origin(item) is list:  # a matrix: list[list[float]]
            rows, cols = meta["shape"]
            ok = (isinstance(value, list) and len(value) == rows
                  and all(isinstance(r, list) and len(r) == cols for r in value))
            if not ok:
                raise BackendError(f"{key} must be a {rows}x{cols} matrix (a list of {rows} lists of {cols} "
                                   f"numbers), got {_show(value)}.")
            inner = typing.get_args(item)[0]
            return [[_coerce(v, inner, key, {}) for v in r] for r in value]
        name = {float: "numbers", int: "integers", str: "strings"}[item]
        if not isinstance(value, list):
            raise BackendError(f"{key} must be a list of {name}, got {_show(value)}.")
        n = meta.get("length")
        if n is not None and len(value) != n:
            raise BackendError(f"{key} must hold {n} {name}, got {len(value)}.")
        if meta.get("nonempty") and not value:
            raise BackendError(f"{key} must not be empty.")
        item_meta = {k: meta.get(k) for k in ("gt", "ge", "lt", "le", "nonempty")}
        out = []
        for v in value:
            if item is str:
                if not isinstance(v, str) or not v.strip():
                    raise BackendError(f"{key} must be a list of {name}, got {_show(value)}.")
                out.append(v)
            elif isinstance(v, bool) or not isinstance(v, (int, float)) or (item is int and not isinstance(v, int)):
                raise BackendError(f"{key} must be a list of {name}, got {_show(value)}.")
            else:
                out.append(_number(v, key, item_meta, integer=item is int))
        return out
    raise TypeError(f"unsupported profile field type {tp!r}")  # a programming error, not a user's


class _Section:
    """Base of the profile's tables: checks every field on construction (``__post_init__``)."""

    SECTION: ClassVar[str] = ""

    def __post_init__(self) -> None:
        hints = typing.get_type_hints(type(self))
        for f in dataclasses.fields(self):
            key = f"{self.SECTION}.{f.name}"
            # Sections are frozen (a checked limit cannot be reassigned; dataclasses.replace checks again).
            object.__setattr__(self, f.name, _coerce(getattr(self, f.name), hints[f.name], key, dict(f.metadata)))
        self._check()

    def _check(self) -> None:
        """Rules between fields of the section."""


# --------------------------------------------------------------------------------------------------------
# The profile's tables
# --------------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ArmConfig(_Section):
    """The arm: description, joints, limits (all per joint, radians) and motion settings."""

    SECTION: ClassVar[str] = "arm"

    urdf: str = limit("iiwa_2f85.urdf", nonempty=True)
    """Robot description, relative to the profile directory."""
    joint_names: list[str] = limit(factory=list, nonempty=True)
    """Arm joints in command order (revolute joints of the URDF, on the chain from its root to ``tcp_link``)."""
    tcp_link: str = limit("gripper_tcp", nonempty=True)
    """Tool-centre-point link: z = approach direction, x = closing axis."""
    home_rad: list[float] = limit(factory=list)
    """Home configuration (out of the camera's view), within the position limits."""
    position_min_rad: list[float] = limit(factory=list)
    position_max_rad: list[float] = limit(factory=list)
    """Per joint; each minimum below its maximum."""
    velocity_max_rad_s: list[float] = limit(factory=list, gt=0.0)
    acceleration_max_rad_s2: list[float] = limit(factory=list, gt=0.0)
    jerk_max_rad_s3: list[float] = limit(factory=list, gt=0.0)
    control_rate_hz: float = limit(240.0, gt=0.0, le=10_000.0)
    """Rate at which trajectories are sampled and streamed to the arm."""
    speed_scale: float = limit(0.6, gt=0.0, le=1.0)
    """Fraction of the limits used for free motion."""
    approach_speed_scale: float = limit(0.15, gt=0.0, le=1.0)
    """Fraction of the limits used for the last centimetres before contact and for the lift."""
    tracking_tolerance_rad: float = limit(0.05, gt=0.0, le=0.5)
    """An executed trajectory ending farther than this from its target is reported as a backend error, and a
    trajectory must start within it of the arm's position (at most 0.5 rad, so that check stays meaningful)."""
    max_ik_jump_rad: float = limit(1.5, gt=0.0, le=math.pi)
    """A straight-line move whose IK solutions at two neighbouring waypoints differ by more than this on a joint
    is refused (``UnreachableError``): the arm would swing through a reconfiguration, not follow the line."""

    def _check(self) -> None:
        n = len(self.joint_names)
        if len(set(self.joint_names)) != n:
            raise BackendError("arm.joint_names names a joint twice.")
        for key in ("home_rad", "position_min_rad", "position_max_rad", "velocity_max_rad_s",
                    "acceleration_max_rad_s2", "jerk_max_rad_s3"):
            if len(getattr(self, key)) != n:
                raise BackendError(f"arm.{key} has {len(getattr(self, key))} values for {n} joints.")
        for j, (lo, hi, home) in enumerate(zip(self.position_min_rad, self.position_max_rad, self.home_rad)):
            if not lo < hi:
                raise BackendError(f"arm.position_min_rad must be below arm.position_max_rad, but joint {j + 1} "
                                   f"has [{lo:g}, {hi:g}] (the joint position limits are empty or inverted).")
            if not lo <= home <= hi:
                raise BackendError(f"arm.home_rad: joint {j + 1} at {home:g} rad is outside its limits "
                                   f"[{lo:g}, {hi:g}] rad (the home pose is outside the joint limits).")


@dataclass(frozen=True)
class WorkspaceConfig(_Section):
    """The box the tool-centre point must stay in, in the robot's base frame (metres)."""

    SECTION: ClassVar[str] = "workspace"

    min_xyz_m: list[float] = limit(factory=lambda: [0.2, -0.6, -0.02], length=3)
    max_xyz_m: list[float] = limit(factory=lambda: [0.95, 0.6, 0.9], length=3)
    """Each coordinate of max_xyz_m above that of min_xyz_m (a box of positive volume)."""

    def _check(self) -> None:
        for axis, lo, hi in zip("xyz", self.min_xyz_m, self.max_xyz_m):
            if not lo < hi:
                raise BackendError(f"workspace.min_xyz_m must be below workspace.max_xyz_m on every axis, but "
                                   f"{axis} has {lo:g} >= {hi:g} m (the box must have a positive volume).")


@dataclass(frozen=True)
class GripperConfig(_Section):
    """The parallel gripper."""

    SECTION: ClassVar[str] = "gripper"

    stroke_m: float = limit(0.085, gt=0.0, le=1.0)
    """Maximum opening between the pads (metres: 0.085 for 85 mm)."""
    max_force_n: float = limit(100.0, gt=0.0)
    """Requests above this grip force are refused."""
    default_force_n: float = limit(40.0, gt=0.0)
    """At most max_force_n."""
    speed_m_s: float = limit(0.1, gt=0.0, le=1.0)
    """Default finger speed (opening rate)."""
    finger_joint_names: list[str] = limit(factory=list)
    """Simulation only: the two prismatic finger joints (each moves half the width)."""
    settle_timeout_s: float = limit(2.0, gt=0.0, le=60.0)
    """Longest a move may take before it is reported as timed out."""

    def _check(self) -> None:
        if self.default_force_n > self.max_force_n:
            raise BackendError(f"gripper.default_force_n ({self.default_force_n:g} N) exceeds gripper.max_force_n "
                               f"({self.max_force_n:g} N).")


@dataclass(frozen=True)
class CanConfig(_Section):
    """The CAN gripper (``lgdkit.backends.can_gripper``): any python-can interface."""

    SECTION: ClassVar[str] = "can"

    interface: str = limit("virtual", nonempty=True)
    """python-can interface: socketcan, pcan, kvaser, slcan, virtual, ..."""
    channel: str = limit("lgdkit-gripper", nonempty=True)
    bitrate: int = limit(500_000, gt=0, le=1_000_000)
    """Bits per second (CAN 2.0: at most 1 Mbit/s)."""
    node_id: int = limit(1, ge=1, le=15)
    """1..15; sets the frame ids (see the protocol in can_gripper.py)."""
    ack_timeout_s: float = limit(0.25, gt=0.0, le=10.0)
    """A command not acknowledged by a status frame within this raises GripperTimeoutError."""
    status_timeout_s: float = limit(0.25, gt=0.0, le=10.0)
    """A status frame older than this (the device sends one every 20 ms) is stale: GripperTimeoutError."""
    heartbeat_timeout_s: float = limit(0.5, gt=0.0, le=10.0)
    """No heartbeat for this long raises HeartbeatLostError."""
    fd: bool = False
    """CAN FD (python-can's ``fd``); the gripper's frames stay 8 bytes."""
    data_bitrate: int | None = limit(None, gt=0, le=16_000_000)
    """CAN FD data-phase bitrate (python-can's ``data_bitrate``); None: the interface's default."""
    bus_options: dict = field(default_factory=dict)
    """More python-can ``Bus`` keyword arguments for this interface, passed as they are (TOML table
    ``[can.bus_options]``, e.g. ``receive_own_messages = false``, or pcan's ``f_clock_mhz = 80``)."""


def _rigid(T: np.ndarray, tol: float = 1e-4) -> bool:
    R = T[:3, :3]
    return (np.allclose(R.T @ R, np.eye(3), atol=tol) and abs(np.linalg.det(R) - 1.0) < tol
            and np.allclose(T[3], [0, 0, 0, 1], atol=tol))


@dataclass(frozen=True)
class CameraConfig(_Section):
    """The camera. In the simulation, ``source = "scene"`` samples it like the data generator does."""

    SECTION: ClassVar[str] = "camera"

    source: str = limit("scene", choices=("scene", "fixed"))
    width_px: int = limit(320, ge=1, le=8192)
    height_px: int = limit(320, ge=1, le=8192)
    T_base_camera: list[list[float]] | None = limit(None, shape=(4, 4))
    """Fixed extrinsics (only for source = "fixed"): a rigid transform."""
    K: list[list[float]] | None = limit(None, shape=(3, 3))
    """Fixed intrinsics (only for source = "fixed"): fx, fy > 0, last row 0 0 1."""

    def _check(self) -> None:
        for key in ("T_base_camera", "K"):
            given = getattr(self, key) is not None
            if given != (self.source == "fixed"):
                raise BackendError(f"camera.{key} must be given with source = \"fixed\" and only then.")
        if self.source != "fixed":
            return
        if not _rigid(np.asarray(self.T_base_camera, float)):
            raise BackendError("camera.T_base_camera must be a rigid transform (orthonormal rotation, det +1, "
                               "last row 0 0 0 1).")
        K = np.asarray(self.K, float)
        if not (K[0, 0] > 0 and K[1, 1] > 0 and np.array_equal(K[2], [0.0, 0.0, 1.0]) and K[1, 0] == 0):
            raise BackendError("camera.K must be an intrinsic matrix: fx > 0, fy > 0, K[1][0] = 0, last row 0 0 1.")


@dataclass(frozen=True)
class SimConfig(_Section):
    """pybullet settings."""

    SECTION: ClassVar[str] = "sim"

    time_step_s: float = limit(1.0 / 240.0, gt=0.0, le=0.1)
    solver_iterations: int = limit(150, ge=1, le=10_000)
    T_world_base: list[list[float]] | None = limit(None, shape=(4, 4))
    """Robot base pose in the world (the scene library's table frame), a rigid transform; identity if omitted."""
    base_xyz_m: list[float] = limit(factory=lambda: [0.0, 0.0, 0.0], length=3)
    """Shortcut for T_world_base when only a translation is needed."""

    def _check(self) -> None:
        if self.T_world_base is not None and not _rigid(np.asarray(self.T_world_base, float)):
            raise BackendError("sim.T_world_base must be a rigid transform (orthonormal rotation, det +1, "
                               "last row 0 0 0 1).")


URDF_MAX_BYTES = 20_000_000
PROFILE_MAX_BYTES = 1_000_000


def _check_urdf(prof: RobotProfile) -> None:
    """The URDF exists and holds the profile's joints and links (parsed as XML; no simulator needed)."""
    try:
        path = Path(prof.urdf_path)
        is_file = path.is_file()
    except (OSError, ValueError):  # a name with a NUL byte, a loop of links
        path, is_file = prof.directory / prof.arm.urdf, False
    if not is_file:
        raise BackendError(f"arm.urdf: {path} is not a file.")
    if path.stat().st_size > URDF_MAX_BYTES:
        raise BackendError(f"arm.urdf: {path} is larger than {URDF_MAX_BYTES // 1_000_000} MB.")
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError, ValueError) as err:
        raise BackendError(f"arm.urdf: {path} is not a readable URDF ({err}).") from None
    if root.tag != "robot":
        raise BackendError(f"arm.urdf: {path} is not a URDF (its root element is <{root.tag}>, not <robot>).")
    links = {e.get("name") for e in root.findall("link")}
    joints, parent_joint = {}, {}
    for e in root.findall("joint"):
        parent, child = e.find("parent"), e.find("child")
        joints[e.get("name")] = e.get("type")
        if child is not None and parent is not None:
            parent_joint[child.get("link")] = (e.get("name"), parent.get("link"))
    a = prof.arm
    missing = [n for n in a.joint_names if n not in joints]
    if missing:
        raise BackendError(f"arm.joint_names: {path.name} has no joint {', '.join(map(repr, missing))}.")
    if a.tcp_link not in links:
        raise BackendError(f"arm.tcp_link: {path.name} has no link {a.tcp_link!r}.")
    not_revolute = [n for n in a.joint_names if joints[n] not in ("revolute", "continuous")]
    if not_revolute:
        raise BackendError(f"arm.joint_names: {', '.join(map(repr, not_revolute))} in {path.name} is not a "
                           f"revolute joint.")
    chain, link, seen = set(), a.tcp_link, set()
    while link in parent_joint and link not in seen:  # up from the TCP link to the root
        seen.add(link)
        joint, link = parent_joint[link]
        chain.add(joint)
    off_chain = [n for n in a.joint_names if n not in chain]
    if off_chain:
        raise BackendError(f"arm.joint_names: {', '.join(map(repr, off_chain))} in {path.name} does not move "
                           f"the TCP link {a.tcp_link!r}.")
    fingers = prof.gripper.finger_joint_names
    bad = [n for n in fingers if joints.get(n) != "prismatic"]
    if bad:
        raise BackendError(f"gripper.finger_joint_names: {path.name} has no prismatic joint "
                           f"{', '.join(map(repr, bad))}.")


@dataclass
class RobotProfile:
    """A whole profile; built (and checked) by ``load_profile``, or in code from its sections."""

    name: str
    directory: Path
    arm: ArmConfig
    workspace: WorkspaceConfig
    gripper: GripperConfig
    can: CanConfig
    camera: CameraConfig
    sim: SimConfig

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip():
            raise BackendError(f"name must be a non-empty string, got {_show(self.name)}.")
        self.directory = Path(self.directory)
        _check_urdf(self)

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


def _known_keys(cls, table, where: str) -> None:
    if not isinstance(table, dict):
        raise InputError(f"[{where}] must be a table, got {_show(table)}.")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise InputError(f"Unknown key(s) {', '.join(map(_show, unknown))} in [{where}].")


def profile_from_dict(data: dict, directory: str | os.PathLike, name: str) -> RobotProfile:
    """A checked ``RobotProfile`` from a parsed TOML document (``name``: used if the document has none)."""
    unknown = sorted(set(data) - set(_SECTIONS) - {"name"})
    if unknown:
        raise InputError(f"Unknown section(s) {', '.join(map(_show, unknown))}.")
    tables = {k: data.get(k, {}) for k in _SECTIONS}
    for k, cls in _SECTIONS.items():  # the document's shape first, then the values
        _known_keys(cls, tables[k], k)
    parts = {k: cls(**tables[k]) for k, cls in _SECTIONS.items()}
    return RobotProfile(name=data.get("name", name), directory=Path(directory), **parts)


def load_profile(name_or_path: str | os.PathLike = "iiwa_2f85_sim") -> RobotProfile:
    """Read a robot profile by name (``robots/NAME.toml``) or path and check every value (see the module doc).

    Raises ``InputError`` (missing file, invalid TOML, unknown section or key) or ``BackendError`` (a value of
    the wrong type, not finite, out of its range or inconsistent with another; a URDF that does not match),
    each one sentence naming the file and the key.
    """
    path = Path(name_or_path)
    if path.suffix != ".toml":
        path = robots_dir() / f"{name_or_path}.toml"
    if not path.is_file():
        raise InputError(f"Robot profile {path} not found (profiles live in {robots_dir()}).")
    if path.stat().st_size > PROFILE_MAX_BYTES:
        raise InputError(f"Robot profile {path} is larger than {PROFILE_MAX_BYTES // 1000} kB.")
    try:
        with open(path, "rb") as f:
            data = tomllib.load(f)
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise InputError(f"Robot profile {path} is not valid TOML ({err}).") from None
    except RecursionError:
        raise InputError(f"Robot profile {path} is nested too deeply to be a robot profile.") from None
    try:
        return profile_from_dict(data, path.parent, path.stem)
    except InputError as err:
        raise InputError(f"Robot profile {path}: {err}") from None
    except BackendError as err:
        raise BackendError(f"Robot profile {path}: {err}") from None
