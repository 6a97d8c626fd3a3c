"""A pyserial-like port whose far end is a whole simulated robot (the firmware's USB port).

Two clocks are possible:

- ``speed=1.0`` (default) or any positive factor: a background thread runs the world at that many
  simulated seconds per wall second, so a host that keeps time by the wall clock (heartbeats,
  timeouts) sees a robot that behaves like the real one. ``.timeout`` is wall seconds. With
  ``catch_up`` (default) simulated time that fell behind is made up by running faster; without it
  the lost time is dropped and the pace stays even.
- ``speed=None``: no thread; the world runs only inside ``read()``, as far as needed to produce the
  bytes asked for or until ``.timeout`` *simulated* seconds have passed. Fully deterministic.

In the paced modes ``with port.hold():`` stops simulated time while the host computes, and
``port.pace_limit`` (a callable giving a simulated time) keeps the world from running past it.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable, Iterator
from typing import IO, Any

from .config import PlantConfig, load_plant_config
from .fut import FirmwareUnderTest
from .world import LIVE_TRACE_SAMPLES, World

_SLICE_S = 0.005  # simulated time the background thread runs between looks at the wall clock
_NUDGE_S = 0.001  # wall time to wait before going on with a slice cut short after host bytes


class SimSerialPort:
    def __init__(self, *, plant: str | None = None, seed: int | None = None, avr: bool = False,
                 speed: float | None = 1.0, timeout: float | None = None,
                 capture: IO[str] | None = None, cfg: PlantConfig | None = None,
                 fut: FirmwareUnderTest | None = None, catch_up: bool = True,
                 trace_limit: int | None = LIVE_TRACE_SAMPLES, **_ignored: Any) -> None:
        if cfg is None:
            cfg = load_plant_config(plant) if seed is None else load_plant_config(plant, seed=seed)
        if speed is not None and not speed > 0:
            raise ValueError(f"speed must be a positive factor or None, got {speed!r}")
        # A port lives as long as its user wants: only the latest trace samples are kept.
        self.world = World(cfg, fut=fut, avr=avr, capture=capture, trace_limit=trace_limit)
        self.timeout = timeout
        self.write_timeout: float | None = None
        self.port = "sim"
        self.name = "sim"
        self.is_open = True
        self._speed = speed
        self._catch_up = catch_up
        self.lag_s = 0.0  # how far simulated time has fallen behind the wall clock (paced modes)
        self._rx = bytearray()
        self._tx: list[bytes] = []
        self._cond = threading.Condition()
        self._error: BaseException | None = None
        self._held = False
        # Optional: simulated time the world must not run past (a host that paces the twin by what it
        # has acted on); called by the sim thread before each slice.
        self.pace_limit: Callable[[], float] | None = None
        self._thread: threading.Thread | None = None
        if speed is not None:
            self._thread = threading.Thread(target=self._run, name="htetro-sim", daemon=True)
            self._thread.start()

    # ---- background clock ----
    def _run(self) -> None:
        world = self.world
        assert self._speed is not None
        wall0 = time.monotonic()
        sim0 = world.now_s()
        try:
            while True:
                with self._cond:
                    if self._held:
                        self._cond.wait_for(lambda: not self._held or not self.is_open)
                        wall0, sim0 = time.monotonic(), world.now_s()  # no catching up on the pause
                    if not self.is_open:
                        return
                    pending, self._tx = self._tx, []
                for chunk in pending:
                    world.write_host(chunk)
                # At most one slice ahead of the wall clock, also when a write ended the wait early.
                now = world.now_s()
                target = min(now + _SLICE_S, sim0 + (time.monotonic() - wall0) * self._speed + _SLICE_S)
                limit = self.pace_limit
                if limit is not None and target > (lim := limit()):
                    if lim <= now:  # the host has not caught up: wait for it a little, then look again
                        with self._cond:
                            self._cond.wait(_NUDGE_S)
                        continue
                    target = lim
                cut_short = bool(pending) and target < now + _SLICE_S
                if target > now:
                    world.run_until(target)
                else:
                    target = now
                got = world.take_host()
                if got:
                    with self._cond:
                        self._rx.extend(got)
                        self._cond.notify_all()
                ahead = (target - sim0) / self._speed - (time.monotonic() - wall0)
                if ahead > 0:
                    # Bytes from the host end the wait early, so their answer need not sit out the
                    # rest of the slice; a slice that the lead cut short right after such bytes goes
                    # on as soon as the wall clock allows a little more, not a whole slice later.
                    with self._cond:
                        self._cond.wait_for(lambda: bool(self._tx) or not self.is_open,
                                            timeout=min(ahead, _NUDGE_S) if cut_short else ahead)
                elif not self._catch_up:
                    # Behind the wall clock (a slow machine): carry on from here rather than rush.
                    wall0, sim0 = time.monotonic(), target
                else:
                    self.lag_s = -ahead
        except BaseException as exc:  # surfaced to the reader instead of dying silently
            with self._cond:
                self._error = exc
                self._cond.notify_all()

    @contextlib.contextmanager
    def hold(self) -> Iterator[None]:
        """Simulated time stands still inside this block (paced modes): the host can think for as long as
        it needs (e.g. re-plan) without the firmware's host timeout running out meanwhile."""
        with self._cond:
            self._held = True
        try:
            yield
        finally:
            with self._cond:
                self._held = False
                self._cond.notify_all()

    def _check(self) -> None:
        if not self.is_open:
            raise OSError("the simulated port is closed")
        if self._error is not None:
            raise OSError(f"the simulated robot stopped: {self._error!r}") from self._error

    # ---- pyserial surface ----
    @property
    def in_waiting(self) -> int:
        if self._thread is None:
            self._pump(0.0)
        with self._cond:
            return len(self._rx)

    def read(self, size: int = 1) -> bytes:
        self._check()
        if self._thread is None:
            self._pump_until(size)
        else:
            deadline = None if self.timeout is None else time.monotonic() + self.timeout
            with self._cond:
                while len(self._rx) < size and self._error is None and self.is_open:
                    left = None if deadline is None else deadline - time.monotonic()
                    if left is not None and left <= 0:
                        break
                    self._cond.wait(left)
        with self._cond:
            out = bytes(self._rx[:size])
            del self._rx[:size]
        if not out:
            self._check()
        return out

    def read_all(self) -> bytes:
        return self.read(self.in_waiting)

    def write(self, data: bytes) -> int:
        self._check()
        data = bytes(data)
        if self._thread is None:
            self.world.write_host(data)
        else:
            with self._cond:
                self._tx.append(data)
                self._cond.notify_all()
        return len(data)

    def flush(self) -> None:
        self._check()

    def reset_input_buffer(self) -> None:
        with self._cond:
            self._rx.clear()

    def reset_output_buffer(self) -> None:
        with self._cond:
            self._tx.clear()

    def close(self) -> None:
        with self._cond:
            if not self.is_open:
                return
            self.is_open = False
            self._cond.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
        self.world.close()

    def __enter__(self) -> SimSerialPort:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ---- stepped clock ----
    def _pump(self, sim_s: float) -> None:
        world = self.world
        world.run_until(world.now_s() + sim_s)
        self._rx.extend(world.take_host())

    def _pump_until(self, size: int) -> None:
        world = self.world
        limit = None if self.timeout is None else world.now_s() + self.timeout
        self._rx.extend(world.take_host())
        while len(self._rx) < size:
            step_end = world.now_s() + _SLICE_S
            if limit is not None:
                if world.now_s() >= limit - 1e-9:  # within the clock resolution
                    return
                step_end = min(step_end, limit)
            world.run_until(step_end, stop=lambda: bool(world.host_rx))
            self._rx.extend(world.take_host())
