"""The first-generation Lytro Wi-Fi protocol (reverse engineered; see docs/lytro.md): messages and a strict parser.

Every message is a 28-byte little-endian header, optionally followed by a payload::

    offset  size  field
    0       4     magic 0xFAAA55AF
    4       4     length: payload bytes that follow, or (flag NO_PAYLOAD) the buffer size expected back
    8       4     flags: bit 0 NO_PAYLOAD, bit 1 RESPONSE
    12      2     command class (0xC0 control, 0xC2 load, 0xC4 read, 0xC6 query)
    14      1     command
    15      13    parameters (command specific; read: u32 offset at 15)

The parser is strict: an unknown magic, flag, class or command, a length above the caller's limit or a
truncated message raises :class:`ProtocolError` before anything of the announced size is allocated.
"""

from __future__ import annotations

import enum
import struct
from collections.abc import Callable
from dataclasses import dataclass, field

from glassloc_ros.lytro.errors import ProtocolError

MAGIC = 0xFAAA55AF
HEADER_SIZE = 28
_HEADER = struct.Struct("<IIIHB13s")
assert _HEADER.size == HEADER_SIZE

FLAG_NO_PAYLOAD = 0x1
FLAG_RESPONSE = 0x2
_KNOWN_FLAGS = FLAG_NO_PAYLOAD | FLAG_RESPONSE

#: Largest payload a command (client -> camera) may carry: a path or picture id (the camera rejects more).
MAX_COMMAND_PAYLOAD = 4096
#: Largest chunk one read may ask for or return (bounded so a hostile peer cannot make us allocate more).
MAX_CHUNK = 4 * 1024 * 1024


class CommandClass(enum.IntEnum):
    CONTROL = 0xC0
    LOAD = 0xC2
    READ = 0xC4
    QUERY = 0xC6


class Control(enum.IntEnum):
    TAKE_PHOTO = 0x00
    SET_TIME = 0x04
    EXECUTE = 0xFF


class Load(enum.IntEnum):
    CAMERA_INFO = 0x00
    FILE = 0x01
    PICTURE_LIST = 0x02
    PICTURE = 0x05
    CALIBRATION = 0x06


class Read(enum.IntEnum):
    CHUNK = 0x01


class Query(enum.IntEnum):
    CONTENT_LENGTH = 0x00
    CAMERA_TIME = 0x03
    BATTERY = 0x06


_COMMANDS: dict[int, type[enum.IntEnum]] = {
    CommandClass.CONTROL: Control,
    CommandClass.LOAD: Load,
    CommandClass.READ: Read,
    CommandClass.QUERY: Query,
}

#: Picture sub-types appended (as one byte, the index) to a picture id in a LOAD PICTURE payload.
PICTURE_SUBTYPES = ("jpg", "raw", "txt", "128", "stk")

#: Size of the answer to QUERY commands.
QUERY_SIZES = {Query.CONTENT_LENGTH: 4, Query.CAMERA_TIME: 14, Query.BATTERY: 4}


@dataclass(frozen=True)
class Message:
    """One protocol message (command or response)."""

    cls: int
    command: int
    flags: int = 0
    length: int = 0
    params: bytes = b"\0" * 13
    payload: bytes = b""

    @property
    def is_response(self) -> bool:
        return bool(self.flags & FLAG_RESPONSE)

    @property
    def has_payload(self) -> bool:
        return not self.flags & FLAG_NO_PAYLOAD

    def encode(self) -> bytes:
        """Header + payload bytes; validates field ranges."""
        if len(self.params) != 13:
            raise ProtocolError(f"params must be 13 bytes, got {len(self.params)}")
        if self.has_payload and self.length != len(self.payload):
            raise ProtocolError(f"length {self.length} != payload size {len(self.payload)}")
        if not self.has_payload and self.payload:
            raise ProtocolError("a NO_PAYLOAD message cannot carry a payload")
        if not 0 <= self.length <= 0xFFFFFFFF:
            raise ProtocolError(f"length out of range: {self.length}")
        return _HEADER.pack(MAGIC, self.length, self.flags, self.cls, self.command, self.params) + self.payload

    def offset(self) -> int:
        """The u32 offset parameter of a READ CHUNK message."""
        return struct.unpack_from("<I", self.params, 0)[0]


def _params(offset: int = 0) -> bytes:
    return struct.pack("<I9x", offset)


