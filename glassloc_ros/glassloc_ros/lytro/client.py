"""A blocking TCP client for the Lytro Wi-Fi protocol, with timeouts, reconnect, retry and progress.

A download is LOAD (what) -> QUERY CONTENT_LENGTH -> READ CHUNK at increasing offsets until that many bytes
arrived. If the link drops mid-download, the client reconnects, loads the same item again, checks that the
content length is unchanged and resumes at the offset it had reached (up to ``retries`` times).
"""

from __future__ import annotations

import dataclasses
import logging
import socket
import struct
import time
from collections.abc import Callable
from dataclasses import dataclass

from glassloc_ros.lytro import protocol as p
from glassloc_ros.lytro.errors import CameraConnectionError, CameraTimeoutError, LytroError, ProtocolError

_log = logging.getLogger(__name__)

#: Camera address of a first-generation Lytro in access-point mode (documented default; tests use loopback).
# The real camera's address in its Wi-Fi access-point mode (join its network first). Not the default: a driver
# started without a host talks to the loopback emulator, so nothing leaves the machine by accident.
CAMERA_ACCESS_POINT_HOST = "10.100.1.1"
DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 5678
#: Largest item the client accepts (a raw capture is about 16 MB; calibration archives are larger).
MAX_DOWNLOAD = 256 * 1024 * 1024

Progress = Callable[[int, int], None]
"""progress(bytes_done, bytes_total)"""


@dataclass(frozen=True)
class ClientConfig:
    host: str = DEFAULT_HOST
    port: int = DEFAULT_PORT
    connect_timeout_s: float = 5.0
    io_timeout_s: float = 10.0
    #: Reconnect-and-resume attempts per operation.
    retries: int = 3
    retry_backoff_s: float = 0.2
    chunk_size: int = 256 * 1024
    max_download: int = MAX_DOWNLOAD

    def __post_init__(self) -> None:
        if not 0 < self.port < 65536:
            raise ValueError(f"port must be in 1..65535, got {self.port}")
        if not (self.connect_timeout_s > 0 and self.io_timeout_s > 0):
            raise ValueError("timeouts must be positive")
        if self.retries < 0:
            raise ValueError("retries must be >= 0")
        if not 0 < self.chunk_size <= p.MAX_CHUNK:
            raise ValueError(f"chunk_size must be in 1..{p.MAX_CHUNK}")


