"""In-process node test (own rclpy Context): grasp_detector parameter validation, model loading, bad requests."""

import math
from pathlib import Path

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from glassloc_msgs.srv import DetectGrasps
from glassloc_ros.grasp import FeatureConfig, GraspClassifier
from glassloc_ros.nodes.grasp_detector import GraspDetectorNode

TINY = FeatureConfig(size_m=(0.10, 0.06, 0.10), points=(16, 10, 16), image_size=24)

BAD = [
    ("sampler", "gpd", "sampler"),
    ("particles", 0, ">= 1"),
    ("iterations", -1, ">= 0"),
    ("image_size", 12, ">= 24"),
    ("cuboid_points", [16, 1, 16], "integers >= 2"),
    ("cuboid_size_m", [0.1, -0.06, 0.1], "positive lengths"),
    ("workspace_min", [0.0, 0.0], "three finite"),
    ("sigma_t2", -1e-4, ">= 0"),
    ("min_score", 1.5, "[0, 1]"),
    ("seed", -3, ">= 0"),
    ("device", "tpu-of-nowhere", "torch device"),
    ("table_height_m", math.inf, "finite"),
    ("dlv_normalisation", "eq.3", "ray_distribution"),
    ("max_approach_elevation_rad", 2.0, "pi/2"),
    ("approach_origin_xy", [0.0, -0.72, 0.0], "two numbers"),
    ("approach_origin_xy", [math.nan, -0.72], "finite"),
    ("approach_origin_xy", ["x", "y"], "two numbers"),
    ("approach_origin_xy", "base_link", "two numbers"),
    ("max_approach_azimuth_rad", 4.0, "pi"),
    ("max_approach_azimuth_rad", math.nan, "pi"),
    ("approach_clearance_m", -0.1, ">= 0"),
    ("approach_clearance_m", math.inf, ">= 0"),
    ("column_edge_margin_m", -0.01, ">= 0"),
    ("converge_patience", -1, ">= 0"),
    ("converge_eps", math.nan, ">= 0"),
]


def test_parameters_are_validated_and_the_model_supplies_the_features(ros_context, tmp_path):
    model = GraspClassifier(TINY).save(tmp_path / "tiny")
    node = GraspDetectorNode(context=ros_context, parameter_overrides=[Parameter("model_path", value=str(model))])
    try:
        assert node._classifier is not None and node._classifier.feature_config == TINY  # cuboid params 0 = model's
        for name, value, words in BAD:
            before = node.get_parameter(name).value
            result = node.set_parameters([Parameter(name, value=value)])[0]
            assert not result.successful, name
            assert name in result.reason and words in result.reason, result.reason
            np.testing.assert_equal(node.get_parameter(name).value, before)  # NaN-aware
        for name, value in (("sampler", "uniform"), ("particles", 20), ("table_height_m", math.nan)):
            assert node.set_parameters([Parameter(name, value=value)])[0].successful
        assert node.get_parameter("particles").value == 20
        assert node.set_parameters([Parameter("converge_patience", value=4)])[0].successful
        assert node._detector_config().search.converge_patience == 4  # reaches the search

        client = node.create_client(DetectGrasps, "/grasp_detector/detect_grasps")
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(node)
        try:
            assert client.wait_for_service(timeout_sec=10)
            future = client.call_async(DetectGrasps.Request())
            executor.spin_until_future_complete(future, timeout_sec=30)
            response = future.result()
            assert not response.success and "none has been received" in response.message
        finally:
            executor.shutdown()
    finally:
        node.destroy_node()


