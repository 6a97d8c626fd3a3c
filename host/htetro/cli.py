"""The ``htetro`` command line: talk to a robot (or the simulated one) from a shell or a script.

    htetro info                                  # $HTETRO_PORT, else the Mega on USB
    htetro --port sim info                       # the simulated robot, asked for by name
    htetro --port /dev/ttyACM0 shape 35 20 90    # degrees; waits with a progress bar
    htetro --port socket://127.0.0.1:5760 move 0.045 -0.785 0 --for 10
    htetro --json status                         # includes block 1's odometry pose
    htetro reset-pose 0 0 0                      # x m, y m, heading rad (defaults 0)

A user error (no such port, timeout, refused shape, fault) prints one line on stderr and exits 1.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import json
import math
import sys
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, TextIO

from . import __version__
from . import _cli_args as ca
from ._checks import finite_f32
from ._ports import NoPortFound
from .errors import HtetroError, InvalidArgument

EXIT_ERROR = 1
EXIT_USAGE = 2
EXIT_INTERRUPTED = 130
SIMULATED_NOTE = "htetro: the simulated robot (--port sim): no real robot is driven"


class CliError(HtetroError):
    """A problem with what the user asked for, reported as one line."""


# --------------------------------------------------------------------------------------- output


def _emit(args: argparse.Namespace, obj: Any, text: str | None = None, out: TextIO | None = None) -> None:
    out = out or sys.stdout
    if isinstance(obj, dict) and _simulated(args):
        obj = {**obj, "simulated": True}  # every answer about the simulated robot says so
    if args.json:
        out.write(json.dumps(obj, default=_json_default) + "\n")
    else:
        out.write((text if text is not None else str(obj)) + "\n")
    out.flush()


def _json_default(o: Any) -> Any:
    if hasattr(o, "to_dict"):
        return o.to_dict()
    if isinstance(o, tuple | set):
        return list(o)
    return str(o)


def _fmt_angles(a: Sequence[float]) -> str:
    return " ".join(f"{x:7.2f}" for x in a)


# ------------------------------------------------------------------------------------ connecting


def _port(args: argparse.Namespace) -> str:
    """--port, else $HTETRO_PORT, else the one Mega on USB (NoPortFound: exit 2, naming --port sim)."""
    if args.port is None:
        from ._robot import default_port

        args.port = default_port()
    return str(args.port)


def _simulated(args: argparse.Namespace) -> bool:
    return getattr(args, "port", None) == "sim"


def _connect(args: argparse.Namespace) -> Any:
    from ._robot import Robot

    port = _port(args)
    sim: dict[str, Any] = {}
    if port == "sim":
        print(SIMULATED_NOTE, file=sys.stderr, flush=True)
        if args.sim_speed is not None:
            sim["speed"] = args.sim_speed  # the keepalive follows the simulated clock
    robot = Robot.connect(port, baudrate=args.baud, timeout_s=args.timeout, boot_wait_s=args.boot_wait,
                          **sim)
    _warn_if_older(robot.info.firmware_version)
    return robot


def _version_tuple(text: str) -> tuple[int, ...]:
    parts = []
    for piece in text.split("."):
        digits = "".join(c for c in piece if c.isdigit())
        parts.append(int(digits) if digits else 0)
    return tuple(parts)


def _warn_if_older(firmware_version: str) -> None:
    """The protocol hash must match (else the connection is refused); a firmware of an older
    release than this host still works, but may lack what the host offers."""
    if _version_tuple(firmware_version) < _version_tuple(__version__):
        print(f"htetro: warning: the firmware is {firmware_version}, older than this host ({__version__}); "
              "`htetro flash` updates it", file=sys.stderr)


# -------------------------------------------------------------------------------------- commands


def cmd_ports(args: argparse.Namespace) -> int:
    from serial.tools import list_ports

    rows = []
    for info in sorted(list_ports.comports(), key=lambda i: i.device):
        rows.append({"device": info.device, "description": info.description, "hwid": info.hwid})
    # /dev/serial/by-id names survive re-plugging; show them when they exist.
    try:
        from pathlib import Path

        by_id = Path("/dev/serial/by-id")
        if by_id.is_dir():
            for link in sorted(by_id.iterdir()):
                target = str(link.resolve())
                for r in rows:
                    if r["device"] == target:
                        r["by_id"] = str(link)
    except OSError:
        pass
    if args.json:
        _emit(args, rows)
    elif not rows:
        print("no serial ports found (the simulated robot is always there: --port sim)")
    else:
        for r in rows:
            print(f"{r.get('by_id', r['device'])}\t{r['description']}")
    return 0


def cmd_scan(args: argparse.Namespace) -> int:
    with _connect(args) as robot:
        report = robot.scan()
        _emit(args, report.to_dict(), report.text())
    return 0


def cmd_info(args: argparse.Namespace) -> int:
    with _connect(args) as robot:
        info = robot.info
        latest = robot.latest()
        state = latest.state if latest is not None else info.state
        text = "\n".join(
            [
                f"port              {info.port}",
                f"firmware          {info.firmware_version} (build {info.build_id:08x})",
                f"protocol          {info.protocol_hash:08x} (matches this host)",
                f"parameter table   {info.param_table_hash:08x}, {info.param_count} parameters",
                f"reset cause       {info.reset_cause}",
                f"state             {state}",
                f"control period    {info.control_period_s * 1000:g} ms",
                f"max payload       {info.max_payload} bytes",
            ]
        )
        _emit(args, {**info.to_dict(), "state": state}, text)
    return 0


# Bits of the fault mask that report a condition, not a fault: shown as a note, not among the faults.
_FAULT_NOTES = {
    "PARAMS_DEFAULTED": "no saved parameters in the EEPROM, defaults in use: normal on a fresh twin or a "
                        "new board ('htetro param save' stores the present set); on a board that had "
                        "saved them, the image was corrupt",
}


def _status_text(t: Any) -> str:
    faults = ", ".join(f for f in t.faults if f not in _FAULT_NOTES) or "none"
    notes = [f"note       {f}: {_FAULT_NOTES[f]}" for f in t.faults if f in _FAULT_NOTES]
    rc, enc = t.buses["roboclaw"], t.buses["encoder"]
    return "\n".join(
        [
            f"state      {t.state}   faults: {faults}",
            *notes,
            f"hinges     {_fmt_angles(t.theta_deg)} deg   target {_fmt_angles(t.target_deg)} deg",
            f"block 1    vx {t.block1_twist_cmd[0]:.3f} m/s  vy {t.block1_twist_cmd[1]:.3f} m/s  "
            f"omega {t.block1_twist_cmd[2]:.3f} rad/s",
            _pose_text(t),
            f"wheels     cmd {list(t.wheel_cmd_qpps)}",
            f"           meas {list(t.wheel_meas_qpps)}",
            _health_text(t),
            f"loop       last {t.loop_last_us} us  max {t.loop_max_us} us  overruns {t.overruns}",
            f"roboclaws  {rc['transactions']} transactions, {rc['crc_errors']} CRC errors, "
            f"{rc['timeouts']} timeouts",
            f"encoders   {enc['transactions']} transactions, {enc['crc_errors']} CRC errors, "
            f"{enc['timeouts']} timeouts",
            f"link       {t.link['rx_frames']} frames in, {t.link['rx_errors']} bad, "
            f"{t.link['rx_duplicates']} duplicates, {t.link['tx_dropped']} reports dropped",
            f"time       {t.time_s:.3f} s, cycle {t.cycle}",
        ]
    )


def _health_text(t: Any) -> str:
    battery = f"battery {t.battery_v:.1f} V" if t.battery_v > 0 else "battery not read yet"
    parts = [battery]
    if t.roboclaw_errors:
        parts.append("error bits from Roboclaw " + ", ".join(f"0x{a:02x}" for a in t.roboclaw_errors))
    if t.stalled_wheel:
        parts.append(f"wheel {t.stalled_wheel} stalled")
    return "health     " + "   ".join(parts)


def _pose_text(t: Any) -> str:
    gap = "  (GAP: wheel readings were missed since the last reset)" if "GAP" in t.odom_flags else ""
    if t.pose is None:
        why = "a block-1 wheel is not driven" if "UNMAPPED" in t.odom_flags else "no fresh wheel readings"
        return f"pose       invalid ({why}){gap}"
    x, y, heading = t.pose
    return f"pose       x {x:.3f} m  y {y:.3f} m  heading {math.degrees(heading):.1f} deg{gap}"


def cmd_reset_pose(args: argparse.Namespace) -> int:
    with _connect(args) as robot:
        robot.reset_pose(args.x, args.y, args.heading)
        _emit(args, {"ok": True, "command": "reset_pose", "pose": [args.x, args.y, args.heading]},
              f"reset_pose: ok (x {args.x:g} m, y {args.y:g} m, heading {args.heading:g} rad)")
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    with _connect(args) as robot:
        t = robot.status()
        _emit(args, t.to_dict(), _status_text(t))
    return 0


class _ProgressBar:
    """One line on stderr, redrawn per telemetry frame, only on a terminal (or when forced)."""

    WIDTH = 30

    def __init__(self, target_deg: Sequence[float], stream: TextIO, enabled: bool) -> None:
        self.target = list(target_deg)
        self.stream = stream
        self.enabled = enabled
        self.start_err: float | None = None

    def __call__(self, t: Any) -> None:
        err = max(abs(a - b) for a, b in zip(t.theta_deg, self.target, strict=True))
        if self.start_err is None or err > self.start_err:
            self.start_err = max(err, 1e-9)
        frac = 1.0 - err / self.start_err
        if not self.enabled:
            return
        n = round(frac * self.WIDTH)
        bar = "#" * n + "-" * (self.WIDTH - n)
        self.stream.write(
            f"\r[{bar}] {frac * 100:5.1f}%  {_fmt_angles(t.theta_deg)} deg  {t.state:<13}"
        )
        self.stream.flush()

    def done(self) -> None:
        if self.enabled:
            self.stream.write("\n")
            self.stream.flush()


def cmd_shape(args: argparse.Namespace) -> int:
    angles = [args.t1, args.t2, args.t3]
    with _connect(args) as robot:
        if args.no_wait:
            robot.reconfigure(angles, wait=False)
            _emit(args, {"target_deg": angles, "waited": False}, f"shape {angles} accepted")
            return 0
        bar = _ProgressBar(angles, sys.stderr, enabled=not args.json and sys.stderr.isatty())
        try:
            t = robot.reconfigure(angles, wait=True, timeout=args.wait_timeout, progress=bar)
        finally:
            bar.done()
        assert t is not None
        _emit(
            args,
            {"target_deg": angles, "theta_deg": list(t.theta_deg), "state": t.state, "waited": True},
            f"settled at {_fmt_angles(t.theta_deg)} deg ({t.state})",
        )
    return 0


def cmd_move(args: argparse.Namespace) -> int:
    with _connect(args) as robot:
        if args.duration is not None:
            robot.move(args.v, args.phi, args.omega, duration=args.duration)
            _emit(args, {"moved_s": args.duration}, f"moved for {args.duration:g} s, stopped")
            return 0
        # No duration: keep the link alive (and the robot moving) until Ctrl-C, then stop.
        robot.move(args.v, args.phi, args.omega)
        if not args.json:
            print("moving; Ctrl-C to stop", file=sys.stderr)
        start = time.monotonic()
        try:
            while True:
                t = robot.status(timeout=2.0)
                if t.state in ("FAULT", "ESTOP"):
                    from .errors import FaultError

                    raise FaultError(t.state, t.faults)
        except KeyboardInterrupt:
            robot.stop()
            _emit(args, {"moved_s": time.monotonic() - start}, "stopped")
    return 0


def _simple(name: str) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        with _connect(args) as robot:
            getattr(robot, name)()
            _emit(args, {"ok": True, "command": name}, f"{name}: ok")
        return 0

    return run


MONITOR_COLUMNS = [
    "host_s", "time_s", "cycle", "state", "faults",
    "theta1_deg", "theta2_deg", "theta3_deg", "target1_deg", "target2_deg", "target3_deg",
    "vx_m_s", "vy_m_s", "omega_rad_s", "loop_last_us", "loop_max_us", "overruns",
    *[f"wheel{i}_cmd_qpps" for i in range(16)], *[f"wheel{i}_meas_qpps" for i in range(16)],
]


def _monitor_row(t: Any, t0: float) -> list[Any]:
    return [
        round(t.received_s - t0, 4), t.time_s, t.cycle, t.state, "|".join(t.faults),
        *[round(a, 3) for a in t.theta_deg], *[round(a, 3) for a in t.target_deg],
        *[round(v, 5) for v in t.block1_twist_cmd], t.loop_last_us, t.loop_max_us, t.overruns,
        *t.wheel_cmd_qpps, *t.wheel_meas_qpps,
    ]


def cmd_monitor(args: argparse.Namespace) -> int:
    rows: list[list[Any]] = []
    csv_file = open(args.csv, "w", newline="", encoding="utf-8") if args.csv else None  # noqa: SIM115
    recorder = None
    try:
        writer = csv.writer(csv_file) if csv_file else None
        if writer:
            writer.writerow(MONITOR_COLUMNS)
        with _connect(args) as robot:
            robot.on_event(lambda e: print(f"event: {e}", file=sys.stderr))
            if args.mcap:
                recorder = _open_recorder(args.mcap, robot)
                robot.on_event(recorder.event)
            end = None if args.duration is None else time.monotonic() + args.duration
            t0 = time.monotonic()
            try:
                for t in robot.telemetry(every=args.every):
                    row = _monitor_row(t, t0)
                    if args.plot:  # kept only for the plot: without it memory stays flat
                        rows.append(row)
                    if writer:
                        writer.writerow(row)
                    if recorder is not None:
                        recorder.telemetry(t)
                    if args.json:
                        _emit(args, t.to_dict())
                    elif not args.quiet:
                        faults = ",".join(f for f in t.faults if f not in _FAULT_NOTES) or "-"
                        print(f"{t.time_s:10.3f} {t.state:<13} {_fmt_angles(t.theta_deg)}  faults {faults}")
                    if end is not None and time.monotonic() >= end:
                        break
            except KeyboardInterrupt:
                pass
    finally:
        if csv_file:
            csv_file.close()
        if recorder is not None:
            recorder.close()
            print(f"monitor: {recorder.topics.frames} frames recorded to {args.mcap}", file=sys.stderr)
    if args.plot:
        _plot(rows, args.plot)
    return 0


def _plot(rows: list[list[Any]], path: str) -> None:
    if not rows:
        raise CliError("no telemetry received: nothing to plot")
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    col = {name: i for i, name in enumerate(MONITOR_COLUMNS)}
    t = [r[col["time_s"]] for r in rows]
    fig, (ax1, ax2) = plt.subplots(2, 1, sharex=True, figsize=(8, 6))
    for k in (1, 2, 3):
        line = ax1.plot(t, [r[col[f"theta{k}_deg"]] for r in rows], label=f"theta{k}")[0]
        ax1.plot(t, [r[col[f"target{k}_deg"]] for r in rows], "--", color=line.get_color(), lw=0.8)
    ax1.set_ylabel("hinge angle [deg]")
    ax1.legend(loc="best")
    for i in range(16):
        ax2.plot(t, [r[col[f"wheel{i}_meas_qpps"]] for r in rows], lw=0.6)
    ax2.set_ylabel("measured wheel speed [qpps]")
    ax2.set_xlabel("firmware time [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def _viz(module: str) -> Any:
    """A module of htetro.viz; the Foxglove ones need the [viz] extra: say so in one line."""
    import importlib

    try:
        return importlib.import_module(f"htetro.viz.{module}")
    except ImportError as exc:
        raise CliError(str(exc)) from None


def _listen_address(text: str) -> tuple[str, int]:
    """argparse type of --listen: HOST:PORT, port 0 for any free one."""
    host, sep, port = text.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 <= int(port) <= 65535:
        raise argparse.ArgumentTypeError(
            f"{text!r}: want HOST:PORT (e.g. 127.0.0.1:8765; port 0: any free one)")
    return host.strip("[]"), int(port)


def _tracker(robot: Any) -> Any:
    scene = _viz("scene")
    return scene.Tracker(scene.Geometry.from_robot(robot))


def _open_recorder(path: str, robot: Any) -> Any:
    record = _viz("record")
    try:
        return record.Recorder(path, _tracker(robot), metadata={"port": robot.info.port,
                                                                 "firmware": robot.info.firmware_version})
    except record.RecordError as exc:
        raise CliError(str(exc)) from None


def _access_options(sp: argparse.ArgumentParser) -> None:
    """Who may use a view: its token, read-only, extra origins and host names."""
    sp.add_argument("--token-file", metavar="FILE",
                    help="a secret on one line; needed to listen beyond loopback (clients send it as "
                         "?token=, 'Authorization: Bearer' or the page's cookie)")
    sp.add_argument("--read-only", action="store_true", help="observers only: no command is taken")
    sp.add_argument("--allow-origin", action="append", default=[], metavar="ORIGIN",
                    help="a web origin (scheme://host[:port]) whose pages may connect too; repeatable")
    sp.add_argument("--allow-host", action="append", default=[], metavar="NAME",
                    help="a host name clients may use for this server besides its addresses; repeatable")


def _access(args: argparse.Namespace, origins: Sequence[str] = ()) -> Any:
    """The view's access rules from its options (AccessError, one line, when they cannot be met)."""
    from ._access import Access, read_token_file

    token = read_token_file(args.token_file) if args.token_file else None
    return Access(args.listen[0], token=token, read_only=args.read_only,
                  allowed_origins=[*origins, *args.allow_origin], allowed_hosts=args.allow_host)


