"""Which port a command talks to when none is named: ``$HTETRO_PORT``, else the one Arduino Mega on
USB (found by its USB vendor and product id: the Mega 2560's own, or a common clone's CH340 or FTDI
bridge). Never the simulated robot: that is ``--port sim``, asked for by name."""

from __future__ import annotations

import os
from dataclasses import dataclass

from .errors import PortError

__all__ = ["MEGA_USB_IDS", "NoPortFound", "UsbPort", "default_port", "find_megas"]

# (vendor id, product id) -> what it is
MEGA_USB_IDS: dict[tuple[int, int], str] = {
    (0x2341, 0x0010): "Arduino Mega 2560",
    (0x2341, 0x0042): "Arduino Mega 2560 R3",
    (0x2A03, 0x0010): "Arduino Mega 2560 (arduino.org)",
    (0x2A03, 0x0042): "Arduino Mega 2560 R3 (arduino.org)",
    (0x1A86, 0x7523): "CH340 USB serial (a Mega clone)",
    (0x0403, 0x6001): "FTDI FT232R USB serial (a Mega clone)",
}


class NoPortFound(PortError):
    """No port was named and none (or more than one) robot was found on USB."""


@dataclass(frozen=True)
class UsbPort:
    device: str
    what: str


def find_megas() -> list[UsbPort]:
    """The serial ports whose USB ids are a Mega's (or a clone's), sorted by device."""
    try:
        from serial.tools import list_ports
    except ImportError:  # pragma: no cover - pyserial is a dependency
        return []
    found = []
    for info in list_ports.comports():
        vid, pid = getattr(info, "vid", None), getattr(info, "pid", None)
        if vid is not None and pid is not None and (vid, pid) in MEGA_USB_IDS:
            found.append(UsbPort(info.device, MEGA_USB_IDS[(vid, pid)]))
    return sorted(found, key=lambda p: p.device)


def default_port() -> str:
    """``$HTETRO_PORT``, else the one Mega found on USB; NoPortFound (one line) otherwise."""
    named = os.environ.get("HTETRO_PORT", "").strip()
    if named:
        return named
    found = find_megas()
    if len(found) == 1:
        return found[0].device
    if not found:
        raise NoPortFound("no robot found: no --port, no $HTETRO_PORT and no Arduino Mega 2560 (nor a "
                          "CH340/FTDI clone) on USB; use --port sim for the simulated robot")
    names = ", ".join(f"{p.device} ({p.what})" for p in found)
    raise NoPortFound(f"{len(found)} Megas on USB: {names}; choose one with --port")
