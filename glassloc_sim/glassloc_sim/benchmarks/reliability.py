"""``glassloc-bench reliability``: the node graph under a hostile planner, concurrent clients, faults and a soak.

Every part runs the nodes as processes from ``install/`` on a private loopback DDS domain
(:class:`glassloc_ros.testing.graph.GraphHarness`) and talks to them as a task planner would. Two graphs:

* the *light graph* (as ``test/test_graph_pick.py``): ``fetch_bridge`` (empty table + tray), ``lightfield_player``
  (two tiny rendered light fields instead of a camera), ``dlv_builder`` (tiny workspace), ``grasp_detector`` (an
  untrained tiny LeNet, ``min_score`` 0, so every search returns grasps), ``arm_executor``;
* the *camera graph* (as ``scripts/demo_sim.py``, smaller): ``fetch_bridge`` with scene_a, ``lytro_emulator``
  (Mitsuba, small renders) behind a loopback TCP proxy (:class:`glassloc_sim.faults.CuttingProxy`), ``lytro_driver``,
  ``dlv_builder``, ``grasp_detector`` (the shipped model), ``arm_executor``.

Parts (docs/reliability.md says what each checks):

* hostile planner (light graph; the driver's parameters on the camera graph): listed and generated (hypothesis,
  derandomized) bad requests to every service and the ``pick`` action; each must be refused (success=false, a
  failed parameter set, or a goal that ends without success) with a message naming the problem, within a time
  bound, the node alive; after every batch of a target the node must answer a good request correctly;
* concurrency (light graph): a second goal while one runs, a cancel at each stage, two clients at once;
* faults: nodes killed mid-pick and restarted, ``/joint_states`` stopped (SIGSTOP of the bridge), a bag with a
  corrupted chunk replayed (light graph); the camera link cut once and for good mid-download, the driver killed
  mid-capture, the camera stopped (camera graph);
* soak (camera graph; the light graph with ``--quick``): picks in a row; unanswered goals, RSS growth and thread
  counts of every node, and processes left after the graph stops.

Metrics: ``bad_requests_tried``, ``bad_requests_mishandled``, ``node_crashes`` (deaths the benchmark did not
cause), ``fault_scenarios``, ``fault_scenarios_survived``, ``soak_picks``, ``soak_unanswered_goals``,
``soak_rss_growth_mb_max``, ``leaked_processes``. ``<out>_files/`` gets ``records.json`` (every case, scenario
and pick) and ``soak_rss.png``.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import re
import shutil
import signal
import tempfile
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from action_msgs.msg import GoalStatus
from geometry_msgs.msg import PoseStamped
from rcl_interfaces.srv import GetParameters, SetParameters
from rclpy.action import ActionClient
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from glassloc_msgs.action import Pick
from glassloc_msgs.msg import ArmState, DepthLikelihoodVolume
from glassloc_msgs.msg import LightField as LightFieldMsg
from glassloc_msgs.srv import BuildVolume, Capture, DetectGrasps, ExecuteGrasp, MoveToViewpoint
from glassloc_ros.arm import ARM_JOINTS
from glassloc_ros.arm.trajectory import TrajectoryLimits
from glassloc_ros.nodes.qos import FEEDBACK_QOS
from glassloc_ros.testing.graph import GraphHarness
from glassloc_ros.world import load_world

Progress = Callable[[str], None]

EXEC = "/arm_executor"
MOVE, GRASP = f"{EXEC}/move_to_viewpoint", f"{EXEC}/execute_grasp"
BUILD, DETECT = "/dlv_builder/build_volume", "/grasp_detector/detect_grasps"
PLAYER_CAPTURE, DRIVER_CAPTURE = "/lightfield_player/capture", "/lytro_driver/capture"
PICK = "pick"
VIEWPOINTS = ("left", "right", "centre")  # config/viewpoints.yaml
#: The executor's wait for a stage's service in the benchmark's graph: long enough for a restarted node to be
#: discovered on a loaded 2-core machine (2 s was not, once), short enough that a dead one fails the goal quickly.
SERVICE_WAIT_S = 5.0
STAGES = ("moving_to_viewpoint", "capturing", "building_volume", "detecting", "executing")

# Time bounds. A refusal is a check of the request: seconds. A cancel ends a motion with a jerk-limited stop and
# abandons a service wait at once. A killed server is noticed when DDS discovery drops it (Fast DDS: a few s).
REFUSAL_S = 20.0
CANCEL_S = 10.0
DEAD_SERVER_S = 45.0
#: The arm joints' velocity limits (the URDF's): a stop never drives a joint faster.
ARM_SPEED_LIMITS = TrajectoryLimits.fetch(velocity_scale=1.0).velocity
GOOD_EVERY = 25  # a good request after this many bad ones to the same target
WHY_CHARS = 500  # of each answer kept in records.json (one case names a 5000-character viewpoint)


# ------------------------------------------------------------------------------------------------ the graph
@dataclass
class NodeSpec:
    package: str
    executable: str
    kwargs: dict[str, Any]


class Graph:
    """A GraphHarness whose nodes can be killed, stopped and restarted by name, with its own waits (which never
    raise on a dead node: the benchmark counts deaths instead)."""

    def __init__(self, harness: GraphHarness) -> None:
        self.h = harness
        self.node: Node = harness.node
        self.specs: dict[str, NodeSpec] = {}
        self.procs: dict[str, Any] = {}
        self.pgids: set[int] = set()
        self.crashes: list[dict[str, str]] = []
        self._clients: dict[tuple[type, str], Any] = {}
        self._restarts: dict[str, int] = {}

    def start(self, name: str, package: str, executable: str, **kwargs: Any) -> Any:
        self.specs[name] = NodeSpec(package, executable, kwargs)
        proc = self.h.start(package, executable, **kwargs)
        self.procs[name] = proc
        self.pgids.add(proc.process.pid)  # start_new_session: the process group id is the pid
        return proc

    def pid(self, name: str) -> int:
        return self.procs[name].process.pid

    def alive(self, name: str) -> bool:
        return self.procs[name].alive()

    def signal(self, name: str, sig: int) -> None:
        os.killpg(self.pid(name), sig)

    def kill(self, name: str) -> None:
        """SIGKILL the node's process group and take it out of the harness (a restart starts a new one)."""
        with contextlib.suppress(ProcessLookupError):
            self.signal(name, signal.SIGKILL)
        self._retire(name)

    def _retire(self, name: str) -> str:
        proc = self.procs.pop(name)
        proc.stop(timeout=2.0)
        self.h.processes.remove(proc)
        k = self._restarts[name] = self._restarts.get(name, 0) + 1
        text = proc.log_path.read_text(errors="replace")
        proc.log_path.rename(proc.log_path.with_name(f"{proc.log_path.stem}.run{k}.log"))
        return text

    def restart(self, name: str) -> Any:
        spec = self.specs[name]
        return self.start(name, spec.package, spec.executable, **spec.kwargs)

    def check_crashes(self, context: str) -> list[str]:
        """Nodes that died on their own since the last check: recorded, restarted; their names."""
        dead = [n for n, p in self.procs.items() if not p.alive() and not p.oneshot]
        for name in dead:
            code = self.procs[name].process.returncode
            log = self._retire(name)
            self.crashes.append({"node": name, "exit": str(code), "during": context, "log_tail": log[-3000:]})
            self.restart(name)
        return dead

    # ---------------------------------------------------------------------------------------------- waits
    def wait(self, predicate: Callable[[], bool], timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate():
            if time.monotonic() > deadline:
                return False
            self.h.executor.spin_once(timeout_sec=0.02)
        return True

    def client(self, srv_type: type, name: str) -> Any:
        key = (srv_type, name)
        if key not in self._clients:
            self._clients[key] = self.node.create_client(srv_type, name)
        return self._clients[key]

    def ready(self, srv_type: type, name: str, timeout: float = 60.0) -> bool:
        """Wait for the service and a short settling time (see GraphHarness.wait_for_service)."""
        cl = self.client(srv_type, name)
        if not self.wait(cl.service_is_ready, timeout):
            return False
        settle = time.monotonic() + self.h.service_settle_s
        self.wait(lambda: time.monotonic() > settle, 5.0)
        return True

    def call(self, srv_type: type, name: str, request: Any, timeout: float) -> tuple[Any, str]:
        """(response, "") or (None, why): not served, or no answer within ``timeout``."""
        cl = self.client(srv_type, name)
        if not cl.service_is_ready() and not self.ready(srv_type, name, 30.0):
            return None, f"{name} is not served"
        try:
            future = cl.call_async(request)
        except (TypeError, ValueError, SystemError) as err:  # the request cannot be serialized
            return None, f"the client library could not send the request: {err!r}"
        if not self.wait(future.done, timeout):
            cl.remove_pending_request(future)
            return None, f"no answer from {name} in {timeout:g} s"
        return future.result(), ""

    def joint_speed(self, count: int = 3, timeout: float = 10.0) -> float | None:
        """Largest arm joint speed over the next ``count`` joint states (None: none came)."""
        got: list[float] = []
        sub = self.node.create_subscription(
            JointState, "/joint_states", lambda m: got.append(float(np.max(np.abs(arm_velocities(m))))), 10
        )
        try:
            self.wait(lambda: len(got) >= count, timeout)
        finally:
            self.node.destroy_subscription(sub)
        return max(got) if got else None


@dataclass
class GoalRun:
    accepted: bool
    status: int = GoalStatus.STATUS_UNKNOWN
    result: Any = None
    feedback: list[Any] = field(default_factory=list)
    answered: bool = False
    seconds: float = 0.0
    cancel_seconds: float | None = None  # cancel request -> result
    canceling: int = 0  # goals the cancel response listed


class PickClient:
    def __init__(self, graph: Graph) -> None:
        self.g = graph
        self.client = ActionClient(graph.node, Pick, f"{EXEC}/pick", feedback_sub_qos_profile=FEEDBACK_QOS)

    def ready(self, timeout: float = 60.0) -> bool:
        return self.g.wait(self.client.server_is_ready, timeout)

    def send(self, goal: Pick.Goal, timeout: float = 30.0) -> tuple[Any, GoalRun]:
        run = GoalRun(accepted=False)
        fut = self.client.send_goal_async(goal, feedback_callback=lambda m: run.feedback.append(m.feedback))
        if not self.g.wait(fut.done, timeout):
            return None, run
        handle = fut.result()
        run.accepted = bool(handle.accepted)
        return handle, run

    def run(
        self,
        goal: Pick.Goal,
        timeout: float,
        *,
        cancel_when: Callable[[GoalRun], bool] | None = None,
        during: Callable[[GoalRun], None] | None = None,
    ) -> GoalRun:
        """Send ``goal``, cancel it once ``cancel_when(run)`` holds (if given), call ``during(run)`` once after the
        acceptance, wait for the result (and the last feedback line)."""
        t0 = time.monotonic()
        handle, run = self.send(goal)
        if handle is None or not run.accepted:
            run.seconds = time.monotonic() - t0
            return run
        res = handle.get_result_async()
        if during is not None:
            during(run)
        if cancel_when is not None:
            self.g.wait(lambda: res.done() or cancel_when(run), timeout)
            if not res.done():
                t_cancel = time.monotonic()
                cancel = handle.cancel_goal_async()
                self.g.wait(lambda: cancel.done() and res.done(), CANCEL_S * 3)
                if cancel.done():
                    run.canceling = len(cancel.result().goals_canceling)
                if res.done():
                    run.cancel_seconds = time.monotonic() - t_cancel
        run.answered = self.g.wait(res.done, timeout)
        run.seconds = time.monotonic() - t0
        if run.answered:
            wrapped = res.result()
            run.status, run.result = int(wrapped.status), wrapped.result
            # Feedback is a topic, the result a service: the last line (never a "started") may come just after.
            self.g.wait(lambda: not run.feedback or not run.feedback[-1].detail.endswith(": started"), 5.0)
        return run


def stage_started(stage: str) -> Callable[[GoalRun], bool]:
    return lambda run: any(f.stage == stage and f.detail.endswith(": started") for f in run.feedback)


def stage_ended_ok(run: GoalRun, stage: str) -> bool:
    return any(f.stage == stage and ": ok: " in f.detail for f in run.feedback)


def perception_ok(run: GoalRun) -> bool:
    """Every capture, the build and the detection of the goal succeeded (the grasp itself may not)."""
    return all(stage_ended_ok(run, s) for s in ("capturing", "building_volume", "detecting")) and not any(
        f.stage in ("capturing", "building_volume", "detecting") and ": failed" in f.detail for f in run.feedback
    )


def find_root() -> Path:
    roots = [os.environ.get("GLASSLOC_ROOT", ""), os.getcwd(), str(Path(__file__).resolve().parents[3])]
    for r in roots:
        if r and (Path(r) / "config/viewpoints.yaml").is_file():
            return Path(r)
    raise FileNotFoundError("config/ not found under $GLASSLOC_ROOT, the cwd or the source tree")


# ------------------------------------------------------------------------------------------ the light graph
LIGHT_BOX_MIN, LIGHT_BOX_MAX = [-0.05, -0.05, -0.01], [0.05, 0.05, 0.07]


def write_light_fields(folder: Path) -> None:
    """Two tiny renders of a textured plane (the light graph's 'camera')."""
    from glassloc_ros.dlv.synthetic import LambertianScene, Plane, SolidTexture, look_at, render_lambertian
    from glassloc_ros.lightfield import LightFieldCamera

    folder.mkdir(parents=True, exist_ok=True)
    cam = LightFieldCamera(width=32, height=32, cx=15.5, cy=15.5, grid=3)
    sc = LambertianScene(SolidTexture.random(np.random.default_rng(1234)), planes=[Plane((0, 0, 0), (0, 0, 1))])
    for i, eye in enumerate(([0.02, 0.08, 0.45], [0.02, -0.08, 0.45])):
        lf = render_lambertian(sc, cam, look_at(eye, [0, 0, 0]), capture_id=f"cap{i}")[0]
        lf.save(folder / f"cap{i}.npz")


def start_light_graph(graph: Graph, work: Path) -> PickClient:
    from glassloc_ros.grasp import FeatureConfig, GraspClassifier

    tiny = FeatureConfig(size_m=(0.10, 0.06, 0.10), points=(16, 10, 16), image_size=24)
    write_light_fields(work / "lf")
    model = GraspClassifier(tiny).save(work / "tiny")
    graph.start("fetch_bridge", "glassloc_sim", "fetch_bridge", params={"real_time_factor": 3.0})
    graph.start("lightfield_player", "glassloc_ros", "lightfield_player",
                params={"directory": str(work / "lf"), "encoding": "32FC3"})  # fmt: skip
    graph.start("dlv_builder", "glassloc_ros", "dlv_builder", params={
        "workspace_min": LIGHT_BOX_MIN, "workspace_max": LIGHT_BOX_MAX, "voxel_size_m": 0.005, "num_depths": 16,
    })  # fmt: skip
    graph.start("grasp_detector", "glassloc_ros", "grasp_detector", params={
        "model_path": str(model), "cuboid_size_m": list(tiny.size_m), "cuboid_points": list(tiny.points),
        "image_size": tiny.image_size, "particles": 20, "iterations": 2, "min_score": 0.0, "max_grasps": 5,
        "table_height_m": 0.0, "workspace_min": [-0.04, -0.04, 0.0], "workspace_max": [0.04, 0.04, 0.06],
        "torch_threads": 1,
    })  # fmt: skip
    graph.start("arm_executor", "glassloc_ros", "arm_executor", params={
        "velocity_scale": 1.0, "object_poses_topic": "sim/object_poses",
        "capture_service": PLAYER_CAPTURE, "service_wait_s": SERVICE_WAIT_S, "base_pose_source": "parameter",
        "T_world_base": load_world().T_world_base_list,
        "capture_timeout_s": 30.0, "build_timeout_s": 120.0, "detect_timeout_s": 120.0,
    })  # fmt: skip
    return _wait_up(graph, [(BUILD, BuildVolume), (DETECT, DetectGrasps), (MOVE, MoveToViewpoint),
                            (PLAYER_CAPTURE, Capture)])  # fmt: skip


def _wait_up(graph: Graph, services: list[tuple[str, type]]) -> PickClient:
    for name, srv in services:
        if not graph.ready(srv, name, 120.0):
            raise RuntimeError(f"service {name} did not come up\n{graph.h.logs()}")
    client = PickClient(graph)
    if not client.ready(60.0):
        raise RuntimeError(f"the pick action did not come up\n{graph.h.logs()}")
    if graph.joint_speed(1, 30.0) is None:
        raise RuntimeError(f"no /joint_states\n{graph.h.logs()}")
    return client


# ----------------------------------------------------------------------------------------- the camera graph
def start_camera_graph(graph: Graph, work: Path, root: Path) -> tuple[PickClient, Any]:
    """The demo's graph, smaller: returns the pick client and the proxy between the driver and the emulator."""
    from glassloc_ros.grasp.classifier import GraspClassifier
    from glassloc_ros.grasp.models import default_model_path
    from glassloc_sim.faults import CuttingProxy

    scene = root / "config/scenes/scene_a.yaml"
    model = GraspClassifier.load(default_model_path())
    ws_min, ws_max = [-0.207, -0.121, -0.01], [0.099, 0.184, 0.16]  # scene_a's objects + 7 cm (scripts/demo_sim)
    graph.start("fetch_bridge", "glassloc_sim", "fetch_bridge", params_files=[root / "config/fetch_bridge.yaml"],
                params={"scene_file": str(scene), "real_time_factor": 2.0})  # fmt: skip
    port = start_emulator(graph, scene)
    proxy = CuttingProxy(port).start()
    graph.start(
        "lytro_driver", "glassloc_ros", "lytro_driver", params_files=[root / "config/lytro_driver.yaml"],
        params={"host": "127.0.0.1", "port": proxy.port, "save_dir": str(work / "captures"),
                "pose_source": "joint_states", "io_timeout_s": 30.0,
                # The arm is still at a viewpoint; on the shared 2-core machine the bridge's 100 Hz joint states
                # were measured with gaps of 0.37 s, over the 0.2 s default.
                "max_joint_gap_s": 0.5,
                "T_world_base": load_world().T_world_base_list},
    )  # fmt: skip
    graph.start(
        "dlv_builder", "glassloc_ros", "dlv_builder", params_files=[root / "config/dlv_builder.yaml"],
        params={"workspace_min": ws_min, "workspace_max": ws_max, "voxel_size_m": 0.004, "num_depths": 32,
                "normalisation": model.dlv_normalisation, **model.dlv_options, "slice_heights_m": [0.02, 0.06]},
    )  # fmt: skip
    graph.start(
        "grasp_detector", "glassloc_ros", "grasp_detector", params_files=[root / "config/grasp_detector.yaml"],
        params={"particles": 20, "iterations": 5, "min_score": 0.0, "max_grasps": 2, "torch_threads": 1,
                "workspace_min": [ws_min[0], ws_min[1], 0.0], "workspace_max": ws_max, "table_height_m": 0.0,
                "approach_origin_xy": list(load_world().base_xyz_yaw[:2]), "max_approach_azimuth_rad": 1.0,
                "dlv_normalisation": model.dlv_normalisation},
    )  # fmt: skip
    graph.start(
        "arm_executor", "glassloc_ros", "arm_executor", params_files=[root / "config/arm_executor.yaml"],
        params={"object_poses_topic": "sim/object_poses", "velocity_scale": 1.0, "base_pose_source": "object_poses",
                "capture_timeout_s": 120.0, "build_timeout_s": 300.0, "detect_timeout_s": 300.0},
    )  # fmt: skip
    client = _wait_up(graph, [(MOVE, MoveToViewpoint), (DRIVER_CAPTURE, Capture), (BUILD, BuildVolume),
                              (DETECT, DetectGrasps)])  # fmt: skip
    graph.wait(lambda: graph.node.count_subscribers("/joint_states") >= 3, 60.0)
    return client, proxy


def start_emulator(graph: Graph, scene: Path) -> int:
    """Start (or restart) the Lytro emulator on a free port; the port it reports."""
    args = ["--port", "0", "--scene", str(scene), "--ros", "--grid", "5", "--width", "48", "--spp", "1",
            "--seed", "0"]  # fmt: skip
    if "lytro_emulator" in graph.specs and "lytro_emulator" not in graph.procs:
        emu = graph.restart("lytro_emulator")
    else:
        emu = graph.start("lytro_emulator", "glassloc_sim", "lytro_emulator", extra_args=args)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and emu.alive():
        if m := re.search(r"LYTRO_EMULATOR_PORT=(\d+)", emu.log_text()):
            return int(m.group(1))
        time.sleep(0.1)
    raise RuntimeError(f"lytro_emulator did not report its port\n{graph.h.logs()}")


# ---------------------------------------------------------------------------------------- hostile planner
@dataclass
class Case:
    """One bad request. ``target``: a service name, ``pick``, or ``<node>/set_parameters``; ``expect``: words of
    which the reason must contain one (lower case); ``make``: builds the request (or goal)."""

    target: str
    kind: str
    make: Callable[[], Any]
    expect: tuple[str, ...]
    source: str = "listed"


@dataclass
class Refs:
    """Good requests and their reference answers, for the 'answers the next good request correctly' checks."""

    light_fields: list[Any]
    volume: Any = None
    volume_data: np.ndarray | None = None
    grasps: list[tuple] | None = None


SRV_TYPES = {MOVE: MoveToViewpoint, GRASP: ExecuteGrasp, BUILD: BuildVolume, DETECT: DetectGrasps}
NAN, INF = float("nan"), float("inf")

# Pose faults: (kind, setter on a geometry_msgs/Pose, words the reason must contain one of).
POSE_FAULTS: list[tuple[str, Callable[[Any], None], tuple[str, ...]]] = [
    ("NaN position", lambda p: setattr(p.position, "x", NAN), ("nan",)),
    ("inf position", lambda p: setattr(p.position, "z", INF), ("inf", "nan")),
    ("-inf position", lambda p: setattr(p.position, "y", -INF), ("inf", "nan")),
    ("NaN quaternion", lambda p: setattr(p.orientation, "w", NAN), ("nan",)),
    ("zero quaternion", lambda p: _set_q(p, 0.0, 0.0, 0.0, 0.0), ("quaternion",)),
    ("quaternion of norm 2", lambda p: _set_q(p, 0.0, 0.0, 0.0, 2.0), ("quaternion",)),
    ("quaternion of norm 0.5", lambda p: _set_q(p, 0.5, 0.0, 0.0, 0.0), ("quaternion",)),
    ("Euler angles in a quaternion", lambda p: _set_q(p, 0.0, 1.5708, 3.1416, 0.0), ("quaternion",)),
]


def _set_q(pose: Any, x: float, y: float, z: float, w: float) -> None:
    pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = x, y, z, w


def _camera_pose_request(frame: str = "base_link") -> MoveToViewpoint.Request:
    req = MoveToViewpoint.Request()
    req.camera_pose = PoseStamped()
    req.camera_pose.header.frame_id = frame
    req.camera_pose.pose.position.x, req.camera_pose.pose.position.z = 0.6, 1.2
    req.camera_pose.pose.orientation.w = 1.0
    return req


def _grasp_request() -> ExecuteGrasp.Request:
    req = ExecuteGrasp.Request()
    req.grasp_frame.frame_id = "base_link"
    req.grasp.pose.position.x, req.grasp.pose.position.z = 0.7, 0.8
    req.grasp.pose.orientation.w = 1.0
    req.grasp.width_m = 0.05
    return req


def _place(req: Any, frame: str = "base_link") -> Any:
    req.place_pose.header.frame_id = frame
    req.place_pose.pose.position.x, req.place_pose.pose.position.z = 1.0, 0.9
    req.place_pose.pose.orientation.w = 1.0
    return req


def _copy_lf(refs: Refs, i: int = 0) -> Any:
    from rclpy.serialization import deserialize_message, serialize_message

    return deserialize_message(serialize_message(refs.light_fields[i]), LightFieldMsg)


def _copy_volume(refs: Refs) -> Any:
    from rclpy.serialization import deserialize_message, serialize_message

    return deserialize_message(serialize_message(refs.volume), DepthLikelihoodVolume)


def _build_with(refs: Refs, change: Callable[[Any], None]) -> Callable[[], BuildVolume.Request]:
    def make() -> BuildVolume.Request:
        lf = _copy_lf(refs)
        change(lf)
        return BuildVolume.Request(light_fields=[lf, _copy_lf(refs, 1)])

    return make


def _detect_with(refs: Refs, change: Callable[[Any], None]) -> Callable[[], DetectGrasps.Request]:
    def make() -> DetectGrasps.Request:
        vol = _copy_volume(refs)
        change(vol)
        return DetectGrasps.Request(volume=vol)

    return make


def _set_data(vol: Any, fn: Callable[[np.ndarray], np.ndarray]) -> None:
    import array

    data = np.frombuffer(vol.data, dtype=np.float32).copy()
    vol.data = array.array("f", fn(data).astype(np.float32).tobytes())


def _view(lf: Any, **fields: Any) -> None:
    for k, v in fields.items():
        setattr(lf.views[0], k, v)


def listed_cases(refs: Refs) -> list[Case]:
    """The bad requests a careless planner sends, one of each kind per target."""
    cases: list[Case] = []
    add = lambda *a, **k: cases.append(Case(*a, **k))  # noqa: E731

    # arm_executor: move_to_viewpoint
    for name in ("nowhere", "LEFT", "left ", " ", "x" * 5000, "gauche/droite", "left\nright"):
        add(MOVE, f"unknown viewpoint {name[:12]!r}", lambda n=name: MoveToViewpoint.Request(viewpoint_name=n),
            ("unknown viewpoint",))  # fmt: skip
    for frame in ("map", "/world", "/base_link", "odom", "BASE_LINK"):
        add(MOVE, f"camera_pose in '{frame}'", lambda f=frame: _camera_pose_request(f), ("frame",))
    for kind, setter, words in POSE_FAULTS:
        add(MOVE, f"camera_pose: {kind}", lambda s=setter: _mutated(_camera_pose_request(), "camera_pose.pose", s),
            words)  # fmt: skip

    # arm_executor: execute_grasp
    for frame in ("map", "odom", "lf_camera_optical"):
        add(GRASP, f"grasp in '{frame}'", lambda f=frame: _mutated(_grasp_request(), "grasp_frame", _frame(f)),
            ("frame", "must be in"))  # fmt: skip
    for kind, setter, words in POSE_FAULTS:
        add(GRASP, f"grasp pose: {kind}", lambda s=setter: _mutated(_grasp_request(), "grasp.pose", s), words)
        add(GRASP, f"place_pose: {kind}", lambda s=setter: _mutated(_place(_grasp_request()), "place_pose.pose", s),
            (*words, "place_pose"))  # fmt: skip
    for width in (0.0, -0.05, NAN, INF, 0.5, 1e9, -INF):
        add(GRASP, f"width {width}", lambda w=width: _mutated(_grasp_request(), "grasp", _attr("width_m", w)),
            ("width",))  # fmt: skip
    add(GRASP, "place_pose in 'map'", lambda: _place(_grasp_request(), "map"), ("frame", "place_pose"))

    # the pick action
    for names, kind, words in (
        (["nowhere"], "unknown viewpoint", ("unknown viewpoint",)),
        (["left", ""], "empty viewpoint name", ("unknown viewpoint",)),
        (["left", "left"], "the same viewpoint twice", ("more than once",)),
        (["left"] * 10000, "10000 viewpoint names", ("more than once",)),
        (["right", "left", "right"], "a viewpoint repeated later", ("more than once",)),
        (["x" * 100000], "a 100 kB viewpoint name", ("unknown viewpoint",)),
        ([f"vp{i}" for i in range(5000)], "5000 unknown names", ("unknown viewpoint",)),
    ):
        add(PICK, kind, lambda n=names: Pick.Goal(viewpoint_names=list(n)), words)
    for kind, setter, words in POSE_FAULTS:
        add(PICK, f"place_pose: {kind}", lambda s=setter: _mutated(_place(Pick.Goal(viewpoint_names=["left"])),
            "place_pose.pose", s), (*words, "place_pose"))  # fmt: skip
    for frame in ("map", "odom"):
        add(PICK, f"place_pose in '{frame}'", lambda f=frame: _place(Pick.Goal(viewpoint_names=["left"]), f),
            ("frame",))  # fmt: skip

    # dlv_builder: build_volume with malformed light fields
    lf_faults: list[tuple[str, Callable[[Any], None], tuple[str, ...]]] = [
        ("non-square grid", lambda lf: setattr(lf, "grid_cols", 4), ("square",)),
        ("grid 0", lambda lf: (setattr(lf, "grid_rows", 0), setattr(lf, "grid_cols", 0)), ("views",)),
        (
            "grid 65535 (views missing)",
            lambda lf: (setattr(lf, "grid_rows", 65535), setattr(lf, "grid_cols", 65535)),
            ("views",),
        ),
        ("one view missing", lambda lf: setattr(lf, "views", list(lf.views)[:-1]), ("views",)),
        ("no views", lambda lf: setattr(lf, "views", []), ("views",)),
        ("views of two sizes", lambda lf: _view(lf, width=31), ("size", "short")),
        ("view data truncated", lambda lf: _view(lf, data=bytes(lf.views[0].data)[:100]), ("short",)),
        ("huge view, no data", lambda lf: _view(lf, width=100000, height=100000, step=1200000), ("short", "size")),
        ("unknown encoding bgr8", lambda lf: [setattr(v, "encoding", "bgr8") for v in lf.views], ("encoding",)),
        ("step too small", lambda lf: [setattr(v, "step", 3) for v in lf.views], ("short", "step")),
        ("fx 0", lambda lf: setattr(lf, "fx", 0.0), ("fx", "focal", "positive")),
        ("fx negative", lambda lf: setattr(lf, "fx", -100.0), ("fx", "focal", "positive")),
        ("fx NaN", lambda lf: setattr(lf, "fx", NAN), ("fx", "finite", "nan", "positive")),
        ("baseline NaN", lambda lf: setattr(lf, "baseline_m", NAN), ("baseline", "finite", "nan")),
        ("baseline negative", lambda lf: setattr(lf, "baseline_m", -0.001), ("baseline", "positive")),
        ("focal plane depth 0", lambda lf: setattr(lf, "focal_plane_depth_m", 0.0), ("focal", "depth", "positive")),
        ("camera pose in 'base_link'", lambda lf: setattr(lf, "world_frame_id", "base_link"), ("frame",)),
        ("camera pose in 'map'", lambda lf: setattr(lf, "world_frame_id", "map"), ("frame",)),
    ]
    lf_faults += [(f"camera_pose: {k}", lambda lf, s=s: s(lf.camera_pose), w) for k, s, w in POSE_FAULTS]
    for kind, change, words in lf_faults:
        add(BUILD, kind, _build_with(refs, change), words)

    # grasp_detector: detect_grasps with malformed volumes
    vol_faults: list[tuple[str, Callable[[Any], None], tuple[str, ...]]] = [
        ("size_x one too many", lambda v: setattr(v, "size_x", v.size_x + 1), ("values", "expected")),
        ("size_z one too few", lambda v: setattr(v, "size_z", v.size_z - 1), ("values", "expected")),
        ("sizes 2^32-1", lambda v: [setattr(v, f"size_{a}", 2**32 - 1) for a in "xyz"], ("values", "expected")),
        ("sizes 0 with data", lambda v: [setattr(v, f"size_{a}", 0) for a in "xyz"], ("values", "expected")),
        ("data cut in half", lambda v: _set_data(v, lambda d: d[: d.size // 2]), ("values", "expected")),
        ("voxel 0", lambda v: setattr(v, "voxel_size_m", 0.0), ("voxel",)),
        ("voxel negative", lambda v: setattr(v, "voxel_size_m", -0.005), ("voxel",)),
        ("voxel NaN", lambda v: setattr(v, "voxel_size_m", NAN), ("voxel",)),
        ("voxel inf", lambda v: setattr(v, "voxel_size_m", INF), ("voxel", "finite")),
        ("a NaN likelihood", lambda v: _set_data(v, lambda d: np.where(np.arange(d.size) == 7, np.nan, d)), ("nan",)),
        (
            "an inf likelihood",
            lambda v: _set_data(v, lambda d: np.where(np.arange(d.size) == 7, np.inf, d)),
            ("inf", "nan", "finite"),
        ),
        ("negative likelihoods", lambda v: _set_data(v, lambda d: d - 0.5 * float(d.max())), (">= 0", "negative")),
        ("all likelihoods 0", lambda v: _set_data(v, np.zeros_like), ("empty",)),
        (
            "one voxel thick",
            lambda v: (setattr(v, "size_z", 1), _set_data(v, lambda d: d[: v.size_x * v.size_y])),
            ("voxels per axis", "3-d"),
        ),
        ("unknown normalisation 'log'", lambda v: setattr(v, "normalisation", "log"), ("normalisation",)),
    ]
    vol_faults += [(f"origin: {k}", lambda v, s=s: s(v.origin), w) for k, s, w in POSE_FAULTS]
    for kind, change, words in vol_faults:
        add(DETECT, kind, _detect_with(refs, change), words)
    return cases


PARAM_FAULTS: dict[str, list[tuple[str, Any, tuple[str, ...]]]] = {
    "arm_executor": [
        ("service_wait_s", -1.0, ("start-up",)), ("capture_timeout_s", -5.0, ("start-up",)),
        ("velocity_scale", 0.0, ("start-up",)), ("velocity_scale", NAN, ("start-up",)),
        ("goal_tolerance", -0.01, ("start-up",)), ("state_rate_hz", 0.0, ("start-up",)),
        ("default_viewpoints", ["nowhere"], ("start-up",)), ("service_wait_s", "soon", ("type",)),
    ],
    "dlv_builder": [
        ("voxel_size_m", -0.002, ("voxel",)), ("voxel_size_m", 0.0, ("voxel",)), ("num_depths", 0, ("num_depths",)),
        ("num_depths", -16, ("num_depths",)), ("max_buffered", -1, ("max_buffered",)),
        ("memory_budget_mb", 0, ("memory_budget",)), ("tau", -1.0, ("tau",)), ("tau", NAN, ("tau",)),
        ("pad_px", -3, ("pad_px",)), ("gradient_weight", 2.0, ("gradient_weight",)),
        ("workspace_min", [0.0, 0.0], ("workspace_min", "3 values")),
        ("workspace_max", [-1.0, -1.0, -1.0], ("workspace", "min < max")),
        ("shift_tolerance", NAN, ("shift_tolerance",)), ("num_depths", "many", ("type",)),
    ],
    "grasp_detector": [
        ("particles", -1, ("particles", ">=")), ("iterations", -5, ("iterations", ">=")),
        ("max_grasps", 0, ("max_grasps", ">=")), ("min_score", 2.0, ("min_score",)),
        ("sigma_t2", NAN, ("sigma_t2", "finite")), ("chunk", 0, ("chunk", ">=")), ("seed", -1, ("seed", ">=")),
        ("particles", "lots", ("type",)),
    ],
    "lightfield_player": [("encoding", "bgr8", ("encoding",)), ("topic", "", ("start-up",)), ("loop", 3, ("type",))],
}  # fmt: skip
DRIVER_PARAM_FAULTS: list[tuple[str, Any, tuple[str, ...]]] = [
    ("retries", -1, ("start-up",)), ("io_timeout_s", -1.0, ("start-up",)), ("connect_timeout_s", 0.0, ("start-up",)),
    ("port", 70000, ("start-up",)), ("chunk_size", 0, ("start-up",)), ("encoding", "bgr8", ("encoding",)),
    ("pose_wait_s", NAN, ("start-up",)),
]  # fmt: skip


def param_cases(faults: dict[str, list[tuple[str, Any, tuple[str, ...]]]], source: str = "listed") -> list[Case]:
    return [
        Case(f"/{node}/set_parameters", f"{name} = {value!r}", lambda n=name, v=value: [(n, v)], words, source)
        for node, items in faults.items()
        for name, value, words in items
    ]


def _mutated(req: Any, path: str, setter: Callable[[Any], None]) -> Any:
    obj = req
    for part in path.split("."):
        obj = getattr(obj, part)
    setter(obj)
    return req


def _frame(frame: str) -> Callable[[Any], None]:
    return lambda header: setattr(header, "frame_id", frame)


def _attr(name: str, value: Any) -> Callable[[Any], None]:
    return lambda obj: setattr(obj, name, value)


def generated_cases(refs: Refs, n: int, seed: int = 1234) -> list[Case]:
    """``n`` bad requests drawn by hypothesis (derandomized: the same list every run for the same ``n``)."""
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hyp_seed
    from hypothesis import strategies as st

    # Text a ROS string can carry (UTF-8 without NUL): what a client library accepts at all.
    text = lambda **k: st.text(st.characters(exclude_categories=("Cs",), exclude_characters="\x00"), **k)  # noqa: E731
    bad_float = st.sampled_from([NAN, INF, -INF])
    pose_fault = st.one_of(
        st.tuples(st.just("position"), st.sampled_from("xyz"), bad_float),
        st.tuples(st.just("orientation"), st.sampled_from("xyzw"), bad_float),
        st.tuples(st.just("norm"), st.just(""), st.one_of(st.floats(0.0, 0.98), st.floats(1.02, 1e6))),
    )
    not_a_viewpoint = text(min_size=0, max_size=60).filter(lambda s: s not in VIEWPOINTS and s != "")
    wrong_frame = text(min_size=1, max_size=30).filter(lambda s: s not in ("base_link", "world", ""))
    wrong_world = text(min_size=1, max_size=30).filter(lambda s: s not in ("world", ""))
    bad_width = st.one_of(st.floats(max_value=0.0), st.floats(min_value=0.1000001), bad_float)
    param_table = {node: sorted({name for name, _v, _w in items if _w != ("type",)}) for node, items in
                   PARAM_FAULTS.items()}  # fmt: skip

    def apply_pose(pose: Any, fault: tuple) -> tuple[str, tuple[str, ...]]:
        part, axis, value = fault
        if part == "norm":
            q = np.array([pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w])
            q = q / np.linalg.norm(q) * value
            _set_q(pose, *map(float, q))
            return f"quaternion of norm {value:.3g}", ("quaternion",)
        setattr(getattr(pose, part), axis, value)
        return f"{part}.{axis} = {value}", ("nan", "inf")

    @st.composite
    def one_case(draw: Any) -> Case:
        target = draw(st.sampled_from([MOVE, GRASP, PICK, BUILD, DETECT, "params"]))
        if target == MOVE:
            if draw(st.booleans()):
                name = draw(not_a_viewpoint)
                req = MoveToViewpoint.Request(viewpoint_name=name)
                return Case(MOVE, f"unknown viewpoint {name[:12]!r}", lambda: req, ("unknown viewpoint",), "generated")
            if draw(st.booleans()):
                frame = draw(wrong_frame)
                return Case(MOVE, f"camera_pose in {frame[:12]!r}", lambda: _camera_pose_request(frame), ("frame",),
                            "generated")  # fmt: skip
            fault = draw(pose_fault)
            req = _camera_pose_request()
            kind, words = apply_pose(req.camera_pose.pose, fault)
            return Case(MOVE, f"camera_pose: {kind}", lambda: req, words, "generated")
        if target == GRASP:
            which = draw(st.sampled_from(["frame", "pose", "place", "width"]))
            req = _place(_grasp_request()) if which == "place" else _grasp_request()
            if which == "frame":
                req.grasp_frame.frame_id = frame = draw(wrong_frame)
                return Case(GRASP, f"grasp in {frame[:12]!r}", lambda: req, ("frame", "must be in"), "generated")
            if which == "width":
                req.grasp.width_m = w = draw(bad_width)
                return Case(GRASP, f"width {w:.3g}", lambda: req, ("width",), "generated")
            pose = req.grasp.pose if which == "pose" else req.place_pose.pose
            kind, words = apply_pose(pose, draw(pose_fault))
            return Case(GRASP, f"{which}: {kind}", lambda: req, words, "generated")
        if target == PICK:
            which = draw(st.sampled_from(["unknown", "repeat", "place"]))
            if which == "unknown":
                names = draw(st.lists(st.sampled_from(VIEWPOINTS), max_size=2, unique=True))
                bad = draw(not_a_viewpoint)
                pos = draw(st.integers(0, len(names)))
                names = [*names[:pos], bad, *names[pos:]]
                return Case(PICK, f"unknown viewpoint {bad[:12]!r}", lambda: Pick.Goal(viewpoint_names=names),
                            ("unknown viewpoint",), "generated")  # fmt: skip
            if which == "repeat":
                names = draw(st.lists(st.sampled_from(VIEWPOINTS), min_size=2, max_size=50).filter(
                    lambda v: len(set(v)) < len(v)))  # fmt: skip
                return Case(PICK, f"{len(names)} names, some repeated", lambda: Pick.Goal(viewpoint_names=names),
                            ("more than once",), "generated")  # fmt: skip
            goal = _place(Pick.Goal(viewpoint_names=["left"]))
            if draw(st.booleans()):
                goal.place_pose.header.frame_id = frame = draw(wrong_frame)
                return Case(PICK, f"place_pose in {frame[:12]!r}", lambda: goal, ("frame",), "generated")
            kind, words = apply_pose(goal.place_pose.pose, draw(pose_fault))
            return Case(PICK, f"place_pose: {kind}", lambda: goal, words, "generated")
        if target == BUILD:
            which = draw(st.sampled_from(["pose", "frame", "views", "intrinsics"]))
            lf = _copy_lf(refs)
            if which == "pose":
                kind, words = apply_pose(lf.camera_pose, draw(pose_fault))
            elif which == "frame":
                lf.world_frame_id = draw(wrong_world)
                kind, words = f"camera pose in {lf.world_frame_id[:12]!r}", ("frame",)
            elif which == "views":
                k = draw(st.integers(0, len(lf.views) - 1))
                lf.views = [v for i, v in enumerate(lf.views) if i != k] if draw(st.booleans()) else lf.views
                if len(lf.views) == lf.grid_rows * lf.grid_cols:  # same count: cut the data of view k
                    cut = draw(st.integers(0, len(lf.views[k].data) - 1))
                    lf.views[k].data = bytes(lf.views[k].data)[:cut]
                    kind, words = f"view {k} cut to {cut} bytes", ("short",)
                else:
                    kind, words = f"view {k} missing", ("views",)
            else:
                name = draw(st.sampled_from(["fx", "fy", "baseline_m", "focal_plane_depth_m"]))
                value = draw(st.one_of(bad_float, st.floats(max_value=0.0)))
                setattr(lf, name, value)
                kind, words = f"{name} = {value:.3g}", (name.split("_")[0], "finite", "positive", "focal", "nan")
            req = BuildVolume.Request(light_fields=[lf, _copy_lf(refs, 1)])
            return Case(BUILD, kind, lambda: req, words, "generated")
        if target == DETECT:
            which = draw(st.sampled_from(["size", "voxel", "origin", "data"]))
            vol = _copy_volume(refs)
            if which == "size":
                axis = draw(st.sampled_from("xyz"))
                delta = draw(st.integers(-3, 1000).filter(lambda d: d != 0))
                setattr(vol, f"size_{axis}", max(0, getattr(vol, f"size_{axis}") + delta))
                kind, words = f"size_{axis} {delta:+d}", ("values", "expected")
            elif which == "voxel":
                vol.voxel_size_m = v = draw(st.one_of(bad_float, st.floats(max_value=0.0)))
                kind, words = f"voxel {v:.3g}", ("voxel", "finite")
            elif which == "origin":
                kind, words = apply_pose(vol.origin, draw(pose_fault))
            else:
                bad = draw(st.sampled_from([NAN, INF, -INF, -1.0]))
                k = draw(st.integers(0, vol.size_x * vol.size_y * vol.size_z - 1))
                _set_data(vol, lambda d: np.where(np.arange(d.size) == k, bad, d))
                kind, words = f"likelihood {k} = {bad}", ("nan", "inf", ">= 0", "finite")
            return Case(DETECT, kind, lambda: DetectGrasps.Request(volume=vol), words, "generated")
        node = draw(st.sampled_from(sorted(param_table)))
        name = draw(st.sampled_from(param_table[node]))
        value = draw(_bad_param_value(st, text, node, name))
        words = _PARAM_WORDS.get((node, name), (name,))
        return Case(f"/{node}/set_parameters", f"{name} = {value!r}", lambda: [(name, value)], words, "generated")

    out: list[Case] = []

    @hyp_seed(seed)
    @settings(max_examples=n, derandomize=True, database=None, phases=[Phase.generate], deadline=None,
              suppress_health_check=list(HealthCheck))  # fmt: skip
    @given(one_case())
    def collect(case: Case) -> None:
        out.append(case)

    collect()
    return out[:n]


# The parameters the generator draws bad values for: the words a refusal must name, beyond the parameter's name.
_PARAM_WORDS: dict[tuple[str, str], tuple[str, ...]] = {
    **{("arm_executor", n): ("start-up",) for n, _v, _w in PARAM_FAULTS["arm_executor"]},
    ("lightfield_player", "topic"): ("start-up",),
    ("dlv_builder", "workspace_max"): ("workspace",),
    ("dlv_builder", "workspace_min"): ("workspace",),
    ("dlv_builder", "voxel_size_m"): ("voxel",),
}


def _bad_param_value(st: Any, text: Callable[..., Any], node: str, name: str) -> Any:
    """A strategy of values parameter ``name`` of ``node`` must refuse."""
    neg_int = st.integers(max_value=-1)
    if node == "arm_executor":
        return st.floats(allow_nan=True) if name != "default_viewpoints" else st.lists(text(), max_size=3)
    if node == "lightfield_player":
        if name == "encoding":
            return text(max_size=10).filter(lambda s: s not in ("rgb8", "rgb16", "32FC3"))
        return text(max_size=10)
    ints = {"num_depths": st.integers(max_value=1), "max_buffered": st.integers(max_value=0),
            "memory_budget_mb": st.integers(max_value=0), "pad_px": st.integers(max_value=0),
            "particles": st.integers(max_value=0), "iterations": neg_int, "max_grasps": st.integers(max_value=0),
            "chunk": st.integers(max_value=0), "seed": neg_int}  # fmt: skip
    if name in ints:
        return ints[name]
    floats = {"voxel_size_m": st.one_of(st.floats(max_value=0.0), st.just(NAN), st.just(INF)),
              "tau": st.one_of(st.floats(max_value=-1e-6), st.just(NAN), st.just(INF)),
              "gradient_weight": st.one_of(st.floats(min_value=1.0001), st.floats(max_value=-1e-6), st.just(NAN)),
              "shift_tolerance": st.one_of(st.floats(max_value=0.0), st.just(NAN), st.just(INF)),
              "min_score": st.one_of(st.floats(min_value=1.0001), st.floats(max_value=-1e-6)),
              "sigma_t2": st.one_of(st.floats(max_value=-1e-9), st.just(NAN), st.just(INF))}  # fmt: skip
    if name in floats:
        return floats[name]
    if name == "workspace_min":
        return st.lists(st.floats(-1, 1), max_size=5).filter(lambda v: len(v) != 3)
    if name == "workspace_max":
        return st.lists(st.floats(-10, -0.06), min_size=3, max_size=3)
    raise KeyError(f"no bad values for {node}.{name}")


class HostileRunner:
    """Sends the cases, checks each answer, keeps the nodes honest with good requests in between."""

    def __init__(self, graph: Graph, pick: PickClient | None, refs: Refs, progress: Progress) -> None:
        self.g, self.pick, self.refs, self.progress = graph, pick, refs, progress
        self.records: list[dict[str, Any]] = []
        self.good_checks: list[dict[str, Any]] = []
        self._since_good: dict[str, int] = {}
        self._vp = 0

    def run(self, cases: list[Case], *, stop_after: int | None = None) -> None:
        """Send every case (or stop once ``stop_after`` were mishandled: a test needs the first, fast)."""
        for i, case in enumerate(cases):
            if stop_after is not None and sum(not r["handled"] for r in self.records) >= stop_after:
                return
            ok, why, seconds = self.send(case)
            crashed = self.g.check_crashes(f"{case.target}: {case.kind}")
            if crashed:
                ok, why = False, f"{why}; node(s) died: {', '.join(crashed)}"
            rec = {"target": case.target, "kind": case.kind, "source": case.source, "handled": ok,
                   "why": why[:WHY_CHARS], "seconds": round(seconds, 3)}  # fmt: skip
            self.records.append(rec)
            if not ok:
                self.progress(f"MISHANDLED {case.target} [{case.kind}]: {why[:300]}")
            n = self._since_good[case.target] = self._since_good.get(case.target, 0) + 1
            last_of_target = i + 1 == len(cases) or cases[i + 1].target != case.target
            if n >= GOOD_EVERY or last_of_target or crashed:
                self._since_good[case.target] = 0
                self.good_request(case.target)
            if (i + 1) % 50 == 0:
                bad = sum(not r["handled"] for r in self.records)
                self.progress(f"hostile: {i + 1}/{len(cases)} sent, {bad} mishandled")

    def send(self, case: Case) -> tuple[bool, str, float]:
        t0 = time.monotonic()
        try:
            request = case.make()
        except (TypeError, ValueError, AssertionError) as err:  # the client library refused to build it
            return True, f"refused by the client library: {err}", 0.0
        if case.target == PICK:
            run = self.pick.run(request, REFUSAL_S)
            seconds = time.monotonic() - t0
            if not run.accepted:
                return True, "goal rejected", seconds
            if not run.answered:
                return False, f"no result in {REFUSAL_S:g} s", seconds
            r = run.result
            if run.status == GoalStatus.STATUS_SUCCEEDED or r.success or r.error_code == Pick.Result.NONE:
                return False, f"status {run.status}, error_code {r.error_code}, success {r.success}: {r.message!r}", \
                    seconds  # fmt: skip
            return _names(r.message, case.expect), r.message, seconds
        if case.target.endswith("/set_parameters"):
            node = case.target.split("/")[1]
            params = [Parameter(n, value=v).to_parameter_msg() for n, v in request]
            res, why = self.g.call(SetParameters, case.target, SetParameters.Request(parameters=params), REFUSAL_S)
            seconds = time.monotonic() - t0
            if res is None:
                return False, why, seconds
            r = res.results[0]
            if r.successful:
                return False, f"{node} accepted it", seconds
            return _names(r.reason, case.expect), r.reason, seconds
        res, why = self.g.call(SRV_TYPES[case.target], case.target, request, REFUSAL_S)
        seconds = time.monotonic() - t0
        if res is None:
            return False, why, seconds
        if res.success:
            return False, f"success=true: {res.message!r}", seconds
        return _names(res.message, case.expect), res.message, seconds

    # ------------------------------------------------------------------------------------- good requests
    def good_request(self, target: str) -> None:
        ok, why = self._good(target)
        self.good_checks.append({"target": target, "ok": ok, "why": why})
        if not ok:
            self.progress(f"GOOD REQUEST FAILED {target}: {why[:300]}")

    def _good(self, target: str) -> tuple[bool, str]:
        if target in (MOVE, GRASP, PICK, f"{EXEC}/set_parameters"):
            if target == f"{EXEC}/set_parameters":
                ok, why = self._params_unchanged("arm_executor", "service_wait_s", SERVICE_WAIT_S)
                if not ok:
                    return ok, why
            self._vp += 1
            req = MoveToViewpoint.Request(viewpoint_name=VIEWPOINTS[self._vp % 2])
            res, why = self.g.call(MoveToViewpoint, MOVE, req, 90.0)
            return (bool(res and res.success), why or res.message)
        if target in (BUILD, "/dlv_builder/set_parameters"):
            res, why = self.g.call(BuildVolume, BUILD, BuildVolume.Request(light_fields=self.refs.light_fields), 120.0)
            if res is None or not res.success:
                return False, why or res.message
            same = np.array_equal(np.frombuffer(res.volume.data, np.float32), self.refs.volume_data)
            return same, res.message if same else "the good build's volume differs from the reference volume"
        if target in (DETECT, "/grasp_detector/set_parameters"):
            # A search that finds no grasp (min_score 1: no score of the model reaches it) between two that do: a
            # scene without a graspable object is a good request too, and the node must answer both kinds in turn.
            for min_score, want in ((1.0, False), (0.0, True)):
                params = [Parameter("min_score", value=min_score).to_parameter_msg()]
                res, why = self.g.call(SetParameters, "/grasp_detector/set_parameters",
                                       SetParameters.Request(parameters=params), 30.0)  # fmt: skip
                if res is None or not res.results[0].successful:
                    return False, why or res.results[0].reason
                res, why = self.g.call(DetectGrasps, DETECT, DetectGrasps.Request(volume=self.refs.volume), 120.0)
                if res is None or res.success != want or not res.message:
                    return False, why or f"min_score {min_score}: success={res.success}: {res.message!r}"
            same = _grasp_tuples(res) == self.refs.grasps
            return same, res.message if same else "the good detection's grasps differ from the reference grasps"
        if target in ("/lightfield_player/set_parameters", PLAYER_CAPTURE):
            res, why = self.g.call(Capture, PLAYER_CAPTURE, Capture.Request(label="good"), 60.0)
            return bool(res and res.success), why or res.message
        if target in ("/lytro_driver/set_parameters", DRIVER_CAPTURE):
            ok, why = self._params_unchanged("lytro_driver", "retries", 3)
            if not ok:
                return ok, why
            res, why = self.g.call(Capture, DRIVER_CAPTURE, Capture.Request(label="good"), 120.0)
            return bool(res and res.success), why or res.message
        return False, f"no good request known for {target}"

    def _params_unchanged(self, node: str, name: str, want: Any) -> tuple[bool, str]:
        res, why = self.g.call(GetParameters, f"/{node}/get_parameters", GetParameters.Request(names=[name]), 30.0)
        if res is None:
            return False, why
        value = Parameter.from_parameter_msg(_named(name, res.values[0])).value
        return value == want, f"{node}.{name} = {value!r} after the refused sets (want {want!r})"


def _named(name: str, value_msg: Any) -> Any:
    from rcl_interfaces.msg import Parameter as ParameterMsg

    return ParameterMsg(name=name, value=value_msg)


def _names(message: str, words: tuple[str, ...]) -> tuple[bool, str]:
    text = message.lower()
    if not text.strip():
        return False, "no reason given"
    if any(w.lower() in text for w in words):
        return True, message
    return False, f"the reason does not name the problem (wanted one of {list(words)}): {message!r}"


def _grasp_tuples(res: Any) -> list[tuple]:
    return [(g.pose.position.x, g.pose.position.y, g.pose.position.z, g.pose.orientation.w, g.width_m, g.score)
            for g in res.grasps.grasps]  # fmt: skip


def make_refs(graph: Graph) -> Refs:
    """Capture both player light fields, build and detect once: the good requests' reference answers."""
    lfs = []
    for i in range(2):
        res, why = graph.call(Capture, PLAYER_CAPTURE, Capture.Request(label=f"ref{i}"), 60.0)
        if res is None or not res.success:
            raise RuntimeError(f"reference capture failed: {why or res.message}")
        lfs.append(res.light_field)
    refs = Refs(light_fields=lfs)
    res, why = graph.call(BuildVolume, BUILD, BuildVolume.Request(light_fields=lfs), 120.0)
    if res is None or not res.success:
        raise RuntimeError(f"reference build failed: {why or res.message}")
    refs.volume, refs.volume_data = res.volume, np.frombuffer(res.volume.data, np.float32).copy()
    res, why = graph.call(DetectGrasps, DETECT, DetectGrasps.Request(volume=refs.volume), 120.0)
    if res is None or not res.success:
        raise RuntimeError(f"reference detection failed: {why or res.message}")
    refs.grasps = _grasp_tuples(res)
    return refs


# ------------------------------------------------------------------------------------------- concurrency
def latest_arm_state(graph: Graph, timeout: float = 5.0) -> Any:
    """The next ~/state message (published at 2 Hz and on every change)."""
    got: list[Any] = []
    sub = graph.node.create_subscription(ArmState, f"{EXEC}/state", got.append, 10)
    try:
        graph.wait(lambda: bool(got), timeout)
    finally:
        graph.node.destroy_subscription(sub)
    return got[-1] if got else None


def run_concurrency(graph: Graph, pick: PickClient, refs: Refs, progress: Progress) -> list[dict[str, Any]]:
    """A second goal while one runs; a cancel at each stage; two clients at once. One record per check."""
    out: list[dict[str, Any]] = []

    # A second goal while one runs is rejected, and the first still ends with a result.
    second: list[Any] = []

    def send_second(run: GoalRun) -> None:
        graph.wait(lambda: bool(run.feedback), 30.0)
        second.append(pick.send(Pick.Goal(viewpoint_names=["right"]))[1])

    first = pick.run(Pick.Goal(viewpoint_names=["left", "right"], max_attempts=1), 240.0, during=send_second)
    ok = first.answered and bool(second) and not second[0].accepted
    out.append({"check": "second goal while one runs", "ok": ok,
                "why": f"second accepted={second[0].accepted if second else None}; first answered={first.answered} "
                       f"({first.result.message if first.result else ''})"})  # fmt: skip
    progress(f"concurrency: second goal rejected: {ok}")

    # A cancel at each stage.
    for k, stage in enumerate(STAGES):
        names = ["centre", "left"] if k % 2 == 0 else ["right", "centre"]
        run = pick.run(Pick.Goal(viewpoint_names=names, max_attempts=3), 240.0, cancel_when=stage_started(stage))
        rec = cancel_record(graph, run, stage)
        out.append(rec)
        progress(f"concurrency: cancel while {stage}: {'ok' if rec['ok'] else 'FAILED'}: {rec['why'][:200]}")

    # ~/stop during a service request's motion (no pick: the pick's own reset of ~/state does not apply).
    rec = stop_during_move(graph)
    out.append(rec)
    progress(f"concurrency: stop during a viewpoint move: {'ok' if rec['ok'] else 'FAILED'}: {rec['why'][:200]}")

    # Two clients at once: both answered, both correct.
    for name, srv, make, check in (
        (DETECT, DetectGrasps, lambda: DetectGrasps.Request(volume=refs.volume),
         lambda r: _grasp_tuples(r) == refs.grasps),
        (BUILD, BuildVolume, lambda: BuildVolume.Request(light_fields=refs.light_fields),
         lambda r: np.array_equal(np.frombuffer(r.volume.data, np.float32), refs.volume_data)),
    ):  # fmt: skip
        nodes = [Node(f"second_planner_{i}", context=graph.h.context) for i in range(2)]
        for n in nodes:
            graph.h.executor.add_node(n)
        try:
            clients = [n.create_client(srv, name) for n in nodes]
            graph.wait(lambda cl=clients: all(c.service_is_ready() for c in cl), 30.0)
            settle = time.monotonic() + 0.5
            graph.wait(lambda t=settle: time.monotonic() > t, 1.0)
            futures = [c.call_async(make()) for c in clients]
            done = graph.wait(lambda f=futures: all(x.done() for x in f), 180.0)
            answers = [f.result() for f in futures if f.done()]
            ok = done and all(a is not None and a.success and check(a) for a in answers)
            why = f"{len(answers)}/2 answered: " + "; ".join(a.message for a in answers if a is not None)
        finally:
            for n in nodes:
                graph.h.executor.remove_node(n)
                n.destroy_node()
        out.append({"check": f"two clients of {name} at once", "ok": ok, "why": why})
        progress(f"concurrency: two clients of {name}: {ok}")
    return out


def arm_velocities(msg: JointState) -> np.ndarray:
    """(8,) arm joint velocities of a joint state, by name (0 where a joint or its velocity is missing)."""
    vel = dict(zip(msg.name, msg.velocity, strict=False))
    return np.array([float(vel.get(n, 0.0)) for n in ARM_JOINTS])


def stop_during_move(graph: Graph) -> dict[str, Any]:
    """``~/stop`` while a ``move_to_viewpoint`` request moves the arm: no arm joint faster than its velocity limit
    from the stop to the answer, the request ends ABORTED, the arm still, ``~/state`` not ERROR, and the next move
    succeeds."""
    rec: dict[str, Any] = {"check": "stop during a viewpoint move", "ok": False, "why": ""}
    graph.call(MoveToViewpoint, MOVE, MoveToViewpoint.Request(viewpoint_name="left"), 90.0)  # start from 'left'
    states: list[Any] = []
    sub = graph.node.create_subscription(ArmState, f"{EXEC}/state", states.append, 10)
    try:
        future = graph.client(MoveToViewpoint, MOVE).call_async(MoveToViewpoint.Request(viewpoint_name="right"))
        moving = graph.wait(lambda: any(m.state == ArmState.MOVING for m in states), 60.0)
    finally:
        graph.node.destroy_subscription(sub)
    braking: list[np.ndarray] = []
    sub = graph.node.create_subscription(JointState, "/joint_states", lambda m: braking.append(arm_velocities(m)), 50)
    try:
        stop, why = graph.call(Trigger, f"{EXEC}/stop", Trigger.Request(), 30.0)
        answered = graph.wait(future.done, 60.0)
    finally:
        graph.node.destroy_subscription(sub)
    res = future.result() if answered else None
    problems = []
    over = (np.abs(np.array(braking)) / ARM_SPEED_LIMITS).max(initial=0.0)
    if over > 1.05:
        problems.append(f"a joint at {over:.1f} x its velocity limit during the stop")
    if not moving:
        problems.append("the arm never reported MOVING")
    if stop is None or not stop.success:
        problems.append(f"~/stop failed: {why or stop.message}")
    if res is None or res.error_code != MoveToViewpoint.Response.ABORTED:
        problems.append("no answer" if res is None else f"move ended {res.error_code}: {res.message!r}, not ABORTED")
    speed = graph.joint_speed(3, 10.0)
    if speed is None or speed > 0.05:
        problems.append(f"arm not stopped: joint speed {speed}")
    state = latest_arm_state(graph)
    if state is None or state.state == ArmState.ERROR:
        problems.append(f"~/state is {'missing' if state is None else 'ERROR: ' + state.last_error!r}")
    nxt, why = graph.call(MoveToViewpoint, MOVE, MoveToViewpoint.Request(viewpoint_name="left"), 90.0)
    if nxt is None or not nxt.success:
        problems.append(f"the next move failed: {why or nxt.message}")
    rec.update(ok=not problems, why="; ".join(problems) or f"ABORTED: {res.message}")
    return rec


def cancel_record(graph: Graph, run: GoalRun, stage: str) -> dict[str, Any]:
    rec: dict[str, Any] = {"check": f"cancel while {stage}", "ok": False, "why": "", "stage_reached": False}
    if not run.accepted or not run.answered:
        rec["why"] = f"accepted={run.accepted} answered={run.answered}"
        return rec
    rec["stage_reached"] = stage_started(stage)(run)
    if run.cancel_seconds is None and run.status != GoalStatus.STATUS_CANCELED:
        # The goal ended before the cancel was sent (the stage was too short, or never came): not a failure of the
        # graph, but not a test of the cancel either.
        rec.update(ok=True, why=f"ended before the cancel ({run.result.message[:200]})", cancel_tested=False)
        return rec
    speed = graph.joint_speed(3, 10.0)
    state = latest_arm_state(graph)
    problems = []
    if run.status != GoalStatus.STATUS_CANCELED or run.result.error_code != Pick.Result.CANCELED:
        problems.append(f"ended with status {run.status}, code {run.result.error_code}: {run.result.message!r}")
    if run.cancel_seconds is not None and run.cancel_seconds > CANCEL_S:
        problems.append(f"cancel took {run.cancel_seconds:.1f} s (> {CANCEL_S:g} s)")
    if speed is None or speed > 0.05:
        problems.append(f"arm not stopped: joint speed {speed}")
    if state is None or state.state == ArmState.ERROR:
        problems.append(f"~/state is {'missing' if state is None else 'ERROR: ' + state.last_error!r}")
    res, why = graph.call(MoveToViewpoint, MOVE, MoveToViewpoint.Request(viewpoint_name="left"), 90.0)
    if res is None or not res.success:
        problems.append(f"the next move failed: {why or res.message}")
    rec.update(ok=not problems, why="; ".join(problems) or f"CANCELED in {run.cancel_seconds:.2f} s",
               cancel_tested=True, cancel_seconds=run.cancel_seconds)  # fmt: skip
    return rec


# ------------------------------------------------------------------------------------------------ faults
@dataclass
class Scenario:
    name: str
    survived: bool
    why: str
    seconds: float


def fault_kill_mid_stage(graph: Graph, pick: PickClient, node: str, stage: str, code: int, words: tuple[str, ...],
                         goal: Pick.Goal, timeout: float) -> Scenario:  # fmt: skip
    """Kill ``node`` when ``stage`` starts; the goal must end with ``code`` and a reason; after a restart of that
    node only, the next goal's perception stages must succeed."""
    t0 = time.monotonic()
    killed: list[float] = []

    def kill_when_started(run: GoalRun) -> bool:
        if not killed and stage_started(stage)(run):
            graph.kill(node)
            killed.append(time.monotonic())
        return False  # never cancel

    run = pick.run(goal, timeout, cancel_when=kill_when_started)
    problems = []
    if not killed:
        problems.append(f"{stage} never started ({run.result.message if run.result else 'no result'})")
    elif not run.answered:
        problems.append(f"no result in {timeout:g} s after the kill")
    else:
        r = run.result
        if r.error_code != code or not _names(r.message, words)[0]:
            problems.append(f"ended {r.error_code}: {r.message!r} (wanted code {code} naming one of {list(words)})")
        if run.seconds - (killed[0] - t0) > DEAD_SERVER_S:
            problems.append(f"the result came {run.seconds - (killed[0] - t0):.0f} s after the kill")
    problems += restart_and_pick(graph, pick, node, goal, timeout)
    return Scenario(f"kill {node} while {stage}", not problems, "; ".join(problems) or run.result.message,
                    time.monotonic() - t0)  # fmt: skip


NODE_SERVICES = {"grasp_detector": (DETECT, DetectGrasps), "dlv_builder": (BUILD, BuildVolume),
                 "lytro_driver": (DRIVER_CAPTURE, Capture), "lightfield_player": (PLAYER_CAPTURE, Capture)}  # fmt: skip


def restart_and_pick(graph: Graph, pick: PickClient, node: str | None, goal: Pick.Goal, timeout: float) -> list[str]:
    if node is not None:
        if node in graph.procs:
            graph.kill(node)
        graph.restart(node)
        service = NODE_SERVICES[node]
        if not graph.ready(service[1], service[0], 120.0):
            return [f"{node} did not come back"]
    nxt = pick.run(goal, timeout)
    if not nxt.answered or not perception_ok(nxt):
        detail = nxt.result.message if nxt.result else "no result"
        return [f"the next goal after the restart did not get through perception: {detail}"]
    return []


def fault_joint_states_stop(graph: Graph, pick: PickClient) -> Scenario:
    """SIGSTOP the bridge while the arm moves: the goal must fail saying the joint states stopped; after SIGCONT the
    next goal works."""
    t0 = time.monotonic()
    stopped: list[float] = []

    def stop_when_moving(run: GoalRun) -> bool:
        if not stopped and stage_started("moving_to_viewpoint")(run):
            time.sleep(0.5)
            graph.signal("fetch_bridge", signal.SIGSTOP)
            stopped.append(time.monotonic())
        return False

    try:
        run = pick.run(Pick.Goal(viewpoint_names=["centre", "left"]), 120.0, cancel_when=stop_when_moving)
    finally:
        with contextlib.suppress(ProcessLookupError):
            graph.signal("fetch_bridge", signal.SIGCONT)
    problems = []
    if not run.answered:
        problems.append("no result while the joint states were stopped")
    elif run.result.error_code == Pick.Result.NONE or not _names(run.result.message, ("joint state", "clock"))[0]:
        problems.append(f"ended {run.result.error_code}: {run.result.message!r} (wanted a failure naming joint states)")
    elif stopped and run.seconds - (stopped[0] - t0) > 15.0:
        problems.append(f"the executor took {run.seconds - (stopped[0] - t0):.0f} s to notice")
    # After SIGCONT the bridge catches up on the physics it missed: the next goal starts once the arm is still (a
    # goal planned from a moving arm is refused before it moves, "arm is not at the start").
    settle = time.monotonic() + 30.0
    while (speed := graph.joint_speed(3, 10.0)) is not None and speed > 0.05 and time.monotonic() < settle:
        pass
    problems += restart_and_pick(graph, pick, None, Pick.Goal(viewpoint_names=["right"], max_attempts=1), 240.0)
    return Scenario("/joint_states stop (bridge SIGSTOP) while moving", not problems,
                    "; ".join(problems) or run.result.message, time.monotonic() - t0)  # fmt: skip


def fault_corrupt_bag(graph: Graph, pick: PickClient, work: Path) -> Scenario:
    """Record the light-field topic, overwrite bytes of its largest chunk, replay it into the running graph: the
    player must refuse it (exit 2, naming the corruption and the chunk's failed CRC) having published nothing, the
    file must be left as it was, every node must live, and the next goal must work."""
    t0 = time.monotonic()
    bag = work / "lf_bag"
    shutil.rmtree(bag, ignore_errors=True)
    rec = graph.h.start("glassloc_ros", "bag_record", name="bag_record",
                        extra_args=["-o", str(bag), "--max-messages", "2", "/light_field"], oneshot=True)  # fmt: skip
    problems = []
    # The light-field topic is latched (depth 4): the recorder gets the last captures as soon as it subscribes.
    for i in range(2):
        if graph.wait(lambda: not rec.alive(), 10.0):
            break
        graph.call(Capture, PLAYER_CAPTURE, Capture.Request(label=f"bag{i}"), 60.0)
    if not graph.wait(lambda: not rec.alive(), 60.0):
        problems.append("bag_record did not finish")
    graph.h.processes.remove(rec)
    rec.stop()
    mcaps = sorted(bag.glob("*.mcap"))
    if not mcaps:
        return Scenario("replay of a bag with a corrupted chunk", False, "no bag recorded: " + rec.log_text()[-500:],
                        time.monotonic() - t0)  # fmt: skip
    data = bytearray(mcaps[0].read_bytes())
    start = len(data) // 3
    data[start : start + 4096] = bytes((b * 7 + 13) % 256 for b in range(4096))  # a chunk's bytes overwritten
    mcaps[0].write_bytes(bytes(data))
    damaged = bytes(data)
    play = graph.h.start("glassloc_ros", "bag_play", name="bag_play", extra_args=[str(bag), "--linger", "0.5"],
                         oneshot=True)  # fmt: skip
    graph.wait(lambda: not play.alive(), 60.0)
    log = play.log_text()
    code = play.process.returncode
    graph.h.processes.remove(play)
    play.stop()
    if code != 2:
        problems.append(f"bag_play exit {code} (2 expected: the damaged chunk refused): {log[-400:]!r}")
    elif "corrupt" not in log.lower() or "crc" not in log.lower():
        problems.append(f"bag_play failed without naming the corruption and the chunk: {log[-300:]!r}")
    if "published" in log:
        problems.append("bag_play published messages of the damaged bag")
    if mcaps[0].read_bytes() != damaged:
        problems.append("the bag file was changed by bag_play")
    dead = graph.check_crashes("corrupt bag replay")
    if dead:
        problems.append(f"node(s) died: {dead}")
    problems += restart_and_pick(graph, pick, None, Pick.Goal(viewpoint_names=["left"], max_attempts=1), 240.0)
    why = f"bag_play exit {code}: {log.strip().splitlines()[-1][:200] if log.strip() else ''}"
    return Scenario("replay of a bag with a corrupted chunk", not problems, "; ".join(problems) or why,
                    time.monotonic() - t0)  # fmt: skip


def lfp_files_complete(save_dir: Path) -> tuple[int, list[str]]:
    """(number of .lfp files the driver kept, names of those that do not parse with every section's sha1 verified;
    files the driver itself set aside as ``<id>.rejected-<n>.lfp`` are not counted)."""
    from glassloc_ros.lytro.errors import LfpFormatError, LfpIntegrityError
    from glassloc_ros.lytro.lfp import read_container

    bad, n = [], 0
    for f in sorted(save_dir.glob("*.lfp")):
        if ".rejected-" in f.name:
            continue
        n += 1
        try:
            read_container(f.read_bytes(), verify=True)
        except (LfpFormatError, LfpIntegrityError) as err:
            bad.append(f"{f.name}: {err}")
    return n, bad


def fault_link_drop(graph: Graph, pick: PickClient, proxy: Any, save_dir: Path, *, every: bool) -> Scenario:
    """Cut the camera link mid-download (once: the driver resumes; on every connection: the capture fails with a
    reason). Every .lfp on disk must be complete (its sha1 matches its name)."""
    t0 = time.monotonic()
    before, _ = lfp_files_complete(save_dir)
    # Once: 200 kB into the 0.5 MB download, the driver resumes. Every connection: 20 kB each, more reconnects than
    # the driver's retries (resuming 200 kB per connection would still finish a 0.5 MB file in 3).
    proxy.arm(cut_after_bytes=20_000 if every else 200_000, cuts=None if every else 1)
    cuts0 = proxy.stats.cuts
    try:
        res, why = graph.call(Capture, DRIVER_CAPTURE, Capture.Request(label="link-drop"), 180.0)
    finally:
        proxy.disarm()
    cuts = proxy.stats.cuts - cuts0
    after, bad = lfp_files_complete(save_dir)
    problems = []
    if res is None:
        problems.append(why)
    elif cuts == 0:
        problems.append("the proxy never cut the link (download smaller than the cut?)")
    elif every and (res.success or not _names(res.message, ("connection", "closed", "lost", "failed after"))[0]):
        problems.append(f"success={res.success}: {res.message!r} (wanted a failure naming the lost connection)")
    elif not every and not res.success:
        problems.append(f"the capture was not retried to success: {res.message!r}")
    if bad:
        problems.append(f"incomplete .lfp on disk: {bad}")
    if not every and res is not None and res.success and after != before + 1:
        problems.append(f"{after - before} new .lfp files for one capture")
    problems += restart_and_pick(graph, pick, None, Pick.Goal(viewpoint_names=["left"], max_attempts=1), 600.0)
    name = f"camera link cut mid-download {'on every connection' if every else 'once'}"
    msg = f"{cuts} cut(s); {res.message if res is not None else why}"
    return Scenario(name, not problems, "; ".join(problems) or msg, time.monotonic() - t0)


def fault_camera_stopped(graph: Graph, pick: PickClient, proxy: Any, scene: Path) -> Scenario:
    """SIGSTOP the emulator (a camera that stops answering): the capture fails with a timeout reason; SIGCONT, and the
    next goal works."""
    t0 = time.monotonic()
    graph.signal("lytro_emulator", signal.SIGSTOP)
    try:
        res, why = graph.call(Capture, DRIVER_CAPTURE, Capture.Request(label="camera-stopped"), 240.0)
    finally:
        graph.signal("lytro_emulator", signal.SIGCONT)
    # The emulator's own /joint_states buffer froze with it (a real camera has none): its first trigger after the
    # stop finds no fresh pose and takes no picture. Let it catch up before the recovery goal.
    graph.wait(lambda: False, 10.0)
    problems = []
    if res is None:
        problems.append(why)
    elif res.success or not _names(res.message, ("timed out", "timeout", "time"))[0]:
        problems.append(f"success={res.success}: {res.message!r} (wanted a failure naming the timeout)")
    problems += restart_and_pick(graph, pick, None, Pick.Goal(viewpoint_names=["left"], max_attempts=1), 600.0)
    return Scenario("camera stops answering (emulator SIGSTOP)", not problems,
                    "; ".join(problems) or (res.message if res else why), time.monotonic() - t0)  # fmt: skip


# -------------------------------------------------------------------------------------------------- soak
def proc_status(pid: int) -> dict[str, int]:
    """VmRSS (kB) and Threads of a process (empty when gone)."""
    out: dict[str, int] = {}
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            key, _, value = line.partition(":")
            if key in ("VmRSS", "Threads"):
                out[key] = int(value.split()[0])
    except (OSError, ValueError):
        pass
    return out


def group_members(pgids: set[int]) -> list[int]:
    """Live (not zombie) processes whose process group is one of ``pgids``."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            text = stat.read_text()
        except OSError:
            continue
        fields = text[text.rindex(")") + 2 :].split()
        if fields[0] != "Z" and int(fields[2]) in pgids:
            found.append(int(stat.parent.name))
    return found


def run_soak(graph: Graph, pick: PickClient, n: int, goal: Callable[[int], Pick.Goal], timeout: float,
             progress: Progress) -> dict[str, Any]:  # fmt: skip
    samples: list[dict[str, dict[str, int]]] = []
    picks: list[dict[str, Any]] = []
    threads0 = threading.active_count()
    for k in range(n):
        run = pick.run(goal(k), timeout)
        samples.append({name: proc_status(p.process.pid) for name, p in graph.procs.items()})
        r = run.result
        picks.append({"k": k, "accepted": run.accepted, "answered": run.answered, "status": run.status,
                      "error_code": int(r.error_code) if r else None, "message": r.message[:300] if r else "",
                      "seconds": round(run.seconds, 1), "perception_ok": perception_ok(run)})  # fmt: skip
        crashed = graph.check_crashes(f"soak pick {k}")
        progress(f"soak {k + 1}/{n}: {'answered' if run.answered else 'UNANSWERED'} in {run.seconds:.0f} s, "
                 f"code {picks[-1]['error_code']}{'; CRASHED ' + str(crashed) if crashed else ''}")  # fmt: skip
    rss_growth = {}
    thread_growth = {}
    for name in graph.procs:
        first = next((s[name] for s in samples if s.get(name)), {})
        last = samples[-1].get(name, {}) if samples else {}
        if first and last:
            rss_growth[name] = round((last["VmRSS"] - first["VmRSS"]) / 1024.0, 1)
            thread_growth[name] = last["Threads"] - first["Threads"]
    return {"picks": picks, "rss_growth_mb": rss_growth, "thread_growth": thread_growth,
            "rss_mb": [{k: round(v.get("VmRSS", 0) / 1024.0, 1) for k, v in s.items()} for s in samples],
            "client_thread_growth": threading.active_count() - threads0}  # fmt: skip


def soak_png(path: Path, rss: list[dict[str, float]]) -> None:
    """RSS (MB) of every node after each soak pick, one line per node (OpenCV; the project ships no plotting)."""
    import cv2

    if not rss:
        return
    names = sorted(rss[0])
    w, h, m = 900, 420, 60
    img = np.full((h, w, 3), 255, np.uint8)
    hi = max(max(s.get(n, 0.0) for n in names) for s in rss) * 1.1 or 1.0
    colours = [(180, 60, 20), (30, 140, 30), (20, 20, 200), (150, 30, 150), (0, 140, 200), (90, 90, 90), (0, 0, 0)]
    cv2.rectangle(img, (m, 20), (w - 20, h - m), (0, 0, 0), 1)
    for frac in (0.25, 0.5, 0.75, 1.0):
        y = int(h - m - frac * (h - m - 20))
        cv2.putText(img, f"{hi * frac:.0f}", (5, y + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 1)
    for i, name in enumerate(names):
        pts = [(int(m + k / max(1, len(rss) - 1) * (w - m - 20)), int(h - m - s.get(name, 0.0) / hi * (h - m - 20)))
               for k, s in enumerate(rss)]  # fmt: skip
        cv2.polylines(img, [np.array(pts, np.int32)], False, colours[i % len(colours)], 2)
        cv2.putText(img, name, (m + 10 + 140 * (i % 6), h - 25 + 14 * (i // 6)), cv2.FONT_HERSHEY_SIMPLEX, 0.4,
                    colours[i % len(colours)], 1)  # fmt: skip
    cv2.putText(img, f"RSS (MB) of each node after each of {len(rss)} soak picks", (m, 14), cv2.FONT_HERSHEY_SIMPLEX,
                0.45, (0, 0, 0), 1)  # fmt: skip
    cv2.imwrite(str(path), img)


def soak_goal(k: int) -> Pick.Goal:
    """Goal ``k`` of a soak: one viewpoint (left and right in turn), one grasp, and one release pose above the tray
    centre (the gripper's approach axis down), so a grasp that plans is not tried against every tray release."""
    goal = Pick.Goal(viewpoint_names=[VIEWPOINTS[k % 2]], max_attempts=1)
    goal.place_pose.header.frame_id = "base_link"
    x, _, z = load_world().executor_scene()["tray_center_xyz"]  # the executor's tray, base_link
    goal.place_pose.pose.position.x, goal.place_pose.pose.position.z = x, z + 0.13
    goal.place_pose.pose.orientation.y = goal.place_pose.pose.orientation.w = math.sqrt(0.5)
    return goal


# --------------------------------------------------------------------------------------------------- run
def light_graph_parts(graph: Graph, work: Path, n_generated: int, n_soak: int, progress: Progress) -> dict:
    """Hostile planner, concurrency, the light graph's faults and the soak."""
    pick = start_light_graph(graph, work)
    refs = make_refs(graph)
    progress("light graph up; reference build and detection done")
    cases = listed_cases(refs) + param_cases(PARAM_FAULTS) + generated_cases(refs, n_generated)
    cases.sort(key=lambda c: c.target)  # batches per target, for the good-request checks
    hostile = HostileRunner(graph, pick, refs, progress)
    hostile.run(cases)
    progress(f"hostile: {len(cases)} sent, {sum(not r['handled'] for r in hostile.records)} mishandled")
    concurrency = run_concurrency(graph, pick, refs, progress)
    goal = Pick.Goal(viewpoint_names=["left", "right"], max_attempts=1)
    scenarios = [
        fault_kill_mid_stage(graph, pick, "grasp_detector", "detecting", Pick.Result.NO_GRASP,
                             ("went away", "not available", "did not answer"), goal, 240.0),
        fault_kill_mid_stage(graph, pick, "dlv_builder", "building_volume", Pick.Result.VOLUME_FAILED,
                             ("went away", "not available", "did not answer"), goal, 240.0),
        fault_joint_states_stop(graph, pick),
        fault_corrupt_bag(graph, pick, work),
    ]  # fmt: skip
    for s in scenarios:
        progress(f"fault: {s.name}: {'survived' if s.survived else 'NOT SURVIVED'}: {s.why[:200]}")
    soak = run_soak(graph, pick, n_soak, soak_goal,
                    240.0, progress)  # fmt: skip
    return {"hostile": hostile, "concurrency": concurrency, "scenarios": scenarios, "soak": soak}


def camera_graph_parts(graph: Graph, work: Path, root: Path, n_soak: int, progress: Progress) -> dict:
    pick, proxy = start_camera_graph(graph, work, root)
    progress("camera graph up")
    try:
        refs = Refs(light_fields=[])
        hostile = HostileRunner(graph, pick, refs, progress)
        hostile.run(param_cases({"lytro_driver": DRIVER_PARAM_FAULTS}))
        save_dir = work / "captures"
        goal = Pick.Goal(viewpoint_names=["left"], max_attempts=1)
        scenarios = [
            fault_link_drop(graph, pick, proxy, save_dir, every=False),
            fault_link_drop(graph, pick, proxy, save_dir, every=True),
            fault_kill_mid_stage(graph, pick, "lytro_driver", "capturing", Pick.Result.CAPTURE_FAILED,
                                 ("went away", "not available", "did not answer"), goal, 600.0),
            fault_camera_stopped(graph, pick, proxy, root / "config/scenes/scene_a.yaml"),
        ]  # fmt: skip
        for s in scenarios:
            progress(f"fault: {s.name}: {'survived' if s.survived else 'NOT SURVIVED'}: {s.why[:200]}")
        n_lfp, bad_lfp = lfp_files_complete(save_dir)
        soak = run_soak(graph, pick, n_soak, soak_goal,
                        900.0, progress)  # fmt: skip
    finally:
        proxy.close()
    return {"hostile": hostile, "scenarios": scenarios, "soak": soak, "lfp_files": n_lfp, "lfp_incomplete": bad_lfp}


def run_graph(log_dir: Path, body: Callable[[Graph], dict]) -> tuple[dict, Graph, int]:
    """Run ``body`` on a fresh harness; after it stops every process, count the processes left over."""
    with GraphHarness(log_dir, node_name="reliability_planner") as harness:
        graph = Graph(harness)
        out = body(graph)
    time.sleep(1.0)
    leaked = group_members(graph.pgids)
    for pid in leaked:  # clean up, after counting
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGKILL)
    return out, graph, len(leaked)


def run(*, quick: bool, out_dir: Path, progress: Progress) -> dict:
    root = find_root()
    work = Path(tempfile.mkdtemp(prefix="glassloc-reliability-"))
    n_generated = 150 if quick else 450
    n_soak = 10 if quick else 50
    n_camera_soak = 5
    try:
        light, g_light, leaked_light = run_graph(
            work / "logs_light", lambda g: light_graph_parts(g, work, n_generated, n_soak, progress)
        )
        camera, g_cam, leaked_cam = None, None, 0
        if not quick:
            camera, g_cam, leaked_cam = run_graph(
                work / "logs_camera", lambda g: camera_graph_parts(g, work, root, n_camera_soak, progress)
            )
        records = [*light["hostile"].records, *(camera["hostile"].records if camera else [])]
        goods = [*light["hostile"].good_checks, *(camera["hostile"].good_checks if camera else [])]
        scenarios = [*light["scenarios"], *(camera["scenarios"] if camera else [])]
        # A good request that fails after bad ones is a bad request mishandled: counted once per failed check.
        mishandled = sum(not r["handled"] for r in records) + sum(not c["ok"] for c in goods)
        soak = light["soak"]
        crashes = [*g_light.crashes, *(g_cam.crashes if g_cam else [])]
        metrics = {
            "bad_requests_tried": len(records),
            "bad_requests_mishandled": mishandled,
            "node_crashes": len(crashes),
            "fault_scenarios": len(scenarios),
            "fault_scenarios_survived": sum(s.survived for s in scenarios),
            "soak_picks": len(soak["picks"]),
            "soak_unanswered_goals": sum(not p["answered"] for p in soak["picks"]),
            "soak_rss_growth_mb_max": max(soak["rss_growth_mb"].values(), default=0.0),
            "leaked_processes": leaked_light + leaked_cam,
            "concurrency_checks": len(light["concurrency"]),
            "concurrency_checks_passed": sum(c["ok"] for c in light["concurrency"]),
        }
        params = {
            "n_listed": sum(r["source"] == "listed" for r in records),
            "n_generated": sum(r["source"] == "generated" for r in records),
            "per_target": {t: sum(r["target"] == t for r in records) for t in sorted({r["target"] for r in records})},
            "good_checks": len(goods),
            "soak_graph": "light",
            **soak_summary("soak", soak),
            "cancel_tested_stages": [c["check"] for c in light["concurrency"] if c.get("cancel_tested")],
            "scenarios": {s.name: s.survived for s in scenarios},
        }
        if camera:
            params.update(soak_summary("camera_soak", camera["soak"]))
            params["camera_soak_unanswered_goals"] = sum(not p["answered"] for p in camera["soak"]["picks"])
            params["camera_lfp_files"], params["camera_lfp_incomplete"] = camera["lfp_files"], camera["lfp_incomplete"]
        detail = {
            "cases": records, "good_checks": goods, "concurrency": light["concurrency"],
            "scenarios": [s.__dict__ for s in scenarios], "crashes": crashes, "soak": soak,
            "camera_soak": camera["soak"] if camera else None,
        }  # fmt: skip
        (out_dir / "records.json").write_text(json.dumps(detail, indent=1, default=str) + "\n")
        soak_png(out_dir / "soak_rss.png", soak["rss_mb"])
        return {"params": params, "metrics": metrics}
    finally:
        shutil.rmtree(work, ignore_errors=True)


def soak_summary(prefix: str, soak: dict) -> dict:
    picks = soak["picks"]
    return {
        f"{prefix}_picks": len(picks),
        f"{prefix}_rss_growth_mb": soak["rss_growth_mb"],
        f"{prefix}_thread_growth": soak["thread_growth"],
        f"{prefix}_perception_ok": sum(p["perception_ok"] for p in picks),
        f"{prefix}_picked": sum(p["error_code"] == 0 for p in picks),
        f"{prefix}_median_pick_s": float(np.median([p["seconds"] for p in picks])) if picks else 0.0,
    }