def _token_hint(access: Any) -> str:
    return " (add ?token=SECRET, the token file's line)" if access.token is not None else ""


RECONNECT_EVERY_S = 1.0


class _Serving:
    """The robot a view serves, connected again (same options) whenever its link fails: the view
    stays up meanwhile, its pages told, its E-STOP answering that the robot is not reachable."""

    def __init__(self, args: argparse.Namespace, name: str) -> None:
        self.args = args
        self.name = name
        self.robot = _connect(args)

    def run(self, view: Any) -> int:
        """``view.run`` until --for or Ctrl-C (which propagates); returns the frames published."""
        from .errors import PortError

        end = None if self.args.duration is None else time.monotonic() + self.args.duration
        frames = 0
        while True:
            left = None if end is None else max(0.0, end - time.monotonic())
            try:
                frames += view.run(left)
                return frames
            except PortError as exc:
                print(f"{self.name}: the robot's link failed ({exc}); connecting again", file=sys.stderr,
                      flush=True)
                view.link_lost(str(exc))
                self.robot.close()
                if not self._reconnect(end):
                    return frames
                view.attach(self.robot)
                print(f"{self.name}: connected again to {self.robot.info.port}", file=sys.stderr, flush=True)

    def _reconnect(self, end: float | None) -> bool:
        while end is None or time.monotonic() < end:
            try:
                self.robot = _connect(self.args)
                return True
            except HtetroError:
                time.sleep(RECONNECT_EVERY_S)
        return False

    def close(self) -> None:
        self.robot.close()


