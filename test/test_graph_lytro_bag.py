"""Graph test: emulator + lytro_driver -> bag_record /light_field -> bag_play -> dlv_builder; same DLV as live."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message
from test_graph_lytro import start_emulator

from glassloc_msgs.msg import LightField as LightFieldMsg
from glassloc_msgs.srv import BuildVolume, Capture
from glassloc_ros.bag.store import BagReader
from glassloc_ros.nodes.conversions import volume_from_msg

pytestmark = pytest.mark.graph

# The camera 0.45 m above the table looking straight down (optical z = -world z): the emulator's synthetic
# textured plane (0.45 m away) is the table top z = 0.
DOWN = [0.0, 0.0, 0.45, 1.0, 0.0, 0.0, 0.0]
DLV = {"workspace_min": [-0.03, -0.03, -0.02], "workspace_max": [0.03, 0.03, 0.02], "voxel_size_m": 0.004,
       "num_depths": 16, "tau": 1e-4}  # fmt: skip


def build_buffered(graph, service: str, count: int):
    """Build from the node's buffer once it holds ``count`` light fields (delivery is asynchronous)."""
    for _ in range(100):
        res = graph.call(BuildVolume, service, BuildVolume.Request(), 120)
        if res.success and len(res.volume.capture_ids) == count:
            return res
        until = time.monotonic() + 0.2
        graph.spin_until(lambda until=until: time.monotonic() > until, 5, "a pause")
    raise AssertionError(f"{service}: {res.message}\n{graph.logs()}")


def test_recorded_captures_replay_into_the_same_dlv(graph, tmp_path):
    _, port = start_emulator(graph, "--grid", "3")
    graph.start(
        "glassloc_ros", "lytro_driver",
        params={"host": "127.0.0.1", "port": port, "save_dir": str(tmp_path / "lfp"), "encoding": "32FC3",
                "pose_source": "fixed", "fixed_T_world_cam": DOWN, "publish_raw": True},
    )  # fmt: skip
    graph.start("glassloc_ros", "dlv_builder", name="dlv_live", params=DLV)
    bag = tmp_path / "captures_bag"
    recorder = graph.start(
        "glassloc_ros", "bag_record", extra_args=["-o", str(bag), "--max-messages", "2", "/light_field"], oneshot=True
    )
    graph.wait_for_service("/lytro_driver/capture", Capture, timeout=30)
    graph.spin_until(lambda: graph.node.count_subscribers("/light_field") >= 2, 30, "recorder and live builder")
    ids = []
    for label in ("first", "second"):
        res = graph.call(Capture, "/lytro_driver/capture", Capture.Request(label=label), timeout=60)
        assert res.success, res.message + graph.logs()
        ids.append(res.light_field.capture_id)
    live = build_buffered(graph, "/dlv_live/build_volume", 2)
    deadline = time.monotonic() + 30
    while recorder.alive() and time.monotonic() < deadline:
        time.sleep(0.1)
    assert recorder.process.poll() == 0, graph.logs()
    with BagReader(bag) as reader:
        (topic,) = reader.topics()
        assert topic.msgtype == "glassloc_msgs/msg/LightField" and topic.count == 2
        recorded = [deserialize_message(m.data, LightFieldMsg) for m in reader.messages()]
    # The bag keeps the original .lfp bytes (publish_raw), identical to the files the driver saved.
    assert [m.capture_id for m in recorded] == ids, ([m.capture_id for m in recorded], ids, graph.logs())
    assert all(bytes(m.lfp_data) == Path(m.lfp_path).read_bytes() for m in recorded)

    # Replay the bag (remapped) into a second builder that never saw the live topic.
    graph.start("glassloc_ros", "dlv_builder", name="dlv_replay", params={**DLV, "light_field_topic": "/replayed"})
    graph.wait_for_subscribers("/replayed")  # the player exits after publishing: its latched copies go with it
    graph.start(
        "glassloc_ros", "bag_play", name="bag_play",
        extra_args=[str(bag), "--wait-for-subscribers", "1", "--linger", "3"], remappings={"/light_field": "/replayed"},
        oneshot=True,
    )  # fmt: skip
    replayed = build_buffered(graph, "/dlv_replay/build_volume", 2)

    got = (list(live.volume.capture_ids), list(replayed.volume.capture_ids), ids)
    assert got[0] == got[1] == ids, f"capture ids live / replayed / captured: {got}\n{graph.logs()}"
    v_live, T_live, voxel_live = volume_from_msg(live.volume)
    v_replay, T_replay, voxel_replay = volume_from_msg(replayed.volume)
    assert v_live.shape == v_replay.shape and np.isfinite(v_live).all() and float(v_live.max()) > 0
    # Bitwise: the bag holds the published bytes, and the build is deterministic on the same input.
    differ = v_live != v_replay
    assert not differ.any(), (
        f"{int(differ.sum())} of {differ.size} voxels differ, max |diff| {float(np.abs(v_live - v_replay).max()):.3g}"
        f" (live max {float(v_live.max()):.3g}); live: {live.message}; replayed: {replayed.message}\n{graph.logs()}"
    )
    assert np.array_equal(T_live, T_replay) and voxel_live == voxel_replay, (T_live, T_replay, voxel_live, voxel_replay)
