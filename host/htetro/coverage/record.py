"""``htetro cover --mcap FILE``: the run as an MCAP recording for Foxglove.

Besides the views' topics of every telemetry frame (:class:`htetro.viz.record.Recorder`: the robot's
shape, pose, path, hinges, wheels, events), the recording has

- ``/htetro/cover/map``: the map as a ``foxglove.Grid`` (once, at the start): field ``occupancy`` (uint8;
  map_server's values: 0 free, 100 occupied, 1..99 in between, 255 unknown), in the ``odom`` frame, which
  the run sets to the map's world frame (``reset_pose`` to the start);
- ``/htetro/cover/covered``: the cells covered so far as a ``foxglove.Grid`` (``covered``: 1 covered,
  0 free and not yet, 255 not free), every ``every_s`` seconds of robot time and at the end;
- ``/htetro/cover/plan``: each plan (the first and every re-plan) as a ``foxglove.PosesInFrame`` of block
  1's way points.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .mapfile import OccupancyMap

MAP_TOPIC = "/htetro/cover/map"
COVERED_TOPIC = "/htetro/cover/covered"
PLAN_TOPIC = "/htetro/cover/plan"


class CoverRecording:
    def __init__(self, path: str | Path, occ: OccupancyMap, every_s: float = 2.0,
                 metadata: dict[str, str] | None = None) -> None:
        from foxglove.channels import GridChannel, PosesInFrameChannel

        from ..viz.record import Recorder
        from ..viz.scene import ODOM_FRAME

        self.occ = occ
        self.frame_id = ODOM_FRAME
        self.every_s = every_s
        self.recorder = Recorder(path, metadata={"source": "htetro cover", **(metadata or {})})
        ctx = self.recorder.context
        self._map = GridChannel(MAP_TOPIC, context=ctx)
        self._covered = GridChannel(COVERED_TOPIC, context=ctx)
        self._plan = PosesInFrameChannel(PLAN_TOPIC, context=ctx)
        self._next_cover_s: float | None = None
        self._map_logged = False
        self._last_ns = 0
        self.frames = 0

    def _grid(self, values: NDArray[np.uint8], name: str, ns: int) -> Any:
        from foxglove.messages import (
            Grid,
            PackedElementField,
            PackedElementFieldNumericType,
            Pose,
            Quaternion,
            Timestamp,
            Vector2,
            Vector3,
        )

        ox, oy, yaw = self.occ.origin
        res = self.occ.resolution_m
        return Grid(timestamp=Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000),
                    frame_id=self.frame_id,
                    pose=Pose(position=Vector3(x=ox, y=oy, z=0.0),
                              orientation=Quaternion(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2))),
                    column_count=self.occ.width, cell_size=Vector2(x=res, y=res), row_stride=self.occ.width,
                    cell_stride=1,
                    fields=[PackedElementField(name=name, offset=0,
                                               type=PackedElementFieldNumericType.Uint8)],
                    data=np.ascontiguousarray(values, dtype=np.uint8).tobytes())

    def log_map(self, ns: int) -> None:
        v = self.occ.value.astype(np.int16)
        values = np.where(v < 0, 255, np.clip(v, 0, 100)).astype(np.uint8)  # row 0: the bottom row
        self._map.log(self._grid(values, "occupancy", ns), log_time=ns)
        self._map_logged = True

    def plan(self, steps: list[Any], ns: int | None = None) -> None:
        from foxglove.messages import Pose, PosesInFrame, Quaternion, Timestamp, Vector3

        ns = self._last_ns if ns is None else ns
        poses = [Pose(position=Vector3(x=s.x_m, y=s.y_m, z=0.0),
                      orientation=Quaternion(x=0.0, y=0.0, z=math.sin(s.heading_rad / 2),
                                             w=math.cos(s.heading_rad / 2))) for s in steps]
        self._plan.log(PosesInFrame(timestamp=Timestamp(sec=ns // 1_000_000_000, nsec=ns % 1_000_000_000),
                                    frame_id=self.frame_id, poses=poses), log_time=ns)

    def frame(self, t: Any, covered: NDArray[np.bool_] | None) -> None:
        """One telemetry frame (log time: the robot's clock) and, now and then, the covered cells."""
        ns = round(float(t.time_s) * 1e9)
        self._last_ns = ns
        if not self._map_logged:
            self.log_map(ns)
        self.recorder.telemetry(t, ns)
        self.frames += 1
        if covered is not None and (self._next_cover_s is None or t.time_s >= self._next_cover_s):
            self._next_cover_s = float(t.time_s) + self.every_s
            self.log_covered(covered, ns)

    def log_covered(self, covered: NDArray[np.bool_], ns: int | None = None) -> None:
        ns = self._last_ns if ns is None else ns
        values = np.where(self.occ.free, covered.astype(np.uint8), 255).astype(np.uint8)
        self._covered.log(self._grid(values, "covered", ns), log_time=ns)

    def close(self, covered: NDArray[np.bool_] | None = None) -> None:
        if covered is not None:
            self.log_covered(covered)
        self.recorder.close()
