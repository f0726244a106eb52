"""Node ``lightfield_player``: serves recorded light-field files (``.npz``) as if they came from a camera.

It answers the same ``capture`` service as the Lytro driver, so a task planner, the DLV builder or a test can
run the graph from files on disk (renders of the simulator, or decoded real captures) without a camera.

Parameters: ``directory`` (folder of ``*.npz`` light fields, played in name order), ``loop`` (start again after
the last file), ``encoding`` (rgb8 | rgb16 | 32FC3 for the published views), ``topic`` (default ``light_field``).
Service: ``~/capture`` (glassloc_msgs/Capture). Publishes glassloc_msgs/LightField on ``topic``.
"""

from __future__ import annotations

from pathlib import Path

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node

from glassloc_msgs.msg import LightField as LightFieldMsg
from glassloc_msgs.srv import Capture
from glassloc_ros.lightfield import LightField
from glassloc_ros.lightfield.lightfield import LightFieldFormatError
from glassloc_ros.nodes import run_node
from glassloc_ros.nodes.conversions import lightfield_to_msg
from glassloc_ros.nodes.qos import LIGHT_FIELD_QOS

ENCODINGS = ("rgb8", "rgb16", "32FC3")


class LightFieldPlayer(Node):
    """Plays a folder of light-field files through the ``capture`` service and the light-field topic."""

    def __init__(self, **kwargs) -> None:
        super().__init__("lightfield_player", **kwargs)
        self.declare_parameter("directory", "")
        self.declare_parameter("loop", True)
        self.declare_parameter("encoding", "rgb16")
        self.declare_parameter("topic", "light_field")
        self.add_on_set_parameters_callback(self._validate_parameters)
        self._index = 0
        topic = self.get_parameter("topic").value
        self._publisher = self.create_publisher(LightFieldMsg, topic, LIGHT_FIELD_QOS)
        self.create_service(Capture, "~/capture", self._on_capture)
        self.get_logger().info(
            f"serving {len(self._files())} light field(s) from '{self.get_parameter('directory').value}' "
            f"on ~/capture, publishing on '{topic}'"
        )

    def _validate_parameters(self, params) -> SetParametersResult:
        for p in params:
            if p.name == "encoding" and p.value not in ENCODINGS:
                return SetParametersResult(successful=False, reason=f"encoding must be one of {ENCODINGS}")
            if p.name == "topic":  # the publisher is made once, at start-up
                return SetParametersResult(successful=False, reason="topic: read once at start-up; restart the node")
        return SetParametersResult(successful=True)

    def _files(self) -> list[Path]:
        directory = Path(self.get_parameter("directory").value)
        return sorted(directory.glob("*.npz")) if directory.is_dir() else []

    def _on_capture(self, request: Capture.Request, response: Capture.Response) -> Capture.Response:
        files = self._files()
        if not files:
            response.success = False
            response.message = f"no *.npz light fields in '{self.get_parameter('directory').value}'"
            self.get_logger().error(response.message)
            return response
        if self._index >= len(files):
            if not self.get_parameter("loop").value:
                response.success = False
                response.message = f"all {len(files)} light field(s) played and loop is false"
                return response
            self._index = 0
        path = files[self._index]
        self._index += 1
        try:
            lf = LightField.load(path)
        except LightFieldFormatError as err:
            response.success = False
            response.message = str(err)
            self.get_logger().error(response.message)
            return response
        if request.label:
            lf.extra["label"] = request.label
        raw = None
        if request.include_raw and lf.lfp_path and Path(lf.lfp_path).is_file():
            raw = Path(lf.lfp_path).read_bytes()
        msg = lightfield_to_msg(lf, encoding=self.get_parameter("encoding").value, include_raw=raw)
        self._publisher.publish(msg)
        response.success = True
        response.message = f"played {path.name} ({self._index}/{len(files)})"
        response.light_field = msg
        response.lfp_path = str(path)
        self.get_logger().info(response.message)
        return response


def main(args: list[str] | None = None) -> None:
    run_node(LightFieldPlayer, args)


if __name__ == "__main__":
    main()