def test_mismatched_or_missing_model_is_reported_not_fatal(ros_context, tmp_path):
    model = GraspClassifier(TINY).save(tmp_path / "tiny")
    node = GraspDetectorNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("model_path", value=str(model)),
            Parameter("cuboid_points", value=[20, 12, 20]),
            Parameter("cuboid_size_m", value=[0.1, 0.06, 0.1]),
            Parameter("image_size", value=24),
        ],
    )
    try:
        assert node._classifier is None and "trained with features" in node._model_error
    finally:
        node.destroy_node()
    node = GraspDetectorNode(context=ros_context, parameter_overrides=[Parameter("model_path", value="none")])
    try:
        assert node._classifier is None and "no model loaded" in node._model_error
    finally:
        node.destroy_node()
    missing = GraspDetectorNode(
        context=ros_context, parameter_overrides=[Parameter("model_path", value=str(tmp_path / "nothing.pt"))]
    )
    try:
        assert missing._classifier is None and "cannot read" in missing._model_error
    finally:
        missing.destroy_node()


def test_dlv_normalisation_mismatch_is_warned(ros_context, tmp_path):
    model = GraspClassifier(TINY, dlv_normalisation="ray_distribution").save(tmp_path / "rd")
    for told, warned in (("", False), ("ray_distribution", False), ("eq3", True)):
        node = GraspDetectorNode(
            context=ros_context,
            parameter_overrides=[Parameter("model_path", value=str(model)), Parameter("dlv_normalisation", value=told)],
        )
        try:
            assert node._classifier is not None
            warning = node._normalisation_warning()
            assert bool(warning) == warned, (told, warning)
            if warned:
                assert "'eq3'" in warning and "'ray_distribution'" in warning
        finally:
            node.destroy_node()


def _quick_search_node(ros_context, model) -> GraspDetectorNode:
    """A detector on ``model`` with a 4-particle, 1-iteration search that returns whatever it finds."""
    return GraspDetectorNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("model_path", value=str(model)),
            Parameter("particles", value=4),
            Parameter("iterations", value=1),
            Parameter("min_score", value=0.0),
        ],
    )


def _detect_random_volume(node: GraspDetectorNode, **stated: object) -> DetectGrasps.Response:
    """The service's answer for a seeded random volume whose message states ``stated`` (normalisation, ...)."""
    from glassloc_ros.nodes.conversions import volume_to_msg

    data = np.random.default_rng(1234).random((20, 20, 20), dtype=np.float32)
    vol = volume_to_msg(data, T_world_grid=np.eye(4), voxel_size_m=0.005, frame_id="world", **stated)
    return node._on_detect(DetectGrasps.Request(volume=vol), DetectGrasps.Response())


def test_volume_built_with_another_normalisation_is_refused(ros_context, tmp_path):
    """The volume's own normalisation field is checked against the model's; the node keeps serving."""
    node = _quick_search_node(ros_context, GraspClassifier(TINY).save(tmp_path / "eq3"))  # eq. 3: the default
    try:
        refused = _detect_random_volume(node, normalisation="ray_distribution")
        assert not refused.success
        assert "'ray_distribution'" in refused.message and "'eq3'" in refused.message, refused.message
        for stated in ("eq3", ""):  # the model's own, or not stated (older producers): searched
            answer = _detect_random_volume(node, normalisation=stated)
            assert "normalisation" not in answer.message, answer.message
            assert len(answer.grasps.grasps) > 0, answer.message
    finally:
        node.destroy_node()


def test_volume_built_with_other_options_is_searched_with_a_warning(ros_context, tmp_path):
    """ray_range / cost window / fusion other than the training volumes': searched, the answer says so."""
    model = GraspClassifier(TINY, dlv_options={"cost_window_px": 3}).save(tmp_path / "w3")
    node = _quick_search_node(ros_context, model)
    try:
        for same in ({}, {"ray_range": "viewpoint", "cost_window_px": 3, "fusion": "sum"}):
            answer = _detect_random_volume(node, **same)
            assert len(answer.grasps.grasps) > 0 and "warning" not in answer.message, (same, answer.message)
        answer = _detect_random_volume(node, ray_range="workspace", cost_window_px=1, fusion="sum")
        assert len(answer.grasps.grasps) > 0, answer.message
        assert "ray_range 'workspace' (the model's: 'viewpoint')" in answer.message, answer.message
        assert "cost_window_px 1 (the model's: 3)" in answer.message and "fusion" not in answer.message
    finally:
        node.destroy_node()


