"""The shipped simulated graph (config/launch/sim_graph.yaml) agrees with config/world.yaml and with the shipped
grasp model, and carries no ground truth into perception or planning."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from glassloc_ros.grasp.classifier import GraspClassifier
from glassloc_ros.grasp.models import resolve_model_path, shipped_models
from glassloc_ros.world import World, WorldConfigError, load_world
from glassloc_sim.protocol.graph import NODES, deployed_perception, emulator_args, load_sim_graph


@pytest.fixture(scope="module")
def graph():
    return load_sim_graph()


def params(graph, exe):
    return graph[exe].get("params", {})


def test_every_node_is_there_and_its_params_files_exist(graph):
    assert list(graph) == list(NODES)
    for exe, e in graph.items():
        for f in e["params_files"]:
            assert f.endswith(".yaml") and __import__("pathlib").Path(f).is_file(), (exe, f)


def test_world_constants_are_the_ones_of_world_yaml(graph):
    w = load_world()
    assert list(params(graph, "dlv_builder")["workspace_min"]) == pytest.approx(w.workspace_min)
    assert list(params(graph, "dlv_builder")["workspace_max"]) == pytest.approx(w.workspace_max)
    det = params(graph, "grasp_detector")
    assert det["workspace_min"][:2] == pytest.approx(w.workspace_min[:2]) and det["workspace_min"][2] == 0.0
    assert det["workspace_max"] == pytest.approx(w.workspace_max)
    assert det["approach_origin_xy"] == pytest.approx(w.base_xyz_yaw[:2])
    for exe in ("lytro_driver", "arm_executor"):
        assert params(graph, exe)["T_world_base"] == pytest.approx(w.T_world_base_list), exe
    keepout = params(graph, "arm_executor")["viewpoint_keepout"]
    assert keepout[:2] == pytest.approx(w.workspace_min[:2]) and keepout[3:5] == pytest.approx(w.workspace_max[:2])
    assert keepout[2] == 0.0 and keepout[5] > 0.19  # the table top up to above the tallest glass (wine cup, 18.6 cm)


def test_no_ground_truth_reaches_perception_or_planning(graph):
    ex = params(graph, "arm_executor")
    # The executor's objects are none, or what the grasp detector perceived; never the bridge's sim/ topics.
    perceived = params(graph, "grasp_detector").get("objects_topic", "perceived_objects")
    assert ex["object_poses_topic"] in ("", perceived) and ex["base_pose_source"] == "parameter"
    for exe in ("lytro_driver", "dlv_builder", "grasp_detector", "arm_executor"):
        assert "sim/" not in repr(graph[exe]), exe


def test_the_columns_method_gets_a_glass_cue_volume(graph):
    if params(graph, "grasp_detector").get("method", "lenet") == "columns":
        assert params(graph, "dlv_builder")["fusion"] == "nofit"


def graph_model(graph) -> GraspClassifier:
    name = params(graph, "grasp_detector").get("model_path", "")
    path = resolve_model_path(name)
    assert path is not None, f"the launch file's model_path {name!r} is no shipped model ({shipped_models()})"
    return GraspClassifier.load(path)


def test_volumes_are_built_as_the_graph_model_was_trained(graph):
    model = graph_model(graph)
    dlv = params(graph, "dlv_builder")
    assert dlv["normalisation"] == model.dlv_normalisation
    assert params(graph, "grasp_detector")["dlv_normalisation"] == model.dlv_normalisation
    for name, value in model.dlv_options.items():
        assert dlv[name] == value, name


def test_the_graph_model_was_trained_on_its_capture(graph):
    """The launch file's model matches its camera, depths and voxel; the viewpoints too where the graph runs the
    model (``method: lenet``). The columns method needs no model: there ``model_path`` is what ``method: lenet``
    would load, and its training viewpoints are named capture poses a goal (or ``default_viewpoints``) can give."""
    from glassloc_ros.arm.viewpoints import load_viewpoints

    d = deployed_perception()
    model = graph_model(graph)
    trained = model.info.get("training_data", {})
    if params(graph, "grasp_detector").get("method", "lenet") == "lenet":
        assert d["viewpoints"] == trained["viewpoint_names"]
    else:
        assert set(trained["viewpoint_names"]) <= set(load_viewpoints())
    assert d["camera"]["width"] == trained["camera_width_px"] and d["camera"]["grid"] == trained["camera_grid"]
    assert d["camera"]["spp"] == trained["spp"] and d["dlv"]["num_depths"] == trained["num_depths"]
    assert d["dlv"]["voxel_size_m"] == pytest.approx(trained["voxel_size_m"])


def test_emulator_args_replace_and_add_options():
    args = ["--scene", "a.yaml", "--port", "5678", "--ros"]
    assert emulator_args(args, port=0, spp=8) == ["--scene", "a.yaml", "--ros", "--port", "0", "--spp", "8"]
    assert emulator_args(args, scene=None) == ["--port", "5678", "--ros"]


def test_world_file_is_validated(tmp_path):
    w = load_world()
    assert np.allclose(np.linalg.inv(w.T_world_base) @ w.T_world_base, np.eye(4))
    q = w.T_world_base_list[3:]
    assert np.isclose(np.linalg.norm(q), 1.0)
    bad = tmp_path / "world.yaml"
    bad.write_text("world: {base_xyz_yaw: [0, 0, 0], workspace_min: [0, 0, 0], workspace_max: [1, 1, 1]}\n")
    with pytest.raises(WorldConfigError, match="base_xyz_yaw"):
        load_world(bad)
    with pytest.raises(WorldConfigError, match="below"):
        World((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, -1.0, 1.0))


def test_the_demo_runs_the_launch_file_as_it_is_unless_told_otherwise():
    """``scripts/demo`` without options changes no node parameter and no camera option of the launch file (a demo
    that rebuilt the volume for another model fed the columns detector a volume it refuses); an option given
    reaches its node."""
    import importlib.util
    from pathlib import Path

    path = Path(__file__).resolve().parents[1] / "scripts" / "demo_sim.py"
    spec = importlib.util.spec_from_file_location("demo_sim", path)
    demo = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(demo)
    params, camera = demo.graph_changes(demo.parse_args([]))
    assert all(not changes for changes in params.values()) and not camera, (params, camera)
    params, camera = demo.graph_changes(demo.parse_args(["--normalisation", "eq3", "--width", "64"]))
    assert params["dlv_builder"] == {"normalisation": "eq3"} and params["grasp_detector"] == {
        "dlv_normalisation": "eq3"
    }
    assert camera == {"width": 64}


def test_world_yaml_fixed_scene_is_the_executors_tray_and_the_scene_specs():
    """One table and tray: config/world.yaml's (perception), the executor's (planning, base_link) and the shipped
    scene specs' (the simulator) agree."""
    import yaml

    from glassloc_ros.arm.description import config_dir
    from glassloc_ros.arm.pick_place import fixed_scene
    from glassloc_sim.scenes.spec import load_scene

    w = load_world()
    boxes = w.static_boxes()
    assert len(boxes) == 6  # the table top slab, the tray's floor and four walls
    ex = {**w.executor_scene(), **yaml.safe_load((config_dir() / "arm_executor.yaml").read_text())[
        "arm_executor"]["ros__parameters"]}  # fmt: skip
    table, tray, table_top_z = fixed_scene(ex)  # the executor's collision scene, base_link
    assert table_top_z == pytest.approx(-w.base_xyz_yaw[2])  # world z = 0
    executor = [(np.asarray(ob.size), w.T_world_base @ ob.T_base_obj) for ob in [table, *tray.boxes()]]
    assert len(executor) == len(boxes)

    def inside(pts, solid):  # pts (n, 3) world; whether each lies in any of the (size, T_world_box) boxes
        hit = np.zeros(len(pts), bool)
        for size, T in solid:
            local = (pts - T[:3, 3]) @ T[:3, :3]
            hit |= np.all(np.abs(local) <= np.asarray(size) / 2 + 1e-9, axis=1)
        return hit

    g = np.stack(np.meshgrid(np.linspace(-0.7, 0.7, 141), np.linspace(-0.5, 0.5, 101), np.linspace(-0.04, 0.05, 19),
                             indexing="ij"), -1).reshape(-1, 3) + 1e-4  # fmt: skip
    assert inside(g, executor).sum() > 0 and (inside(g, executor) == inside(g, boxes)).all()  # the same solid
    for f in sorted((config_dir() / "scenes").glob("*.yaml")):
        spec = load_scene(f)
        assert spec.table.size_xy == pytest.approx(w.table_size_xy), f.name
        assert spec.tray.enabled and spec.tray.size == pytest.approx(w.tray_size_xyz), f.name
        assert spec.tray.pose.position == pytest.approx(w.tray_center_xyz), f.name
        assert spec.tray.pose.quaternion_xyzw == pytest.approx((0.0, 0.0, 0.0, 1.0)), f.name
    with pytest.raises(WorldConfigError, match="tray"):
        World((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), tray_center_xyz=(0.0, 0.3, 0.0))
    assert World((0.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 1.0, 1.0)).static_boxes() == []
    with pytest.raises(WorldConfigError, match="quarter turn"):
        dataclasses.replace(w, base_xyz_yaw=(0.0, -0.72, -0.73, 0.3)).executor_scene()
    turned = dataclasses.replace(w, tray_yaw=0.2).executor_scene()
    assert turned["tray_size_xyz"] == ex["tray_size_xyz"] and turned["tray_yaw"] == pytest.approx(0.2)
