"""A host on simulated time: drives the firmware through its USB port with the project's own link code.

The link is :class:`htetro.linkcore.LinkCore`, the same core :class:`htetro.Robot` drives with a thread:
framing, sequence numbers, retransmission timers, reply matching and the keepalive's schedule. Only the
clock differs: waiting, retransmission and heartbeats run on the world's simulated time, so a scenario
is deterministic and as fast as the CPU.

With a pose sensor in the plant (``pose_sensor_rate_hz`` > 0) the host is also the localisation node:
while it runs, every reading that has reached it goes to the firmware as ``external_pose``, stamped
with the time it was taken on the firmware's clock (from the telemetry timestamps, as
:class:`htetro.Robot` does it).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from .. import _protocol as p
from .._clock import FirmwareClock
from ..linkcore import LinkCore
from .pose_sensor import PoseReading
from .world import World


class SimHostError(RuntimeError):
    """The firmware refused a command, or did not answer it in time."""


@dataclass
class TelemetrySample:
    t_s: float          # simulated time the frame finished arriving
    msg: p.Telemetry


@dataclass
class HostLog:
    telemetry: list[TelemetrySample] = field(default_factory=list)
    events: list[tuple[float, p.Event]] = field(default_factory=list)
    hellos: list[p.Hello] = field(default_factory=list)
    decode_errors: int = 0


class SimHost:
    def __init__(self, world: World, *, heartbeat_s: float = 0.2) -> None:
        self.world = world
        self.heartbeat_s = heartbeat_s
        self.log = HostLog()
        # Sequence numbers from 1, not at random as on a port: a scenario runs the same every time.
        self.core = LinkCore(first_seq=1)
        self.settled_count = 0  # "settled" events seen: a cheap flag for stop conditions
        self.last_state: int | None = None
        self.last_faults = 0
        self._param_index: dict[str, int] | None = None
        self.clock = FirmwareClock()
        self.poses_sent = 0
        self.poses_refused: list[str] = []  # the firmware's nack of each refused reading
        world.on_host_bytes = self._on_bytes
        world.host_whole_frames = True  # _on_bytes changes nothing until a frame's delimiter comes

    # ---- receiving ----
    def _on_bytes(self, data: bytes, times: list[float]) -> None:
        t = times[-1]
        reports = self.core.receive(data, t)
        self.log.decode_errors = self.core.stats.rx_errors
        for msg in reports:
            if isinstance(msg, p.Telemetry):
                self.log.telemetry.append(TelemetrySample(t, msg))
                self.last_state, self.last_faults = msg.state, msg.faults
                self.clock.observe(t, msg.time_us)
            elif isinstance(msg, p.Heartbeat):
                self.last_state, self.last_faults = msg.state, msg.faults
                self.clock.observe(t, msg.time_us)
            elif isinstance(msg, p.Event):
                self.log.events.append((t, msg))
                if msg.code == p.EventCode.SETTLED:
                    self.settled_count += 1
            elif isinstance(msg, p.Hello):
                self.log.hellos.append(msg)
                self.last_state = msg.state

    # ---- sending ----
    def _flush(self) -> None:
        out = self.core.take_output()
        if out:
            self.world.write_host(out)

    def request(self, msg: p.Message, timeout_s: float = 2.0) -> p.Message:
        """Send a command or query and run the world until its answer; raises on nack or timeout."""
        world = self.world
        core = self.core
        exchange = core.start(msg, world.now_s(), timeout_s)
        self._flush()
        while not exchange.done:
            due = core.next_deadline_s()
            assert due is not None  # the exchange is running
            world.run_until(due, stop=lambda: exchange.done)
            core.poll(world.now_s())
            self._flush()
        reply = exchange.reply
        if isinstance(reply, p.Nack):
            reason = p.describe("NackReason", reply.reason)
            raise SimHostError(f"{msg.NAME} refused: {reason} (detail {reply.detail})")
        if reply is None:
            raise SimHostError(f"{exchange.error} (simulated time)")
        if isinstance(reply, p.Hello):
            self.log.hellos.append(reply)
            self.last_state = reply.state
        return reply

    def connect(self, telemetry_every_cycles: int = 1) -> p.Hello:
        hello = self.request(p.HelloReq(protocol_hash=p.PROTOCOL_HASH))
        assert isinstance(hello, p.Hello)
        if telemetry_every_cycles:
            self.request(p.TelemetrySubscribe(period_cycles=telemetry_every_cycles))
        return hello

    def set_param(self, name: str, value: float) -> float:
        """Set a firmware parameter by name; returns the value in force. Raises on an unknown name or a
        refusal (out of range, or contradicting another parameter)."""
        answer = self.request(p.ParamSet(index=self._param(name), value=float(value)))
        assert isinstance(answer, p.ParamValue)
        return float(answer.value)

    def get_param(self, name: str) -> float:
        """The value of a firmware parameter by name; raises on an unknown name."""
        answer = self.request(p.ParamGet(index=self._param(name)))
        assert isinstance(answer, p.ParamValue)
        return float(answer.value)

    def _param(self, name: str) -> int:
        if self._param_index is None:
            first = self.request(p.ParamInfoReq(index=0))
            assert isinstance(first, p.ParamInfo)
            names: dict[str, int] = {}
            for i in range(first.count):
                info = self.request(p.ParamInfoReq(index=i))
                assert isinstance(info, p.ParamInfo)
                names[info.name] = i
            self._param_index = names
        if name not in self._param_index:
            raise SimHostError(f"no firmware parameter {name!r}")
        return self._param_index[name]

    def run(self, duration_s: float, until: Callable[[], bool] | None = None) -> float:
        """Let the world run for ``duration_s`` (or until ``until()``), sending heartbeats as a host must."""
        world = self.world
        sensor = world.pose_sensor
        end = world.now_s() + duration_s
        while world.now_s() < end - 1e-9:
            if sensor is not None:
                due = sensor.take_due(world.now_s())
                for reading in due:
                    self.forward_pose(reading)
                if due:
                    continue
            beat_at = self.core.keepalive_due_s(self.heartbeat_s)
            if world.now_s() >= beat_at - 1e-9:
                self.request(p.HostHeartbeat())
                continue
            next_at = min(end, beat_at)
            pose_at = sensor.next_due_s() if sensor is not None else None
            if pose_at is not None:
                next_at = min(next_at, max(pose_at, world.now_s()))
            world.run_until(next_at, stop=until)
            if until is not None and until():
                break
        return world.now_s()

    def forward_pose(self, reading: PoseReading) -> None:
        """One sensor reading to the firmware, stamped on its clock; a refusal is kept, not raised
        (a localisation node keeps sending)."""
        if not self.clock.known:
            self.poses_refused.append("firmware clock not known yet")
            return
        msg = p.ExternalPose(x_m=reading.x_m, y_m=reading.y_m, heading_rad=reading.heading_rad,
                             time_us=self.clock.firmware_us(reading.taken_s))
        try:
            self.request(msg)
            self.poses_sent += 1
        except SimHostError as exc:
            self.poses_refused.append(str(exc))
