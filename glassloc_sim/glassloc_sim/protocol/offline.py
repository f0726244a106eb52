"""One ``dlv`` trial of the protocol without the ROS graph: for tuning, and for a CI-sized check of the chain.

The same core code the nodes run, in one process, on the simulated graph's settings (config/launch/sim_graph.yaml):
the scene rendered from the executor's ``default_viewpoints`` with the emulator's camera, the DLV with the
dlv_builder's options, the grasp detector's method and limits, its perceived objects as the executor's obstacles,
:func:`glassloc_ros.arm.pick_place.plan_tray_pick` on each ranked grasp until one plans, the plan executed in
pybullet, and the table scored as the protocol scores it (:func:`glassloc_sim.protocol.table.score_trial`).
No ground truth reaches perception or planning; it scores the outcome.

Differences from the graph (so the protocol stays the measurement): the light fields are rendered directly
(the graph decodes the emulator's Lytro raw images; :func:`through_lenslet` does the same offline), the camera
sits exactly at the named viewpoints, and the arm starts at the last viewpoint, placed there directly (the graph
moves it there past ``viewpoint_keepout``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from glassloc_ros.grasp import DetectorConfig, GraspDetector, LikelihoodVolume
from glassloc_ros.world import World, load_world


@dataclass
class OfflineTrial:
    """What :func:`first_trial` did: the columns it saw, how many grasps were refused, and the protocol's score."""

    success: bool
    executed: bool
    object: str  # the object the trial is scored on ("" = none)
    reason: str
    refused: int
    columns: list[Any] = field(default_factory=list)


def deployed_camera_and_grid(d: dict):
    """(the emulator's camera, the dlv_builder's grid) of ``d``, a :func:`.graph.deployed_perception`."""
    from glassloc_ros.dlv import WorkspaceGrid
    from glassloc_ros.lightfield import LightFieldCamera

    p = d["dlv"]
    grid = WorkspaceGrid.from_box(tuple(p["workspace_min"]), tuple(p["workspace_max"]), float(p["voxel_size_m"]))
    return LightFieldCamera.scaled(d["camera"]["width"], d["camera"]["grid"]), grid


def through_lenslet(lf, *, seed: int = 0):
    """``lf`` as the graph's driver publishes it: encoded into the emulator's lenslet raw image (its calibration,
    no added noise) and decoded again, pose and stamp kept. The decoded views differ from the render by the
    lenslet model's resampling, most near occlusion edges and the image border (docs/lytro.md)."""
    import dataclasses

    from glassloc_ros.lytro.capture import LytroCalibration, encode_calibration, encode_capture
    from glassloc_ros.lytro.lenslet import LensletGeometry, white_image

    geom = LensletGeometry.for_camera(lf.camera)
    white = white_image(geom)
    data = encode_capture(lf, geom, noise_std=0.0, rng=np.random.default_rng(seed), white=white)
    decoded, _ = LytroCalibration(encode_calibration(geom, white=white)).decode(data, camera=lf.camera)
    return dataclasses.replace(decoded, T_world_cam=lf.T_world_cam, stamp_ns=lf.stamp_ns, capture_id=lf.capture_id)


def deployed_light_fields(spec, *, seed: int = 0, lenslet: bool = False, path=None) -> list:
    """``spec`` rendered from the launch file's capture viewpoints with its camera; ``lenslet``: each passed
    :func:`through_lenslet`, as the graph's captures are."""
    from glassloc_sim.grasp_data.viewpoints import named_viewpoints_world
    from glassloc_sim.protocol.graph import deployed_perception
    from glassloc_sim.render import render_lightfield

    d = deployed_perception(path)
    cam, _ = deployed_camera_and_grid(d)
    lfs = [
        render_lightfield(spec, cam, T, spp=d["camera"]["spp"], seed=seed + i, ground_truth=False)[0]
        for i, T in enumerate(named_viewpoints_world(d["viewpoints"]).values())
    ]
    return [through_lenslet(lf, seed=seed + i) for i, lf in enumerate(lfs)] if lenslet else lfs


