"""MCAP recordings (``htetro demo --mcap``, ``htetro monitor --mcap``), read back with the ``mcap``
reader and decoded (JSON and Foxglove's protobuf schemas): topics, schemas, counts, and that what
they say is the robot's: block transforms are the kinematic core's poses for the recorded angles,
the path is where the firmware's odometry took block 1, and the twin's truth is beside it."""

from __future__ import annotations

import json
import math
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from _support import import_or_skip, require, sim_available
from htetro import native

import_or_skip("foxglove", "foxglove-sdk (the [viz] extra) is not installed")
reader_mod = import_or_skip("mcap.reader", "the mcap reader is not installed")
decoder_mod = import_or_skip("mcap_protobuf.decoder", "mcap-protobuf-support is not installed")

from htetro.cli import main  # noqa: E402
from htetro.sim import demo  # noqa: E402
from htetro.viz import record, topics  # noqa: E402

needs_sim = require(sim_available(), "the simulated robot cannot start (native library not built)")

JSON_SCHEMAS = {topics.STATE_TOPIC: "htetro.State", topics.HINGES_TOPIC: "htetro.HingeStates",
                topics.WHEELS_TOPIC: "htetro.WheelSpeeds", topics.BUSES_TOPIC: "htetro.BusStats"}
PROTO_SCHEMAS = {topics.TF_TOPIC: "foxglove.FrameTransforms", topics.SCENE_TOPIC: "foxglove.SceneUpdate",
                 topics.POSE_TOPIC: "foxglove.PoseInFrame", topics.PATH_TOPIC: "foxglove.PosesInFrame",
                 topics.EVENTS_TOPIC: "foxglove.Log"}
PER_FRAME = (topics.STATE_TOPIC, topics.HINGES_TOPIC, topics.WHEELS_TOPIC, topics.BUSES_TOPIC,
             topics.TF_TOPIC, topics.POSE_TOPIC)


class Recording:
    """Every message of an MCAP file, decoded, by topic, in log-time order."""

    def __init__(self, path: Path) -> None:
        decoders = decoder_mod.DecoderFactory()
        self.messages: dict[str, list[tuple[int, Any]]] = defaultdict(list)
        with path.open("rb") as f:
            reader = reader_mod.make_reader(f)
            summary = reader.get_summary()
            assert summary is not None and summary.statistics is not None
            self.counts = {summary.channels[cid].topic: n
                           for cid, n in summary.statistics.channel_message_counts.items()}
            schemas = summary.schemas
            self.schemas = {c.topic: (schemas[c.schema_id].name, schemas[c.schema_id].encoding,
                                      c.message_encoding) for c in summary.channels.values()}
            self.metadata = {m.name: m.metadata for m in reader.iter_metadata()}
            for schema, channel, msg in reader.iter_messages(log_time_order=True):
                if channel.message_encoding == "json":
                    value: Any = json.loads(msg.data)
                else:
                    value = decoders.decoder_for(channel.message_encoding, schema)(msg.data)
                self.messages[channel.topic].append((msg.log_time, value))

    def at(self, topic: str) -> dict[int, Any]:
        return dict(self.messages[topic])


def check_schemas(rec: Recording) -> None:
    for topic, name in JSON_SCHEMAS.items():
        assert rec.schemas[topic] == (name, "jsonschema", "json")
    for topic, name in PROTO_SCHEMAS.items():
        if topic in rec.schemas:
            assert rec.schemas[topic] == (name, "protobuf", "protobuf")


