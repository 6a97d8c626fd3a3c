"""``htetro bridge``: a WebSocket client speaking Foxglove's protocol subscribes to the bridge of a
simulated robot (the firmware's own code in the twin), decodes what it gets, and commands the robot
the two ways a Foxglove panel does (a service call, a message on a client channel)."""

from __future__ import annotations

import base64
import contextlib
import json
import re
import struct
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from _support import import_or_skip, require, sim_available
from htetro import native

import_or_skip("foxglove", "foxglove-sdk (the [viz] extra) is not installed")
ws_client = import_or_skip("websockets.sync.client", "the websockets client is not installed")
decoder_mod = import_or_skip("mcap_protobuf.decoder", "mcap-protobuf-support is not installed")
from mcap.records import Schema  # noqa: E402

from htetro.cli import main  # noqa: E402
from htetro.viz import topics  # noqa: E402
from htetro.viz.bridge import COMMAND_TOPIC, Bridge  # noqa: E402
from htetro.viz.scene import Geometry, Tracker  # noqa: E402

needs_sim = require(sim_available(), "the simulated robot cannot start (native library not built)")
SPEED = 10.0
SUBPROTOCOL = "foxglove.sdk.v1"
WAIT_S = 20.0  # generous: the machine may be busy; every wait ends as soon as its condition holds


class FoxgloveClient:
    """Just enough of the Foxglove WebSocket protocol for a test: channels and services as
    advertised, subscriptions, decoded messages, service calls, client channels, status."""

    def __init__(self, url: str) -> None:
        self._stack = contextlib.ExitStack()
        self.ws = self._stack.enter_context(
            ws_client.connect(url, subprotocols=[SUBPROTOCOL], proxy=None, open_timeout=10))
        self.channels: dict[str, dict[str, Any]] = {}
        self.services: dict[str, dict[str, Any]] = {}
        self.info: dict[str, Any] = {}
        self.items: list[tuple[str, Any]] = []  # everything received, in order
        self._cond = threading.Condition()
        self._subs: dict[int, str] = {}
        self._decoders: dict[str, Callable[[bytes], Any]] = {}
        self._factory = decoder_mod.DecoderFactory()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self) -> None:
        try:
            for m in self.ws:
                if isinstance(m, str):
                    msg = json.loads(m)
                    if msg["op"] == "serverInfo":
                        self.info = msg
                    elif msg["op"] == "advertise":
                        self.channels.update({c["topic"]: c for c in msg["channels"]})
                    elif msg["op"] == "advertiseServices":
                        self.services.update({s["name"]: s for s in msg["services"]})
                    self._put("text", msg)
                elif m[0] == 0x01:
                    sub_id, log_time = struct.unpack_from("<IQ", m, 1)
                    topic = self._subs[sub_id]
                    self._put("message", (topic, log_time, self._decode(topic, m[13:])))
                elif m[0] == 0x03:
                    _service, call_id, n = struct.unpack_from("<III", m, 1)
                    self._put("reply", (call_id, json.loads(m[13 + n:])))
        except Exception:  # the connection closed
            return

    def _put(self, kind: str, item: Any) -> None:
        with self._cond:
            self.items.append((kind, item))
            self._cond.notify_all()

    def mark(self) -> int:
        """Where "from now on" starts, for :meth:`wait`."""
        with self._cond:
            return len(self.items)

    def _decode(self, topic: str, data: bytes) -> Any:
        if topic not in self._decoders:
            c = self.channels[topic]
            if c["encoding"] == "json":
                self._decoders[topic] = json.loads
            else:
                schema = Schema(id=c["id"], name=c["schemaName"], encoding=c["schemaEncoding"],
                                data=base64.b64decode(c["schema"]))
                self._decoders[topic] = self._factory.decoder_for(c["encoding"], schema)
        return self._decoders[topic](data)

    def wait(self, what: str, done: Callable[[str, Any], bool], since: int = 0,
             timeout_s: float = WAIT_S) -> Any:
        """The first item received at or after ``since`` (see :meth:`mark`) for which
        ``done(kind, item)`` holds, waiting for it if need be."""
        deadline = time.monotonic() + timeout_s
        i = since
        with self._cond:
            while True:
                while i < len(self.items):
                    kind, item = self.items[i]
                    i += 1
                    if done(kind, item):
                        return item
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AssertionError(f"no {what} within {timeout_s:g} s")
                self._cond.wait(left)

    def until_advertised(self, names: set[str]) -> None:
        self.wait("advertisement", lambda *_: names <= set(self.channels) and bool(self.services))

    def subscribe(self, *names: str) -> None:
        subs = []
        for name in names:
            sub_id = len(self._subs) + 1
            self._subs[sub_id] = name
            subs.append({"id": sub_id, "channelId": self.channels[name]["id"]})
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def message(self, topic: str, pred: Callable[[Any], bool] = lambda m: True, since: int = 0) -> Any:
        return self.wait(f"{topic} message", lambda k, i: k == "message" and i[0] == topic and pred(i[2]),
                         since)[2]

    def call(self, service: str, request: dict[str, Any], call_id: int) -> tuple[bool, Any]:
        """(True, response) or (False, the failure message)."""
        enc = b"json"
        sid = self.services[service]["id"]
        since = self.mark()
        header = b"\x02" + struct.pack("<III", sid, call_id, len(enc)) + enc
        self.ws.send(header + json.dumps(request).encode())
        item = self.wait(f"answer to {service}", lambda k, i: (k == "reply" and i[0] == call_id) or (
            k == "text" and i.get("op") == "serviceCallFailure" and i.get("callId") == call_id), since)
        return (True, item[1]) if isinstance(item, tuple) else (False, item["message"])

    def publish(self, topic: str, payload: bytes, channel_id: int = 1, encoding: str = "json") -> None:
        self.ws.send(json.dumps({"op": "advertise", "channels": [
            {"id": channel_id, "topic": topic, "encoding": encoding, "schemaName": "htetro.Command"}]}))
        self.ws.send(b"\x01" + struct.pack("<I", channel_id) + payload)

    def close(self) -> None:
        self._stack.close()


