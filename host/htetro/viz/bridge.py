"""``htetro bridge``: the robot live in Foxglove, over a Foxglove WebSocket server.

Publishes the topics of :mod:`htetro.viz.topics` for every telemetry frame and event. Takes
commands (:mod:`htetro.viz.commands`) two ways, both through ``Robot`` with its checks:

- services ``/htetro/shape``, ``/htetro/move``, ``/htetro/stop``, ``/htetro/estop``,
  ``/htetro/clear``, ``/htetro/reset_pose`` (Foxglove's Service Call panel; the request is the
  command's fields as JSON, e.g. ``{"angles_deg": [35, 20, 90]}``); a refused command fails the call
  with the reason;
- JSON messages on ``/htetro/command`` from a client channel (the Publish panel), e.g.
  ``{"command": "estop"}``; the outcome goes to ``/htetro/events`` and, when refused, to the
  app's problem list as a server status.

Stop and e-stop never wait behind another command, and discard the commands queued on
``/htetro/command`` before them (a stop means stop, not "stop, then the 20,000 moves queued before
it"); that queue holds at most COMMAND_QUEUE_DEPTH commands, the next ones are refused.

Who may connect: the SDK's server listens on a loopback address of its own, behind a
:class:`~htetro.viz.front.Front` on the address asked for, which checks every handshake with
:mod:`htetro._access` (Host, Origin, the token beyond loopback) and refuses with 403/401.
``read_only`` serves the topics without the services or client publishing.
"""

from __future__ import annotations

import json
import random
import socket
import threading
import time
from collections.abc import Iterable, Mapping
from typing import Any

from .._access import Access
from ..errors import LinkTimeout
from .commands import COMMANDS, URGENT, CommandQueue, CommandRefused, Commands
from .front import Front
from .scene import Tracker
from .topics import ALL_TOPICS, PATH_TOPIC, SCENE_TOPIC, Topics

try:
    import foxglove
    from foxglove import Context, MessageSchema, Schema, Service, ServiceRequest, ServiceSchema, StatusLevel
    from foxglove.websocket import Capability, ChannelView, Client, ClientChannel, ServerListener
except ImportError as exc:  # pragma: no cover - topics.py raised already
    raise ImportError(f"the Foxglove bridge needs foxglove-sdk: pip install 'htetro[viz]' ({exc})") from exc

COMMAND_TOPIC = "/htetro/command"
SERVICE_PREFIX = "/htetro/"
COMMAND_QUEUE_DEPTH = 64
MAX_COMMAND_BYTES = 4096  # one command on /htetro/command, as the dashboard's
TELEMETRY_GAP_S = 2.0
_GAP_STATUS = "htetro-telemetry-gap"
# Foxglove's web app (app.foxglove.dev) opens the bridge from its own origin.
FOXGLOVE_ORIGINS = ("https://app.foxglove.dev",)

_NUM = {"type": "number"}
_REQUESTS: dict[str, dict[str, Any]] = {
    "shape": {"angles_deg": {"type": "array", "items": _NUM, "minItems": 3, "maxItems": 3}},
    "move": {"v": _NUM, "phi": _NUM, "omega": _NUM, "duration_s": _NUM},
    "stop": {}, "estop": {}, "clear": {},
    "reset_pose": {"x": _NUM, "y": _NUM, "heading": _NUM},
}
_RESPONSE_PROPS: dict[str, Any] = {"ok": {"type": "boolean"}, "command": {"type": "string"}}


def _json_schema(name: str, props: dict[str, Any]) -> MessageSchema:
    body = {"title": name, "type": "object", "properties": props}
    return MessageSchema(encoding="json", schema=Schema(name=name, encoding="jsonschema",
                                                         data=json.dumps(body).encode()))