def test_shipped_default_model_loads_when_present(ros_context):
    from glassloc_ros.grasp.models import default_model_path

    path = default_model_path()
    if path is None:
        pytest.skip("no classifier shipped in glassloc_ros/grasp/models/")
    node = GraspDetectorNode(context=ros_context)
    try:
        assert node._classifier is not None, node._model_error
        assert node._model_path == path
        rng = np.random.default_rng(1234)
        S = node._classifier.feature_config.image_size
        scores = node._classifier.scores(rng.random((3, 9, S, S), dtype=np.float32))
        assert np.all((scores >= 0) & (scores <= 1))
    finally:
        node.destroy_node()


def test_model_path_takes_a_shipped_model_by_name(ros_context):
    """A bare name loads that shipped checkpoint; an unknown name leaves the node without a model, saying which
    names there are."""
    from glassloc_ros.grasp.models import (
        default_model_path,
        is_model_name,
        resolve_model_path,
        shipped_model_path,
        shipped_models,
    )

    assert is_model_name("grasp_lenet_cue") and not is_model_name("models/a.pt") and not is_model_name("")
    assert resolve_model_path("") == default_model_path() and resolve_model_path("no_such_model") is None
    assert resolve_model_path("/data/m.pt") == Path("/data/m.pt")
    names = shipped_models()
    if not names:
        pytest.skip("no classifier shipped in glassloc_ros/grasp/models/")
    for name, expect in ((names[-1], shipped_model_path(names[-1])), ("no_such_model", None)):
        node = GraspDetectorNode(context=ros_context, parameter_overrides=[Parameter("model_path", value=name)])
        try:
            assert node._model_path == expect, (name, node._model_error)
            if expect is None:
                assert node._classifier is None and "no shipped model 'no_such_model'" in node._model_error
                assert names[0] in node._model_error
        finally:
            node.destroy_node()


def test_approach_azimuth_parameters_reach_the_detector_at_runtime(ros_context, tmp_path):
    """Off by default; set at runtime the search honours it; one of the two alone is off with a warning; bad
    values are refused and the node keeps serving."""
    from glassloc_ros.grasp import Workspace
    from glassloc_ros.grasp.synthetic import make_scene
    from glassloc_ros.nodes.conversions import pose_to_matrix, volume_to_msg

    model = GraspClassifier(TINY).save(tmp_path / "tiny")
    params = {"model_path": str(model), "particles": 16, "iterations": 2, "min_score": 0.0, "max_grasps": 16,
              "nms_translation_m": 0.0, "table_height_m": 0.0}  # fmt: skip
    node = GraspDetectorNode(
        context=ros_context, parameter_overrides=[Parameter(k, value=v) for k, v in params.items()]
    )
    scene = make_scene(np.random.default_rng(1234), cups=1, voxel_size_m=0.005)
    volume = volume_to_msg(
        scene.volume.data, T_world_grid=scene.volume.T_world_grid, voxel_size_m=0.005, frame_id="world"
    )
    origin, bound = [0.0, -0.72], 0.7
    ws = Workspace.around(scene.volume, approach_origin_xy=tuple(origin), max_approach_azimuth_rad=bound)
    client = node.create_client(DetectGrasps, "/grasp_detector/detect_grasps")
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)

    def detect() -> list[np.ndarray]:
        future = client.call_async(DetectGrasps.Request(volume=volume))
        executor.spin_until_future_complete(future, timeout_sec=60)
        response = future.result()
        assert response is not None and response.success, response and response.message
        return [pose_to_matrix(g.pose) for g in response.grasps.grasps]

    try:
        cfg = node._detector_config()
        assert cfg.approach_origin_xy is None and cfg.max_approach_azimuth_rad is None  # off by default
        assert client.wait_for_service(timeout_sec=10)
        assert not ws.approach_azimuth_ok(np.stack(detect())).all()  # some point elsewhere when off

        result = node.set_parameters(
            [Parameter("approach_origin_xy", value=origin), Parameter("max_approach_azimuth_rad", value=bound)]
        )
        assert all(r.successful for r in result)
        cfg = node._detector_config()
        assert cfg.approach_origin_xy == (0.0, -0.72) and cfg.max_approach_azimuth_rad == pytest.approx(bound)
        poses = detect()
        assert poses and ws.approach_azimuth_ok(np.stack(poses)).all()

        bad = node.set_parameters([Parameter("approach_origin_xy", value=[0.0])])[0]
        assert not bad.successful and "approach_origin_xy" in bad.reason
        assert list(node.get_parameter("approach_origin_xy").value) == origin
        assert ws.approach_azimuth_ok(np.stack(detect())).all()  # still serving, still constrained

        assert node.set_parameters([Parameter("approach_origin_xy", value=[])])[0].successful
        origin_off, bound_off, warning = node._approach_azimuth()
        assert origin_off is None and bound_off is None and "approach_origin_xy is empty" in warning
        assert node.set_parameters([Parameter("max_approach_azimuth_rad", value=0.0)])[0].successful
        assert node._approach_azimuth() == (None, None, "")
        assert detect()
    finally:
        executor.shutdown()
        node.destroy_node()


