"""Telemetry and events as Foxglove topics: the one mapping the live bridge and the MCAP recorder use.

- ``/htetro/state`` (``htetro.State``, JSON): state, faults, block 1's odometry pose and flags,
  its commanded twist, loop timing;
- ``/htetro/hinges`` (``htetro.HingeStates``, JSON, JointState-style): name, position, velocity,
  effort, target (rad), and position, target and error in degrees;
- ``/htetro/wheels`` (``htetro.WheelSpeeds``, JSON): the 16 wheels' commanded and measured qpps;
- ``/htetro/buses`` (``htetro.BusStats``, JSON): Roboclaw and encoder bus transactions, CRC errors,
  timeouts; the host link's counters;
- ``/tf`` (``foxglove.FrameTransforms``): ``odom`` -> ``block1`` (odometry), ``block1`` ->
  ``block2..4`` (the kinematic core's block poses);
- ``/htetro/scene`` (``foxglove.SceneUpdate``): the four blocks (an entity each, in its own frame),
  the hinge points, block 1's path;
- ``/htetro/pose`` (``foxglove.PoseInFrame``) and ``/htetro/path`` (``foxglove.PosesInFrame``):
  block 1 and its path in ``odom``;
- ``/htetro/events`` (``foxglove.Log``): the firmware's events, and the commands views sent with
  their outcome.

Every message of one telemetry frame carries the same time (``log_time_ns``), so the 3D panel finds
the transforms that go with the scene.
"""

from __future__ import annotations

import math
from typing import Any

from .scene import BLOCK_NAMES, HINGE_NAMES, ODOM_FRAME, Placement, Tracker

try:
    from foxglove import Channel, Context
    from foxglove.channels import (
        FrameTransformsChannel,
        LogChannel,
        PoseInFrameChannel,
        PosesInFrameChannel,
        SceneUpdateChannel,
    )
    from foxglove.messages import (
        Color,
        CubePrimitive,
        FrameTransform,
        FrameTransforms,
        LinePrimitive,
        Log,
        LogLevel,
        Point3,
        Pose,
        PoseInFrame,
        PosesInFrame,
        Quaternion,
        SceneEntity,
        SceneUpdate,
        SpherePrimitive,
        TextPrimitive,
        Timestamp,
        Vector3,
    )
except ImportError as exc:  # the [viz] extra is not installed
    raise ImportError(f"the Foxglove views need foxglove-sdk: pip install 'htetro[viz]' ({exc})") from exc

STATE_TOPIC = "/htetro/state"
HINGES_TOPIC = "/htetro/hinges"
WHEELS_TOPIC = "/htetro/wheels"
BUSES_TOPIC = "/htetro/buses"
TF_TOPIC = "/tf"
SCENE_TOPIC = "/htetro/scene"
POSE_TOPIC = "/htetro/pose"
PATH_TOPIC = "/htetro/path"
EVENTS_TOPIC = "/htetro/events"
ALL_TOPICS = (STATE_TOPIC, HINGES_TOPIC, WHEELS_TOPIC, BUSES_TOPIC, TF_TOPIC, SCENE_TOPIC, POSE_TOPIC,
              PATH_TOPIC, EVENTS_TOPIC)

PATH_PUBLISH_PERIOD_NS = 500_000_000  # the path changes slowly; twice a second is plenty
PATH_PUBLISH_MAX_POINTS = 1000        # a longer path is thinned evenly (its last point kept) to publish
BLOCK_HEIGHT_M = 0.06
WHEEL_NAMES = [f"b{b}w{w}" for b in range(1, 5) for w in range(1, 5)]

# The block colours by state: what the robot is doing at a glance in the 3D panel.
_STATE_RGBA = {
    "BOOT": (0.6, 0.6, 0.6, 0.9),
    "IDLE": (0.25, 0.65, 0.35, 0.9),
    "RECONFIGURING": (0.2, 0.45, 0.9, 0.9),
    "LOCOMOTING": (0.1, 0.7, 0.8, 0.9),
    "FAULT": (0.9, 0.45, 0.1, 0.9),
    "ESTOP": (0.85, 0.1, 0.1, 0.9),
}

