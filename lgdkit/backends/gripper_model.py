"""The kinematic gripper model: the plant of the fake gripper and of the simulated CAN gripper device.

``KinematicGripperModel``: fingers move at the commanded speed and stop on an object of width
``object_width_m`` (if set) when closing past it. ``status_from_model``: the state a gripper reports for a
model reading (the fake gripper and the CAN device report the same states for the same readings).
"""

from __future__ import annotations

import threading

import numpy as np

REACHED_TOLERANCE_M = 1e-3
"""A settled gripper within this of its target has reached it; farther, it is holding an object."""


class KinematicGripperModel:
    """A gripper plant: ``apply(target, speed, force)`` then ``advance(dt)``; thread-safe.

    Closing stops at ``object_width_m`` (an object between the pads) when the target is narrower; the
    force read back is then the commanded force.
    """

    def __init__(self, stroke_m: float, width_m: float | None = None):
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


def status_from_model(width_m: float, target_m: float, settled: bool) -> str:
    """``moving``, ``reached`` (settled at the target) or ``holding`` (settled short of it, on an object)."""
    if not settled:
        return "moving"
    return "reached" if abs(width_m - target_m) < REACHED_TOLERANCE_M else "holding"
