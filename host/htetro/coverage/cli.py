"""``htetro cover``: plan a coverage of a ROS map and run it on the twin (default) or a robot.

    htetro cover --example room --out cover-out        # a sample map: cover-out/room.yaml + room.pgm
    htetro cover --map room.yaml --start 0.6,0.6,0 --out cover-out
    htetro cover --map room.yaml --start 0.6,0.6,0 --out out-O --shapes O --seed 3 --plant harsh.toml
    htetro cover --map room.yaml --start 0.6,0.6,0 --out out --port /dev/ttyACM0
    htetro cover --map room.yaml --start 0.6,0.6,0 --out out --plan-only     # no robot: the plan's figures

Writes DIR/report.json, DIR/trajectory.csv (block 1's pose and the hinge angles, from the plant's truth on
the twin, from the robot's own pose estimate on a real robot) and DIR/coverage.png. Exit code 0 when the
whole plan ran, 1 when the run stopped early (the reason is in report.json), 2 on bad input.
"""

from __future__ import annotations

import argparse
import contextlib
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from .._cli_args import OneLineParser, sim_speed, wire_f32
from . import maps
from .execute import (
    ExecOptions,
    Executor,
    FusedPose,
    OdometryPose,
    PoseSource,
    TruthPose,
    TruthRecorder,
    TwinPacer,
    TwinPoseSensor,
)
from .footprint import RobotGeometry
from .mapfile import MapError, OccupancyMap, crop_to_free, load_map
from .planner import MAX_CLEARANCE_M, MAX_SPEED_M_S, MODES, Plan, PlanError, Planner, PlannerOptions, Start
from .regions import region_figures
from .report import plot_coverage, write_json, write_trajectory

EXIT_BAD_INPUT = 2
DEFAULT_SIM_SPEED = 25.0


class _BadInput(ValueError):
    pass


def _bounded(name: str, low: float, high: float, unit: str) -> Any:
    def parse(text: str) -> float:
        v = wire_f32(text)
        if not low <= v <= high:
            raise argparse.ArgumentTypeError(f"{name} is {low:g} .. {high:g} {unit}, got {text!r}")
        return v

    return parse


def _replans(text: str) -> int:
    try:
        v = int(text, 10)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if not 0 <= v <= 1000:
        raise argparse.ArgumentTypeError(f"{text!r}: re-plans are 0 .. 1000")
    return v


def parse_start(text: str) -> tuple[float, float, float]:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"--start is X,Y,HEADING (m, m, rad), got {text!r}")
    return (wire_f32(parts[0]), wire_f32(parts[1]), wire_f32(parts[2]))


def build_parser() -> argparse.ArgumentParser:
    ap = OneLineParser(prog="htetro cover", description=__doc__.splitlines()[0])
    src = ap.add_mutually_exclusive_group(required=True)
    src.add_argument("--map", help="ROS map_server YAML (image PGM or PNG)")
    src.add_argument("--example", choices=sorted(maps.EXAMPLES),
                     help="a sample map shipped with htetro: written as OUT/NAME.yaml + OUT/NAME.pgm and "
                          "used (the start defaults to the sample's)")
    ap.add_argument("--start", type=parse_start, default=None,
                    help="block 1's start pose X,Y,HEADING in the map's frame (m, m, rad); needed with --map")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--shapes", choices=MODES, default="any",
                    help="shapes the planner may use: any (default), one fixed shape (I, O) or the seven "
                         "tetrominoes")
    ap.add_argument("--seed", type=int, default=None, help="seed of the twin's disturbances")
    ap.add_argument("--plant", default=None, help="plant file of the twin (TOML)")
    ap.add_argument("--avr", action="store_true", help="the twin runs firmware.elf in simavr")
    ap.add_argument("--port", default="sim",
                    help='"sim" (the twin, default) or a real robot: device or pyserial URL')
    ap.add_argument("--clearance", type=_bounded("--clearance", 0.0, MAX_CLEARANCE_M, "m"), default=0.02,
                    help="metres every planned pose keeps from obstacles (default %(default)s)")
    ap.add_argument("--speed", type=_bounded("--speed", 1e-3, MAX_SPEED_M_S, "m/s"), default=0.08,
                    help="block 1's speed along lanes and in travel, m/s (default %(default)s)")
    ap.add_argument("--pose", choices=("sensor", "odometry", "truth"), default=None,
                    help="pose feedback: sensor (odometry fused with the twin's pose sensor; default on the "
                         "twin), odometry (the firmware's alone; the only one on a real robot), truth (the "
                         "plant's, for measuring)")
    ap.add_argument("--sim-speed", type=sim_speed, default=DEFAULT_SIM_SPEED,
                    help="twin: simulated seconds per wall second (default %(default)s; it runs slower "
                         "when the machine cannot keep up, which changes nothing but the wall time)")
    ap.add_argument("--plan-only", action="store_true", help="plan and write the plan's figures, no robot")
    ap.add_argument("--max-replans", type=_replans, default=20,
                    help="re-plans before giving up (default %(default)s)")
    return ap


