"""One run of the grasp-success protocol: a scene set up again, then trials until it is clear.

A run (:func:`run_scene`) perturbs the scene spec (:mod:`.scenes`), starts the simulated graph on it
(:class:`.graph.SimGraph`, every node a process on a private loopback domain), lets the objects settle, and picks
until every object is on the tray or the number of trials reaches the number of objects (the paper's stopping
rule). Every trial perceives again.

- ``dlv`` (the system): each trial is one goal of the executor's ``pick`` action (viewpoints, captures, DLV,
  detection, the ranked grasps tried until one plans). Nothing of the ground truth reaches perception or planning.
- ``gt-volume`` (oracle, the ceiling perception's volume sets): no capture; the ideal glass cue made from the
  ground truth (:func:`.volume.ground_truth_volume`: the glass's visual hull from the capture viewpoints) goes to
  the grasp detector's ``detect_grasps`` service, and its
  ranked grasps to ``execute_grasp`` one by one until one plans; the executor plans against the objects the
  detector perceived in it, as in ``dlv``.
- ``gt-grasps`` (oracle, the execution ceiling) and ``random`` (the floor): the grasps come from
  :mod:`.grasps` and go to the executor's ``execute_grasp`` service one by one until one plans, the same rule as
  the action's. No capture is made. ``gt-grasps`` also gives the executor the objects' true shapes
  (:data:`ORACLE_GRAPH_PARAMS`); ``random`` plans as ``dlv`` does.

A *trial* is a grasp the arm executed. A grasp refused while planning is a *planning refusal*, counted but not a
trial; a pick in which every grasp was refused (or none was found) is *idle*, and ``max_idle`` idle picks in a row
end the run. A trial succeeds when an object that was on the table lies on the tray after the place and no
object was knocked over or off the table (judged from the simulator's ``sim/object_poses``).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from glassloc_ros.world import World, load_world
from glassloc_sim.protocol.grasps import SourceGrasp, ground_truth_grasps, random_grasps
from glassloc_sim.protocol.scenes import perturb, run_seed
from glassloc_sim.protocol.table import ObjectState, score_trial, table_state
from glassloc_sim.scenes.spec import load_scene, save_scene

MODES = ("dlv", "gt-grasps", "gt-volume", "random")
ORACLE_MODES = ("gt-grasps", "gt-volume")
#: What an oracle mode takes from the ground truth besides its grasps: ``gt-grasps`` also plans against the
#: objects' true shapes (perfect perception of the obstacles), so that it measures what execution alone allows.
ORACLE_GRAPH_PARAMS = {
    "gt-grasps": {
        "arm_executor": {"object_poses_topic": "sim/object_poses", "object_poses_max_age_s": 2.0,
                         "object_poses_required": True},
    },
}  # fmt: skip


@dataclass
class Trial:
    trial: int
    object: str  # the glassware name of the object the trial is scored on ("" if none is near the grasp)
    key: str
    success: bool
    reason: str
    seconds: float
    perception_s: float | None
    refused: int
    grasp_world: list[float]  # x y z of the executed grasp (world)
    picture: str = ""


@dataclass
class RunRecord:
    scene: str
    run: int
    mode: str
    seed: int
    objects: list[str]
    trials: list[Trial] = field(default_factory=list)
    planning_refusals: int = 0
    idle_picks: int = 0
    placed: int = 0
    perception_s: list[float] = field(default_factory=list)
    camera_s: list[float] = field(default_factory=list)
    #: per pick (dlv mode): the glass voxel AUC of the volume the detector received, scored on the table as it was
    volume_auc: list[float] = field(default_factory=list)
    startup_s: float = 0.0
    wall_s: float = 0.0
    error: str = ""

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> RunRecord:
        d = dict(d)
        d["trials"] = [Trial(**t) for t in d.get("trials", [])]
        return cls(**d)


class _Poses:
    """The latest ground-truth object poses from the bridge (scoring only)."""

    def __init__(self, graph) -> None:
        from visualization_msgs.msg import MarkerArray

        from glassloc_ros.nodes.conversions import pose_to_matrix

        self._to_T = pose_to_matrix
        self.msg = None
        self.count = 0
        graph.node.create_subscription(MarkerArray, "sim/object_poses", self._on, 5)

    def _on(self, msg) -> None:
        self.msg, self.count = msg, self.count + 1

    def poses(self) -> dict[str, np.ndarray]:
        return {m.ns: self._to_T(m.pose) for m in self.msg.markers if m.id == 0 and m.ns != "base_link"}


def _settle(graph, poses: _Poses, seconds: float) -> dict[str, np.ndarray]:
    """Spin ``seconds`` (the objects come to rest), then a fresh pose message."""
    end = time.monotonic() + seconds
    graph.spin_until(lambda: time.monotonic() > end, seconds + 30, "the scene to settle")
    n = poses.count
    graph.spin_until(lambda: poses.count > n, 30, "fresh object poses")
    return poses.poses()


def run_scene(
    scene_file: Path,
    run: int,
    mode: str,
    *,
    seed: int,
    out_dir: Path,
    progress: Callable[[str], None],
    graph_params: dict[str, dict[str, Any]] | None = None,
    viewpoints: list[str] | None = None,
    max_attempts: int = 20,
    max_idle: int = 2,
    pick_timeout_s: float = 900.0,
    world: World | None = None,
    on_trial: Callable[[RunRecord, Trial], None] | None = None,
) -> RunRecord:
    """One run of ``scene_file`` in ``mode``; writes ``out_dir`` (scene.yaml, logs/, captures/, pictures)."""
    from glassloc_ros.testing.graph import GraphError, GraphHarness
    from glassloc_sim.protocol.graph import SimGraph

    if mode not in MODES:
        raise ValueError(f"unknown mode {mode!r}; modes: {', '.join(MODES)}")
    world = world or load_world()
    out_dir.mkdir(parents=True, exist_ok=True)
    base = load_scene(scene_file)
    s = run_seed(seed, base.name, run)
    spec = perturb(base, np.random.default_rng(s))
    scene_path = save_scene(spec, out_dir / "scene.yaml")
    rec = RunRecord(base.name, run, mode, s, [o.name for o in spec.objects])
    t_run = time.monotonic()
    rng = np.random.default_rng(s + 1)
    try:
        with GraphHarness(out_dir / "logs", node_name="protocol_planner") as h:
            params = {k: dict(v) for k, v in (graph_params or {}).items()}
            for node, changes in ORACLE_GRAPH_PARAMS.get(mode, {}).items():
                params.setdefault(node, {}).update(changes)
            graph = SimGraph(h, scene=scene_path, capture_dir=out_dir / "captures", params=params).start()
            rec.startup_s = round(graph.startup_s, 1)
            poses = _Poses(h)
            volumes: list[Any] = []
            pick_client = None
            if mode == "dlv":
                from rclpy.action import ActionClient

                from glassloc_msgs.action import Pick

                pick_client = ActionClient(h.node, Pick, "/arm_executor/pick")
                h.spin_until(pick_client.server_is_ready, 60, "the pick action server")
                from glassloc_msgs.msg import DepthLikelihoodVolume
                from glassloc_ros.nodes.dlv_builder import VOLUME_QOS

                h.node.create_subscription(DepthLikelihoodVolume, "depth_likelihood_volume", volumes.append,
                                           VOLUME_QOS)  # fmt: skip
            current = _settle(h, poses, 2.0)
            state = table_state(current, spec)
            n_objects = len(state)
            idle = 0
            while len(rec.trials) < n_objects and any(st.on_table for st in state.values()) and idle < max_idle:
                k = len(rec.trials) + 1
                t0 = time.monotonic()
                n_volumes = len(volumes)
                if mode == "dlv":
                    out = _pick(h, pick_client, viewpoints or [], max_attempts, pick_timeout_s, world)
                elif mode == "gt-volume":
                    msg = _ground_truth_volume_msg(graph, current, state, world)
                    volumes.append(msg)
                    out = _detect_and_execute(h, msg, max_attempts, world)
                else:
                    grasps = (ground_truth_grasps(current, state, world) if mode == "gt-grasps"
                              else random_grasps(rng, world, max_attempts))  # fmt: skip
                    out = _execute_ranked(h, grasps[:max_attempts] if mode == "random" else grasps, world)
                seconds = time.monotonic() - t0  # the trial, not its scoring
                if mode == "dlv" and len(volumes) > n_volumes:
                    auc = volume_glass_auc(volumes[-1], current, state)
                    if np.isfinite(auc):
                        rec.volume_auc.append(round(auc, 4))
                rec.planning_refusals += out["refused"]
                if out.get("perception_s") is not None:
                    rec.perception_s.append(round(out["perception_s"], 3))
                    rec.camera_s.append(round(out["camera_s"], 3))
                if not (out["executed"] and out["success"]) and len(volumes) > n_volumes:
                    _save_volume(out_dir / f"pick{len(rec.trials) + rec.idle_picks + 1}_volume.npz", volumes[-1])
                if not out["executed"]:
                    idle += 1
                    rec.idle_picks += 1
                    progress(f"{base.name} run {run} pick {k}: no trial ({out['message'][:160]})")
                    if mode == "gt-grasps":
                        break  # the oracle has no other grasps to offer
                    continue
                idle = 0
                after_poses = _settle(h, poses, 1.5)
                after = table_state(after_poses, spec)
                gxyz = np.asarray(out["grasp_world"][:3]) if out["grasp_world"] else np.full(3, np.nan)
                ok, key, why = score_trial(state, after, gxyz)
                reason = why if ok else f"{why} ({out['message'][:200]})"
                trial = Trial(k, after[key].name if key else "", key, ok, reason,
                              round(seconds, 1), out.get("perception_s"), out["refused"],
                              [round(float(v), 4) for v in gxyz])  # fmt: skip
                if not ok and volumes:
                    trial.picture = _failure_picture(out_dir / f"failed_trial{k}.png", volumes[-1], out, current, world)
                rec.trials.append(trial)
                rec.placed += int(ok)
                current, state = after_poses, after
                progress(f"{base.name} run {run} trial {k}: {trial.object or '-'} "
                         f"{'success' if ok else 'FAILED'} ({trial.seconds:.0f} s) {trial.reason[:120]}")  # fmt: skip
                if on_trial is not None:
                    on_trial(rec, trial)
    except GraphError as err:
        rec.error = str(err).splitlines()[0][:500]
        progress(f"{base.name} run {run}: graph error: {rec.error}")
    rec.wall_s = round(time.monotonic() - t_run, 1)
    (out_dir / "run.json").write_text(json.dumps(rec.to_json(), indent=2) + "\n")
    return rec


def _pick(graph, client, viewpoints: list[str], max_attempts: int, timeout_s: float, world: World) -> dict[str, Any]:
    """One goal of the executor's ``pick`` action (``client``, a ready ActionClient); the result as a dict."""
    from glassloc_msgs.action import Pick
    from glassloc_ros.nodes.conversions import pose_to_matrix
    from glassloc_ros.testing.graph import GraphError

    sent = client.send_goal_async(Pick.Goal(viewpoint_names=list(viewpoints), max_attempts=int(max_attempts)))
    graph.spin_until(sent.done, 30, "the pick goal to be accepted")
    handle = sent.result()
    if not handle.accepted:
        raise GraphError("the executor rejected the pick goal")
    fut = handle.get_result_async()
    graph.spin_until(fut.done, timeout_s, "the pick result")
    r = fut.result().result
    grasp_world: list[float] = []
    if r.executed:
        # The executed grasp is reported in base_link: back to the world for scoring and pictures.
        T = world.T_world_base @ pose_to_matrix(r.executed_grasp.pose)
        grasp_world = [*map(float, T[:3, 3])]
    return {"executed": bool(r.executed), "success": bool(r.success), "refused": int(r.refused),
            "message": r.message, "perception_s": float(r.perception_s), "camera_s": float(r.camera_s),
            "grasp_world": grasp_world, "grasp_msg": r.executed_grasp}  # fmt: skip


