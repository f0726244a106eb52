"""The grasp-success protocol's ROS-free parts: re-set scenes, the table read as outcomes, the scoring of a
trial, the oracle and floor grasp sources, the metrics and the paper-shaped tables."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from glassloc_ros.arm.description import config_dir
from glassloc_ros.world import load_world
from glassloc_sim.benchmarks.protocol import mode_metrics, tables
from glassloc_sim.lytro_emulator.scene_source import LiveObjects
from glassloc_sim.protocol.grasps import ORACLE_TURNS_DEG, ground_truth_grasps, random_grasps
from glassloc_sim.protocol.runner import RunRecord, Trial
from glassloc_sim.protocol.scenes import perturb, run_seed, scene_files
from glassloc_sim.protocol.table import score_trial as _score
from glassloc_sim.protocol.table import table_state
from glassloc_sim.scenes.spec import load_scene

SCENES = config_dir() / "scenes"


def pose(x, y, z=0.0, tilt_deg=0.0, yaw_deg=0.0):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("zx", [yaw_deg, tilt_deg], degrees=True).as_matrix()
    T[:3, 3] = [x, y, z]
    return T


def test_perturbation_is_small_seeded_and_about_the_vertical():
    spec = load_scene(SCENES / "scene_h.yaml")
    a = perturb(spec, np.random.default_rng(run_seed(0, spec.name, 3)))
    b = perturb(spec, np.random.default_rng(run_seed(0, spec.name, 3)))
    c = perturb(spec, np.random.default_rng(run_seed(0, spec.name, 4)))
    for o, p, q in zip(spec.objects, a.objects, b.objects, strict=True):
        T0, T1 = o.pose.matrix(), p.pose.matrix()
        assert np.allclose(T1, q.pose.matrix())  # same seed, same scene
        assert np.hypot(*(T1[:2, 3] - T0[:2, 3])) <= 0.01 + 1e-12 and T1[2, 3] == T0[2, 3]
        dR = T1[:3, :3] @ T0[:3, :3].T
        assert np.allclose(dR[2], [0, 0, 1]) and abs(math.degrees(math.atan2(dR[1, 0], dR[0, 0]))) <= 10 + 1e-9
    assert not np.allclose(a.objects[0].pose.matrix(), c.objects[0].pose.matrix())  # another run, another set-up
    assert run_seed(0, "scene_a", 1) != run_seed(0, "scene_b", 1) != run_seed(1, "scene_a", 1)


def test_scene_files_take_files_and_folders(tmp_path):
    assert [p.stem for p in scene_files([SCENES])] == [f"scene_{c}" for c in "abcdefgh"]
    with pytest.raises(FileNotFoundError):
        scene_files([tmp_path / "nowhere.yaml"])
    (tmp_path / "bad.yaml").write_text("name: x\nobjects: [{name: teapot, pose: {position: [0, 0, 0]}}]\n")
    with pytest.raises(ValueError, match="teapot"):
        scene_files([tmp_path])


def test_table_state_and_trial_scoring():
    spec = load_scene(SCENES / "scene_h.yaml")  # tray centred at world (0, 0.32) on the table top
    before = table_state({"wine_cup_2": pose(-0.1, 0.0), "tall_cup_3": pose(0.1, 0.0), "spoon_1": pose(0, 0.05)},
                         spec)  # fmt: skip
    assert all(s.on_table and not s.knocked_over for s in before.values())
    placed = table_state({"wine_cup_2": pose(0.05, 0.30), "tall_cup_3": pose(0.1, 0.0), "spoon_1": pose(0, 0.05)},
                         spec)  # fmt: skip
    assert placed["wine_cup_2"].on_tray and not placed["wine_cup_2"].on_table
    assert _score(before, placed, np.array([-0.1, 0.0, 0.05]))[:2] == (True, "wine_cup_2")
    knocked = table_state({"wine_cup_2": pose(0.05, 0.30), "tall_cup_3": pose(0.1, 0.0, tilt_deg=80),
                           "spoon_1": pose(0, 0.05, tilt_deg=80)}, spec)  # fmt: skip
    assert knocked["tall_cup_3"].knocked_over and not knocked["spoon_1"].knocked_over  # a flat spoon lies down
    ok, key, why = _score(before, knocked, np.zeros(3))
    assert not ok and key == "wine_cup_2" and "tall_cup_3" in why
    missed = table_state({"wine_cup_2": pose(-0.1, 0.0), "tall_cup_3": pose(0.1, 0.0), "spoon_1": pose(0, -0.5, -0.7)},
                         spec)  # fmt: skip
    assert missed["spoon_1"].fallen
    ok, key, why = _score(before, missed, np.array([0.09, 0.01, 0.05]))
    assert not ok and key == "tall_cup_3" and "no object reached the tray" in why and "spoon_1" in why
    assert _score(before, before, np.array([0.5, 0.5, 0.0]))[1] == ""  # far from every object: scored on none


def test_oracle_grasps_turn_about_upright_objects_only():
    world = load_world()
    poses = {"wine_cup_1": pose(0.0, 0.0, yaw_deg=30), "spoon_2": pose(0.1, 0.05), "tall_cup_3": pose(0, 0.3)}
    spec = load_scene(SCENES / "scene_c.yaml")
    state = table_state(poses, spec)
    grasps = ground_truth_grasps(poses, state, world)
    keys = [g.key for g in grasps]
    assert keys.count("wine_cup_1") == len(ORACLE_TURNS_DEG) and keys.count("spoon_2") == 1
    assert "tall_cup_3" not in keys  # on the tray already
    for g in grasps:
        R = g.T_world_grasp[:3, :3]
        assert np.allclose(R.T @ R, np.eye(3), atol=1e-9) and np.isclose(np.linalg.det(R), 1.0)
        assert 0 < g.width_m <= 0.1
    cup = [g for g in grasps if g.key == "wine_cup_1"]
    d = [np.hypot(*g.T_world_grasp[:2, 3]) for g in cup]
    assert np.allclose(d, d[0])  # turned about the cup's axis: the same distance from it


def test_random_grasps_are_valid_and_seeded():
    world = load_world()
    a = random_grasps(np.random.default_rng(5), world, 50)
    b = random_grasps(np.random.default_rng(5), world, 50)
    assert all(np.allclose(x.T_world_grasp, y.T_world_grasp) for x, y in zip(a, b, strict=True))
    lo, hi, base = np.array(world.workspace_min), np.array(world.workspace_max), np.array(world.base_xyz_yaw[:2])
    for g in a:
        T = g.T_world_grasp
        assert np.all(T[:3, 3] >= lo) and np.all(T[:3, 3] <= hi) and T[2, 3] >= 0.03
        assert np.allclose(T[:3, :3].T @ T[:3, :3], np.eye(3), atol=1e-9) and abs(T[2, 2]) < 1e-9  # closing flat
        out = T[:2, 3] - base
        head = T[:2, 0] / np.linalg.norm(T[:2, 0])
        assert math.acos(np.clip(head @ out / np.linalg.norm(out), -1, 1)) <= 1.0 + 1e-9
        assert -math.sin(math.radians(30)) - 1e-9 <= T[2, 0] <= 1e-9  # pitched 0-30 degrees down
    assert [g.score for g in a] == sorted((g.score for g in a), reverse=True)


def test_metrics_and_tables():
    def trial(k, obj, ok):
        return Trial(k, obj, f"{obj}_1", ok, "", 30.0 + k, 5.0, 0, [0, 0, 0])

    r1 = RunRecord("scene_a", 0, "dlv", 1, ["wine_cup", "short_cup"], [trial(1, "wine_cup", True),
                   trial(2, "short_cup", False)], planning_refusals=3, placed=1, perception_s=[4.0, 6.0])  # fmt: skip
    r2 = RunRecord("scene_a", 1, "dlv", 2, ["wine_cup", "short_cup"], [trial(1, "short_cup", True),
                   trial(2, "wine_cup", True)], placed=2, perception_s=[5.0])  # fmt: skip
    m = mode_metrics([r1, r2])
    assert m["success_rate"] == 0.75 and m["trials"] == 4 and m["runs"] == 2 and m["planning_refusals"] == 3
    assert m["declutter_rate"] == 0.75 and m["object_grasp_percentage_scene_a"] == 0.75
    assert m["success_rate_wine_cup"] == 1.0 and m["success_rate_short_cup"] == 0.5
    assert m["median_perception_s"] == 5.0 and m["median_trial_s"] == 31.5
    md = tables({"dlv": [r1, r2]})
    assert (
        "| scene_a | 2 | 2 | 0.70 | 0.75 |" in md
        and "| runs (dlv) |" in md
        and "| wine_cup | 0.82 (50) | 1.00 (2) |" in md
    )
    assert "| **overall** | 0.81 (220) | 0.75 (4) |" in md
    back = RunRecord.from_json(r1.to_json())
    assert back == r1


def test_live_objects_move_the_rendered_scene():
    spec = load_scene(SCENES / "scene_a.yaml")
    live = LiveObjects()
    assert live.apply(spec) is spec  # nothing received: the spec's own poses
    live.update({"wine_cup_1": pose(0.02, 0.31), "short_cup_2": pose(0.0, -0.5, -0.7)})
    moved = live.apply(spec)
    assert [(o.name, o.id) for o in moved.objects] == [("wine_cup", 1)]  # the fallen cup is out of view
    assert np.allclose(moved.objects[0].pose.matrix()[:3, 3], [0.02, 0.31, 0.0])
    assert moved.table == spec.table and moved.lighting == spec.lighting


def test_the_received_volume_is_scored_against_the_objects_on_the_table():
    """A volume that is high exactly near the cup on the table scores AUC 1, its negation 0, a constant 0.5; the
    object already on the tray does not count."""
    from glassloc_msgs.msg import DepthLikelihoodVolume
    from glassloc_ros.dlv.evaluation import glass_auc_classes
    from glassloc_ros.dlv.grid import WorkspaceGrid
    from glassloc_ros.nodes.conversions import matrix_to_pose
    from glassloc_sim.glassware import make_object
    from glassloc_sim.protocol.runner import volume_glass_auc

    spec = load_scene(SCENES / "scene_h.yaml")
    poses = {"wine_cup_2": pose(-0.05, 0.0), "tall_cup_3": pose(0.05, 0.30)}  # the tall cup is on the tray
    state = table_state(poses, spec)
    grid = WorkspaceGrid.from_box((-0.2, -0.17, -0.01), (0.2, 0.17, 0.16), 0.004)
    cup = make_object("wine_cup")
    T = poses["wine_cup_2"]
    pos, neg = glass_auc_classes(grid, [(1, "wine_cup", cup.vertices @ T[:3, :3].T + T[:3, 3], cup.faces)])
    assert pos.sum() > 50 and neg.sum() > 1000

    def msg(data):
        m = DepthLikelihoodVolume(size_x=grid.shape[0], size_y=grid.shape[1], size_z=grid.shape[2],
                                  voxel_size_m=grid.voxel_size_m, origin=matrix_to_pose(grid.T_world_grid))  # fmt: skip
        m.data = np.ascontiguousarray(data, np.float32).tobytes()
        return m

    truth = pos.astype(np.float32)
    assert volume_glass_auc(msg(truth), poses, state) == pytest.approx(1.0)
    assert volume_glass_auc(msg(1.0 - truth), poses, state) == pytest.approx(0.0)
    assert volume_glass_auc(msg(np.full(grid.shape, 0.3)), poses, state) == pytest.approx(0.5)
    assert math.isnan(volume_glass_auc(msg(truth), {"tall_cup_3": poses["tall_cup_3"]}, state))


def test_the_deployed_auc_classes_are_the_exact_distance_classes():
    """The distance-transform classes equal those of exact distances to every surface point (a k-d tree over all
    of them), also on a turned grid and for a cup that reaches past the grid's edge."""
    from scipy.spatial import cKDTree

    from glassloc_ros.dlv.evaluation import glass_auc_classes, surface_points
    from glassloc_ros.dlv.grid import WorkspaceGrid
    from glassloc_sim.glassware import make_object

    meshes = []
    for i, (name, x, y) in enumerate((("wine_cup", -0.05, 0.0), ("short_cup", 0.09, 0.06))):
        ob, T = make_object(name), pose(x, y)
        meshes.append((i, name, ob.vertices @ T[:3, :3].T + T[:3, 3], ob.faces))
    T_grid = np.eye(4)
    T_grid[:3, :3] = Rotation.from_euler("z", 0.3).as_matrix()
    T_grid[:3, 3] = [-0.12, -0.10, -0.01]
    for grid in (WorkspaceGrid.from_box((-0.12, -0.1, -0.01), (0.1, 0.08, 0.12), 0.004),
                 WorkspaceGrid(T_grid, 0.004, (52, 45, 30))):  # fmt: skip
        pos, neg = glass_auc_classes(grid, meshes)
        centres = grid.voxel_centres()
        d = cKDTree(surface_points(meshes)).query(centres.reshape(-1, 3))[0].reshape(grid.shape)
        above = centres[..., 2] > 0.0
        assert pos.sum() > 100 and neg.sum() > 1000
        assert np.array_equal(pos, (d <= 0.01) & above) and np.array_equal(neg, (d >= 0.02) & above)


