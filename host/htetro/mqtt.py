"""``htetro mqtt``: the robot on an MQTT broker, announced to Home Assistant as a vacuum.

    htetro --port /dev/ttyACM0 mqtt --mqtt mqtt://broker.lan:1883 [--id hall] \\
        [--map room.yaml --start 0.6,0.6,0]         # what "start" covers

Takes a connected :class:`htetro.Robot` (any port: a device, ``socket://``, ``sim``, a daemon's)
and, under ``htetro/<id>/`` (``base``):

==========================  =======================================================================
``availability``            ``online`` / ``offline`` (retained; ``offline`` is also the broker's will)
``state``                   JSON, retained: ``state`` (Home Assistant's vacuum state: idle, cleaning,
                            error), ``robot_state`` (IDLE, RECONFIGURING, ... or ``no telemetry``),
                            ``faults``, ``theta_deg``, ``target_deg``, ``shape`` ("35.0,20.0,90.0"),
                            ``battery_level`` (%, None while the robot reports none), ``coverage``
                            (running, fraction, step, steps, finished, error), ``pose``, ``telemetry``
``event``                   each firmware event as JSON
``result``                  the outcome of each command: ``{"command", "ok", "error"}``
``command`` (in)            ``start`` (a coverage), ``stop``, ``pause`` (= stop), ``estop``, ``clear``
``send_command`` (in)       a JSON command of :mod:`htetro.viz.commands` (shape, move, stop, estop,
                            clear, reset_pose, with their checks), or ``{"command": "start"}``
==========================  =======================================================================

Home Assistant MQTT discovery (as Valetudo does for its robots), under ``homeassistant/``: a
``vacuum`` entity (state schema: start, stop, pause, status, send_command), sensors for the robot's
state, shape, faults, coverage progress and battery, a ``problem`` binary sensor, and an E-STOP
button, all of one device. They are sent again when Home Assistant announces itself
(``homeassistant/status`` ``online``).

Stop and e-stop never wait: they go beside the command queue (:class:`~htetro.viz.commands.
CommandQueue`), discard what is queued and end a running coverage. While a coverage runs, other
motion commands are refused. The battery: ``battery_level`` is the charge in % that
:func:`battery_level_of` makes of the lowest Roboclaw's main battery voltage (telemetry's
``battery_v``) for a LiPo pack, None before the first reading; pass ``battery=`` to read it
another way.

Needs the ``mqtt`` extra (``pip install 'htetro[mqtt]'``: paho-mqtt).
"""

from __future__ import annotations

import contextlib
import json
import logging
import re
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlsplit

from .errors import HtetroError, LinkTimeout
from .viz.commands import URGENT, CommandQueue, CommandRefused, Commands

__all__ = ["Broker", "CoverageJob", "MqttError", "MqttLink", "battery_level_of", "parse_broker"]

DEFAULT_MQTT_PORT = 1883
DISCOVERY_PREFIX = "homeassistant"
BASE_TOPIC = "htetro"
STATE_PERIOD_S = 1.0  # the state is sent at once when it changes, and at least this often while moving
TELEMETRY_GAP_S = 2.0
_MOTION = ("shape", "move", "reset_pose")

_log = logging.getLogger("htetro.mqtt")


class MqttError(HtetroError):
    """The broker cannot be reached or its address is wrong (one line)."""


@dataclass(frozen=True)
class Broker:
    host: str
    port: int
    username: str | None = None
    password: str | None = None


def parse_broker(url: str) -> Broker:
    """``mqtt://[USER[:PASSWORD]@]HOST[:PORT]`` (port 1883 by default)."""
    try:
        parts = urlsplit(url)
        port = parts.port
    except ValueError as exc:
        raise MqttError(f"{url!r}: not an MQTT address ({exc}); want mqtt://HOST:PORT") from None
    if parts.scheme != "mqtt" or not parts.hostname or parts.path not in ("", "/"):
        raise MqttError(f"{url!r}: want mqtt://HOST:PORT (e.g. mqtt://127.0.0.1:1883)")
    return Broker(parts.hostname, port or DEFAULT_MQTT_PORT,
                  unquote(parts.username) if parts.username else None,
                  unquote(parts.password) if parts.password else None)


