"""Graph test: the installed dlv_builder builds the "no depth fits" cue (fusion: nofit) and says so in the message."""

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters

from glassloc_msgs.srv import BuildVolume
from glassloc_ros.dlv import DLVConfig, WorkspaceGrid, build_dlv
from glassloc_ros.dlv.synthetic import LambertianScene, Plane, SolidTexture, look_at, render_lambertian
from glassloc_ros.lightfield import LightFieldCamera
from glassloc_ros.nodes.conversions import lightfield_from_msg, lightfield_to_msg, volume_from_msg

pytestmark = pytest.mark.graph

BOX_MIN, BOX_MAX, VOXEL = [-0.03, -0.03, -0.02], [0.03, 0.03, 0.02], 0.004
PARAMS = {"workspace_min": BOX_MIN, "workspace_max": BOX_MAX, "voxel_size_m": VOXEL, "num_depths": 16,
          "fusion": "nofit", "slice_heights_m": [0.0]}  # fmt: skip


def test_nofit_volume_over_the_graph(graph):
    cam = LightFieldCamera(width=32, height=32, cx=15.5, cy=15.5, grid=3)
    sc = LambertianScene(SolidTexture.random(np.random.default_rng(1234)), planes=[Plane((0, 0, 0), (0, 0, 1))])
    msgs = [
        lightfield_to_msg(render_lambertian(sc, cam, look_at(e, [0, 0, 0]), capture_id=f"cap{i}")[0], encoding="32FC3")
        for i, e in enumerate(([0.02, 0.01, 0.5], [0.2, 0.0, 0.45]))
    ]
    graph.start("glassloc_ros", "dlv_builder", params=PARAMS)
    srv = "/dlv_builder/build_volume"
    response = graph.call(BuildVolume, srv, BuildVolume.Request(light_fields=msgs), 120)
    assert response.success, response.message
    assert response.volume.fusion == "nofit" and not response.volume.reflection_suppressed
    volume, _, _ = volume_from_msg(response.volume)
    grid = WorkspaceGrid.from_box(BOX_MIN, BOX_MAX, VOXEL)
    expected = build_dlv([lightfield_from_msg(m) for m in msgs], grid, DLVConfig(num_depths=16, fusion="nofit"))
    np.testing.assert_allclose(volume, expected.volume, rtol=1e-6, atol=1e-7)
    assert 0.0 < volume.max() < 1.0
    # An unknown fusion is refused at the parameter; the node keeps the old one and keeps serving.
    bad = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value="nofit_product")
    refused = graph.call(SetParameters, "/dlv_builder/set_parameters",
                         SetParameters.Request(parameters=[Parameter(name="fusion", value=bad)]))  # fmt: skip
    assert not refused.results[0].successful and "fusion must be one of" in refused.results[0].reason
    again = graph.call(BuildVolume, srv, BuildVolume.Request(light_fields=msgs), 120)
    assert again.success and again.volume.fusion == "nofit"
    # The fixed-scene option: the node reads config/world.yaml's table and tray at start and builds with it.
    edge = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=2)
    on = graph.call(SetParameters, "/dlv_builder/set_parameters",
                    SetParameters.Request(parameters=[Parameter(name="cue_static_edge_px", value=edge)]))  # fmt: skip
    assert on.results[0].successful, on.results[0].reason
    masked = graph.call(BuildVolume, srv, BuildVolume.Request(light_fields=msgs), 120)
    assert masked.success, masked.message
    from glassloc_ros.world import load_world

    want = build_dlv([lightfield_from_msg(m) for m in msgs], grid, DLVConfig(num_depths=16, fusion="nofit",
                     cue_static_edge_px=2), static_boxes=load_world().static_boxes())  # fmt: skip
    np.testing.assert_allclose(volume_from_msg(masked.volume)[0], want.volume, rtol=1e-6, atol=1e-7)