@pytest.fixture
def bridge() -> Iterator[Bridge]:
    from htetro import Robot

    robot = Robot.connect("sim", speed=SPEED)
    # The keepalive runs on the wall clock and the failsafe on simulated time: room for a busy machine.
    robot.params["host_timeout_ms"] = 5000
    b = Bridge(robot, "127.0.0.1", 0, tracker=Tracker(Geometry.from_robot(robot)))
    runner = threading.Thread(target=b.run, daemon=True)
    runner.start()
    try:
        yield b
    finally:
        b.close()
        runner.join(timeout=5)
        robot.close()


@pytest.fixture
def client(bridge: Bridge) -> Iterator[FoxgloveClient]:
    c = FoxgloveClient(bridge.url)
    try:
        c.until_advertised(set(topics.ALL_TOPICS) - {topics.EVENTS_TOPIC, topics.PATH_TOPIC})
        yield c
    finally:
        c.close()


@needs_sim
def test_a_client_subscribes_and_gets_every_topic_decoded(client: FoxgloveClient) -> None:
    assert set(client.info["capabilities"]) >= {"clientPublish", "services"}
    assert {"/htetro/shape", "/htetro/move", "/htetro/stop", "/htetro/estop", "/htetro/clear"} <= set(
        client.services)
    for topic, name in {topics.STATE_TOPIC: "htetro.State", topics.TF_TOPIC: "foxglove.FrameTransforms",
                        topics.SCENE_TOPIC: "foxglove.SceneUpdate", topics.HINGES_TOPIC: "htetro.HingeStates",
                        topics.BUSES_TOPIC: "htetro.BusStats"}.items():
        assert client.channels[topic]["schemaName"] == name
    client.subscribe(topics.STATE_TOPIC, topics.HINGES_TOPIC, topics.WHEELS_TOPIC, topics.BUSES_TOPIC,
                     topics.TF_TOPIC, topics.SCENE_TOPIC, topics.POSE_TOPIC)
    state = client.message(topics.STATE_TOPIC)
    assert state["state"] == "IDLE" and isinstance(state["cycle"], int)
    buses = client.message(topics.BUSES_TOPIC, lambda m: m["roboclaw"]["transactions"] > 0)
    assert buses["roboclaw"]["crc_errors"] == 0 and "rx_frames" in buses["link"]
    wheels = client.message(topics.WHEELS_TOPIC)
    assert len(wheels["cmd_qpps"]) == len(wheels["meas_qpps"]) == 16
    hinges = client.message(topics.HINGES_TOPIC)
    tf = client.message(topics.TF_TOPIC)
    core = native.block_poses(np.clip(hinges["position"], 0, np.pi))
    block4 = next(t for t in tf.transforms if t.child_frame_id == "block4")
    # the start shape; both frames are of an idle robot, so their angles agree
    assert (block4.translation.x, block4.translation.y) == pytest.approx(tuple(core[3][:2]), abs=1e-3)
    scene = client.message(topics.SCENE_TOPIC, lambda m: any(e.id == "block1" for e in m.entities))
    assert {e.id for e in scene.entities} >= {"block1", "block2", "block3", "block4", "hinges"}
    pose = client.message(topics.POSE_TOPIC)
    assert pose.frame_id == "odom"


