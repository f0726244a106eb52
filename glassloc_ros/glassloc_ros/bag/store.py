"""rosbag2 files (mcap storage, metadata version 9 as Jazzy writes) through the ``rosbags`` library; no ROS.

Messages stay serialized (CDR bytes) end to end: the recorder writes what the middleware delivered and the player
publishes those bytes unchanged, so a replayed message is byte-identical to the recorded one.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore


class BagError(RuntimeError):
    """A bag cannot be written or read: unknown message type, truncated or corrupt file, existing output."""


@dataclass(frozen=True)
class QosSpec:
    """The QoS a topic was offered with (rmw enum values, shared by rclpy and rosbags)."""

    reliability: int = 1  # RELIABLE
    durability: int = 2  # VOLATILE
    history: int = 1  # KEEP_LAST
    depth: int = 10

    def to_rosbags(self) -> Qos:
        zero = QosTime(sec=0, nsec=0)
        return Qos(
            history=QosHistory(self.history),
            depth=self.depth,
            reliability=QosReliability(self.reliability),
            durability=QosDurability(self.durability),
            deadline=zero,
            lifespan=zero,
            liveliness=QosLiveliness.AUTOMATIC,
            liveliness_lease_duration=zero,
            avoid_ros_namespace_conventions=False,
        )

    @classmethod
    def from_rosbags(cls, qos: Qos) -> QosSpec:
        return cls(
            reliability=qos.reliability.value,
            durability=qos.durability.value,
            history=qos.history.value,
            depth=max(1, int(qos.depth)),
        )


@dataclass(frozen=True)
class BagMessage:
    topic: str
    msgtype: str
    timestamp_ns: int
    data: bytes


def _interface_prefixes() -> list[Path]:
    return [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]


def _named_types(ftype: tuple) -> list[str]:
    """Message type names a rosbags field type refers to (a NAME, or a sequence/array of NAMEs)."""
    kind, rest = ftype
    if kind.name == "NAME":
        return [rest]
    if kind.name in ("SEQUENCE", "ARRAY"):
        return _named_types(rest[0])
    return []


def make_typestore(msgtypes: Sequence[str] = (), search_prefixes: Sequence[Path] | None = None) -> Typestore:
    """Jazzy's standard types plus every ``pkg/msg/Name`` in ``msgtypes`` (and what they use) found as
    ``<prefix>/share/<pkg>/msg/<Name>.msg`` on AMENT_PREFIX_PATH. Unknown types raise BagError."""
    store = get_typestore(Stores.ROS2_JAZZY)
    prefixes = list(search_prefixes) if search_prefixes is not None else _interface_prefixes()
    pending = list(msgtypes)
    while pending:
        name = pending.pop()
        if name in store.fielddefs:
            continue
        parts = name.split("/")
        if len(parts) != 3 or parts[1] != "msg":
            raise BagError(f"unknown message type '{name}': expected 'package/msg/Name'")
        pkg, _, type_name = parts
        path = next(
            (
                p / "share" / pkg / "msg" / f"{type_name}.msg"
                for p in prefixes
                if (p / "share" / pkg / "msg" / f"{type_name}.msg").is_file()
            ),
            None,
        )
        if path is None:
            raise BagError(
                f"unknown message type '{name}': no {pkg}/msg/{type_name}.msg under share/ of AMENT_PREFIX_PATH "
                "(build and source the package that defines it)"
            )
        types = get_types_from_msg(path.read_text(), name)
        # Nested types of the same package must be registered first: queue them and retry this one.
        missing = sorted({n for _, ftype in types[name][1] for n in _named_types(ftype)} - set(store.fielddefs))
        if missing:
            pending.append(name)
            pending.extend(missing)
            continue
        store.register(types)
    return store


def check_recorded_definitions(connections: Sequence, bag: Path) -> None:
    """BagError unless every topic's type is known and, for the types defined by packages on AMENT_PREFIX_PATH
    (ours), was recorded with the definition installed now.

    A bag stores each type's RIHS01 hash (the type description hash Jazzy's middleware matches publishers and
    subscribers by). Bytes recorded under an older definition (a field added since, say) would reach
    subscribers as garbage, so such a bag is refused with both hashes. Jazzy's standard types are not compared:
    they do not change within the distribution.
    """
    store = make_typestore([c.msgtype for c in connections])
    standard = get_typestore(Stores.ROS2_JAZZY).fielddefs
    for c in connections:
        recorded = str(c.digest or "")
        if c.msgtype in standard or not recorded.startswith("RIHS01_"):
            continue  # rosbag2 bags before Iron carry no type hash: nothing to compare
        installed = store.hash_rihs01(c.msgtype)
        if recorded != installed:
            raise BagError(
                f"bag '{bag}': topic {c.topic} was recorded with another definition of {c.msgtype} than the one "
                f"installed (type hash {recorded}, installed {installed}): the message changed since the recording, "
                "so its bytes cannot be replayed as the installed type (replay it with the version of glassloc_msgs "
                "that recorded it)"
            )


class BagWriter:
    """Write serialized messages of several topics into a new rosbag2 directory (mcap, metadata v9)."""

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        if self.path.exists():
            raise BagError(f"output bag '{self.path}' already exists; choose a new path")
        self._writer = Writer(self.path, version=9, storage_plugin=StoragePlugin.MCAP)
        self._writer.open()
        self._connections: dict[str, object] = {}

    def add_topic(self, topic: str, msgtype: str, qos: Sequence[QosSpec] = ()) -> None:
        if topic in self._connections:
            return
        store = make_typestore([msgtype])
        try:
            self._connections[topic] = self._writer.add_connection(
                topic, msgtype, typestore=store, offered_qos_profiles=[q.to_rosbags() for q in qos]
            )
        except WriterError as err:
            raise BagError(f"cannot add topic {topic} ({msgtype}): {err}") from err

    def write(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        self._writer.write(self._connections[topic], int(timestamp_ns), data)

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True)
class TopicSummary:
    topic: str
    msgtype: str
    count: int
    qos: tuple[QosSpec, ...]


class BagReader:
    """Read a rosbag2 directory; every failure (missing, truncated, unknown type) is a BagError."""

    def __init__(self, path: str | os.PathLike, *, require_known_types: bool = True) -> None:
        self.path = Path(path)
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except (ReaderError, OSError, ValueError, KeyError) as err:
            raise BagError(f"cannot open bag '{self.path}': {err}") from err
        if require_known_types:
            check_recorded_definitions(self._reader.connections, self.path)

    def topics(self) -> list[TopicSummary]:
        out = []
        for c in self._reader.connections:
            qos = tuple(QosSpec.from_rosbags(q) for q in getattr(c.ext, "offered_qos_profiles", []) or [])
            out.append(TopicSummary(c.topic, c.msgtype, c.msgcount, qos))
        return out

    def messages(self, topics: Sequence[str] | None = None) -> Iterator[BagMessage]:
        conns = [c for c in self._reader.connections if topics is None or c.topic in topics]
        try:
            for conn, timestamp, data in self._reader.messages(connections=conns):
                yield BagMessage(conn.topic, conn.msgtype, int(timestamp), bytes(data))
        except (ReaderError, OSError, ValueError, EOFError, KeyError) as err:
            raise BagError(f"bag '{self.path}' is corrupt or truncated: {err}") from err
        except Exception as err:  # the mcap reader raises its own exception types on damaged records
            if type(err).__module__.startswith(("rosbags", "mcap", "zstandard", "lz4")):
                raise BagError(f"bag '{self.path}' is corrupt or truncated: {err}") from err
            raise

    def close(self) -> None:
        self._reader.close()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def playback_schedule(timestamps_ns: Sequence[int], rate: float) -> list[float]:
    """Seconds after playback start at which each message is due, keeping the recorded spacing / ``rate``."""
    if not rate > 0:
        raise ValueError(f"rate must be positive, got {rate}")
    if not timestamps_ns:
        return []
    t0 = min(timestamps_ns)
    return [(t - t0) / 1e9 / rate for t in timestamps_ns]
