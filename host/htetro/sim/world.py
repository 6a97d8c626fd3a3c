"""The lockstep runner: firmware under test, both buses with their emulators, and the plant, on one clock.

The firmware runs until its next TX burst ends (or the next plant step is due); the bytes it sent go
to the emulator on that bus, whose answer is queued back at the time the real device would start it;
every ``plant_step_s`` the motors and the chain move on. Nothing here looks at the wall clock, so a run
is a pure function of the plant file, the seed and the host's bytes with their times.
"""

from __future__ import annotations

import functools
import math
import os
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import IO, Any

import numpy as np

from . import native_twin
from .config import PlantConfig, load_plant_config
from .encoders import EncoderBusEmulator
from .fut import ENCODER_PORT, HOST_PORT, PORT_NAMES, ROBOCLAW_PORT, FirmwareUnderTest
from .native_twin import PLANT, STUCK, NativeTwin
from .plant import Plant, chain_centres
from .pose_sensor import PoseSensor
from .roboclaw import RoboclawBusEmulator, motor_constants

EMULATORS = ("auto", "native", "python")
# Trace samples a long-lived twin (a port, a served twin) keeps: the latest minute at the default 20 ms
# plant step, so memory stays flat however long it runs.
LIVE_TRACE_SAMPLES = 3000
# The default choice of World(emulators=...): "auto" takes the C++ buses when the back end has them.
EMULATORS_ENV = "HTETRO_TWIN_EMULATORS"


@dataclass
class Sample:
    t_s: float
    pose: np.ndarray         # block 1 (x, y, psi)
    theta_rad: np.ndarray    # true hinge angles


@dataclass
class Trace:
    """The plant's truth, one sample every ``every`` plant steps (block centres worked out when asked).

    ``limit``: None keeps every sample (a demo or sweep run plots all of it); N keeps the latest N, so
    a twin served for hours stays at a fixed size; 0 keeps none (nothing reads it)."""

    every: int = 1
    cfg: PlantConfig | None = None
    native: bool = True   # the centres by the native library (the same doubles) when it is there
    limit: int | None = None
    samples: deque[Sample] = field(init=False)

    def __post_init__(self) -> None:
        if self.limit is not None and self.limit < 0:
            raise ValueError(f"trace limit must be None or >= 0, got {self.limit}")
        self.samples = deque(maxlen=self.limit)

    def times(self) -> np.ndarray:
        return np.array([s.t_s for s in self.samples])

    def thetas_deg(self) -> np.ndarray:
        return np.degrees(np.array([s.theta_rad for s in self.samples])).reshape(-1, 3)

    def centres(self) -> np.ndarray:
        cfg = self.cfg if self.cfg is not None else load_plant_config()
        thetas = np.array([s.theta_rad for s in self.samples]).reshape(-1, 3)
        return chain_centres(cfg, self.poses(), thetas, native=self.native)

    def poses(self) -> np.ndarray:
        return np.array([s.pose for s in self.samples]).reshape(-1, 3)


def _split_items(items: list[tuple[float, int]]) -> tuple[bytes, list[float]]:
    """(time, byte) pairs as the bytes and their times."""
    return bytes(b for _, b in items), [t for t, _ in items]


def make_firmware(avr: bool = False) -> FirmwareUnderTest:
    if avr:
        from .avr_fut import AvrFirmware  # type: ignore[import-not-found,unused-ignore]

        fut: FirmwareUnderTest = AvrFirmware()
        return fut
    from .native_fut import NativeFirmware

    return NativeFirmware()


class Capture:
    """Every byte on every port with its simulated wire time, as text:
    ``time_s port direction byte`` with direction ``fw>`` (sent by the firmware) or ``>fw``."""

    def __init__(self, out: IO[str]) -> None:
        self.out = out
        self.out.write("# htetro bus capture: time_s port direction byte_hex\n")

    def record(self, port: int, direction: str, data: bytes, times: Sequence[float]) -> None:
        name = PORT_NAMES[port]
        self.out.writelines(f"{t:.9f} {name} {direction} {b:02x}\n" for t, b in zip(times, data, strict=True))

    def close(self) -> None:
        self.out.flush()


