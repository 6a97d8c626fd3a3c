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