def _execute_ranked(graph, grasps: list[SourceGrasp], world: World) -> dict[str, Any]:
    """``execute_grasp`` with each grasp until one is not refused in planning (the pick action's rule)."""
    from glassloc_msgs.msg import Grasp
    from glassloc_msgs.srv import ExecuteGrasp
    from glassloc_ros.nodes.conversions import matrix_to_pose

    E = ExecuteGrasp.Response
    rejections = (E.UNREACHABLE, E.COLLISION, E.INVALID_REQUEST)
    refused, messages = 0, []
    for g in grasps:
        req = ExecuteGrasp.Request(grasp=Grasp(pose=matrix_to_pose(g.T_world_grasp), width_m=g.width_m, score=g.score))
        req.grasp_frame.frame_id = world.frame_id
        res = graph.call(ExecuteGrasp, "/arm_executor/execute_grasp", req, timeout=600.0)
        if not res.success and res.error_code in rejections:
            refused += 1
            messages.append(res.message[:80])
            continue
        return {"executed": True, "success": bool(res.success), "refused": refused, "message": res.message,
                "grasp_world": [*map(float, g.T_world_grasp[:3, 3])]}  # fmt: skip
    return {"executed": False, "success": False, "refused": refused, "grasp_world": [],
            "message": f"all {len(grasps)} grasp(s) refused: " + "; ".join(messages[:3])}  # fmt: skip


