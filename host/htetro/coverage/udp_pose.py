"""``--pose udp:PORT``: poses of block 1 from any localisation system, as JSON lines over UDP, forwarded
to the firmware with :meth:`htetro.Robot.send_pose` (which fuses them with its odometry).

One datagram is one or more lines, each a JSON object::

    {"t": 12.345, "x": 1.20, "y": 0.85, "heading": 0.031}

``x``, ``y`` (m) and ``heading`` (rad, counter-clockwise) are block 1's pose in the map's world frame
(the frame of ``origin`` and ``--start``); ``t`` is when the pose was measured, in seconds on the
localiser's own clock (any origin). The forwarder maps that clock onto this host's by the smallest
``arrival - t`` seen so far (the packet that travelled fastest), so the firmware gets the time of the
measurement, not of its arrival; without ``t`` the arrival time is taken. A line that is not such an
object, or a value that is not a finite number, is counted (``rejected``) and dropped: one bad sender
does not stop a run. Listens on all interfaces unless ``udp:HOST:PORT`` names one; port 0 takes any free
port (the run prints which).
"""

from __future__ import annotations

import json
import math
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

MAX_DATAGRAM = 65507


def parse_spec(spec: str) -> tuple[str, int]:
    """``udp:PORT`` or ``udp:HOST:PORT`` -> (host, port). Raises ValueError with one line."""
    if not spec.startswith("udp:"):
        raise ValueError(f"a pose source is udp:PORT or udp:HOST:PORT, got {spec!r}")
    rest = spec[4:]
    host, _, port_text = rest.rpartition(":")
    try:
        port = int(port_text, 10)
    except ValueError:
        raise ValueError(f"udp pose port must be a whole number, got {port_text!r}") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"udp pose port must be 0 .. 65535 (0: any free one), got {port}")
    return host or "0.0.0.0", port


def parse_line(line: str) -> tuple[float | None, float, float, float]:
    """(t or None, x, y, heading) of one JSON line. Raises ValueError."""
    obj = json.loads(line)
    if not isinstance(obj, dict):
        raise ValueError("not a JSON object")
    vals = []
    for key in ("x", "y", "heading"):
        v = obj.get(key)
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
            raise ValueError(f"{key} must be a finite number")
        vals.append(float(v))
    t = obj.get("t")
    if t is not None and (isinstance(t, bool) or not isinstance(t, int | float) or not math.isfinite(t)):
        raise ValueError("t must be a finite number")
    return (None if t is None else float(t)), vals[0], vals[1], vals[2]


class UdpPoseForwarder:
    """Receives pose lines on a UDP socket in a thread and hands each to ``send`` (normally
    ``robot.send_pose``) as ``send(x, y, heading, taken_at=<host monotonic time>)``."""

    def __init__(self, spec: str, send: Callable[..., Any],
                 clock: Callable[[], float] = time.monotonic) -> None:
        self.host, self.port = parse_spec(spec)
        self.send = send
        self.clock = clock
        self.received = 0
        self.forwarded = 0
        self.rejected = 0
        self.last_error = ""
        self._offset: float | None = None
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            self._sock.bind((self.host, self.port))
        except OSError as exc:
            self._sock.close()
            raise ValueError(f"cannot listen for poses on udp {self.host}:{self.port}: {exc.strerror}",
                             ) from None
        self.port = self._sock.getsockname()[1]
        self._sock.settimeout(0.2)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="udp-pose", daemon=True)

    def start(self) -> UdpPoseForwarder:
        self._thread.start()
        return self

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=2.0)
        self._sock.close()

    def __enter__(self) -> UdpPoseForwarder:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                data = self._sock.recv(MAX_DATAGRAM)
            except TimeoutError:
                continue
            except OSError:
                return
            arrival = self.clock()
            for line in data.decode("utf-8", "replace").splitlines():
                if line.strip():
                    self.handle(line, arrival)

    def handle(self, line: str, arrival: float) -> None:
        self.received += 1
        try:
            t, x, y, heading = parse_line(line)
        except ValueError as exc:
            self.rejected += 1
            self.last_error = str(exc)
            return
        if t is None:
            taken = arrival
        else:
            delay = arrival - t
            self._offset = delay if self._offset is None else min(self._offset, delay)
            taken = t + self._offset
        try:
            self.send(x, y, heading, taken_at=taken)
        except Exception as exc:
            self.rejected += 1
            self.last_error = f"robot: {exc}"
            return
        self.forwarded += 1

    def figures(self) -> dict[str, Any]:
        return {"spec": f"udp:{self.host}:{self.port}", "received": self.received,
                "forwarded": self.forwarded, "rejected": self.rejected, "last_error": self.last_error or None}