def test_approach_azimuth_from_the_params_files(tmp_path):
    """The shipped YAML leaves it off ([] arrives unset); a later params file (as the demo's) switches it on."""
    from pathlib import Path

    import rclpy
    from rclpy.context import Context

    from glassloc_ros.launcher import write_params_file

    shipped = Path(__file__).resolve().parents[2] / "config" / "grasp_detector.yaml"
    demo = write_params_file(
        tmp_path / "demo.yaml", {"approach_origin_xy": [0.0, -0.72], "max_approach_azimuth_rad": 1.0}
    )
    for files, expect in (([shipped], (None, None)), ([shipped, demo], ((0.0, -0.72), 1.0))):
        context = Context()
        args = ["--ros-args", *[a for f in files for a in ("--params-file", str(f))]]
        rclpy.init(context=context, args=args)
        try:
            node = GraspDetectorNode(context=context, parameter_overrides=[Parameter("model_path", value="none")])
            try:
                cfg = node._detector_config()
                assert (cfg.approach_origin_xy, cfg.max_approach_azimuth_rad) == expect
                assert cfg.approach_clearance_m == pytest.approx(0.10)  # the executor's pre-grasp distance
            finally:
                node.destroy_node()
        finally:
            rclpy.try_shutdown(context=context)


def test_no_grasp_then_grasp_answers_keep_the_node_alive(ros_context, tmp_path):
    """A no-grasp answer followed by a grasp answer (and back) is logged at two severities from two call sites:
    rclpy raises when one call site changes severity, which killed the node at its next detection."""
    node = _quick_search_node(ros_context, GraspClassifier(TINY).save(tmp_path / "eq3"))
    try:
        answers = []
        for min_score in (1.0, 0.0, 1.0, 0.0):  # 1.0: no score of the untrained model reaches it; 0: any grasp
            assert node.set_parameters([Parameter("min_score", value=min_score)])[0].successful
            answers.append(_detect_random_volume(node))
        assert [a.success for a in answers] == [False, True, False, True], [a.message for a in answers]
        assert all(a.message for a in answers)
    finally:
        node.destroy_node()