def _ground_truth_volume_msg(graph, poses: dict[str, np.ndarray], state: dict[str, ObjectState], world: World):
    """The ``gt-volume`` oracle's volume (:func:`.volume.ground_truth_volume`) on the dlv_builder's grid, from the
    executor's capture viewpoints and the emulator's camera, stated as a cue of the builder's options."""
    from glassloc_ros.dlv.grid import WorkspaceGrid
    from glassloc_ros.lightfield import LightFieldCamera
    from glassloc_ros.nodes.conversions import volume_to_msg
    from glassloc_sim.grasp_data.viewpoints import named_viewpoints_world
    from glassloc_sim.protocol.graph import deployed_perception, node_parameters
    from glassloc_sim.protocol.volume import ground_truth_volume

    p = node_parameters(graph.entries["dlv_builder"]).__getitem__  # its params files, then the run's changes
    names = node_parameters(graph.entries["arm_executor"])["default_viewpoints"]
    cam = deployed_perception()["camera"]
    grid = WorkspaceGrid.from_box(p("workspace_min"), p("workspace_max"), float(p("voxel_size_m")),
                                  frame_id=world.frame_id)  # fmt: skip
    views = list(named_viewpoints_world(names).values())
    camera = LightFieldCamera.scaled(cam["width"], cam["grid"])
    vol = ground_truth_volume(grid, poses, state, camera, views, min_views=int(p("cue_min_views")))
    return volume_to_msg(vol, T_world_grid=grid.T_world_grid, voxel_size_m=grid.voxel_size_m, frame_id=grid.frame_id,
                         normalisation=p("normalisation"), ray_range=p("ray_range"),
                         cost_window_px=int(p("cost_window_px")), fusion=p("fusion"))  # fmt: skip


