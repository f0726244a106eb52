"""In-process node test (own rclpy Context): the player validates parameters and reports an empty folder."""

from rclpy.executors import SingleThreadedExecutor
from rclpy.parameter import Parameter

from glassloc_msgs.srv import Capture
from glassloc_ros.nodes.lightfield_player import LightFieldPlayer


def test_player_rejects_bad_encoding_and_reports_missing_files(ros_context, tmp_path):
    node = LightFieldPlayer(context=ros_context, parameter_overrides=[Parameter("directory", value=str(tmp_path))])
    try:
        result = node.set_parameters([Parameter("encoding", value="jpeg")])[0]
        assert not result.successful and "encoding" in result.reason
        assert node.get_parameter("encoding").value == "rgb16"

        client = node.create_client(Capture, "/lightfield_player/capture")
        executor = SingleThreadedExecutor(context=ros_context)
        executor.add_node(node)
        assert client.wait_for_service(timeout_sec=10)
        future = client.call_async(Capture.Request())
        executor.spin_until_future_complete(future, timeout_sec=10)
        response = future.result()
        assert not response.success and "no *.npz" in response.message
        executor.shutdown()
    finally:
        node.destroy_node()
