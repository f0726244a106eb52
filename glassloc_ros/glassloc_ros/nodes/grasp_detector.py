"""Node ``grasp_detector``: GlassLoc Algorithm 1 (candidates, LeNet scores, particle search) on the latest DLV.

Subscribes ``volume_topic`` (glassloc_msgs/DepthLikelihoodVolume, reliable + transient local like the DLV
builder's, keeps the latest). Service ``~/detect_grasps`` (glassloc_msgs/DetectGrasps) searches the request's
volume, or the latest one when the request's has no data; it answers success=false + message for an empty or
invalid volume, when no model is loaded, or when no grasp scores above ``min_score``. Publishes the result on
``grasps_topic`` (glassloc_msgs/GraspArray) and gripper outlines coloured by score on ``markers_topic``
(visualization_msgs/MarkerArray). Parameters: see ``config/grasp_detector.yaml`` and docs/grasp.md.

``model_path`` "" = the default classifier shipped with the package (``glassloc_ros/grasp/models/``) if there is
one, a bare name (``grasp_lenet_cue``) = that shipped classifier, "none" = no model, anything else = a file.
``cuboid_size_m`` / ``cuboid_points`` / ``image_size`` all 0 = the model's own feature parameters; explicit
values must match the model's (checked at load). A volume whose ``normalisation`` field differs from the
normalisation the model was trained on is refused (success=false, the node keeps serving).
``dlv_normalisation`` says how DLVs arriving here are built when they do not say so themselves (older
producers, ``normalisation`` ""); when it differs from the model's, a warning is logged at load and with every
search ("" = not checked). A volume whose ``ray_range``, ``cost_window_px`` or ``fusion`` differs from the
model's training volumes is searched, with a warning in the log and the response message.
``approach_origin_xy`` (world x, y of the robot base; [] = off) with ``max_approach_azimuth_rad`` (<= 0 = off)
keeps only grasps whose approach heads away from the robot (see ``glassloc_ros.grasp.Workspace``); when only one
of the two is set the constraint is off and every search warns.
"""

from __future__ import annotations

import math
import threading
from pathlib import Path

import numpy as np
import torch
from geometry_msgs.msg import Point
from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.node import Node
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from glassloc_msgs.msg import DepthLikelihoodVolume, Grasp, GraspArray
from glassloc_msgs.srv import DetectGrasps
from glassloc_ros.dlv.cost import NORMALISATIONS
from glassloc_ros.grasp import (
    CheckpointError,
    DetectionStatus,
    DetectorConfig,
    FeatureConfig,
    GraspClassifier,
    GraspDetector,
    GraspInputError,
    GripperGeometry,
    LikelihoodVolume,
    SearchConfig,
    kernels,
)
from glassloc_ros.grasp.classifier import DLV_OPTION_DEFAULTS
from glassloc_ros.grasp.columns import flat_boxes, obstacle_cylinders
from glassloc_ros.grasp.detector import METHODS, SAMPLERS
from glassloc_ros.grasp.gripper import box_corners
from glassloc_ros.grasp.models import resolve_model_path, shipped_models
from glassloc_ros.nodes import run_node
from glassloc_ros.nodes.conversions import checked_pose_to_matrix, matrix_to_pose, volume_from_msg
from glassloc_ros.nodes.qos import LATCHED_QOS, VOLUME_QOS

# The 12 edges of a box from its 8 corners in box_corners order (bit 2 = x, bit 1 = y, bit 0 = z).
BOX_EDGES = [(a, b) for a in range(8) for b in range(a + 1, 8) if bin(a ^ b).count("1") == 1]