LIPO_CELL_EMPTY_V = 3.3  # a LiPo cell under load: empty ...
LIPO_CELL_FULL_V = 4.2   # ... and full; the charge is taken as linear between them
LIPO_CELL_NOMINAL_V = 3.7  # what tells the cell count from the pack's voltage (2S 7.4 V, 3S 11.1 V)


def battery_level_of(t: Any) -> float | None:
    """The charge in % of a LiPo pack from a telemetry frame's ``battery_v`` (the lowest
    Roboclaw's main battery), or None before the firmware has read one (0.0). The cell count is
    the pack's voltage over 3.7 V, rounded; the charge is linear from 3.3 V a cell (0 %) to
    4.2 V (100 %): a gauge for a dashboard, not a fuel model."""
    volts = float(getattr(t, "battery_v", 0.0) or 0.0)
    if volts <= 0.0:
        return None
    cells = max(1, round(volts / LIPO_CELL_NOMINAL_V))
    per_cell = volts / cells
    fraction = (per_cell - LIPO_CELL_EMPTY_V) / (LIPO_CELL_FULL_V - LIPO_CELL_EMPTY_V)
    return round(100.0 * min(1.0, max(0.0, fraction)), 1)


def _vacuum_state(robot_state: str | None, coverage_running: bool) -> str:
    if robot_state in (None, "FAULT", "ESTOP"):
        return "error"
    if coverage_running or robot_state in ("RECONFIGURING", "LOCOMOTING"):
        return "cleaning"
    return "idle"


# ------------------------------------------------------------------------------------- coverage


class _Cancelled(Exception):
    """The coverage run was stopped (not an HtetroError: the executor must not swallow it)."""


class _Cancellable:
    """The robot as the coverage executor sees it: once cancelled, anything but stop raises."""

    _GUARDED = ("move", "reconfigure", "reset_pose", "status", "telemetry", "clear")

    def __init__(self, robot: Any, cancelled: threading.Event) -> None:
        self._robot = robot
        self._cancelled = cancelled

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._robot, name)
        if name not in self._GUARDED:
            return attr
        if name == "telemetry":
            return self._telemetry

        def guarded(*args: Any, **kwargs: Any) -> Any:
            if self._cancelled.is_set():
                raise _Cancelled()
            return attr(*args, **kwargs)

        return guarded

    def _telemetry(self, *args: Any, **kwargs: Any) -> Any:
        for t in self._robot.telemetry(*args, **kwargs):
            if self._cancelled.is_set():
                raise _Cancelled()
            yield t


