"""The simulated GlassLoc graph of ``config/launch/sim_graph.yaml``, started as processes on a private domain.

The launch file is the one source of the simulated graph's settings: ``glassloc_launch`` starts it for a user's
own planner, and the demo and the protocol start it here with a few per-run changes (the scene, a free emulator
port, the capture folder, options a caller names). :class:`SimGraph` starts the nodes in dependency order on a
:class:`~glassloc_ros.testing.graph.GraphHarness` and waits until every service and the ``pick`` action answer.
"""

from __future__ import annotations

import copy
import re
import time
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from glassloc_ros.arm.description import config_dir
from glassloc_ros.launcher import load_launch_file
from glassloc_ros.testing.graph import GraphError, GraphHarness

#: Node executables of the simulated graph, in start order.
NODES = ("fetch_bridge", "lytro_emulator", "lytro_driver", "dlv_builder", "grasp_detector", "arm_executor")


def sim_graph_file() -> Path:
    d = config_dir()
    if d is None or not (d / "launch" / "sim_graph.yaml").is_file():
        raise FileNotFoundError("config/launch/sim_graph.yaml not found (set GLASSLOC_ROOT to the workspace)")
    return d / "launch" / "sim_graph.yaml"


def load_sim_graph(path: str | Path | None = None) -> dict[str, dict[str, Any]]:
    """``{executable: launch entry}`` of the simulated graph (params_files resolved to absolute paths)."""
    entries = load_launch_file(Path(path) if path is not None else sim_graph_file())
    out = {e["executable"]: e for e in entries}
    missing = [n for n in NODES if n not in out]
    if missing:
        raise ValueError(f"{path or sim_graph_file()}: the simulated graph needs {missing}")
    return out


def node_parameters(entry: Mapping[str, Any]) -> dict[str, Any]:
    """The parameters a launch entry starts its node with: its params files' ``ros__parameters`` (in order),
    then the entry's own ``params``."""
    import yaml

    out: dict[str, Any] = {}
    for f in entry.get("params_files", []):
        doc = yaml.safe_load(Path(f).read_text()) or {}
        for section in doc.values():
            if isinstance(section, dict):
                out.update(section.get("ros__parameters", {}))
    out.update(entry.get("params", {}))
    return out


def deployed_perception(path: str | Path | None = None) -> dict[str, Any]:
    """What perception the simulated graph runs: the capture viewpoints (the executor's ``default_viewpoints``,
    what a pick goal naming none captures from), the dlv_builder's parameters, the detector's ``model_path`` and
    the emulated camera (``--width``, ``--grid``, ``--spp``). The DLV benchmark measures this volume."""
    graph = load_sim_graph(path)
    args = graph["lytro_emulator"].get("args", [])

    def arg(name: str, default: int) -> int:
        return int(args[args.index(name) + 1]) if name in args else default

    return {
        "viewpoints": list(node_parameters(graph["arm_executor"])["default_viewpoints"]),
        "dlv": node_parameters(graph["dlv_builder"]),
        "model_path": node_parameters(graph["grasp_detector"]).get("model_path", ""),
        "camera": {"width": arg("--width", 96), "grid": arg("--grid", 7), "spp": arg("--spp", 4)},
    }


def dlv_config(params: Mapping[str, Any]):
    """The DLVConfig of dlv_builder parameters ``params`` (``node_parameters``): the options a build reads."""
    from glassloc_ros.dlv import DLVConfig

    return DLVConfig(
        num_depths=int(params["num_depths"]),
        normalisation=params["normalisation"],
        ray_range=params["ray_range"],
        cost_window_px=int(params["cost_window_px"]),
        fusion=params["fusion"],
        cue_min_views=int(params.get("cue_min_views", 1)),
        cue_static_edge_px=int(params.get("cue_static_edge_px", 0)),
    )


def detector_config(params: Mapping[str, Any], **extra):
    """The DetectorConfig of grasp_detector parameters ``params`` (``node_parameters``): its method, workspace,
    table and approach limits, plus ``extra`` fields (a search, a sampler, ...)."""
    from glassloc_ros.grasp import DetectorConfig

    return DetectorConfig(
        method=params.get("method", "lenet"),
        workspace_min=tuple(params["workspace_min"]),
        workspace_max=tuple(params["workspace_max"]),
        table_height_m=float(params["table_height_m"]),
        approach_origin_xy=tuple(params["approach_origin_xy"]),
        max_approach_azimuth_rad=float(params["max_approach_azimuth_rad"]),
        approach_clearance_m=float(params["approach_clearance_m"]),
        **extra,
    )


