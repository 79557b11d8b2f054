"""Joint-space motion: Ruckig jerk-limited point-to-point segments, chained; inverse kinematics from pybullet.

Ruckig's Community edition plans one segment from a state to a target state; intermediate waypoints need its
cloud API (unreachable offline), so a path through several joint configurations is planned as a chain of
point-to-point segments that each start and end at rest. Segments use phase synchronisation, so every joint
moves along the straight line in joint space between the two configurations (short Cartesian moves such as
an approach along the gripper axis stay close to straight in Cartesian space too).

Trajectories are sampled at the backend's control rate and streamed by ``ArmBackend.execute``. Limits come
from the robot profile (``robots/*.toml``, ``lgdkit.backends.config.ArmConfig``).

Shapes and units: joint vectors are ``float64 [dof]`` in radians; a trajectory holds ``times_s [N]`` and
``positions_rad``, ``velocities_rad_s``, ``accelerations_rad_s2``, each ``[N, dof]``.
"""

from __future__ import annotations

import logging
import os
import tempfile
from dataclasses import dataclass

import numpy as np

from lgdkit.bullet import quiet_fds
from lgdkit.errors import BackendError, UnreachableError
from lgdkit.se3 import R_to_quat_xyzw, pose_matrix

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class JointLimits:
    """Kinematic limits per joint (arrays of length ``dof``)."""

    position_min_rad: np.ndarray
    position_max_rad: np.ndarray
    velocity_max_rad_s: np.ndarray
    acceleration_max_rad_s2: np.ndarray
    jerk_max_rad_s3: np.ndarray

    @property
    def dof(self) -> int:
        return len(self.position_min_rad)

    def scaled(self, speed_scale: float) -> JointLimits:
        """The same limits with velocity, acceleration and jerk scaled by ``speed_scale`` (0, 1]."""
        s = float(np.clip(speed_scale, 1e-3, 1.0))
        return JointLimits(self.position_min_rad, self.position_max_rad, self.velocity_max_rad_s * s,
                           self.acceleration_max_rad_s2 * s, self.jerk_max_rad_s3 * s)

    def contains(self, q: np.ndarray, tol: float = 1e-9) -> bool:
        q = np.asarray(q, dtype=np.float64)
        return bool(np.all(q >= self.position_min_rad - tol) and np.all(q <= self.position_max_rad + tol))


@dataclass
class JointTrajectory:
    """A sampled joint trajectory, uniform in time (``dt_s``), starting at ``times_s[0] == 0``."""

    times_s: np.ndarray
    positions_rad: np.ndarray
    velocities_rad_s: np.ndarray
    accelerations_rad_s2: np.ndarray
    dt_s: float

    @property
    def duration_s(self) -> float:
        return float(self.times_s[-1]) if len(self.times_s) else 0.0

    @property
    def final_position(self) -> np.ndarray:
        return self.positions_rad[-1].copy()

    def __len__(self) -> int:
        return len(self.times_s)

    @staticmethod
    def concatenate(parts: list[JointTrajectory]) -> JointTrajectory:
        """Chain segments that each start where the previous one ends (the shared sample is kept once)."""
        if not parts:
            raise ValueError("nothing to concatenate")
        dt = parts[0].dt_s
        pos, vel, acc = [parts[0].positions_rad], [parts[0].velocities_rad_s], [parts[0].accelerations_rad_s2]
        for part in parts[1:]:
            pos.append(part.positions_rad[1:])
            vel.append(part.velocities_rad_s[1:])
            acc.append(part.accelerations_rad_s2[1:])
        positions = np.concatenate(pos)
        return JointTrajectory(np.arange(len(positions)) * dt, positions, np.concatenate(vel),
                               np.concatenate(acc), dt)


def _ruckig_input(limits: JointLimits, q0, dq0, ddq0):
    import ruckig

    inp = ruckig.InputParameter(limits.dof)
    inp.current_position = list(map(float, q0))
    inp.current_velocity = list(map(float, dq0))
    inp.current_acceleration = list(map(float, ddq0))
    inp.max_velocity = list(map(float, limits.velocity_max_rad_s))
    inp.max_acceleration = list(map(float, limits.acceleration_max_rad_s2))
    inp.max_jerk = list(map(float, limits.jerk_max_rad_s3))
    return inp


