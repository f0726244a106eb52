"""The pybullet Fetch's stop (an empty trajectory on the bridge): jerk-limited, from the state the arm is in when the
stop is applied, then a hold where it ends (ROS-free)."""

import numpy as np
import pytest

from glassloc_ros.arm import FetchKinematics
from glassloc_ros.arm.trajectory import TrajectoryLimits, plan_segment
from glassloc_ros.arm.viewpoints import load_viewpoints
from glassloc_sim.bridge import FetchSim


@pytest.fixture(scope="module")
def move():
    """The left -> right viewpoint move at full speed (the fastest joint reaches 1.2 rad/s)."""
    kin, vp = FetchKinematics(), load_viewpoints()
    q_left = kin.solve_ik(vp["left"], frame="lf_camera_optical", q_seed=np.zeros(8)).q
    q_right = kin.solve_ik(vp["right"], frame="lf_camera_optical", q_seed=q_left).q
    return q_left, plan_segment(q_left, q_right, TrajectoryLimits.fetch(velocity_scale=1.0)).trajectory


@pytest.mark.parametrize("fraction", [0.02, 0.15, 0.5])  # just started, accelerating, near full speed
def test_stop_brakes_from_the_measured_state_and_holds_where_it_ends(move, fraction):
    q_left, traj = move
    with FetchSim() as sim:
        sim.set_arm_positions(q_left)
        sim.step(24)
        sim.follow(traj.times, traj.positions, traj.velocities)
        sim.step(max(1, int(fraction * traj.duration / sim.dt)))
        v0 = sim.joint_state()[2][:8]
        sim.stop()
        v = []
        for _ in range(480):  # 2 s: a stop from full speed takes under 2 s
            sim.step()
            v.append(sim.joint_state()[2][:8])
        v = np.array(v)
        assert not sim.moving
        moving = np.abs(v0) > 0.01
        # Every joint slows down from the speed it had: no pull-back (reversal), no speed-up.
        assert (-(np.sign(v0) * v)[:, moving]).max(initial=0.0) < 0.01
        assert (np.abs(v) - np.abs(v0)).max() < 0.01
        # Jerk-limited: over any 25 ms (6 steps), no joint brakes harder than the stop's acceleration limit (+25%
        # for the position control's ripple); an instant hold brakes at 4-30 times the limit.
        vv = np.vstack([v0, v])
        a = np.abs(vv[6:] - vv[:-6]).max(axis=0) / (6 * sim.dt)
        assert np.all(a < 1.25 * sim.stop_limits.acceleration + 0.1), a
        # Then it holds where the stop ended, still.
        q_end = sim.arm_positions()
        sim.step(120)
        assert np.max(np.abs(sim.joint_state()[2][:8])) < 0.005
        np.testing.assert_allclose(sim.arm_positions(), q_end, atol=2e-3)


def test_stop_of_an_arm_at_rest_keeps_its_hold(move):
    q_left, _ = move
    with FetchSim() as sim:
        sim.set_arm_positions(q_left)
        sim.step(48)
        q = sim.arm_positions()
        sim.stop()
        assert not sim.moving
        sim.step(120)
        np.testing.assert_allclose(sim.arm_positions(), q, atol=1e-4)
