"""Node ``lytro_driver``: triggers a first-generation Lytro over Wi-Fi, decodes the capture, stamps its pose.

Service ``~/capture`` (glassloc_msgs/Capture): trigger -> download the .lfp (written to disk first) ->
decode -> pose at the trigger time from ``/joint_states`` + FK + hand-eye -> publish glassloc_msgs/LightField
on ``topic`` (optionally with the raw .lfp bytes, so a recorded bag keeps the originals) and return it.
Camera errors and timeouts come back as ``success=false`` with the reason; the node keeps serving.
Parameters: see ``config/lytro_driver.yaml`` and docs/lytro.md. All the work is in ``glassloc_ros.lytro``.
"""

from __future__ import annotations

import importlib
import os
import threading

from rcl_interfaces.msg import SetParametersResult
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from rclpy.event_handler import QoSMessageLostInfo, SubscriptionEventCallbacks
from rclpy.node import Node
from sensor_msgs.msg import JointState

from glassloc_msgs.msg import LightField as LightFieldMsg
from glassloc_msgs.srv import Capture
from glassloc_ros.geometry import transform_from_pose_list
from glassloc_ros.lytro import ClientConfig, LytroCapturer, LytroClient, PoseStamper
from glassloc_ros.lytro.driver import POSE_WAIT_S
from glassloc_ros.nodes import run_node
from glassloc_ros.nodes.conversions import lightfield_to_msg, stamp_to_ns
from glassloc_ros.nodes.lightfield_player import ENCODINGS
from glassloc_ros.nodes.qos import LIGHT_FIELD_QOS

IDENTITY_POSE = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
# Parameters read at every capture; every other one is read once at start-up.
RUNTIME_PARAMETERS = ("encoding", "publish_raw")


def load_callable(spec: str):
    """'package.module:function' -> the function."""
    module, _, name = spec.partition(":")
    if not module or not name:
        raise ValueError(f"expected 'module:function', got {spec!r}")
    return getattr(importlib.import_module(module), name)


