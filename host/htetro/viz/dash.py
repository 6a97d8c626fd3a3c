"""``htetro dash``: a live dashboard in any browser, served by the standard library alone.

    GET  /          the page (``static/dash.html``: no script or style from anywhere else)
    GET  /events    server-sent events: ``data:`` one frame (at most 20 a second), ``event: log`` events
    GET  /state     the latest frame as JSON (503 before the first)
    GET  /info      the robot's hello (or the recording played) and the geometry as JSON
    POST /command   a command of :mod:`htetro.viz.commands` (``Content-Type: application/json``);
                    200 ``{"ok": true, ...}`` or 400 ``{"ok": false, "error": "..."}``; 403 on a
                    read-only dashboard

A frame carries the block outlines (from the kinematic core, :mod:`htetro.viz.scene`), the path
points the page has not seen yet, hinge angles and targets, state, faults, wheel speeds and bus
counters. The command endpoint drives the robot: every request passes :mod:`htetro._access`'s
checks first (a Host naming this server, no foreign Origin, the token when listening beyond
loopback), takes only JSON bodies of at most MAX_BODY_BYTES, and a client that does not send its
request within HEADER_TIMEOUT_S is dropped. A gap in telemetry does not end the dashboard: it tells
the pages "no telemetry" (event ``telemetry``) and waits for frames again; the E-STOP button works
throughout.
"""

from __future__ import annotations

import contextlib
import json
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from importlib import resources
from typing import Any

from .._access import Access, Refusal
from ..errors import LinkTimeout
from .commands import CommandRefused, Commands
from .scene import Placement, Tracker

MAX_FRAME_RATE_HZ = 20.0
MAX_BODY_BYTES = 4096
MAX_TARGET_CHARS = 2048  # a request's path and query
MAX_CLIENTS = 32  # connections served at once; more are answered 503 at once
HEADER_TIMEOUT_S = 10.0  # a client's request line, headers and body must arrive within this
TELEMETRY_GAP_S = 2.0  # no frame for this long: the pages are told "no telemetry"
KEEPALIVE_S = 5.0   # an SSE comment this often keeps proxies and the browser from timing out
EVENT_HISTORY = 50


def page() -> bytes:
    """The dashboard's page (a package data file)."""
    return resources.files(__package__).joinpath("static/dash.html").read_bytes()


class _Hub:
    """The latest frame and recent events, for every browser that listens."""

    def __init__(self) -> None:
        self.cond = threading.Condition()
        self.frame: dict[str, Any] | None = None
        self.seq = 0
        self.events: deque[tuple[int, dict[str, Any]]] = deque(maxlen=EVENT_HISTORY)
        self.event_seq = 0
        self.closed = False
        self.telemetry_ok = True  # False while frames have stopped coming (a gap)

    def put_frame(self, frame: dict[str, Any]) -> None:
        with self.cond:
            self.seq += 1
            self.frame = frame
            self.cond.notify_all()

    def put_event(self, event: dict[str, Any]) -> None:
        with self.cond:
            self.event_seq += 1
            self.events.append((self.event_seq, event))
            self.cond.notify_all()

    def changed_since(self, seq: int, event_seq: int) -> Callable[[], bool]:
        """A predicate for ``cond.wait_for``: closed, or a frame or event newer than these."""
        return lambda: self.closed or self.seq != seq or self.event_seq != event_seq

    def close(self) -> None:
        with self.cond:
            self.closed = True
            self.cond.notify_all()


def frame_of(t: Any, placement: Placement, block_size_m: float) -> dict[str, Any]:
    """One telemetry frame as the page draws it (the path is added per browser)."""
    r6 = lambda v: round(float(v), 6)  # noqa: E731 - millimetres and microradians are plenty
    return {
        "time_s": t.time_s, "cycle": t.cycle, "state": t.state, "faults": list(t.faults),
        "theta_deg": [round(a, 3) for a in t.theta_deg], "target_deg": [round(a, 3) for a in t.target_deg],
        "wheel_cmd_qpps": list(t.wheel_cmd_qpps), "wheel_meas_qpps": list(t.wheel_meas_qpps),
        "buses": t.buses, "link": t.link, "overruns": t.overruns,
        "loop_us": [t.loop_last_us, t.loop_max_us], "twist": [r6(v) for v in t.block1_twist_cmd],
        "pose": None if t.pose is None else [r6(v) for v in t.pose], "odom_flags": list(t.odom_flags),
        "shown_pose": [r6(v) for v in placement.block1_pose],
        "blocks": [[[r6(x), r6(y)] for x, y in corners] for corners in placement.outlines(block_size_m)],
        "hinges": [[r6(x), r6(y)] for x, y in placement.hinges_world],
    }