def cmd_bridge(args: argparse.Namespace) -> int:
    bridge_mod = _viz("bridge")
    host, port = args.listen
    access = _access(args, bridge_mod.FOXGLOVE_ORIGINS)
    serving = _Serving(args, "bridge")
    try:
        robot = serving.robot
        bridge = bridge_mod.Bridge(robot, host, port, tracker=_tracker(robot), mcap=args.mcap, access=access)
        try:
            print(f"bridge: Foxglove WebSocket on {bridge.url}{_token_hint(access)} for {robot.info.port} "
                  f"(Foxglove: Open connection > Foxglove WebSocket){' read-only' * args.read_only}; "
                  "Ctrl-C to stop", file=sys.stderr, flush=True)
            _emit(args, {"url": bridge.url, "topics": list(bridge_mod.ALL_TOPICS)}, bridge.url)
            try:
                n = serving.run(bridge)
            except KeyboardInterrupt:
                n = bridge.topics.frames
        finally:
            bridge.close()
        print(f"bridge: {n} frames published", file=sys.stderr)
    finally:
        serving.close()
    return 0


def cmd_dash(args: argparse.Namespace) -> int:
    dash_mod = _viz("dash")
    host, port = args.listen
    access = _access(args)
    if args.mcap:
        return _dash_recording(args, dash_mod, host, port, access)
    serving = _Serving(args, "dash")
    try:
        robot = serving.robot
        dash = dash_mod.Dashboard(robot, host, port, tracker=_tracker(robot), access=access)
        try:
            print(f"dash: open {dash.url}{_token_hint(access)} in a browser ({robot.info.port})"
                  f"{' read-only' * args.read_only}; Ctrl-C to stop", file=sys.stderr, flush=True)
            _emit(args, {"url": dash.url}, dash.url)
            with contextlib.suppress(KeyboardInterrupt):
                serving.run(dash)
        finally:
            dash.close()
    finally:
        serving.close()
    return 0