def check_frames_match_the_core(rec: Recording, block_size_m: float, sides: tuple[int, int, int]) -> int:
    """Every frame's transforms and scene against native.block_poses of its own hinge angles."""
    n = rec.counts[topics.STATE_TOPIC]
    assert n > 0
    assert all(rec.counts[t] == n for t in PER_FRAME), rec.counts
    hinges, poses = rec.at(topics.HINGES_TOPIC), rec.at(topics.POSE_TOPIC)
    scenes = rec.messages[topics.SCENE_TOPIC]
    assert len(hinges) == n  # one log time per frame
    for ns, tf in rec.messages[topics.TF_TOPIC]:
        h = hinges[ns]
        assert h["name"] == ["hinge1", "hinge2", "hinge3"] and len(h["position"]) == 3
        drawn = np.clip(h["position"], 0.0, math.pi)
        core = native.block_poses(drawn, block_size_m=block_size_m, hinge_sides=sides)
        by_child = {t.child_frame_id: t for t in tf.transforms}
        assert set(by_child) == {"block1", "block2", "block3", "block4"}
        assert by_child["block1"].parent_frame_id == "odom"
        for k in (2, 3, 4):
            t = by_child[f"block{k}"]
            assert t.parent_frame_id == "block1"
            assert (t.translation.x, t.translation.y) == pytest.approx(tuple(core[k - 1][:2]), abs=1e-6)
            heading = 2 * math.atan2(t.rotation.z, t.rotation.w)
            assert math.remainder(heading - float(core[k - 1][2]), 2 * math.pi) == pytest.approx(0, abs=1e-6)
        p = poses[ns].pose.position
        odom = by_child["block1"].translation
        assert (p.x, p.y) == pytest.approx((odom.x, odom.y))
    blocks = [e for _, s in scenes for e in s.entities if e.id.startswith("block")]
    assert len(blocks) == 4 * n
    assert all(e.frame_id == e.id and e.cubes[0].size.x == pytest.approx(block_size_m) for e in blocks)
    return n


SCENARIO = {"name": "bend then drive", "start_deg": [0, 90, 0], "shape_deg": [0, 90, 30],
            "motion": {"v": 0.05, "phi": 0.0, "omega": 0.0, "duration_s": 4.0}}


@pytest.fixture(scope="module")
def demo_recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """``htetro demo --mcap`` of one scenario: bend a hinge, then drive straight for 4 s."""
    if not sim_available():
        pytest.skip("the simulated robot cannot start")  # strict mode turns this into a failure
    tmp = tmp_path_factory.mktemp("demo")
    scenarios = tmp / "cases.json"
    scenarios.write_text(json.dumps([SCENARIO]))
    out = tmp / "rec"
    assert demo.main(["--out", str(tmp / "demo"), "--scenarios", str(scenarios), "--no-plots",
                      "--mcap", str(out)], recorder=record.record_case) == 0
    files = sorted(out.iterdir())
    assert [f.name for f in files] == ["01-bend-then-drive.mcap"]
    return files[0]


@needs_sim
def test_demo_records_each_scenario_with_the_bridges_topics_and_the_plants_truth(
        demo_recording: Path) -> None:
    rec = Recording(demo_recording)

    assert set(rec.counts) == set(topics.ALL_TOPICS) | {record.TRUTH_POSE_TOPIC, record.TRUTH_HINGES_TOPIC,
                                                        record.TRUTH_TF_TOPIC}
    check_schemas(rec)
    assert rec.schemas[record.TRUTH_POSE_TOPIC][0] == "foxglove.PoseInFrame"
    n = check_frames_match_the_core(rec, 0.25, (-1, 1, 1))
    # no frame lost: one per third control cycle (the demo's subscription) over the firmware's time
    fw = [m["time_s"] for _, m in rec.messages[topics.STATE_TOPIC]]
    assert n == pytest.approx((fw[-1] - fw[0]) / (3 * 0.066) + 1, abs=2)
    assert fw[-1] - fw[0] > 4.0  # the 4 s drive at least
    assert json.loads(rec.metadata["htetro"]["geometry"]) == {"block_size_m": 0.25, "hinge_sides": [-1, 1, 1]}
    assert rec.metadata["htetro"]["scenario"] == "bend then drive"

    events = [m.message for _, m in rec.messages[topics.EVENTS_TOPIC]]
    assert any(e.startswith("SETTLED") for e in events)
    assert any("LOCOMOTING -> IDLE" in e for e in events)
    states = [m["state"] for _, m in rec.messages[topics.STATE_TOPIC]]
    assert "RECONFIGURING" in states and "LOCOMOTING" in states and states[-1] == "IDLE"

    # The shape asked for and reached, by the firmware's encoders and by the plant (moving, the
    # firmware holds the shape it has, so the target becomes the measured one).
    hinge_msgs = [m for _, m in rec.messages[topics.HINGES_TOPIC]]
    assert any(m["target_deg"] == pytest.approx([0, 90, 30], abs=1e-3) for m in hinge_msgs)
    last_hinges = hinge_msgs[-1]
    assert last_hinges["position_deg"] == pytest.approx([0, 90, 30], abs=2.0)
    truth_deg = rec.messages[record.TRUTH_HINGES_TOPIC][-1][1]["position_deg"]
    assert truth_deg == pytest.approx(last_hinges["position_deg"], abs=1.5)

    # 4 s at 0.05 m/s along block 1's x: the path and the odometry pose went ~0.2 m, as the plant did.
    path = rec.messages[topics.PATH_TOPIC][-1][1].poses
    xs = [p.position.x for p in path]
    assert max(xs) - min(xs) == pytest.approx(0.2, abs=0.03)
    pose = rec.messages[topics.POSE_TOPIC][-1][1].pose.position
    truth = rec.messages[record.TRUTH_POSE_TOPIC][-1][1].pose.position
    assert math.hypot(pose.x - truth.x, pose.y - truth.y) < 0.03
    for topic in (topics.STATE_TOPIC, record.TRUTH_POSE_TOPIC):
        times = [ns for ns, _ in rec.messages[topic]]
        assert times == sorted(times) and times[-1] < 20e9  # simulated time, not the wall clock