class CoverageJob:
    """What ``start`` covers: a ROS map (``map_path``, its YAML) from block 1's pose ``start``
    (x m, y m, heading rad, the map's frame) in ``shapes`` (``any``, ``I``, ``O``, ``tetrominoes``).
    One run at a time, on its own thread; :meth:`status` is its progress."""

    def __init__(self, robot: Any, map_path: str | Path, start: tuple[float, float, float],
                 shapes: str = "any", on_change: Callable[[], None] | None = None) -> None:
        from .coverage.mapfile import MapError, load_map
        from .coverage.planner import MODES

        if shapes not in MODES:
            raise MqttError(f"shapes {shapes!r}: one of {', '.join(MODES)}")
        try:
            self.map = load_map(map_path)
        except (MapError, OSError) as exc:
            raise MqttError(f"the coverage map {map_path}: {exc}") from None
        self.robot = robot
        self.start_pose = start
        self.shapes = shapes
        self.on_change = on_change or (lambda: None)
        self._lock = threading.Lock()
        self._cancelled = threading.Event()
        self._thread: threading.Thread | None = None
        self._runs = 0
        self._status: dict[str, Any] = {"running": False, "fraction": None, "step": None, "steps": None,
                                        "finished": None, "error": None}

    def status(self) -> dict[str, Any]:
        with self._lock:
            return dict(self._status)

    @property
    def running(self) -> bool:
        with self._lock:
            return bool(self._status["running"])

    def begin(self) -> None:
        """Start a run (CommandRefused if one runs already)."""
        with self._lock:
            if self._status["running"]:
                raise CommandRefused("a coverage is running already")
            self._cancelled.clear()
            self._status = {"running": True, "fraction": 0.0, "step": 0, "steps": None, "finished": False,
                            "error": None}
            first = self._runs == 0
            self._runs += 1
            self._thread = threading.Thread(target=self._run, args=(first,), name="htetro-mqtt-coverage",
                                            daemon=True)
            self._thread.start()
        self.on_change()

    def cancel(self, timeout_s: float = 5.0) -> None:
        """End a run (the robot is stopped by whoever called; the run stops it again as it ends)."""
        self._cancelled.set()
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(timeout_s)

    def _progress(self, p: Mapping[str, Any]) -> None:
        with self._lock:
            self._status.update(fraction=round(float(p["fraction"]), 4), step=p["step"], steps=p["steps"])
        self.on_change()

    def _run(self, first: bool) -> None:
        outcome: dict[str, Any] = {}
        try:
            result = self._execute(first)
            outcome = {"finished": result.finished, "error": result.error}
        except _Cancelled:
            outcome = {"finished": False, "error": "stopped"}
        except Exception as exc:  # told in the state, and logged: never a silent end of the run
            _log.error("the coverage run failed: %s", exc, exc_info=exc)
            outcome = {"finished": False, "error": f"{type(exc).__name__}: {exc}"}
        finally:
            try:
                self.robot.stop()
            except HtetroError as exc:
                outcome.setdefault("error", f"the closing stop failed: {exc}")
            with self._lock:
                self._status.update(running=False, **outcome)
            self.on_change()

    def _execute(self, first: bool) -> Any:
        from .coverage.execute import ExecOptions, Executor, OdometryPose
        from .coverage.footprint import RobotGeometry
        from .coverage.planner import Planner, PlannerOptions, Start

        robot = _Cancellable(self.robot, self._cancelled)
        p = self.robot.params
        geometry = RobotGeometry(float(p["block_size_m"]),
                                 (int(p["hinge1_side"]), int(p["hinge2_side"]), int(p["hinge3_side"])),
                                 float(p["path_margin_m"]))
        pose = None if first else self.robot.pose
        if pose is None:  # the first run starts where the robot was put; later ones where it is
            robot.reset_pose(*self.start_pose)
            pose = self.start_pose
        t = robot.status()
        start = Start(pose[0], pose[1], pose[2], tuple(round(a, 1) for a in t.theta_deg))  # type: ignore[arg-type]
        planner = Planner(self.map, geometry, PlannerOptions())
        executor = Executor(robot, planner, self.shapes, OdometryPose(), ExecOptions(),
                            progress=self._progress)
        return executor.run(start)


# ------------------------------------------------------------------------------------- the link


def _topic_id(text: str) -> str:
    clean = re.sub(r"[^A-Za-z0-9_-]", "_", text)
    if not clean:
        raise MqttError(f"{text!r} is not a usable robot id (letters, digits, _ and -)")
    return clean