def deployed_volume(spec, *, seed: int = 0, lenslet: bool = False, path=None) -> LikelihoodVolume:
    """``spec`` rendered from the launch file's capture viewpoints and camera (``lenslet``: through the capture
    path, :func:`through_lenslet`), built into its DLV."""
    from glassloc_ros.dlv import build_dlv
    from glassloc_sim.protocol.graph import deployed_perception, dlv_config

    d = deployed_perception(path)
    _, grid = deployed_camera_and_grid(d)
    lfs = deployed_light_fields(spec, seed=seed, lenslet=lenslet, path=path)
    dlv = build_dlv(lfs, grid, dlv_config(d["dlv"]), static_boxes=load_world().static_boxes())
    return LikelihoodVolume(dlv.volume, grid.T_world_grid, grid.voxel_size_m, grid.frame_id)


def deployed_detector_config(path=None) -> DetectorConfig:
    """The grasp detector's method and limits as the launch file starts it (the parameters a columns search uses)."""
    from glassloc_sim.protocol.graph import detector_config, load_sim_graph, node_parameters

    return detector_config(node_parameters(load_sim_graph(path)["grasp_detector"]))


def first_trial(
    spec, volume: LikelihoodVolume, *, max_attempts: int = 20, world: World | None = None, path=None
) -> OfflineTrial:
    """Detect on ``volume`` with the launch file's columns method, then plan and execute its grasps on ``spec``
    in pybullet until one plans (at most ``max_attempts``), and score the table."""
    from std_msgs.msg import Header

    from glassloc_ros.arm.execution import execute_plan
    from glassloc_ros.arm.grasp_plan import GraspPlanConfig, GraspPlanner
    from glassloc_ros.arm.kinematics import FetchKinematics
    from glassloc_ros.arm.pick_place import PickScene, plan_tray_pick
    from glassloc_ros.arm.trajectory import TrajectoryLimits
    from glassloc_ros.arm.viewpoints import load_viewpoints
    from glassloc_ros.nodes.arm_conversions import markers_to_objects
    from glassloc_ros.nodes.grasp_detector import object_markers
    from glassloc_sim.bridge.pick import pick_scene
    from glassloc_sim.bridge.robot import SimRobot
    from glassloc_sim.bridge.sim import FetchSim
    from glassloc_sim.protocol.graph import deployed_perception, load_sim_graph, node_parameters
    from glassloc_sim.protocol.table import score_trial, table_state

    world = world or load_world()
    cfg = deployed_detector_config(path)
    det = GraspDetector(None, cfg).detect(volume, max_grasps=max_attempts)
    arr = object_markers(Header(frame_id=world.frame_id), det.objects, float(cfg.table_height_m or 0.0))
    objects = markers_to_objects(arr, "base_link", world_frame=world.frame_id, T_world_base=world.T_world_base)
    kin, limits = FetchKinematics(), TrajectoryLimits.fetch()
    planner = GraspPlanner(kin, limits, GraspPlanConfig())
    T_bw = np.linalg.inv(world.T_world_base)
    with FetchSim(spec, T_world_base=world.T_world_base) as sim:
        full = pick_scene(sim)
        scene = PickScene(full.static, full.tray, full.table_top_z, objects)
        kin.set_obstacles([*full.static, *(full.tray.boxes() if full.tray else [])])
        bridge = node_parameters(load_sim_graph(path)["fetch_bridge"])
        sim.set_arm_positions(np.asarray(bridge["initial_positions"], dtype=np.float64))  # where the bridge starts
        last = load_viewpoints()[deployed_perception(path)["viewpoints"][-1]]
        _, q, fail = planner.move_to("viewpoint", sim.arm_positions(), last, frame="lf_camera_optical", finger=0.05)
        if q is None:
            raise RuntimeError(f"the last capture viewpoint is not reachable: {fail.reason if fail else ''}")
        sim.set_arm_positions(q)
        sim.step(int(0.5 / sim.dt))
        before = table_state(sim.object_poses(), spec)
        refused = 0
        for T, width in zip(det.poses, det.widths_m, strict=True):
            pp = plan_tray_pick(planner, sim.arm_positions(), T_bw @ T, float(width), scene)
            if not pp.success:
                refused += 1
                continue
            res = execute_plan(pp.plan, SimRobot(sim), limits)
            sim.step(int(1.0 / sim.dt))
            after = table_state(sim.object_poses(), spec)
            ok, key, why = score_trial(before, after, T[:3, 3])
            if not res.success:
                why += f" ({res.reason})"
            return OfflineTrial(ok, True, after[key].name if key else "", why, refused, det.objects)
    reason = det.reason if len(det.poses) == 0 else f"all {len(det.poses)} grasp(s) refused in planning"
    return OfflineTrial(False, False, "", reason, refused, det.objects)
