"""Ruckig segments, chains, stops and the validator."""

import numpy as np
import pytest

from glassloc_ros.arm import FetchKinematics
from glassloc_ros.arm.trajectory import (
    JointTrajectory,
    PlanStatus,
    TrajectoryLimits,
    plan_chain,
    plan_segment,
    plan_stop,
    validate_trajectory,
)


@pytest.fixture(scope="module")
def limits():
    return TrajectoryLimits.fetch()


def test_random_segments_have_no_violations(limits):
    kin = FetchKinematics()
    rng = np.random.default_rng(1234)
    for _ in range(200):
        a, b = kin.random_configuration(rng), kin.random_configuration(rng)
        r = plan_segment(a, b, limits)
        assert r.success
        assert validate_trajectory(r.trajectory, limits).ok
        assert r.trajectory.duration == pytest.approx(r.ruckig_duration_s, abs=1e-12)
        np.testing.assert_allclose(r.trajectory.positions[-1], b)
        np.testing.assert_allclose(r.trajectory.positions[0], a, atol=1e-12)


def test_validator_catches_each_limit(limits):
    r = plan_segment(np.zeros(8), np.full(8, 0.3), limits)
    t = r.trajectory
    fast = JointTrajectory(t.times * 0.5, t.positions, t.velocities * 2, t.accelerations * 4)
    kinds = {v.kind for v in validate_trajectory(fast, limits, max_violations=10**6).violations}
    assert {"velocity", "acceleration", "mean velocity"} <= kinds
    jerky = JointTrajectory(t.times, t.positions, t.velocities, t.accelerations.copy())
    jerky.accelerations[10:, 1] = 0.9 * limits.acceleration[1]
    assert "jerk" in {v.kind for v in validate_trajectory(jerky, limits).violations}
    out = JointTrajectory(t.times, t.positions.copy(), t.velocities, t.accelerations)
    out.positions[-1, 0] = 0.5  # torso beyond 0.386 m
    assert "position" in {v.kind for v in validate_trajectory(out, limits).violations}
    back = JointTrajectory(t.times[::-1].copy(), t.positions, t.velocities, t.accelerations)
    assert validate_trajectory(back, limits).violations[0].kind == "time"


def test_goal_outside_limits_is_refused(limits):
    goal = np.zeros(8)
    goal[1] = 3.0  # shoulder pan beyond 1.6 rad
    r = plan_segment(np.zeros(8), goal, limits)
    assert r.status is PlanStatus.LIMITS and "shoulder_pan_joint" in r.reason


def test_chain_passes_waypoints(limits):
    W = np.array([np.zeros(8), np.full(8, 0.2), np.full(8, 0.1)])
    r = plan_chain(W, limits)
    assert r.success and validate_trajectory(r.trajectory, limits).ok
    for t_end, w in zip(r.trajectory.segment_ends, W[1:], strict=True):
        i = int(np.argmin(np.abs(r.trajectory.times - t_end)))
        np.testing.assert_allclose(r.trajectory.positions[i], w, atol=1e-9)


def test_stop_from_motion(limits):
    v = 0.8 * limits.velocity
    r = plan_stop(np.zeros(8), v, np.zeros(8), limits)
    assert r.success
    np.testing.assert_allclose(r.trajectory.velocities[-1], 0.0, atol=1e-9)
    assert validate_trajectory(r.trajectory, limits).ok
