"""Node ``dlv_builder``: fuses buffered or given light fields into a Depth Likelihood Volume (GlassLoc eqs. 1-6).

Subscribes ``light_field_topic`` (glassloc_msgs/LightField) and buffers the newest ``max_buffered`` light fields
(one per capture_id). Service ``~/build_volume`` (glassloc_msgs/BuildVolume) fuses the request's light fields, or
the buffered ones (in stamp order) when the request has none, publishes the volume on ``volume_topic`` (latched)
and three maximum-intensity projections as mono8 sensor_msgs/Image on ``<volume_topic>/mip_xy``, ``/mip_xz``,
``/mip_yz``
(PNG-ready: 0-255 scaled to the volume maximum), and horizontal slices of the volume at the world heights
``slice_heights_m`` on ``<volume_topic>/slice_xy_<i>`` (mono8, same scale; rows = y from the top).
Service ``~/clear`` (std_srvs/Trigger) empties the buffer.
Parameters (config/dlv_builder.yaml): the workspace box and voxel size, depth hypotheses, ray-difference and
suppression settings, the torch ``device`` and the memory budget. Bad input is answered with success=false.
"""

from __future__ import annotations

import threading
import time
from collections import OrderedDict

import numpy as np
from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup, ReentrantCallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import Image
from std_msgs.msg import Header
from std_srvs.srv import Trigger

from glassloc_msgs.msg import DepthLikelihoodVolume
from glassloc_msgs.msg import LightField as LightFieldMsg
from glassloc_msgs.srv import BuildVolume
from glassloc_ros.dlv import DLVConfig, DLVInputError, WorkspaceGrid, build_dlv
from glassloc_ros.dlv.builder import BUILD_FUSIONS as FUSIONS
from glassloc_ros.dlv.cost import KERNELS, NORMALISATIONS, SHIFT_METHODS, is_cost_window
from glassloc_ros.dlv.cue import CUE_FUSIONS
from glassloc_ros.dlv.grid import SPACINGS
from glassloc_ros.dlv.pictures import height_slices, projections
from glassloc_ros.dlv.ray_range import RAY_RANGES
from glassloc_ros.lightfield import LightField
from glassloc_ros.lightfield.lightfield import LightFieldFormatError
from glassloc_ros.nodes import run_node
from glassloc_ros.nodes.conversions import checked_pose_to_matrix, lightfield_from_msg, ns_to_stamp, volume_to_msg
from glassloc_ros.nodes.qos import LIGHT_FIELD_QOS, VOLUME_QOS
from glassloc_ros.world import WorldConfigError, load_world


def mono8(img: np.ndarray, header: Header) -> Image:
    msg = Image(header=header, height=img.shape[0], width=img.shape[1], encoding="mono8", step=img.shape[1])
    msg.data = img.tobytes()
    return msg


class _Value:
    """``.value`` of a parameter value (the shape ``get_parameter`` returns), for a request being checked."""

    def __init__(self, value) -> None:
        self.value = value