def _sample(traj, dof: int, dt_s: float) -> JointTrajectory:
    n = max(int(np.ceil(traj.duration / dt_s - 1e-9)), 1) + 1
    times = np.arange(n) * dt_s
    times[-1] = min(times[-1], traj.duration) if n > 1 else 0.0
    pos = np.empty((n, dof))
    vel = np.empty((n, dof))
    acc = np.empty((n, dof))
    for i, t in enumerate(times):
        p, v, a = traj.at_time(float(min(t, traj.duration)))
        pos[i], vel[i], acc[i] = p, v, a
    # The last sample is the segment's end state exactly (times are uniform, the end may fall between ticks).
    p, v, a = traj.at_time(traj.duration)
    pos[-1], vel[-1], acc[-1] = p, v, a
    return JointTrajectory(np.arange(n) * dt_s, pos, vel, acc, dt_s)


def plan_segment(q_start, q_goal, limits: JointLimits, dt_s: float, speed_scale: float = 1.0) -> JointTrajectory:
    """One jerk-limited segment from rest at ``q_start`` to rest at ``q_goal``, sampled every ``dt_s``.

    Raises ``UnreachableError`` if either end lies outside the joint position limits.
    """
    import ruckig

    q_start = np.asarray(q_start, dtype=np.float64)
    q_goal = np.asarray(q_goal, dtype=np.float64)
    for name, q in (("start", q_start), ("goal", q_goal)):
        if q.shape != (limits.dof,) or not np.all(np.isfinite(q)):
            raise UnreachableError(f"The {name} configuration must be {limits.dof} finite joint angles.")
        if not limits.contains(q, tol=1e-6):
            raise UnreachableError(f"The {name} configuration is outside the joint position limits.")
    lim = limits.scaled(speed_scale)
    delta = q_goal - q_start
    span = np.abs(delta)
    moving = span > 1e-12
    if not np.any(moving):
        z = np.zeros((1, limits.dof))
        return JointTrajectory(np.zeros(1), q_goal[None].copy(), z, z.copy(), dt_s)
    # A one-dimensional Ruckig profile for the path parameter s in [0, 1] along the straight joint-space
    # line: joint i moves by delta_i * s(t), so its limits bound s's by limit_i / |delta_i|. This is exact
    # phase synchronisation (Ruckig's own Phase mode may fall back to time synchronisation).
    s_lim = JointLimits(np.zeros(1), np.ones(1),
                        np.array([np.min(lim.velocity_max_rad_s[moving] / span[moving])]),
                        np.array([np.min(lim.acceleration_max_rad_s2[moving] / span[moving])]),
                        np.array([np.min(lim.jerk_max_rad_s3[moving] / span[moving])]))
    inp = _ruckig_input(s_lim, [0.0], [0.0], [0.0])
    inp.target_position = [1.0]
    inp.target_velocity = [0.0]
    inp.target_acceleration = [0.0]
    traj = ruckig.Trajectory(1)
    result = ruckig.Ruckig(1).calculate(inp, traj)
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        raise UnreachableError(f"Ruckig could not plan the segment ({result}).")
    path = _sample(traj, 1, dt_s)
    s_t = np.clip(path.positions_rad[:, 0], 0.0, 1.0)
    s_t[-1] = 1.0  # the goal exactly, so chained segments join without residue
    return JointTrajectory(path.times_s, q_start + np.outer(s_t, delta), np.outer(path.velocities_rad_s[:, 0], delta),
                           np.outer(path.accelerations_rad_s2[:, 0], delta), dt_s)


def plan_path(waypoints, limits: JointLimits, dt_s: float, speed_scale: float = 1.0) -> JointTrajectory:
    """Chain point-to-point segments through ``waypoints`` ``[M >= 2, dof]`` (each reached at rest)."""
    waypoints = np.asarray(waypoints, dtype=np.float64)
    if waypoints.ndim != 2 or len(waypoints) < 2:
        raise ValueError("plan_path needs at least two waypoints [M, dof]")
    parts = [plan_segment(a, b, limits, dt_s, speed_scale) for a, b in zip(waypoints[:-1], waypoints[1:], strict=True)]
    return JointTrajectory.concatenate(parts)


def plan_stop(q, dq, ddq, limits: JointLimits, dt_s: float) -> JointTrajectory:
    """The fastest jerk-limited stop from a moving state (used when motion is interrupted)."""
    import ruckig

    dof = limits.dof
    inp = _ruckig_input(limits, q, dq, np.clip(ddq, -limits.acceleration_max_rad_s2, limits.acceleration_max_rad_s2))
    inp.control_interface = ruckig.ControlInterface.Velocity
    inp.target_velocity = [0.0] * dof
    inp.target_acceleration = [0.0] * dof
    inp.target_position = list(map(float, q))
    traj = ruckig.Trajectory(dof)
    result = ruckig.Ruckig(dof).calculate(inp, traj)
    if result not in (ruckig.Result.Working, ruckig.Result.Finished):
        # Cannot happen for finite inputs within limits; fall back to holding the current position.
        z = np.zeros((1, dof))
        return JointTrajectory(np.zeros(1), np.asarray(q, dtype=np.float64)[None], z, z.copy(), dt_s)
    return _sample(traj, dof, dt_s)


