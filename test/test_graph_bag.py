"""Graph test: record LightField messages from the running graph, replay them, compare byte for byte."""

import subprocess
import time

import pytest
from std_msgs.msg import Header as HeaderMsg
from test_graph_lightfield import write_lightfields

from glassloc_msgs.msg import LightField as LightFieldMsg
from glassloc_msgs.srv import Capture
from glassloc_ros.bag.store import BagReader, BagWriter, make_typestore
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


def test_bag_play_refuses_a_bag_with_a_damaged_chunk_and_publishes_nothing(graph, tmp_path):
    """Bytes overwritten inside a recorded message: bag_play exits 2 naming the bag and the chunk whose CRC fails,
    publishes nothing and leaves the file as it was."""
    store = make_typestore()
    Header, Time = store.types["std_msgs/msg/Header"], store.types["builtin_interfaces/msg/Time"]
    bag = tmp_path / "damaged"
    with BagWriter(bag) as writer:
        writer.add_topic("/header", "std_msgs/msg/Header")
        for i in range(3):
            msg = Header(stamp=Time(sec=i, nanosec=0), frame_id=f"frame_{i}" * 50)
            writer.write("/header", 1_000 + i, bytes(store.serialize_cdr(msg, "std_msgs/msg/Header")))
    mcap = next(bag.glob("*.mcap"))
    data = bytearray(mcap.read_bytes())
    at = data.index(b"frame_1")
    data[at : at + 7] = b"garbage"
    mcap.write_bytes(bytes(data))
    received = []
    graph.node.create_subscription(HeaderMsg, "/header", received.append, 10)
    # A player that replayed the bag would wait for this test's subscription and then publish to it.
    args = [str(bag), "--wait-for-subscribers", "1", "--wait-timeout", "10"]
    play = graph.start("glassloc_ros", "bag_play", name="bag_play", extra_args=args, oneshot=True)
    assert wait_exit(play, 60) == 2, play.log_text()
    graph.processes.remove(play)  # its exit status 2 is the expected answer
    log = play.log_text()
    assert "corrupt" in log and "chunk 1 of 1" in log and "CRC-32" in log and str(bag) in log, log
    t_end = time.monotonic() + 1.0
    graph.spin_until(lambda: time.monotonic() > t_end, 5.0, "a second of spinning")
    assert received == [] and "published" not in log
    assert mcap.read_bytes() == bytes(data)
