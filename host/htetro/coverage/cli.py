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
from . import maps, udp_pose
from . import zones as zones_mod
from .edges import why_unreached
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
from .report import plot_coverage, unreached_report, write_json, write_trajectory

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


def _rect_arg(name: str) -> Any:
    def parse(text: str) -> tuple[float, float, float, float]:
        try:
            return zones_mod.parse_rect(text, name)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    return parse


def _pose_arg(text: str) -> str:
    if text in ("sensor", "odometry", "truth"):
        return text
    try:
        udp_pose.parse_spec(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(f"sensor, odometry, truth or udp:PORT, got {text!r} ({exc})",
                                         ) from None
    return text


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
    ap = OneLineParser(
        prog="htetro cover", formatter_class=argparse.RawDescriptionHelpFormatter,
        description="Plan a coverage of a ROS map (map_server YAML) and run it on the twin (default) or a\n"
                    "robot; poses in metres and radians in the map's frame.",
        epilog="examples:\n"
               "  htetro cover --example room --out cover-out\n"
               "  htetro cover --map cover-out/room.yaml --start 0.6,0.6,0 --out out --plan-only\n"
               "  htetro cover --map cover-out/room.yaml --start 0.6,0.6,0 --out out --port /dev/ttyACM0")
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
    from ..sim.config import sample_plants

    ap.add_argument("--plant", default=None,
                    help=f"plant file of the twin (TOML) or a sample: {', '.join(sample_plants())}")
    ap.add_argument("--avr", action="store_true", help="the twin runs firmware.elf in simavr")
    ap.add_argument("--port", default="sim",
                    help='"sim" (the twin, default) or a real robot: device or pyserial URL')
    ap.add_argument("--clearance", type=_bounded("--clearance", 0.0, MAX_CLEARANCE_M, "m"), default=0.02,
                    help="metres every planned pose keeps from obstacles (default %(default)s)")
    ap.add_argument("--zone", action="append", type=_rect_arg("--zone"), default=[], metavar="X0,Y0,X1,Y1",
                    help="clean only inside this rectangle (map frame, m; repeatable)")
    ap.add_argument("--no-go", action="append", type=_rect_arg("--no-go"), default=[], metavar="X0,Y0,X1,Y1",
                    help="no block may ever overlap this rectangle (map frame, m; repeatable); also from "
                         "NAME.zones.yaml next to the map")
    ap.add_argument("--speed", type=_bounded("--speed", 1e-3, MAX_SPEED_M_S, "m/s"), default=0.08,
                    help="block 1's speed along lanes and in travel, m/s (default %(default)s)")
    ap.add_argument("--pose", type=_pose_arg, default=None,
                    help="pose feedback: sensor (odometry fused with the twin's pose sensor; default on the "
                         "twin), odometry (the firmware's alone), udp:PORT (poses from a localisation system "
                         "as JSON lines {\"t\", \"x\", \"y\", \"heading\"} forwarded to the firmware's "
                         "fusion with Robot.send_pose; a real robot or the twin), truth (the plant's, for "
                         "measuring)")
    ap.add_argument("--sim-speed", type=sim_speed, default=DEFAULT_SIM_SPEED,
                    help="twin: simulated seconds per wall second (default %(default)s; it runs slower "
                         "when the machine cannot keep up, which changes nothing but the wall time)")
    ap.add_argument("--mcap", default=None, metavar="FILE",
                    help="record the run for Foxglove: the views' topics, the map as a grid, the covered "
                         "cells as they grow, the plans (needs the [viz] extra)")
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
        layer = zones_mod.load_layer(ns.map)
        given = zones_mod.Zones(tuple(ns.zone), tuple(ns.no_go)).merged(layer)
        occ, ns.forbidden, ns.zone_cells = zones_mod.apply(occ, given)
    except MapError as exc:
        raise _BadInput(str(exc)) from None
    ns.zones_given = given
    if ns.zone_cells is not None and not ns.zone_cells.any():
        raise _BadInput("no free cell of the map lies in any --zone")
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


def _planning_progress() -> Any:
    t0 = time.perf_counter()

    def say(msg: str) -> None:
        print(f"htetro cover: planning ({time.perf_counter() - t0:5.1f} s): {msg}", file=sys.stderr)

    return say


def _plan_only(ns: argparse.Namespace, occ: OccupancyMap, out: Path, start: Start) -> int:
    planner = Planner(occ, RobotGeometry(), _options(ns), progress=_planning_progress(),
                      targets=ns.zone_cells)
    try:
        plan = planner.plan(start, ns.shapes)
    except PlanError as exc:
        raise _BadInput(str(exc)) from None
    area = occ.free if ns.zone_cells is None else ns.zone_cells
    fraction = float((plan.predicted_covered & area).sum()) / max(1, int(area.sum()))
    report = {"map": str(ns.map), "shapes": ns.shapes, "backend": "plan only", **plan.summary(),
              "coverage_fraction": round(fraction, 4),
              **_zone_report(ns, occ, plan, start, RobotGeometry()),
              "regions": region_figures(occ, plan.reachable_any, plan.predicted_covered),
              "unreached": _unreached(occ, ns.clearance, RobotGeometry(), plan.reachable_any,
                                      plan.predicted_covered),
              "plan": [s.to_dict() for s in plan.steps]}
    write_json(out / "report.json", report)
    xy = np.array([(start.x_m, start.y_m)] + [(s.x_m, s.y_m) for s in plan.steps])
    lane_ends = [(s.x_m, s.y_m, s.heading_rad, s.shape_deg) for s in plan.steps if s.purpose == "lane"]
    plot_coverage(out / "coverage.png", occ, plan.predicted_covered, plan.reachable_any, xy,
                  _outlines(plan, start), footprints=lane_ends, no_go=ns.forbidden,
                  title=f"plan ({ns.shapes}): {fraction * 100:.1f}% of the free area"
                        + ("" if ns.zone_cells is None else " in the zones"))
    s = plan.summary()
    print(f"htetro cover: plan {ns.shapes}: {s['predicted_coverage_of_reachable'] * 100:.1f}% of the "
          f"reachable {s['reachable_area_m2']} m^2 ({s['predicted_coverage_of_free'] * 100:.1f}% of the free "
          f"{s['free_area_m2']} m^2), {s['predicted_time_s']} s, {s['shape_changes']} shape changes, planned "
          f"in {s['planning_s']} s -> {out}/report.json", file=sys.stderr)
    return 0


Outline = tuple[float, float, float, tuple[float, float, float]]


def _zone_report(ns: argparse.Namespace, occ: OccupancyMap, plan: Plan, start: Start,
                 geometry: RobotGeometry) -> dict[str, Any]:
    z = ns.zones_given
    if not z:
        return {}
    cell = occ.cell_area_m2
    out: dict[str, Any] = {"zones": [list(r) for r in z.clean], "no_go": [list(r) for r in z.no_go],
                           "no_go_area_m2": round(float(ns.forbidden.sum()) * cell, 3),
                           "plan_no_go_overlaps": zones_mod.plan_enters(occ, ns.forbidden, plan.steps, start,
                                                                        geometry)}
    if ns.zone_cells is not None:
        out["zone_free_area_m2"] = round(float(ns.zone_cells.sum()) * cell, 3)
    return out


def _unreached(occ: OccupancyMap, clearance_m: float, geometry: RobotGeometry, reachable: np.ndarray,
               covered: np.ndarray) -> dict[str, Any]:
    return unreached_report(occ, why_unreached(occ.free, occ.resolution_m, clearance_m,
                                               geometry.block_size_m, reachable, covered))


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
    elif pose_kind == "odometry" or pose_kind.startswith("udp:"):
        source = OdometryPose()  # with udp: the firmware's odometry fused with the forwarded poses
    else:
        source = FusedPose(TwinPoseSensor(world, **_sensor_settings(cfg), seed=cfg.seed))
    # The keepalive follows host_timeout_ms and the clock ratio (Robot derives it).
    robot = Robot.connect("sim", serial_port=port, speed=ns.sim_speed)
    try:
        # The host keeps wall time and the twin runs faster: the firmware's host timeout (500 ms of robot
        # time) would be a few wall milliseconds. For the twin run only it is set to its longest.
        robot.params.set("host_timeout_ms", 10000)
        backend = "avr" if ns.avr else "native"
        with _forwarder(ns, robot, source):
            return _execute(ns, occ, out, robot, geometry, source, recorder, backend=backend, plant=cfg,
                            hold=port.hold, pacer=pacer)
    finally:
        robot.close()


@contextlib.contextmanager
def _forwarder(ns: argparse.Namespace, robot: Any, source: Any) -> Any:
    """With ``--pose udp:PORT``: the forwarder of the localisation's poses, for the run's length."""
    ns.udp = None
    if not (ns.pose or "").startswith("udp:"):
        yield None
        return
    try:
        fwd = udp_pose.UdpPoseForwarder(ns.pose, robot.send_pose)
    except ValueError as exc:
        raise _BadInput(str(exc)) from None
    source.name = f"odometry fused with poses from {ns.pose}"
    print(f"htetro cover: forwarding poses from udp port {fwd.port} to the robot", file=sys.stderr)
    with fwd:
        ns.udp = fwd
        try:
            yield fwd
        finally:
            ns.udp = None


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
        source = OdometryPose()
        with _forwarder(ns, robot, source):
            return _execute(ns, occ, out, robot, geometry, source, None, backend=ns.port, plant=None)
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


def _recording(ns: argparse.Namespace, occ: OccupancyMap) -> Any:
    if ns.mcap is None:
        return None
    try:
        from .record import CoverRecording

        return CoverRecording(ns.mcap, occ, metadata={"map": str(ns.map), "shapes": ns.shapes})
    except ImportError as exc:
        raise _BadInput(f"--mcap needs the viz extra (foxglove-sdk): {exc}") from None
    except OSError as exc:
        raise _BadInput(f"--mcap: {exc}") from None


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
    planner = Planner(occ, geometry, _options(ns, hinge_rate), progress=_planning_progress(),
                      targets=ns.zone_cells)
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
    rec = _recording(ns, occ)
    ex = Executor(robot, planner, ns.shapes, source,
                  ExecOptions(speed_m_s=ns.speed, max_replans=ns.max_replans), progress=bar, hold=hold,
                  forbidden=ns.forbidden,
                  observer=None if rec is None else (lambda t: rec.frame(t, ex.result.believed_covered)),
                  on_plan=None if rec is None else (lambda p: rec.plan(p.steps)),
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
        if recorder is not None:  # the truth ends with the run, not after the recording is written
            recorder.active = False
        bar.done()
        if rec is not None:
            rec.close(ex.result.believed_covered)
        if pacer is not None:
            pacer.active = False
        for name, value in saved.items():
            with contextlib.suppress(HtetroError):
                robot.params.set(name, value)
    wall = time.perf_counter() - wall0
    reach = first.reachable_any
    free = occ.free if ns.zone_cells is None else ns.zone_cells
    no_go_contacts: int | None = None
    if recorder is not None:
        covered = recorder.covered
        rows = recorder.rows
        # the no-go cells are obstacles of the planned map: their overlaps are counted apart
        contacts: int | None = int((recorder.touched & ~ns.forbidden).sum())
        no_go_contacts = int((recorder.touched & ns.forbidden).sum())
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
        **({"pose_udp": ns.udp.figures()} if getattr(ns, "udp", None) is not None else {}),
        **({"no_go_contacts": no_go_contacts, "no_go_stops": res.no_go_stops,
            **_zone_report(ns, occ, first, start, geometry)} if ns.zones_given else {}),
        "replans": res.replans,
        "replan_reasons": res.replan_reasons,
        "finished": res.finished,
        "error": res.error,
        "wall_time_s": round(wall, 1),
        "seed": None if plant is None else plant.seed,
        "regions": region_figures(occ, reach, covered),
        "unreached": _unreached(occ, ns.clearance, geometry, reach, covered),
        "plan": first.summary(),
        "plans": res.plans,
    }
    write_json(out / "report.json", report)
    write_trajectory(out / "trajectory.csv", rows)
    if recorder is not None:  # what the robot believed, beside the truth (for diagnosing the feedback)
        write_trajectory(out / "believed.csv", [tuple(r) for r in res.believed_rows])  # type: ignore[misc]
    outlines = _outlines(first, start)
    every = max(1, len(rows) // 400, 30)  # a footprint every 3 s (rows are 0.1 s apart), at most 400
    prints = [(r[1], r[2], r[3], (r[4], r[5], r[6])) for r in rows[::every]]
    plot_coverage(out / "coverage.png", occ, covered, reach, path, outlines, geometry, no_go=ns.forbidden,
                  contacts=None if recorder is None else recorder.touched & ~ns.forbidden, footprints=prints,
                  title=f"{ns.shapes} on {backend}: {report['coverage_of_reachable'] * 100:.1f}% of the "
                        f"reachable area, {report['time_s']} s, contacts {contacts}")
    print(f"htetro cover: covered {report['coverage_of_reachable'] * 100:.1f}% of the reachable "
          f"{report['reachable_area_m2']} m^2 ({report['coverage_fraction'] * 100:.1f}% of the free "
          f"{report['free_area_m2']} m^2) in {report['time_s']} s, {report['shape_changes']} shape changes, "
          f"{res.replans} re-plans, wall contacts {contacts} -> {out}/report.json"
          + ("" if res.finished else f"; stopped early: {res.error}"), file=sys.stderr)
    return 0 if res.finished else 1