class DLVBuilder(Node):
    """Buffers light fields and builds Depth Likelihood Volumes on request."""

    def __init__(self, **kwargs) -> None:
        super().__init__("dlv_builder", **kwargs)
        defaults = DLVConfig()
        self.declare_parameter("world_frame", "world")
        self.declare_parameter("workspace_min", [-0.3, -0.3, -0.02])
        self.declare_parameter("workspace_max", [0.3, 0.3, 0.28])
        self.declare_parameter("voxel_size_m", 0.002)
        self.declare_parameter("num_depths", defaults.num_depths)
        self.declare_parameter("depth_min_m", defaults.depth_min_m)
        self.declare_parameter("depth_max_m", defaults.depth_max_m)
        self.declare_parameter("depth_spacing", defaults.depth_spacing)
        self.declare_parameter("gradient_weight", defaults.gradient_weight)
        self.declare_parameter("pad_px", defaults.pad_px)
        self.declare_parameter("suppress_reflections", defaults.suppress_reflections)
        self.declare_parameter("tau", defaults.tau)
        self.declare_parameter("saturation_level", defaults.saturation_level)
        self.declare_parameter("high_likelihood_fraction", defaults.high_likelihood_fraction)
        self.declare_parameter("high_likelihood_quantile", defaults.high_likelihood_quantile)
        self.declare_parameter("device", defaults.device)
        self.declare_parameter("memory_budget_mb", defaults.memory_budget_bytes // 2**20)
        self.declare_parameter("max_buffered", 8)
        self.declare_parameter("light_field_topic", "light_field")
        self.declare_parameter("volume_topic", "depth_likelihood_volume")
        self.declare_parameter("slice_heights_m", [0.02, 0.06, 0.10, 0.14])
        self.declare_parameter("fusion", defaults.fusion)
        self.declare_parameter("cue_min_views", defaults.cue_min_views)
        self.declare_parameter("cue_static_edge_px", defaults.cue_static_edge_px)
        self.declare_parameter("normalisation", defaults.normalisation)
        self.declare_parameter("cost_window_px", defaults.cost_window_px)
        self.declare_parameter("shift_method", defaults.shift_method)
        self.declare_parameter("shift_tolerance", defaults.shift_tolerance)
        self.declare_parameter("kernel", defaults.kernel)
        self.declare_parameter("ray_range", defaults.ray_range)
        # The fixed table and tray (config/world.yaml, in the world frame), for cue_static_edge_px.
        try:
            self._static_boxes = load_world().static_boxes()
            self._static_note = f"{len(self._static_boxes)} boxes"
        except WorldConfigError as err:
            self._static_boxes, self._static_note = [], f"not read: {err}"
        self.add_on_set_parameters_callback(self._validate_parameters)

        self._lock = threading.Lock()
        self._build_lock = threading.Lock()
        self._buffer: OrderedDict[str, LightField] = OrderedDict()
        self._received = 0
        volume_topic = self.get_parameter("volume_topic").value
        self._volume_pub = self.create_publisher(DepthLikelihoodVolume, volume_topic, VOLUME_QOS)
        self._image_pubs = {
            name: self.create_publisher(Image, f"{volume_topic}/{name}", VOLUME_QOS)
            for name in ("mip_xy", "mip_xz", "mip_yz")
        }
        # Slice topics are fixed at start (one per configured height); heights may change between builds.
        self._slice_pubs = [
            self.create_publisher(Image, f"{volume_topic}/slice_xy_{i}", VOLUME_QOS)
            for i in range(len(self.get_parameter("slice_heights_m").value))
        ]
        lf_topic = self.get_parameter("light_field_topic").value
        self.create_subscription(
            LightFieldMsg, lf_topic, self._on_light_field, LIGHT_FIELD_QOS, callback_group=ReentrantCallbackGroup()
        )
        build_group = MutuallyExclusiveCallbackGroup()
        self.create_service(BuildVolume, "~/build_volume", self._on_build, callback_group=build_group)
        self.create_service(Trigger, "~/clear", self._on_clear, callback_group=ReentrantCallbackGroup())
        self.get_logger().info(
            f"buffering light fields from '{lf_topic}', serving ~/build_volume, publishing '{volume_topic}'"
        )

    # -- parameters -------------------------------------------------------------------------------------------
    def _validate_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name == "depth_spacing" and p.value not in SPACINGS:
                return SetParametersResult(successful=False, reason=f"depth_spacing must be one of {SPACINGS}")
            if p.name in ("workspace_min", "workspace_max") and len(p.value) != 3:
                return SetParametersResult(successful=False, reason=f"{p.name} must have 3 values")
            if p.name == "normalisation" and p.value not in NORMALISATIONS:
                return SetParametersResult(successful=False, reason=f"normalisation must be one of {NORMALISATIONS}")
            if p.name == "cost_window_px" and not is_cost_window(p.value):
                return SetParametersResult(successful=False, reason="cost_window_px must be an odd number >= 1")
            if p.name == "shift_method" and p.value not in SHIFT_METHODS:
                return SetParametersResult(successful=False, reason=f"shift_method must be one of {SHIFT_METHODS}")
            if p.name == "kernel" and p.value not in KERNELS:
                return SetParametersResult(successful=False, reason=f"kernel must be one of {KERNELS}")
            if p.name == "ray_range" and p.value not in RAY_RANGES:
                return SetParametersResult(successful=False, reason=f"ray_range must be one of {RAY_RANGES}")
            if p.name == "fusion" and p.value not in FUSIONS:
                return SetParametersResult(successful=False, reason=f"fusion must be one of {FUSIONS}")
            if p.name == "slice_heights_m" and len(p.value) != len(self._slice_pubs):
                return SetParametersResult(
                    successful=False, reason=f"slice_heights_m must keep its {len(self._slice_pubs)} entries"
                )
            if p.name in ("voxel_size_m", "num_depths", "memory_budget_mb", "max_buffered") and not p.value > 0:
                return SetParametersResult(successful=False, reason=f"{p.name} must be positive")
        # The rest of what a build checks, on the configuration and grid the next build would use.
        changed = {p.name: p.value for p in params}
        try:
            config = self._config(changed)
            config.validate()
            if config.fusion in CUE_FUSIONS and config.cue_static_edge_px > 0 and not self._static_boxes:
                raise DLVInputError(f"cue_static_edge_px needs the fixed scene of world.yaml ({self._static_note})")
            self._grid(changed)
        except (DLVInputError, ValueError) as err:
            return SetParametersResult(successful=False, reason=f"{', '.join(changed)}: {err}")
        return SetParametersResult(successful=True)

    def _value(self, name: str, changed: dict | None):
        """Parameter ``name``: its value in ``changed`` (a set request being checked), else the current one."""
        return changed[name] if changed and name in changed else self.get_parameter(name).value

    def _config(self, changed: dict | None = None) -> DLVConfig:
        g = lambda name: _Value(self._value(name, changed))  # noqa: E731
        return DLVConfig(
            num_depths=int(g("num_depths").value),
            depth_min_m=float(g("depth_min_m").value),
            depth_max_m=float(g("depth_max_m").value),
            depth_spacing=str(g("depth_spacing").value),
            gradient_weight=float(g("gradient_weight").value),
            pad_px=int(g("pad_px").value),
            suppress_reflections=bool(g("suppress_reflections").value),
            tau=float(g("tau").value),
            saturation_level=float(g("saturation_level").value),
            high_likelihood_fraction=float(g("high_likelihood_fraction").value),
            high_likelihood_quantile=float(g("high_likelihood_quantile").value),
            device=str(g("device").value),
            memory_budget_bytes=int(g("memory_budget_mb").value) * 2**20,
            fusion=str(g("fusion").value),
            normalisation=str(g("normalisation").value),
            cost_window_px=int(g("cost_window_px").value),
            shift_method=str(g("shift_method").value),
            shift_tolerance=float(g("shift_tolerance").value),
            kernel=str(g("kernel").value),
            ray_range=str(g("ray_range").value),
            cue_min_views=int(g("cue_min_views").value),
            cue_static_edge_px=int(g("cue_static_edge_px").value),
        )

    def _grid(self, changed: dict | None = None) -> WorkspaceGrid:
        g = lambda name: _Value(self._value(name, changed))  # noqa: E731
        return WorkspaceGrid.from_box(
            np.asarray(g("workspace_min").value, dtype=np.float64),
            np.asarray(g("workspace_max").value, dtype=np.float64),
            float(g("voxel_size_m").value),
            frame_id=str(g("world_frame").value),
        )

    # -- callbacks --------------------------------------------------------------------------------------------
    def _on_light_field(self, msg: LightFieldMsg) -> None:
        try:
            lf = lightfield_from_msg(msg)
        except (LightFieldFormatError, ValueError) as err:
            self.get_logger().error(f"dropped light field '{msg.capture_id}': {err}")
            return
        key = lf.capture_id or f"unnamed-{self._received}"
        with self._lock:
            self._received += 1
            self._buffer.pop(key, None)
            self._buffer[key] = lf
            while len(self._buffer) > int(self.get_parameter("max_buffered").value):
                dropped, _ = self._buffer.popitem(last=False)
                self.get_logger().warning(f"buffer full: dropped the oldest light field '{dropped}'")
            n = len(self._buffer)
        self.get_logger().info(f"buffered light field '{key}' ({n} in buffer)")

    def _on_clear(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        with self._lock:
            n = len(self._buffer)
            self._buffer.clear()
        response.success, response.message = True, f"cleared {n} buffered light field(s)"
        self.get_logger().info(response.message)
        return response

    def _fail(self, response: BuildVolume.Response, message: str) -> BuildVolume.Response:
        response.success, response.message = False, message
        self.get_logger().error(f"build_volume failed: {message}")
        return response

    def _request_light_field(self, i: int, msg: LightFieldMsg) -> LightField:
        """A request's light field #i, checked as a request (unit quaternion, the builder's world frame)."""
        what = f"light field #{i} ('{msg.capture_id}')"
        world = str(self.get_parameter("world_frame").value)
        if msg.world_frame_id not in ("", world):
            raise LightFieldFormatError(
                f"{what}: camera_pose is in frame '{msg.world_frame_id}', the workspace in '{world}' (no tf here)"
            )
        checked_pose_to_matrix(msg.camera_pose, f"{what} camera_pose")
        try:
            return lightfield_from_msg(msg)
        except LightFieldFormatError as err:
            raise LightFieldFormatError(f"{what}: {err}") from err

    def _on_build(self, request: BuildVolume.Request, response: BuildVolume.Response) -> BuildVolume.Response:
        t0 = time.perf_counter()
        try:
            if request.light_fields:
                fields = [self._request_light_field(i, m) for i, m in enumerate(request.light_fields)]
                source = "request"
            else:
                with self._lock:
                    # Stamp order, not arrival order: a replayed bag may deliver out of order, and the fused
                    # volume (float sums) and its capture_ids must not depend on that.
                    items = sorted(self._buffer.items(), key=lambda kv: (kv[1].stamp_ns, kv[1].capture_id))
                fields = [lf for _, lf in items]
                used_keys = [key for key, _ in items]  # an unnamed light field is buffered as "unnamed-<n>"
                source = "buffer"
            grid = self._grid()
            config = self._config()
            heights = [float(h) for h in self.get_parameter("slice_heights_m").value]
        except (LightFieldFormatError, DLVInputError, ValueError) as err:
            return self._fail(response, f"bad input: {err}")
        if not fields:
            return self._fail(response, "no light fields: none in the request and none buffered (zero viewpoints)")
        self.get_logger().info(f"building DLV from {len(fields)} light field(s) ({source}) over grid {grid.shape}")
        try:
            with self._build_lock:
                result = build_dlv(
                    fields, grid, config, static_boxes=self._static_boxes, progress=lambda m: self.get_logger().info(m)
                )
        except DLVInputError as err:
            return self._fail(response, str(err))
        except (MemoryError, RuntimeError) as err:  # torch allocation failures surface as RuntimeError
            return self._fail(response, f"build ran out of resources: {err}")
        stamp = max(lf.stamp_ns for lf in fields)
        msg = volume_to_msg(
            result.volume,
            T_world_grid=grid.T_world_grid,
            voxel_size_m=grid.voxel_size_m,
            frame_id=grid.frame_id,
            stamp_ns=stamp,
            capture_ids=result.capture_ids,
            reflection_suppressed=result.reflection_suppressed,
            tau=result.tau,
            normalisation=config.normalisation,
            ray_range=config.ray_range,
            cost_window_px=config.cost_window_px,
            fusion=config.fusion,
        )
        self._volume_pub.publish(msg)
        header = Header(stamp=ns_to_stamp(stamp), frame_id=grid.frame_id)
        for name, img in projections(result.volume).items():
            self._image_pubs[name].publish(mono8(img, header))
        for i, (pub, h) in enumerate(zip(self._slice_pubs, heights, strict=True)):
            try:
                (img,) = height_slices(result.volume, grid, [h])
            except ValueError as err:  # a height outside this grid: no slice image, the build still succeeds
                self.get_logger().warning(f"slice_xy_{i} not published: {err}")
                continue
            pub.publish(mono8(img, header))
        if request.clear_buffer and source == "buffer":
            with self._lock:
                for key in used_keys:
                    self._buffer.pop(key, None)
        response.success = True
        response.volume = msg
        response.build_seconds = time.perf_counter() - t0
        supp = result.suppression
        response.message = (
            f"fused {len(fields)} viewpoint(s) into {grid.shape} voxels in {response.build_seconds:.1f} s"
            + (f"; reflection suppression excluded {supp.excluded_rays} rays" if supp is not None else "")
        )
        self.get_logger().info(response.message)
        return response


def main(args: list[str] | None = None) -> None:
    run_node(DLVBuilder, args, threads=3)


if __name__ == "__main__":
    main()
