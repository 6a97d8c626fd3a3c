"""The firmware's clock seen from the host: what a pose measured at a host time is in ``time_us``.

Every telemetry frame carries the firmware's ``time_us`` when it was filled; it arrives a little later
(the frame's wire time, the USB latency). Over a sliding window the smallest ``host * rate - firmware``
is the offset with the least delay in it, and it follows a slow drift between the two crystals. ``rate``
is how many firmware seconds pass per host second: 1 on hardware, the simulation speed on the twin.
Answers are modulo 2^32 us like the firmware's own clock, so its wrap (every 71.6 minutes) is harmless.
"""

from __future__ import annotations

from collections import deque

WINDOW = 64          # frames: ~4 s of telemetry at every cycle, long enough to catch a low-delay one
_WRAP_US = 1 << 32


class FirmwareClock:
    def __init__(self, rate: float = 1.0, window: int = WINDOW) -> None:
        if not rate > 0.0:
            raise ValueError(f"rate must be > 0, got {rate}")
        self.rate = rate
        self._offsets: deque[float] = deque(maxlen=window)
        self._last_fw_us: int | None = None
        self._wraps = 0

    def observe(self, host_s: float, firmware_us: int) -> None:
        """A report stamped ``firmware_us`` arrived at host time ``host_s``."""
        if self._last_fw_us is not None and firmware_us < self._last_fw_us - _WRAP_US // 2:
            self._wraps += 1  # the firmware's clock wrapped
        elif self._last_fw_us is not None and firmware_us < self._last_fw_us:
            self._offsets.clear()  # time went back by less than a wrap: the firmware restarted
            self._wraps = 0
        self._last_fw_us = firmware_us
        fw_s = (firmware_us + self._wraps * _WRAP_US) * 1e-6
        self._offsets.append(host_s * self.rate - fw_s)

    @property
    def known(self) -> bool:
        return bool(self._offsets)

    def firmware_us(self, host_s: float) -> int:
        """The firmware's ``time_us`` at host time ``host_s`` (raises LookupError before any report)."""
        if not self._offsets:
            raise LookupError("no report from the firmware yet: its clock is unknown")
        fw_s = host_s * self.rate - min(self._offsets)
        return round(fw_s * 1e6) % _WRAP_US