def main(argv: Sequence[str] | None = None) -> int:
    ap = build_parser()
    ns = ap.parse_args(list(argv) if argv is not None else None)
    try:
        return _run(ns)
    except _BadInput as exc:
        print(f"htetro cover: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT


def _run(ns: argparse.Namespace) -> int:
    out = Path(ns.out)
    if ns.example is None and ns.start is None:
        raise _BadInput("--start X,Y,HEADING is needed with --map (an --example has its own)")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _BadInput(f"cannot create {out}: {exc.strerror}") from None
    if ns.example is not None:
        sample = maps.EXAMPLES[ns.example]()
        ns.map = str(sample.save(out))
        ns.start = ns.start or sample.start
        print(f"htetro cover: sample map {ns.example} ({sample.note}) -> {ns.map}, start "
              f"{maps.start_text(sample)}", file=sys.stderr)
    try:
        occ = crop_to_free(load_map(ns.map))
    except MapError as exc:
        raise _BadInput(str(exc)) from None
    x, y, h = ns.start
    if ns.plan_only:
        return _plan_only(ns, occ, out, Start(x, y, h))
    if ns.port == "sim":
        return _run_twin(ns, occ, out)
    return _run_robot(ns, occ, out)


def _options(ns: argparse.Namespace, hinge_rate: float | None = None) -> PlannerOptions:
    o = PlannerOptions(clearance_m=ns.clearance, speed_m_s=ns.speed)
    if hinge_rate is not None and hinge_rate > 0:
        from dataclasses import replace

        o = replace(o, hinge_rate_rad_s=hinge_rate)
    return o


def _plan_only(ns: argparse.Namespace, occ: OccupancyMap, out: Path, start: Start) -> int:
    planner = Planner(occ, RobotGeometry(), _options(ns))
    try:
        plan = planner.plan(start, ns.shapes)
    except PlanError as exc:
        raise _BadInput(str(exc)) from None
    report = {"map": str(ns.map), "shapes": ns.shapes, "backend": "plan only", **plan.summary(),
              "regions": region_figures(occ, plan.reachable_any, plan.predicted_covered),
              "plan": [s.to_dict() for s in plan.steps]}
    write_json(out / "report.json", report)
    xy = np.array([(start.x_m, start.y_m)] + [(s.x_m, s.y_m) for s in plan.steps])
    plot_coverage(out / "coverage.png", occ, plan.predicted_covered, plan.reachable_any, xy,
                  _outlines(plan, start), title=f"plan ({ns.shapes}): "
                  f"{plan.summary()['predicted_coverage_of_reachable'] * 100:.1f}% of the reachable area")
    s = plan.summary()
    print(f"htetro cover: plan {ns.shapes}: {s['predicted_coverage_of_reachable'] * 100:.1f}% of the "
          f"reachable {s['reachable_area_m2']} m^2 ({s['predicted_coverage_of_free'] * 100:.1f}% of the free "
          f"{s['free_area_m2']} m^2), {s['predicted_time_s']} s, {s['shape_changes']} shape changes, planned "
          f"in {s['planning_s']} s -> {out}/report.json", file=sys.stderr)
    return 0


Outline = tuple[float, float, float, tuple[float, float, float]]


def _outlines(plan: Plan, start: Start, n: int = 8) -> list[Outline]:
    """A few robot outlines: the start and the places where the shape or heading changes."""
    out = [(start.x_m, start.y_m, start.heading_rad, start.shape_deg)]
    for s in plan.steps:
        if s.kind != "move":
            out.append((s.x_m, s.y_m, s.heading_rad, s.shape_deg))
    if len(out) > n:
        idx = np.linspace(0, len(out) - 1, n).round().astype(int)
        out = [out[i] for i in idx]
    return out


class _Bar:
    WIDTH = 30

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self._last = -1.0
        self._printed = False

    def __call__(self, info: dict[str, Any]) -> None:
        frac = min(1.0, float(info["fraction"]))
        if self.enabled:
            n = int(frac * self.WIDTH)
            sys.stderr.write(f"\r[{'#' * n}{'-' * (self.WIDTH - n)}] {frac * 100:5.1f}% covered  step "
                             f"{info['step']}/{info['steps']}  t {info['t_s']:7.1f} s  re-plans "
                             f"{info['replans']}   ")
            sys.stderr.flush()
            self._printed = True
        elif frac - self._last >= 0.1 or info["step"] == info["steps"]:
            self._last = frac
            print(f"htetro cover: {frac * 100:5.1f}% covered, step {info['step']}/{info['steps']}, "
                  f"t {info['t_s']:.1f} s", file=sys.stderr)

    def done(self) -> None:
        if self._printed:
            sys.stderr.write("\n")


def _run_twin(ns: argparse.Namespace, occ: OccupancyMap, out: Path) -> int:
    from .._robot import Robot
    from ..sim.config import ConfigError, load_plant_config
    from ..sim.port import SimSerialPort

    try:
        cfg = load_plant_config(ns.plant) if ns.seed is None else load_plant_config(ns.plant, seed=ns.seed)
    except ConfigError as exc:
        raise _BadInput(str(exc)) from None
    x, y, h = ns.start
    cfg = cfg.replace(start_pose=(x, y, h))
    geometry = RobotGeometry(cfg.block_size_m, tuple(cfg.hinge_sides))  # type: ignore[arg-type]
    try:
        port = SimSerialPort(cfg=cfg, avr=ns.avr, speed=ns.sim_speed, timeout=0.05)
    except ImportError as exc:
        raise _BadInput(f"the {'avr' if ns.avr else 'native'} back end is not available: {exc}") from None
    world = port.world
    recorder = TruthRecorder(world, occ)
    pacer = TwinPacer(world, port)
    pose_kind = ns.pose or "sensor"
    source: PoseSource
    if pose_kind == "truth":
        source = TruthPose(world)
    elif pose_kind == "odometry":
        source = OdometryPose()
    else:
        source = FusedPose(TwinPoseSensor(world, **_sensor_settings(cfg), seed=cfg.seed))
    # The keepalive follows host_timeout_ms and the clock ratio (Robot derives it).
    robot = Robot.connect("sim", serial_port=port, speed=ns.sim_speed)
    try:
        # The host keeps wall time and the twin runs faster: the firmware's host timeout (500 ms of robot
        # time) would be a few wall milliseconds. For the twin run only it is set to its longest.
        robot.params.set("host_timeout_ms", 10000)
        backend = "avr" if ns.avr else "native"
        return _execute(ns, occ, out, robot, geometry, source, recorder, backend=backend, plant=cfg,
                        hold=port.hold, pacer=pacer)
    finally:
        robot.close()


def _sensor_settings(cfg: Any) -> dict[str, float]:
    """The plant's pose sensor keys when the plant file has them (the controller issue's names), else a
    localisation of 5 Hz, 1 cm, 1 deg, 100 ms."""
    rate = float(getattr(cfg, "pose_sensor_rate_hz", 0.0) or 5.0)
    return {"rate_hz": rate,
            "noise_m": float(getattr(cfg, "pose_sensor_noise_m", 0.01)),
            "noise_deg": float(getattr(cfg, "pose_sensor_noise_deg", 1.0)),
            "latency_s": float(getattr(cfg, "pose_sensor_latency_s", 0.1))}


def _run_robot(ns: argparse.Namespace, occ: OccupancyMap, out: Path) -> int:
    from .._robot import Robot

    if ns.pose in ("sensor", "truth"):
        raise _BadInput(f"--pose {ns.pose} needs the twin; a real robot has its odometry (--pose odometry)")
    robot = Robot.connect(ns.port)
    try:
        p = robot.params
        # The robot's own path margin: the planner sweeps only the shape changes its path check takes.
        geometry = RobotGeometry(float(p["block_size_m"]),
                                 (int(p["hinge1_side"]), int(p["hinge2_side"]), int(p["hinge3_side"])),
                                 float(p["path_margin_m"]))
        return _execute(ns, occ, out, robot, geometry, OdometryPose(), None, backend=ns.port, plant=None)
    finally:
        robot.close()


_PARAMS = {"simultaneous": 1}
# The fast controller's hinge rates are set by the wheels' limit along the path, not a cap: I -> [90,90,90]
# (1.57 rad on each hinge) takes about 3.5-4 s on the twin, so the planner counts 0.4 rad/s.
FAST_HINGE_RATE_RAD_S = 0.4


def _hinge_rate(robot: Any) -> float | None:
    """The hinge rate the planner charges a shape change at, from the robot's controller parameters."""
    from ..errors import HtetroError

    try:
        if int(robot.params["controller"]) == 1:
            return FAST_HINGE_RATE_RAD_S
    except (HtetroError, KeyError):
        pass
    try:
        return float(robot.params["rate_max_rad_s"])
    except (HtetroError, KeyError):
        return None


def _execute(ns: argparse.Namespace, occ: OccupancyMap, out: Path, robot: Any, geometry: RobotGeometry,
             source: PoseSource, recorder: TruthRecorder | None, backend: str, plant: Any,
             hold: Any = None, pacer: TwinPacer | None = None) -> int:
    from ..errors import HtetroError

    x, y, h = ns.start
    saved: dict[str, Any] = {}
    hinge_rate = _hinge_rate(robot)
    for name, value in _PARAMS.items():
        # The planner checks the straight line in angle space; the firmware follows it with
        # simultaneous on (move_correct, which holds the shape while driving, is on by default under
        # the fast controller).
        with contextlib.suppress(HtetroError, KeyError):
            saved[name] = robot.params[name]
            robot.params.set(name, value)
    planner = Planner(occ, geometry, _options(ns, hinge_rate))
    robot.reset_pose(x, y, h)
    t = robot.status()
    shape = tuple(round(a, 1) for a in t.theta_deg)
    start = Start(x, y, h, shape)  # type: ignore[arg-type]
    try:
        with hold() if hold is not None else contextlib.nullcontext():
            first = planner.plan(start, ns.shapes)
    except PlanError as exc:
        raise _BadInput(str(exc)) from None
    s = first.summary()
    print(f"htetro cover: plan {ns.shapes}: {s['predicted_coverage_of_reachable'] * 100:.1f}% of the "
          f"reachable {s['reachable_area_m2']} m^2 in about {s['predicted_time_s']:.0f} s, {s['steps']} "
          f"steps (planned in {s['planning_s']} s); running on {backend} with {source.name} pose feedback",
          file=sys.stderr)
    bar = _Bar(sys.stderr.isatty())
    ex = Executor(robot, planner, ns.shapes, source,
                  ExecOptions(speed_m_s=ns.speed, max_replans=ns.max_replans), progress=bar, hold=hold,
                  on_frame=None if pacer is None else pacer.mark,
                  in_call=None if pacer is None else pacer.call)
    if recorder is not None:
        recorder.start()
    if pacer is not None:
        pacer.mark(t.time_s)
        pacer.active = True
    wall0 = time.perf_counter()
    try:
        res = ex.run(start)
    finally:
        bar.done()
        if recorder is not None:
            recorder.active = False
        if pacer is not None:
            pacer.active = False
        for name, value in saved.items():
            with contextlib.suppress(HtetroError):
                robot.params.set(name, value)
    wall = time.perf_counter() - wall0
    reach = first.reachable_any
    free = occ.free
    if recorder is not None:
        covered = recorder.covered
        rows = recorder.rows
        contacts: int | None = int(recorder.touched.sum())
        path = np.array([(r[1], r[2]) for r in rows]) if rows else np.zeros((0, 2))
        path_len = float(np.hypot(*np.diff(path, axis=0).T).sum()) if len(path) > 1 else 0.0
        truth = "plant truth"
    else:
        assert res.believed_covered is not None
        covered = res.believed_covered
        rows = [tuple(r) for r in res.believed_rows]  # type: ignore[misc]
        contacts = None
        path = np.array([(r[1], r[2]) for r in rows]) if rows else np.zeros((0, 2))
        path_len = res.path_length_m
        truth = "the robot's own pose estimate (no truth on a real robot)"
    cell = occ.cell_area_m2
    n_free = int(free.sum())
    n_reach = int(reach.sum())
    cov_free = int((covered & free).sum())
    cov_reach = int((covered & reach).sum())
    report: dict[str, Any] = {
        "map": str(ns.map),
        "shapes": ns.shapes,
        "backend": backend,
        "pose_feedback": source.name,
        "figures_from": truth,
        "coverage_fraction": round(cov_free / max(1, n_free), 4),
        "free_area_m2": round(n_free * cell, 3),
        "covered_area_m2": round(cov_free * cell, 3),
        "reachable_area_m2": round(n_reach * cell, 3),
        "coverage_of_reachable": round(cov_reach / max(1, n_reach), 4),
        "time_s": round(res.time_s, 1),
        "path_length_m": round(path_len, 2),
        "shape_changes": res.shape_changes,
        "rotations": res.rotations,
        "wall_contacts": contacts,
        "wall_contact_events": None if recorder is None else recorder.contact_events,
        "replans": res.replans,
        "replan_reasons": res.replan_reasons,
        "finished": res.finished,
        "error": res.error,
        "wall_time_s": round(wall, 1),
        "seed": None if plant is None else plant.seed,
        "regions": region_figures(occ, reach, covered),
        "plan": first.summary(),
        "plans": res.plans,
    }
    write_json(out / "report.json", report)
    write_trajectory(out / "trajectory.csv", rows)
    if recorder is not None:  # what the robot believed, beside the truth (for diagnosing the feedback)
        write_trajectory(out / "believed.csv", [tuple(r) for r in res.believed_rows])  # type: ignore[misc]
    outlines = _outlines(first, start)
    plot_coverage(out / "coverage.png", occ, covered, reach, path, outlines, geometry,
                  contacts=None if recorder is None else recorder.touched,
                  title=f"{ns.shapes} on {backend}: {report['coverage_of_reachable'] * 100:.1f}% of the "
                        f"reachable area, {report['time_s']} s, contacts {contacts}")
    print(f"htetro cover: covered {report['coverage_of_reachable'] * 100:.1f}% of the reachable "
          f"{report['reachable_area_m2']} m^2 ({report['coverage_fraction'] * 100:.1f}% of the free "
          f"{report['free_area_m2']} m^2) in {report['time_s']} s, {report['shape_changes']} shape changes, "
          f"{res.replans} re-plans, wall contacts {contacts} -> {out}/report.json"
          + ("" if res.finished else f"; stopped early: {res.error}"), file=sys.stderr)
    return 0 if res.finished else 1
