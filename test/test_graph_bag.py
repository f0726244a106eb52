"""Graph test: record LightField messages from the running graph, replay them, compare byte for byte."""

import subprocess
import time

import pytest
from test_graph_lightfield import write_lightfields

from glassloc_msgs.msg import LightField as LightFieldMsg
from glassloc_msgs.srv import Capture
from glassloc_ros.bag.store import BagReader
from glassloc_ros.launcher import find_executable
from glassloc_ros.nodes.lightfield_player import LIGHT_FIELD_QOS

pytestmark = pytest.mark.graph


def wait_exit(proc, timeout):
    deadline = time.monotonic() + timeout
    while proc.alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    return proc.process.poll()


def test_record_and_replay_lightfields_byte_for_byte(graph, tmp_path):
    lf_dir = tmp_path / "lf"
    lf_dir.mkdir()
    write_lightfields(lf_dir, count=2)
    bag = tmp_path / "captures_bag"
    graph.start("glassloc_ros", "lightfield_player", params={"directory": str(lf_dir)})
    recorder = graph.start(
        "glassloc_ros", "bag_record", extra_args=["-o", str(bag), "--max-messages", "2", "/light_field"], oneshot=True
    )
    graph.wait_for_service("/lightfield_player/capture", Capture)
    graph.spin_until(lambda: graph.node.count_subscribers("/light_field") >= 1, 30, "the recorder's subscription")
    for _ in range(2):
        assert graph.call(Capture, "/lightfield_player/capture", Capture.Request()).success
    live = graph.wait_for_messages("/light_field", LightFieldMsg, count=2, qos=LIGHT_FIELD_QOS, raw=True)
    assert wait_exit(recorder, 30) == 0, graph.logs()

    with BagReader(bag) as reader:
        (topic,) = reader.topics()
        assert topic.msgtype == "glassloc_msgs/msg/LightField" and topic.count == 2
        assert topic.qos[0].durability == 1  # transient local, as the player offered it
        recorded = [m.data for m in reader.messages()]
    assert recorded == [bytes(d) for d in live]

    graph.start(
        "glassloc_ros",
        "bag_play",
        name="bag_play",
        extra_args=[str(bag), "--rate", "4", "--wait-for-subscribers", "1"],
        remappings={"/light_field": "/replayed"},
        oneshot=True,
    )
    replayed = graph.wait_for_messages("/replayed", LightFieldMsg, count=2, qos=LIGHT_FIELD_QOS, raw=True)
    assert [bytes(d) for d in replayed] == recorded


def test_bag_play_rejects_a_truncated_bag(tmp_path):
    bag = tmp_path / "bad"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("rosbag2_bagfile_information: {version: 9}\n")
    result = subprocess.run(
        [str(find_executable("glassloc_ros", "bag_play")), str(bag)], capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2
    assert "cannot open bag" in result.stderr