class MqttLink:
    """Publishes ``robot`` on the broker at ``broker`` (``mqtt://HOST:PORT``) and takes its commands.
    Use :meth:`run` to feed telemetry (until :meth:`close` or ``duration_s``)."""

    def __init__(self, robot: Any, broker: str, *, robot_id: str = "htetro", base: str = BASE_TOPIC,
                 discovery_prefix: str = DISCOVERY_PREFIX, coverage: CoverageJob | None = None,
                 battery: Callable[[Any], float | None] = battery_level_of, read_only: bool = False,
                 state_period_s: float = STATE_PERIOD_S, connect_timeout_s: float = 5.0) -> None:
        try:
            import paho.mqtt.client as paho
        except ImportError as exc:
            raise MqttError(f"MQTT needs paho-mqtt: pip install 'htetro[mqtt]' ({exc})") from None
        self.robot = robot
        self.broker = parse_broker(broker)
        self.id = _topic_id(robot_id)
        self.base = f"{base}/{self.id}"
        self.discovery_prefix = discovery_prefix
        self.coverage = coverage
        if coverage is not None:
            coverage.on_change = self._coverage_changed
        self.battery = battery
        self.state_period_s = state_period_s
        self.commands = Commands(robot, on_done=self._command_done, read_only=read_only)
        self.queue = CommandQueue(self.commands, refused=self._refused, note=self._note,
                                  name="htetro-mqtt-commands")
        self._lock = threading.Lock()
        self._latest: Any = None
        self._telemetry_ok = True
        self._last_sent: tuple[Any, ...] | None = None
        self._last_sent_at = 0.0
        self._closed = threading.Event()
        self._connected = threading.Event()
        self.published = 0

        client = paho.Client(paho.CallbackAPIVersion.VERSION2, client_id=f"htetro-{self.id}",
                             protocol=paho.MQTTv311)
        if self.broker.username is not None:
            client.username_pw_set(self.broker.username, self.broker.password)
        client.will_set(self.topic("availability"), "offline", qos=1, retain=True)
        client.on_connect = self._on_connect
        client.on_message = self._on_message
        client.reconnect_delay_set(min_delay=1, max_delay=10)
        self.client = client
        try:
            client.connect(self.broker.host, self.broker.port, keepalive=30)
        except (OSError, ValueError) as exc:
            raise MqttError(f"cannot reach the MQTT broker at {self.broker.host}:{self.broker.port}: "
                            f"{exc}") from None
        client.loop_start()
        if not self._connected.wait(connect_timeout_s):
            client.loop_stop()
            raise MqttError(f"the MQTT broker at {self.broker.host}:{self.broker.port} did not accept "
                            f"the connection within {connect_timeout_s:g} s")
        robot.on_event(self._on_event)

    def topic(self, name: str) -> str:
        return f"{self.base}/{name}"

    # ------------------------------------------------------------------------------ broker side

    def _on_connect(self, client: Any, userdata: Any, flags: Any, reason: Any, properties: Any) -> None:
        if getattr(reason, "is_failure", False):
            _log.error("the MQTT broker refused the connection: %s", reason)
            return
        client.subscribe([(self.topic("command"), 1), (self.topic("send_command"), 1),
                          (f"{self.discovery_prefix}/status", 1)])
        self._announce()
        self._connected.set()
        self._send_state(force=True)

    def _announce(self) -> None:
        for topic, config in self.discovery().items():
            self.client.publish(topic, json.dumps(config), qos=1, retain=True)
        self.client.publish(self.topic("availability"), "online", qos=1, retain=True)

    def discovery(self) -> dict[str, dict[str, Any]]:
        """Home Assistant's discovery messages: topic -> config."""
        info = self.robot.info
        device = {"identifiers": [f"htetro_{self.id}"], "name": f"hTetro {self.id}", "manufacturer": "htetro",
                  "model": "hTetro reconfigurable floor-cleaning robot", "sw_version": info.firmware_version}
        common = {"availability_topic": self.topic("availability"), "device": device}
        state = self.topic("state")
        uid = f"htetro_{self.id}"
        configs: dict[str, dict[str, Any]] = {
            f"{self.discovery_prefix}/vacuum/{uid}/vacuum/config": {
                **common, "name": None, "unique_id": f"{uid}_vacuum", "schema": "state",
                "state_topic": state, "json_attributes_topic": state,
                "command_topic": self.topic("command"), "send_command_topic": self.topic("send_command"),
                "supported_features": ["start", "stop", "pause", "status", "send_command"],
            },
            f"{self.discovery_prefix}/button/{uid}/estop/config": {
                **common, "name": "E-stop", "unique_id": f"{uid}_estop", "icon": "mdi:alert-octagon",
                "command_topic": self.topic("command"), "payload_press": "estop",
            },
            f"{self.discovery_prefix}/binary_sensor/{uid}/problem/config": {
                **common, "name": "Problem", "unique_id": f"{uid}_problem", "device_class": "problem",
                "state_topic": state,
                "value_template": "{{ 'ON' if value_json.state == 'error' else 'OFF' }}",
            },
        }
        sensors = {
            "robot_state": {"name": "State", "value_template": "{{ value_json.robot_state }}"},
            "shape": {"name": "Shape", "icon": "mdi:shape", "value_template": "{{ value_json.shape }}"},
            "faults": {"name": "Faults", "value_template": "{{ value_json.faults | join(', ') or 'none' }}"},
            "coverage": {"name": "Coverage", "unit_of_measurement": "%", "icon": "mdi:texture-box",
                         "value_template": "{{ (value_json.coverage.fraction * 100) | round(1) "
                                           "if value_json.coverage.fraction is not none else none }}"},
            "battery": {"name": "Battery", "device_class": "battery", "unit_of_measurement": "%",
                        "value_template": "{{ value_json.battery_level }}"},
        }
        for key, sensor in sensors.items():
            configs[f"{self.discovery_prefix}/sensor/{uid}/{key}/config"] = {
                **common, **sensor, "unique_id": f"{uid}_{key}", "state_topic": state}
        return configs

    def _on_message(self, client: Any, userdata: Any, msg: Any) -> None:
        try:
            if msg.topic == f"{self.discovery_prefix}/status":
                if msg.payload == b"online":  # Home Assistant restarted: announce again
                    self._announce()
                return
            self._take(msg.topic, msg.payload)
        except Exception as exc:  # paho would swallow it: tell it and log it
            _log.error("an MQTT message on %s failed: %s", msg.topic, exc, exc_info=exc)
            self._refused(f"{type(exc).__name__}: {exc}")

    def _take(self, topic: str, payload: bytes) -> None:
        text = payload.decode("utf-8", "replace").strip()
        request: Any
        if text.startswith("{"):
            try:
                request = json.loads(text)
            except ValueError as exc:
                self._result({"command": None}, f"refused: not JSON ({exc})")
                return
        else:
            request = {"command": text}
        if not isinstance(request, dict) or not isinstance(request.get("command"), str):
            self._result({"command": None}, "refused: a command is a word or a JSON object with 'command'")
            return
        name = request["command"]
        if name == "pause":
            request = {**request, "command": "stop"}
            name = "stop"
        if name in URGENT:
            if self.coverage is not None and self.coverage.running:
                self.coverage.cancel(timeout_s=0)  # the urgent stop below goes out at once
            self.queue.submit(request)
            return
        if name == "start":
            self._start_coverage()
            return
        if name in _MOTION and self.coverage is not None and self.coverage.running:
            self._result(request, "refused: a coverage is running: stop it first")
            return
        if name in ("return_to_base", "clean_spot", "locate", "set_fan_speed"):
            self._result(request, f"refused: {name} is not something this robot does")
            return
        self.queue.submit(request)

    def _start_coverage(self) -> None:
        request = {"command": "start"}
        if self.commands.read_only:
            self._result(request, "refused: read-only")
        elif self.coverage is None:
            self._result(request, "refused: no coverage configured "
                                  "(htetro mqtt --map MAP.yaml --start X,Y,H)")
        else:
            try:
                self.coverage.begin()
            except CommandRefused as exc:
                self._result(request, f"refused: {exc}")
                return
            self._result(request, "ok")

    # ----------------------------------------------------------------------------- outcomes

    def _command_done(self, request: Mapping[str, Any], outcome: str) -> None:
        self._result(request, outcome)

    def _result(self, request: Mapping[str, Any], outcome: str) -> None:
        ok = outcome == "ok"
        body = {"command": request.get("command"), "ok": ok,
                "error": None if ok else outcome.split(": ", 1)[-1]}
        self.client.publish(self.topic("result"), json.dumps(body), qos=1)

    def _refused(self, why: str, told: bool = False) -> None:
        if not told:  # a command's own refusal went out already (on_done); this is the queue's or ours
            body = {"command": None, "ok": False, "error": why}
            self.client.publish(self.topic("result"), json.dumps(body), qos=1)

    def _note(self, text: str) -> None:
        self.client.publish(self.topic("event"), json.dumps({"source": "host", "text": text}), qos=0)

    def _on_event(self, e: Any) -> None:
        body = {"source": "firmware", "level": e.level, "code": e.code, "text": e.summary(),
                "time_s": e.time_s}
        self.client.publish(self.topic("event"), json.dumps(body), qos=0)
        self._send_state(force=True)

    def _coverage_changed(self) -> None:
        self._send_state(force=True)

    # ------------------------------------------------------------------------------ the state

    def state(self) -> dict[str, Any]:
        """The ``state`` message for the latest telemetry."""
        with self._lock:
            t, ok = self._latest, self._telemetry_ok
        coverage = self.coverage.status() if self.coverage is not None else {
            "running": False, "fraction": None, "step": None, "steps": None, "finished": None, "error": None}
        robot_state = t.state if t is not None and ok else None
        return {
            "state": _vacuum_state(robot_state, bool(coverage["running"])),
            "robot_state": robot_state or "no telemetry",
            "faults": list(t.faults) if t is not None else [],
            "theta_deg": [round(a, 2) for a in t.theta_deg] if t is not None else None,
            "target_deg": [round(a, 2) for a in t.target_deg] if t is not None else None,
            "shape": ",".join(f"{a:.1f}" for a in t.theta_deg) if t is not None else None,
            "battery_level": self.battery(t) if t is not None else None,
            "coverage": coverage,
            "pose": None if t is None or t.pose is None else [round(v, 4) for v in t.pose],
            "telemetry": ok,
        }

    def _send_state(self, force: bool = False) -> None:
        if not self._connected.is_set():
            return
        body = self.state()
        key = (body["state"], body["robot_state"], tuple(body["faults"]), body["telemetry"],
               json.dumps(body["coverage"]))
        now = time.monotonic()
        with self._lock:
            due = force or key != self._last_sent or now - self._last_sent_at >= self.state_period_s
            if not due:
                return
            self._last_sent, self._last_sent_at = key, now
        self.client.publish(self.topic("state"), json.dumps(body), qos=0, retain=True)
        self.published += 1

    def publish(self, t: Any) -> None:
        """Take one telemetry frame (the state goes out when it changed, or every state_period_s)."""
        with self._lock:
            self._latest = t
            back = not self._telemetry_ok
            self._telemetry_ok = True
        self._send_state(force=back)

    def run(self, duration_s: float | None = None, gap_s: float = TELEMETRY_GAP_S) -> int:
        """Feed telemetry until :meth:`close` or ``duration_s``; returns the frames taken. A gap of
        ``gap_s`` is published (``robot_state`` "no telemetry") and the link waits on; an error of
        the port itself ends it, raised."""
        end = None if duration_s is None else time.monotonic() + duration_s
        n = 0
        while not self._done(end):
            left = gap_s if end is None else max(0.05, min(gap_s, end - time.monotonic()))
            try:
                for t in self.robot.telemetry(timeout=left):
                    self.publish(t)
                    n += 1
                    if self._done(end):
                        break
            except LinkTimeout:
                if not self._done(end):
                    with self._lock:
                        was_ok, self._telemetry_ok = self._telemetry_ok, False
                    if was_ok:
                        self._send_state(force=True)
        return n

    def link_lost(self, why: str) -> None:
        """The robot's link failed (run raised PortError): published as no telemetry."""
        if self.coverage is not None and self.coverage.running:
            self.coverage.cancel(timeout_s=0)
        with self._lock:
            self._telemetry_ok = False
        self._note(f"the robot's link failed ({why}); reconnecting")
        self._send_state(force=True)

    def attach(self, robot: Any) -> None:
        """Serve ``robot`` from now on (a new connection after the old one failed)."""
        self.robot = robot
        self.commands.robot = robot
        if self.coverage is not None:
            self.coverage.robot = robot
        robot.on_event(self._on_event)

    def _done(self, end: float | None) -> bool:
        return self._closed.is_set() or (end is not None and time.monotonic() >= end)

    def close(self) -> None:
        if self._closed.is_set():
            return
        self._closed.set()
        if self.coverage is not None and self.coverage.running:
            self.coverage.cancel()
        self.queue.close()
        self.commands.close()
        info = self.client.publish(self.topic("availability"), "offline", qos=1, retain=True)
        with contextlib.suppress(RuntimeError, ValueError):
            info.wait_for_publish(timeout=2.0)
        self.client.disconnect()
        self.client.loop_stop()

    def __enter__(self) -> MqttLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
