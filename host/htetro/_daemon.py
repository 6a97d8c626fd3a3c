"""``htetro daemon``: one process owns the robot's link; any number of clients reach it over TCP.

Each client greets with one JSON line, then speaks the robot's own frames (protocol/README.md), so
``Robot.connect("daemon://HOST:PORT")`` works unchanged; the protocol is in docs/design.md ("The
daemon"). The daemon

- answers a client's ``hello_req`` from the firmware's hello (a client's hello does not restart the
  firmware's session), keeps the firmware subscribed to every cycle and sends each client telemetry
  at its own subscribed period, with heartbeats, events and boot hellos to all;
- runs the clients' commands and queries one at a time on its own link, stop and e-stop ahead of
  the queue, and names each command's client in its log and in a ``CLIENT_COMMAND`` event to all;
- sends ``estop_urgent`` at once on the urgent lane, whatever is queued or in flight; a command
  abandoned that way is nacked ``ABORTED`` to its client;
- keeps the firmware's host timeout fed itself, and stops the robot when the client that last
  commanded a motion disconnects, or is silent longer than the host timeout while it moves.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hmac
import itertools
import json
import queue
import socket
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, Any

from . import _protocol as p
from ._access import is_loopback
from ._daemon_port import GREETING_VERSION, MAX_GREETING_BYTES, register_daemon
from ._robot import Robot
from .errors import HtetroError, LinkTimeout, NackError, PortError
from .linkcore import FrameDecoder, RequestAborted, encode_frame

CLIENT_QUEUE_FRAMES = 2000  # frames a slow client may fall behind by before telemetry is dropped
GREETING_TIMEOUT_S = 5.0
WATCH_PERIOD_S = 0.05
_HTTP_METHODS = (b"GET ", b"POST ", b"PUT ", b"HEAD ", b"OPTIONS ", b"DELETE ", b"PATCH ", b"CONNECT ")
# Commands worth a line in the log and a CLIENT_COMMAND event (not queries, heartbeats or subscriptions).
_LOGGED = {"set_shape", "set_motion", "stop", "estop", "estop_urgent", "stop_urgent", "clear_fault",
           "reset_pose", "param_set", "param_save", "param_load", "param_reset"}
_MOTION = {"set_shape", "set_motion"}
_HOST_TIMEOUT = "host_timeout_ms"
_FIRST = {"stop", "estop"}  # ahead of every queued command


class DaemonError(HtetroError):
    """The daemon cannot start (bad address, no token for a public address, port busy)."""


def check_listen(host: str, token: str | None) -> None:
    """Refuse, in one line, to listen beyond this machine without a token."""
    if token is None and not is_loopback(host):
        raise DaemonError(f"listening on {host} (not loopback) needs --token-file: anyone who can "
                          "reach the port could drive the robot")


class Client:
    """One connected client: its socket, its own sequence numbers and subscription."""

    def __init__(self, number: int, name: str, sock: socket.socket, address: str) -> None:
        self.number = number
        self.name = name
        self.address = address
        self.sock = sock
        self.out: queue.Queue[bytes | None] = queue.Queue(maxsize=CLIENT_QUEUE_FRAMES)
        self.tx_seq = 0
        self.period = 0  # telemetry every `period` cycles, 0 = none
        self.cycles = 0
        self.mismatch = False
        self.last_seen = time.monotonic()
        self.last_command: tuple[int, int] | None = None  # (seq, msg id) of the last main-lane frame
        self.last_answer: p.Message | None = None  # its answer once there is one
        self.dropped = 0
        self.gone = threading.Event()
        self._tx_lock = threading.Lock()

    def __str__(self) -> str:
        return f"client {self.number} ({self.name}, {self.address})"

    def send(self, msg: p.Message, *, droppable: bool = False) -> None:
        with self._tx_lock:
            frame = encode_frame(self.tx_seq, msg)
            self.tx_seq = (self.tx_seq + 1) & 0xFF
        try:
            if droppable:
                self.out.put_nowait(frame)
            else:
                self.out.put(frame, timeout=1.0)
        except queue.Full:
            self.dropped += 1

    def writer(self) -> None:
        while True:
            frame = self.out.get()
            if frame is None:
                return
            try:
                self.sock.sendall(frame)
            except OSError:
                self.gone.set()
                return


@dataclasses.dataclass(order=True)
class _Job:
    priority: int
    order: int
    client: Client = dataclasses.field(compare=False)
    seq: int = dataclasses.field(compare=False)
    msg: p.Message = dataclasses.field(compare=False)


class Daemon:
    def __init__(self, robot: Robot, listen: tuple[str, int], *, token: str | None = None,
                 log: IO[str] | None = None, announce_port: str | None = None) -> None:
        check_listen(listen[0], token)
        self.robot = robot
        self.link = robot.link
        self.token = token
        self._log_to = log if log is not None else sys.stderr
        self._clients: list[Client] = []
        self._clients_lock = threading.Lock()
        self._numbers = itertools.count(1)
        self._order = itertools.count()
        self._jobs: queue.PriorityQueue[_Job] = queue.PriorityQueue()
        self._closed = threading.Event()
        self._owner: Client | None = None  # who last commanded a motion
        self._host_timeout_s = float(robot.params.get_value(_HOST_TIMEOUT, 500.0) or 500.0) / 1000.0
        self._host_timeout_index = robot.params.info(_HOST_TIMEOUT).index
        self._hello: p.Hello | None = None
        try:
            family = socket.AF_INET6 if ":" in listen[0] else socket.AF_INET
            self._server = socket.create_server(listen, family=family)
        except OSError as exc:
            raise DaemonError(f"cannot listen on {listen[0]}:{listen[1]}: {exc.strerror or exc}") from None
        self.address = self._server.getsockname()[:2]
        host = self.address[0] if self.address[0] not in ("0.0.0.0", "::") else "127.0.0.1"
        self.url = f"daemon://{f'[{host}]' if ':' in host else host}:{self.address[1]}"
        self._announce_port = announce_port
        self._registry: Path | None = None
        self.allowed_hosts = {listen[0], "127.0.0.1", "localhost", "::1"}
        self.link.add_listener(self._fan_out)
        self.failure: BaseException | None = None
        self._threads = [threading.Thread(target=self._guarded, args=(f,), name=n, daemon=True) for f, n in (
            (self._accept, "htetro-daemon-accept"), (self._run_jobs, "htetro-daemon-jobs"),
            (self._watch, "htetro-daemon-watch"))]

    # ---------------------------------------------------------------------------------- public

    def start(self) -> Daemon:
        """Serve. With ``announce_port`` (the robot's port name), a CLI call or ``Robot.connect``
        on this machine for that port is routed here instead of opening it."""
        self._hello = self._fresh_hello()
        for t in self._threads:
            t.start()
        if self._announce_port is not None:
            with contextlib.suppress(OSError):
                self._registry = register_daemon(self._announce_port, self.url)
        return self

    def serve_forever(self, on_ready: Callable[[], None] | None = None) -> None:
        self.start()
        if on_ready is not None:
            on_ready()
        while not self._closed.wait(0.2) or self.failure is not None:
            if self.failure is not None:
                raise DaemonError(f"the daemon stopped: {self.failure!r}") from self.failure
            try:
                self.link.check_alive()
            except PortError as exc:
                self.log(f"the robot's link failed: {exc}")
                raise
            if self.robot.keepalive_error is not None and isinstance(self.robot.keepalive_error, PortError):
                raise self.robot.keepalive_error

    def _guarded(self, body: Callable[[], None]) -> None:
        """A daemon thread: a bug in it is logged with its traceback and stops the daemon (its
        clients would otherwise wait for commands that no thread runs any more)."""
        try:
            body()
        except Exception as exc:
            import traceback

            self.log(f"thread {threading.current_thread().name} failed:\n{traceback.format_exc().rstrip()}")
            self.failure = exc
            self._closed.set()

    def clients(self) -> list[Client]:
        with self._clients_lock:
            return list(self._clients)

    def close(self) -> None:
        self._closed.set()
        if self._registry is not None:
            with contextlib.suppress(OSError):
                self._registry.unlink()
        with contextlib.suppress(OSError):
            self._server.close()
        for c in self.clients():
            self._drop(c, "the daemon stops")
        self.link.remove_listener(self._fan_out)

    def log(self, text: str) -> None:
        stamp = time.strftime("%H:%M:%S")
        print(f"htetro daemon {stamp}: {text}", file=self._log_to, flush=True)

    # ---------------------------------------------------------------------------- connections

    def _accept(self) -> None:
        while not self._closed.is_set():
            try:
                sock, addr = self._server.accept()
            except OSError:
                return
            threading.Thread(target=self._serve_logged, args=(sock, f"{addr[0]}:{addr[1]}"),
                             name="htetro-daemon-client", daemon=True).start()

    def _greet(self, sock: socket.socket) -> tuple[dict[str, Any] | None, bytes]:
        """The client's greeting line (None: refused, answered already) and the bytes after it."""
        sock.settimeout(GREETING_TIMEOUT_S)
        data = b""
        try:
            while b"\n" not in data and len(data) <= MAX_GREETING_BYTES:
                chunk = sock.recv(MAX_GREETING_BYTES)
                if not chunk:
                    return None, b""
                data += chunk
                if data.startswith(_HTTP_METHODS):
                    break
        except OSError:
            return None, b""
        if data.startswith(_HTTP_METHODS):
            # A browser page (or anything speaking HTTP): never a client. Its Host header cannot
            # make it one either, so a DNS-rebound page gets the same answer.
            with contextlib.suppress(OSError):
                sock.sendall(b"HTTP/1.1 403 Forbidden\r\nContent-Length: 0\r\nConnection: close\r\n\r\n")
            return None, b""
        line, _, rest = data.partition(b"\n")
        try:
            hello = json.loads(line)
        except ValueError:
            hello = None
        if not isinstance(hello, dict) or hello.get("htetro") != GREETING_VERSION:
            self._refuse(sock, "not an htetro daemon client greeting")
            return None, b""
        if self.token is not None:
            given = hello.get("token")
            if not isinstance(given, str) or not hmac.compare_digest(given.encode(), self.token.encode()):
                self._refuse(sock, "wrong or missing token (give ?token= in the URL or $HTETRO_TOKEN)")
                return None, b""
        return hello, rest

    def _refuse(self, sock: socket.socket, why: str) -> None:
        with contextlib.suppress(OSError):
            sock.sendall(json.dumps({"ok": False, "error": why}).encode() + b"\n")
        self.log(f"refused a connection: {why}")

    def _serve_logged(self, sock: socket.socket, address: str) -> None:
        try:
            self._serve(sock, address)
        except Exception:
            # A bug in serving one client ends that client (logged with the traceback), not the daemon.
            import traceback

            self.log(f"serving {address} failed; it is disconnected:\n{traceback.format_exc().rstrip()}")
            with contextlib.suppress(OSError):
                sock.close()
            for c in self.clients():
                if c.address == address:
                    self._drop(c, "dropped after the failure above")

    def _serve(self, sock: socket.socket, address: str) -> None:
        with sock:
            hello, rest = self._greet(sock)
            if hello is None:
                return
            client = Client(next(self._numbers), str(hello.get("client") or "?")[:64], sock, address)
            sock.settimeout(None)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # frames go out as they come
            try:
                sock.sendall(json.dumps({"ok": True, "client": client.number}).encode() + b"\n")
            except OSError:
                return
            writer = threading.Thread(target=client.writer, name="htetro-daemon-writer", daemon=True)
            writer.start()
            with self._clients_lock:
                self._clients.append(client)
            self.log(f"{client} connected")
            decoder = FrameDecoder()
            data = rest
            try:
                while not client.gone.is_set():
                    for seq, mid, payload in decoder.feed(data):
                        client.last_seen = time.monotonic()
                        self._on_frame(client, seq, mid, payload)
                    data = sock.recv(4096)
                    if not data:
                        break
            except OSError:
                pass
            self._drop(client, "disconnected")
            writer.join(timeout=1.0)

    def _drop(self, client: Client, why: str) -> None:
        with self._clients_lock:
            if client not in self._clients:
                return
            self._clients.remove(client)
        client.gone.set()
        with contextlib.suppress(queue.Full):
            client.out.put_nowait(None)
        with contextlib.suppress(OSError):
            client.sock.shutdown(socket.SHUT_RDWR)
        self.log(f"{client} {why}")
        if self._owner is client:
            self._stop_owners_motion(client, "its client is gone")

    # ------------------------------------------------------------------------------- frames

    def _on_frame(self, client: Client, seq: int, mid: int, payload: bytes) -> None:
        try:
            msg = p.decode_payload(mid, payload)
        except p.ProtocolError:
            reason = p.NackReason.UNKNOWN_MESSAGE if mid not in p.MESSAGES else p.NackReason.BAD_LENGTH
            if mid == p.EstopUrgent.ID:  # obeyed even when malformed, as the firmware does
                self._urgent(client, seq, p.EstopUrgent())
            client.send(p.Nack(re_seq=seq, msg_id=mid, reason=reason))
            return
        if msg.KIND != "command" and msg.KIND != "query":
            client.send(p.Nack(re_seq=seq, msg_id=mid, reason=p.NackReason.NOT_A_COMMAND))
            return
        if isinstance(msg, p.EstopUrgent | p.StopUrgent):
            self._urgent(client, seq, msg)
            return
        if isinstance(msg, p.HelloReq):
            client.mismatch = msg.protocol_hash != p.PROTOCOL_HASH
            client.period = 0  # each session subscribes afresh, as on the firmware
            hello = self._hello or self._fresh_hello()
            latest = self.robot.latest()
            state = p.RobotState[latest.state] if latest is not None else hello.state
            client.send(dataclasses.replace(hello, re_seq=seq, state=state))
            return
        if client.mismatch:
            client.send(p.Nack(re_seq=seq, msg_id=mid, reason=p.NackReason.PROTOCOL_MISMATCH))
            return
        if isinstance(msg, p.HostHeartbeat):
            client.send(p.Ack(re_seq=seq, msg_id=mid))  # the daemon keeps the firmware fed itself
            return
        if isinstance(msg, p.TelemetrySubscribe):
            client.period, client.cycles = msg.period_cycles, 0
            client.send(p.Ack(re_seq=seq, msg_id=mid))
            return
        if client.last_command == (seq, mid):  # the client's retransmission
            if client.last_answer is not None:
                client.send(client.last_answer)
            return  # still queued or running: its answer comes once
        client.last_command, client.last_answer = (seq, mid), None
        priority = 0 if msg.NAME in _FIRST else 1
        self._jobs.put(_Job(priority, next(self._order), client, seq, msg))

    def _urgent(self, client: Client, seq: int, msg: p.Message) -> None:
        self.log(f"{client}: {msg.NAME}")
        try:
            self.link.urgent(msg)
        except NackError as exc:
            client.send(p.Nack(re_seq=seq, msg_id=msg.ID, reason=exc.reason_code, detail=exc.detail))
            return
        except HtetroError as exc:
            self.log(f"{client}: {msg.NAME} failed: {exc}")
            return
        client.send(p.Ack(re_seq=seq, msg_id=msg.ID))
        self._announce(client, msg)
        if self._owner is client or isinstance(msg, p.EstopUrgent):
            self._owner = None

    def _run_jobs(self) -> None:
        while not self._closed.is_set():
            try:
                job = self._jobs.get(timeout=0.2)
            except queue.Empty:
                continue
            if job.client.gone.is_set():
                continue
            self._run(job)

    def _run(self, job: _Job) -> None:
        client, seq, msg = job.client, job.seq, job.msg
        answer: p.Message
        try:
            if isinstance(msg, p.ParamSet) and msg.index == self._host_timeout_index:
                reply = self._set_host_timeout(msg)
            else:
                reply = self.link.request(msg)
            answer = dataclasses.replace(reply, re_seq=seq)  # type: ignore[type-var]
        except NackError as exc:
            answer = p.Nack(re_seq=seq, msg_id=msg.ID, reason=exc.reason_code, detail=exc.detail)
        except RequestAborted:
            answer = p.Nack(re_seq=seq, msg_id=msg.ID, reason=p.NackReason.ABORTED)
        except LinkTimeout as exc:
            self.log(f"{client}: {msg.NAME}: {exc}")
            client.last_command = None  # its next retransmission tries again
            return
        except HtetroError as exc:
            self.log(f"{client}: {msg.NAME} failed: {exc}")
            return
        if client.last_command == (seq, msg.ID):
            client.last_answer = answer
        client.send(answer)
        if msg.NAME in _LOGGED:
            ok = isinstance(answer, p.Ack | p.ParamValue)
            self.log(f"{client}: {msg.NAME} -> {answer.NAME}"
                     + ("" if ok else f" {p.describe('NackReason', getattr(answer, 'reason', 0))}"))
            if ok:
                self._announce(client, msg)
        if msg.NAME in _MOTION and isinstance(answer, p.Ack):
            self._owner = client
        elif msg.NAME in _FIRST:
            self._owner = None

    def _set_host_timeout(self, msg: p.ParamSet) -> p.Message:
        """Through the daemon's own Robot, so its keepalive follows the new timeout."""
        value = self.robot.params.set(_HOST_TIMEOUT, msg.value)
        self._host_timeout_s = float(value) / 1000.0
        spec = self.robot.params.info(_HOST_TIMEOUT)
        return p.ParamValue(index=msg.index, type=p.ParamType[spec.type], value=float(value))

    def _announce(self, client: Client, msg: p.Message) -> None:
        latest = self.robot.latest()
        event = p.Event(time_us=latest.raw.time_us if latest is not None and latest.raw is not None else 0,
                        code=p.EventCode.CLIENT_COMMAND, level=p.EventLevel.INFO,
                        arg0=client.number, arg1=msg.ID)
        for c in self.clients():
            c.send(event)

    # ----------------------------------------------------------------------------- reports

    def _fan_out(self, msg: p.Message) -> None:
        """On the link's reader thread: queue each report for the clients, never wait."""
        if isinstance(msg, p.Hello):  # the firmware restarted: everyone should know
            self._hello = None
        for c in self.clients():
            if isinstance(msg, p.Telemetry):
                if c.period == 0:
                    continue
                c.cycles += 1
                if c.cycles < c.period:
                    continue
                c.cycles = 0
            c.send(msg, droppable=True)

    def _fresh_hello(self) -> p.Hello:
        reply = self.link.request(p.HelloReq(protocol_hash=p.PROTOCOL_HASH))
        assert isinstance(reply, p.Hello)
        self.link.request(p.TelemetrySubscribe(period_cycles=1))  # a hello ends the subscription
        self._hello = reply
        return reply

    # ------------------------------------------------------------------------------ safety

    def _watch(self) -> None:
        while not self._closed.wait(WATCH_PERIOD_S):
            owner = self._owner
            if owner is None:
                continue
            silent = time.monotonic() - owner.last_seen
            if silent > self._host_timeout_s:
                self._stop_owners_motion(owner, f"its client has been silent {silent:.1f} s")

    def _stop_owners_motion(self, client: Client, why: str) -> None:
        """The firmware's host-timeout rule for the client that commanded the motion: the daemon
        keeps the firmware fed, so it must stop what a gone or silent client left running."""
        if self._owner is client:
            self._owner = None
        # Always stopped, not only when the last telemetry shows motion: that frame may predate the
        # client's last command (seen under load: IDLE in the latest frame, LOCOMOTING a cycle later),
        # and a stop of a robot at rest changes nothing.
        self.log(f"stopping the robot: {why} ({client} commanded the motion)")
        try:
            self.link.urgent(p.StopUrgent())
        except HtetroError as exc:
            self.log(f"the stop failed: {exc}; the firmware's host timeout is the fallback")
