"""Rotations and quaternions: the package's one implementation (pure numpy).

Quaternions are ``[x, y, z, w]`` (pybullet's and ROS's order), Hamilton convention, active rotations: a
quaternion ``q`` and the matrix ``quat_xyzw_to_R(q)`` rotate vectors the same way. Roll-pitch-yaw angles are
pybullet's: extrinsic rotations about x, then y, then z (``R = Rz(yaw) @ Ry(pitch) @ Rx(roll)``).

Every module that turns a rotation into a quaternion or back (calibration, the scene builder, the sim backend,
inverse kinematics) calls these functions; ``tests/test_se3.py`` checks them over random rotations and the
180-degree family against an independent reference.
"""

from __future__ import annotations

import numpy as np


def quat_xyzw_to_R(q) -> np.ndarray:
    """3x3 rotation matrix of a quaternion ``[x, y, z, w]`` (normalised first; any sign)."""
    q = np.asarray(q, np.float64).reshape(4)
    x, y, z, w = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


def R_to_quat_xyzw(R) -> np.ndarray:
    """Unit quaternion ``[x, y, z, w]`` with ``w >= 0`` of a rotation matrix (3x3, or the rotation block of a
    4x4 transform).

    Each component is divided by one that is known to be large: by w when the trace is positive (then
    w > 1/2), else by the largest of x, y, z read from the diagonal (then it is at least 1/2). No sign is read
    from a difference that vanishes, so rotations by 180 degrees (w = 0) are as exact as any other.
    """
    R = np.asarray(R, np.float64)[:3, :3]
    t = np.trace(R)
    if t > 0:
        s = 0.5 / np.sqrt(t + 1.0)
        q = [(R[2, 1] - R[1, 2]) * s, (R[0, 2] - R[2, 0]) * s, (R[1, 0] - R[0, 1]) * s, 0.25 / s]
    else:
        i = int(np.argmax(np.diag(R)))
        j, k = (i + 1) % 3, (i + 2) % 3
        s = 2.0 * np.sqrt(1.0 + R[i, i] - R[j, j] - R[k, k])
        q = [0.0, 0.0, 0.0, (R[k, j] - R[j, k]) / s]
        q[i] = 0.25 * s
        q[j] = (R[j, i] + R[i, j]) / s
        q[k] = (R[k, i] + R[i, k]) / s
    q = np.array(q)
    q /= np.linalg.norm(q)
    # q and -q are the same rotation: w >= 0 makes the result unique (a sign flip is exact, so a consumer
    # such as pybullet builds the same matrix from either).
    return -q if q[3] < 0 else q


def rpy_to_R(rpy) -> np.ndarray:
    """Rotation matrix of roll-pitch-yaw angles (radians; extrinsic x, then y, then z, as pybullet)."""
    r, p, y = (float(a) for a in rpy)
    cr, sr, cp, sp, cy, sy = np.cos(r), np.sin(r), np.cos(p), np.sin(p), np.cos(y), np.sin(y)
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


def rpy_to_quat_xyzw(rpy) -> np.ndarray:
    """Quaternion ``[x, y, z, w]`` of roll-pitch-yaw angles (as pybullet's ``getQuaternionFromEuler``)."""
    return R_to_quat_xyzw(rpy_to_R(rpy))


def pose_matrix(position, quaternion_xyzw) -> np.ndarray:
    """4x4 homogeneous transform from a position (3,) and a quaternion ``[x, y, z, w]``."""
    T = np.eye(4)
    T[:3, :3] = quat_xyzw_to_R(quaternion_xyzw)
    T[:3, 3] = np.asarray(position, np.float64).reshape(3)
    return T


def rotation_angle_rad(R) -> float:
    """Angle of a rotation matrix, radians in [0, pi]."""
    R = np.asarray(R, np.float64)[:3, :3]
    c = (np.trace(R) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))
