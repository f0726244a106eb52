"""Carried-object collision model, tray place candidates (turned and tilted) and free moves around an obstacle
(ROS-free)."""

import numpy as np
import pytest

from glassloc_ros.arm import ArmInputError, FetchKinematics, Obstacle
from glassloc_ros.arm.grasp_plan import GraspPlanner
from glassloc_ros.arm.place import PLACE_YAWS_DEG, release_yaws, ring_points, tray_place_candidates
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
    # names end as given: the executor leaves a shape it starts in by name ("placed_0", "column_0" once came
    # back as "placed", "column": the suffix Pinocchio puts on the robot's link geometries was cut from all)
    kin.set_obstacles([Obstacle("column_0", "box", (0.6, 1.0, 0.08), table)])
    kin.attach(Obstacle("carried_column_0", "cylinder", (0.03, 0.14), cup))
    hits = {name for pair in kin.collisions(q) for name in pair}
    assert {"obstacle:column_0", "attached:carried_column_0"} <= hits, hits
    assert not {h for h in hits if h.endswith("_0") and not h.startswith(("obstacle:", "attached:"))}, hits
    kin.attach(None)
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


def test_a_finer_place_step_adds_release_positions_and_keeps_the_coarse_ones():
    tray = np.eye(4)
    tray[:3, 3] = [1.04, 0.0, 0.73]
    G = _side_grasp(0.7, 0.0, 0.80)
    pts = ring_points(0.04, 0.07) @ G[:3, :3]
    coarse = {tuple(np.round(P[:2, 3], 4)) for P in tray_place_candidates(G, tray, (0.25, 0.35, 0.04), pts)}
    fine = {tuple(np.round(P[:2, 3], 4)) for P in tray_place_candidates(G, tray, (0.25, 0.35, 0.04), pts, step_m=0.02)}
    assert len(coarse) >= 4 and coarse < fine and len(fine) >= 2 * len(coarse)
    with pytest.raises(ArmInputError):
        tray_place_candidates(G, tray, (0.25, 0.35, 0.04), pts, step_m=0.0)


def _rz(deg):
    c, s = np.cos(np.radians(deg)), np.sin(np.radians(deg))
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _yaw_of(R, G):
    """Turn about base z that takes orientation G to R (degrees), asserting R is such a turn."""
    D = R @ G.T
    np.testing.assert_allclose(D[:, 2], [0.0, 0.0, 1.0], atol=1e-12)
    return float(np.degrees(np.arctan2(D[1, 0], D[0, 0])))


def _tray():
    T = np.eye(4)
    T[:3, 3] = [1.04, 0.0, 0.73]
    return T, (0.25, 0.35, 0.04)  # inner walls (with the 2 cm margin): |x - 1.04| <= 0.099, |y| <= 0.149


def test_turned_candidates_turn_the_held_object_about_the_vertical():
    tray, size = _tray()
    G = _side_grasp(0.7, 0.0, 0.80)
    # a cup held off-centre (its axis 3 cm beyond the grasp origin): a turn swings it about the grasp origin
    cup_base = ring_points(0.035, 0.07) + np.array([0.03, 0.0, 0.0])
    pts = cup_base @ G[:3, :3]  # base-aligned offsets -> grasp_link
    plain = tray_place_candidates(G, tray, size, pts)
    turned = tray_place_candidates(G, tray, size, pts, yaws_deg=(0.0, 90.0, -45.0, 360.0))
    assert plain and len(turned) > len(plain)
    assert all(
        np.array_equal(a, b) for a, b in zip(plain, turned[: len(plain)], strict=True)
    )  # yaw 0 first, bit-identical
    assert len(turned) == len(tray_place_candidates(G, tray, size, pts, yaws_deg=(0.0, 90.0, -45.0)))  # 360 = 0
    yaws = []
    for P in turned:
        R = P[:3, :3]
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        assert np.isclose(np.linalg.det(R), 1.0)
        yaws.append(round(_yaw_of(R, G[:3, :3]), 9))
        world = pts @ R.T + P[:3, 3]  # the held cup's points where it is released (base_link)
        assert np.isclose(world[:, 2].min(), 0.73 + 0.006 + 0.01)
        assert np.all(np.abs(world[:, 0] - 1.04) <= 0.099 + 1e-9) and np.all(np.abs(world[:, 1]) <= 0.149 + 1e-9)
    assert yaws == sorted(yaws, key=[0.0, 90.0, -45.0].index)  # yaw-major, in the order given
    assert set(yaws) == {0.0, 90.0, -45.0}
    # turned 90 degrees the cup's axis is 3 cm to the left of the grasp origin, not beyond it
    P90 = turned[yaws.index(90.0)]
    np.testing.assert_allclose((cup_base @ _rz(90).T + P90[:3, 3])[:, :2].mean(axis=0), P90[:2, 3] + [0, 0.03])
    # the footprint check uses the turned points: a 22 cm rod along x fits the tray only turned along its 35 cm
    rod = np.array([[x, y, z] for x in (-0.11, 0.11) for y in (-0.015, 0.015) for z in (-0.02, 0.0)]) @ G[:3, :3]
    assert tray_place_candidates(G, tray, size, rod) == []
    along = tray_place_candidates(G, tray, size, rod, yaws_deg=(0.0, 90.0))
    assert along and all(np.isclose(_yaw_of(P[:3, :3], G[:3, :3]), 90.0) for P in along)
    with pytest.raises(ArmInputError):
        tray_place_candidates(G, tray, size, pts, yaws_deg=(0.0, float("nan")))