class GraspDetectorNode(Node):
    """Thin wrapper: messages -> LikelihoodVolume -> GraspDetector -> GraspArray + markers."""

    def __init__(self, **kwargs) -> None:
        super().__init__("grasp_detector", **kwargs)
        p = self.declare_parameter
        p("model_path", "")
        p("method", "lenet")  # lenet: the paper's LeNet + particle search; columns: glass columns (no model)
        p("objects_topic", "perceived_objects")  # the columns' bounding cylinders after every detection
        p("device", "cpu")
        p("volume_topic", "depth_likelihood_volume")
        p("grasps_topic", "grasps")
        p("markers_topic", "grasp_markers")
        p("cuboid_size_m", [0.0, 0.0, 0.0])  # all 0: the model's feature parameters
        p("cuboid_points", [0, 0, 0])
        p("image_size", 0)
        p("particles", 100)
        p("iterations", 100)
        # Stop when the mean of the best max_grasps scores rose <= converge_eps over converge_patience iterations
        # (SearchConfig; patience 0 = run all iterations).
        p("converge_patience", SearchConfig().converge_patience)
        p("converge_eps", SearchConfig().converge_eps)
        p("sigma_t2", 1e-4)
        p("sigma_r2", 0.03)
        p("sampler", "mixed")
        p("workspace_min", [0.0, 0.0, 0.0])
        p("workspace_max", [0.0, 0.0, 0.0])  # min == max: use the volume's bounds
        p("table_height_m", math.nan)  # NaN: no table check
        p("max_approach_elevation_rad", math.nan)  # NaN: any approach; else |angle of approach to horizontal| bound
        # [] (or unset, as a YAML [] arrives) = off; else [x, y] world metres. Typed dynamically: a declared empty
        # list would be a byte array and refuse [x, y].
        p("approach_origin_xy", [], ParameterDescriptor(dynamic_typing=True))
        p("max_approach_azimuth_rad", 0.0)  # <= 0: off; else the approach heading's bound about origin -> grasp
        p("approach_clearance_m", 0.0)  # 0: off; else the gripper also clears the table this far back (pre-grasp)
        p("column_edge_margin_m", 0.0)  # columns: 0 = off; else no grasps on a column this near the workspace's side
        p("seed", 1234)
        p("max_grasps", 10)
        p("min_score", 0.5)
        p("nms_translation_m", 0.02)
        p("nms_angle_rad", 0.5)
        p("chunk", 128)
        p("torch_threads", 0)  # 0: torch's default; 1 is faster on an oversubscribed machine (docs/grasp.md)
        p("dlv_normalisation", "")  # the dlv_builder's normalisation; "" = not checked against the model's
        self.add_on_set_parameters_callback(self._validate)
        if self._param("torch_threads") > 0:
            torch.set_num_threads(self._param("torch_threads"))  # process-wide: this node owns its process
        for name, value in self.get_parameters_by_prefix("").items():
            if reason := _invalid_reason(name, value.value):
                self.get_logger().error(f"parameter {name}: {reason} (detect_grasps will answer success=false)")
        valid_origin = not _invalid_reason("approach_origin_xy", self._param("approach_origin_xy"))
        if valid_origin and (warning := self._approach_azimuth()[2]):
            self.get_logger().warn(warning)
        self._lock = threading.Lock()
        self._latest: DepthLikelihoodVolume | None = None
        self._classifier: GraspClassifier | None = None
        self._model_path: Path | None = None
        self._model_error = "no model loaded (set the model_path parameter)"
        self._load_model()
        if self._classifier is not None and self._classifier.device.type == "cpu":
            kernels.warm_up(background=True)  # the feature kernel compiles or loads now, not at the first request
        group = MutuallyExclusiveCallbackGroup()
        self.create_subscription(DepthLikelihoodVolume, self._param("volume_topic"), self._on_volume, VOLUME_QOS)
        self._grasps_pub = self.create_publisher(GraspArray, self._param("grasps_topic"), LATCHED_QOS)
        self._markers_pub = self.create_publisher(MarkerArray, self._param("markers_topic"), LATCHED_QOS)
        self._objects_pub = self.create_publisher(MarkerArray, self._param("objects_topic"), LATCHED_QOS)
        self.create_service(DetectGrasps, "~/detect_grasps", self._on_detect, callback_group=group)
        self.get_logger().info(
            f"listening on '{self._param('volume_topic')}', serving ~/detect_grasps "
            + (
                "(method columns: glass columns, no model)"
                if self._param("method") == "columns"
                else f"({self._param('particles')} particles x {self._param('iterations')} iterations, "
                f"model: {'loaded' if self._classifier else self._model_error})"
            )
        )

    def _param(self, name: str):
        return self.get_parameter(name).value

    def _validate(self, params) -> SetParametersResult:
        """Reject values the core would refuse later, so a bad ``ros2 param set`` fails at once with a reason."""
        for prm in params:
            reason = _invalid_reason(prm.name, prm.value)
            if reason:
                return SetParametersResult(successful=False, reason=f"{prm.name}: {reason}")
        return SetParametersResult(successful=True)

    def _feature_config(self, model: FeatureConfig | None = None) -> FeatureConfig:
        """The cuboid parameters, or ``model``'s when they are all 0."""
        size, points, image = self._param("cuboid_size_m"), self._param("cuboid_points"), self._param("image_size")
        if model is not None and not any(size) and not any(points) and not image:
            return model
        return FeatureConfig(size_m=tuple(size), points=tuple(points), image_size=image)

    def _load_model(self) -> None:
        path = self._param("model_path")
        if path == "none":
            return
        resolved = resolve_model_path(path)
        if resolved is None:
            if path:  # a name no shipped model has ("" with none shipped: no model, no error)
                self._model_error = f"model not loaded: no shipped model '{path}' (shipped: {shipped_models()})"
                self.get_logger().error(self._model_error)
            return
        path = str(resolved)
        try:
            clf = GraspClassifier.load(path, device=self._param("device"))
            wanted = self._feature_config(clf.feature_config)
            if clf.feature_config != wanted:
                raise CheckpointError(
                    f"model {path} was trained with features {clf.feature_config.to_dict()}, "
                    f"but the parameters ask for {wanted.to_dict()}"
                )
        except (GraspInputError, RuntimeError) as err:
            self._model_error = f"model not loaded: {err}"
            self.get_logger().error(self._model_error)
            return
        self._classifier = clf
        self._model_path = Path(path)
        self.get_logger().info(
            f"loaded grasp classifier {path} on {clf.device} ({clf.feature_config.to_dict()}, trained on "
            f"'{clf.dlv_normalisation}' DLVs)"
        )
        if warning := self._normalisation_warning():
            self.get_logger().warn(warning)

    def _normalisation_warning(self) -> str:
        """A mismatch between the ``dlv_normalisation`` parameter and the model's training volumes ("" if none)."""
        told = self._param("dlv_normalisation")
        if self._classifier is None or not told or told == self._classifier.dlv_normalisation:
            return ""
        return (
            f"dlv_normalisation is '{told}' but the grasp model was trained on '{self._classifier.dlv_normalisation}'"
            " DLVs: its scores on these volumes are not meaningful; build the DLV with the model's normalisation "
            "(dlv_builder parameter 'normalisation') or load a model trained on these"
        )

    def _approach_azimuth(self) -> tuple[tuple[float, float] | None, float | None, str]:
        """(origin, bound, warning): both None unless both parameters are set; a warning when only one is."""
        origin = _origin_xy(self._param("approach_origin_xy"))
        bound = self._param("max_approach_azimuth_rad")
        bound = float(bound) if bound > 0 else None
        if (origin is None) == (bound is None):
            return origin, bound, ""
        unset = "approach_origin_xy is empty" if origin is None else "max_approach_azimuth_rad is <= 0"
        return None, None, f"the approach azimuth constraint is off: {unset} (set both to use it)"

    def _detector_config(self) -> DetectorConfig:
        lo, hi = self._param("workspace_min"), self._param("workspace_max")
        table = self._param("table_height_m")
        elevation = self._param("max_approach_elevation_rad")
        origin, azimuth, _ = self._approach_azimuth()
        explicit = any(abs(a - b) > 0 for a, b in zip(lo, hi, strict=True))
        return DetectorConfig(
            method=self._param("method"),
            search=SearchConfig(
                particles=self._param("particles"),
                iterations=self._param("iterations"),
                converge_patience=self._param("converge_patience"),
                converge_eps=self._param("converge_eps"),
                sigma_t2=self._param("sigma_t2"),
                sigma_r2=self._param("sigma_r2"),
                min_score=self._param("min_score"),
                max_grasps=self._param("max_grasps"),
                nms_translation_m=self._param("nms_translation_m"),
                nms_angle_rad=self._param("nms_angle_rad"),
            ),
            gripper=GripperGeometry(),
            workspace_min=tuple(lo) if explicit else None,
            workspace_max=tuple(hi) if explicit else None,
            table_height_m=None if math.isnan(table) else float(table),
            max_approach_elevation_rad=None if math.isnan(elevation) else float(elevation),
            approach_origin_xy=origin,
            max_approach_azimuth_rad=azimuth,
            approach_clearance_m=self._param("approach_clearance_m"),
            column_edge_margin_m=self._param("column_edge_margin_m"),
            sampler=self._param("sampler"),
            seed=self._param("seed"),
            chunk=self._param("chunk"),
        )

    def _on_volume(self, msg: DepthLikelihoodVolume) -> None:
        with self._lock:
            self._latest = msg
        self.get_logger().info(f"received a {msg.size_x}x{msg.size_y}x{msg.size_z} volume ({msg.voxel_size_m} m)")

    def _fail(self, response: DetectGrasps.Response, message: str) -> DetectGrasps.Response:
        response.success = False
        response.message = message
        self.get_logger().error(message)
        return response

    def _on_detect(self, request: DetectGrasps.Request, response: DetectGrasps.Response) -> DetectGrasps.Response:
        msg = request.volume
        if len(msg.data) == 0:
            with self._lock:
                msg = self._latest
            if msg is None:
                return self._fail(response, "the request has no volume and none has been received yet")
        columns = self._param("method") == "columns"
        if self._classifier is None and not columns:
            return self._fail(response, self._model_error)
        if columns and msg.fusion and msg.fusion != "nofit":
            return self._fail(
                response,
                f"the columns method needs a glass-cue volume (dlv_builder fusion 'nofit'), this one was built with "
                f"fusion '{msg.fusion}'",
            )
        try:
            checked_pose_to_matrix(msg.origin, "volume origin")
            data, T_world_grid, voxel = volume_from_msg(msg)
            if data.size and float(np.nanmin(data)) < 0.0:
                raise ValueError(f"likelihoods must be >= 0, the volume has {float(np.nanmin(data)):g}")
            volume = LikelihoodVolume(data, T_world_grid, voxel, msg.header.frame_id or "world")
            config = self._detector_config()
        except ValueError as err:  # GraspInputError is a ValueError
            return self._fail(response, f"invalid volume or parameters: {err}")
        if float(volume.data.max()) <= 0.0:
            return self._fail(response, "the volume is empty (all likelihoods are 0)")
        if columns:
            return self._detect(request, response, msg, volume, config, "")
        if msg.normalisation and msg.normalisation != self._classifier.dlv_normalisation:
            return self._fail(
                response,
                f"the volume was built with normalisation '{msg.normalisation}' but the grasp model was trained on "
                f"'{self._classifier.dlv_normalisation}' volumes, so its scores would not mean anything: build the DLV "
                "with the model's normalisation (dlv_builder parameter 'normalisation') or load a model trained on "
                "these",
            )
        self.get_logger().info(f"searching grasps in a {volume.shape} volume")
        stated = self._normalisation_warning() if not msg.normalisation else ""  # the volume's own field wins
        options = self._classifier.dlv_option_mismatches({name: getattr(msg, name) for name in DLV_OPTION_DEFAULTS})
        built_otherwise = (
            "the volume was built with " + ", ".join(options) + ": scores may be less reliable than on volumes "
            "like the model's training set (set the dlv_builder parameters of those names to the model's)"
            if options
            else ""
        )
        for warning in (stated, built_otherwise, self._approach_azimuth()[2]):
            if warning:
                self.get_logger().warn(warning)
        return self._detect(request, response, msg, volume, config, built_otherwise)

    def _detect(self, request, response, msg, volume: LikelihoodVolume, config: DetectorConfig, warning: str):
        """Run the detector and answer (grasps, markers and perceived objects published)."""
        last = [-1]

        def progress(k: int, total: int, best: float) -> None:
            if total and (k * 10) // total != last[0]:
                last[0] = (k * 10) // total
                self.get_logger().info(f"particle search {k}/{total}, best score {best:.3f}")

        try:
            det = GraspDetector(self._classifier, config).detect(
                volume, max_grasps=request.max_grasps or None, progress=progress
            )
        except GraspInputError as err:
            return self._fail(response, f"grasp detection failed: {err}")
        header = Header(stamp=msg.header.stamp, frame_id=volume.frame_id)
        out = GraspArray(header=header)
        out.grasps = [
            Grasp(pose=matrix_to_pose(T), width_m=float(w), score=float(s))
            for T, w, s in zip(det.poses, det.widths_m, det.scores, strict=True)
        ]
        self._grasps_pub.publish(out)
        self._markers_pub.publish(self._markers(header, det.poses, det.scores, config.gripper))
        # Before the answer: a client that plans against the perceived objects finds them there.
        self._objects_pub.publish(object_markers(header, det.objects, config.table_height_m or 0.0))
        response.grasps = out
        response.success = det.status is DetectionStatus.OK
        response.message = f"{det.status.value}: {det.reason} ({det.seconds:.1f} s)"
        if warning:
            response.message += f"; warning: {warning}"
        # One call site per severity: rclpy refuses a call site whose severity changes between calls
        # ("Logger severity cannot be changed between calls") and the exception would end the node.
        if response.success:
            self.get_logger().info(response.message)
        else:
            self.get_logger().warn(response.message)
        return response

    def _markers(self, header: Header, poses: np.ndarray, scores: np.ndarray, gripper: GripperGeometry) -> MarkerArray:
        """One LINE_LIST per grasp: palm and finger box edges, red (score 0) to green (score 1)."""
        arr = MarkerArray(markers=[Marker(header=header, ns="grasps", action=Marker.DELETEALL)])
        corners = box_corners(gripper.boxes())
        for i, (T, s) in enumerate(zip(poses, scores, strict=True)):
            m = Marker(header=header, ns="grasps", id=i, type=Marker.LINE_LIST, action=Marker.ADD)
            m.pose.orientation.w = 1.0
            m.scale.x = 0.003 if i else 0.006
            m.color = ColorRGBA(r=float(1 - s), g=float(s), b=0.0, a=1.0)
            for box in corners:
                world = box @ T[:3, :3].T + T[:3, 3]
                for a, b in BOX_EDGES:
                    m.points += [Point(x=float(world[a, 0]), y=float(world[a, 1]), z=float(world[a, 2])),
                                 Point(x=float(world[b, 0]), y=float(world[b, 1]), z=float(world[b, 2]))]  # fmt: skip
            arr.markers.append(m)
        return arr


