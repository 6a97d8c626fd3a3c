"""The "firmware under test" interface: what the twin needs from a back end that runs the firmware.

Two back ends implement it: :class:`htetro.sim.native_fut.NativeFirmware` (the core compiled for the
host, ``libhtetro_native.so``) and ``htetro.sim.avr_fut.AvrFirmware`` (``firmware.elf`` in simavr).
Ports: 0 = host (USB), 1 = Roboclaw bus, 2 = hinge encoder bus. Bytes take 10 bit times on the wire.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

HOST_PORT = 0
ROBOCLAW_PORT = 1
ENCODER_PORT = 2
PORT_NAMES = ("host", "roboclaw", "encoder")


@runtime_checkable
class FirmwareUnderTest(Protocol):
    def now_s(self) -> float: ...

    def advance(self, until_s: float) -> float:
        """Run the firmware up to until_s; return early (the time reached) right after a TX burst ends
        on any port (that port's TX went idle), so a peer can answer in time."""
        ...

    def read(self, port: int) -> list[tuple[float, int]]:
        """Bytes the firmware sent since the last read: (time the byte finished on the wire, byte)."""
        ...

    def write(self, port: int, data: bytes, start_s: float) -> None:
        """Bytes for the firmware; they arrive from start_s on, paced at the port's baud rate."""
        ...

    def baud(self, port: int) -> int: ...

    def reset(self, cause: str = "power_on") -> None:
        """Reset the MCU; keeps the EEPROM contents."""
        ...

    def eeprom(self) -> bytes: ...

    def close(self) -> None: ...
