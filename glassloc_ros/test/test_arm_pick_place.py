"""The shared pick-and-place planning path (arm.pick_place) and the executor's marker conversion (ROS-free core;
the conversion uses only message classes, no middleware)."""

import math

import numpy as np
import pytest

from glassloc_ros.arm import ArmInputError, FetchKinematics, Obstacle
from glassloc_ros.arm.grasp_plan import GraspPlanner
from glassloc_ros.arm.kinematics import PlanningCanceledError
from glassloc_ros.arm.pick_place import (
    FLAT_PLACE_YAWS_DEG,
    PickScene,
    TrayModel,
    find_target,
    place_yaws,
    plan_tray_pick,
    releases_clear_of,
    shape_points,
    unknown_object,
    vertical_extent,
)
from glassloc_ros.arm.place import tray_place_candidates
from glassloc_ros.arm.trajectory import TrajectoryLimits
from glassloc_ros.world import load_world

TABLE_TOP = 0.73


def _cylinder(name, x, y, r, h):
    T = np.eye(4)
    T[:3, 3] = [x, y, TABLE_TOP + h / 2]
    return Obstacle(name, "cylinder", (r, h), T)


def _side_grasp(x, y, z, pitch_deg=0.0):
    G = np.eye(4)
    a = np.radians(pitch_deg)
    G[:3, 0] = [np.cos(a), 0.0, -np.sin(a)]
    G[:3, 2] = [0.0, 1.0, 0.0]
    G[:3, 1] = np.cross(G[:3, 2], G[:3, 0])
    G[:3, 3] = [x, y, z]
    return G


def _scene(objects=None):
    table_T = np.eye(4)
    table_T[:3, 3] = [0.72, 0.0, TABLE_TOP - 0.015]
    tray_T = np.eye(4)
    tray_T[:3, 3] = [1.04, 0.0, TABLE_TOP]
    return PickScene([Obstacle("table", "box", (0.8, 1.2, 0.03), table_T)], TrayModel(tray_T), TABLE_TOP, objects or {})


def test_tray_model_boxes_bound_the_tray_and_reject_bad_sizes():
    tray = _scene().tray
    pts = np.concatenate([shape_points(b) for b in tray.boxes()])
    np.testing.assert_allclose(pts.min(axis=0), [1.04 - 0.125, -0.175, TABLE_TOP], atol=1e-9)
    np.testing.assert_allclose(pts.max(axis=0), [1.04 + 0.125, 0.175, TABLE_TOP + 0.04], atol=1e-9)
    assert tray.contains([1.04, 0.1, TABLE_TOP + 0.01]) and not tray.contains([1.2, 0.0, TABLE_TOP + 0.01])
    with pytest.raises(ArmInputError):
        TrayModel(np.eye(4), (0.01, 0.3, 0.04))


def test_find_target_and_unknown_object():
    objs = {"a": _cylinder("a", 0.70, 0.00, 0.035, 0.10), "b": _cylinder("b", 0.70, 0.15, 0.04, 0.20)}
    assert find_target(objs, _side_grasp(0.68, 0.0, TABLE_TOP + 0.06)) == "a"  # pads inside a
    assert find_target(objs, _side_grasp(0.64, 0.15, TABLE_TOP + 0.12)) == "b"  # 2 cm in front of b
    assert find_target(objs, _side_grasp(0.60, -0.2, TABLE_TOP + 0.06)) is None  # empty air
    u = unknown_object(_side_grasp(0.6, -0.2, TABLE_TOP + 0.06), 0.07, TABLE_TOP, above_m=0.02)
    lo, hi = vertical_extent(u)
    assert u.kind == "cylinder" and u.size[0] == pytest.approx(0.035)
    assert lo == pytest.approx(TABLE_TOP) and hi == pytest.approx(TABLE_TOP + 0.08)


def test_pack_order_fills_far_lateral_positions_first():
    G = _side_grasp(0.7, 0.0, TABLE_TOP + 0.05)
    pts = shape_points(_cylinder("c", 0.7, 0.0, 0.03, 0.08))
    pts_g = (pts - G[:3, 3]) @ G[:3, :3]  # into grasp_link
    tray = _scene().tray
    centre = tray_place_candidates(G, tray.T_base_tray, tray.size, pts_g)
    pack = tray_place_candidates(G, tray.T_base_tray, tray.size, pts_g, pack=True)
    key = lambda T: tuple(np.round(T[:3, 3], 6))  # noqa: E731
    assert sorted(map(key, centre)) == sorted(map(key, pack))  # same set, another order
    np.testing.assert_allclose(centre[0][:2, 3], [1.04, 0.0], atol=1e-9)  # centre first
    assert abs(pack[0][1, 3]) > 0.05 and pack[0][0, 3] >= pack[-1][0, 3]  # lateral and far first


