"""The twin's external pose sensor: block 1's true pose, sampled, noisy and late.

Each plant step past the next sample time takes block 1's pose from the plant, adds Gaussian noise
(``pose_sensor_noise_m`` on x and y each, ``pose_sensor_noise_deg`` on the heading) and holds the
reading back for ``pose_sensor_latency_s``. The host side (:class:`htetro.sim.host.SimHost`) takes the
readings that are due and forwards them to the firmware as ``external_pose``. The noise has its own
random stream (from the plant seed), so turning the sensor on leaves the plant's draws unchanged.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from .config import PlantConfig

_STREAM = 0x9053  # second word of the sensor's seed


@dataclass(frozen=True)
class PoseReading:
    taken_s: float      # simulated time the pose was true
    due_s: float        # when it reaches the host
    x_m: float
    y_m: float
    heading_rad: float


class PoseSensor:
    def __init__(self, cfg: PlantConfig) -> None:
        if not cfg.pose_sensor_rate_hz > 0.0:
            raise ValueError("pose_sensor_rate_hz must be > 0 for a pose sensor")
        self.period_s = 1.0 / cfg.pose_sensor_rate_hz
        self.noise_m = cfg.pose_sensor_noise_m
        self.noise_rad = math.radians(cfg.pose_sensor_noise_deg)
        self.latency_s = cfg.pose_sensor_latency_s
        self._rng = np.random.default_rng([cfg.seed, _STREAM])
        self._next_s = self.period_s
        self._pending: deque[PoseReading] = deque()
        self.taken = 0

    def on_step(self, t_s: float, pose: np.ndarray) -> None:
        """After the plant step that ended at t_s, with block 1's true (x, y, heading)."""
        if t_s < self._next_s - 1e-9:
            return
        while self._next_s <= t_s + 1e-9:
            self._next_s += self.period_s
        nx, ny, nh = self._rng.normal(0.0, 1.0, 3).tolist()
        x, y, h = pose.tolist()
        heading = math.remainder(h + nh * self.noise_rad, 2.0 * math.pi)
        self._pending.append(PoseReading(t_s, t_s + self.latency_s, x + nx * self.noise_m,
                                         y + ny * self.noise_m, heading))
        self.taken += 1

    def next_due_s(self) -> float | None:
        return self._pending[0].due_s if self._pending else None

    def take_due(self, now_s: float) -> list[PoseReading]:
        out = []
        while self._pending and self._pending[0].due_s <= now_s + 1e-9:
            out.append(self._pending.popleft())
        return out
