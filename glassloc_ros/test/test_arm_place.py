"""Carried-object collision model, tray place candidates and free moves around an obstacle (ROS-free)."""

import numpy as np
import pytest

from glassloc_ros.arm import ArmInputError, FetchKinematics, Obstacle
from glassloc_ros.arm.grasp_plan import GraspPlanner
from glassloc_ros.arm.place import ring_points, tray_place_candidates
from glassloc_ros.arm.trajectory import TrajectoryLimits


@pytest.fixture(scope="module")
def kin():
    return FetchKinematics()


def _side_grasp(x, y, z):
    G = np.eye(4)
    G[:3, 0] = [1.0, 0.0, 0.0]
    G[:3, 2] = [0.0, 1.0, 0.0]
    G[:3, 1] = np.cross(G[:3, 2], G[:3, 0])
    G[:3, 3] = [x, y, z]
    return G


def test_attached_object_collides_with_table_and_detaches(kin):
    q = kin.solve_ik(_side_grasp(0.7, 0.0, 0.95), q_seed=np.zeros(8)).q
    T = kin.frame_pose(q)
    table = np.eye(4)
    table[:3, 3] = [0.7, 0.0, T[2, 3] - 0.10]  # slab top 6 cm below the pads
    kin.set_obstacles([Obstacle("table", "box", (0.6, 1.0, 0.08), table)])
    assert not kin.collisions(q)  # the hand alone is 6 cm above the slab top
    cup = np.eye(4)  # in grasp_link, centred at the pads; its axis (z) vertical: a 14 cm cup reaches 7 cm down
    cup[:3, :3] = T[:3, :3].T
    kin.attach(Obstacle("cup", "cylinder", (0.03, 0.14), cup))
    hits = kin.collisions(q)
    assert ("attached:cup", "obstacle:table") in hits or ("obstacle:table", "attached:cup") in hits
    kin.attach(None)
    assert not kin.collisions(q)
    kin.set_obstacles([])


def test_place_candidates_fit_the_tray_and_sit_on_its_floor():
    tray = np.eye(4)
    tray[:3, 3] = [1.04, 0.0, 0.73]
    G = _side_grasp(0.7, 0.0, 0.80)
    pts_base = ring_points(0.04, 0.07)  # a cup: 4 cm radius, bottom 7 cm under the grasp
    cands = tray_place_candidates(G, tray, (0.25, 0.35, 0.04), pts_base @ G[:3, :3], drop_m=0.01)
    assert cands and np.allclose(cands[0][:2, 3], [1.04, 0.0])  # centre first
    for P in cands:
        world = pts_base @ G[:3, :3] @ P[:3, :3].T + P[:3, 3]
        assert np.isclose(world[:, 2].min(), 0.73 + 0.006 + 0.01)
        assert np.all(np.abs(world[:, 0] - 1.04) <= 0.125 - 0.006 - 0.02 + 1e-9)
        assert np.all(np.abs(world[:, 1]) <= 0.175 - 0.006 - 0.02 + 1e-9)
        assert P[0, 3] <= 1.04 + 1e-9  # never farther than the centre
    # tilted releases tip the approach away from the robot
    top = np.eye(4)
    top[:3, 0] = [0, 0, -1.0]
    top[:3, 2] = [1.0, 0, 0]
    top[:3, 1] = np.cross(top[:3, 2], top[:3, 0])
    top[:3, 3] = [0.7, 0, 0.76]
    tilted = tray_place_candidates(top, tray, (0.25, 0.35, 0.04), ring_points(0.02, 0.01), tilts_deg=(45.0,))
    assert tilted and tilted[0][0, 0] > 0.6  # approach x component: forward
    with pytest.raises(ArmInputError):
        tray_place_candidates(G, tray, (0.25, 0.35, 0.04), np.zeros((0, 3)))
    assert tray_place_candidates(G, tray, (0.25, 0.35, 0.04), ring_points(0.3, 0.05) @ G[:3, :3]) == []


def test_free_move_goes_around_an_obstacle(kin):
    """A box between start and goal makes the direct joint move collide; the planned move avoids it."""
    limits = TrajectoryLimits.fetch()
    planner = GraspPlanner(kin, limits)
    q0 = kin.solve_ik(_side_grasp(0.65, 0.25, 0.85), q_seed=np.zeros(8)).q
    G1 = _side_grasp(0.65, -0.25, 0.85)
    q1 = kin.solve_ik(G1, q_seed=q0).q
    wall = np.eye(4)
    wall[:3, 3] = [0.70, 0.0, 0.80]
    kin.set_obstacles([Obstacle("wall", "box", (0.3, 0.04, 0.16), wall)])
    try:
        from glassloc_ros.arm.trajectory import plan_chain

        direct = plan_chain([q0, q1], limits).trajectory
        assert any(kin.in_collision(q) for q in direct.positions[::4])  # the obstacle is in the way
        stage, q_end, fail = planner.move_to("move", q0, G1, frame="grasp_link", finger=0.04)
        assert fail is None, fail.reason
        assert not any(kin.in_collision(q, finger=0.04) for q in stage.trajectory.positions[::2])
        np.testing.assert_allclose(kin.frame_pose(q_end)[:3, 3], G1[:3, 3], atol=1e-3)
    finally:
        kin.set_obstacles([])
