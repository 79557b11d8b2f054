"""Robot backends: an arm, a parallel gripper and a camera behind small abstract bases (``base.py``).

Families, by name (``create_robot(name, ...)``):

- ``sim``: pybullet (DIRECT, optional GUI), the KUKA iiwa with a 2F-85-like gripper, the data generator's
  table, objects and camera model (``sim.py``);
- ``fake``: an in-memory twin with perfect tracking, a kinematic gripper and a synthetic camera (``fake.py``);
- ``replay``: the fake arm and gripper with a camera that plays back recorded RGB-D frames (``replay.py``;
  ``recording=DIR``, written by ``lgdkit grasp --record-frames DIR``).

A new family registers a factory with ``register_robot`` (docs/robot.md: "Adding a backend").

Grippers, by name (``gripper=``): the family's own (``sim`` / ``fake``) or ``can`` (``can_gripper.py``:
python-can driver for lgdkit's minimal CAN gripper protocol; in the sim, a simulated CAN device drives the
simulated fingers). Profiles (limits, home pose, camera, gripper and CAN settings) are ``robots/*.toml``
(``config.py``). All safety checks live in ``base.py``.
"""

from __future__ import annotations

import importlib

from lgdkit.backends.base import (
    ArmBackend,
    CameraBackend,
    GripperBackend,
    GripperStatus,
    JointState,
    Observation,
    Robot,
)
from lgdkit.backends.config import RobotProfile, load_profile
from lgdkit.errors import InputError

__all__ = ["ArmBackend", "CameraBackend", "GripperBackend", "GripperStatus", "JointState", "Observation", "Robot",
           "RobotProfile", "load_profile", "create_robot", "register_robot", "available_robots"]

_FACTORIES: dict = {}
_BUILTIN = {"sim": "lgdkit.backends.sim", "fake": "lgdkit.backends.fake", "replay": "lgdkit.backends.replay"}


def register_robot(name: str):
    """Decorator: ``@register_robot("myrobot") def make(profile, gripper=None, **kw) -> Robot``."""

    def deco(factory):
        _FACTORIES[name] = factory
        return factory

    return deco


def available_robots() -> list[str]:
    return sorted(set(_FACTORIES) | set(_BUILTIN))


def create_robot(name: str = "sim", profile: str | RobotProfile = "iiwa_2f85_sim", gripper: str | None = None,
                 **kwargs) -> Robot:
    """A not-yet-connected ``Robot`` of backend family ``name`` (use it as a context manager)."""
    if name not in _FACTORIES and name in _BUILTIN:
        importlib.import_module(_BUILTIN[name])
    if name not in _FACTORIES:
        raise InputError(f"Unknown robot backend '{name}' (available: {', '.join(available_robots())}).")
    prof = profile if isinstance(profile, RobotProfile) else load_profile(profile)
    return _FACTORIES[name](prof, gripper=gripper, **kwargs)
