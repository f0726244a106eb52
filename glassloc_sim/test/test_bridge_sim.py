"""The pybullet Fetch: FK agreement with Pinocchio, trajectory following, gripper, picks (ROS-free)."""

import numpy as np
import pytest

from glassloc_ros.arm import FetchKinematics
from glassloc_ros.arm.execution import ExecStatus, execute_plan
from glassloc_ros.arm.grasp_plan import GraspPlanner
from glassloc_ros.arm.trajectory import TrajectoryLimits, plan_segment, plan_stop
from glassloc_ros.arm.viewpoints import load_viewpoints
from glassloc_sim.bridge import FetchSim
from glassloc_sim.bridge.pick import ground_truth_grasp, in_tray, place_pose, run_pick, scene_obstacles
from glassloc_sim.bridge.robot import SimRobot
from glassloc_sim.glassware import make_object


@pytest.fixture(scope="module")
def kin():
    return FetchKinematics()


@pytest.fixture(scope="module")
def q_view(kin):
    r = kin.solve_ik(load_viewpoints()["left"], frame="lf_camera_optical", q_seed=np.zeros(8))
    assert r.success
    return r.q


def test_fk_agrees_with_pybullet(kin):
    rng = np.random.default_rng(1234)
    with FetchSim() as sim:
        Tbw = np.linalg.inv(sim.T_world_base)
        for _ in range(20):
            q = kin.random_configuration(rng)
            sim.set_arm_positions(q)
            for frame in ("grasp_link", "lf_camera_optical", "wrist_flex_link"):
                np.testing.assert_allclose(Tbw @ sim.link_pose(frame), kin.frame_pose(q, frame), atol=1e-5)


def test_follows_trajectory_and_publishes_state(q_view):
    limits = TrajectoryLimits.fetch()
    with FetchSim() as sim:
        sim.set_arm_positions(q_view)
        goal = np.clip(q_view + np.array([-0.1, 0.2, -0.1, 0.3, 0.2, -0.3, -0.2, 0.5]), limits.lower, limits.upper)
        traj = plan_segment(q_view, goal, limits).trajectory
        sim.follow(traj.times, traj.positions, traj.velocities)
        err = 0.0
        while sim.moving:
            sim.step()
            q_ref, _, _ = sim._traj.sample(sim.time_s) if sim._traj else (goal, None, None)
            err = max(err, float(np.max(np.abs(sim.arm_positions() - q_ref))))
        sim.step(48)
        assert err < 0.02  # tracking error while moving (rad / m)
        np.testing.assert_allclose(sim.arm_positions(), goal, atol=2e-3)
        names, pos, vel, eff = sim.joint_state()
        assert len(names) == len(pos) == len(vel) == len(eff) == 10


def test_stop_during_motion_halts_cleanly(q_view):
    limits = TrajectoryLimits.fetch()
    with FetchSim() as sim:
        sim.set_arm_positions(q_view)
        goal = q_view + 0.6 * np.sign(np.random.default_rng(1234).standard_normal(8)) * [0.2, 1, 1, 1, 1, 1, 1, 1]
        goal[0] = 0.1
        goal = np.clip(goal, limits.lower, limits.upper)
        traj = plan_segment(q_view, goal, limits).trajectory
        sim.follow(traj.times, traj.positions, traj.velocities)
        sim.step(int(0.4 * traj.duration / sim.dt))
        _, pos, vel, _ = sim.joint_state()
        assert np.max(np.abs(vel[:8])) > 0.05  # it is moving
        stop = plan_stop(pos[:8], vel[:8], np.zeros(8), limits).trajectory
        sim.follow(stop.times, stop.positions, stop.velocities)  # a new request replaces the old one
        sim.run_until_idle(5.0)
        sim.step(48)
        _, pos2, vel2, _ = sim.joint_state()
        assert np.max(np.abs(vel2[:8])) < 0.01
        assert np.max(np.abs(pos2[:8] - goal)) > 0.1  # it did not carry on to the old goal
        np.testing.assert_allclose(pos2[:8], stop.positions[-1], atol=5e-3)


def test_grasp_on_empty_air_reports_gripper_empty(kin, q_view):
    limits = TrajectoryLimits.fetch()
    with FetchSim() as sim:
        sim.set_arm_positions(q_view)
        kin.set_obstacles(scene_obstacles(sim))
        Tbw = np.linalg.inv(sim.T_world_base)
        T_obj = np.eye(4)
        T_obj[:3, 3] = (Tbw @ np.array([0.03, 0.02, 0.0, 1.0]))[:3]  # where a cup would be: nothing there
        G, width, _ = ground_truth_grasp("short_cup", T_obj)
        plan = GraspPlanner(kin, limits).plan_pick_place(
            sim.arm_positions(), G, place_pose(sim, G, T_obj), width_m=width
        )
        assert plan.success, plan.reason
        res = execute_plan(plan, SimRobot(sim), limits)
        assert res.status is ExecStatus.GRIPPER_EMPTY
        assert res.grasp_width_m < 0.004


@pytest.mark.parametrize("name", ["tall_cup", "spoon"])
def test_pick_onto_tray(kin, q_view, name):
    """The tall cup (pregrasp via a hover pose) and the spoon (tilted release near the tray's edge)."""
    obj = make_object(name)
    with FetchSim() as sim:
        sim.set_arm_positions(q_view)
        T = np.eye(4)
        T[:3, 3] = [0.03, 0.02, 0.0005 - obj.vertices[:, 2].min()]
        sim.add_object(f"{name}_1", name, T)
        sim.step(120)
        start = sim.object_poses()[f"{name}_1"][:3, 3].copy()
        out = run_pick(sim, f"{name}_1", kin=kin)
        assert out.success, out.reason
        end = sim.object_poses()[f"{name}_1"]
        assert np.linalg.norm(end[:2, 3] - start[:2]) > 0.2  # it really moved, onto the tray
        assert in_tray(sim, end)
        if name != "spoon":
            assert end[2, 2] > np.cos(np.radians(10))  # upright
        assert 10.0 < out.cycle_s < 45.0


@pytest.mark.e2e
def test_clutter_scene_e_object_by_object(kin, q_view):
    """The paper's fixed scene E (wine cup, tall cup, spoon) with ground-truth grasps, one pick at a time;
    release positions fill the tray far and lateral first (nearest-the-centre first placed 1/3)."""
    from pathlib import Path

    from glassloc_sim.bridge.pick import run_scene_picks
    from glassloc_sim.scenes import load_scene

    scene = load_scene(Path(__file__).resolve().parents[2] / "config" / "scenes" / "scene_e.yaml")
    with FetchSim(scene) as sim:
        sim.set_arm_positions(q_view)
        sim.step(240)
        results = run_scene_picks(sim, kin=kin)
        ok = [k for k, v in results.items() if v.success]
        assert len(ok) == 3, {k: v.reason[:200] for k, v in results.items()}
        for k in ok:
            assert in_tray(sim, sim.object_poses()[k])