def command(cls: int, cmd: int, *, payload: bytes | None = None, expect: int = 0, offset: int = 0) -> Message:
    """Build a command: with ``payload`` bytes, or with NO_PAYLOAD asking for ``expect`` bytes back."""
    if payload is not None:
        if len(payload) > MAX_COMMAND_PAYLOAD:
            raise ProtocolError(f"command payload of {len(payload)} bytes exceeds {MAX_COMMAND_PAYLOAD}")
        return Message(cls, cmd, 0, len(payload), _params(offset), payload)
    return Message(cls, cmd, FLAG_NO_PAYLOAD, expect, _params(offset))


def response(request: Message, payload: bytes = b"") -> Message:
    """The response to ``request`` carrying ``payload`` (echoes class, command and parameters)."""
    return Message(request.cls, request.command, FLAG_RESPONSE, len(payload), request.params, payload)


def parse_header(data: bytes, *, max_payload: int, expect_response: bool | None = None) -> Message:
    """Parse and validate a 28-byte header; returns a Message with an empty payload.

    Raises
    ------
    ProtocolError
        Wrong size or magic, unknown flags / class / command, a payload longer than ``max_payload``, or a
        command where a response was expected (and vice versa).
    """
    if len(data) != HEADER_SIZE:
        raise ProtocolError(f"header must be {HEADER_SIZE} bytes, got {len(data)}")
    magic, length, flags, cls, cmd, params = _HEADER.unpack(data)
    if magic != MAGIC:
        raise ProtocolError(f"bad magic 0x{magic:08X} (expected 0x{MAGIC:08X})")
    if flags & ~_KNOWN_FLAGS:
        raise ProtocolError(f"unknown flag bits 0x{flags:08X}")
    if cls not in _COMMANDS:
        raise ProtocolError(f"unknown command class 0x{cls:04X}")
    if cmd not in _COMMANDS[cls]._value2member_map_:
        raise ProtocolError(f"unknown command 0x{cmd:02X} in class {CommandClass(cls).name}")
    msg = Message(cls, cmd, flags, length, params)
    if expect_response is not None and msg.is_response != expect_response:
        raise ProtocolError("expected a response" if expect_response else "expected a command, got a response")
    if msg.has_payload and length > max_payload:
        raise ProtocolError(f"payload of {length} bytes exceeds the limit of {max_payload}")
    if msg.is_response and not msg.has_payload:
        raise ProtocolError("a response must not set NO_PAYLOAD")
    if not msg.has_payload and cls == CommandClass.READ and length > MAX_CHUNK:
        raise ProtocolError(f"read of {length} bytes exceeds the chunk limit {MAX_CHUNK}")
    return msg


def read_message(
    recv_exact: Callable[[int], bytes], *, max_payload: int, expect_response: bool | None = None
) -> Message:
    """Read one message with ``recv_exact(n)`` (returns exactly n bytes or raises); strict, bounded."""
    header = parse_header(recv_exact(HEADER_SIZE), max_payload=max_payload, expect_response=expect_response)
    if header.has_payload and header.length:
        payload = recv_exact(header.length)
        return Message(header.cls, header.command, header.flags, header.length, header.params, payload)
    return header


def parse_messages(data: bytes, *, max_payload: int = MAX_CHUNK) -> list[Message]:
    """Parse a byte string holding whole messages (for tests and fuzzing); trailing garbage is an error."""
    pos = 0
    out: list[Message] = []

    def recv_exact(n: int) -> bytes:
        nonlocal pos
        if pos + n > len(data):
            raise ProtocolError(f"truncated message: need {n} bytes at offset {pos}, have {len(data) - pos}")
        chunk = data[pos : pos + n]
        pos += n
        return chunk

    while pos < len(data):
        out.append(read_message(recv_exact, max_payload=max_payload))
    return out


# ----------------------------------------------------------------------------------------------- payload types
_INFO_FIELDS = (("manufacturer", 0, 256), ("serial", 256, 128), ("firmware", 384, 128), ("software", 512, 128))
CAMERA_INFO_SIZE = 644


def _cstr(raw: bytes, what: str) -> str:
    text = raw.split(b"\0", 1)[0]
    try:
        return text.decode("ascii")
    except UnicodeDecodeError as err:
        raise ProtocolError(f"{what} is not ASCII") from err


@dataclass(frozen=True)
class CameraInfo:
    """The fixed-layout camera info buffer (NUL-terminated ASCII strings)."""

    manufacturer: str
    serial: str
    firmware: str
    software: str

    def encode(self) -> bytes:
        buf = bytearray(CAMERA_INFO_SIZE)
        for name, off, size in _INFO_FIELDS:
            raw = getattr(self, name).encode("ascii")
            if len(raw) >= size:
                raise ProtocolError(f"{name} longer than {size - 1} bytes")
            buf[off : off + len(raw)] = raw
        return bytes(buf)

    @classmethod
    def decode(cls, data: bytes) -> CameraInfo:
        if len(data) != CAMERA_INFO_SIZE:
            raise ProtocolError(f"camera info must be {CAMERA_INFO_SIZE} bytes, got {len(data)}")
        return cls(**{name: _cstr(data[off : off + size], name) for name, off, size in _INFO_FIELDS})