class Dashboard:
    """Serves the dashboard for ``robot`` (an open :class:`htetro.Robot`) on ``host:port``
    (``port=0``: a free one, see :attr:`url`). Feed it telemetry with :meth:`run` or :meth:`publish`."""

    def __init__(self, robot: Any, host: str = "127.0.0.1", port: int = 8000, *,
                 tracker: Tracker | None = None, info: dict[str, Any] | None = None,
                 access: Access | None = None) -> None:
        self.robot = robot  # None: a recording is played (see play()), there is nothing to command
        self.tracker = tracker if tracker is not None else Tracker()
        self.access = access if access is not None else Access(host)  # AccessError: no token off loopback
        self.hub = _Hub()
        self.commands = (Commands(robot, on_done=self._command_done, read_only=self.access.read_only)
                         if robot is not None else None)
        self._info = info or {}
        self._page = page()
        handler = type("DashHandler", (_Handler,), {"dash": self})
        try:
            self.httpd = _Server((host, port), handler)
        except OSError as exc:
            raise OSError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from exc
        self.httpd.daemon_threads = True
        self.access.port = int(self.httpd.server_address[1])
        self._thread = threading.Thread(target=self.httpd.serve_forever, kwargs={"poll_interval": 0.2},
                                        name="htetro-dash-http", daemon=True)
        self._thread.start()
        self._closed = False
        self._stop = threading.Event()
        if robot is not None:
            robot.on_event(self._on_event)

    @property
    def url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host!s}:{port}/"

    def info(self) -> dict[str, Any]:
        robot = self.robot.info.to_dict() if self.robot is not None else {}
        return {**robot, **self._info, "geometry": self.tracker.geometry.to_dict(),
                "read_only": self.access.read_only or self.robot is None}

    # ---------------------------------------------------------------------------------- feeding

    def publish(self, t: Any) -> None:
        placement = self.tracker.update(t.theta_deg, t.pose)
        self.hub.put_frame(frame_of(t, placement, self.tracker.geometry.block_size_m))
        if not self.hub.telemetry_ok:
            self._telemetry(True, "telemetry again")

    def run(self, duration_s: float | None = None, gap_s: float = TELEMETRY_GAP_S) -> int:
        """Publish telemetry until :meth:`close` or ``duration_s``; returns the frames published.
        A gap of ``gap_s`` without frames is told to the pages, and the dashboard waits on; an error
        of the port itself (closed, gone) ends it, raised to the caller."""
        end = None if duration_s is None else time.monotonic() + duration_s
        n = 0
        while not self._done(end):
            try:
                for t in self.robot.telemetry(timeout=gap_s if end is None else
                                              max(0.05, min(gap_s, end - time.monotonic()))):
                    self.publish(t)
                    n += 1
                    if self._done(end):
                        break
            except LinkTimeout:
                if self.hub.telemetry_ok and not self._done(end):
                    self._telemetry(False, f"no telemetry for {gap_s:g} s; waiting for it")
        return n

    def _done(self, end: float | None) -> bool:
        return self._closed or (end is not None and time.monotonic() >= end)

    def link_lost(self, why: str) -> None:
        """The robot's link failed (run raised PortError): the pages show "no telemetry"."""
        self._telemetry(False, f"the robot's link failed ({why}); reconnecting")

    def attach(self, robot: Any) -> None:
        """Serve ``robot`` from now on (a new connection after the old one failed)."""
        self.robot = robot
        if self.commands is not None:
            self.commands.robot = robot
        robot.on_event(self._on_event)

    def _telemetry(self, ok: bool, text: str) -> None:
        self.hub.telemetry_ok = ok
        self.hub.put_event({"source": "host", "level": "INFO" if ok else "WARNING", "code": "telemetry",
                            "text": text, "telemetry": ok})

    def play(self, recording: Any, speed: float = 1.0) -> int:
        """Publish a recording's frames (:mod:`htetro.viz.replay`) at ``speed`` times their pace;
        returns the frames played (fewer if closed meanwhile)."""
        from .replay import paced

        self.hub.put_event({"source": "host", "level": "INFO", "code": "recording",
                            "text": f"playing {recording.path.name}: {len(recording.frames)} frames, "
                                    f"{recording.duration_s:.1f} s at {speed:g}x"})
        start = time.monotonic()
        n = 0
        for at_s, item in paced(recording, speed):
            if self._stop.wait(max(0.0, start + at_s - time.monotonic())):
                return n
            if isinstance(item, dict):
                self.hub.put_event(item)  # a recorded event
            else:
                self.publish(item)
                n += 1
        self.hub.put_event({"source": "host", "level": "INFO", "code": "recording",
                            "text": "played to the end"})
        return n

    def wait(self, timeout_s: float | None = None) -> None:
        """Until :meth:`close` (or ``timeout_s``)."""
        self._stop.wait(timeout_s)

    def _on_event(self, e: Any) -> None:
        self.hub.put_event({"source": "firmware", "level": e.level, "code": e.code, "text": e.summary(),
                            "time_s": e.time_s})

    def _command_done(self, request: Mapping[str, Any], outcome: str) -> None:
        fields = {k: v for k, v in request.items() if k != "command"}
        self.hub.put_event({"source": "host", "level": "INFO" if outcome == "ok" else "WARNING",
                            "code": f"command {request.get('command')}",
                            "text": f"{json.dumps(fields)}: {outcome}" if fields else outcome})

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._stop.set()
        if self.commands is not None:
            self.commands.close()
        self.hub.close()
        self.httpd.shutdown()
        self.httpd.server_close()

    def __enter__(self) -> Dashboard:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _Server(ThreadingHTTPServer):
    """At most MAX_CLIENTS connections at once; the next ones get a 503 and are closed."""

    request_queue_size = MAX_CLIENTS  # the listen backlog: a burst is answered, not left to retry

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        self._slots = threading.BoundedSemaphore(MAX_CLIENTS)
        super().__init__(*args, **kwargs)

    def process_request(self, request: Any, client_address: Any) -> None:
        if not self._slots.acquire(blocking=False):
            with contextlib.suppress(OSError):
                request.sendall(b"HTTP/1.1 503 Service Unavailable\r\nContent-Length: 0\r\n"
                                b"Connection: close\r\n\r\n")
            self.shutdown_request(request)
            return
        super().process_request(request, client_address)

    def process_request_thread(self, request: Any, client_address: Any) -> None:
        try:
            super().process_request_thread(request, client_address)
        finally:
            self._slots.release()


