"""The protocol's dlv trial without the graph (glassloc_sim.protocol.offline), on a shipped scene.

The chain the simulated graph runs, in one process: scene D rendered from the launch file's capture viewpoints,
its cue volume, the columns method, the perceived cylinders as obstacles, the first grasp that plans executed in
pybullet. The check fails when perception, grasp shaping or planning regresses: both glasses must be found within
1.5 cm (ground truth scores, it never plans) and the trial must put one on the tray without knocking the other.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from glassloc_ros.arm.description import config_dir
from glassloc_sim.protocol.offline import deployed_detector_config, deployed_volume, first_trial
from glassloc_sim.scenes import load_scene

pytestmark = [pytest.mark.timeout(600)]


def test_the_launch_files_detector_is_the_columns_method_with_the_robots_limits():
    cfg = deployed_detector_config()
    assert cfg.method == "columns" and cfg.table_height_m == 0.0 and cfg.approach_origin_xy is not None


def test_scene_d_first_trial_puts_a_glass_on_the_tray():
    spec = load_scene(config_dir() / "scenes" / "scene_d.yaml")
    trial = first_trial(spec, deployed_volume(spec, seed=0))
    upright = [c for c in trial.columns if c.upright]
    for o in spec.objects:
        d = min(np.hypot(c.xy[0] - o.pose.position[0], c.xy[1] - o.pose.position[1]) for c in upright)
        assert d < 0.015, (o.name, [c.xy for c in upright])
    assert trial.executed and trial.success, trial
    assert trial.object in {o.name for o in spec.objects}


def test_through_lenslet_keeps_the_pose_and_resamples_the_views_as_a_capture_does():
    from glassloc_ros.lightfield import LightFieldCamera
    from glassloc_ros.lytro.quality import psnr_db
    from glassloc_ros.lytro.synthetic import plane_lightfield
    from glassloc_sim.protocol.offline import through_lenslet

    cam = LightFieldCamera(width=32, height=32, fx=100.0, fy=100.0, cx=15.5, cy=15.5, baseline_m=2e-3)
    lf = plane_lightfield(cam, depth_m=0.3)
    lf = dataclasses.replace(lf, T_world_cam=np.eye(4), stamp_ns=123, capture_id="c-1")
    lf.T_world_cam[:3, 3] = (0.1, -0.2, 0.5)
    out = through_lenslet(lf)
    assert out.views.shape == lf.views.shape and out.camera == lf.camera
    np.testing.assert_array_equal(out.T_world_cam, lf.T_world_cam)
    assert (out.stamp_ns, out.capture_id) == (123, "c-1")
    psnr = [psnr_db(out.views[s, t], lf.views[s, t]) for s in range(cam.grid) for t in range(cam.grid)]
    assert np.median(psnr) > 35, np.median(psnr)
    assert not np.array_equal(out.views, lf.views)  # it went through the lenslet model