@needs_sim
def test_panel_commands_go_through_the_robots_checks(client: FoxgloveClient) -> None:
    client.subscribe(topics.STATE_TOPIC, topics.HINGES_TOPIC, topics.WHEELS_TOPIC, topics.EVENTS_TOPIC)
    before = client.message(topics.HINGES_TOPIC)

    ok, why = client.call("/htetro/shape", {"angles_deg": [180, 180, 180]}, 1)
    assert not ok and "COLLISION" in why
    ok, why = client.call("/htetro/shape", {"angles_deg": [35, 20]}, 2)
    assert not ok and "three hinge angles" in why
    ok, why = client.call("/htetro/move", {"v": 0.1, "phi": "north", "omega": 0}, 3)
    assert not ok and "'phi' must be a number" in why
    after = client.message(topics.HINGES_TOPIC)
    assert after["target_deg"] == before["target_deg"]  # refused: nothing changed

    since = client.mark()
    ok, answer = client.call("/htetro/shape", {"angles_deg": [35, 20, 90]}, 4)
    assert ok and answer == {"ok": True, "command": "shape", "angles_deg": [35.0, 20.0, 90.0]}
    moving = client.message(topics.HINGES_TOPIC, lambda m: m["target_deg"] == pytest.approx([35, 20, 90]),
                            since)
    client.message(topics.HINGES_TOPIC, lambda m: m["position_deg"][0] > moving["position_deg"][0] + 2, since)
    client.message(topics.STATE_TOPIC, lambda m: m["state"] == "RECONFIGURING", since)

    # The Publish panel's way: a JSON message on a client channel. E-stop is obeyed at once.
    since = client.mark()
    client.publish(COMMAND_TOPIC, json.dumps({"command": "estop"}).encode())
    client.message(topics.STATE_TOPIC, lambda m: m["state"] == "ESTOP", since)
    client.message(topics.WHEELS_TOPIC, lambda m: not any(m["cmd_qpps"]), since)
    log = client.message(topics.EVENTS_TOPIC, lambda m: m.message.startswith("command estop"), since)
    assert log.message == "command estop: ok" and log.name == "htetro.host"
    firmware = client.message(topics.EVENTS_TOPIC, lambda m: m.name == "htetro.firmware", since)
    assert "ESTOP" in firmware.message

    # A malformed message on the channel is refused to the app's problem list.
    since = client.mark()
    client.publish(COMMAND_TOPIC, b"{not json", channel_id=2)
    status = client.wait("status", lambda k, i: k == "text" and i.get("op") == "status", since)
    assert "not JSON" in status["message"] and status["level"] == 2  # error
    since = client.mark()
    client.publish(COMMAND_TOPIC, json.dumps({"command": "launch"}).encode(), channel_id=3)
    status = client.wait("status", lambda k, i: k == "text" and i.get("op") == "status", since)
    assert "unknown command 'launch'" in status["message"]
    since = client.mark()
    client.publish(COMMAND_TOPIC, json.dumps({"command": "stop", "pad": "x" * 5000}).encode(), channel_id=4)
    status = client.wait("status", lambda k, i: k == "text" and i.get("op") == "status", since)
    assert "at most 4096 bytes" in status["message"]


