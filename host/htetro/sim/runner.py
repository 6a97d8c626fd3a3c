"""Runs one scenario on a fresh simulated robot and measures it the way the paper does.

Figures (all from the plant's true state, not from what the firmware believes):

- ``final_deg``: hinge angles when the firmware reports the shape settled;
- ``rmse_deg``: root mean square over the three hinges of final minus target;
- ``block1_drift_m``: how far block 1's centre moved from where it started while reconfiguring;
- ``reconfig_time_s``: set-shape command to the firmware's "settled" event;
- ``settled``: that event came (within ``SETTLE_TIMEOUT_S``);
- ``settle_time_s``: set-shape command to the moment every hinge entered, for good, a
  ``SETTLE_BAND_DEG`` band around its target (the firmware's own band and hold time come after);
- ``motion_start_s``: when the motion was commanded, from the set-shape command (null without motion);
- ``heading_drift_deg``: the largest difference, over the case, between block 1's heading and the
  heading the commands imply (the start heading while reconfiguring, plus omega * t while moving);
- ``handbacks``: the firmware's stop-and-fix hand-backs to reconfiguration while moving;
- ``max_dev_deg``: the largest |hinge - target| while moving (locomotion only);
- ``path_error_m``: the largest distance, over the motion, between a block centre and where the commanded
  rigid motion from the start of the motion puts it (locomotion only).
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np

from .. import _protocol as p
from .config import PlantConfig, load_plant_config
from .host import SimHost, SimHostError
from .plant import rigid_motion
from .scenarios import Scenario
from .world import World

BOOT_WAIT_S = 1.0             # the Roboclaw probe and first encoder reads
SETTLE_TIMEOUT_S = 150.0      # a 180 deg move at 0.09 rad/s takes 35 s per hinge
AFTER_STOP_S = 0.5
TRACE_PERIOD_S = 0.05        # plant samples kept for the plots
TELEMETRY_EVERY_CYCLES = 3   # 5 Hz of the firmware's own view is plenty for the plots
CONTROLLERS = ("paper", "fast")  # the firmware's `controller` parameter, by value
SETTLE_BAND_DEG = 1.0        # the band of settle_time_s (issue 10's "time to a 1 deg band")


@dataclass
class CaseResult:
    name: str
    kind: str
    target_deg: list[float]
    final_deg: list[float] | None = None
    rmse_deg: float | None = None
    max_dev_deg: float | None = None
    block1_drift_m: float | None = None
    reconfig_time_s: float | None = None
    path_error_m: float | None = None
    sim_s: float = 0.0
    wall_s: float = 0.0
    ok: bool = True
    error: str | None = None
    handbacks: int = 0
    settled: bool = False
    settle_time_s: float | None = None
    heading_drift_deg: float | None = None
    controller: str | None = None
    # Traces for the plots (not in report.json).
    t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    theta_deg: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    centres: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 2)))
    poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    t_cmd_s: float = 0.0
    t_settled_s: float | None = None
    t_motion_s: float | None = None
    t_motion_end_s: float | None = None
    expected_centres: np.ndarray | None = None   # (n, 4, 2) over the motion samples
    tlm_t_s: np.ndarray = field(default_factory=lambda: np.zeros(0))
    tlm_theta_deg: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    host_log: Any = field(default=None, repr=False)  # the host's frames and events (MCAP recordings)

    def report(self) -> dict[str, Any]:
        def r(x: float | None, nd: int) -> float | None:
            return None if x is None else round(float(x), nd)

        return {"name": self.name, "final_deg": None if self.final_deg is None else [round(v, 2) for v in
                                                                                      self.final_deg],
                "rmse_deg": r(self.rmse_deg, 3), "max_dev_deg": r(self.max_dev_deg, 3),
                "block1_drift_m": r(self.block1_drift_m, 4), "reconfig_time_s": r(self.reconfig_time_s, 2),
                "path_error_m": r(self.path_error_m, 4), "settled": self.settled,
                "settle_time_s": r(self.settle_time_s, 3), "motion_start_s": r(self.motion_start_s, 3),
                "heading_drift_deg": r(self.heading_drift_deg, 3), "handbacks": self.handbacks}

    @property
    def motion_start_s(self) -> float | None:
        return None if self.t_motion_s is None else self.t_motion_s - self.t_cmd_s

    def trajectory_csv(self) -> str:
        """Block 1's true pose and the hinge angles, one row per trace sample, t from the first command."""
        rows = ["t_s,x_m,y_m,heading_rad,theta1_deg,theta2_deg,theta3_deg"]
        sel = self.t_s >= self.t_cmd_s - 1e-9
        for t, pose, th in zip(self.t_s[sel], self.poses[sel], self.theta_deg[sel], strict=True):
            rows.append(f"{t - self.t_cmd_s:.3f},{pose[0]:.5f},{pose[1]:.5f},{pose[2]:.5f},"
                        f"{th[0]:.3f},{th[1]:.3f},{th[2]:.3f}")
        return "\n".join(rows) + "\n"