def test_the_ground_truth_volume_shows_the_objects_on_the_table_and_the_detector_finds_them():
    """``gt-volume``: glass level inside each table object's visual hull from the capture viewpoints (a cup's
    inside too), not for the object already on the tray; the columns detector with the launch file's settings
    finds the short cup within 1 cm and gives the flat spoon no side grasp (its exact hull, 1.7 cm tall, is
    below the footprint's support: the detector relies on the real cue's rays crossing above a flat object).
    The wine glass's exact hull from the three capture viewpoints is a stem under a bowl whose disc share (0.90
    at 4 mm) sits at the bowl pass's threshold: the oracle's known limit for thin objects (docs/protocol.md)."""
    from glassloc_ros.dlv.grid import WorkspaceGrid
    from glassloc_ros.grasp import GraspDetector, LikelihoodVolume
    from glassloc_ros.lightfield import LightFieldCamera
    from glassloc_sim.grasp_data.viewpoints import named_viewpoints_world
    from glassloc_sim.protocol.graph import deployed_perception
    from glassloc_sim.protocol.offline import deployed_detector_config
    from glassloc_sim.protocol.volume import FREE_VALUE, GLASS_VALUE, ground_truth_volume

    spec = load_scene(SCENES / "scene_h.yaml")
    poses = {"spoon_1": pose(0.08, 0.06, yaw_deg=30.0), "wine_cup_2": pose(-0.06, -0.04),
             "tall_cup_3": pose(0.05, 0.30), "short_cup_4": pose(0.07, -0.09)}  # fmt: skip
    state = table_state(poses, spec)
    assert not state["tall_cup_3"].on_table
    w = load_world()
    grid = WorkspaceGrid.from_box(w.workspace_min, w.workspace_max, 0.004)
    d = deployed_perception()
    views = list(named_viewpoints_world(d["viewpoints"]).values())
    camera = LightFieldCamera.scaled(d["camera"]["width"], d["camera"]["grid"])
    vol = ground_truth_volume(grid, poses, state, camera, views)
    assert set(np.unique(vol)) == {np.float32(0.0), np.float32(FREE_VALUE), np.float32(GLASS_VALUE)}

    def at(x, y, z):
        return vol[tuple(np.round(grid.world_to_index(np.array([x, y, z]))).astype(int))]

    assert at(-0.06, -0.04, 0.15) == GLASS_VALUE and at(0.07, -0.09, 0.04) == GLASS_VALUE  # the bowl, inside the cup
    assert at(-0.06, 0.08, 0.05) == FREE_VALUE and at(0.07, -0.09, 0.11) == FREE_VALUE  # beside them, above the cup
    cfg = deployed_detector_config()
    det = GraspDetector(None, cfg).detect(
        LikelihoodVolume(vol, grid.T_world_grid, grid.voxel_size_m, grid.frame_id), max_grasps=20
    )
    found = min(np.hypot(c.xy[0] - 0.07, c.xy[1] + 0.09) for c in det.objects)
    assert found < 0.01, found
    assert not any(c.upright and np.hypot(c.xy[0] - 0.08, c.xy[1] - 0.06) < 0.05 for c in det.objects)
    assert len(det.poses) > 0
