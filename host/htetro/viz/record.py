"""MCAP recordings of the Foxglove topics (:mod:`htetro.viz.topics`): ``htetro monitor --mcap FILE``
records a live robot, ``htetro demo --mcap DIR`` one file per scenario of the digital twin.

A twin recording also carries the plant's truth, for comparing with what the firmware believes:
``/htetro/truth/pose`` (block 1 in ``world``, the plant's frame), ``/htetro/truth/hinges`` and a
``world`` -> ``odom`` transform (odometry starts at the plant's start pose).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Any

from .scene import HINGE_NAMES, ODOM_FRAME, Tracker
from .topics import Topics

try:
    from foxglove import Channel, Context, open_mcap
    from foxglove.channels import FrameTransformsChannel, PoseInFrameChannel
    from foxglove.messages import (
        FrameTransform,
        FrameTransforms,
        Pose,
        PoseInFrame,
        Quaternion,
        Timestamp,
        Vector3,
    )
except ImportError as exc:  # pragma: no cover - topics.py raised already
    raise ImportError(f"MCAP recording needs foxglove-sdk: pip install 'htetro[viz]' ({exc})") from exc

WORLD_FRAME = "world"
TRUTH_POSE_TOPIC = "/htetro/truth/pose"
TRUTH_HINGES_TOPIC = "/htetro/truth/hinges"
TRUTH_TF_TOPIC = "/tf_static"
_TRUTH_HINGES_SCHEMA = {
    "title": "htetro.TrueHingeAngles", "description": "The plant's true hinge angles (twin only)",
    "type": "object", "properties": {
        "header": {"type": "object"}, "name": {"type": "array", "items": {"type": "string"}},
        "position": {"type": "array", "items": {"type": "number"}},
        "position_deg": {"type": "array", "items": {"type": "number"}},
    },
}


class RecordError(OSError):
    """The recording file could not be created or written."""


def _ts(ns: int) -> Timestamp:
    return Timestamp(ns // 1_000_000_000, ns % 1_000_000_000)


def _yaw(heading: float) -> Quaternion:
    return Quaternion(x=0.0, y=0.0, z=math.sin(heading / 2), w=math.cos(heading / 2))


class Recorder:
    """One MCAP file with the views' topics. Use as a context manager, or call :meth:`close`."""

    def __init__(self, path: str | Path, tracker: Tracker | None = None,
                 metadata: dict[str, str] | None = None) -> None:
        self.path = Path(path)
        self.context = Context()
        try:
            self._writer = open_mcap(self.path, allow_overwrite=True, context=self.context)
        except Exception as exc:  # the SDK raises its own error type for I/O failures
            raise RecordError(f"cannot write the recording {self.path}: {exc}") from exc
        self.topics = Topics(self.context, tracker)
        self._truth: tuple[Channel, PoseInFrameChannel, FrameTransformsChannel] | None = None
        self._writer.write_metadata("htetro", {
            "geometry": json.dumps(self.topics.tracker.geometry.to_dict()), **(metadata or {})})

    def telemetry(self, t: Any, log_time_ns: int | None = None) -> None:
        self.topics.telemetry(t, time.time_ns() if log_time_ns is None else log_time_ns)

    def event(self, e: Any, log_time_ns: int | None = None) -> None:
        self.topics.event(e, time.time_ns() if log_time_ns is None else log_time_ns)

    def truth(self, log_time_ns: int, pose: tuple[float, float, float], theta_rad: Any,
              start_pose: tuple[float, float, float]) -> None:
        """The plant's true state at ``log_time_ns`` (twin recordings)."""
        if self._truth is None:
            self._truth = (Channel(TRUTH_HINGES_TOPIC, schema=_TRUTH_HINGES_SCHEMA, context=self.context),
                           PoseInFrameChannel(TRUTH_POSE_TOPIC, context=self.context),
                           FrameTransformsChannel(TRUTH_TF_TOPIC, context=self.context))
            sx, sy, sh = start_pose
            self._truth[2].log(FrameTransforms(transforms=[FrameTransform(
                timestamp=_ts(log_time_ns), parent_frame_id=WORLD_FRAME, child_frame_id=ODOM_FRAME,
                translation=Vector3(x=sx, y=sy, z=0.0), rotation=_yaw(sh))]), log_time=log_time_ns)
        hinges, pose_ch, _ = self._truth
        theta = [float(a) for a in theta_rad]
        hinges.log({"header": {"stamp": {"sec": log_time_ns // 1_000_000_000,
                                         "nsec": log_time_ns % 1_000_000_000}, "frame_id": WORLD_FRAME},
                    "name": list(HINGE_NAMES), "position": theta,
                    "position_deg": [math.degrees(a) for a in theta]}, log_time=log_time_ns)
        x, y, heading = (float(v) for v in pose)
        pose_ch.log(PoseInFrame(timestamp=_ts(log_time_ns), frame_id=WORLD_FRAME,
                                pose=Pose(position=Vector3(x=x, y=y, z=0.0), orientation=_yaw(heading))),
                    log_time=log_time_ns)

    def close(self) -> None:
        self._writer.close()

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def record_case(path: str | Path, res: Any, cfg: Any) -> int:
    """Write one twin scenario (a :class:`htetro.sim.runner.CaseResult` whose ``host_log`` was
    kept) to ``path``, on simulated time; returns the number of telemetry frames written."""
    from .._reports import Event, Telemetry
    from .scene import Geometry

    log = res.host_log
    if log is None:
        raise RecordError(f"scenario {res.name}: no host log was kept to record")

    geometry = Geometry(block_size_m=cfg.block_size_m, hinge_sides=tuple(cfg.hinge_sides))
    items: list[tuple[int, int, Any]] = []  # (ns, order, item): one time line for all three sources
    items += [(round(s.t_s * 1e9), 0, s.msg) for s in log.telemetry]
    items += [(round(t * 1e9), 1, e) for t, e in log.events]
    items += [(round(t * 1e9), 2, k) for k, t in enumerate(res.t_s)]
    items.sort(key=lambda i: (i[0], i[1]))
    meta = {"scenario": res.name, "kind": res.kind, "target_deg": str(res.target_deg),
            "plant": str(cfg.source), "seed": str(cfg.seed)}
    with Recorder(path, Tracker(geometry), metadata=meta) as rec:
        for ns, kind, item in items:
            if kind == 0:
                rec.telemetry(Telemetry.from_message(item, ns / 1e9), ns)
            elif kind == 1:
                rec.event(Event.from_message(item), ns)
            else:
                rec.truth(ns, tuple(res.poses[item]), [math.radians(a) for a in res.theta_deg[item]],
                          tuple(cfg.start_pose))
        return rec.topics.frames