def object_markers(header: Header, columns, table_height_m: float) -> MarkerArray:
    """The perceived objects as the executor's ``object_poses_topic`` reads them: a DELETEALL, then per upright
    glass column (:func:`~glassloc_ros.grasp.columns.obstacle_cylinders`) a CYLINDER (ns ``column_<k>``, id 1,
    pose at its centre, scale (2 r, 2 r, h)) and per flat column (:func:`~glassloc_ros.grasp.columns.flat_boxes`)
    a CUBE (ns ``flat_<k>``, id 1, pose at its centre turned to the footprint's long axis, scale = size)."""
    arr = MarkerArray(markers=[Marker(header=header, ns="columns", action=Marker.DELETEALL)])
    shapes = [(f"column_{k}", Marker.CYLINDER, c, 0.0, (2.0 * r, 2.0 * r, h))
              for k, (c, r, h) in enumerate(obstacle_cylinders(columns, table_height_m))]  # fmt: skip
    shapes += [
        (f"flat_{k}", Marker.CUBE, c, a, size) for k, (c, a, size) in enumerate(flat_boxes(columns, table_height_m))
    ]
    for ns, kind, centre, heading, size in shapes:
        m = Marker(header=header, ns=ns, id=1, type=kind, action=Marker.ADD)
        m.pose.position.x, m.pose.position.y, m.pose.position.z = (float(v) for v in centre)
        m.pose.orientation.z, m.pose.orientation.w = float(np.sin(heading / 2)), float(np.cos(heading / 2))
        m.scale.x, m.scale.y, m.scale.z = (float(v) for v in size)
        m.color = ColorRGBA(r=0.2, g=0.6, b=1.0, a=0.4)
        arr.markers.append(m)
    return arr