# --------------------------------------------------------------------------------------------------------
# Kinematics (pybullet, in its own DIRECT client so it never touches a simulation's state)
# --------------------------------------------------------------------------------------------------------


def rotation_error_rad(Ra: np.ndarray, Rb: np.ndarray) -> float:
    """Angle of the rotation taking ``Ra`` to ``Rb``."""
    c = (np.trace(Ra[:3, :3].T @ Rb[:3, :3]) - 1.0) / 2.0
    return float(np.arccos(np.clip(c, -1.0, 1.0)))


def resolve_urdf(path: str) -> str:
    """A loadable copy of a robot URDF whose meshes use ``package://pybullet_data/`` (written to a temp file).

    pybullet resolves mesh paths relative to the URDF file only, so the profile's URDF names the iiwa meshes
    by package and this function substitutes the installed ``pybullet_data`` directory.
    """
    import pybullet_data

    with open(path, encoding="utf-8") as f:
        text = f.read()
    if "package://pybullet_data/" not in text:
        return path
    text = text.replace("package://pybullet_data/", pybullet_data.getDataPath().rstrip("/") + "/")
    fd, out = tempfile.mkstemp(suffix=".urdf", prefix="lgdkit_robot_")
    with os.fdopen(fd, "w", encoding="utf-8") as f:
        f.write(text)
    return out