def emulator_args(args: list[str], **changes: Any) -> list[str]:
    """The emulator's argument list with ``--<name> value`` replaced or added for each change (``scene``,
    ``port``, ...; ``None`` removes the option)."""
    out = list(args)
    for name, value in changes.items():
        flag = "--" + name.replace("_", "-")
        if flag in out:
            i = out.index(flag)
            del out[i : i + 2]
        if value is not None:
            out += [flag, str(value)]
    return out


class SimGraph:
    """Start the simulated graph on ``harness``.

    Parameters
    ----------
    harness : an entered GraphHarness (its domain, its log folder).
    scene : the scene spec the bridge simulates and the emulator renders (table, tray, lighting; the objects
        are rendered where the bridge has them).
    capture_dir : the driver's ``save_dir`` (every .lfp and its sidecar).
    params : per-executable parameter changes, e.g. ``{"grasp_detector": {"particles": 100}}``.
    emulator : emulator option changes, e.g. ``{"spp": 8}``.
    launch_file : another launch file with the same nodes (default config/launch/sim_graph.yaml).
    """

    def __init__(
        self,
        harness: GraphHarness,
        *,
        scene: str | Path,
        capture_dir: str | Path,
        params: Mapping[str, Mapping[str, Any]] | None = None,
        emulator: Mapping[str, Any] | None = None,
        launch_file: str | Path | None = None,
    ) -> None:
        self.harness = harness
        self.entries = copy.deepcopy(load_sim_graph(launch_file))
        self.scene = Path(scene).resolve()
        for exe, changes in (params or {}).items():
            if exe not in self.entries:
                raise ValueError(f"no node '{exe}' in the simulated graph; nodes: {list(self.entries)}")
            self.entries[exe].setdefault("params", {}).update(changes)
        self.entries["fetch_bridge"].setdefault("params", {})["scene_file"] = str(self.scene)
        self.entries["lytro_driver"].setdefault("params", {})["save_dir"] = str(Path(capture_dir).resolve())
        self.emulator_changes = {"scene": str(self.scene), "port": 0, **(emulator or {})}
        self.port: int | None = None
        self.startup_s = 0.0

    def param(self, executable: str, name: str) -> Any:
        """A parameter as the graph starts that node (launch entry), None if the entry does not set it."""
        return self.entries[executable].get("params", {}).get(name)

    def _start(self, exe: str, **extra: Any):
        e = self.entries[exe]
        return self.harness.start(
            e["package"], exe, name=e.get("name"), params=e.get("params"), params_files=e["params_files"],
            remappings=e.get("remappings"), extra_args=extra.get("args", e.get("args", [])),
        )  # fmt: skip

    def start(self, timeout_s: float = 120.0) -> SimGraph:
        from sensor_msgs.msg import JointState

        from glassloc_msgs.srv import BuildVolume, Capture, DetectGrasps, ExecuteGrasp, MoveToViewpoint

        t0 = time.monotonic()
        g = self.harness
        self._start("fetch_bridge")
        emu = self._start("lytro_emulator", args=emulator_args(self.entries["lytro_emulator"]["args"],
                                                               **self.emulator_changes))  # fmt: skip
        deadline = time.monotonic() + timeout_s
        while self.port is None:
            m = re.search(r"LYTRO_EMULATOR_PORT=(\d+)", emu.log_text())
            if m:
                self.port = int(m.group(1))
            elif not emu.alive() or time.monotonic() > deadline:
                raise GraphError(f"lytro_emulator did not report its port\n{g.logs()}")
            else:
                time.sleep(0.1)
        self.entries["lytro_driver"]["params"]["port"] = self.port
        for exe in ("lytro_driver", "dlv_builder", "grasp_detector", "arm_executor"):
            self._start(exe)
        for name, srv in (
            ("/arm_executor/move_to_viewpoint", MoveToViewpoint),
            ("/arm_executor/execute_grasp", ExecuteGrasp),
            ("/lytro_driver/capture", Capture),
            ("/dlv_builder/build_volume", BuildVolume),
            ("/grasp_detector/detect_grasps", DetectGrasps),
        ):
            g.wait_for_service(name, srv, timeout=timeout_s)
        # The emulator, the driver and the executor all need the bridge's joint states.
        g.spin_until(lambda: g.node.count_subscribers("/joint_states") >= 3, timeout_s, "joint-state subscribers")
        g.wait_for_messages("/joint_states", JointState, count=1, timeout=30)
        self.startup_s = time.monotonic() - t0
        return self