class World:
    """The firmware under test, its buses' peers and the plant on one clock.

    ``emulators``: ``"python"`` runs the readable reference emulators (:mod:`.roboclaw`,
    :mod:`.encoders`) and the exchange loop here; ``"native"`` runs the same in C++ inside the native
    back end (:mod:`.native_twin`, several times faster, the same bytes for a seed); ``"auto"`` (the
    default, or ``$HTETRO_TWIN_EMULATORS``) takes native when the back end has it.
    ``trace_every``/``trace_limit``: see :class:`Trace` (the default keeps every plant step)."""

    def __init__(self, cfg: PlantConfig | None = None, fut: FirmwareUnderTest | None = None,
                 avr: bool = False, capture: IO[str] | None = None, trace_every: int = 1,
                 emulators: str | None = None, trace_limit: int | None = None) -> None:
        self.cfg = cfg if cfg is not None else load_plant_config()
        self.rng = np.random.default_rng(self.cfg.seed)
        self.fut = fut if fut is not None else make_firmware(avr)
        self._write = self.fut.write
        self.capture = Capture(capture) if capture is not None else None
        self._twin: NativeTwin | None = None
        self.emulators = self._choose_emulators(emulators)
        # "python" is the whole readable reference: the plant's helpers in Python too
        self.plant = Plant(self.cfg, self.rng, native=self.emulators == "native")
        if self.emulators == "native":
            fut_native: Any = self.fut
            self._twin = NativeTwin(fut_native, self.cfg, capture=self.capture is not None)
            self.roboclaws: Any = self._twin.roboclaws
            self.encoders: Any = self._twin.encoders
        else:
            self.roboclaws = RoboclawBusEmulator(self.cfg, self.rng, self._replier(ROBOCLAW_PORT))
            self.encoders = EncoderBusEmulator(self.cfg, lambda j: float(self.plant.theta[j]),
                                               self._replier(ENCODER_PORT))
        self.host_rx = bytearray()              # bytes the firmware sent on its USB port, not yet taken
        # Called with the firmware's USB bytes and the time each finished on the wire.
        self.on_host_bytes: Callable[[bytes, list[float]], None] | None = None
        # True when nothing looks at the USB bytes but on_host_bytes, and it acts on whole frames only
        # (SimHost): the C++ loop may then hand over a frame's start with the rest of it, one return
        # instead of several, and every stop() still sees what it would have seen.
        self.host_whole_frames = False
        self.trace = Trace(every=max(1, trace_every), cfg=self.cfg, native=self.emulators == "native",
                           limit=trace_limit)
        self.step_hooks: list[Callable[[], None]] = []  # called after every plant step
        # The localisation system the host side forwards (None without one: pose_sensor_rate_hz = 0).
        self.pose_sensor = PoseSensor(self.cfg) if self.cfg.pose_sensor_rate_hz > 0.0 else None
        self._dt = self.cfg.plant_step_s
        self._step_index = 0
        self._line_free = [0.0, 0.0, 0.0]      # for capture times of bytes towards the firmware
        # Motor (controller, channel, sign) of each wheel, block-major.
        codes = [c for row in self.cfg.wheel_map for c in row]
        self._wheel_ctrl = np.array([abs(c) // 10 for c in codes])
        self._wheel_ch = np.array([abs(c) % 10 - 1 for c in codes])
        self._wheel_sign = np.array([1.0 if c > 0 else -1.0 for c in codes])
        self._qpps_to_rad_s = 2.0 * math.pi / self.cfg.wheel_counts_per_rev
        self._noise_qpps = motor_constants(self.cfg)[2]
        # One index into the flat (controller, channel) speeds and one factor: sign * qpps_to_rad_s is
        # exact (the sign is +-1), so q * factor equals q * sign * qpps_to_rad_s to the bit.
        self._wheel_flat = self._wheel_ctrl * 2 + self._wheel_ch
        self._wheel_factor = self._wheel_sign * self._qpps_to_rad_s
        undriven = np.array([c == 0 for c in codes])  # wheel_map code 0: no motor, no speed
        self._wheel_flat[undriven] = 0
        self._wheel_factor[undriven] = 0.0
        # A back end may offer, for speed: advance_take() (advance and every port's bytes as
        # (bytes, times) in one call), advance_read() (the same as (time, byte) lists), read_all().
        self._advance_take: Callable[[float], tuple[float, list[tuple[bytes, list[float]]] | None]] | None = (
            getattr(self.fut, "advance_take", None))
        self._read_all: Callable[[], list[list[tuple[float, int]]]] | None = getattr(
            self.fut, "read_all", None)
        self._tx_ready: Callable[[], int] | None = getattr(self.fut, "tx_ready", None)
        self._advance_read: Callable[[float], tuple[float, list[list[tuple[float, int]]] | None]] | None = (
            getattr(self.fut, "advance_read", None))
        if self._twin is None:
            self._check_bauds()  # (the C++ twin checks on creation and at every plant step)
        self._record()

    def _choose_emulators(self, emulators: str | None) -> str:
        choice = emulators if emulators is not None else os.environ.get(EMULATORS_ENV, "auto")
        if choice not in EMULATORS:
            raise ValueError(f"emulators={choice!r}: expected one of {', '.join(EMULATORS)}")
        native_ok = native_twin.available(self.fut)
        if choice == "native" and not native_ok:
            raise native_twin.NativeTwinUnavailable(
                "the C++ bus emulators need the native back end built with hts_twin_* (`make native`)")
        return "native" if choice == "native" or (choice == "auto" and native_ok) else "python"

    # ---- host side ----
    def now_s(self) -> float:
        return self.fut.now_s()

    def write_host(self, data: bytes, start_s: float | None = None) -> None:
        """Bytes from the host towards the firmware's USB port, starting now (or at start_s)."""
        t = self.fut.now_s() if start_s is None else start_s
        self._to_fw(HOST_PORT, data, t)

    def take_host(self) -> bytes:
        out = bytes(self.host_rx)
        self.host_rx.clear()
        return out

    # ---- stepping ----
    def run_until(self, t_s: float, stop: Callable[[], bool] | None = None) -> float:
        """Run the whole world to t_s (or until ``stop()`` is true after a step of the firmware)."""
        if self._twin is not None:
            return self._run_twin(t_s, stop)
        if self._advance_take is not None:
            return self._run_take(t_s, stop)
        fut = self.fut
        now = fut.now_s()
        while now < t_s - 1e-12:
            next_plant = (self._step_index + 1) * self._dt
            before = now
            if self._advance_read is not None:
                now, got = self._advance_read(min(t_s, next_plant))
                news = self._deliver([_split_items(items) for items in got]) if got is not None else False
            else:
                now = fut.advance(min(t_s, next_plant))
                news = self._service()
            if now <= before and now < next_plant - 1e-9:
                break  # t_s is within the back end's clock resolution (1 ns native, a cycle on simavr)
            if now >= next_plant - 1e-9:
                self._plant_step(next_plant)
                news = True
            # Only the host's bytes or a plant step can change what a stop condition looks at.
            if news and stop is not None and stop():
                break
        return now

    def _run_take(self, t_s: float, stop: Callable[[], bool] | None) -> float:
        """run_until() over a back end's advance_take(): the twin's hot loop, kept lean."""
        take = self._advance_take
        assert take is not None
        deliver = self._deliver
        dt = self._dt
        now = self.fut.now_s()
        end = t_s - 1e-12
        while now < end:
            next_plant = (self._step_index + 1) * dt
            before = now
            now, parts = take(t_s if t_s < next_plant else next_plant)
            news = deliver(parts) if parts is not None else False
            if now >= next_plant - 1e-9:
                self._plant_step(next_plant)
                news = True
            elif now <= before:
                break  # t_s is within the back end's clock resolution
            # Only the host's bytes or a plant step can change what a stop condition looks at.
            if news and stop is not None and stop():
                break
        return now

    def _run_twin(self, t_s: float, stop: Callable[[], bool] | None) -> float:
        """run_until() with the buses in C++: hts_twin_run() does _run_take()'s exchanges up to the next
        plant step or the firmware's next USB bytes; the plant, the host and stop() stay here."""
        twin = self._twin
        assert twin is not None
        run, h, io, io_ref = twin.run, twin.handle(), twin.io, twin.io_ref
        theta, htimes = io.theta_rad, twin.host_times
        io.until_s = t_s
        io.whole_frames = 1 if self.host_whole_frames else 0
        capture = self.capture
        dt = self._dt
        now = self.fut.now_s()
        end = t_s - 1e-12
        while now < end:
            next_plant = io.next_plant_s = (self._step_index + 1) * dt
            twin.sync_silent()
            theta[0], theta[1], theta[2] = self.plant.theta.tolist()
            status = run(h, io_ref)
            now = io.now_s
            if capture:
                for t, port, direction, byte in twin.capture_take():
                    capture.record(port, ">fw" if direction else "fw>", bytes((byte,)), (t,))
            news = False
            n = io.host_count
            if n:
                host = twin.host_view[:n].tobytes()
                self.host_rx += host
                if self.on_host_bytes is not None:
                    self.on_host_bytes(host, htimes[:n])
                news = True
            if status == PLANT:
                self._plant_step(next_plant)
                news = True
            elif status == STUCK:
                break  # t_s is within the back end's clock resolution
            if news and stop is not None and stop():
                break
        return now

    def _service(self) -> bool:
        """Hand the firmware's new bytes to their peers; True when some came on the host port."""
        fut = self.fut
        if self._read_all is not None:
            if self._tx_ready is not None and not self._tx_ready():
                return False
            host, rc, enc = self._read_all()
        else:
            host, rc, enc = fut.read(HOST_PORT), fut.read(ROBOCLAW_PORT), fut.read(ENCODER_PORT)
        return self._deliver([_split_items(host), _split_items(rc), _split_items(enc)])

    def _deliver(self, parts: list[tuple[bytes, list[float]]]) -> bool:
        """Hand each port's (bytes, finish times) to its peer; True when some came on the host port."""
        (host, host_t), (rc, rc_t), (enc, enc_t) = parts
        capture = self.capture
        if host:
            self.host_rx += host
            if capture:
                capture.record(HOST_PORT, "fw>", host, host_t)
            if self.on_host_bytes is not None:
                self.on_host_bytes(host, host_t)
        if rc:
            if capture:
                capture.record(ROBOCLAW_PORT, "fw>", rc, rc_t)
            self.roboclaws.feed_bytes(rc, rc_t)
        if enc:
            if capture:
                capture.record(ENCODER_PORT, "fw>", enc, enc_t)
            self.encoders.feed_bytes(enc, enc_t)
        return bool(host)

    def _replier(self, port: int) -> Callable[[bytes, float], None]:
        """What an emulator calls to answer on ``port``: straight to the firmware unless captured."""
        if self.capture is None:
            return functools.partial(self._write, port)
        return lambda d, t: self._to_fw(port, d, t)

    def _to_fw(self, port: int, data: bytes, start_s: float) -> None:
        self._write(port, data, start_s)
        if self.capture:
            baud = self.fut.baud(port) or 1
            byte_s = 10.0 / baud
            t = max(start_s, self._line_free[port])
            times = []
            for _ in data:
                t += byte_s
                times.append(t)
            self._line_free[port] = t
            self.capture.record(port, ">fw", bytes(data), times)

    def wheel_speeds_rad_s(self) -> np.ndarray:
        """Actual motor speeds per wheel (16, block-major, rad/s, model sign convention)."""
        return self.roboclaws.speed_qpps.take(self._wheel_flat) * self._wheel_factor

    def _check_bauds(self) -> None:
        # A peripheral at another baud rate than the firmware's UART sees only framing errors.
        self.roboclaws.baud_mismatch = self.fut.baud(ROBOCLAW_PORT) != self.cfg.roboclaw_baud
        self.encoders.baud_mismatch = self.fut.baud(ENCODER_PORT) != self.cfg.encoder_baud

    def _plant_step(self, t: float) -> None:
        self._step_index += 1
        twin = self._twin
        if twin is None:
            self._check_bauds()  # cheap, and a reset (new begin()) is noticed within one plant step
            self.roboclaws.step(t, self._dt)
        elif twin.prepare(twin.h, t):  # the same checks, failsafe and motor step in C++
            noise = None
            if self._noise_qpps > 0.0:  # drawn as the reference draws it: same stream, same order
                noise = twin.noise_buf
                noise[:twin.noise_count] = self.rng.normal(0.0, self._noise_qpps, twin.noise_count).tolist()
            twin.step(twin.h, self._dt, noise)
        self.plant.step(self.wheel_speeds_rad_s(), self._dt)
        if self.pose_sensor is not None:
            self.pose_sensor.on_step(t, self.plant.pose)
        for hook in self.step_hooks:
            hook()
        if self._step_index % self.trace.every == 0 and self.trace.limit != 0:
            self._record()

    def _record(self) -> None:
        self.trace.samples.append(Sample(self._step_index * self._dt, self.plant.pose.copy(),
                                         self.plant.theta.copy()))

    def close(self) -> None:
        if self.capture:
            self.capture.close()
        if self._twin is not None:
            self._twin.close()
        self.fut.close()
