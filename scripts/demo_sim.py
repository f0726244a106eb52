#!/usr/bin/env python3
"""The simulated GlassLoc pick demo: the whole node graph as separate processes, driven like a task planner.

Starts ``fetch_bridge`` (pybullet Fetch + a scene), ``lytro_emulator --scene --ros`` (Mitsuba light fields at the
arm's camera pose), ``lytro_driver``, ``dlv_builder``, ``grasp_detector`` (shipped model) and ``arm_executor`` on a
private loopback-only DDS domain (``glassloc_ros.testing.graph.GraphHarness``, which runs every node through
``glassloc_ros.launcher.NodeProcess``), then sends ONE goal to the executor's ``pick`` action
(``/arm_executor/pick``, glassloc_msgs/Pick) and prints its feedback: for each named viewpoint move + capture;
build the volume; detect grasps; execute the best one, the next ranked one while the executor refuses them in
planning (the executor converts the detector's world-frame grasps to base_link with the bridge's ``base_link``
marker, ``base_pose_source: object_poses``). The pictures come from the graph's latched topics (``light_field``,
``depth_likelihood_volume``, ``grasps``). Writes pictures, node logs and ``summary.json`` (each stage's success,
message and seconds, from the feedback; the action's result) into the output folder.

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
import re
import signal
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml
from action_msgs.msg import GoalStatus
from rclpy.action import ActionClient
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState

from glassloc_msgs.action import Pick
from glassloc_msgs.msg import DepthLikelihoodVolume, GraspArray, LightField
from glassloc_msgs.srv import BuildVolume, Capture, DetectGrasps, MoveToViewpoint
from glassloc_ros.dlv.cost import NORMALISATIONS
from glassloc_ros.dlv.pictures import projections, to_u8
from glassloc_ros.grasp.classifier import GraspClassifier
from glassloc_ros.grasp.models import default_model_path
from glassloc_ros.grasp.pictures import grasps_on_volume, write_png
from glassloc_ros.grasp.volume import LikelihoodVolume
from glassloc_ros.nodes.conversions import lightfield_from_msg, pose_to_matrix, volume_from_msg
from glassloc_ros.nodes.dlv_builder import VOLUME_QOS
from glassloc_ros.nodes.grasp_detector import LATCHED_QOS
from glassloc_ros.nodes.lytro_driver import LIGHT_FIELD_QOS
from glassloc_ros.testing.graph import GraphError, GraphHarness

ROOT = Path(__file__).resolve().parents[1]
# Where config/fetch_bridge.yaml (and the emulator's default) put base_link in the scene frame: x y z yaw.
BASE_XYZ_YAW = (0.0, -0.72, -0.73, math.pi / 2)
# The grasp detector keeps grasps whose approach heading is within this of the direction from the base to the
# grasp (docs/grasp.md "Approach azimuth"). Measured (2026-12-13) with plan_tray_pick from the 'right' viewpoint on
# scene_a's cups, side grasps turned about the cup: the near wine cup picks up to 90-100 deg, the far short cup
# up to 70 deg (75 deg and more: pregrasp out of reach); 1.0 rad (57 deg) leaves a margin below 70 deg.
APPROACH_AZIMUTH_RAD = 1.0
# summary.json stage names per action feedback stage (the names the service-by-service demo used).
STAGE_NAMES = {"moving_to_viewpoint": "move_to_viewpoint", "capturing": "capture", "building_volume": "build_volume",
               "detecting": "detect_grasps", "executing": "execute_grasp"}  # fmt: skip


def log(text: str) -> None:
    print(f"[demo {time.strftime('%H:%M:%S')}] {text}", flush=True)


def workspace_box(scene_file: Path, margin_m: float, height_m: float) -> tuple[list[float], list[float]]:
    """Axis-aligned world box (metres, scene frame: table top z = 0) around the scene's object positions."""
    spec = yaml.safe_load(scene_file.read_text())
    xy = np.array([o["pose"]["position"][:2] for o in spec.get("objects", [])], dtype=float)
    if xy.size == 0:
        raise ValueError(f"{scene_file}: the scene has no objects to grasp")
    lo, hi = xy.min(axis=0) - margin_m, xy.max(axis=0) + margin_m
    return [float(lo[0]), float(lo[1]), -0.01], [float(hi[0]), float(hi[1]), height_m]