def test_turns_apply_before_tilts():
    """Held from above, a turn rolls the hand about its (vertical) approach; the tilt still tips it away."""
    tray, size = _tray()
    top = np.eye(4)
    top[:3, 0] = [0, 0, -1.0]
    top[:3, 2] = [1.0, 0, 0]
    top[:3, 1] = np.cross(top[:3, 2], top[:3, 0])
    top[:3, 3] = [0.7, 0, 0.76]
    pts = ring_points(0.02, 0.01) @ top[:3, :3]  # an upright cylinder under the pads, in grasp_link
    plain = tray_place_candidates(top, tray, size, pts, tilts_deg=(0.0, 45.0))
    both = tray_place_candidates(top, tray, size, pts, tilts_deg=(0.0, 45.0), yaws_deg=(0.0, 90.0))
    assert all(np.array_equal(a, b) for a, b in zip(plain, both[: len(plain)], strict=True))
    rest = both[len(plain) :]
    assert len(rest) == len(plain)  # a round object: the turn changes no footprint
    c = np.cos(np.pi / 4)
    tilt = np.array([[c, 0.0, -c], [0.0, 1.0, 0.0], [c, 0.0, c]])  # 45 degrees about base -y (across the tray)
    for P in rest:
        R = P[:3, :3]
        upright, tipped = np.allclose(R, _rz(90) @ top[:3, :3]), np.allclose(R, tilt @ _rz(90) @ top[:3, :3])
        assert upright or tipped
        if tipped:
            assert R[0, 0] > 0.6  # the approach tips forward, away from the robot, as without the turn


def _heading_grasp(az_deg, el_deg=0.0):
    a, e = np.radians(az_deg), np.radians(el_deg)
    G = np.eye(4)
    G[:3, 0] = [np.cos(e) * np.cos(a), np.cos(e) * np.sin(a), np.sin(e)]
    G[:3, 2] = [-np.sin(a), np.cos(a), 0.0]
    G[:3, 1] = np.cross(G[:3, 2], G[:3, 0])
    G[:3, 3] = [0.7, 0.0, 0.8]
    return G


def test_release_yaws_turn_the_hand_to_point_away_from_the_robot():
    tray, _ = _tray()
    assert release_yaws(_heading_grasp(0.0), tray) == (0.0, 45.0, -45.0, 90.0, -90.0)
    # approaching to the right (across the robot): a quarter turn left points it at the tray; none points it back
    assert release_yaws(_heading_grasp(-90.0, -30.0), tray) == (0.0, 90.0, 45.0, 135.0, 180.0)
    assert release_yaws(_heading_grasp(-90.0), tray, max_heading_deg=0.0) == (0.0, 90.0)
    assert release_yaws(_heading_grasp(-90.0), tray, (0.0, 30.0, 100.0)) == (0.0, 100.0, 30.0)
    # a tray on the robot's left: the same grasp turns half round
    left = tray.copy()
    left[:3, 3] = [0.0, 0.9, 0.73]
    assert release_yaws(_heading_grasp(-90.0), left)[:2] == (0.0, 180.0)
    # straight down: no heading, every turn in the order given
    assert release_yaws(_heading_grasp(0.0, -85.0), tray) == PLACE_YAWS_DEG
    with pytest.raises(ArmInputError):
        release_yaws(_heading_grasp(0.0), tray, max_heading_deg=-1.0)
    with pytest.raises(ArmInputError):
        release_yaws(_heading_grasp(0.0), tray, (0.0, float("inf")))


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
