"""Graph test: the installed dlv_builder fuses light fields across processes and rejects bad input."""

import time

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from sensor_msgs.msg import Image
from std_srvs.srv import Trigger

from glassloc_msgs.msg import DepthLikelihoodVolume
from glassloc_msgs.msg import LightField as LightFieldMsg
from glassloc_msgs.srv import BuildVolume
from glassloc_ros.dlv import DLVConfig, WorkspaceGrid, build_dlv
from glassloc_ros.dlv.pictures import height_slices
from glassloc_ros.dlv.synthetic import LambertianScene, Plane, SolidTexture, look_at, render_lambertian
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_ros.nodes.conversions import lightfield_from_msg, lightfield_to_msg, volume_from_msg
from glassloc_ros.nodes.dlv_builder import VOLUME_QOS
from glassloc_ros.nodes.lightfield_player import LIGHT_FIELD_QOS

pytestmark = pytest.mark.graph

BOX_MIN, BOX_MAX, VOXEL = [-0.03, -0.03, -0.02], [0.03, 0.03, 0.02], 0.004
PARAMS = {
    "workspace_min": BOX_MIN,
    "workspace_max": BOX_MAX,
    "voxel_size_m": VOXEL,
    "num_depths": 16,
    "tau": 1e-4,
    "slice_heights_m": [0.0, 0.012],
}


def light_field_msgs():
    cam = LightFieldCamera(width=32, height=32, cx=15.5, cy=15.5, grid=3)
    sc = LambertianScene(SolidTexture.random(np.random.default_rng(1234)), planes=[Plane((0, 0, 0), (0, 0, 1))])
    eyes = ([0.02, 0.01, 0.5], [0.2, 0.0, 0.45])
    return [
        lightfield_to_msg(render_lambertian(sc, cam, look_at(e, [0, 0, 0]), capture_id=f"cap{i}")[0], encoding="32FC3")
        for i, e in enumerate(eyes)
    ]