class Kinematics:
    """Forward and inverse kinematics of a robot URDF in the robot's base frame.

    Runs in a private pybullet DIRECT client (never the global one). ``joint_names`` are the arm joints in
    order; ``tcp_link`` the tool-centre-point link. IK: pybullet's damped least squares, refined by a few
    reset-and-resolve rounds until the tool pose is within ``position_tol_m`` / ``rotation_tol_rad``.
    """

    def __init__(self, urdf_path: str, joint_names: list[str], tcp_link: str, limits: JointLimits,
                 position_tol_m: float = 5e-4, rotation_tol_rad: float = 5e-3):
        from lgdkit.bullet import import_pybullet, new_client

        p = import_pybullet()
        resolved = resolve_urdf(urdf_path)
        try:
            with quiet_fds(stderr=False):
                self.client = new_client()
                self.body = self.client.loadURDF(resolved, useFixedBase=True,
                                                 flags=p.URDF_USE_INERTIA_FROM_FILE)
        finally:
            if resolved != urdf_path:
                os.unlink(resolved)
        names = {}
        self._movable = []
        for j in range(self.client.getNumJoints(self.body)):
            info = self.client.getJointInfo(self.body, j)
            names[info[1].decode()] = j
            names["link:" + info[12].decode()] = j
            if info[2] != p.JOINT_FIXED:
                self._movable.append(j)
        missing = [n for n in joint_names if n not in names]
        if missing or "link:" + tcp_link not in names:
            self.close()
            raise BackendError(f"The URDF {urdf_path} lacks the joint(s) {missing} or the link {tcp_link!r}.")
        self.joints = [names[n] for n in joint_names]
        self.tcp = names["link:" + tcp_link]
        self.limits = limits
        self.position_tol_m = position_tol_m
        self.rotation_tol_rad = rotation_tol_rad
        self._arm_slots = [self._movable.index(j) for j in self.joints]
        self.reach_m = self._reach_bounds()

    def _reach_bounds(self) -> np.ndarray:
        """``[dof]``: for each arm joint, an upper bound on the distance from its axis to the tool-centre point
        over every configuration: the sum of the (rigid) distances from its frame origin to the next arm
        joint's, and so on to the TCP, along the chain (the triangle inequality)."""
        self._set(np.zeros(len(self.joints)))
        origin = {j: np.array(self.client.getLinkState(self.body, j, computeForwardKinematics=True)[4])
                  for j in self.joints}
        tcp = np.array(self.client.getLinkState(self.body, self.tcp, computeForwardKinematics=True)[4])
        chain = sorted(self.joints)  # pybullet numbers a parent link before its children
        bound, total, nxt = {}, 0.0, tcp
        for j in reversed(chain):
            total += float(np.linalg.norm(nxt - origin[j]))
            bound[j] = total
            nxt = origin[j]
        return np.array([bound[j] for j in self.joints])

    def tcp_positions(self, qs) -> np.ndarray:
        """``[N, 3]`` tool-centre-point positions (base frame) for joint angles ``qs`` ``[N, dof]``."""
        qs = np.asarray(qs, dtype=np.float64)
        out = np.empty((len(qs), 3))
        for i, q in enumerate(qs):
            self._set(q)
            out[i] = self.client.getLinkState(self.body, self.tcp, computeForwardKinematics=True)[4]
        return out

    def chord_deviation_bound_m(self, dq) -> np.ndarray:
        """``[M]``: how far the tool-centre point can stray from the straight line between the TCP positions
        at two configurations ``dq`` ``[M, dof]`` apart, while the joints move along the straight joint-space
        line between them (revolute joints).

        Along that line ``p(s)``, ``|d2p/ds2| <= sum_jk max(r_j, r_k) |dq_j| |dq_k|`` (each second derivative
        of the position is a double cross product with unit axes, bounded by the distance from the nearer
        joint to the TCP, at most ``reach_m``), and a curve strays from its chord by at most 1/8 of the bound
        on its second derivative.
        """
        a = np.abs(np.asarray(dq, dtype=np.float64))
        r = np.maximum(self.reach_m[:, None], self.reach_m[None, :])
        return np.einsum("ij,jk,ik->i", a, r, a) / 8.0

    def close(self) -> None:
        if self.client is not None:
            self.client.disconnect()
            self.client = None

    def _set(self, q) -> None:
        for j, v in zip(self.joints, q, strict=True):
            self.client.resetJointState(self.body, j, float(v))

    def fk(self, q) -> np.ndarray:
        """``T_base_tcp`` for joint angles ``q`` [dof]."""
        self._set(q)
        st = self.client.getLinkState(self.body, self.tcp, computeForwardKinematics=True)
        return pose_matrix(st[4], st[5])

    def ik(self, T_base_tcp: np.ndarray, q_seed) -> np.ndarray:
        """Joint angles reaching ``T_base_tcp`` from near ``q_seed``; ``UnreachableError`` if none is found.

        Tries pybullet's plain solver from the seed, then its null-space variant (joint limits, rest pose =
        seed) refined by plain rounds, then four restarts near the seed; a solution must lie within the joint
        limits.
        """
        target_pos = list(map(float, T_base_tcp[:3, 3]))
        target_orn = list(map(float, R_to_quat_xyzw(T_base_tcp[:3, :3])))
        lo, hi = self.limits.position_min_rad, self.limits.position_max_rad
        seed = np.clip(np.asarray(q_seed, dtype=np.float64), lo, hi)
        n_mov = len(self._movable)
        lower, upper, rest = np.full(n_mov, -10.0), np.full(n_mov, 10.0), np.zeros(n_mov)
        lower[self._arm_slots], upper[self._arm_slots], rest[self._arm_slots] = lo, hi, seed
        best_err = np.inf
        # Plain solver from the seed, the null-space variant, then a few deterministic restarts around the seed.
        rng = np.random.default_rng(0)
        attempts = [("plain", seed), ("nullspace", seed)]
        attempts += [("plain", np.clip(seed + rng.uniform(-0.6, 0.6, len(seed)), lo, hi)) for _ in range(4)]
        for strategy, start in attempts:
            q = start.copy()
            for k in range(6):
                self._set(q)
                kwargs = {}
                if strategy == "nullspace" and k == 0:
                    kwargs = dict(lowerLimits=lower.tolist(), upperLimits=upper.tolist(),
                                  jointRanges=(upper - lower).tolist(), restPoses=rest.tolist())
                sol = self.client.calculateInverseKinematics(self.body, self.tcp, target_pos, target_orn,
                                                             maxNumIterations=200, residualThreshold=1e-7,
                                                             **kwargs)
                q = np.asarray(sol, dtype=np.float64)[self._arm_slots]
                T = self.fk(q)
                pos_err = float(np.linalg.norm(T[:3, 3] - T_base_tcp[:3, 3]))
                rot_err = rotation_error_rad(T, T_base_tcp)
                inside = self.limits.contains(q)
                if inside:
                    best_err = min(best_err, pos_err + 0.1 * rot_err)
                if pos_err <= self.position_tol_m and rot_err <= self.rotation_tol_rad:
                    if inside:
                        return q
                    break
        p = ", ".join(f"{v:.3f}" for v in T_base_tcp[:3, 3])
        detail = f"best error {best_err * 1000:.1f} mm" if np.isfinite(best_err) else "joint limits"
        raise UnreachableError(f"No joint configuration reaches the tool pose at ({p}) m in the base frame "
                               f"({detail}).")
