"""How well a move holds its world-frame trajectory with the external pose sensor, over a spread of plants.

Each run: the robot stands ``--still`` s while the twin's pose sensor reports (the fixes average), then
drives ``--seconds`` s of a move (straight V = 0.045 m/s, or an arc), the shape held while moving
(move_correct, simultaneous). Figures from the plant's truth against the commanded trajectory from block
1's true pose when the move was commanded:

- ``cross_cm``: distance from the commanded line (straight runs), at the end;
- ``along_cm``: along-track error at the end (ahead +), straight runs;
- ``end_cm``: distance from where the commanded trajectory puts block 1 at the end;
- ``heading_deg``: block 1's heading error at the end;
- per case, the worst and the mean over the seeds.

Cases: the target plant (5 % floor gain error, sensor 5 Hz / 1 cm / 1 deg / 100 ms), then one factor
changed at a time (gain error 10 %, slip 8 %, speed noise 0.2, sensor noise 3 cm / 3 deg, latency
0.3 s, sensor at 1, 2 and 10 Hz), all of them at once, an arc, and no sensor (odometry alone) for
comparison. Prints JSON. Usage: ``python3 bench/pose_hold.py [--seeds 3] [--seconds 300] [--still 20]
[--move-wait-rad R] [--cases target]``; ``--move-wait-rad`` sets the firmware's move_wait_rad (a move
begun from rest waits, standing, for the heading estimate's std to be at most R; the wait is inside
``--seconds``), ``--cases target`` runs the first case only.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "host"))

from htetro import _protocol as p
from htetro.sim.config import load_plant_config
from htetro.sim.host import SimHost
from htetro.sim.plant import rigid_motion
from htetro.sim.world import World

V_M_S = 0.045
TARGET = {"pose_sensor_rate_hz": 5.0, "pose_sensor_noise_m": 0.01, "pose_sensor_noise_deg": 1.0,
          "pose_sensor_latency_s": 0.1, "motor_gain_error_std": 0.05}
CASES: dict[str, tuple[dict[str, Any], float]] = {  # plant changes, omega
    "target: gain 5 %, sensor 5 Hz 1 cm 1 deg 100 ms": ({}, 0.0),
    "gain error 10 %": ({"motor_gain_error_std": 0.10}, 0.0),
    "slip 8 %": ({"wheel_slip_std": 0.08}, 0.0),
    "speed noise 0.2": ({"wheel_speed_noise_std": 0.2}, 0.0),
    "sensor noise 3 cm 3 deg": ({"pose_sensor_noise_m": 0.03, "pose_sensor_noise_deg": 3.0}, 0.0),
    "latency 0.3 s": ({"pose_sensor_latency_s": 0.3}, 0.0),
    "sensor 1 Hz": ({"pose_sensor_rate_hz": 1.0}, 0.0),
    "sensor 2 Hz": ({"pose_sensor_rate_hz": 2.0}, 0.0),
    "sensor 10 Hz": ({"pose_sensor_rate_hz": 10.0}, 0.0),
    "all of them (gain 10 %, slip 8 %, noise 0.2, 3 cm 3 deg, 0.3 s, 2 Hz)": (
        {"motor_gain_error_std": 0.10, "wheel_slip_std": 0.08, "wheel_speed_noise_std": 0.2,
         "pose_sensor_noise_m": 0.03, "pose_sensor_noise_deg": 3.0, "pose_sensor_latency_s": 0.3,
         "pose_sensor_rate_hz": 2.0}, 0.0),
    "arc omega 0.02 rad/s (r 2.25 m)": ({}, 0.02),
    "no sensor (odometry only)": ({"pose_sensor_rate_hz": 0.0}, 0.0),
}


def run(plant: dict[str, Any], omega: float, seed: int, seconds: float, still_s: float,
        move_wait_rad: float = 0.0) -> dict[str, float]:
    world = World(load_plant_config().replace(**{**TARGET, **plant, "seed": seed}))
    try:
        host = SimHost(world)
        host.connect(telemetry_every_cycles=15)
        host.set_param("move_correct", 1)
        host.set_param("simultaneous", 1)
        if move_wait_rad > 0.0:
            host.set_param("move_wait_rad", move_wait_rad)
        host.run(still_s)
        pose0 = world.plant.pose.copy()
        host.request(p.SetMotion(v_m_s=V_M_S, phi_rad=0.0, omega_rad_s=omega))
        t0 = world.now_s()
        host.run(seconds)
        t = world.now_s() - t0
        x, y, h = (float(c) for c in world.plant.pose)
        want = rigid_motion(pose0, V_M_S, 0.0, omega, t)
        h0 = float(pose0[2])
        dx, dy = x - float(pose0[0]), y - float(pose0[1])
        out = {"end_cm": 100.0 * math.hypot(x - want[0], y - want[1]),
               "heading_deg": math.degrees(abs(math.remainder(h - want[2], 2 * math.pi)))}
        if omega == 0.0:
            out["cross_cm"] = 100.0 * abs(-math.sin(h0) * dx + math.cos(h0) * dy)
            out["along_cm"] = 100.0 * (math.cos(h0) * dx + math.sin(h0) * dy - V_M_S * t)
        host.request(p.Stop())
        return out
    finally:
        world.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=300.0)
    ap.add_argument("--still", type=float, default=20.0, help="standing time with the sensor before moving")
    ap.add_argument("--move-wait-rad", type=float, default=0.0,
                    help="the firmware's move_wait_rad (0, the default: a move sets off at once)")
    ap.add_argument("--cases", choices=("all", "target"), default="all")
    args = ap.parse_args()
    wall0 = time.perf_counter()
    cases: dict[str, Any] = {}
    chosen = list(CASES.items()) if args.cases == "all" else list(CASES.items())[:1]
    for name, (plant, omega) in chosen:
        runs = [run(plant, omega, seed, args.seconds, args.still, args.move_wait_rad)
                for seed in range(1, args.seeds + 1)]
        summary: dict[str, Any] = {}
        for key in runs[0]:
            values = [abs(r[key]) for r in runs]
            summary[key] = {"worst": round(max(values), 2), "mean": round(sum(values) / len(values), 2)}
        cases[name] = summary
    print(json.dumps({"seconds": args.seconds, "still_s": args.still, "seeds": args.seeds,
                      "move_wait_rad": args.move_wait_rad,
                      "v_m_s": V_M_S, "cases": cases,
                      "wall_s": round(time.perf_counter() - wall0, 1)}, indent=2))


if __name__ == "__main__":
    main()