def _dash_recording(args: argparse.Namespace, dash_mod: Any, host: str, port: int, access: Any) -> int:
    """``htetro dash --mcap FILE``: a recording played into the dashboard (no robot)."""
    replay = _viz("replay")
    try:
        recording = replay.read(args.mcap)
    except replay.RecordingError as exc:
        raise CliError(str(exc)) from None
    scene = _viz("scene")
    info = {**recording.metadata, "recording": recording.path.name, "speed": args.speed,
            "frames": len(recording.frames)}
    dash = dash_mod.Dashboard(None, host, port, tracker=scene.Tracker(recording.geometry), info=info,
                              access=access)
    try:
        print(f"dash: open {dash.url} in a browser (recording {args.mcap}: {len(recording.frames)} "
              f"frames, {recording.duration_s:.1f} s at {args.speed:g}x); Ctrl-C to stop",
              file=sys.stderr, flush=True)
        _emit(args, {"url": dash.url, "frames": len(recording.frames)}, dash.url)
        timer = threading.Timer(args.duration, dash.close) if args.duration is not None else None
        if timer is not None:
            timer.daemon = True
            timer.start()
        with contextlib.suppress(KeyboardInterrupt):
            dash.play(recording, args.speed)
            dash.wait()  # the last frame stays on the page until Ctrl-C or --for
    finally:
        dash.close()
    return 0


def _mqtt_module() -> Any:
    import importlib

    return importlib.import_module("htetro.mqtt")