_RECORD = struct.Struct("<8s8sII16xIf48s28sI")
_LIST_HEADER = struct.Struct("<3I")
#: Upper bound on pictures in a list (the camera holds a few hundred); bounds the parser's work.
MAX_PICTURES = 10000


@dataclass(frozen=True)
class PictureRecord:
    """One entry of the picture list (128 bytes on the wire)."""

    picture_id: str
    folder: int = 100
    file: int = 1
    folder_postfix: str = "PHOTO"
    file_prefix: str = "IMG_"
    starred: int = 0
    focus: float = 0.0
    datetime_iso: str = "2019-01-01T00:00:00.000Z"
    rotation: int = 1

    def encode(self) -> bytes:
        fields = [self.folder_postfix, self.file_prefix, self.picture_id, self.datetime_iso]
        limits = [8, 8, 48, 28]
        for value, limit in zip(fields, limits, strict=True):
            if len(value.encode("ascii")) > limit:
                raise ProtocolError(f"picture record field {value!r} longer than {limit} bytes")
        return _RECORD.pack(
            self.folder_postfix.encode(),
            self.file_prefix.encode(),
            self.folder,
            self.file,
            self.starred,
            self.focus,
            self.picture_id.encode(),
            self.datetime_iso.encode(),
            self.rotation,
        )

    @classmethod
    def decode(cls, data: bytes) -> PictureRecord:
        postfix, prefix, folder, file, starred, focus, pid, dt, rot = _RECORD.unpack(data)
        return cls(
            picture_id=_cstr(pid, "picture id"),
            folder=folder,
            file=file,
            folder_postfix=_cstr(postfix, "folder postfix"),
            file_prefix=_cstr(prefix, "file prefix"),
            starred=starred,
            focus=focus,
            datetime_iso=_cstr(dt, "datetime"),
            rotation=rot,
        )


@dataclass(frozen=True)
class PictureList:
    """The picture list buffer: header (version 1, record size, index count), index pairs, records."""

    records: list[PictureRecord] = field(default_factory=list)

    def encode(self) -> bytes:
        index = b"".join(struct.pack("<II", i, i * _RECORD.size) for i in range(len(self.records)))
        head = _LIST_HEADER.pack(1, _RECORD.size, len(self.records))
        return head + index + b"".join(r.encode() for r in self.records)

    @classmethod
    def decode(cls, data: bytes) -> PictureList:
        if len(data) < _LIST_HEADER.size:
            raise ProtocolError("picture list shorter than its header")
        version, size, count = _LIST_HEADER.unpack_from(data)
        if version != 1 or size != _RECORD.size:
            raise ProtocolError(f"unsupported picture list (version {version}, record size {size})")
        if count > MAX_PICTURES:
            raise ProtocolError(f"picture list claims {count} entries (limit {MAX_PICTURES})")
        start = _LIST_HEADER.size + 8 * count
        body = len(data) - start
        if body < 0 or body % _RECORD.size or body // _RECORD.size != count:
            raise ProtocolError(f"picture list of {len(data)} bytes does not hold {count} records")
        return cls([PictureRecord.decode(data[o : o + _RECORD.size]) for o in range(start, len(data), _RECORD.size)])


def picture_load_payload(picture_id: str, subtype: str = "raw") -> bytes:
    """LOAD PICTURE payload: ASCII id, the sub-type index byte, NUL."""
    if subtype not in PICTURE_SUBTYPES:
        raise ProtocolError(f"unknown picture subtype {subtype!r}; expected one of {PICTURE_SUBTYPES}")
    raw = picture_id.encode("ascii")
    if not raw or b"\0" in raw or len(raw) > 48:
        raise ProtocolError(f"bad picture id {picture_id!r}")
    return raw + bytes([PICTURE_SUBTYPES.index(subtype)]) + b"\0"


def parse_picture_load_payload(payload: bytes) -> tuple[str, str]:
    """Inverse of :func:`picture_load_payload`."""
    if len(payload) < 3 or payload[-1] != 0:
        raise ProtocolError("picture load payload must be id + subtype byte + NUL")
    sub = payload[-2]
    if sub >= len(PICTURE_SUBTYPES):
        raise ProtocolError(f"unknown picture subtype index {sub}")
    return _cstr(payload[:-2], "picture id"), PICTURE_SUBTYPES[sub]