def _detect_and_execute(graph, volume_msg, max_attempts: int, world: World) -> dict[str, Any]:
    """``detect_grasps`` on ``volume_msg`` (the detector publishes what it perceived before it answers), then
    :func:`_execute_ranked` on its grasps."""
    from glassloc_msgs.srv import DetectGrasps
    from glassloc_ros.nodes.conversions import pose_to_matrix

    res = graph.call(DetectGrasps, "/grasp_detector/detect_grasps",
                     DetectGrasps.Request(volume=volume_msg, max_grasps=max_attempts), timeout=120.0)  # fmt: skip
    if not res.success or not res.grasps.grasps:
        return {"executed": False, "success": False, "refused": 0, "grasp_world": [],
                "message": f"grasp detection failed: {res.message}"}  # fmt: skip
    frame = res.grasps.header.frame_id
    if frame not in (world.frame_id, "base_link"):
        raise ValueError(f"detect_grasps answered in frame {frame!r}")
    T = world.T_world_base if frame == "base_link" else np.eye(4)
    grasps = [SourceGrasp(T @ pose_to_matrix(g.pose), float(g.width_m), float(g.score)) for g in res.grasps.grasps]
    return _execute_ranked(graph, grasps, world)


def volume_glass_auc(volume_msg, poses: dict[str, np.ndarray], state: dict[str, ObjectState]) -> float:
    """Glass voxel AUC (:func:`glassloc_ros.dlv.evaluation.glass_voxel_auc`) of a received volume against the
    objects still on the table where the simulator has them (scoring only; NaN when none lies in the box)."""
    from glassloc_ros.dlv.evaluation import glass_voxel_auc
    from glassloc_ros.dlv.grid import WorkspaceGrid
    from glassloc_ros.nodes.conversions import volume_from_msg
    from glassloc_sim.bridge.pick import object_name
    from glassloc_sim.render.ground_truth import glass_world_mesh

    vol, T_world_grid, voxel = volume_from_msg(volume_msg)
    grid = WorkspaceGrid(T_world_grid, voxel, vol.shape)
    meshes = [glass_world_mesh(i, object_name(key), T) for i, (key, T) in enumerate(sorted(poses.items()))
              if key in state and state[key].on_table]  # fmt: skip
    return glass_voxel_auc(vol, grid, meshes) if meshes else float("nan")


