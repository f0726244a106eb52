#!/usr/bin/env python3
"""The simulated GlassLoc pick demo: the whole node graph as separate processes, driven like a task planner.

Starts the simulated graph of ``config/launch/sim_graph.yaml`` (``glassloc_sim.protocol.graph.SimGraph``):
``fetch_bridge`` (pybullet Fetch + a scene), ``lytro_emulator`` (Mitsuba light fields at the arm's camera pose),
``lytro_driver``, ``dlv_builder``, ``grasp_detector`` (shipped model) and ``arm_executor``, each a process on a
private loopback-only DDS domain, with the settings of the grasp-success protocol's ``dlv`` mode: nothing of the
simulator's ground truth reaches perception or planning (the fixed table-top workspace of config/world.yaml, the
executor planning against the table, the tray and the grasped object's stand-in, the base pose from
config/world.yaml). Then it sends ONE goal to the executor's ``pick`` action (``/arm_executor/pick``,
glassloc_msgs/Pick) and prints its feedback: for each named viewpoint move + capture; build the volume; detect
grasps; execute the best one, the next ranked one while the executor refuses them in planning. The pictures come
from the graph's latched topics (``light_field``, ``depth_likelihood_volume``, ``grasps``). Writes pictures, node
logs and ``summary.json`` (each stage's success, message and seconds, from the feedback; the action's result,
with its perception seconds) into the output folder. Whether the object reached the tray is the simulator's to
say: ``summary.json`` ``on_tray`` lists the objects there at the end (ground truth, read after the pick, for
the reader only).

Exit code: 0 when every stage ran and answered (even if the grasp itself failed); 1 when a stage could not run
because an earlier one failed; 2 when a node died or the action did not answer in time; 130 on Ctrl-C (the pick
goal is cancelled first). Every process is stopped (SIGINT, then SIGTERM/SIGKILL) in all cases.

Run: ``. scripts/activate && python scripts/demo_sim.py [--out out/demo] [--scene config/scenes/scene_a.yaml]``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.qos import QoSProfile
from visualization_msgs.msg import MarkerArray

from glassloc_msgs.action import Pick
from glassloc_msgs.msg import DepthLikelihoodVolume, GraspArray, LightField
from glassloc_ros.dlv.cost import NORMALISATIONS
from glassloc_ros.dlv.pictures import projections, to_u8
from glassloc_ros.grasp.pictures import grasps_on_volume, write_png
from glassloc_ros.grasp.volume import LikelihoodVolume
from glassloc_ros.nodes.conversions import lightfield_from_msg, pose_to_matrix, volume_from_msg
from glassloc_ros.nodes.dlv_builder import VOLUME_QOS
from glassloc_ros.nodes.grasp_detector import LATCHED_QOS
from glassloc_ros.nodes.lytro_driver import LIGHT_FIELD_QOS
from glassloc_ros.testing.graph import GraphError, GraphHarness
from glassloc_ros.world import load_world
from glassloc_sim.protocol.graph import SimGraph

ROOT = Path(__file__).resolve().parents[1]
# summary.json stage names per action feedback stage (the names the service-by-service demo used).
STAGE_NAMES = {"moving_to_viewpoint": "move_to_viewpoint", "capturing": "capture", "building_volume": "build_volume",
               "detecting": "detect_grasps", "executing": "execute_grasp"}  # fmt: skip


def log(text: str) -> None:
    print(f"[demo {time.strftime('%H:%M:%S')}] {text}", flush=True)


def approach_azimuth_deg(T_world_grasp: np.ndarray, base_xy: np.ndarray) -> float | None:
    """Angle (degrees) between a grasp's approach heading and the base-to-grasp direction on world xy, the
    quantity the detector's ``max_approach_azimuth_rad`` bounds; None for a near-vertical approach."""
    heading = T_world_grasp[:2, 0]
    outward = T_world_grasp[:2, 3] - base_xy
    if np.linalg.norm(heading) < 0.1 or np.linalg.norm(outward) < 1e-9:
        return None
    c = float(heading @ outward / (np.linalg.norm(heading) * np.linalg.norm(outward)))
    return round(math.degrees(math.acos(min(1.0, max(-1.0, c)))), 1)


