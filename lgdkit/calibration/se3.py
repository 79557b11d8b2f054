"""Small rigid-transform helpers (4x4 homogeneous numpy arrays named ``T_<to>_<from>``)."""

from __future__ import annotations

import cv2
import numpy as np


def make_T(R: np.ndarray, t) -> np.ndarray:
    """4x4 transform from a rotation (3x3 or a rotation vector) and a translation (3,)."""
    R = np.asarray(R, np.float64)
    if R.shape != (3, 3):
        R = cv2.Rodrigues(R.reshape(3, 1))[0]
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(t, np.float64).reshape(3)
    return T


def inv_T(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid transform (exact, no general matrix inverse)."""
    R, t = T[:3, :3], T[:3, 3]
    return make_T(R.T, -R.T @ t)


def rotation_angle_deg(R: np.ndarray) -> float:
    """Angle of a rotation matrix, degrees in [0, 180]."""
    c = (np.trace(R[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


def transform_error(T_est: np.ndarray, T_true: np.ndarray) -> tuple[float, float]:
    """(translation error in mm, rotation error in degrees) between two transforms of the same frames."""
    dt_mm = float(np.linalg.norm(T_est[:3, 3] - T_true[:3, 3]) * 1000.0)
    return dt_mm, rotation_angle_deg(T_est[:3, :3] @ T_true[:3, :3].T)


def project_to_rotation(M: np.ndarray) -> np.ndarray:
    """Nearest rotation matrix to a 3x3 matrix (SVD), used to average rotations."""
    U, _, Vt = np.linalg.svd(M)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    return U @ D @ Vt


def mean_transform(Ts: list[np.ndarray]) -> np.ndarray:
    """Chordal mean of rigid transforms (rotations averaged then projected; translations averaged)."""
    Rs = np.stack([T[:3, :3] for T in Ts])
    ts = np.stack([T[:3, 3] for T in Ts])
    return make_T(project_to_rotation(Rs.mean(axis=0)), ts.mean(axis=0))


def is_rigid(T, tol: float = 1e-4) -> bool:
    """True if ``T`` is a finite 4x4 rigid transform (orthonormal rotation, det +1, last row 0 0 0 1)."""
    T = np.asarray(T, np.float64)
    if T.shape != (4, 4) or not np.all(np.isfinite(T)):
        return False
    R = T[:3, :3]
    return (np.allclose(R.T @ R, np.eye(3), atol=tol) and abs(np.linalg.det(R) - 1.0) < tol
            and np.allclose(T[3], [0, 0, 0, 1], atol=tol))