def approach_azimuth_deg(T_world_grasp: np.ndarray) -> float | None:
    """Angle (degrees) between a grasp's approach heading and the base-to-grasp direction on world xy, the
    quantity the detector's ``max_approach_azimuth_rad`` bounds; None for a near-vertical approach."""
    heading = T_world_grasp[:2, 0]
    outward = T_world_grasp[:2, 3] - np.array(BASE_XYZ_YAW[:2])
    if np.linalg.norm(heading) < 0.1 or np.linalg.norm(outward) < 1e-9:
        return None
    c = float(heading @ outward / (np.linalg.norm(heading) * np.linalg.norm(outward)))
    return round(math.degrees(math.acos(min(1.0, max(-1.0, c)))), 1)


def start_emulator(graph: GraphHarness, args: argparse.Namespace) -> int:
    """Start the Lytro emulator on a free loopback port and return the port it reports."""
    emu = graph.start(
        "glassloc_sim", "lytro_emulator",
        extra_args=["--port", "0", "--scene", str(args.scene), "--ros", "--grid", str(args.grid),
                    "--width", str(args.width), "--spp", str(args.spp), "--seed", "0"],
    )  # fmt: skip
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        m = re.search(r"LYTRO_EMULATOR_PORT=(\d+)", emu.log_text())
        if m:
            return int(m.group(1))
        if not emu.alive():
            break
        time.sleep(0.1)
    raise GraphError(f"lytro_emulator did not report its port\n{graph.logs()}")