class _Listener(ServerListener):
    """Client channels and their messages; commands go to the bridge."""

    def __init__(self, bridge: Bridge) -> None:
        self.bridge = bridge
        self.channels: dict[tuple[int, int], ClientChannel] = {}
        self.subscribed: set[str] = set()

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.subscribed.add(channel.topic)
        if channel.topic in (PATH_TOPIC, SCENE_TOPIC):
            self.bridge.topics.resend_path()  # an idle robot's path would not be sent again

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self.subscribed.discard(channel.topic)

    def on_client_advertise(self, client: Client, channel: ClientChannel) -> None:
        self.channels[(client.id, channel.id)] = channel

    def on_client_unadvertise(self, client: Client, client_channel_id: int) -> None:
        self.channels.pop((client.id, client_channel_id), None)

    def on_message_data(self, client: Client, client_channel_id: int, data: bytes) -> None:
        channel = self.channels.get((client.id, client_channel_id))
        if channel is None or channel.topic != COMMAND_TOPIC:
            return  # not ours (the app may publish other topics to a server)
        if channel.encoding != "json":
            self.bridge.refused(f"{COMMAND_TOPIC} takes JSON messages, not {channel.encoding}")
            return
        if len(data) > MAX_COMMAND_BYTES:
            self.bridge.refused(f"{COMMAND_TOPIC}: a command is at most {MAX_COMMAND_BYTES} bytes of JSON, "
                                f"got {len(data)}")
            return
        try:
            request = json.loads(data)
        except (ValueError, UnicodeDecodeError) as exc:
            self.bridge.refused(f"{COMMAND_TOPIC}: not JSON ({exc})")
            return
        self.bridge.submit(request)