class _Handler(BaseHTTPRequestHandler):
    dash: Dashboard
    protocol_version = "HTTP/1.1"
    server_version = "htetro-dash"
    timeout = HEADER_TIMEOUT_S  # the socket's: a client that sends nothing is dropped

    def parse_request(self) -> bool:
        if not super().parse_request():
            return False
        if len(self.path) > MAX_TARGET_CHARS:
            self.send_error(HTTPStatus.REQUEST_URI_TOO_LONG)
            return False
        refusal = self.dash.access.check(self.path, self.headers)
        if refusal is not None:
            self._refuse(refusal)
            return False
        return True

    def _refuse(self, refusal: Refusal) -> None:
        self.close_connection = True
        self._json(refusal.status, {"ok": False, "error": refusal.reason})

    def log_message(self, format: str, *args: Any) -> None:
        pass  # one line per request would drown the terminal

    def _send(self, status: int, body: bytes, content_type: str, cookie: str | None = None) -> None:
        self.send_response(status)
        if cookie is not None:
            self.send_header("Set-Cookie", cookie)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.send_header("Cache-Control", "no-store")
        self.end_headers()
        self.wfile.write(body)

    def _json(self, status: int, obj: Any) -> None:
        self._send(status, json.dumps(obj).encode(), "application/json")

    def do_GET(self) -> None:
        path = self.path.split("?", 1)[0]
        if path in ("/", "/index.html"):
            self._send(HTTPStatus.OK, self.dash._page, "text/html; charset=utf-8",
                       cookie=self.dash.access.token_cookie(self.path))
        elif path == "/state":
            frame = self.dash.hub.frame
            if frame is None:
                self._json(HTTPStatus.SERVICE_UNAVAILABLE, {"error": "no telemetry yet"})
            else:
                self._json(HTTPStatus.OK, frame)
        elif path == "/info":
            self._json(HTTPStatus.OK, self.dash.info())
        elif path == "/events":
            self._stream()
        else:
            self._json(HTTPStatus.NOT_FOUND, {"error": f"no such page: {path}"})

    def do_POST(self) -> None:
        if self.path != "/command":
            self._json(HTTPStatus.NOT_FOUND, {"ok": False, "error": f"no such endpoint: {self.path}"})
            return
        read_only = self.dash.access.command_refusal()
        if read_only is not None:
            self._refuse(Refusal(HTTPStatus.FORBIDDEN, read_only))
            return
        if self.headers.get_content_type() != "application/json":
            self._json(HTTPStatus.UNSUPPORTED_MEDIA_TYPE,
                       {"ok": False, "error": "send the command as Content-Type: application/json"})
            return
        try:
            length = int(self.headers.get("Content-Length", "0"))
        except ValueError:
            length = -1
        if not 0 < length <= MAX_BODY_BYTES:
            self._json(HTTPStatus.BAD_REQUEST,
                       {"ok": False, "error": f"a command is 1..{MAX_BODY_BYTES} bytes of JSON"})
            return
        try:
            request = json.loads(self.rfile.read(length))
        except (ValueError, UnicodeDecodeError) as exc:
            self._json(HTTPStatus.BAD_REQUEST, {"ok": False, "error": f"not JSON: {exc}"})
            return
        commands = self.dash.commands
        if commands is None:
            self._json(HTTPStatus.CONFLICT, {"ok": False, "error": "this is a recording being played: "
                                                                   "there is no robot to command"})
            return
        try:
            self._json(HTTPStatus.OK, commands.run(request))
        except CommandRefused as exc:
            self._json(HTTPStatus.BAD_REQUEST, {"ok": False, "error": str(exc)})

    def _stream(self) -> None:
        self.send_response(HTTPStatus.OK)
        self.send_header("Content-Type", "text/event-stream")
        self.send_header("Cache-Control", "no-store")
        self.send_header("Connection", "close")
        self.end_headers()
        self.close_connection = True
        hub = self.dash.hub
        path = self.dash.tracker.path
        seen_seq, seen_event = 0, max(0, hub.event_seq - 20)  # a new page gets the recent events too
        path_next = 0
        last_sent = 0.0
        try:
            info = json.dumps(self.dash.info())
            self.wfile.write(f"event: info\ndata: {info}\n\n".encode())
            if not hub.telemetry_ok:
                self.wfile.write(b'event: telemetry\ndata: {"telemetry": false}\n\n')
            while True:
                with hub.cond:
                    hub.cond.wait_for(hub.changed_since(seen_seq, seen_event), timeout=KEEPALIVE_S)
                    if hub.closed:
                        return
                    frame, seq = hub.frame, hub.seq
                    events = [ev for n, ev in hub.events if n > seen_event]
                    seen_event = hub.event_seq
                chunks = [f"event: log\ndata: {json.dumps(ev)}\n\n" for ev in events]
                chunks += [f"event: telemetry\ndata: {json.dumps({'telemetry': ev['telemetry']})}\n\n"
                           for ev in events if ev.get("code") == "telemetry"]
                if frame is not None and seq != seen_seq:
                    wait = last_sent + 1.0 / MAX_FRAME_RATE_HZ - time.monotonic()
                    if wait > 0 and not chunks:
                        time.sleep(wait)
                        continue  # the newest frame after the pause
                    seen_seq, last_sent = seq, time.monotonic()
                    points, count = path.since(path_next)
                    out = {**frame, "path_add": [[round(x, 4), round(y, 4)] for x, y in points],
                           "path_reset": path_next == 0}
                    path_next = count
                    chunks.append(f"data: {json.dumps(out)}\n\n")
                if not chunks:
                    chunks.append(": keepalive\n\n")
                self.wfile.write("".join(chunks).encode())
                self.wfile.flush()
        except (BrokenPipeError, ConnectionResetError, TimeoutError):
            return
