"""rosbag2 files (mcap storage, metadata version 9 as Jazzy writes) through the ``rosbags`` library; no ROS.

Messages stay serialized (CDR bytes) end to end: the recorder writes what the middleware delivered and the player
publishes those bytes unchanged, so a replayed message is byte-identical to the recorded one.

Damage is detected with the MCAP format's own chunk checksum (the CRC-32 of a chunk's uncompressed records).
rosbags' reader verifies it whenever it is set ("Chunk checksum mismatch"), but rosbags' writer leaves it 0 ("not
computed"); :class:`BagWriter` therefore fills in every chunk's CRC when it closes the file
(:func:`seal_mcap_chunks`, hand-written: about 40 lines over the MCAP record layout, because neither rosbags nor
an installed library writes it). A bag whose chunks have no CRC (rosbags' writer, other tools with checksums
turned off) is read, and :attr:`BagReader.unverified_chunks` says how many chunks could not be checked.
"""

from __future__ import annotations

import os
import zlib
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime
from rosbags.rosbag2 import Reader, ReaderError, StoragePlugin, Writer, WriterError
from rosbags.typesys import Stores, get_types_from_msg, get_typestore
from rosbags.typesys.store import Typestore


class BagError(RuntimeError):
    """A bag cannot be written or read: unknown message type, truncated or corrupt file, existing output."""


MCAP_MAGIC = b"\x89MCAP0\r\n"
_OP_FOOTER, _OP_CHUNK = 0x02, 0x06


@dataclass(frozen=True)
class McapChunk:
    """One chunk record of an MCAP file: where its CRC field and its records are (byte offsets), the stored CRC
    (0 = none) and the compression (``""`` = none)."""

    index: int
    start_ns: int
    end_ns: int
    crc_offset: int
    crc: int
    compression: str
    records_offset: int
    records_length: int


def mcap_chunks(path: str | os.PathLike) -> list[McapChunk]:
    """The chunk records of an MCAP file, read from its top-level record headers (the data is not read).

    Raises BagError for a file that is not MCAP or whose records run past its end."""
    path = Path(path)
    out: list[McapChunk] = []
    with path.open("rb") as f:
        if f.read(len(MCAP_MAGIC)) != MCAP_MAGIC:
            raise BagError(f"'{path}' is not an MCAP file (no MCAP magic)")
        size = path.stat().st_size
        while True:
            head = f.read(9)
            if len(head) < 9:
                return out
            op, length = head[0], int.from_bytes(head[1:], "little")
            body = f.tell()
            if body + length > size:
                raise BagError(f"'{path}' is corrupt or truncated: a record at byte {body - 9} runs past the end")
            if op == _OP_FOOTER:
                return out
            if op == _OP_CHUNK:
                fixed = f.read(32)  # start time, end time, uncompressed size (u64 each), CRC (u32), compression len
                t0, t1 = int.from_bytes(fixed[0:8], "little"), int.from_bytes(fixed[8:16], "little")
                crc = int.from_bytes(fixed[24:28], "little")
                n = int.from_bytes(fixed[28:32], "little")
                compression = f.read(n).decode("utf-8", "replace")
                rec_len = int.from_bytes(f.read(8), "little")
                out.append(McapChunk(len(out), t0, t1, body + 24, crc, compression, f.tell(), rec_len))
            f.seek(body + length)


def bad_mcap_chunks(path: str | os.PathLike) -> list[str]:
    """A line for every uncompressed chunk of an MCAP file whose stored CRC-32 (non-zero) does not match its
    records: the chunk's number, byte range and message time range."""
    chunks = mcap_chunks(path)
    bad = []
    with Path(path).open("rb") as f:
        for c in chunks:
            if c.crc == 0 or c.compression != "":
                continue
            f.seek(c.records_offset)
            crc = zlib.crc32(f.read(c.records_length))
            if crc != c.crc:
                bad.append(
                    f"{Path(path).name}: chunk {c.index + 1} of {len(chunks)} (bytes {c.records_offset}-"
                    f"{c.records_offset + c.records_length}, messages stamped {c.start_ns}-{c.end_ns} ns) fails its "
                    f"CRC-32 (stored {c.crc:08x}, computed {crc:08x})"
                )
    return bad


def seal_mcap_chunks(path: str | os.PathLike) -> int:
    """Write the CRC-32 of every uncompressed chunk whose CRC is 0 into the chunk record (a file this process has
    just written and closed). Returns the number of chunks sealed."""
    sealed = 0
    chunks = [c for c in mcap_chunks(path) if c.crc == 0 and c.compression == ""]
    with Path(path).open("r+b") as f:
        for c in chunks:
            f.seek(c.records_offset)
            crc = zlib.crc32(f.read(c.records_length))
            f.seek(c.crc_offset)
            f.write(crc.to_bytes(4, "little"))
            sealed += 1
    return sealed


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
        """Close the bag and seal its chunks' checksums (:func:`seal_mcap_chunks`)."""
        if self._writer is None:
            return
        self._writer.close()
        self._writer = None
        for mcap in sorted(self.path.glob("*.mcap")):
            seal_mcap_chunks(mcap)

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
    """Read a rosbag2 directory; every failure (missing, truncated, corrupt, unknown type) is a BagError.

    Chunks with a CRC are verified as they are read (a mismatch is a BagError naming the bag); ``unverified_chunks``
    counts the chunks of the bag's MCAP files that carry none (0 for bags written by :class:`BagWriter`).
    """

    def __init__(self, path: str | os.PathLike, *, require_known_types: bool = True) -> None:
        self.path = Path(path)
        try:
            self._reader = Reader(self.path)
            self._reader.open()
        except (ReaderError, OSError, ValueError, KeyError) as err:
            raise BagError(f"cannot open bag '{self.path}': {err}") from err
        if require_known_types:
            check_recorded_definitions(self._reader.connections, self.path)
        self.unverified_chunks = sum(
            1 for mcap in sorted(self.path.glob("*.mcap")) for c in mcap_chunks(mcap) if c.crc == 0
        )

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
            where = ""
            if "checksum" in str(err):
                bad = [line for mcap in sorted(self.path.glob("*.mcap")) for line in bad_mcap_chunks(mcap)]
                where = f" ({'; '.join(bad)})" if bad else ""
            raise BagError(f"bag '{self.path}' is corrupt or truncated: {err}{where}; the bag was not changed") from err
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
