"""rosbag2 store (rosbags, mcap, metadata v9): round trip, QoS, unknown or changed types, truncated files. No ROS
graph."""

import os
from pathlib import Path

import pytest
import yaml
from rosbags.rosbag2 import StoragePlugin, Writer

from glassloc_ros.bag.store import (
    BagError,
    BagReader,
    BagWriter,
    QosSpec,
    make_typestore,
    mcap_chunks,
    playback_schedule,
)

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(autouse=True)
def _interfaces_on_path(monkeypatch):
    # glassloc_msgs .msg files are found through AMENT_PREFIX_PATH, as in a sourced workspace.
    prefixes = [str(ROOT / "install" / "glassloc_msgs"), os.environ.get("AMENT_PREFIX_PATH", "")]
    monkeypatch.setenv("AMENT_PREFIX_PATH", os.pathsep.join(p for p in prefixes if p))


def serialized_header(store, frame: str) -> bytes:
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    return bytes(store.serialize_cdr(Header(stamp=Time(sec=1, nanosec=2), frame_id=frame), "std_msgs/msg/Header"))


def test_roundtrip_keeps_bytes_timestamps_and_qos(tmp_path):
    store = make_typestore(["glassloc_msgs/msg/LightField"])
    latched = QosSpec(reliability=1, durability=1, depth=4)
    payloads = [serialized_header(store, f"f{i}") for i in range(3)]
    with BagWriter(tmp_path / "bag") as writer:
        writer.add_topic("/header", "std_msgs/msg/Header", [latched])
        writer.add_topic("/lf", "glassloc_msgs/msg/LightField")
        for i, data in enumerate(payloads):
            writer.write("/header", 1_000 + i * 500_000_000, data)
    meta = yaml.safe_load((tmp_path / "bag" / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9 and meta["storage_identifier"] == "mcap"
    with BagReader(tmp_path / "bag") as reader:
        topics = {t.topic: t for t in reader.topics()}
        assert topics["/header"].qos == (latched,)
        assert topics["/lf"].msgtype == "glassloc_msgs/msg/LightField"
        got = list(reader.messages())
    assert [m.data for m in got] == payloads
    assert [m.timestamp_ns for m in got] == [1_000, 500_001_000, 1_000_001_000]


def test_unknown_message_type_is_a_clear_error(tmp_path):
    writer = Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    conn = writer.add_connection("/x", "nowhere_msgs/msg/Thing", msgdef="int32 a", rihs01="RIHS01_" + "0" * 64)
    writer.write(conn, 1, b"\x00\x01\x00\x00\x05\x00\x00\x00")
    writer.close()
    with pytest.raises(BagError, match="unknown message type 'nowhere_msgs/msg/Thing'"):
        BagReader(tmp_path / "bag")


def test_bag_recorded_with_an_older_message_definition_is_refused(tmp_path):
    """A field added to a glassloc_msgs type since the recording: the recorded hash is not the installed one."""
    name = "glassloc_msgs/msg/DepthLikelihoodVolume"
    installed = (ROOT / "install/glassloc_msgs/share/glassloc_msgs/msg/DepthLikelihoodVolume.msg").read_text()
    older = installed.split("\nstring ray_range")[0].rsplit("\n# The other build options", 1)[0] + "\n"
    assert "normalisation" in older and "ray_range" not in older
    old_share = tmp_path / "old" / "share" / "glassloc_msgs" / "msg"
    old_share.mkdir(parents=True)
    (old_share / "DepthLikelihoodVolume.msg").write_text(older)
    old_store = make_typestore([name], search_prefixes=[tmp_path / "old"])
    writer = Writer(tmp_path / "bag", version=9, storage_plugin=StoragePlugin.MCAP)
    writer.open()
    writer.add_connection("/v", name, typestore=old_store)
    writer.close()
    with pytest.raises(BagError, match=r"recorded with another definition of glassloc_msgs/msg/DepthLikelihoodVolume"):
        BagReader(tmp_path / "bag")
    with BagWriter(tmp_path / "now") as now:  # recorded with the installed definition: accepted
        now.add_topic("/v", name)
    with BagReader(tmp_path / "now") as reader:
        assert [t.msgtype for t in reader.topics()] == [name]


def test_truncated_bag_is_a_clear_error(tmp_path):
    store = make_typestore()
    with BagWriter(tmp_path / "bag") as writer:
        writer.add_topic("/header", "std_msgs/msg/Header")
        for i in range(200):
            writer.write("/header", i, serialized_header(store, "x" * 200))
    mcap = next((tmp_path / "bag").glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[: mcap.stat().st_size // 2])
    with pytest.raises(BagError, match=r"corrupt or truncated|cannot open"), BagReader(tmp_path / "bag") as reader:
        list(reader.messages())


def test_missing_bag_and_existing_output(tmp_path):
    with pytest.raises(BagError, match="cannot open"):
        BagReader(tmp_path / "nope")
    (tmp_path / "exists").mkdir()
    with pytest.raises(BagError, match="already exists"):
        BagWriter(tmp_path / "exists")


def test_playback_schedule_keeps_spacing_scaled_by_rate():
    assert playback_schedule([5_000_000_000, 5_500_000_000, 7_000_000_000], 2.0) == [0.0, 0.25, 1.0]
    with pytest.raises(ValueError):
        playback_schedule([1], 0.0)


def test_a_damaged_chunk_is_refused_naming_the_chunk_and_the_file_is_left_as_it_was(tmp_path):
    """BagWriter seals every chunk's CRC-32; bytes overwritten inside a message are a BagError naming the bag and
    the chunk (rosbags verifies the CRC), before any message is yielded; reading never changes the file. A bag
    from rosbags' own writer (CRC 0) is read and counted as unverified."""
    store = make_typestore()
    payloads = [serialized_header(store, f"frame_{i:03d}" * 40) for i in range(5)]
    with BagWriter(tmp_path / "bag") as writer:
        writer.add_topic("/header", "std_msgs/msg/Header")
        for i, data in enumerate(payloads):
            writer.write("/header", 1_000 + i, data)
    mcap = next((tmp_path / "bag").glob("*.mcap"))
    (chunk,) = mcap_chunks(mcap)
    assert chunk.crc != 0 and chunk.compression == ""
    with BagReader(tmp_path / "bag") as reader:
        assert reader.unverified_chunks == 0
        assert [m.data for m in reader.messages()] == payloads  # the sealed CRC matches the data
    data = bytearray(mcap.read_bytes())
    at = data.index(b"frame_002")
    data[at : at + 4] = b"XXXX"  # inside the third message's frame id: the CDR still parses
    mcap.write_bytes(bytes(data))
    with BagReader(tmp_path / "bag") as reader:
        got = []
        with pytest.raises(BagError, match=r"corrupt.*chunk 1 of 1 .*fails its CRC-32.*the bag was not changed"):
            got.extend(reader.messages())
        assert got == []
    assert mcap.read_bytes() == bytes(data)

    raw = Writer(tmp_path / "raw", version=9, storage_plugin=StoragePlugin.MCAP)
    raw.open()
    conn = raw.add_connection("/header", "std_msgs/msg/Header", typestore=store)
    raw.write(conn, 1, payloads[0])
    raw.close()
    with BagReader(tmp_path / "raw") as reader:
        assert reader.unverified_chunks == 1
        assert [m.data for m in reader.messages()] == payloads[:1]