def default_viewpoints() -> list[str]:
    """The executor's ``default_viewpoints`` as the simulated graph starts it (config/launch/sim_graph.yaml): what a
    goal naming none captures from."""
    from glassloc_sim.protocol.graph import deployed_perception

    return deployed_perception()["viewpoints"]


def graph_changes(args: argparse.Namespace) -> tuple[dict[str, dict[str, Any]], dict[str, Any]]:
    """The demo's command-line changes to the launch file: node parameters and emulator options, only those
    given (the launch file's DLV options are the ones its grasp detector was set up for; test_sim_graph_config
    checks them against its model)."""

    def given(**kw: Any) -> dict[str, Any]:
        return {k: v for k, v in kw.items() if v is not None}

    params: dict[str, dict[str, Any]] = {
        "fetch_bridge": given(real_time_factor=args.rtf),
        "dlv_builder": given(voxel_size_m=args.voxel, num_depths=args.depths, normalisation=args.normalisation),
        "grasp_detector": given(particles=args.particles, iterations=args.iterations, max_grasps=args.max_grasps,
                                dlv_normalisation=args.normalisation),
    }  # fmt: skip
    return params, given(grid=args.grid, width=args.width, spp=args.spp)


class PickRecords:
    """Turns the pick action's feedback into per-stage records for summary.json (and prints each line)."""

    def __init__(self) -> None:
        self.records: list[dict[str, Any]] = []
        self.lines: list[dict[str, Any]] = []
        self._t0: float | None = None

    def on_feedback(self, msg: Any) -> None:
        fb = msg.feedback
        log(f"[{fb.progress:4.0%}] {fb.stage}: {fb.detail}")
        self.lines.append({"stage": fb.stage, "progress": round(float(fb.progress), 4), "detail": fb.detail})
        item, _, rest = fb.detail.partition(": ")
        status, _, message = rest.partition(": ")
        if status == "started":
            self._t0 = time.monotonic()
            return
        name = STAGE_NAMES.get(fb.stage, fb.stage)
        if fb.stage in ("moving_to_viewpoint", "capturing"):
            name = f"{name}:{item}"
        elif fb.stage == "executing":
            k = int(item.split()[1].split("/")[0]) if item.startswith("grasp ") else 1
            if status == "done":
                return
            name = name if k == 1 else f"{name}:{k}"
        seconds = time.monotonic() - self._t0 if self._t0 is not None else 0.0
        self.records.append({"stage": name, "answered": status in ("ok", "failed"), "success": status == "ok",
                             "message": message or status, "seconds": round(seconds, 3)})  # fmt: skip

    def skip(self, stage: str, why: str) -> None:
        self.records.append({"stage": stage, "answered": False, "success": False, "message": why, "seconds": 0.0})
        log(f"{stage}: not run: {why}")


def error_name(code: int) -> str:
    """The Pick result constant's name for ``code``."""
    R = Pick.Result
    names = [k for k in dir(R) if k.isupper() and isinstance(getattr(R, k), int) and getattr(R, k) == code]
    return names[0] if names else str(code)


def centre_view_png(path: Path, light_field_msg: Any) -> None:
    lf = lightfield_from_msg(light_field_msg)
    c = lf.views.shape[0] // 2
    rgb = np.clip(lf.views[c, c], 0.0, 1.0)
    img = (rgb[..., ::-1] * 255.0 + 0.5).astype(np.uint8)
    write_png(path, cv2.resize(img, (img.shape[1] * 4, img.shape[0] * 4), interpolation=cv2.INTER_NEAREST))


def volume_pngs(out: Path, volume: np.ndarray, T_world_grid: np.ndarray, voxel: float) -> list[Path]:
    """MIPs and horizontal slices (4 px per voxel, one common peak) of the DLV."""
    peak = float(volume.max()) if volume.size else 0.0
    zoom = 4

    def big(img: np.ndarray) -> np.ndarray:
        return cv2.resize(img, (img.shape[1] * zoom, img.shape[0] * zoom), interpolation=cv2.INTER_NEAREST)

    paths = [write_png(out / f"dlv_{k}.png", big(v)) for k, v in projections(volume, peak).items()]
    for h in (0.02, 0.06, 0.10):
        iz = round((h - T_world_grid[2, 3]) / voxel)
        if 0 <= iz < volume.shape[2]:
            img = to_u8(volume[:, :, iz].T[::-1], peak)
            paths.append(write_png(out / f"dlv_slice_z{round(h * 1000):03d}mm.png", big(img)))
    return paths