def _pose_arg(text: str) -> tuple[float, float, float]:
    """argparse type of --start: X,Y,HEADING (m, m, rad)."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"{text!r}: want X,Y,HEADING (m, m, rad), e.g. 0.6,0.6,0")
    x, y, h = (ca.wire_f32(v) for v in parts)
    return x, y, h


def cmd_mqtt(args: argparse.Namespace) -> int:
    mqtt = _mqtt_module()
    mqtt.parse_broker(args.mqtt)  # a wrong address is refused before the robot is opened
    if (args.map is None) != (args.start is None):
        raise CliError("a coverage needs both --map MAP.yaml and --start X,Y,HEADING")
    serving = _Serving(args, "mqtt")
    try:
        robot = serving.robot
        coverage = None if args.map is None else mqtt.CoverageJob(robot, args.map, args.start, args.shapes)
        link = mqtt.MqttLink(robot, args.mqtt, robot_id=args.id, discovery_prefix=args.discovery_prefix,
                             coverage=coverage, read_only=args.read_only)
        try:
            print(f"mqtt: {robot.info.port} on {args.mqtt} as {link.base}/ (Home Assistant discovery under "
                  f"{args.discovery_prefix}/){' read-only' * args.read_only}; Ctrl-C to stop",
                  file=sys.stderr, flush=True)
            _emit(args, {"broker": args.mqtt, "base": link.base}, link.base)
            with contextlib.suppress(KeyboardInterrupt):
                serving.run(link)
        finally:
            link.close()
    finally:
        serving.close()
    return 0


def cmd_param(args: argparse.Namespace) -> int:
    with _connect(args) as robot:
        params = robot.params
        if args.action == "list":
            specs = list(params.specs().values())
            text = "\n".join(
                f"{s.name:<18} {s.value!s:>12} {s.unit:<7} [{s.min:g} .. {s.max:g}] default {s.default}"
                for s in specs
            )
            _emit(args, [s.to_dict() for s in specs], text)
        elif args.action == "get":
            name = _need(args.name, "param get NAME")
            value = params[name]
            _emit(args, {"name": name, "value": value}, f"{name} = {value} {params.info(name).unit}")
        elif args.action == "set":
            name = _need(args.name, "param set NAME VALUE")
            raw = _need(args.value, "param set NAME VALUE")
            value = _parse_value(raw, params.info(name).type)
            in_force = params.set(name, value)
            text = f"{name} = {in_force} (in force; 'param save' keeps it)"
            _emit(args, {"name": name, "value": in_force}, text)
        elif args.action in ("save", "load", "reset"):
            getattr(params, args.action)()
            _emit(args, {"ok": True, "action": args.action}, f"param {args.action}: ok")
        elif args.action == "dump":
            from ._param_file import snapshot, write_dump

            path = _need(args.name, "param dump FILE")
            dump = snapshot(robot)
            write_dump(path, dump)
            _emit(args, {"file": path, "count": len(dump["params"])},
                  f"param dump: {len(dump['params'])} parameters -> {path}")
        elif args.action == "restore":
            from ._param_file import read_dump, restore

            path = _need(args.name, "param restore FILE")
            result = restore(robot, read_dump(path), where=f"param restore {path}")
            _emit(args, {"file": path, "written": result.written, "not_in_file": result.added},
                  f"param restore: {len(result.written)} changed and saved"
                  + (f" ({', '.join(result.written)})" if result.written else ""))
    return 0


def _need(value: str | None, usage: str) -> str:
    if value is None:
        raise CliError(f"usage: htetro {usage}")
    return value


def _parse_value(raw: str, type_name: str) -> float | int | bool:
    low = raw.strip().lower()
    if type_name == "BOOL":
        if low in ("1", "true", "on", "yes"):
            return True
        if low in ("0", "false", "off", "no"):
            return False
        raise InvalidArgument(f"{raw!r} is not a boolean (use 0/1, true/false)")
    v = finite_f32(f"value {raw!r}", raw.strip())
    if type_name == "INT":
        if v != math.floor(v):
            raise InvalidArgument(f"{raw!r} is not an integer")
        return int(v)
    return v


def cmd_calibrate(args: argparse.Namespace) -> int:
    from . import _calibrate as cal

    if args.here is None:
        raise CliError("usage: htetro calibrate hinges --here A B C [--apply]: the angles (deg) the robot's "
                       "hinges are placed at")
    with _connect(args) as robot:
        zeros = cal.zeros_here(robot, tuple(args.here))
        changes = cal.proposed(zeros)
        applied = bool(args.apply and changes)
        if applied:
            cal.apply(robot, changes)
        _emit(args, cal.report(zeros, changes, applied), cal.text(zeros, changes, applied))
    return 0


def cmd_flash(args: argparse.Namespace) -> int:
    from ._flash import flash

    port = _port(args)
    if port == "sim":
        raise CliError("flash needs the Mega's port (--port /dev/ttyACM0, socket:// or rfc2217://), "
                       "not the simulated robot")
    saved = None if args.dry_run or not port or args.no_params else _params_before_flash(args)
    for line in flash(port=port, hex_path=args.hex, dry_run=args.dry_run, use_pio=args.pio):
        _emit(args, {"step": line, "dry_run": args.dry_run}, line)
    if saved is not None:
        _params_after_flash(args, saved)
    return 0


FLASH_REBOOT_TIMEOUT_S = 10.0  # the bootloader leaves at avrdude's end; the firmware boots at once


def _params_before_flash(args: argparse.Namespace) -> dict[str, Any] | None:
    """The parameters of the firmware now on the board, to put back after the flash. A board that
    does not answer (blank, another firmware) is flashed anyway: there is nothing to keep."""
    from ._param_file import snapshot

    try:
        with _connect(args) as robot:
            saved = snapshot(robot)
    except HtetroError as exc:
        print(f"htetro flash: parameters not saved ({exc}); flashing anyway", file=sys.stderr)
        return None
    _emit(args, {"step": "params saved", "count": len(saved["params"])},
          f"saved {len(saved['params'])} parameters (table {saved['param_table_hash']})")
    return saved


def _params_after_flash(args: argparse.Namespace, saved: dict[str, Any]) -> None:
    from ._param_file import keep_after_flash

    deadline = time.monotonic() + FLASH_REBOOT_TIMEOUT_S
    while True:
        try:
            with _connect(args) as robot:
                keep = keep_after_flash(robot, saved)
            break
        except HtetroError as exc:
            if time.monotonic() > deadline:
                raise CliError(f"the new firmware did not answer after the flash: {exc}") from None
            time.sleep(0.2)
    put_back = f" ({len(keep.written)} of them put back: {', '.join(keep.written)})" if keep.written else ""
    lines = [f"parameters kept: {len(keep.kept)}{put_back}"]
    for label, names in (("reset to default (the old value does not fit)", keep.reset),
                         ("new (default)", keep.new), ("gone", keep.gone)):
        if names:
            lines.append(f"parameters {label}: {', '.join(names)}")
    _emit(args, {"step": "params kept", **keep.to_dict()}, "\n".join(lines))


def _delegate(module: str, what: str) -> Callable[[argparse.Namespace], int]:
    def run(args: argparse.Namespace) -> int:
        import importlib

        try:
            mod = importlib.import_module(module)
        except ImportError as exc:
            raise CliError(f"'{what}' is not available in this installation ({exc})") from None
        result = mod.main(list(args.rest))
        return int(result or 0)

    return run


def cmd_daemon(args: argparse.Namespace) -> int:
    from ._daemon import Daemon, DaemonError, check_listen

    host, _, port_text = args.listen.rpartition(":")
    host = host.strip("[]")
    if not host or not port_text.isdigit() or not 0 <= int(port_text) <= 65535:
        raise CliError(f"--listen {args.listen}: give HOST:PORT, e.g. 127.0.0.1:7770")
    token = None
    if args.token_file is not None:
        token = Path(args.token_file).read_text(encoding="utf-8").strip()
        if not token:
            raise CliError(f"--token-file {args.token_file}: the file is empty")
    try:
        check_listen(host, token)  # before the robot is opened: nothing to undo
    except DaemonError as exc:
        raise CliError(str(exc)) from None
    if args.mqtt is not None:
        _mqtt_module().parse_broker(args.mqtt)  # a wrong address is refused before the robot is opened
    with _connect(args) as robot:
        try:
            daemon = Daemon(robot, (host, int(port_text)), token=token,
                            announce_port=None if args.port == "sim" else args.port)
        except DaemonError as exc:
            raise CliError(str(exc)) from None
        mqtt = _DaemonMqtt(args, daemon.url, token) if args.mqtt is not None else None

        def ready() -> None:
            print(f"htetro daemon: {args.port} on {daemon.url} "
                  f"({'token required' if token else 'no token: this machine only'}); Ctrl-C to stop",
                  file=sys.stderr, flush=True)
            if mqtt is not None:
                mqtt.start()

        try:
            daemon.serve_forever(on_ready=ready)
        except KeyboardInterrupt:
            pass
        finally:
            if mqtt is not None:
                mqtt.stop()
            daemon.close()
    return 0


class _DaemonMqtt:
    """``daemon --mqtt``: the MQTT link as one more client of the daemon (named ``mqtt`` in its log),
    in a thread of its own. A failure is printed with its traceback and ends the MQTT link only: the
    daemon and its other clients go on."""

    def __init__(self, args: argparse.Namespace, daemon_url: str, token: str | None) -> None:
        from urllib.parse import quote

        self._args = args
        self._url = daemon_url + "?client=mqtt" + (f"&token={quote(token)}" if token else "")
        self._stopping = threading.Event()
        self._link: Any = None
        self._thread = threading.Thread(target=self._run, name="htetro-daemon-mqtt", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stopping.set()
        link = self._link
        if link is not None:
            link.close()
        self._thread.join(5.0)

    def _run(self) -> None:
        import traceback

        from ._robot import Robot

        mqtt = _mqtt_module()
        try:
            with Robot.connect(self._url) as robot:
                self._link = mqtt.MqttLink(robot, self._args.mqtt, robot_id=self._args.mqtt_id)
                print(f"htetro daemon: on {self._args.mqtt} as {self._link.base}/ (Home Assistant "
                      "discovery)", file=sys.stderr, flush=True)
                if not self._stopping.is_set():
                    self._link.run()  # until stop() closes it
        except mqtt.MqttError as exc:  # the broker's address or answer: one line, the daemon goes on
            print(f"htetro daemon: no MQTT link: {exc}", file=sys.stderr, flush=True)
        except Exception:
            if not self._stopping.is_set():
                print("htetro daemon: the MQTT link failed and is ended (the daemon goes on):\n"
                      + traceback.format_exc(), file=sys.stderr, flush=True)


def _demo(args: argparse.Namespace) -> int:
    """``htetro demo``: the simulator's demo, with the views' MCAP recorder when they are installed."""
    import importlib

    try:
        demo = importlib.import_module("htetro.sim.demo")
    except ImportError as exc:
        raise CliError(f"'demo' is not available in this installation ({exc})") from None
    try:
        from .viz.record import record_case
    except ImportError:
        return int(demo.main(list(args.rest)) or 0)  # says so itself if --mcap was asked for
    return int(demo.main(list(args.rest), recorder=record_case) or 0)


# ---------------------------------------------------------------------------------------- parser


def build_parser() -> argparse.ArgumentParser:
    from ._cli_help import HelpfulParser, describe
    from ._robot import DEFAULT_BAUD

    ap = ca.OneLineParser(prog="htetro", description="Command the hTetro robot or its simulation.")
    ap.add_argument("--port", default=None,
                    help='device, pyserial URL (socket://host:port, rfc2217://host:port, loop://) or "sim" '
                         "for the simulated robot (default: $HTETRO_PORT, else the one Arduino Mega on USB)")
    ap.add_argument("--boot-wait", type=ca.seconds_or_zero, default=None, metavar="S",
                    help="seconds to wait for the board's boot after opening the port (default 2.5 on a "
                         "serial device or rfc2217://, else 0)")
    ap.add_argument("--baud", type=ca.baud, default=DEFAULT_BAUD,
                    help="serial baud rate (default %(default)s)")
    ap.add_argument("--timeout", type=ca.seconds, default=5.0,
                    help="seconds to wait for the firmware's hello")
    ap.add_argument("--sim-speed", type=ca.sim_speed, default=None,
                    help="with --port sim: simulated seconds per wall second (default 1)")
    ap.add_argument("--json", action="store_true", help="machine-readable output, one JSON document a line")
    ap.add_argument("--version", action="version", version=f"htetro {__version__}")
    sub = ap.add_subparsers(dest="command", metavar="COMMAND", required=True, parser_class=HelpfulParser)

    sub.add_parser("ports", help="list serial ports").set_defaults(func=cmd_ports)
    sub.add_parser("info", help="firmware version, protocol, reset cause").set_defaults(func=cmd_info)
    sub.add_parser("scan", help="every Roboclaw address and hinge encoder on the buses, and what to check "
                   "for a missing one").set_defaults(func=cmd_scan)
    sub.add_parser("status", help="one telemetry frame, readable").set_defaults(func=cmd_status)

    sp = sub.add_parser("shape", help="reconfigure to three hinge angles (degrees)")
    for n in ("t1", "t2", "t3"):
        sp.add_argument(n, type=ca.angle_deg, help=f"hinge {n[1]} angle, degrees")
    sp.add_argument("--no-wait", action="store_true", help="return once the firmware accepted the shape")
    sp.add_argument("--wait-timeout", type=ca.seconds, default=180.0, help="seconds to wait for settling")
    sp.set_defaults(func=cmd_shape)

    mp = sub.add_parser("move", help="move as a rigid body: V m/s, PHI rad, OMEGA rad/s")
    mp.add_argument("v", type=ca.wire_f32, help="block 1's speed, m/s")
    mp.add_argument("phi", type=ca.wire_f32, help="direction of travel in block 1's frame, rad")
    mp.add_argument("omega", type=ca.wire_f32, help="turn rate, rad/s")
    mp.add_argument("--for", dest="duration", type=ca.seconds_or_zero, default=None,
                    help="seconds (at most 1800) on the robot's clock; the firmware stops by itself "
                         "then, host or no host (default: until Ctrl-C)")
    mp.set_defaults(func=cmd_move)

    for name, text in (("stop", "stop moving, hold the shape"), ("estop", "emergency stop"),
                       ("clear", "clear a fault or e-stop")):
        sub.add_parser(name, help=text).set_defaults(func=_simple(name))

    rp = sub.add_parser("reset-pose", help="set the odometry pose of block 1: [X Y HEADING] (m, m, rad)")
    rp.add_argument("x", type=ca.wire_f32, nargs="?", default=0.0, help="m (default 0)")
    rp.add_argument("y", type=ca.wire_f32, nargs="?", default=0.0, help="m (default 0)")
    rp.add_argument("heading", type=ca.wire_f32, nargs="?", default=0.0, help="rad (default 0)")
    rp.set_defaults(func=cmd_reset_pose)

    mo = sub.add_parser("monitor", help="stream telemetry")
    mo.add_argument("--csv", metavar="FILE", help="write every frame to a CSV file")
    mo.add_argument("--plot", metavar="FILE", help="plot hinge angles and wheel speeds to a PNG at the end")
    mo.add_argument("--for", dest="duration", type=ca.seconds_or_zero, default=None,
                    help="seconds (default: until Ctrl-C)")
    mo.add_argument("--every", type=ca.count, default=1, help="keep every N-th frame")
    mo.add_argument("--quiet", action="store_true", help="no line per frame")
    mo.add_argument("--mcap", metavar="FILE", help="record the Foxglove topics to an MCAP file (needs [viz])")
    mo.set_defaults(func=cmd_monitor)

    bp = sub.add_parser("bridge", help="live view in Foxglove: a Foxglove WebSocket server (needs [viz])",
                        description="Serve the robot's telemetry, scene and events to Foxglove; take "
                                    "shape/move/stop/e-stop commands from its panels.")
    bp.add_argument("--listen", type=_listen_address, default=("127.0.0.1", 8765), metavar="HOST:PORT",
                    help="address to serve on (default 127.0.0.1:8765; beyond loopback needs --token-file)")
    bp.add_argument("--mcap", metavar="FILE", help="also record the topics to an MCAP file")
    _access_options(bp)
    bp.add_argument("--for", dest="duration", type=ca.seconds_or_zero, default=None,
                    help="seconds (default: until Ctrl-C)")
    _port_after_command(bp)
    bp.set_defaults(func=cmd_bridge)

    dsp = sub.add_parser("dash", help="live dashboard in a browser (needs nothing installed)")
    dsp.add_argument("--listen", type=_listen_address, default=("127.0.0.1", 8000), metavar="HOST:PORT",
                     help="address to serve on (default 127.0.0.1:8000; beyond loopback needs --token-file)")
    _access_options(dsp)
    dsp.add_argument("--for", dest="duration", type=ca.seconds_or_zero, default=None,
                     help="seconds (default: until Ctrl-C)")
    dsp.add_argument("--mcap", metavar="FILE",
                     help="play a recording (monitor/bridge/demo --mcap) instead of a live robot")
    dsp.add_argument("--speed", type=ca.sim_speed, default=1.0,
                     help="with --mcap: times the recorded pace (default 1)")
    _port_after_command(dsp)
    dsp.set_defaults(func=cmd_dash)

    mq = sub.add_parser("mqtt", help="the robot on an MQTT broker, Home Assistant discovery (needs [mqtt])",
                        description="Publish state, shape, battery, faults and coverage progress; take "
                                    "start, stop, e-stop and shape commands; announce a Home Assistant "
                                    "vacuum.")
    mq.add_argument("--mqtt", required=True, metavar="URL", help="the broker: mqtt://[USER:PASS@]HOST[:PORT]")
    mq.add_argument("--id", default="htetro",
                    help="the robot's name in topics and Home Assistant (default htetro)")
    mq.add_argument("--discovery-prefix", default="homeassistant", metavar="PREFIX",
                    help="Home Assistant's discovery prefix (default homeassistant)")
    mq.add_argument("--map", metavar="MAP.yaml", help="the ROS map that 'start' covers")
    mq.add_argument("--start", type=_pose_arg, metavar="X,Y,HEADING",
                    help="block 1's pose on that map where the robot stands (m, m, rad)")
    mq.add_argument("--shapes", default="any", help="shapes a coverage may use: any, I, O, tetrominoes")
    mq.add_argument("--read-only", action="store_true", help="publish only: no command is taken")
    mq.add_argument("--for", dest="duration", type=ca.seconds_or_zero, default=None,
                    help="seconds (default: until Ctrl-C)")
    _port_after_command(mq)
    mq.set_defaults(func=cmd_mqtt)

    pp = sub.add_parser("param", help="parameters: list | get NAME | set NAME VALUE | save | load | reset | "
                                      "dump FILE | restore FILE")
    pp.add_argument("action", choices=["list", "get", "set", "save", "load", "reset", "dump", "restore"],
                    help="what to do (each one below)")
    pp.add_argument("name", nargs="?", help="the parameter (get, set) or the JSON file (dump, restore)")
    pp.add_argument("value", nargs="?", type=ca.param_value,
                    help="set: the new value, in the parameter's unit")
    pp.set_defaults(func=cmd_param)

    cp = sub.add_parser("calibrate", help="calibrate hinges --here A B C [--apply]: the hinge encoders' "
                                          "zeros from the robot placed at known angles (deg)")
    cp.add_argument("what", choices=["hinges"])
    cp.add_argument("--here", nargs=3, type=ca.angle_deg, metavar=("A", "B", "C"),
                    help="the angles (deg) hinges 1, 2, 3 are placed at")
    cp.add_argument("--apply", action="store_true", help="set the zeros found (all three or none) and save")
    _port_after_command(cp)
    cp.set_defaults(func=cmd_calibrate)

    fp = sub.add_parser("flash", help="build and upload the firmware to the Mega on --port (a serial device, "
                                      "socket:// or rfc2217://), keeping its parameters")
    fp.add_argument("--hex", help="upload this .hex instead of building")
    fp.add_argument("--dry-run", action="store_true", help="print the commands without running them")
    fp.add_argument("--no-params", action="store_true",
                    help="do not save the parameters before and restore them after")
    fp.add_argument("--pio", choices=["auto", "yes", "no"], default="auto",
                    help="use PlatformIO (auto: when pio and a platformio.ini are present)")
    fp.set_defaults(func=cmd_flash)

    simp = sub.add_parser("sim", help="simulated robot tools: sim serve [--listen HOST:PORT] ...")
    simp.add_argument("action", choices=["serve"])
    simp.add_argument("rest", nargs="*",
                      help="serve's options (below)")
    simp.set_defaults(func=_delegate("htetro.sim.serve", "sim serve"))

    dmp = sub.add_parser("daemon", help="own the robot's link and serve it to many clients "
                                        "(--port daemon://HOST:PORT)",
                         description="One process owns the robot's link; the CLI, Robot.connect, monitor, "
                                     "dash, bridge and cover reach it with --port daemon://HOST:PORT. "
                                     "Telemetry and events go to every client; commands run one at a "
                                     "time, named in the log; stop and e-stop from any client at any time. "
                                     "Example: htetro --port /dev/ttyACM0 daemon --listen 127.0.0.1:7770")
    dmp.add_argument("--listen", default="127.0.0.1:7770", metavar="HOST:PORT",
                     help="address to listen on (default 127.0.0.1:7770; a non-loopback address "
                          "needs --token-file)")
    dmp.add_argument("--token-file", default=None, metavar="F",
                     help="clients must present the token in this file (?token= or $HTETRO_TOKEN)")
    dmp.add_argument("--mqtt", default=None, metavar="URL",
                     help="also put the robot on this MQTT broker (mqtt://[USER:PASS@]HOST[:PORT]), with "
                          "Home Assistant discovery, as 'htetro mqtt' does (needs [mqtt])")
    dmp.add_argument("--mqtt-id", default="htetro",
                     help="with --mqtt: the robot's name in topics and Home Assistant (default htetro)")
    _port_after_command(dmp)
    dmp.set_defaults(func=cmd_daemon)

    # add_help=False: "htetro demo --help" is the demo's own help.
    dp = sub.add_parser("demo", help="run the paper's scenarios on the simulated robot, write a report",
                        add_help=False)
    dp.add_argument("rest", nargs="*",
                    help="[--out DIR] [--plant FILE] [--scenarios FILE] [--seed N] [--avr]")
    dp.set_defaults(func=_demo)
    swp = sub.add_parser("sweep", help="run plants x scenarios x seeds x controllers on the twin, on every "
                         "core or a Dask cluster", add_help=False)
    swp.add_argument("rest", nargs="*", help="[--plants FILE|DIR] [--scenarios FILE] [--seeds N|LIST] "
                     "[--controller paper|fast|both] [--set NAME=VALUE] [--out DIR] [--jobs N] "
                     "[--cluster ADDR]")
    swp.set_defaults(func=_delegate("htetro.sim.sweep", "sweep"))

    cp = sub.add_parser("cover", help="plan and run an area coverage of a ROS map (twin by default)",
                        add_help=False)
    cp.add_argument("rest", nargs="*",
                    help="--map MAP.yaml --start X,Y,HEADING (or --example NAME) --out DIR "
                         "[--shapes any|I|O|tetrominoes] [--seed N] [--plant FILE] [--avr] [--port URL] "
                         "[--zone|--no-go X0,Y0,X1,Y1] [--pose udp:PORT] [--mcap FILE]")
    cp.set_defaults(func=_delegate("htetro.coverage.cli", "cover"))
    describe(sub.choices)
    return ap


def _port_after_command(sp: argparse.ArgumentParser) -> None:
    """``htetro bridge --port URL`` as well as ``htetro --port URL bridge`` (the global options,
    given after the command, win)."""
    hidden: dict[str, Any] = {"default": argparse.SUPPRESS, "help": argparse.SUPPRESS}
    sp.add_argument("--port", **hidden)
    sp.add_argument("--baud", type=ca.baud, **hidden)
    sp.add_argument("--timeout", type=ca.seconds, **hidden)
    sp.add_argument("--sim-speed", type=ca.sim_speed, **hidden)
    sp.add_argument("--boot-wait", type=ca.seconds_or_zero, **hidden)


_GLOBAL_WITH_VALUE = ("--port", "--baud", "--timeout", "--sim-speed", "--boot-wait")
_DELEGATED = {"demo": 1, "sweep": 1, "sim": 2, "cover": 1}  # command -> tokens that name it ("sim serve")


def _split_delegated(argv: list[str]) -> tuple[list[str], list[str] | None]:
    """(our part, the delegated command's own arguments) for demo and sim serve, whose options are
    theirs to parse; (argv, None) for every other command."""
    i = 0
    while i < len(argv):
        tok = argv[i]
        if tok in _GLOBAL_WITH_VALUE:
            i += 2
            continue
        if tok.startswith("-"):
            i += 1
            continue
        n = _DELEGATED.get(tok)
        if n is None:
            return argv, None
        return argv[: i + n], argv[i + n :]
    return argv, None


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    ours, delegated = _split_delegated(list(sys.argv[1:] if argv is None else argv))
    args = parser.parse_args(ours)
    if delegated is not None:
        args.rest = delegated
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("htetro: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except NoPortFound as exc:  # nothing named and nothing found: a usage matter
        print(f"htetro: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except HtetroError as exc:
        print(f"htetro: error: {exc}", file=sys.stderr)
        return EXIT_ERROR
    except OSError as exc:  # files named on the command line (--csv, --plot, --hex)
        print(f"htetro: error: {exc}", file=sys.stderr)
        return EXIT_ERROR


if __name__ == "__main__":
    sys.exit(main())