def start_graph(graph: GraphHarness, args: argparse.Namespace, ws_min: list[float], ws_max: list[float]) -> None:
    x, y, z, yaw = BASE_XYZ_YAW
    graph.start("glassloc_sim", "fetch_bridge", params_files=[ROOT / "config/fetch_bridge.yaml"],
                params={"scene_file": str(args.scene), "real_time_factor": args.rtf})  # fmt: skip
    port = start_emulator(graph, args)
    log(f"lytro_emulator serves on 127.0.0.1:{port}")
    graph.start(
        "glassloc_ros", "lytro_driver", params_files=[ROOT / "config/lytro_driver.yaml"],
        params={"host": "127.0.0.1", "port": port, "save_dir": str(args.out / "captures"),
                "pose_source": "joint_states",
                "T_world_base": [x, y, z, 0.0, 0.0, math.sin(yaw / 2), math.cos(yaw / 2)]},
    )  # fmt: skip
    graph.start(
        "glassloc_ros", "dlv_builder", params_files=[ROOT / "config/dlv_builder.yaml"],
        params={"workspace_min": ws_min, "workspace_max": ws_max, "voxel_size_m": args.voxel,
                "num_depths": args.depths, "normalisation": args.normalisation,
                **args.dlv_options,  # volumes like the model's training set (parse_args)
                "slice_heights_m": [0.02, 0.06, 0.10]},
    )  # fmt: skip
    graph.start(
        "glassloc_ros", "grasp_detector", params_files=[ROOT / "config/grasp_detector.yaml"],
        params={"particles": args.particles, "iterations": args.iterations, "min_score": 0.0,
                "max_grasps": args.max_grasps,
                "workspace_min": [ws_min[0], ws_min[1], 0.0], "workspace_max": ws_max, "table_height_m": 0.0,
                "approach_origin_xy": [float(x), float(y)], "max_approach_azimuth_rad": APPROACH_AZIMUTH_RAD,
                "dlv_normalisation": args.normalisation},
    )  # fmt: skip
    graph.start(
        "glassloc_ros", "arm_executor", params_files=[ROOT / "config/arm_executor.yaml"],
        params={"object_poses_topic": "sim/object_poses", "velocity_scale": 1.0, "base_pose_source": "object_poses",
                "capture_timeout_s": 300.0, "build_timeout_s": 600.0, "detect_timeout_s": 600.0},
    )  # fmt: skip
    for name, srv in (
        ("/arm_executor/move_to_viewpoint", MoveToViewpoint),
        ("/lytro_driver/capture", Capture),
        ("/dlv_builder/build_volume", BuildVolume),
        ("/grasp_detector/detect_grasps", DetectGrasps),
    ):
        graph.wait_for_service(name, srv, timeout=120)
    # The emulator and the driver both need the bridge's joint states before a capture can be stamped.
    graph.spin_until(lambda: graph.node.count_subscribers("/joint_states") >= 3, 60, "joint-state subscribers")
    graph.wait_for_messages("/joint_states", JointState, count=1, timeout=30)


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
    ws_min, ws_max = workspace_box(args.scene, margin_m=0.07, height_m=0.16)
    summary: dict[str, Any] = {"scene": str(args.scene), "workspace_min": ws_min, "workspace_max": ws_max,
                               "approach_origin_xy": list(BASE_XYZ_YAW[:2]),
                               "max_approach_azimuth_deg": round(math.degrees(APPROACH_AZIMUTH_RAD), 1),
                               "stages": [], "outcome": "", "exit_code": None}  # fmt: skip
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
            start_graph(graph, args, ws_min, ws_max)
            summary["startup_seconds"] = round(time.monotonic() - t0, 1)
            log(f"graph up in {summary['startup_seconds']} s; workspace {ws_min} .. {ws_max}")

            # The pictures' sources: the graph's latched topics (the action's result carries only the grasp).
            got: dict[str, list[Any]] = {"lf": [], "volume": [], "grasps": []}
            n = graph.node
            n.create_subscription(LightField, "light_field", got["lf"].append, LIGHT_FIELD_QOS)
            n.create_subscription(DepthLikelihoodVolume, "depth_likelihood_volume", got["volume"].append, VOLUME_QOS)
            n.create_subscription(GraspArray, "grasps", got["grasps"].append, LATCHED_QOS)
            client = ActionClient(n, Pick, "/arm_executor/pick", feedback_sub_qos_profile=QoSProfile(depth=100))
            graph.spin_until(client.server_is_ready, 60, "the /arm_executor/pick action server")

            goal = Pick.Goal(viewpoint_names=list(args.viewpoints), max_attempts=max(1, args.attempts))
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
                "max_attempts": int(goal.max_attempts), "feedback": stages.lines,
            }  # fmt: skip
            log(f"pick result: {error_name(res.error_code)} after {res.attempts} attempt(s): {res.message}")

            # Stages the pick did not reach (it stops at the first failing one).
            done = {r["stage"] for r in stages.records}
            planned = [f"{s}:{vp}" for vp in args.viewpoints for s in ("move_to_viewpoint", "capture")]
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
                         "approach_azimuth_deg": approach_azimuth_deg(pose_to_matrix(g.pose))}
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
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=ROOT / "out" / "demo", help="output folder (pictures, logs, summary)")
    p.add_argument("--scene", type=Path, default=ROOT / "config" / "scenes" / "scene_a.yaml")
    p.add_argument("--viewpoints", nargs="+", default=["left", "right"], help="names from config/viewpoints.yaml")
    p.add_argument("--grid", type=int, default=7, help="emulated camera: views per axis")
    p.add_argument(
        "--width",
        type=int,
        default=96,
        help="emulated camera: view width (px); 96 = the grasp model's training renders",
    )
    p.add_argument("--spp", type=int, default=4, help="Mitsuba samples per pixel")
    p.add_argument(
        "--voxel", type=float, default=0.002, help="DLV voxel edge (m); 2 mm as in the model's training DLVs"
    )
    p.add_argument(
        "--depths",
        type=int,
        default=64,
        help="DLV depth hypotheses per viewpoint (eq. 3 values scale as 1/depths: 64 as in training)",
    )
    p.add_argument(
        "--normalisation",
        choices=NORMALISATIONS,
        default=None,
        help="DLV normalisation f(s); default: the one the shipped grasp model was trained on",
    )
    p.add_argument("--particles", type=int, default=50, help="grasp search particles")
    p.add_argument("--iterations", type=int, default=20, help="grasp search iterations")
    # Every grasp the detector returns is tried until one plans: a refusal costs about a second of planning, and
    # 10 grasps picked in 4 of 6 runs against 5 in 2 of 5 and 3 in 0 of 6 (2026-12-14, docs/grasp.md).
    p.add_argument("--attempts", type=int, default=10, help="ranked grasps to try while planning rejects them (goal)")
    p.add_argument("--max-grasps", type=int, default=10, help="grasps the detector returns (after NMS)")
    p.add_argument("--rtf", type=float, default=2.0, help="simulator real-time factor")
    args = p.parse_args(argv)
    args.out = args.out.resolve()
    args.scene = args.scene.resolve()
    # The classifier only understands volumes like the ones it was trained on: build them the same way.
    model = GraspClassifier.load(default_model_path())
    if args.normalisation is None:
        args.normalisation = model.dlv_normalisation
    args.dlv_options = model.dlv_options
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