_NUM = {"type": "number"}
_INT = {"type": "integer"}
_STAMP = {"type": "object", "properties": {"sec": _INT, "nsec": _INT}}
_STRINGS = {"type": "array", "items": {"type": "string"}}


def _array(item: dict[str, Any], n: int | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {"type": "array", "items": item}
    if n is not None:
        out["minItems"] = out["maxItems"] = n
    return out


def _object(title: str, description: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "description": description, "type": "object", "properties": props}


_BUS = {"type": "object", "properties": {"transactions": _INT, "crc_errors": _INT, "timeouts": _INT}}

SCHEMAS: dict[str, dict[str, Any]] = {
    STATE_TOPIC: _object("htetro.State", "The firmware's state machine, faults and loop timing", {
        "timestamp": _STAMP, "time_s": _NUM, "cycle": _INT, "state": {"type": "string"},
        "faults": _STRINGS, "odom_flags": _STRINGS, "pose_valid": {"type": "boolean"},
        "pose": {"type": ["object", "null"], "properties": {"x": _NUM, "y": _NUM, "heading": _NUM}},
        "block1_twist_cmd": {"type": "object", "properties": {"vx": _NUM, "vy": _NUM, "omega": _NUM}},
        "loop_last_us": _INT, "loop_max_us": _INT, "overruns": _INT,
    }),
    HINGES_TOPIC: _object("htetro.HingeStates", "JointState-style: the three hinges, measured and target", {
        "header": {"type": "object", "properties": {"stamp": _STAMP, "frame_id": {"type": "string"}}},
        "name": _STRINGS, "position": _array(_NUM, 3), "velocity": _array(_NUM, 3), "effort": _array(_NUM),
        "target": _array(_NUM, 3), "position_deg": _array(_NUM, 3), "target_deg": _array(_NUM, 3),
        "error_deg": _array(_NUM, 3),
    }),
    WHEELS_TOPIC: _object("htetro.WheelSpeeds", "The 16 wheels, commanded and measured (encoder qpps)", {
        "timestamp": _STAMP, "name": _STRINGS, "cmd_qpps": _array(_INT, 16), "meas_qpps": _array(_INT, 16),
    }),
    BUSES_TOPIC: _object("htetro.BusStats", "Bus counters since boot", {
        "timestamp": _STAMP, "roboclaw": _BUS, "encoder": _BUS,
        "link": {"type": "object", "additionalProperties": _INT},
    }),
}


def _stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def _timestamp(ns: int) -> Timestamp:
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _yaw(heading: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(heading / 2), w=math.cos(heading / 2))


def _pose(x: float, y: float, heading: float, z: float = 0.0) -> Pose:
    return Pose(position=Vector3(x=x, y=y, z=z), orientation=_yaw(heading))


class Topics:
    """The channels of one view (a WebSocket server's or an MCAP file's context) and the mapping
    of each telemetry frame and event onto them."""

    def __init__(self, context: Context, tracker: Tracker | None = None) -> None:
        self.tracker = tracker if tracker is not None else Tracker()
        self.block_size_m = self.tracker.geometry.block_size_m
        self._json = {topic: Channel(topic, schema=schema, context=context)
                      for topic, schema in SCHEMAS.items()}
        self._tf = FrameTransformsChannel(TF_TOPIC, context=context)
        self._scene = SceneUpdateChannel(SCENE_TOPIC, context=context)
        self._pose = PoseInFrameChannel(POSE_TOPIC, context=context)
        self._path = PosesInFrameChannel(PATH_TOPIC, context=context)
        self._events = LogChannel(EVENTS_TOPIC, context=context)
        self._prev: tuple[float, tuple[float, ...]] | None = None  # (firmware s, theta rad)
        self._path_sent_count = -1
        self._path_sent_ns = -PATH_PUBLISH_PERIOD_NS
        self.frames = 0

    # ------------------------------------------------------------------------------- telemetry

    def telemetry(self, t: Any, log_time_ns: int) -> Placement:
        """Publish one telemetry frame (a :class:`htetro._robot.Telemetry`) at ``log_time_ns``."""
        placement = self.tracker.update(t.theta_deg, t.pose)
        self._publish_json(t, placement, log_time_ns)
        self._publish_frames(placement, log_time_ns)
        self._publish_scene(t.state, placement, log_time_ns)
        self._publish_path(log_time_ns)
        self.frames += 1
        return placement

    def _publish_json(self, t: Any, placement: Placement, ns: int) -> None:
        stamp = _stamp(ns)
        vx, vy, omega = t.block1_twist_cmd
        theta = [math.radians(a) for a in t.theta_deg]
        velocity = [0.0, 0.0, 0.0]
        if self._prev is not None and t.time_s > self._prev[0]:
            dt = t.time_s - self._prev[0]
            velocity = [(a - b) / dt for a, b in zip(theta, self._prev[1], strict=True)]
        self._prev = (t.time_s, tuple(theta))
        listened = {topic for topic, ch in self._json.items() if ch.has_sinks()}
        if STATE_TOPIC in listened:
            self._json[STATE_TOPIC].log({
                "timestamp": stamp, "time_s": t.time_s, "cycle": t.cycle, "state": t.state,
                "faults": list(t.faults), "odom_flags": list(t.odom_flags),
                "pose_valid": placement.pose_valid,
                "pose": None if t.pose is None else dict(zip(("x", "y", "heading"), t.pose, strict=True)),
                "block1_twist_cmd": {"vx": vx, "vy": vy, "omega": omega},
                "loop_last_us": t.loop_last_us, "loop_max_us": t.loop_max_us, "overruns": t.overruns,
            }, log_time=ns)
        if HINGES_TOPIC in listened:
            target = [math.radians(a) for a in t.target_deg]
            self._json[HINGES_TOPIC].log({
                "header": {"stamp": stamp, "frame_id": BLOCK_NAMES[0]}, "name": list(HINGE_NAMES),
                "position": theta, "velocity": velocity, "effort": [], "target": target,
                "position_deg": list(t.theta_deg), "target_deg": list(t.target_deg),
                "error_deg": [a - b for a, b in zip(t.theta_deg, t.target_deg, strict=True)],
            }, log_time=ns)
        if WHEELS_TOPIC in listened:
            self._json[WHEELS_TOPIC].log({
                "timestamp": stamp, "name": WHEEL_NAMES, "cmd_qpps": list(t.wheel_cmd_qpps),
                "meas_qpps": list(t.wheel_meas_qpps),
            }, log_time=ns)
        if BUSES_TOPIC in listened:
            self._json[BUSES_TOPIC].log({
                "timestamp": stamp, "roboclaw": t.buses["roboclaw"], "encoder": t.buses["encoder"],
                "link": dict(t.link),
            }, log_time=ns)

    def _publish_frames(self, placement: Placement, ns: int) -> None:
        if not (self._tf.has_sinks() or self._pose.has_sinks()):
            return
        ts = _timestamp(ns)
        x, y, heading = placement.block1_pose
        transforms = [FrameTransform(timestamp=ts, parent_frame_id=ODOM_FRAME, child_frame_id=BLOCK_NAMES[0],
                                     translation=Vector3(x=x, y=y, z=0.0), rotation=_yaw(heading))]
        for name, (bx, by, bh) in zip(BLOCK_NAMES[1:], placement.relative[1:], strict=True):
            transforms.append(FrameTransform(
                timestamp=ts, parent_frame_id=BLOCK_NAMES[0], child_frame_id=name,
                translation=Vector3(x=float(bx), y=float(by), z=0.0), rotation=_yaw(float(bh))))
        self._tf.log(FrameTransforms(transforms=transforms), log_time=ns)
        self._pose.log(PoseInFrame(timestamp=ts, frame_id=ODOM_FRAME, pose=_pose(x, y, heading)), log_time=ns)

    def _publish_scene(self, state: str, placement: Placement, ns: int) -> None:
        if not self._scene.has_sinks():
            return
        ts = _timestamp(ns)
        r, g, b, a = _STATE_RGBA.get(state, (0.5, 0.5, 0.5, 0.9))
        size = Vector3(x=self.block_size_m, y=self.block_size_m, z=BLOCK_HEIGHT_M)
        entities = []
        for i, name in enumerate(BLOCK_NAMES):
            entities.append(SceneEntity(
                timestamp=ts, frame_id=name, id=name, frame_locked=True,
                cubes=[CubePrimitive(pose=_pose(0.0, 0.0, 0.0, BLOCK_HEIGHT_M / 2), size=size,
                                     color=Color(r=r, g=g, b=b, a=a))],
                texts=[TextPrimitive(pose=_pose(0.0, 0.0, 0.0, BLOCK_HEIGHT_M + 0.02), billboard=True,
                                     font_size=14.0, scale_invariant=True, color=Color(r=1, g=1, b=1, a=1),
                                     text=str(i + 1))],
            ))
        dot = Vector3(x=0.03, y=0.03, z=0.03)
        entities.append(SceneEntity(
            timestamp=ts, frame_id=BLOCK_NAMES[0], id="hinges", frame_locked=True,
            spheres=[SpherePrimitive(pose=_pose(float(hx), float(hy), 0.0, BLOCK_HEIGHT_M + 0.015), size=dot,
                                     color=Color(r=1.0, g=0.85, b=0.1, a=1.0))
                     for hx, hy in placement.hinges],
        ))
        self._scene.log(SceneUpdate(entities=entities), log_time=ns)

    def _publish_path(self, ns: int) -> None:
        path = self.tracker.path
        if path.count == self._path_sent_count or ns - self._path_sent_ns < PATH_PUBLISH_PERIOD_NS:
            return
        if not (self._path.has_sinks() or self._scene.has_sinks()):
            return  # nobody listens: sent as soon as someone does
        self._path_sent_count, self._path_sent_ns = path.count, ns
        points = path.points()
        if len(points) > PATH_PUBLISH_MAX_POINTS:
            step = math.ceil(len(points) / PATH_PUBLISH_MAX_POINTS)
            points = points[::step] if (len(points) - 1) % step == 0 else [*points[::step], points[-1]]
        ts = _timestamp(ns)
        self._path.log(PosesInFrame(timestamp=ts, frame_id=ODOM_FRAME,
                                    poses=[_pose(x, y, 0.0) for x, y in points]), log_time=ns)
        line = LinePrimitive(thickness=0.01, points=[Point3(x=x, y=y, z=0.005) for x, y in points],
                             color=Color(r=1.0, g=0.55, b=0.0, a=1.0))
        self._scene.log(SceneUpdate(entities=[SceneEntity(timestamp=ts, frame_id=ODOM_FRAME, id="path",
                                                          lines=[line])]), log_time=ns)

    def resend_path(self) -> None:
        """Publish the path with the next frame even if it has not grown (a new subscriber)."""
        self._path_sent_count = -1

    # ---------------------------------------------------------------------------------- events

    def event(self, e: Any, log_time_ns: int) -> None:
        """Publish one firmware event (a :class:`htetro._robot.Event`)."""
        level = {"INFO": LogLevel.Info, "WARNING": LogLevel.Warning, "ERROR": LogLevel.Error}.get(
            e.level, LogLevel.Unknown)
        self._events.log(Log(timestamp=_timestamp(log_time_ns), level=level, name="htetro.firmware",
                             message=f"{e.code}: {e.summary()} (firmware t={e.time_s:.3f} s)"),
                         log_time=log_time_ns)

    def note(self, message: str, log_time_ns: int, *, error: bool = False) -> None:
        """Publish a host-side event (a command a view sent and its outcome)."""
        level = LogLevel.Warning if error else LogLevel.Info
        self._events.log(Log(timestamp=_timestamp(log_time_ns), level=level, name="htetro.host",
                             message=message), log_time=log_time_ns)