class LytroDriver(Node):
    def __init__(self, **kwargs) -> None:
        super().__init__("lytro_driver", **kwargs)
        d = self.declare_parameter
        d("host", "127.0.0.1")  # the emulator; the real camera is 10.100.1.1 (config/lytro_driver.yaml)
        d("port", 5678)
        d("connect_timeout_s", 5.0)
        d("io_timeout_s", 10.0)
        d("retries", 3)
        d("chunk_size", 262144)
        d("integrity_retries", 2)
        d("save_dir", os.path.expanduser("~/.ros/glassloc_lytro"))
        d("topic", "light_field")
        d("encoding", "rgb16")
        d("publish_raw", False)
        d("frame_id", "lf_camera_optical")
        d("world_frame_id", "world")
        d("pose_source", "joint_states")  # or "fixed"
        d("joint_states_topic", "/joint_states")
        d("fk", "glassloc_ros.arm:camera_pose")
        d("fk_joints", [""])
        d("T_world_base", IDENTITY_POSE)
        d("T_fk_cam", IDENTITY_POSE)
        d("fixed_T_world_cam", IDENTITY_POSE)
        d("max_joint_gap_s", 0.2)
        d("pose_wait_s", POSE_WAIT_S)
        g = self.get_parameter
        config = ClientConfig(
            host=g("host").value, port=g("port").value, connect_timeout_s=g("connect_timeout_s").value,
            io_timeout_s=g("io_timeout_s").value, retries=g("retries").value, chunk_size=g("chunk_size").value,
        )  # fmt: skip
        stamper = None
        source = g("pose_source").value
        if source == "joint_states":
            fk = load_callable(g("fk").value)
            joints = [j for j in g("fk_joints").value if j]
            if not joints:
                from glassloc_ros.arm import ARM_JOINTS

                joints = list(ARM_JOINTS)
            stamper = PoseStamper(
                fk, joints,
                T_world_base=transform_from_pose_list(g("T_world_base").value, "T_world_base"),
                T_fk_cam=transform_from_pose_list(g("T_fk_cam").value, "T_fk_cam"),
                max_gap_ns=int(g("max_joint_gap_s").value * 1e9),
            )  # fmt: skip
            self.create_subscription(
                # Deep queue: while calibration or decoding holds the interpreter for seconds, the joint states
                # around the trigger wait here instead of being dropped (2000 = 20 s at 100 Hz).
                JointState, g("joint_states_topic").value, self._on_joint_state, 2000,
                # One at a time and in order: concurrent callbacks could add samples out of order, and the
                # buffer drops out-of-order samples, leaving gaps around the trigger time.
                callback_group=MutuallyExclusiveCallbackGroup(),
                # Samples the middleware dropped before this node took them: part of a pose failure's reason.
                event_callbacks=SubscriptionEventCallbacks(message_lost=self._on_joint_states_lost),
            )  # fmt: skip
        elif source != "fixed":
            raise ValueError(f"pose_source must be 'joint_states' or 'fixed', got {source!r}")
        self.capturer = LytroCapturer(
            LytroClient(config),
            g("save_dir").value,
            clock=lambda: self.get_clock().now().nanoseconds,
            stamper=stamper,
            fixed_T_world_cam=transform_from_pose_list(g("fixed_T_world_cam").value, "fixed_T_world_cam"),
            frame_id=g("frame_id").value,
            world_frame_id=g("world_frame_id").value,
            integrity_retries=g("integrity_retries").value,
            pose_wait_s=g("pose_wait_s").value,
            progress=lambda msg: self.get_logger().info(msg),
        )
        self._joint_states_lost = 0
        self._lock = threading.Lock()
        self._publisher = self.create_publisher(LightFieldMsg, g("topic").value, LIGHT_FIELD_QOS)
        self.create_service(Capture, "~/capture", self._on_capture, callback_group=MutuallyExclusiveCallbackGroup())
        # Every parameter but publish_raw and encoding is read once, above: refuse changes rather than ignore them.
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.get_logger().info(
            f"Lytro at {config.host}:{config.port}; saving to {g('save_dir').value}; pose from {source}; "
            f"publishing on '{g('topic').value}'"
        )

    def _validate_parameters(self, params) -> SetParametersResult:
        for prm in params:
            if prm.name == "encoding" and prm.value not in ENCODINGS:
                return SetParametersResult(successful=False, reason=f"encoding must be one of {ENCODINGS}")
            if prm.name not in RUNTIME_PARAMETERS:
                return SetParametersResult(
                    successful=False, reason=f"{prm.name}: read once at start-up; restart the node with the new value"
                )
        return SetParametersResult(successful=True)

    def _on_joint_state(self, msg: JointState) -> None:
        if self.capturer.stamper is not None:
            self.capturer.stamper.buffer.add(stamp_to_ns(msg.header.stamp), list(msg.name), list(msg.position))

    def _on_joint_states_lost(self, info: QoSMessageLostInfo) -> None:
        self._joint_states_lost = info.total_count

    def _on_capture(self, request: Capture.Request, response: Capture.Response) -> Capture.Response:
        with self._lock:
            result = self.capturer.capture(label=request.label)
        response.lfp_path = result.lfp_path
        t = result.timings or {}
        response.camera_s = float(t.get("trigger_s", 0.0))
        response.download_s = float(t.get("download_s", 0.0))
        response.decode_s = float(t.get("decode_total_s", t.get("decode_s", 0.0)))
        if not result.success:
            response.success = False
            response.message = f"{result.status.value}: {result.reason}"
            if self._joint_states_lost:
                response.message += f" ({self._joint_states_lost} joint states lost by the middleware so far)"
            self.get_logger().error(f"capture failed: {response.message}")
            return response
        lf = result.light_field
        raw = result.lfp_bytes if (request.include_raw or self.get_parameter("publish_raw").value) else None
        msg = lightfield_to_msg(lf, encoding=self.get_parameter("encoding").value, include_raw=raw)
        self._publisher.publish(msg)
        t = result.timings
        response.success = True
        response.message = (
            f"captured {lf.capture_id} -> {result.lfp_path} (download {t.get('download_s', 0):.2f} s, "
            f"decode {t.get('decode_s', 0):.2f} s)"
        )
        response.light_field = msg
        self.get_logger().info(response.message)
        return response


def main(args: list[str] | None = None) -> None:
    run_node(LytroDriver, args, threads=3)


if __name__ == "__main__":
    main()
