"""A loopback TCP proxy that forwards to one server and can cut connections after a number of bytes.

It stands between a client (``lytro_driver``) and a server (``lytro_emulator``), so a dropped camera link is
injected without touching either. Each accepted connection gets one upstream connection and two pump threads.
While ``cut_after_bytes`` is set and ``cuts_left`` > 0, a connection that has forwarded that many bytes from the
server to the client is closed (both ends, no more bytes), and ``cuts_left`` drops by one; ``cuts_left`` None
cuts every connection.
"""

from __future__ import annotations

import contextlib
import socket
import threading
from dataclasses import dataclass


@dataclass
class ProxyStats:
    connections: int = 0
    cuts: int = 0
    bytes_down: int = 0  # server -> client, forwarded


class CuttingProxy:
    """``CuttingProxy(target_port).start()`` listens on 127.0.0.1:``port`` (a free one) and forwards."""

    def __init__(self, target_port: int, *, target_host: str = "127.0.0.1") -> None:
        self.target = (target_host, int(target_port))
        self.cut_after_bytes: int | None = None
        self.cuts_left: int | None = 0
        self.stats = ProxyStats()
        self._lock = threading.Lock()
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.port = self._listener.getsockname()[1]
        self._closed = threading.Event()
        self._sockets: set[socket.socket] = set()
        self._threads: list[threading.Thread] = []

    def start(self) -> CuttingProxy:
        t = threading.Thread(target=self._accept, name="cutting-proxy-accept", daemon=True)
        t.start()
        self._threads.append(t)
        return self

    def arm(self, cut_after_bytes: int, cuts: int | None) -> None:
        """Cut the next ``cuts`` connections (None: all) once they forwarded ``cut_after_bytes`` downstream."""
        with self._lock:
            self.cut_after_bytes, self.cuts_left = int(cut_after_bytes), cuts

    def disarm(self) -> None:
        with self._lock:
            self.cut_after_bytes, self.cuts_left = None, 0

    def close(self) -> None:
        self._closed.set()
        self._listener.close()
        with self._lock:
            socks = list(self._sockets)
        for s in socks:
            _close(s)
        for t in self._threads:
            t.join(timeout=2.0)

    def _accept(self) -> None:
        while not self._closed.is_set():
            try:
                client, _ = self._listener.accept()
            except OSError:
                return
            try:
                upstream = socket.create_connection(self.target, timeout=5.0)
            except OSError:
                _close(client)
                continue
            upstream.settimeout(None)
            with self._lock:
                self.stats.connections += 1
                self._sockets.update((client, upstream))
            link = {"down": 0, "cut": False}
            for src, dst, down in ((client, upstream, False), (upstream, client, True)):
                t = threading.Thread(target=self._pump, args=(src, dst, down, link), daemon=True)
                t.start()
                self._threads.append(t)

    def _pump(self, src: socket.socket, dst: socket.socket, down: bool, link: dict) -> None:
        try:
            while True:
                data = src.recv(65536)
                if not data:
                    break
                if down:
                    with self._lock:
                        limit = self.cut_after_bytes
                        armed = limit is not None and (self.cuts_left is None or self.cuts_left > 0)
                        if armed and link["down"] + len(data) >= limit:
                            data = data[: max(0, limit - link["down"])]
                            link["cut"] = True
                            self.stats.cuts += 1
                            if self.cuts_left is not None:
                                self.cuts_left -= 1
                        link["down"] += len(data)
                        self.stats.bytes_down += len(data)
                if data:
                    dst.sendall(data)
                if link["cut"]:
                    break
        except OSError:
            pass
        finally:
            for s in (src, dst):
                _close(s)
            with self._lock:
                self._sockets.difference_update((src, dst))


def _close(s: socket.socket) -> None:
    with contextlib.suppress(OSError):
        s.shutdown(socket.SHUT_RDWR)
    s.close()
