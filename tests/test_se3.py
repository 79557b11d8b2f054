"""lgdkit.se3, the one quaternion implementation: random rotations, the 180-degree family, independent references."""

import re
from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import lgdkit
from lgdkit.se3 import R_to_quat_xyzw, pose_matrix, quat_xyzw_to_R, rotation_angle_rad, rpy_to_quat_xyzw, rpy_to_R

finite = st.floats(-1.0, 1.0, allow_nan=False, allow_infinity=False)
angle = st.floats(-np.pi, np.pi, allow_nan=False, allow_infinity=False)


def _unit(v):
    v = np.asarray(v, float)
    return v / np.linalg.norm(v)


def _Rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


TOOL_DOWN = np.diag([1.0, -1.0, -1.0])  # tool z along base -z, the usual grasp orientation


def _check_quat_of(R, atol=1e-12):
    q = R_to_quat_xyzw(R)
    assert q.shape == (4,) and np.all(np.isfinite(q))
    assert np.linalg.norm(q) == pytest.approx(1.0, abs=1e-12)
    assert q[3] >= 0.0
    back = quat_xyzw_to_R(q)
    assert np.allclose(back, R, atol=atol), (R, q, back)
    return q


@settings(max_examples=400, deadline=None)
@given(st.tuples(finite, finite, finite, finite).filter(lambda v: np.linalg.norm(v) > 1e-3))
def test_random_quaternion_round_trip(v):
    q = _unit(v)
    R = quat_xyzw_to_R(q)
    assert np.allclose(R.T @ R, np.eye(3), atol=1e-12) and np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
    q2 = _check_quat_of(R)
    assert np.allclose(q2, q if q[3] >= 0 else -q, atol=1e-9) or abs(q[3]) < 1e-9


@settings(max_examples=300, deadline=None)
@given(st.tuples(finite, finite, finite).filter(lambda v: np.linalg.norm(v) > 1e-3),
       st.floats(0.0, np.pi, allow_nan=False))
def test_axis_angle_against_rodrigues(axis, theta):
    """An independent reference: OpenCV's Rodrigues formula gives R; the quaternion is (sin(t/2) a, cos(t/2))."""
    a = _unit(axis)
    R = cv2.Rodrigues((a * theta).reshape(3, 1))[0]
    q = _check_quat_of(R, atol=1e-9)
    expected = np.array([*(np.sin(theta / 2) * a), np.cos(theta / 2)])
    assert min(np.abs(q - expected).max(), np.abs(q + expected).max()) < 1e-7
    assert rotation_angle_rad(quat_xyzw_to_R(q)) == pytest.approx(theta, abs=1e-6)


@settings(max_examples=300, deadline=None)
@given(angle)
def test_tool_down_with_any_yaw(yaw):
    """The 180-degree family the grasp loop lives in: tool-down, yawed (w = 0 exactly for every yaw)."""
    for R in (_Rz(yaw) @ TOOL_DOWN, TOOL_DOWN @ _Rz(yaw)):
        q = _check_quat_of(R)
        assert abs(q[3]) < 1e-12


@pytest.mark.parametrize("yaw_deg", [-90, -30, 0, 30, 45, 90, 135, 180, -180])
def test_tool_down_exact_yaws(yaw_deg):
    """The reported cases: yaw -90 came back 180 degrees off, yaw -30 60 degrees off."""
    c, s = {-90: (0, -1), 90: (0, 1), 0: (1, 0), 180: (-1, 0), -180: (-1, 0)}.get(
        yaw_deg, (np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))))
    Rz = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], float)
    for R in (Rz @ TOOL_DOWN, TOOL_DOWN @ Rz, Rz @ np.diag([-1.0, 1.0, -1.0])):
        q = _check_quat_of(R)
        assert rotation_angle_rad(quat_xyzw_to_R(q) @ R.T) < 1e-7


@settings(max_examples=300, deadline=None)
@given(st.tuples(finite, finite, finite).filter(lambda v: np.linalg.norm(v) > 1e-3),
       st.sampled_from([0.0, 1e-12, 1e-9, 1e-6, 1e-3, 0.1]))
def test_half_turns_and_near_half_turns(axis, delta):
    """Rotations by pi - delta about any axis, built exactly (R = cos t I + sin t [a]x + (1 - cos t) a a^T)."""
    a = _unit(axis)
    t = np.pi - delta
    K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    R = np.cos(t) * np.eye(3) + np.sin(t) * K + (1 - np.cos(t)) * np.outer(a, a)
    q = _check_quat_of(R, atol=1e-9)
    # The axis comes back (up to the sign shared with w), not its mirror image.
    assert abs(abs(float(np.dot(q[:3], a))) - np.sin(t / 2)) < 1e-7


def test_against_pybullet_and_scipy():
    """Two more independent implementations agree on random rotations and the tool-down family."""
    import pybullet as p
    from scipy.spatial.transform import Rotation

    rng = np.random.default_rng(0)
    Rs = [quat_xyzw_to_R(_unit(rng.normal(size=4))) for _ in range(200)]
    Rs += [_Rz(y) @ TOOL_DOWN for y in np.linspace(-np.pi, np.pi, 73)]
    for R in Rs:
        q = R_to_quat_xyzw(R)
        assert np.allclose(np.array(p.getMatrixFromQuaternion(q.tolist())).reshape(3, 3), R, atol=1e-9)
        ref = Rotation.from_matrix(R).as_quat()
        assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-9


@settings(max_examples=200, deadline=None)
@given(angle, st.floats(-np.pi / 2, np.pi / 2, allow_nan=False), angle)
def test_rpy_matches_pybullet(r, pch, y):
    import pybullet as p

    q = rpy_to_quat_xyzw((r, pch, y))
    ref = np.array(p.getQuaternionFromEuler((r, pch, y)))
    assert min(np.abs(q - ref).max(), np.abs(q + ref).max()) < 1e-9
    assert np.allclose(rpy_to_R((r, pch, y)), np.array(p.getMatrixFromQuaternion(ref.tolist())).reshape(3, 3),
                       atol=1e-9)


def test_pose_matrix():
    T = pose_matrix([0.1, -0.2, 0.3], R_to_quat_xyzw(TOOL_DOWN))
    assert np.allclose(T[:3, :3], TOOL_DOWN) and np.allclose(T[:3, 3], [0.1, -0.2, 0.3])
    assert np.allclose(T[3], [0, 0, 0, 1])


def test_one_quaternion_implementation():
    """No module but lgdkit/se3.py converts between quaternions and matrices itself."""
    root = Path(lgdkit.__file__).parent
    # The matrix-from-quaternion formula's first entry, and a def of a quaternion conversion.
    formula = re.compile(r"1 - 2 \* \(y \* y \+ z \* z\)")
    definition = re.compile(r"^\s*def \w*(quat|quaternion)\w*\(", re.M)
    offenders = [str(f.relative_to(root)) for f in root.rglob("*.py") if f.name != "se3.py" or f.parent != root
                 if formula.search(f.read_text()) or definition.search(f.read_text())]
    assert offenders == []
