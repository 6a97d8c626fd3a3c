"""The plant's truth as CSV, a row per control cycle (``htetro sim serve --truth FILE``).

The header is ``t_s,x_m,y_m,heading_rad,theta1_deg,theta2_deg,theta3_deg``: block 1's true pose and the
true hinge angles, what a motion-capture system would have seen, to check the firmware's own view
(telemetry, odometry) against. ``t_s`` is the plant's time since the recorder started (the server's
start). A control cycle is what the Roboclaw bus shows of it: every cycle the firmware sends each
answering controller one speed command (command 37), and the emulators count those rounds
(``speed_cycles``). The row of a cycle is the plant's state at the first plant step after it began.
The file is flushed at least once a second of wall time, and on close.
"""

from __future__ import annotations

import math
import time
from typing import IO

from .world import World

HEADER = "t_s,x_m,y_m,heading_rad,theta1_deg,theta2_deg,theta3_deg"
FLUSH_EVERY_S = 1.0


class TruthRecorder:
    """Writes a row to ``out`` for every control cycle ``world`` runs from now on."""

    def __init__(self, world: World, out: IO[str]) -> None:
        self.world = world
        self.out = out
        self.rows = 0
        self._t0_s = world.now_s()
        self._cycles = int(world.roboclaws.speed_cycles)
        self._flushed = time.monotonic()
        out.write(HEADER + "\n")
        out.flush()
        world.step_hooks.append(self._on_step)

    def _on_step(self) -> None:
        cycles = int(self.world.roboclaws.speed_cycles)
        new = cycles - self._cycles
        if new <= 0:
            return
        self._cycles = cycles
        plant = self.world.plant
        x, y, heading = (float(v) for v in plant.pose)
        th = [math.degrees(float(v)) for v in plant.theta]
        row = (f"{self.world.now_s() - self._t0_s:.6f},{x:.6f},{y:.6f},{heading:.6f},"
               f"{th[0]:.4f},{th[1]:.4f},{th[2]:.4f}\n")
        # Cycles shorter than a plant step share that step's state (one row each all the same).
        self.out.write(row * new)
        self.rows += new
        now = time.monotonic()
        if now - self._flushed >= FLUSH_EVERY_S:
            self.out.flush()
            self._flushed = now

    def close(self) -> None:
        """Stops recording and flushes what was written (the file stays open: its owner closes it)."""
        if self._on_step in self.world.step_hooks:
            self.world.step_hooks.remove(self._on_step)
        self.out.flush()
