"""Graph test: the installed grasp_detector answers detect_grasps on a synthetic volume across processes.

The model is a freshly initialised (untrained) LeNet at a tiny feature size: this test checks the node's
plumbing (volume in, ranked grasps and markers out, errors as success=false), not grasp quality, which the core
tests check.
"""

import numpy as np
import pytest

from glassloc_msgs.msg import GraspArray
from glassloc_msgs.srv import DetectGrasps
from glassloc_ros.grasp import FeatureConfig, GraspClassifier
from glassloc_ros.grasp.synthetic import make_scene
from glassloc_ros.nodes.conversions import pose_to_matrix, volume_to_msg
from glassloc_ros.nodes.grasp_detector import LATCHED_QOS, VOLUME_QOS

pytestmark = pytest.mark.graph

TINY = FeatureConfig(size_m=(0.10, 0.06, 0.10), points=(16, 10, 16), image_size=24)


def test_detector_serves_grasps_and_reports_bad_input(graph, tmp_path):
    model = GraspClassifier(TINY).save(tmp_path / "tiny")
    detector = graph.start(
        "glassloc_ros",
        "grasp_detector",
        params={
            "model_path": str(model),
            "cuboid_size_m": list(TINY.size_m),
            "cuboid_points": list(TINY.points),
            "image_size": TINY.image_size,
            "particles": 30,
            "iterations": 3,
            "min_score": 0.0,
            "max_grasps": 5,
            "table_height_m": 0.0,
            "workspace_min": [-0.08, -0.08, 0.0],
            "workspace_max": [0.08, 0.08, 0.12],
        },
    )
    name = "/grasp_detector/detect_grasps"
    none = graph.call(DetectGrasps, name, DetectGrasps.Request(), timeout=60)
    assert not none.success and "none has been received" in none.message

    scene = make_scene(np.random.default_rng(1234), cups=1, voxel_size_m=0.005)
    vol_msg = volume_to_msg(
        scene.volume.data, T_world_grid=scene.volume.T_world_grid, voxel_size_m=0.005, frame_id="world"
    )
    bad = volume_to_msg(np.ones((3, 3, 3), np.float32), T_world_grid=np.eye(4), voxel_size_m=0.005, frame_id="world")
    bad.size_x = 4  # data no longer matches the dimensions
    resp = graph.call(DetectGrasps, name, DetectGrasps.Request(volume=bad), timeout=60)
    assert not resp.success and "invalid volume" in resp.message
    empty = volume_to_msg(np.zeros((4, 4, 4), np.float32), T_world_grid=np.eye(4), voxel_size_m=0.01, frame_id="w")
    resp = graph.call(DetectGrasps, name, DetectGrasps.Request(volume=empty), timeout=60)
    assert not resp.success and "empty" in resp.message

    resp = graph.call(DetectGrasps, name, DetectGrasps.Request(volume=vol_msg, max_grasps=3), timeout=120)
    assert resp.success, resp.message
    grasps = resp.grasps.grasps
    assert 1 <= len(grasps) <= 3 and resp.grasps.header.frame_id == "world"
    scores = [g.score for g in grasps]
    assert scores == sorted(scores, reverse=True)
    for g in grasps:
        T = pose_to_matrix(g.pose)
        assert np.all(T[:3, 3] >= [-0.08, -0.08, 0.0]) and np.all(T[:3, 3] <= [0.08, 0.08, 0.12])
        assert g.width_m == pytest.approx(0.10)
    published = graph.wait_for_messages("/grasps", GraspArray, count=1, qos=LATCHED_QOS)
    assert len(published[0].grasps) == len(grasps)
    from visualization_msgs.msg import MarkerArray

    markers = graph.wait_for_messages("/grasp_markers", MarkerArray, count=1, qos=LATCHED_QOS)
    assert len(markers[0].markers) == len(grasps) + 1  # DELETEALL + one outline per grasp

    # The latest volume from the topic is used when the request carries none.
    pub = graph.node.create_publisher(type(vol_msg), "/depth_likelihood_volume", VOLUME_QOS)
    pub.publish(vol_msg)
    graph.wait_for_subscribers("/depth_likelihood_volume")
    # Transient-local delivery happens when the endpoints match, asynchronously: wait for the node to say it has
    # the volume (a burst of immediate calls once answered "none received" 40 times within 3 ms).
    graph.spin_until(lambda: "received a" in detector.log_text(), 30, "the detector receiving the volume")
    latest = graph.call(DetectGrasps, name, DetectGrasps.Request(max_grasps=2), timeout=120)
    assert latest.success, latest.message
    assert len(latest.grasps.grasps) <= 2
    assert graph.processes[0].alive()


def test_detector_approach_azimuth_parameters_across_processes(graph, tmp_path):
    """The installed node takes the approach constraint from its params file: every grasp heads away from the
    origin within the bound (an untrained model's grasps point anywhere otherwise)."""
    from glassloc_ros.grasp import Workspace

    model = GraspClassifier(TINY).save(tmp_path / "tiny")
    origin, bound = [0.0, -0.5], 0.6
    graph.start(
        "glassloc_ros",
        "grasp_detector",
        params={
            "model_path": str(model),
            "particles": 30,
            "iterations": 3,
            "min_score": 0.0,
            "max_grasps": 10,
            "nms_translation_m": 0.0,
            "table_height_m": 0.0,
            "approach_origin_xy": origin,
            "max_approach_azimuth_rad": bound,
        },
    )
    scene = make_scene(np.random.default_rng(1234), cups=1, voxel_size_m=0.005)
    vol_msg = volume_to_msg(
        scene.volume.data, T_world_grid=scene.volume.T_world_grid, voxel_size_m=0.005, frame_id="world"
    )
    resp = graph.call(DetectGrasps, "/grasp_detector/detect_grasps", DetectGrasps.Request(volume=vol_msg), timeout=120)
    assert resp.success, resp.message
    poses = np.stack([pose_to_matrix(g.pose) for g in resp.grasps.grasps])
    ws = Workspace.around(scene.volume, approach_origin_xy=tuple(origin), max_approach_azimuth_rad=bound)
    assert len(poses) >= 3 and ws.approach_azimuth_ok(poses).all()