_POSITIVE_INTS = {
    "particles": 1,
    "iterations": 0,
    "converge_patience": 0,
    "max_grasps": 1,
    "chunk": 1,
    "seed": 0,
    "torch_threads": 0,
}


def _invalid_reason(name: str, value) -> str:
    """Why ``value`` is not acceptable for parameter ``name`` ("" if it is)."""
    if name == "method" and value not in METHODS:
        return f"must be one of {METHODS}, got {value!r}"
    if name == "sampler" and value not in SAMPLERS:
        return f"must be one of {SAMPLERS}, got {value!r}"
    if name in _POSITIVE_INTS and value < _POSITIVE_INTS[name]:
        return f"must be >= {_POSITIVE_INTS[name]}, got {value}"
    if name == "image_size" and value != 0 and value < 24:
        return f"must be 0 (the model's) or >= 24 (LeNet), got {value}"
    if name in ("cuboid_size_m", "cuboid_points", "workspace_min", "workspace_max"):
        vals = list(value)
        if len(vals) != 3 or not all(math.isfinite(v) for v in vals):
            return f"must be three finite numbers, got {vals}"
        if name == "cuboid_size_m" and any(vals) and min(vals) <= 0:
            return f"must be three positive lengths (or all 0 for the model's), got {vals}"
        if name == "cuboid_points" and any(vals) and min(vals) < 2:
            return f"must be three integers >= 2 (or all 0 for the model's), got {vals}"
    if name in ("sigma_t2", "sigma_r2", "nms_translation_m", "nms_angle_rad", "converge_eps") and not (
        math.isfinite(value) and value >= 0
    ):
        return f"must be finite and >= 0, got {value}"
    if name == "min_score" and not 0.0 <= value <= 1.0:
        return f"must be in [0, 1], got {value}"
    if name in ("approach_clearance_m", "column_edge_margin_m") and not (math.isfinite(value) and value >= 0.0):
        return f"must be finite and >= 0 (0 = off), got {value}"
    if name == "table_height_m" and math.isinf(value):
        return "must be finite (or NaN for no table check)"
    if name == "max_approach_elevation_rad" and not (math.isnan(value) or 0.0 <= value <= math.pi / 2):
        return f"must be in [0, pi/2] (or NaN for any approach), got {value}"
    if name == "approach_origin_xy":
        try:
            _origin_xy(value)
        except ValueError as err:
            return str(err)
    if name == "max_approach_azimuth_rad" and not (math.isfinite(value) and value <= math.pi):
        return f"must be <= pi (0 or negative = off), got {value}"
    if name == "dlv_normalisation" and value not in ("", *NORMALISATIONS):
        return f"must be '' (not checked) or one of {NORMALISATIONS}, got {value!r}"
    if name == "device":
        try:
            torch.device(value)
        except RuntimeError as err:
            return f"not a torch device: {err}"
    return ""


def _origin_xy(value) -> tuple[float, float] | None:
    """The ``approach_origin_xy`` parameter as (x, y), None when empty or unset; ValueError when malformed."""
    if value is None or (not isinstance(value, str | bytes) and len(value) == 0):
        return None
    vals = list(value) if not isinstance(value, str | bytes) else [value]
    if len(vals) != 2 or not all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
        raise ValueError(f"must be [] (off) or two numbers [x, y] (world metres), got {value!r}")
    if not all(math.isfinite(v) for v in vals):
        raise ValueError(f"must be two finite numbers, got {vals}")
    return float(vals[0]), float(vals[1])


def main(args: list[str] | None = None) -> None:
    run_node(GraspDetectorNode, args, threads=2)


if __name__ == "__main__":
    main()