def _save_volume(path: Path, volume_msg) -> None:
    """The volume the detector received for a pick that did not place an object (``np.load``: data,
    T_world_grid, voxel_size_m), for a reader who wants to look at what perception saw."""
    from glassloc_ros.nodes.conversions import volume_from_msg

    data, T, voxel = volume_from_msg(volume_msg)
    np.savez_compressed(path, data=data.astype(np.float16), T_world_grid=T, voxel_size_m=voxel)


def _failure_picture(path: Path, volume_msg, out: dict, poses: dict[str, np.ndarray], world: World) -> str:
    """The failed trial's grasp on the DLV's top-down maximum projection, with the true objects (ground truth,
    for the reader only) as circles."""
    import cv2

    from glassloc_ros.grasp.pictures import grasps_on_volume, write_png
    from glassloc_ros.grasp.volume import LikelihoodVolume
    from glassloc_ros.nodes.conversions import pose_to_matrix, volume_from_msg
    from glassloc_sim.bridge.pick import object_name, object_obstacle

    vol, T_world_grid, voxel = volume_from_msg(volume_msg)
    lv = LikelihoodVolume(vol, T_world_grid, voxel, "world")
    scale = 3
    if out.get("grasp_msg") is not None:
        T = world.T_world_base @ pose_to_matrix(out["grasp_msg"].pose)
        img = grasps_on_volume(lv, T[None], np.array([1.0]), scale=scale)
    else:
        img = grasps_on_volume(lv, np.zeros((0, 4, 4)), np.zeros(0), scale=scale)
    for key, T in poses.items():
        ob = object_obstacle(object_name(key), T, key=key)
        r = ob.size[0] if ob.kind == "cylinder" else 0.5 * float(np.hypot(ob.size[0], ob.size[1]))
        c = lv.world_to_index(T[:3, 3][None])[0]
        centre = (int((c[0] + 0.5) * scale), int((c[1] + 0.5) * scale))
        cv2.circle(img, centre, max(2, int(r / voxel * scale)), (255, 160, 0), 1, cv2.LINE_AA)
        cv2.putText(img, key, (centre[0] + 4, centre[1]), cv2.FONT_HERSHEY_SIMPLEX, 0.35, (255, 200, 0), 1)
    return str(write_png(path, img))


__all__ = ["MODES", "ORACLE_MODES", "RunRecord", "Trial", "run_scene", "volume_glass_auc"]