def run_demo(args: argparse.Namespace) -> int:
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    world = load_world()
    base_xy = np.array(world.base_xyz_yaw[:2])
    summary: dict[str, Any] = {"scene": str(args.scene), "workspace_min": list(world.workspace_min),
                               "workspace_max": list(world.workspace_max), "stages": [], "outcome": "",
                               "exit_code": None}  # fmt: skip
    t_start = time.monotonic()
    code = 0
    stages: PickRecords | None = None

    def write_summary() -> None:
        summary["stages"] = stages.records if stages else []
        summary["total_seconds"] = round(time.monotonic() - t_start, 1)
        (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")

    try:
        with GraphHarness(out / "logs", node_name="demo_task_planner") as graph:
            stages = PickRecords()
            log(f"starting the graph on ROS_DOMAIN_ID={graph.domain_id} (logs in {out / 'logs'})")
            t0 = time.monotonic()
            params, emulator = graph_changes(args)
            sim = SimGraph(graph, scene=args.scene, capture_dir=out / "captures", params=params, emulator=emulator)
            sim.start()
            log(f"lytro_emulator serves on 127.0.0.1:{sim.port}")
            summary["startup_seconds"] = round(time.monotonic() - t0, 1)
            summary["approach_origin_xy"] = sim.param("grasp_detector", "approach_origin_xy")
            summary["max_approach_azimuth_rad"] = sim.param("grasp_detector", "max_approach_azimuth_rad")
            log(f"graph up in {summary['startup_seconds']} s; workspace {list(world.workspace_min)} .. "
                f"{list(world.workspace_max)}")  # fmt: skip
            objects: list[Any] = []
            n_obj = graph.node
            n_obj.create_subscription(MarkerArray, "sim/object_poses", objects.append, 5)

            # The pictures' sources: the graph's latched topics (the action's result carries only the grasp).
            got: dict[str, list[Any]] = {"lf": [], "volume": [], "grasps": []}
            n = graph.node
            n.create_subscription(LightField, "light_field", got["lf"].append, LIGHT_FIELD_QOS)
            n.create_subscription(DepthLikelihoodVolume, "depth_likelihood_volume", got["volume"].append, VOLUME_QOS)
            n.create_subscription(GraspArray, "grasps", got["grasps"].append, LATCHED_QOS)
            client = ActionClient(n, Pick, "/arm_executor/pick", feedback_sub_qos_profile=QoSProfile(depth=100))
            graph.spin_until(client.server_is_ready, 60, "the /arm_executor/pick action server")

            goal = Pick.Goal(viewpoint_names=list(args.viewpoints), max_attempts=max(1, args.attempts))
            viewpoints = list(args.viewpoints) or default_viewpoints()
            log(f"pick goal: viewpoints {goal.viewpoint_names}, up to {goal.max_attempts} grasp(s)")
            sent = client.send_goal_async(goal, feedback_callback=stages.on_feedback)
            graph.spin_until(sent.done, 30, "the pick goal to be accepted")
            handle = sent.result()
            if not handle.accepted:
                raise GraphError("the executor rejected the pick goal")
            result_future = handle.get_result_async()
            try:
                graph.spin_until(result_future.done, 1800, "the pick result")
            except KeyboardInterrupt:
                log("Ctrl-C: cancelling the pick goal ...")
                cancel = handle.cancel_goal_async()
                with contextlib.suppress(GraphError):
                    graph.spin_until(lambda: cancel.done() and result_future.done(), 30, "the cancelled pick")
                raise
            wrapped = result_future.result()
            res = wrapped.result
            # Feedback is a topic, the result a service: the last feedback line may arrive just after the result.
            # The executor's last line before a result always ends a stage (not "started").
            with contextlib.suppress(GraphError):
                graph.spin_until(lambda: not stages.lines or not stages.lines[-1]["detail"].endswith(": started"),
                                 10, "the last feedback line")  # fmt: skip
            summary["pick"] = {
                "status": int(wrapped.status), "success": bool(res.success), "error_code": int(res.error_code),
                "error": error_name(res.error_code), "message": res.message, "attempts": int(res.attempts),
                "max_attempts": int(goal.max_attempts), "refused": int(res.refused), "executed": bool(res.executed),
                "perception_s": round(res.perception_s, 2), "capture_s": round(res.capture_s, 2),
                "camera_s": round(res.camera_s, 2), "volume_s": round(res.volume_s, 2),
                "detect_s": round(res.detect_s, 2), "feedback": stages.lines,
            }  # fmt: skip
            log(f"pick result: {error_name(res.error_code)} after {res.attempts} attempt(s): {res.message}")
            log(
                f"perception {res.perception_s:.1f} s (download + decode {res.capture_s:.1f} s, DLV "
                f"{res.volume_s:.1f} s, detection {res.detect_s:.1f} s; camera / rendering {res.camera_s:.1f} s apart)"
            )
            # The simulator's word on the outcome (ground truth, read after the pick; it never reached the pick).
            with contextlib.suppress(GraphError):
                n0 = len(objects)
                graph.spin_until(lambda: len(objects) > n0 + 10, 15, "the simulator's object poses")
            if objects:
                from glassloc_sim.protocol.table import table_state
                from glassloc_sim.scenes.spec import load_scene

                poses = {m.ns: pose_to_matrix(m.pose) for m in objects[-1].markers if m.id == 0 and m.ns != "base_link"}
                state = table_state(poses, load_scene(args.scene))
                summary["on_tray"] = sorted(k for k, v in state.items() if v.on_tray)
                log(f"on the tray (simulator): {summary['on_tray'] or 'nothing'}")

            # Stages the pick did not reach (it stops at the first failing one).
            done = {r["stage"] for r in stages.records}
            planned = [f"{s}:{vp}" for vp in viewpoints for s in ("move_to_viewpoint", "capture")]
            for name in [*planned, "build_volume", "detect_grasps", "execute_grasp"]:
                if name not in done:
                    stages.skip(name, f"{error_name(res.error_code)}: {res.message}")

            # Pictures from the topics (give late latched messages a moment).
            ok = [r["stage"] for r in stages.records if r["success"]]
            want = {"lf": sum(n.startswith("capture:") for n in ok), "volume": int("build_volume" in ok),
                    "grasps": int("detect_grasps" in ok)}  # fmt: skip
            with contextlib.suppress(GraphError):
                graph.spin_until(lambda: all(len(got[k]) >= v for k, v in want.items()), 15, "the latched topics")
            captured = [r["stage"].split(":", 1)[1] for r in stages.records
                        if r["stage"].startswith("capture:") and r["success"]]  # fmt: skip
            for vp, lf_msg in zip(captured, got["lf"], strict=False):  # the driver publishes in capture order
                centre_view_png(out / f"capture_{vp}_centre.png", lf_msg)
            if got["volume"]:
                vol, T_world_grid, voxel = volume_from_msg(got["volume"][-1])
                volume_pngs(out, vol, T_world_grid, voxel)
                # The volume itself, for offline looks (glassloc_ros.grasp.LikelihoodVolume(data, T_world_grid, ...)).
                np.savez_compressed(out / "volume.npz", data=vol, T_world_grid=T_world_grid, voxel_size_m=voxel,
                                    normalisation=got["volume"][-1].normalisation,
                                    ray_range=got["volume"][-1].ray_range)  # fmt: skip
                summary["volume_shape"] = list(vol.shape)
                if got["grasps"]:
                    arr = got["grasps"][-1]
                    ranked = list(arr.grasps)
                    frame = arr.header.frame_id or "world"
                    summary["grasp_frame"] = frame
                    summary["grasps"] = [
                        {"score": float(g.score), "width_m": float(g.width_m),
                         "position": [g.pose.position.x, g.pose.position.y, g.pose.position.z],
                         "approach": [round(float(v), 4) for v in pose_to_matrix(g.pose)[:3, 0]],
                         "approach_azimuth_deg": approach_azimuth_deg(pose_to_matrix(g.pose), base_xy)}
                        for g in ranked
                    ]  # fmt: skip
                    if ranked:
                        poses = np.stack([pose_to_matrix(g.pose) for g in ranked])
                        lv = LikelihoodVolume(vol, T_world_grid, voxel, frame)
                        scores = np.array([g.score for g in ranked])
                        write_png(out / "grasps_top_down.png", grasps_on_volume(lv, poses, scores))

            k = max(1, int(res.attempts))
            if res.error_code == Pick.Result.NONE:
                summary["outcome"] = f"grasp executed (grasp #{k}): {res.message}"
            if res.error_code == Pick.Result.NONE and not summary.get("on_tray"):
                summary["outcome"] += " (but the simulator has nothing on the tray)"
            elif res.error_code == Pick.Result.EXECUTION_FAILED:
                summary["outcome"] = f"execute_grasp failed (grasp #{k}): {res.message}"
            else:
                summary["outcome"] = f"{error_name(res.error_code)}: {res.message}"
            if wrapped.status not in (
                GoalStatus.STATUS_SUCCEEDED,
                GoalStatus.STATUS_ABORTED,
                GoalStatus.STATUS_CANCELED,
            ):
                raise GraphError(f"the pick goal ended with status {wrapped.status}")
            code = 0 if all(r["answered"] for r in stages.records) else 1
    except GraphError as exc:
        code = 2
        summary["outcome"] = f"graph error: {str(exc).splitlines()[0]}"
        log(str(exc)[-6000:])
    except KeyboardInterrupt:
        code = 130
        summary["outcome"] = "interrupted"
    finally:
        summary["exit_code"] = code
        write_summary()
    log(f"outcome: {summary['outcome']}")
    log(f"exit code {code}; {summary['total_seconds']} s in all; summary in {out / 'summary.json'}")
    return code


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    launch = "config/launch/sim_graph.yaml"
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "out" / "demo", help="output folder (pictures, logs, summary)")
    p.add_argument("--scene", type=Path, default=ROOT / "config" / "scenes" / "scene_a.yaml")
    p.add_argument("--viewpoints", nargs="+", default=[], help="names from config/viewpoints.yaml (default: the "
                   "executor's default_viewpoints)")  # fmt: skip
    # Left unset, every graph setting is the launch file's (the protocol's dlv mode).
    p.add_argument("--grid", type=int, default=None, help=f"emulated camera: views per axis ({launch})")
    p.add_argument("--width", type=int, default=None, help=f"emulated camera: view width in px ({launch})")
    p.add_argument("--spp", type=int, default=None, help=f"Mitsuba samples per pixel ({launch})")
    p.add_argument("--voxel", type=float, default=None, help=f"DLV voxel edge in m ({launch})")
    p.add_argument("--depths", type=int, default=None, help=f"DLV depth hypotheses per viewpoint ({launch})")
    p.add_argument(
        "--normalisation",
        choices=NORMALISATIONS,
        default=None,
        help=f"DLV normalisation f(s), for the builder and the detector's check ({launch})",
    )
    p.add_argument("--particles", type=int, default=None, help=f"grasp search particles ({launch})")
    p.add_argument("--iterations", type=int, default=None, help=f"grasp search iterations ({launch})")
    p.add_argument("--attempts", type=int, default=10, help="ranked grasps to try while planning rejects them (goal)")
    p.add_argument("--max-grasps", type=int, default=None, help=f"grasps the detector returns, after NMS ({launch})")
    p.add_argument("--rtf", type=float, default=None, help=f"simulator real-time factor ({launch})")
    args = p.parse_args(argv)
    args.out = args.out.resolve()
    args.scene = args.scene.resolve()
    return args


def _sigterm(_signum: int, _frame: Callable[..., Any] | None) -> None:
    raise KeyboardInterrupt


def main(argv: list[str] | None = None) -> int:
    # Ctrl-C (also when started in the background, where SIGINT may arrive ignored) and SIGTERM both raise
    # KeyboardInterrupt, so the harness stops every process on the way out.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    signal.signal(signal.SIGTERM, _sigterm)
    return run_demo(parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
