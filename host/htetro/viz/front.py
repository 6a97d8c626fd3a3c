"""A guarded front door for a WebSocket (or HTTP) server that cannot check its own requests.

The Foxglove SDK's server takes any WebSocket handshake: it has no hook for the Host, Origin and
token checks of :mod:`htetro._access`. So the bridge runs it on a loopback port of its own and
listens in front of it: :class:`Front` reads each connection's request head (at most
MAX_HEAD_BYTES, within HEADER_TIMEOUT_S), checks it, answers a refusal itself (403/401, one line)
and closes, or passes the connection through to the server byte for byte. At most MAX_CLIENTS
connections at once; the next ones get a 503.
"""

from __future__ import annotations

import contextlib
import http.client
import io
import logging
import socket
import threading
from typing import Any

from .._access import Access, Refusal

MAX_HEAD_BYTES = 16384
HEADER_TIMEOUT_S = 10.0
MAX_CLIENTS = 32
_CHUNK = 65536

_log = logging.getLogger("htetro.viz")


def _reply(conn: socket.socket, status: int, reason: str, text: str) -> None:
    body = (text + "\n").encode()
    head = (f"HTTP/1.1 {status} {reason}\r\nContent-Type: text/plain; charset=utf-8\r\n"
            f"Content-Length: {len(body)}\r\nConnection: close\r\n\r\n").encode()
    with contextlib.suppress(OSError):
        conn.sendall(head + body)


_REASONS = {401: "Unauthorized", 403: "Forbidden", 400: "Bad Request", 431: "Request Header Fields Too Large",
            408: "Request Timeout", 502: "Bad Gateway", 503: "Service Unavailable"}


class Front:
    """Listens on ``host:port`` (0: a free one, see :attr:`port`) for ``backend`` (host, port)."""

    def __init__(self, host: str, port: int, backend: tuple[str, int], access: Access) -> None:
        self.access = access
        self.backend = backend
        try:
            self._sock = socket.create_server((host, port), family=_family(host), reuse_port=False)
        except OSError as exc:
            raise OSError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from exc
        self._sock.settimeout(0.2)
        self.port = int(self._sock.getsockname()[1])
        access.port = self.port
        self._slots = threading.BoundedSemaphore(MAX_CLIENTS)
        self._open: set[socket.socket] = set()
        self._lock = threading.Lock()
        self._closed = threading.Event()
        self.refused = 0  # connections refused by the checks (for the log and the tests)
        self.error: BaseException | None = None  # why the front stopped taking connections, if it did
        self._thread = threading.Thread(target=self._accept_guarded, name="htetro-front", daemon=True)
        self._thread.start()

    def _accept_guarded(self) -> None:
        try:
            self._accept()
        except BaseException as exc:  # the server is unreachable from now on: say so, loudly
            self.error = exc
            _log.critical("the front of the server stopped taking connections: %r", exc, exc_info=exc)

    def _accept(self) -> None:
        while not self._closed.is_set():
            try:
                conn, _ = self._sock.accept()
            except TimeoutError:
                continue
            except OSError:
                if self._closed.is_set():
                    return
                raise
            if not self._slots.acquire(blocking=False):
                _reply(conn, 503, _REASONS[503], "too many connections")
                conn.close()
                continue
            threading.Thread(target=self._serve, args=(conn,), name="htetro-front-conn", daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        upstream: socket.socket | None = None
        try:
            self._track(conn)
            head = self._read_head(conn)
            if head is None:
                return
            refusal = self._check(head)
            if refusal is not None:
                self.refused += 1
                _reply(conn, refusal.status, _REASONS.get(refusal.status, "Refused"), refusal.reason)
                return
            try:
                upstream = socket.create_connection(self.backend, timeout=HEADER_TIMEOUT_S)
            except OSError as exc:
                _reply(conn, 502, _REASONS[502], f"the server behind is not answering: {exc}")
                return
            self._track(upstream)
            upstream.settimeout(None)
            conn.settimeout(None)
            upstream.sendall(head)
            back = threading.Thread(target=_pipe, args=(upstream, conn), name="htetro-front-pipe",
                                    daemon=True)
            back.start()
            _pipe(conn, upstream)
            back.join()
        except OSError:
            return  # the client or the server went away
        finally:
            for s in (conn, upstream):
                if s is not None:
                    self._untrack(s)
                    s.close()
            self._slots.release()

    def _read_head(self, conn: socket.socket) -> bytes | None:
        conn.settimeout(HEADER_TIMEOUT_S)
        data = b""
        while b"\r\n\r\n" not in data:
            if len(data) > MAX_HEAD_BYTES:
                _reply(conn, 431, _REASONS[431], f"the request head is over {MAX_HEAD_BYTES} bytes")
                return None
            try:
                chunk = conn.recv(4096)
            except TimeoutError:
                _reply(conn, 408, _REASONS[408], f"no request within {HEADER_TIMEOUT_S:g} s")
                return None
            if not chunk:
                return None
            data += chunk
        return data

    def _check(self, head: bytes) -> Refusal | None:
        line, _, rest = head.partition(b"\r\n")
        parts = line.decode("latin-1").split(" ")
        if len(parts) != 3:
            return Refusal(400, "not an HTTP request")
        try:
            headers = http.client.parse_headers(io.BytesIO(rest))
        except (http.client.HTTPException, ValueError):
            return Refusal(400, "malformed request headers")
        return self.access.check(parts[1], headers)

    def _track(self, s: socket.socket) -> None:
        with self._lock:
            self._open.add(s)

    def _untrack(self, s: socket.socket) -> None:
        with self._lock:
            self._open.discard(s)

    def close(self) -> None:
        self._closed.set()
        self._sock.close()
        with self._lock:
            sockets = list(self._open)
        for s in sockets:
            with contextlib.suppress(OSError):
                s.shutdown(socket.SHUT_RDWR)
        self._thread.join(timeout=2.0)


def _pipe(src: socket.socket, dst: socket.socket) -> None:
    """Copy ``src`` to ``dst`` until ``src`` ends; then end ``dst``'s sending side."""
    try:
        while True:
            data = src.recv(_CHUNK)
            if not data:
                break
            dst.sendall(data)
    except OSError:
        pass
    finally:
        with contextlib.suppress(OSError):
            dst.shutdown(socket.SHUT_WR)
        with contextlib.suppress(OSError):
            src.shutdown(socket.SHUT_RD)


def _family(host: str) -> Any:
    return socket.AF_INET6 if ":" in host else socket.AF_INET