@needs_sim
def test_demo_records_each_controller_in_its_own_folder(tmp_path: Path) -> None:
    scenarios = tmp_path / "cases.json"
    scenarios.write_text(json.dumps([{**SCENARIO, "motion": None, "shape_deg": [0, 90, 10]}]))
    out = tmp_path / "rec"
    assert demo.main(["--out", str(tmp_path / "demo"), "--scenarios", str(scenarios), "--no-plots",
                      "--controller", "both", "--jobs", "1", "--mcap", str(out)],
                     recorder=record.record_case) == 0
    found = sorted(str(p.relative_to(out)) for p in out.rglob("*.mcap"))
    assert found == ["fast/01-bend-then-drive.mcap", "paper/01-bend-then-drive.mcap"]
    for name in found:
        assert Recording(out / name).counts[topics.STATE_TOPIC] > 10


@needs_sim
def test_demo_mcap_into_something_that_is_not_a_folder_is_a_clear_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    scenarios = tmp_path / "cases.json"
    scenarios.write_text(json.dumps([{**SCENARIO, "motion": None, "shape_deg": [0, 90, 2]}]))
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    code = demo.main(["--out", str(tmp_path / "demo"), "--scenarios", str(scenarios), "--no-plots",
                      "--mcap", str(blocker)], recorder=record.record_case)
    assert code == 2
    assert f"cannot record to {blocker}" in capsys.readouterr().err


