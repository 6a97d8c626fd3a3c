"""The client side of ``htetro daemon``: ``daemon://HOST:PORT[?token=T&client=NAME]`` as a port.

After a one-line JSON greeting (docs/design.md, "The daemon") the connection carries the robot's own
frames, so a :class:`~htetro._link.Link` (and so ``Robot``) runs over it unchanged. The token is the
URL's ``token=`` or else ``$HTETRO_TOKEN``.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import socket
import sys
import tempfile
from pathlib import Path
from urllib.parse import parse_qs, urlsplit

from .errors import PortError

DAEMON_SCHEME = "daemon://"
GREETING_VERSION = 1
MAX_GREETING_BYTES = 4096
READ_TIMEOUT_S = 0.05


def _registry_file(port: str) -> Path:
    """Where a daemon serving ``port`` says so: one small file per port, in the user's runtime
    directory (``$XDG_RUNTIME_DIR``, else the system's temporary directory)."""
    base = Path(os.environ.get("XDG_RUNTIME_DIR") or tempfile.gettempdir()) / f"htetro-daemons-{os.getuid()}"
    key = os.path.realpath(port) if "://" not in port else port
    return base / (hashlib.sha1(key.encode()).hexdigest()[:16] + ".json")


def register_daemon(port: str, url: str) -> Path:
    """Record that this process serves ``port`` at ``url`` (no token in it); returns the file."""
    path = _registry_file(port)
    path.parent.mkdir(mode=0o700, exist_ok=True)
    path.write_text(json.dumps({"port": port, "url": url, "pid": os.getpid()}), encoding="utf-8")
    return path


def route_to_daemon(port: str) -> str:
    """``port`` itself, or the ``daemon://`` URL of a running daemon that owns it: a CLI call for a
    served port goes through the daemon instead of opening (and resetting) the board."""
    if port == "sim" or port.startswith(DAEMON_SCHEME):
        return port
    try:
        entry = json.loads(_registry_file(port).read_text(encoding="utf-8"))
        os.kill(int(entry["pid"]), 0)  # still running (signal 0 only checks)
    except (OSError, ValueError, KeyError, TypeError):
        return port
    url = str(entry.get("url", ""))
    if not url.startswith(DAEMON_SCHEME):
        return port
    try:  # a file left by a daemon that died (its pid taken since) must not hide the port
        host, tcp_port, _ = parse_daemon_url(url)
        socket.create_connection((host, tcp_port), timeout=0.5).close()
    except (OSError, PortError):
        return port
    return url


def parse_daemon_url(url: str) -> tuple[str, int, dict[str, str]]:
    """(host, port, query) of ``daemon://HOST:PORT?...``; PortError for anything else."""
    parts = urlsplit(url)
    if parts.scheme != "daemon" or not parts.hostname or parts.port is None:
        raise PortError(f"{url}: a daemon address is daemon://HOST:PORT")
    query = {k: v[-1] for k, v in parse_qs(parts.query).items()}
    return parts.hostname, parts.port, query


class DaemonPort:
    """A socket to the daemon with pyserial's read/write/close."""

    def __init__(self, sock: socket.socket, leftover: bytes) -> None:
        self._sock = sock
        self._pending = leftover
        self.timeout: float | None = READ_TIMEOUT_S
        sock.settimeout(READ_TIMEOUT_S)
        # Frames are small and each one matters now (an e-stop above all): no Nagle delay.
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)

    def read(self, size: int = 1) -> bytes:
        if self._pending:
            out, self._pending = self._pending[:size], self._pending[size:]
            return out
        try:
            data = self._sock.recv(max(1, size))
        except TimeoutError:
            return b""
        if not data:
            raise PortError("the daemon closed the connection")
        return data

    def write(self, data: bytes) -> int:
        self._sock.sendall(data)
        return len(data)

    def close(self) -> None:
        with contextlib.suppress(OSError):
            self._sock.shutdown(socket.SHUT_RDWR)
        self._sock.close()


def open_daemon_port(url: str, *, client: str | None = None, timeout_s: float = 5.0) -> DaemonPort:
    """Connect, greet with the token and a client name, and check the daemon's answer."""
    host, port, query = parse_daemon_url(url)
    token = query.get("token") or os.environ.get("HTETRO_TOKEN")
    name = query.get("client") or client or " ".join(os.path.basename(a) for a in sys.argv[:2]) or "python"
    try:
        sock = socket.create_connection((host, port), timeout=timeout_s)
    except OSError as exc:
        raise PortError(f"cannot reach the daemon at {host}:{port}: {exc}") from exc
    try:
        greeting = {"htetro": GREETING_VERSION, "client": name[:64], "token": token}
        sock.sendall(json.dumps(greeting).encode() + b"\n")
        answer = b""
        while b"\n" not in answer:
            chunk = sock.recv(MAX_GREETING_BYTES)
            if not chunk:
                said = answer.decode(errors="replace")
                raise PortError(f"the daemon at {host}:{port} closed the connection: {said}")
            answer += chunk
            if len(answer) > MAX_GREETING_BYTES:
                raise PortError(f"{host}:{port} does not answer like an htetro daemon")
    except (OSError, PortError) as exc:
        sock.close()
        raise exc if isinstance(exc, PortError) else PortError(f"daemon {host}:{port}: {exc}") from exc
    line, _, rest = answer.partition(b"\n")
    try:
        reply = json.loads(line)
    except ValueError:
        sock.close()
        raise PortError(f"{host}:{port} does not answer like an htetro daemon") from None
    if not isinstance(reply, dict) or not reply.get("ok"):
        sock.close()
        why = reply.get("error") if isinstance(reply, dict) else None
        raise PortError(f"the daemon at {host}:{port} refused the connection: {why or 'no reason given'}")
    return DaemonPort(sock, rest)