def test_build_volume_from_request_and_buffer(graph):
    msgs = light_field_msgs()
    graph.start("glassloc_ros", "dlv_builder", params=PARAMS)
    response = graph.call(BuildVolume, "/dlv_builder/build_volume", BuildVolume.Request(light_fields=msgs), 120)
    assert response.success, response.message
    volume, T_world_grid, voxel = volume_from_msg(response.volume)
    # The node's volume is the core's (conversion is a reshape): compare with an in-process build.
    grid = WorkspaceGrid.from_box(BOX_MIN, BOX_MAX, VOXEL)
    expected = build_dlv([lightfield_from_msg(m) for m in msgs], grid, DLVConfig(num_depths=16, tau=1e-4)).volume
    np.testing.assert_allclose(volume, expected, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(T_world_grid, grid.T_world_grid, atol=1e-12)
    assert voxel == VOXEL and list(response.volume.capture_ids) == ["cap0", "cap1"]
    assert response.volume.reflection_suppressed and response.build_seconds > 0
    assert response.volume.normalisation == "eq3"  # the node's default, stated in the message for the detector
    stated = response.volume
    assert (stated.ray_range, stated.cost_window_px, stated.fusion) == ("viewpoint", 1, "sum")  # and the others

    # Buffered path: publish both light fields on the topic, then build with an empty request.
    pub = graph.node.create_publisher(LightFieldMsg, "/light_field", LIGHT_FIELD_QOS)
    graph.wait_for_subscribers("/light_field")
    for m in msgs:
        pub.publish(m)
    # Delivery is asynchronous: build until both buffered light fields are in (each call spins the test node).
    for _ in range(50):
        buffered = graph.call(BuildVolume, "/dlv_builder/build_volume", BuildVolume.Request())
        if buffered.success and len(buffered.volume.capture_ids) == 2:
            break
        until = time.monotonic() + 0.2
        graph.spin_until(lambda until=until: time.monotonic() > until, 5, "a pause")
    assert buffered.success, buffered.message
    assert sorted(buffered.volume.capture_ids) == ["cap0", "cap1"]
    latched = graph.wait_for_messages("/depth_likelihood_volume", DepthLikelihoodVolume, qos=VOLUME_QOS)
    assert latched[0].size_x == grid.shape[0]
    mip = graph.wait_for_messages("/depth_likelihood_volume/mip_xy", Image, qos=VOLUME_QOS)[0]
    assert (mip.encoding, mip.height, mip.width) == ("mono8", grid.shape[1], grid.shape[0])
    # Slices at the configured heights: the latched image is the core's slice of the published volume.
    buffered_volume, _, _ = volume_from_msg(latched[0])
    for i, height in enumerate(PARAMS["slice_heights_m"]):
        img = graph.wait_for_messages(f"/depth_likelihood_volume/slice_xy_{i}", Image, qos=VOLUME_QOS)[0]
        (expected,) = height_slices(buffered_volume, grid, [height])
        got = np.frombuffer(bytes(img.data), np.uint8).reshape(img.height, img.width)
        assert img.encoding == "mono8" and got.shape == (grid.shape[1], grid.shape[0])
        np.testing.assert_array_equal(got, expected)
    assert expected.max() > 0
    # clear_buffer empties the buffer after a successful build: the next build has zero views.
    assert graph.call(BuildVolume, "/dlv_builder/build_volume", BuildVolume.Request(clear_buffer=True)).success
    empty = graph.call(BuildVolume, "/dlv_builder/build_volume", BuildVolume.Request())
    assert not empty.success and "zero viewpoints" in empty.message


def test_bad_input_answers_false_and_keeps_serving(graph):
    msgs = light_field_msgs()
    graph.start("glassloc_ros", "dlv_builder", params=PARAMS)
    srv = "/dlv_builder/build_volume"

    nan_pose = light_field_msgs()[0]
    nan_pose.camera_pose.position.x = float("nan")
    bad = graph.call(BuildVolume, srv, BuildVolume.Request(light_fields=[nan_pose]), 60)
    assert not bad.success and "NaN" in bad.message

    small = LightFieldCamera(width=16, height=16, cx=7.5, cy=7.5, grid=3)
    sc = LambertianScene(SolidTexture.random(np.random.default_rng(1)), planes=[Plane((0, 0, 0), (0, 0, 1))])
    other = lightfield_to_msg(render_lambertian(sc, small, look_at([0, 0, 0.5], [0, 0, 0]))[0], encoding="32FC3")
    mixed = graph.call(BuildVolume, srv, BuildVolume.Request(light_fields=[msgs[0], other]))
    assert not mixed.success and "mismatched" in mixed.message

    truncated = light_field_msgs()[0]
    truncated.views = truncated.views[:5]
    short = graph.call(BuildVolume, srv, BuildVolume.Request(light_fields=[truncated]))
    assert not short.success and "views" in short.message

    cleared = graph.call(Trigger, "/dlv_builder/clear", Trigger.Request())
    assert cleared.success
    zero = graph.call(BuildVolume, srv, BuildVolume.Request())
    assert not zero.success and "zero viewpoints" in zero.message

    # A grid that does not fit the memory budget.
    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=0.00005)
    set_resp = graph.call(
        SetParameters,
        "/dlv_builder/set_parameters",
        SetParameters.Request(parameters=[Parameter(name="voxel_size_m", value=value)]),
    )
    assert set_resp.results[0].successful
    huge = graph.call(BuildVolume, srv, BuildVolume.Request(light_fields=msgs))
    assert not huge.success and "budget" in huge.message

    value = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=VOXEL)
    graph.call(
        SetParameters,
        "/dlv_builder/set_parameters",
        SetParameters.Request(parameters=[Parameter(name="voxel_size_m", value=value)]),
    )

    def set_ray_range(name: str) -> bool:
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=name)
        request = SetParameters.Request(parameters=[Parameter(name="ray_range", value=value)])
        return graph.call(SetParameters, "/dlv_builder/set_parameters", request).results[0].successful

    assert not set_ray_range("box")  # refused by the parameter callback
    assert set_ray_range("workspace")
    good = graph.call(BuildVolume, srv, BuildVolume.Request(light_fields=msgs), 120)
    assert good.success, good.message
    volume, _, _ = volume_from_msg(good.volume)
    grid = WorkspaceGrid.from_box(BOX_MIN, BOX_MAX, VOXEL)
    cfg = DLVConfig(num_depths=16, tau=1e-4, ray_range="workspace")
    expected = build_dlv([lightfield_from_msg(m) for m in msgs], grid, cfg).volume
    np.testing.assert_allclose(volume, expected, rtol=1e-5, atol=1e-7)
    assert good.volume.ray_range == "workspace"  # what the volume was built with, for the grasp detector
    assert graph.processes[0].alive()