def run_scenario(sc: Scenario, cfg: PlantConfig | None = None, *, avr: bool = False,
                 capture: IO[str] | None = None, trace_period_s: float = TRACE_PERIOD_S,
                 params: Mapping[str, float] | None = None, emulators: str | None = None,
                 controller: str | None = None) -> CaseResult:
    """Run one scenario. ``params``: firmware parameters set (by name) before the first command;
    ``emulators``: the buses' peers in C++ or the Python reference (World's choice by default);
    ``controller``: "paper" or "fast", the firmware's ``controller`` parameter (None: its default)."""
    base = cfg if cfg is not None else load_plant_config()
    world = World(base.replace(start_theta_deg=sc.start_deg), avr=avr, capture=capture,
                  trace_every=max(1, round(trace_period_s / base.plant_step_s)), emulators=emulators)
    res = CaseResult(sc.name, sc.kind, list(sc.shape_deg), controller=controller)
    settings = dict(params or {})
    if controller is not None:
        settings["controller"] = float(CONTROLLERS.index(controller))
    wall0 = time.perf_counter()
    try:
        _run(sc, world, res, settings)
    except SimHostError as exc:
        res.ok = False
        res.error = str(exc)
    finally:
        res.sim_s = world.now_s()
        res.wall_s = time.perf_counter() - wall0
        tr = world.trace
        res.t_s, res.theta_deg, res.centres, res.poses = tr.times(), tr.thetas_deg(), tr.centres(), tr.poses()
        world.close()
    return res