class LytroClient:
    """One connection to a camera; methods reconnect transparently on a dropped link."""

    def __init__(self, config: ClientConfig | None = None, **overrides) -> None:
        base = config or ClientConfig()
        self.config = dataclasses.replace(base, **overrides) if overrides else base
        self._sock: socket.socket | None = None
        self.reconnects = 0

    # -------------------------------------------------------------------------------------------- connection
    def connect(self) -> None:
        self.close()
        c = self.config
        try:
            sock = socket.create_connection((c.host, c.port), timeout=c.connect_timeout_s)
        except TimeoutError as err:
            raise CameraTimeoutError(
                f"connecting to {c.host}:{c.port} timed out after {c.connect_timeout_s} s"
            ) from err
        except OSError as err:
            raise CameraConnectionError(f"cannot connect to {c.host}:{c.port}: {err}") from err
        sock.settimeout(c.io_timeout_s)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._sock = sock

    def close(self) -> None:
        if self._sock is not None:
            try:
                self._sock.close()
            finally:
                self._sock = None

    def __enter__(self) -> LytroClient:
        self.connect()
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _recv_exact(self, n: int) -> bytes:
        assert self._sock is not None
        buf = bytearray(n)
        view = memoryview(buf)
        got = 0
        while got < n:
            try:
                k = self._sock.recv_into(view[got:], n - got)
            except TimeoutError as err:
                raise CameraTimeoutError(f"no data from camera for {self.config.io_timeout_s} s") from err
            except OSError as err:
                raise CameraConnectionError(f"connection lost: {err}") from err
            if k == 0:
                raise CameraConnectionError(f"camera closed the connection ({got}/{n} bytes of a message)")
            got += k
        return bytes(buf)

    def _transact(self, msg: p.Message, *, max_payload: int) -> p.Message:
        """Send one command and read its response (one attempt, no retry)."""
        if self._sock is None:
            self.connect()
        assert self._sock is not None
        try:
            self._sock.sendall(msg.encode())
        except TimeoutError as err:
            raise CameraTimeoutError("sending to the camera timed out") from err
        except OSError as err:
            raise CameraConnectionError(f"connection lost while sending: {err}") from err
        resp = p.read_message(self._recv_exact, max_payload=max_payload, expect_response=True)
        if (resp.cls, resp.command) != (msg.cls, msg.command):
            raise ProtocolError(
                f"response to 0x{resp.cls:02X}/0x{resp.command:02X} does not answer 0x{msg.cls:02X}/0x{msg.command:02X}"
            )
        return resp

    def _with_retry(self, what: str, op: Callable[[], object]):
        last: Exception | None = None
        for attempt in range(self.config.retries + 1):
            try:
                return op()
            except (CameraConnectionError, CameraTimeoutError) as err:
                last = err
                _log.warning("%s failed (attempt %d/%d): %s", what, attempt + 1, self.config.retries + 1, err)
                self.close()
                if attempt < self.config.retries:
                    time.sleep(self.config.retry_backoff_s * (attempt + 1))
                    self.reconnects += 1
        assert last is not None
        raise type(last)(f"{what} failed after {self.config.retries + 1} attempts: {last}") from last

    # ------------------------------------------------------------------------------------------- primitives
    def _query(self, q: p.Query) -> bytes:
        size = p.QUERY_SIZES[q]
        resp = self._transact(p.command(p.CommandClass.QUERY, q, expect=size), max_payload=size)
        if len(resp.payload) != size:
            raise ProtocolError(f"query {q.name} answered {len(resp.payload)} bytes, expected {size}")
        return resp.payload

    def _load(self, what: p.Load, payload: bytes | None) -> int:
        msg = p.command(p.CommandClass.LOAD, what, payload=payload) if payload else p.command(p.CommandClass.LOAD, what)
        self._transact(msg, max_payload=0)
        (length,) = struct.unpack("<I", self._query(p.Query.CONTENT_LENGTH))
        return length

    def _read_chunk(self, offset: int, size: int) -> bytes:
        msg = p.command(p.CommandClass.READ, p.Read.CHUNK, expect=size, offset=offset)
        resp = self._transact(msg, max_payload=size)
        if resp.offset() != offset:
            raise ProtocolError(f"chunk answers offset {resp.offset()}, asked for {offset}")
        if not resp.payload:
            raise ProtocolError(f"camera returned an empty chunk at offset {offset}")
        return resp.payload

    def download(self, what: p.Load, payload: bytes | None = None, *, progress: Progress | None = None) -> bytes:
        """Download one item (LOAD -> CONTENT_LENGTH -> READ...), resuming after a dropped link.

        Raises
        ------
        CameraConnectionError, CameraTimeoutError
            The link failed more than ``retries`` times.
        ProtocolError
            The camera answered nonsense, the item is empty or larger than ``max_download``, or its length
            changed between attempts.
        """
        data = bytearray()
        total: int | None = None
        attempts = 0
        while True:
            try:
                length = self._load(what, payload)
                if length == 0:
                    raise ProtocolError(f"camera has nothing to send for {what.name} {payload!r}")
                if length > self.config.max_download:
                    raise ProtocolError(
                        f"{what.name} of {length} bytes exceeds max_download {self.config.max_download}"
                    )
                if total is not None and length != total:
                    raise ProtocolError(f"content length changed from {total} to {length} on resume")
                total = length
                while len(data) < total:
                    chunk = self._read_chunk(len(data), min(self.config.chunk_size, total - len(data)))
                    data += chunk
                    if progress is not None:
                        progress(len(data), total)
                return bytes(data)
            except (CameraConnectionError, CameraTimeoutError) as err:
                attempts += 1
                self.close()
                if attempts > self.config.retries:
                    raise type(err)(
                        f"download of {what.name} failed after {attempts} attempts at {len(data)}/{total} bytes: {err}"
                    ) from err
                _log.warning("download interrupted at %d/%s bytes (%s); resuming", len(data), total, err)
                time.sleep(self.config.retry_backoff_s * attempts)
                self.reconnects += 1

    # ------------------------------------------------------------------------------------------------ verbs
    def camera_info(self) -> p.CameraInfo:
        return p.CameraInfo.decode(self.download(p.Load.CAMERA_INFO))

    def battery_percent(self) -> float:
        return self._with_retry("battery query", lambda: struct.unpack("<f", self._query(p.Query.BATTERY))[0])

    def take_photo(self) -> None:
        """Trigger the shutter; returns once the camera acknowledged (the picture is then in the list)."""
        msg = p.command(p.CommandClass.CONTROL, p.Control.TAKE_PHOTO)
        # Not retried: a retried trigger could take two pictures. The caller decides.
        try:
            self._transact(msg, max_payload=0)
        except (CameraConnectionError, CameraTimeoutError):
            self.close()
            raise

    def picture_list(self) -> list[p.PictureRecord]:
        return p.PictureList.decode(self.download(p.Load.PICTURE_LIST)).records

    def download_picture(self, picture_id: str, *, subtype: str = "raw", progress: Progress | None = None) -> bytes:
        return self.download(p.Load.PICTURE, p.picture_load_payload(picture_id, subtype), progress=progress)

    def download_calibration(self, *, progress: Progress | None = None) -> bytes:
        return self.download(p.Load.CALIBRATION, progress=progress)


__all__ = ["CAMERA_ACCESS_POINT_HOST", "DEFAULT_HOST", "DEFAULT_PORT", "ClientConfig", "LytroClient", "LytroError"]