@pytest.fixture(scope="module")
def planner():
    return GraspPlanner(FetchKinematics(), TrajectoryLimits.fetch())


def test_plan_tray_pick_carries_the_target_and_avoids_the_others(planner):
    q0 = planner.kin.solve_ik(_side_grasp(0.6, 0.0, 1.0), q_seed=np.zeros(8)).q
    cup = _cylinder("cup", 0.76, -0.03, 0.035, 0.10)
    G = _side_grasp(0.74, -0.03, TABLE_TOP + 0.06, pitch_deg=15.0)  # like the ground-truth grasps
    pp = plan_tray_pick(planner, q0, G, 0.07, _scene({"cup": cup}))
    assert pp.success, pp.plan.reason
    assert pp.target_key == "cup" and not pp.flat and pp.n_places > 0
    assert planner.kin.obstacles == [] and planner.kin.attached is None  # the planner's scene is restored
    # released in the tray with the held cup's bottom 1 cm above the floor (the grasp is 6 cm above its bottom)
    place = next(s for s in pp.plan.stages if s.name == "place").trajectory.positions[-1]
    T_rel = planner.kin.frame_pose(place)
    assert _scene().tray.contains(T_rel[:3, 3], above_floor_m=0.1)
    assert T_rel[2, 3] == pytest.approx(TABLE_TOP + 0.006 + 0.01 + 0.06, abs=0.005)
    # where it was released: the cup's shape carried there, standing in the tray; a second cup goes elsewhere
    (placed,) = pp.released(planner.kin, G, "placed_0")
    assert placed.kind == "cylinder" and placed.size == cup.size
    assert _scene().tray.contains(placed.T_base_obj[:3, 3], above_floor_m=0.1) and placed.T_base_obj[2, 2] > 0.99
    again = plan_tray_pick(planner, q0, G, 0.07, _scene({"cup": cup, "placed_0": placed}))
    assert again.success and again.target_key == "cup", again.plan.reason
    (second,) = again.released(planner.kin, G, "placed_1")
    gap = np.linalg.norm(second.T_base_obj[:2, 3] - placed.T_base_obj[:2, 3])
    assert gap >= 2 * cup.size[0] - 1e-6, gap  # not onto the first
    # the releases left out before planning overlap the first cup: each one, planned on its own, collides there
    tray = _scene().tray
    pts_g = (shape_points(cup) - G[:3, 3]) @ G[:3, :3]
    every = tray_place_candidates(G, tray.T_base_tray, tray.size, pts_g, wall_m=tray.wall_m, pack=True)
    kept = releases_clear_of(every, G, cup, [placed])
    dropped = [P for P in every if not any(P is K for K in kept)]
    assert kept and dropped and len(kept) + len(dropped) == len(every)
    assert releases_clear_of(every, G, cup, []) == every
    for P in dropped[:: max(1, len(dropped) // 4)]:
        alone = plan_tray_pick(planner, q0, G, 0.07, _scene({"cup": cup, "placed_0": placed}), place=P)
        assert not alone.success and "attached:carried_cup-obstacle:placed" in alone.plan.reason, alone.plan.reason
    full = {
        "cup": cup,
        **{
            f"p{i}": _cylinder(f"p{i}", x, y, 0.06, 0.1)
            for i, (x, y) in enumerate([(0.99, -0.09), (0.99, 0.09), (1.09, -0.09), (1.09, 0.09), (1.04, 0.0)])
        },
    }
    none = plan_tray_pick(planner, q0, G, 0.07, _scene(full))  # a tray already full: refused before any IK
    assert not none.success and "overlap an object already there" in none.plan.reason, none.plan.reason
    # a shelf 6 cm above the grasp, over the whole reach: no lift can clear it, and the failure names it
    shelf_T = np.eye(4)
    shelf_T[:3, 3] = [0.72, 0.0, TABLE_TOP + 0.13]
    shelf = Obstacle("shelf", "box", (0.4, 0.8, 0.02), shelf_T)
    blocked = plan_tray_pick(planner, q0, G, 0.07, _scene({"cup": cup, "shelf": shelf}))
    assert not blocked.success and blocked.target_key == "cup"
    assert "shelf" in blocked.plan.reason, blocked.plan.reason


def _heading_grasp(x, y, z, az_deg):
    """Horizontal approach at azimuth ``az_deg`` (base_link, 0 = straight ahead), fingers closing horizontally."""
    a = np.radians(az_deg)
    G = np.eye(4)
    G[:3, 0] = [np.cos(a), np.sin(a), 0.0]
    G[:3, 2] = [-np.sin(a), np.cos(a), 0.0]
    G[:3, 1] = np.cross(G[:3, 2], G[:3, 0])
    G[:3, 3] = [x, y, z]
    return G


def test_plan_tray_pick_turns_the_release_when_the_grasp_heading_cannot_reach_the_tray(planner):
    """A side grasp approaching the cup 45 degrees across the robot (the detector's grasps come from any side)
    picks fine, but the Fetch reaches the tray 1.04 m out only with the hand pointing within about 30 degrees of
    straight ahead: every release with the grasp's heading fails; turned about the vertical, one plans."""
    kin = planner.kin
    q0 = kin.solve_ik(_side_grasp(0.6, 0.0, 1.0), q_seed=np.zeros(8)).q
    cup = _cylinder("cup", 0.72, 0.0, 0.035, 0.10)
    G = _heading_grasp(0.72 - 0.02 * np.cos(np.pi / 4), 0.02 * np.sin(np.pi / 4), TABLE_TOP + 0.06, -45.0)
    scene = _scene({"cup": cup})
    fixed = plan_tray_pick(planner, q0, G, 0.07, scene, place_yaws_deg=(0.0,))
    assert not fixed.success and fixed.plan.failed_stage == "place", fixed.plan.reason
    assert f"all {fixed.n_places} place poses failed" in fixed.plan.reason
    pp = plan_tray_pick(planner, q0, G, 0.07, scene)
    assert pp.success, pp.plan.reason
    assert pp.n_places > fixed.n_places and pp.target_key == "cup"
    stages = {s.name: s for s in pp.plan.stages}
    T_held = kin.frame_pose(stages["approach"].trajectory.positions[-1])  # the grasp as executed (or flipped)
    T_rel = kin.frame_pose(stages["place"].trajectory.positions[-1])
    D = T_rel[:3, :3] @ T_held[:3, :3].T  # grasp -> release: a turn about base z only
    np.testing.assert_allclose(D[:, 2], [0.0, 0.0, 1.0], atol=2e-3)
    turn = np.degrees(np.arctan2(D[1, 0], D[0, 0]))
    assert 40.0 < turn < 50.0  # the grasp's heading (-45) turned straight ahead, the first turn tried
    assert abs(np.degrees(np.arctan2(T_rel[1, 0], T_rel[0, 0]))) < 5.0
    # the carried cup, turned with the hand, is inside the tray's inner walls with its bottom 1 cm above the floor
    cup_rel = shape_points(cup) @ (T_rel @ np.linalg.inv(T_held))[:3, :3].T + (T_rel @ np.linalg.inv(T_held))[:3, 3]
    assert np.all(np.abs(cup_rel[:, 0] - 1.04) <= 0.125 - 0.006 + 1e-3)
    assert np.all(np.abs(cup_rel[:, 1]) <= 0.175 - 0.006 + 1e-3)
    assert cup_rel[:, 2].min() == pytest.approx(TABLE_TOP + 0.006 + 0.01, abs=3e-3)


def test_place_yaws_for_upright_and_flat_objects():
    tray = _scene().tray.T_base_tray
    side = _heading_grasp(0.7, 0.0, TABLE_TOP + 0.06, -45.0)
    assert place_yaws(side, tray, flat=False) == (0.0, 45.0, 90.0, -45.0, 135.0)  # never pointing back
    top = np.eye(4)
    top[:3, 0] = [0.0, 0.0, -1.0]
    top[:3, 2] = [0.0, 1.0, 0.0]
    top[:3, 1] = np.cross(top[:3, 2], top[:3, 0])
    assert place_yaws(top, tray, flat=True) == FLAT_PLACE_YAWS_DEG  # held from above: every turn, in order


def test_plan_tray_pick_failures_are_values(planner):
    q0 = np.zeros(8)
    huge = _cylinder("vase", 0.72, 0.0, 0.2, 0.1)  # wider than the tray
    pp = plan_tray_pick(planner, q0, _side_grasp(0.70, 0.0, TABLE_TOP + 0.05), 0.06, _scene({"vase": huge}))
    assert not pp.success and "does not fit" in pp.plan.reason
    with pytest.raises(ArmInputError):
        plan_tray_pick(planner, q0, _side_grasp(0.7, 0, 0.8), 0.06, _scene(), target_key="nothing")


def test_markers_to_objects_reads_the_bridge_format():
    from visualization_msgs.msg import Marker, MarkerArray

    from glassloc_ros.nodes.arm_conversions import markers_to_objects
    from glassloc_ros.nodes.conversions import matrix_to_pose

    T_world_base = load_world().T_world_base
    cyl_world = np.eye(4)
    cyl_world[:3, 3] = [0.03, 0.02, 0.05]
    arr = MarkerArray()
    for ns, id_, type_, T, scale in [
        ("base_link", 0, Marker.ARROW, T_world_base, (0.2, 0.02, 0.02)),
        ("cup_1", 0, Marker.ARROW, cyl_world, (0.05, 0.005, 0.005)),
        ("cup_1", 1, Marker.CYLINDER, cyl_world, (0.08, 0.08, 0.1)),
        ("spoon_2", 1, Marker.CUBE, cyl_world, (0.15, 0.04, 0.02)),
    ]:
        m = Marker(ns=ns, id=id_, type=type_, pose=matrix_to_pose(T))
        m.header.frame_id = "world"
        m.scale.x, m.scale.y, m.scale.z = scale
        arr.markers.append(m)
    objs = markers_to_objects(arr, "base_link")
    assert sorted(objs) == ["cup_1", "spoon_2"]
    assert objs["cup_1"].kind == "cylinder" and objs["cup_1"].size == pytest.approx((0.04, 0.1))
    np.testing.assert_allclose(objs["cup_1"].T_base_obj[:3, 3], [0.74, -0.03, 0.78], atol=1e-9)
    assert objs["spoon_2"].kind == "box" and objs["spoon_2"].size == pytest.approx((0.15, 0.04, 0.02))
    del arr.markers[0]  # world-frame markers without the base pose cannot be placed ...
    with pytest.raises(ArmInputError):
        markers_to_objects(arr, "base_link")
    with pytest.raises(ArmInputError):  # ... nor in a frame other than the world the executor knows
        markers_to_objects(arr, "base_link", world_frame="map", T_world_base=T_world_base)
    # ... unless the executor knows where its base is (the detector's perceived_objects: world frame, no base)
    objs = markers_to_objects(arr, "base_link", world_frame="world", T_world_base=T_world_base)
    np.testing.assert_allclose(objs["cup_1"].T_base_obj[:3, 3], [0.74, -0.03, 0.78], atol=1e-9)


def test_plan_tray_pick_stops_when_asked(planner):
    """A ``should_stop`` that turns True ends the planning with PlanningCanceledError at that check (no further
    work) and restores the planner's scene; one that stays False changes nothing. The blocked pick (a shelf over
    the reach) is the slow case: every lift, place candidate and the flipped grasp are tried before it fails."""
    q0 = planner.kin.solve_ik(_side_grasp(0.6, 0.0, 1.0), q_seed=np.zeros(8)).q
    cup = _cylinder("cup", 0.76, -0.03, 0.035, 0.10)
    G = _side_grasp(0.74, -0.03, TABLE_TOP + 0.06, pitch_deg=15.0)
    shelf_T = np.eye(4)
    shelf_T[:3, 3] = [0.72, 0.0, TABLE_TOP + 0.13]
    scene = _scene({"cup": cup, "shelf": Obstacle("shelf", "box", (0.4, 0.8, 0.02), shelf_T)})
    calls = []
    never = plan_tray_pick(planner, q0, G, 0.07, scene, should_stop=lambda: calls.append(1) and False)
    assert not never.success and "shelf" in never.plan.reason
    assert never.plan.reason == plan_tray_pick(planner, q0, G, 0.07, scene).plan.reason  # same planning
    n_full = len(calls)
    assert n_full > 30, n_full  # checked throughout: IK attempts, line points, collision samples
    for stop_at in (1, n_full // 2, n_full - 1):
        seen = []
        with pytest.raises(PlanningCanceledError, match="planning canceled during"):
            stop = lambda s=seen, k=stop_at: s.append(1) or len(s) >= k  # noqa: E731
            plan_tray_pick(planner, q0, G, 0.07, scene, should_stop=stop)
        assert len(seen) == stop_at  # nothing is checked (or planned) after the stop
        assert planner.kin.obstacles == [] and planner.kin.attached is None
    # a viewpoint move stops the same way
    with pytest.raises(PlanningCanceledError):
        planner.move_to("viewpoint", q0, _side_grasp(0.6, 0.1, 1.0), frame="grasp_link", finger=0.05,
                        should_stop=lambda: True)  # fmt: skip


def test_box_obstacle_places_a_world_box_in_base_link_or_is_off():
    from glassloc_ros.nodes.arm_conversions import box_obstacle

    T_world_base = load_world().T_world_base
    box = box_obstacle("keepout", [-0.2, -0.17, 0.0, 0.2, 0.17, 0.2], T_world_base)
    assert box.kind == "box" and box.size == pytest.approx((0.4, 0.34, 0.2))
    centre_world = T_world_base @ box.T_base_obj @ np.array([0.0, 0.0, 0.0, 1.0])
    np.testing.assert_allclose(centre_world[:3], [0.0, 0.0, 0.1], atol=1e-9)
    assert box_obstacle("keepout", [0.0] * 6, T_world_base) is None
    for bad in ([0.0] * 5, [0.1, 0, 0, 0.0, 1, 1], [math.nan, 0, 0, 1, 1, 1]):
        with pytest.raises(ArmInputError):
            box_obstacle("keepout", bad, T_world_base)