def _run(sc: Scenario, world: World, res: CaseResult, settings: Mapping[str, float]) -> None:
    host = SimHost(world)
    res.host_log = host.log
    host.connect(telemetry_every_cycles=TELEMETRY_EVERY_CYCLES)
    for name, value in settings.items():
        host.set_param(name, value)
    host.run(BOOT_WAIT_S)
    if settings and host.last_state == p.RobotState.FAULT:
        # New encoder settings read the same hinge as a jump (an implausible-reading fault), as on the
        # robot: its owner clears it once, then goes on.
        host.request(p.ClearFault())
        host.run(BOOT_WAIT_S)
    target = np.array(sc.shape_deg)
    drift = [0.0]
    heading_drift = [0.0]
    band_rad = math.radians(SETTLE_BAND_DEG)
    target_list = [math.radians(v) for v in sc.shape_deg]
    entered = [math.nan]  # time every hinge last came inside the band (nan: outside now)

    x0, y0, psi0 = world.plant.pose.tolist()

    def track_drift() -> None:  # every plant step: plain floats
        x, y, psi = world.plant.pose.tolist()
        d = math.hypot(x - x0, y - y0)
        if d > drift[0]:
            drift[0] = d
        heading_drift[0] = max(heading_drift[0], abs(_wrap(psi - psi0)))
        theta = world.plant.theta.tolist()
        inside = all(abs(t - g) <= band_rad for t, g in zip(theta, target_list, strict=True))
        if not inside:
            entered[0] = math.nan
        elif math.isnan(entered[0]):
            entered[0] = world.now_s()

    settled0 = host.settled_count
    res.t_cmd_s = world.now_s()
    world.step_hooks.append(track_drift)
    host.request(p.SetShape(theta_rad=tuple(math.radians(v) for v in sc.shape_deg)))
    host.run(SETTLE_TIMEOUT_S, until=lambda: host.settled_count > settled0)
    world.step_hooks.remove(track_drift)
    if host.settled_count == settled0:
        res.ok = False
        res.error = (f"not settled within {SETTLE_TIMEOUT_S} s (state {host.last_state}, "
                     f"faults {host.last_faults:#x})")
    res.settled = host.settled_count > settled0
    res.t_settled_s = world.now_s()
    res.reconfig_time_s = res.t_settled_s - res.t_cmd_s
    res.settle_time_s = None if math.isnan(entered[0]) else entered[0] - res.t_cmd_s
    final = np.degrees(world.plant.theta)
    res.final_deg = [float(v) for v in final]
    res.rmse_deg = float(math.sqrt(float(np.mean((final - target) ** 2))))
    res.block1_drift_m = drift[0]

    m = sc.motion
    if m is not None:
        pose0 = world.plant.pose.copy()
        cp0 = world.plant.chain()
        # Block centres in block 1's frame at the start: the rigid body the command should carry.
        c0, s0 = math.cos(pose0[2]), math.sin(pose0[2])
        rel = (cp0.centres - pose0[:2]) @ np.array([[c0, -s0], [s0, c0]])
        target_rad = np.radians(target)
        worst = [0.0, 0.0]  # max hinge deviation (rad), max path error (m)
        t0 = world.now_s()

        def watch() -> None:
            heading = pose0[2] + m.omega * (world.now_s() - t0)
            heading_drift[0] = max(heading_drift[0], abs(_wrap(float(world.plant.pose[2]) - heading)))
            dev = float(np.abs(world.plant.theta - target_rad).max())
            pose = rigid_motion(pose0, m.v, m.phi, m.omega, world.now_s() - t0)
            c, s = math.cos(pose[2]), math.sin(pose[2])
            expected = rel @ np.array([[c, s], [-s, c]]) + pose[:2]
            err = float(np.hypot(*(world.plant.chain().centres - expected).T).max())
            worst[0] = max(worst[0], dev)
            worst[1] = max(worst[1], err)

        n_events = len(host.log.events)
        host.request(p.SetMotion(v_m_s=m.v, phi_rad=m.phi, omega_rad_s=m.omega))
        t0 = world.now_s()
        res.t_motion_s = t0
        world.step_hooks.append(watch)
        host.run(m.duration_s)
        world.step_hooks.remove(watch)
        res.t_motion_end_s = world.now_s()
        host.request(p.Stop())
        res.handbacks = sum(1 for _, e in host.log.events[n_events:]
                            if e.code == p.EventCode.LOCOMOTION_ABORTED)
        res.max_dev_deg = math.degrees(worst[0])
        res.path_error_m = worst[1]
        host.run(AFTER_STOP_S)
        res.expected_centres = _expected(res, world, rel, pose0, m.v, m.phi, m.omega)
    else:
        host.run(AFTER_STOP_S)
    res.heading_drift_deg = math.degrees(heading_drift[0])
    tl = host.log.telemetry
    res.tlm_t_s = np.array([s.t_s for s in tl])
    res.tlm_theta_deg = np.degrees(np.array([s.msg.theta_rad for s in tl])).reshape(-1, 3)


def _wrap(angle_rad: float) -> float:
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def _expected(res: CaseResult, world: World, rel: np.ndarray, pose0: np.ndarray, v: float, phi: float,
              omega: float) -> np.ndarray:
    assert res.t_motion_s is not None and res.t_motion_end_s is not None
    times = world.trace.times()
    out = np.full((len(times), 4, 2), np.nan)
    for k, t in enumerate(times):
        if res.t_motion_s <= t <= res.t_motion_end_s:
            pose = rigid_motion(pose0, v, phi, omega, t - res.t_motion_s)
            c, s = math.cos(pose[2]), math.sin(pose[2])
            out[k] = rel @ np.array([[c, s], [-s, c]]) + pose[:2]
    return out