def test_columns_method_answers_without_a_model_and_publishes_what_it_perceived(ros_context):
    """method columns: no model needed; the glass columns' cylinders go out on objects_topic before the answer;
    a volume that is no glass cue (fusion other than nofit) is refused and the node keeps serving."""
    import sys

    from visualization_msgs.msg import Marker, MarkerArray

    from glassloc_ros.nodes.conversions import volume_to_msg

    sys.path.insert(0, str(Path(__file__).parent))
    from test_grasp_columns import BASE_XY, cue_volume

    node = GraspDetectorNode(
        context=ros_context,
        parameter_overrides=[
            Parameter("method", value="columns"),
            Parameter("model_path", value="none"),
            Parameter("table_height_m", value=0.0),
            Parameter("approach_origin_xy", value=list(BASE_XY)),
            Parameter("max_approach_azimuth_rad", value=1.0),
        ],
    )
    got: list[MarkerArray] = []
    node.create_subscription(MarkerArray, "perceived_objects", got.append, 5)
    executor = SingleThreadedExecutor(context=ros_context)
    executor.add_node(node)
    try:
        assert not node.set_parameters([Parameter("method", value="vgn")])[0].successful
        v = cue_volume([(0.05, -0.02, 0.035, 0.12)])
        msg = volume_to_msg(v.data, T_world_grid=v.T_world_grid, voxel_size_m=v.voxel_size_m, frame_id="world")
        refused = node._on_detect(DetectGrasps.Request(volume=msg), DetectGrasps.Response())
        assert refused.success  # fusion not stated: taken as a cue volume
        msg.fusion = "sum"
        refused = node._on_detect(DetectGrasps.Request(volume=msg), DetectGrasps.Response())
        assert not refused.success and "nofit" in refused.message
        msg.fusion = "nofit"
        answer = node._on_detect(DetectGrasps.Request(volume=msg, max_grasps=5), DetectGrasps.Response())
        assert answer.success and 0 < len(answer.grasps.grasps) <= 5, answer.message
        assert "glass column" in answer.message
        for _ in range(50):
            executor.spin_once(timeout_sec=0.1)
            if len(got) >= 2:
                break
        cylinders = [m for m in got[-1].markers if m.action == Marker.ADD]
        assert got[-1].markers[0].action == Marker.DELETEALL and len(cylinders) == 1
        c = cylinders[0]
        assert c.type == Marker.CYLINDER and c.ns == "column_0" and c.id == 1 and c.header.frame_id == "world"
        assert (c.pose.position.x, c.pose.position.y) == pytest.approx((0.05, -0.02), abs=0.006)
        assert c.scale.z == pytest.approx(2 * c.pose.position.z)  # stands on the table
    finally:
        executor.shutdown()
        node.destroy_node()


def test_object_markers_give_the_executor_a_flat_box_for_a_flat_column():
    """A flat column goes out as a CUBE turned to its long axis, low enough that the executor's pick plans it as
    a flat object (held from above, released tilted); an upright one as a CYLINDER standing on the table."""
    from std_msgs.msg import Header
    from visualization_msgs.msg import Marker

    from glassloc_ros.arm.pick_place import FLAT_HEIGHT_M, vertical_extent
    from glassloc_ros.grasp.columns import GlassColumn
    from glassloc_ros.nodes.arm_conversions import markers_to_objects
    from glassloc_ros.nodes.grasp_detector import object_markers

    cols = [
        GlassColumn((0.05, -0.02), 1.0, 0.12, 0.03),
        GlassColumn(
            (-0.06, 0.04),
            0.95,
            0.05,
            0.02,
            upright=False,
            flat=True,
            axis_rad=math.radians(40.0),
            length_m=0.12,
            width_m=0.04,
            centroid_xy=(-0.07, 0.035),
        ),
    ]
    arr = object_markers(Header(frame_id="world"), cols, 0.0)
    kinds = {m.ns: m.type for m in arr.markers if m.action == Marker.ADD}
    assert kinds == {"column_0": Marker.CYLINDER, "flat_0": Marker.CUBE}
    objs = markers_to_objects(arr, "base_link", world_frame="world", T_world_base=np.eye(4))
    box = objs["flat_0"]
    assert box.kind == "box" and box.T_base_obj[:2, 3] == pytest.approx([-0.07, 0.035])
    assert math.degrees(math.atan2(box.T_base_obj[1, 0], box.T_base_obj[0, 0])) == pytest.approx(40.0)
    lo, hi = vertical_extent(box)
    assert lo == pytest.approx(0.0, abs=1e-9) and hi - lo < FLAT_HEIGHT_M
    lo, hi = vertical_extent(objs["column_0"])
    assert lo == pytest.approx(0.0, abs=1e-9) and hi > 0.12