class Bridge:
    """A Foxglove WebSocket server for ``robot`` (an open :class:`htetro.Robot`). ``port=0`` picks
    a free port (see :attr:`port`). With ``mcap`` the same topics are recorded to that file.
    ``access`` decides who may connect (default: this machine's pages and programs, and
    Foxglove's web app); ``read_only`` offers no commands."""

    def __init__(self, robot: Any, host: str = "127.0.0.1", port: int = 8765, *,
                 tracker: Tracker | None = None, mcap: str | None = None, access: Access | None = None,
                 read_only: bool = False) -> None:
        self.robot = robot
        self.access = access if access is not None else Access(host, allowed_origins=FOXGLOVE_ORIGINS)
        self.read_only = read_only or self.access.read_only
        self.context = Context()
        self.topics = Topics(self.context, tracker)
        self.commands = Commands(robot, on_done=self._command_done, read_only=self.read_only)
        self._closed = threading.Event()
        self.listener = _Listener(self)
        capabilities = [] if self.read_only else [Capability.ClientPublish, Capability.Services]
        services = [] if self.read_only else [self._service(name) for name in COMMANDS]
        backend = _backend_host()
        try:
            self.server = foxglove.start_server(
                name=f"htetro {robot.info.port}", host=backend, port=0, context=self.context,
                capabilities=capabilities, supported_encodings=["json"],
                services=services, server_listener=self.listener,
            )
        except Exception as exc:
            raise OSError(f"cannot start the Foxglove server on {backend}: {exc}") from exc
        try:
            self.front = Front(host, port, (backend, self.server.port), self.access)
        except OSError:
            self.server.stop()
            raise
        self._writer = None
        if mcap is not None:
            from .record import RecordError

            try:
                self._writer = foxglove.open_mcap(mcap, allow_overwrite=True, context=self.context)
            except Exception as exc:
                self.front.close()
                self.server.stop()
                raise RecordError(f"cannot write the recording {mcap}: {exc}") from exc
            self._writer.write_metadata("htetro", {
                "geometry": json.dumps(self.topics.tracker.geometry.to_dict()), "port": robot.info.port,
                "firmware": robot.info.firmware_version})
        self.queue = CommandQueue(self.commands, refused=lambda why, told: self.refused(why, logged=told),
                                  note=lambda text: self.topics.note(text, time.time_ns()),
                                  depth=COMMAND_QUEUE_DEPTH, name="htetro-bridge-commands")
        self.host = host
        robot.on_event(self._on_event)

    @property
    def port(self) -> int:
        return self.front.port

    @property
    def url(self) -> str:
        return f"ws://{self.host}:{self.port}"

    # --------------------------------------------------------------------------------- publishing

    def publish(self, t: Any) -> None:
        """Publish one telemetry frame (time: now)."""
        self.topics.telemetry(t, time.time_ns())

    def run(self, duration_s: float | None = None, every: int = 1, gap_s: float = TELEMETRY_GAP_S) -> int:
        """Publish every ``every``-th telemetry frame until :meth:`close`, ``duration_s`` or
        Ctrl-C; returns the frames published. A gap of ``gap_s`` without telemetry is told on
        ``/htetro/events`` and in the app's problem list, and the bridge waits on (its commands
        work throughout); an error of the port itself ends it, raised to the caller."""
        end = None if duration_s is None else time.monotonic() + duration_s
        n = 0
        gap = False
        while not self._done(end):
            left = gap_s if end is None else max(0.05, min(gap_s, end - time.monotonic()))
            try:
                for t in self.robot.telemetry(timeout=left, every=every):
                    if gap:
                        gap = False
                        self.topics.note("telemetry again", time.time_ns())
                        self.server.remove_status([_GAP_STATUS])
                    self.publish(t)
                    n += 1
                    if self._done(end):
                        break
            except LinkTimeout:
                if not gap and not self._done(end):
                    gap = True
                    why = f"no telemetry for {gap_s:g} s; waiting for it"
                    self.topics.note(why, time.time_ns(), error=True)
                    self.server.publish_status(why, StatusLevel.Warning, _GAP_STATUS)
        return n

    def link_lost(self, why: str) -> None:
        """The robot's link failed (run raised PortError): told to the app and the events topic."""
        text = f"the robot's link failed ({why}); reconnecting"
        self.topics.note(text, time.time_ns(), error=True)
        self.server.publish_status(text, StatusLevel.Error, _GAP_STATUS)

    def attach(self, robot: Any) -> None:
        """Serve ``robot`` from now on (a new connection after the old one failed)."""
        self.robot = robot
        self.commands.robot = robot
        robot.on_event(self._on_event)
        self.server.remove_status([_GAP_STATUS])

    def _done(self, end: float | None) -> bool:
        if self.front.error is not None:  # nobody can connect any more: end, and say why
            raise OSError(f"the bridge stopped taking connections: {self.front.error}")
        return self._closed.is_set() or (end is not None and time.monotonic() >= end)

    def _on_event(self, e: Any) -> None:
        if not self._closed.is_set():
            self.topics.event(e, time.time_ns())

    # ----------------------------------------------------------------------------------- commands

    def _service(self, name: str) -> Service:
        def handle(req: ServiceRequest) -> bytes:
            try:
                fields = json.loads(req.payload) if req.payload.strip() else {}
            except (ValueError, UnicodeDecodeError) as exc:
                raise CommandRefused(f"{SERVICE_PREFIX}{name}: the request is not JSON ({exc})") from None
            if not isinstance(fields, Mapping):
                raise CommandRefused(f"{SERVICE_PREFIX}{name}: the request must be a JSON object")
            if name in URGENT:
                self.queue.discard(name)
            result = self.commands.run({**fields, "command": name})
            return json.dumps(result).encode()

        request = _json_schema(f"htetro.{name}.Request", _REQUESTS[name])
        schema = ServiceSchema(f"htetro.{name}", request=request,
                               response=_json_schema("htetro.CommandResult", _RESPONSE_PROPS))
        return Service(SERVICE_PREFIX + name, schema=schema, handler=handle)

    def submit(self, request: Any) -> None:
        """Carry out a command from a client channel (:class:`~htetro.viz.commands.CommandQueue`:
        stop and e-stop at once, discarding what is queued; others in order, at most
        COMMAND_QUEUE_DEPTH waiting)."""
        if self.read_only:
            self.refused("this bridge is read-only: commands are refused")
            return
        self.queue.submit(request)

    def refused(self, why: str, logged: bool = False) -> None:
        """Tell the app a command was refused (its problem list, and the events topic)."""
        if not logged:
            self.topics.note(f"command refused: {why}", time.time_ns(), error=True)
        if not self._closed.is_set():
            self.server.publish_status(f"command refused: {why}", StatusLevel.Error)

    def _command_done(self, request: Mapping[str, Any], outcome: str) -> None:
        fields = {k: v for k, v in request.items() if k != "command"}
        args = f" {json.dumps(fields)}" if fields else ""
        self.topics.note(f"command {request.get('command')}{args}: {outcome}", time.time_ns(),
                         error=outcome != "ok")

    # ------------------------------------------------------------------------------------ closing

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        self.queue.close()
        self.commands.close()
        self.front.close()
        self.server.stop()
        if self._writer is not None:
            self._writer.close()

    def __enter__(self) -> Bridge:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _backend_host() -> str:
    """A loopback address for the SDK's own server: a random one of 127.0.0.0/8 where the system
    has them all (Linux), so a page cannot find it by trying the ports of 127.0.0.1; else
    127.0.0.1."""
    candidate = f"127.{random.randrange(1, 255)}.{random.randrange(0, 256)}.{random.randrange(1, 255)}"
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
            probe.bind((candidate, 0))
    except OSError:
        return "127.0.0.1"
    return candidate


def bridge_origins(extra: Iterable[str] = ()) -> tuple[str, ...]:
    """The origins a bridge allows by default (Foxglove's web app) and ``extra``."""
    return (*FOXGLOVE_ORIGINS, *extra)


__all__ = ["ALL_TOPICS", "COMMAND_QUEUE_DEPTH", "COMMAND_TOPIC", "FOXGLOVE_ORIGINS", "Bridge",
           "bridge_origins"]
