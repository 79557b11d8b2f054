"""Motion planning: Ruckig segments respect limits, reach their targets, contain no NaN; IK round-trips."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from lgdkit.errors import UnreachableError
from lgdkit.motion import JointLimits, JointTrajectory, plan_path, plan_segment, plan_stop

DOF = 7
LIMITS = JointLimits(
    position_min_rad=np.array([-2.9, -2.0, -2.9, -2.0, -2.9, -2.0, -3.0]),
    position_max_rad=np.array([2.9, 2.0, 2.9, 2.0, 2.9, 2.0, 3.0]),
    velocity_max_rad_s=np.array([1.0, 1.0, 1.2, 1.2, 1.5, 1.5, 2.0]),
    acceleration_max_rad_s2=np.array([3.0, 3.0, 3.5, 3.5, 4.0, 4.0, 5.0]),
    jerk_max_rad_s3=np.array([20.0, 20.0, 25.0, 25.0, 30.0, 30.0, 40.0]),
)
DT = 1 / 240


def _config(draw_fracs):
    fr = np.asarray(draw_fracs)
    return LIMITS.position_min_rad + fr * (LIMITS.position_max_rad - LIMITS.position_min_rad)


fractions = st.lists(st.floats(0.0, 1.0, allow_nan=False), min_size=DOF, max_size=DOF)


def _check(traj: JointTrajectory, limits: JointLimits):
    assert np.all(np.isfinite(traj.positions_rad))
    assert np.all(np.isfinite(traj.velocities_rad_s))
    assert np.all(np.isfinite(traj.accelerations_rad_s2))
    assert np.all(np.diff(traj.times_s) > 0)
    assert np.all(np.abs(traj.velocities_rad_s) <= limits.velocity_max_rad_s * (1 + 1e-6) + 1e-9)
    assert np.all(np.abs(traj.accelerations_rad_s2) <= limits.acceleration_max_rad_s2 * (1 + 1e-6) + 1e-9)
    assert np.all(traj.positions_rad >= limits.position_min_rad - 1e-9)
    assert np.all(traj.positions_rad <= limits.position_max_rad + 1e-9)
    # The sampled velocities are the derivative of the sampled positions (a consistent trajectory).
    fd = np.diff(traj.positions_rad, axis=0) / traj.dt_s
    mid = 0.5 * (traj.velocities_rad_s[1:] + traj.velocities_rad_s[:-1])
    assert np.allclose(fd[:-1], mid[:-1], atol=0.02)
    # Jerk: finite differences of acceleration stay within the limit (one tick of slack at the switch points).
    jerk = np.abs(np.diff(traj.accelerations_rad_s2[:-1], axis=0)) / traj.dt_s
    assert np.all(jerk <= limits.jerk_max_rad_s3 * (1 + 1e-3) + 1e-6)


@settings(max_examples=60, deadline=None)
@given(fractions, fractions, st.floats(0.1, 1.0))
def test_segment_respects_limits_and_reaches_target(a, b, scale):
    q0, q1 = _config(a), _config(b)
    traj = plan_segment(q0, q1, LIMITS, DT, speed_scale=scale)
    _check(traj, LIMITS.scaled(scale))
    assert np.allclose(traj.positions_rad[0], q0, atol=1e-12)
    assert np.allclose(traj.final_position, q1, atol=1e-9)
    assert np.allclose(traj.velocities_rad_s[-1], 0.0, atol=1e-9)
    # Phase synchronisation: the path is the straight line in joint space.
    d = q1 - q0
    if np.linalg.norm(d) > 1e-6:
        rel = traj.positions_rad - q0
        along = rel @ d / (d @ d)
        assert np.allclose(rel, np.outer(along, d), atol=1e-6)


@settings(max_examples=25, deadline=None)
@given(st.lists(fractions, min_size=2, max_size=5))
def test_chained_path_passes_every_waypoint(fracs):
    wps = np.array([_config(f) for f in fracs])
    traj = plan_path(wps, LIMITS, DT)
    _check(traj, LIMITS)
    assert np.allclose(traj.final_position, wps[-1], atol=1e-9)
    for w in wps:
        assert np.min(np.linalg.norm(traj.positions_rad - w, axis=1)) < 1e-9


@settings(max_examples=30, deadline=None)
@given(fractions, st.lists(st.floats(-1.0, 1.0), min_size=DOF, max_size=DOF))
def test_stop_comes_to_rest(a, vfrac):
    q = _config(a) * 0.5
    dq = np.asarray(vfrac) * LIMITS.velocity_max_rad_s
    traj = plan_stop(q, dq, np.zeros(DOF), LIMITS, DT)
    assert np.all(np.isfinite(traj.positions_rad))
    assert np.allclose(traj.velocities_rad_s[-1], 0.0, atol=1e-9)
    assert np.all(np.abs(traj.accelerations_rad_s2) <= LIMITS.acceleration_max_rad_s2 * (1 + 1e-6))


def test_goal_outside_limits_is_unreachable():
    q0 = np.zeros(DOF)
    q1 = np.zeros(DOF)
    q1[1] = 2.5
    with pytest.raises(UnreachableError, match="outside the joint position limits"):
        plan_segment(q0, q1, LIMITS, DT)


def test_ik_round_trip_on_profile_robot():
    from lgdkit.backends.config import load_profile

    prof = load_profile("iiwa_2f85_sim")
    kin = prof.kinematics()
    try:
        rng = np.random.default_rng(0)
        home = np.asarray(prof.arm.home_rad)
        for _ in range(5):
            lim = prof.joint_limits()
            q = np.clip(home + rng.uniform(-0.3, 0.3, DOF), lim.position_min_rad, lim.position_max_rad)
            T = kin.fk(q)
            q_ik = kin.ik(T, home)
            assert np.allclose(kin.fk(q_ik)[:3, 3], T[:3, 3], atol=1e-3)
        far = kin.fk(home)
        far[:3, 3] = [3.0, 0.0, 0.5]
        with pytest.raises(UnreachableError, match="No joint configuration"):
            kin.ik(far, home)
    finally:
        kin.close()


@pytest.fixture(scope="module")
def profile_kinematics():
    from lgdkit.backends.config import load_profile

    prof = load_profile("iiwa_2f85_sim")
    kin = prof.kinematics()
    yield prof, kin
    kin.close()


@settings(max_examples=150, deadline=None)
@given(fractions, st.lists(st.floats(-1.0, 1.0, allow_nan=False), min_size=DOF, max_size=DOF),
       st.sampled_from([0.002, 0.01, 0.05, 0.3]))
def test_chord_deviation_bound_holds(profile_kinematics, fracs, direction, scale):
    """The bound the workspace check relies on: between two configurations, along the straight joint-space
    line, the tool never strays from the straight segment between its end positions by more than the bound
    (measured on 65 points of the motion, at random configurations and steps up to 0.3 rad per joint)."""
    prof, kin = profile_kinematics
    lim = prof.joint_limits()
    q0 = lim.position_min_rad + np.asarray(fracs) * (lim.position_max_rad - lim.position_min_rad)
    dq = np.asarray(direction) * scale
    s = np.linspace(0.0, 1.0, 65)
    P = kin.tcp_positions(q0 + s[:, None] * dq)
    chord = P[0] + s[:, None] * (P[-1] - P[0])
    bound = kin.chord_deviation_bound_m(dq[None])[0]
    # pybullet reports link positions in single precision (steps of 2^-27 m near 1 m): allow 0.2 um for that.
    assert np.max(np.linalg.norm(P - chord, axis=1)) <= bound + 2e-7
    assert np.allclose(P[0], kin.fk(q0)[:3, 3])
