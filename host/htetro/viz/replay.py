"""A recording (``monitor --mcap``, ``bridge --mcap``, ``demo --mcap``) played back into the dashboard:
``htetro dash --mcap FILE``. The frames are rebuilt from the recording's JSON topics (state, hinges,
wheels, buses: the same log time is one telemetry frame), so the ``mcap`` reader is all they need;
the events (``foxglove.Log``, protobuf) come along when ``mcap-protobuf-support`` is installed (the
``viz`` extra has it). The geometry is the one the recording names in its metadata.
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .scene import Geometry
from .topics import BUSES_TOPIC, EVENTS_TOPIC, HINGES_TOPIC, STATE_TOPIC, WHEELS_TOPIC

FRAME_TOPICS = (STATE_TOPIC, HINGES_TOPIC, WHEELS_TOPIC, BUSES_TOPIC)


class RecordingError(ValueError):
    """The file is not a recording of these topics (or not an MCAP file at all)."""


@dataclass(frozen=True)
class RecordedFrame:
    """A telemetry frame as a recording holds it: the fields the dashboard draws."""

    time_s: float
    cycle: int
    state: str
    faults: list[str]
    theta_deg: tuple[float, float, float]
    target_deg: tuple[float, float, float]
    wheel_cmd_qpps: tuple[int, ...]
    wheel_meas_qpps: tuple[int, ...]
    buses: dict[str, dict[str, int]]
    link: dict[str, int]
    overruns: int
    loop_last_us: int
    loop_max_us: int
    block1_twist_cmd: tuple[float, float, float]
    pose: tuple[float, float, float] | None
    odom_flags: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class Recording:
    path: Path
    metadata: dict[str, str]
    frames: list[tuple[int, RecordedFrame]]  # (log time ns, frame), in time order
    events: list[tuple[int, dict[str, Any]]] = field(default_factory=list)  # (log time ns, event)

    @property
    def geometry(self) -> Geometry:
        try:
            g = json.loads(self.metadata["geometry"])
            return Geometry(block_size_m=float(g["block_size_m"]),
                            hinge_sides=tuple(int(s) for s in g["hinge_sides"]))  # type: ignore[arg-type]
        except (KeyError, ValueError, TypeError):
            return Geometry()  # an older or foreign recording: the robot's nominal geometry

    @property
    def duration_s(self) -> float:
        return (self.frames[-1][0] - self.frames[0][0]) / 1e9 if self.frames else 0.0


def _frame(parts: dict[str, Any]) -> RecordedFrame:
    s, h, w, b = (parts[t] for t in FRAME_TOPICS)
    pose = s.get("pose")
    twist = s.get("block1_twist_cmd", {})
    return RecordedFrame(
        time_s=float(s["time_s"]), cycle=int(s["cycle"]), state=str(s["state"]), faults=list(s["faults"]),
        theta_deg=tuple(h["position_deg"]), target_deg=tuple(h["target_deg"]),  # type: ignore[arg-type]
        wheel_cmd_qpps=tuple(w["cmd_qpps"]), wheel_meas_qpps=tuple(w["meas_qpps"]),
        buses={"roboclaw": b["roboclaw"], "encoder": b["encoder"]}, link=dict(b["link"]),
        overruns=int(s.get("overruns", 0)), loop_last_us=int(s.get("loop_last_us", 0)),
        loop_max_us=int(s.get("loop_max_us", 0)),
        block1_twist_cmd=(float(twist.get("vx", 0.0)), float(twist.get("vy", 0.0)),
                          float(twist.get("omega", 0.0))),
        pose=None if pose is None else (float(pose["x"]), float(pose["y"]), float(pose["heading"])),
        odom_flags=list(s.get("odom_flags", [])),
    )


def read(path: str | Path) -> Recording:
    """Every telemetry frame of a recording."""
    try:
        from mcap.exceptions import McapError
        from mcap.reader import make_reader
    except ImportError as exc:
        raise ImportError(
            f"replaying a recording needs the mcap reader: pip install 'htetro[viz]' ({exc})") from exc
    p = Path(path)
    parts: dict[int, dict[str, Any]] = defaultdict(dict)
    try:
        with p.open("rb") as f:
            reader = make_reader(f)
            metadata: dict[str, str] = {}
            for m in reader.iter_metadata():
                if m.name == "htetro":
                    metadata = dict(m.metadata)
            decode_log = _log_decoder()
            events: list[tuple[int, dict[str, Any]]] = []
            wanted = [*FRAME_TOPICS, EVENTS_TOPIC] if decode_log is not None else list(FRAME_TOPICS)
            for schema, channel, msg in reader.iter_messages(topics=wanted, log_time_order=True):
                if channel.topic == EVENTS_TOPIC:
                    assert decode_log is not None
                    events.append((msg.log_time, decode_log(schema, channel.message_encoding, msg.data)))
                else:
                    parts[msg.log_time][channel.topic] = json.loads(msg.data)
    except (McapError, ValueError, EOFError) as exc:
        raise RecordingError(f"{p} is not a readable MCAP recording: {exc}") from exc
    try:
        frames = [(ns, _frame(parts[ns])) for ns in sorted(parts) if len(parts[ns]) == len(FRAME_TOPICS)]
    except (KeyError, TypeError, ValueError) as exc:
        raise RecordingError(f"{p}: a frame of the recording is not in the expected form ({exc!r})") from exc
    if not frames:
        raise RecordingError(f"{p} has no htetro telemetry ({', '.join(FRAME_TOPICS)})")
    return Recording(p, metadata, frames, events)


_LEVELS = {0: "INFO", 1: "INFO", 2: "INFO", 3: "WARNING", 4: "ERROR", 5: "ERROR"}  # foxglove.LogLevel


def _log_decoder() -> Any:
    """A decoder of the recording's foxglove.Log events into the dashboard's event form, or None
    without mcap-protobuf-support."""
    try:
        from mcap_protobuf.decoder import DecoderFactory
    except ImportError:
        return None
    factory = DecoderFactory()

    def decode(schema: Any, encoding: str, data: bytes) -> dict[str, Any]:
        decoder = factory.decoder_for(encoding, schema)
        if decoder is None:
            return {"source": "recording", "level": "WARNING", "code": "event", "text": "(not decodable)"}
        log = decoder(data)
        source = "firmware" if log.name == "htetro.firmware" else "host"
        code, _, text = log.message.partition(": ")
        return {"source": source, "level": _LEVELS.get(log.level, "INFO"), "code": code, "text": text}

    return decode


def paced(recording: Recording, speed: float = 1.0) -> Iterator[tuple[float, RecordedFrame | dict[str, Any]]]:
    """(seconds from the start to wait for, a frame or an event), at ``speed`` times the recorded
    pace, frames and events in their recorded order."""
    t0 = recording.frames[0][0]
    items: list[tuple[int, int, RecordedFrame | dict[str, Any]]] = [(ns, 1, f) for ns, f in recording.frames]
    items += [(ns, 0, e) for ns, e in recording.events]
    for ns, _, item in sorted(items, key=lambda i: (i[0], i[1])):
        yield max(0, ns - t0) / 1e9 / speed, item