@needs_sim
def test_monitor_records_a_live_robot(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "live.mcap"
    assert main(["--port", "sim", "--sim-speed", "5", "monitor", "--for", "1.5", "--quiet",
                 "--mcap", str(path)]) == 0
    err = capsys.readouterr().err
    rec = Recording(path)
    check_schemas(rec)
    n = check_frames_match_the_core(rec, 0.25, (-1, 1, 1))
    assert f"monitor: {n} frames recorded to {path}" in err
    assert n >= 30  # 1.5 s at 5x is ~110 frames; a loaded machine delivers fewer
    state = rec.messages[topics.STATE_TOPIC][-1][1]
    assert state["state"] == "IDLE" and isinstance(state["faults"], list)
    assert rec.metadata["htetro"]["port"] == "sim"
    times = [ns for ns, _ in rec.messages[topics.STATE_TOPIC]]
    assert times[0] > 1.5e18  # the wall clock: a live recording is dated


@needs_sim
def test_monitor_mcap_to_an_unwritable_place_is_one_line(tmp_path: Path,
                                                         capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "no" / "such" / "dir" / "x.mcap"
    assert main(["--port", "sim", "monitor", "--for", "1", "--quiet", "--mcap", str(path)]) == 1
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert lines[-1].startswith("htetro: error: cannot write the recording") and str(path) in lines[-1]
    assert not any("Traceback" in ln for ln in lines)


@needs_sim
def test_the_dashboard_plays_a_recording_back(demo_recording: Path) -> None:
    from urllib.request import ProxyHandler, Request, build_opener

    from htetro.viz import replay
    from htetro.viz.dash import Dashboard
    from htetro.viz.scene import Tracker

    recording = replay.read(demo_recording)
    rec = Recording(demo_recording)
    assert len(recording.frames) == rec.counts[topics.STATE_TOPIC]
    assert recording.geometry.hinge_sides == (-1, 1, 1)
    dash = Dashboard(None, "127.0.0.1", 0, tracker=Tracker(recording.geometry),
                     info={**recording.metadata, "recording": demo_recording.name, "speed": 100.0})
    opener = build_opener(ProxyHandler({}))
    try:
        assert dash.play(recording, speed=100.0) == len(recording.frames)
        with opener.open(dash.url + "state", timeout=10) as r:
            frame = json.loads(r.read())
        with opener.open(dash.url + "info", timeout=10) as r:
            info = json.loads(r.read())
        req = Request(dash.url + "command", data=b'{"command": "estop"}',
                      headers={"Content-Type": "application/json"})
        try:
            opener.open(req, timeout=10)
            raise AssertionError("a recording took a command")
        except OSError as exc:  # HTTPError
            assert getattr(exc, "code", None) == 409
            assert "no robot to command" in json.loads(exc.read())["error"]  # type: ignore[attr-defined]
    finally:
        dash.close()
    last_state = rec.messages[topics.STATE_TOPIC][-1][1]
    last_hinges = rec.messages[topics.HINGES_TOPIC][-1][1]
    assert frame["state"] == last_state["state"] and frame["cycle"] == last_state["cycle"]
    assert frame["theta_deg"] == pytest.approx(last_hinges["position_deg"], abs=1e-3)
    pose = rec.messages[topics.POSE_TOPIC][-1][1].pose.position
    assert frame["shown_pose"][:2] == pytest.approx([pose.x, pose.y], abs=1e-4)
    assert info["recording"] == demo_recording.name and info["scenario"] == "bend then drive"
    # the recorded events came along, in order with the frames
    texts = [f"{e['code']}: {e['text']}" for _, e in dash.hub.events]
    assert any(t.startswith("STATE_CHANGED: LOCOMOTING -> IDLE") for t in texts)
    assert texts[-1] == "recording: played to the end"
    assert dash.tracker.path.count > 10  # the drive drew a path


@pytest.mark.parametrize("content, why", [(b"not an mcap file", "not a readable MCAP recording"),
                                          (None, "has no htetro telemetry")])
def test_dash_refuses_a_file_that_is_not_a_recording(tmp_path: Path, content: bytes | None, why: str,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "x.mcap"
    if content is None:  # a valid MCAP file without our topics
        from foxglove import Channel, Context, open_mcap

        ctx = Context()
        with open_mcap(path, context=ctx):
            Channel("/other", context=ctx).log({"a": 1})
    else:
        path.write_bytes(content)
    assert main(["dash", "--mcap", str(path), "--listen", "127.0.0.1:0"]) == 1
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("htetro: error: ") and why in lines[0]


def _frame(k: int, x: float) -> Any:
    from htetro.viz.replay import RecordedFrame

    return RecordedFrame(
        time_s=k * 0.066, cycle=k, state="LOCOMOTING", faults=[], theta_deg=(10.0, 20.0, 30.0),
        target_deg=(10.0, 20.0, 30.0), wheel_cmd_qpps=(0,) * 16, wheel_meas_qpps=(0,) * 16,
        buses={"roboclaw": {"transactions": k, "crc_errors": 0, "timeouts": 0},
               "encoder": {"transactions": k, "crc_errors": 0, "timeouts": 0}},
        link={"rx_frames": k}, overruns=0, loop_last_us=0, loop_max_us=0,
        block1_twist_cmd=(0.05, 0.0, 0.0), pose=(x, 0.0, 0.0), odom_flags=["VALID"])


def test_a_long_path_is_published_thinned_with_its_newest_point(tmp_path: Path) -> None:
    from htetro.viz.scene import Path as Trail
    from htetro.viz.scene import Tracker

    path = tmp_path / "long.mcap"
    n = 4000
    with record.Recorder(path, Tracker(path=Trail(min_step_m=0.001, max_points=10_000))) as rec:
        for k in range(n):  # 4 m in 1 mm steps: 4000 path points
            rec.telemetry(_frame(k, 0.001 * k), k * 66_000_000)
    decoded = Recording(path)
    ns, newest = decoded.messages[topics.PATH_TOPIC][-1]
    last = newest.poses
    assert 500 < len(last) <= topics.PATH_PUBLISH_MAX_POINTS
    assert ns > (n - 10) * 66_000_000
    # the newest point is where block 1 was when the path was published
    assert last[-1].position.x == pytest.approx(decoded.at(topics.POSE_TOPIC)[ns].pose.position.x)
    assert last[0].position.x == pytest.approx(0.0)
    xs = [p.position.x for p in last]
    assert xs == sorted(xs)
    # about twice a second of the recording's time (the first frame 0.5 s on), not once a frame
    assert n * 0.066 / 0.6 <= len(decoded.messages[topics.PATH_TOPIC]) <= n * 0.066 / 0.5