@needs_sim
def test_bridge_command_line_serves_and_records(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    reader_mod = import_or_skip("mcap.reader", "the mcap reader is not installed")
    rec = tmp_path / "bridge.mcap"
    code = main(["--json", "bridge", "--port", "sim", "--sim-speed", "5", "--listen", "127.0.0.1:0",
                 "--for", "0.5", "--mcap", str(rec)])
    captured = capsys.readouterr()
    assert code == 0, captured.err
    first = json.loads(captured.out.splitlines()[0])
    assert first["url"].startswith("ws://127.0.0.1:") and not first["url"].endswith(":0")
    assert topics.SCENE_TOPIC in first["topics"]
    published = int(re.search(r"bridge: (\d+) frames published", captured.err).group(1))  # type: ignore[union-attr]
    with rec.open("rb") as f:
        reader = reader_mod.make_reader(f)
        summary = reader.get_summary()
        counts = {summary.channels[c].topic: n for c, n in summary.statistics.channel_message_counts.items()}
        meta = {m.name: m.metadata for m in reader.iter_metadata()}
    assert counts[topics.STATE_TOPIC] == counts[topics.TF_TOPIC] == published > 0
    assert json.loads(meta["htetro"]["geometry"])["block_size_m"] == 0.25


@pytest.mark.parametrize("listen", ["8765", "127.0.0.1:", "127.0.0.1:99999", ":80"])
def test_a_bad_listen_address_is_one_line(listen: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_:
        main(["--port", "sim", "bridge", "--listen", listen])
    assert exit_.value.code == 2  # a usage error, before anything is opened
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("htetro bridge: error: argument --listen: ")
    assert f"{listen!r}: want HOST:PORT" in lines[0]


# ------------------------------------------------------------------------ who may use the bridge


def handshake(port: int, host: str = "127.0.0.1", origin: str | None = None, path: str = "/") -> bytes:
    """A WebSocket upgrade sent by hand (any Host, any Origin); the first line of the answer."""
    import socket

    lines = [f"GET {path} HTTP/1.1", f"Host: {host}", "Upgrade: websocket", "Connection: Upgrade",
             "Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==", "Sec-WebSocket-Version: 13",
             f"Sec-WebSocket-Protocol: {SUBPROTOCOL}"]
    if origin is not None:
        lines.append(f"Origin: {origin}")
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        answer = b""
        while b"\r\n" not in answer:
            chunk = s.recv(4096)
            if not chunk:
                break
            answer += chunk
    return answer.split(b"\r\n", 1)[0]


@needs_sim
def test_foreign_pages_and_rebound_hosts_cannot_open_the_bridge(bridge: Bridge) -> None:
    port = bridge.port
    assert handshake(port, f"127.0.0.1:{port}").startswith(b"HTTP/1.1 101")  # a program
    assert handshake(port, f"localhost:{port}", f"http://localhost:{port}").startswith(b"HTTP/1.1 101")
    assert handshake(port, f"127.0.0.1:{port}", "https://app.foxglove.dev").startswith(b"HTTP/1.1 101")
    assert handshake(port, "evil.example").startswith(b"HTTP/1.1 403")  # DNS rebinding
    for origin in ("http://127.0.0.1:3000", "http://evil.example", "null"):  # a page elsewhere
        assert handshake(port, f"127.0.0.1:{port}", origin).startswith(b"HTTP/1.1 403"), origin
    # and the WebSocket a browser opens for such a page is refused, not merely ignored
    with pytest.raises(Exception, match="403"):
        ws_client.connect(bridge.url, subprotocols=[SUBPROTOCOL], proxy=None, open_timeout=10,
                          origin="http://127.0.0.1:3000")


@needs_sim
def test_a_bridge_beyond_loopback_takes_only_clients_with_the_token() -> None:
    from htetro import Robot
    from htetro._access import Access

    token = "bridge-secret-0123456789"
    with Robot.connect("sim", speed=SPEED) as robot:
        robot.params["host_timeout_ms"] = 5000
        with Bridge(robot, "0.0.0.0", 0, access=Access("0.0.0.0", token=token)) as b:
            assert handshake(b.port, f"127.0.0.1:{b.port}").startswith(b"HTTP/1.1 401")
            assert handshake(b.port, f"127.0.0.1:{b.port}", path="/?token=nope").startswith(b"HTTP/1.1 401")
            c = FoxgloveClient(f"ws://127.0.0.1:{b.port}/?token={token}")
            try:
                c.wait("server info", lambda *_: bool(c.info))
            finally:
                c.close()


@needs_sim
def test_a_read_only_bridge_offers_no_commands_and_runs_none() -> None:
    from htetro import Robot

    with Robot.connect("sim", speed=SPEED) as robot:
        robot.params["host_timeout_ms"] = 5000
        with Bridge(robot, "127.0.0.1", 0, read_only=True) as b:
            runner = threading.Thread(target=b.run, kwargs={"duration_s": 5.0}, daemon=True)
            runner.start()
            c = FoxgloveClient(b.url)
            try:
                c.wait("advertisement", lambda *_: topics.STATE_TOPIC in c.channels)
                assert not c.services and "clientPublish" not in c.info["capabilities"]
                since = c.mark()
                c.publish(COMMAND_TOPIC, json.dumps({"command": "shape", "angles_deg": [40, 0, 0]}).encode())
                status = c.wait("status", lambda k, i: k == "text" and i.get("op") == "status", since)
                assert "does not support clientPublish" in status["message"]  # the SDK says no first
            finally:
                c.close()
                b.close()
                runner.join(5)
            assert robot.status().target_deg[0] == pytest.approx(0.0)


@needs_sim
def test_a_stop_discards_the_queued_moves_and_the_queue_is_bounded(client: FoxgloveClient,
                                                                   bridge: Bridge) -> None:
    from htetro.viz.bridge import COMMAND_QUEUE_DEPTH

    client.subscribe(topics.STATE_TOPIC, topics.WHEELS_TOPIC, topics.EVENTS_TOPIC)
    client.publish(COMMAND_TOPIC, b"", channel_id=1)  # advertise the channel once
    since = client.mark()
    move = json.dumps({"command": "move", "v": 0.02, "phi": 0, "omega": 0}).encode()
    frame = b"\x01" + struct.pack("<I", 1) + move
    for _ in range(2000):
        client.ws.send(frame)
    client.ws.send(b"\x01" + struct.pack("<I", 1) + json.dumps({"command": "stop"}).encode())
    client.wait("the queue full", lambda k, i: k == "text" and i.get("op") == "status"
                and f"{COMMAND_QUEUE_DEPTH} commands are waiting" in i["message"], since)
    client.message(topics.EVENTS_TOPIC, lambda m: m.message.startswith("command stop"), since)
    time.sleep(1.0)  # anything still queued would run now
    late = client.mark()
    wheels = client.message(topics.WHEELS_TOPIC, since=late)
    state = client.message(topics.STATE_TOPIC, since=late)
    assert state["state"] == "IDLE" and not any(wheels["cmd_qpps"])
    runs = [m for kind, (topic, _, m) in [(k, i) for k, i in client.items[late:] if k == "message"]
            if topic == topics.EVENTS_TOPIC and m.message.startswith("command move")]
    assert runs == []  # no queued move ran after the stop


class FlakyRobot:
    """A robot whose reset_pose fails with something that is not a refusal (a bug, a dead port)."""

    def __init__(self, robot: Any) -> None:
        self._robot = robot

    def __getattr__(self, name: str) -> Any:
        return getattr(self._robot, name)

    def reset_pose(self, *args: Any) -> None:
        raise RuntimeError("the pose went somewhere")


@needs_sim
def test_the_command_worker_survives_an_unexpected_error_and_says_so() -> None:
    from htetro import Robot

    with Robot.connect("sim", speed=SPEED) as robot:
        robot.params["host_timeout_ms"] = 5000
        with Bridge(FlakyRobot(robot), "127.0.0.1", 0) as b:
            c = FoxgloveClient(b.url)
            try:
                c.until_advertised({topics.STATE_TOPIC})
                since = c.mark()
                c.publish(COMMAND_TOPIC, json.dumps({"command": "reset_pose"}).encode())
                status = c.wait("status", lambda k, i: k == "text" and i.get("op") == "status", since)
                assert "RuntimeError: the pose went somewhere" in status["message"]
                c.publish(COMMAND_TOPIC, json.dumps({"command": "shape", "angles_deg": [40, 0, 0]}).encode(),
                          channel_id=2)
                deadline = time.monotonic() + WAIT_S
                while robot.status().target_deg[0] != pytest.approx(40.0):
                    assert time.monotonic() < deadline, "the shape after the failure never ran"
            finally:
                c.close()


@needs_sim
def test_the_bridge_goes_on_through_a_telemetry_gap() -> None:
    from htetro import Robot
    from htetro.errors import LinkTimeout

    class GappyRobot(FlakyRobot):
        gaps = 0

        def telemetry(self, timeout: float = 2.0, every: int = 1) -> Any:
            for n, t in enumerate(self._robot.telemetry(timeout=timeout, every=every), start=1):
                yield t
                if n == 5 and GappyRobot.gaps == 0:
                    GappyRobot.gaps += 1
                    time.sleep(timeout)
                    raise LinkTimeout(f"no telemetry within {timeout:g} s")

    with Robot.connect("sim", speed=SPEED) as robot:
        robot.params["host_timeout_ms"] = 5000
        with Bridge(GappyRobot(robot), "127.0.0.1", 0) as b:
            n = b.run(duration_s=2.5, gap_s=0.5)
    assert GappyRobot.gaps == 1 and n > 5


@needs_sim
def test_a_bridge_that_can_take_no_connection_ends_loudly() -> None:
    from htetro import Robot

    with Robot.connect("sim", speed=SPEED) as robot:
        robot.params["host_timeout_ms"] = 5000
        with Bridge(robot, "127.0.0.1", 0) as b:
            b.front._sock.close()  # the listening socket fails under the front (as no fds left would)
            with pytest.raises(OSError, match="stopped taking connections"):
                b.run(duration_s=60.0)  # ends long before: at its next frame
