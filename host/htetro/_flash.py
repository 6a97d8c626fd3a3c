"""``htetro flash``: build the firmware and upload it to the Mega through its stk500v2 bootloader.

With PlatformIO installed and its AVR platform available, ``pio run -e mega -t upload``; otherwise the
CMake build of record (``make avr``) and avrdude with the Mega's stk500v2 bootloader (``-c wiring``,
which pulses DTR to enter it). Needs the source tree (or ``--hex FILE``).

A network port (``socket://HOST:PORT`` or ``rfc2217://HOST:PORT``, e.g. ``htetro sim serve --avr
--bootloader`` or a serial server in front of a real Mega) has no DTR line of its own: the board is
reset into its bootloader by a DTR pulse over RFC 2217 on the same address, then avrdude uploads over
the raw TCP stream (``-P net:HOST:PORT``). Every image is checked before anything is sent: a corrupt
Intel HEX file, or one built for another chip, is refused with one line.
"""

from __future__ import annotations

import shutil
import socket
import subprocess
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from ._hexfile import HexFileError, check_mega2560_application, read_hex
from .errors import HtetroError

AVRDUDE_BAUD = 115200  # the Mega 2560 bootloader's rate
PIO_ENV = "mega"
PIO_PROBE_TIMEOUT_S = 30
DTR_LOW_S = 0.05       # as avrdude's -c wiring: DTR released 50 ms, then asserted
RFC2217_TIMEOUT_S = 3.0
NETWORK_SCHEMES = ("socket://", "rfc2217://")


class FlashError(HtetroError):
    """The build or the upload failed, the image is not for this board, or a tool is missing."""


@dataclass(frozen=True)
class Step:
    text: str
    cmd: list[str] | None = None                 # a program to run (cwd = the source root)
    action: Callable[[], None] | None = None      # or something done here


# The firmware a wheel carries (setup.py builds it in); a source tree builds its own instead.
PACKAGED_HEX = Path(__file__).resolve().parent / "firmware" / "firmware.hex"


def source_root() -> Path | None:
    """The htetro source tree this package runs from, if it does (editable install / PYTHONPATH)."""
    root = Path(__file__).resolve().parents[2]
    return root if (root / "Makefile").is_file() and (root / "firmware" / "core").is_dir() else None


def pio_usable(root: Path | None) -> bool:
    if root is None or not (root / "platformio.ini").is_file() or shutil.which("pio") is None:
        return False
    try:
        probe = subprocess.run(["pio", "project", "config", "-d", str(root)], cwd=root, capture_output=True,
                               timeout=PIO_PROBE_TIMEOUT_S, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return probe.returncode == 0


def network_address(port: str) -> tuple[str, int] | None:
    """(host, port) of a socket:// or rfc2217:// URL, None for a serial device."""
    for scheme in NETWORK_SCHEMES:
        if port.startswith(scheme):
            rest = port[len(scheme):].split("/", 1)[0].split("?", 1)[0]
            host, sep, num = rest.rpartition(":")
            if not sep or not host or not num.isdigit():
                raise FlashError(f"{port}: expected {scheme}HOST:PORT")
            return host.strip("[]"), int(num)
    if "://" in port:
        raise FlashError(f"{port}: flash needs a serial device, socket://HOST:PORT or rfc2217://HOST:PORT")
    return None


# RFC 2217 (Telnet COM-PORT-OPTION) as a minimal client: announce the option, then SET-CONTROL.
_IAC, _SB, _SE, _WILL, _COM_PORT_OPTION, _SET_CONTROL = 255, 250, 240, 251, 44, 5
_DTR_ON, _DTR_OFF = 8, 9


def _set_control(value: int) -> bytes:
    return bytes([_IAC, _SB, _COM_PORT_OPTION, _SET_CONTROL, value, _IAC, _SE])


def reset_into_bootloader(host: str, port: int) -> None:
    """The Mega's auto-reset over the network: DTR released, then asserted, by RFC 2217 SET-CONTROL.

    A bare client (no waiting for the server's answers, which a full client such as pyserial's spends
    a second on): the stk500v2 bootloader waits only 0.84 s after the reset for avrdude, whose own
    start takes half of that."""
    try:
        with socket.create_connection((host, port), timeout=RFC2217_TIMEOUT_S) as sock:
            sock.sendall(bytes([_IAC, _WILL, _COM_PORT_OPTION]) + _set_control(_DTR_OFF))
            time.sleep(DTR_LOW_S)
            sock.sendall(_set_control(_DTR_ON))
            time.sleep(DTR_LOW_S)  # let the server act before the connection closes
    except OSError as exc:
        raise FlashError(f"cannot reset the board over rfc2217://{host}:{port}: {exc}") from None


def check_image(hex_path: str) -> None:
    """Refuse a corrupt image, or one that is not a Mega 2560 application, before any upload."""
    try:
        check_mega2560_application(read_hex(hex_path), Path(hex_path).name)
    except HexFileError as exc:
        raise FlashError(f"refusing to flash: {exc}") from None


def avrdude_command(port_arg: str, hex_path: str) -> list[str]:
    return ["avrdude", "-p", "atmega2560", "-c", "wiring", "-P", port_arg, "-b", str(AVRDUDE_BAUD), "-D",
            "-U", f"flash:w:{hex_path}:i"]


def plan(port: str, hex_path: str | None, use_pio: str, root: Path | None) -> list[Step]:
    """The steps, in order."""
    net = network_address(port)
    if net is None and (use_pio == "yes" or (use_pio == "auto" and hex_path is None and pio_usable(root))):
        if root is None:
            raise FlashError("PlatformIO needs the htetro source tree (platformio.ini)")
        cmd = ["pio", "run", "-e", PIO_ENV, "-t", "upload", "--upload-port", port]
        return [Step(" ".join(cmd), cmd=cmd)]
    if net is not None and use_pio == "yes":
        raise FlashError("--pio yes uploads to a serial device; for a network port htetro runs avrdude")
    steps: list[Step] = []
    if hex_path is None and root is None:
        # An installed package (a wheel): the firmware it was built with.
        if not PACKAGED_HEX.is_file():
            raise FlashError("no source tree to build from and no firmware in this package: pass --hex FILE")
        hex_path = str(PACKAGED_HEX)
    if hex_path is None:
        assert root is not None
        steps.append(Step("make avr", cmd=["make", "avr"]))
        hex_path = str(root / "build" / "avr" / "firmware.hex")
    image = hex_path
    steps.append(Step(f"check {Path(image).name}: Intel HEX for the ATmega2560",
                      action=lambda: check_image(image)))
    if net is not None:
        host, num = net
        steps.append(Step(f"reset into the bootloader: DTR pulse over rfc2217://{host}:{num}",
                          action=lambda: reset_into_bootloader(host, num)))
        # -x snooze: wait as the DTR toggle would, without toggling (a TCP stream has no DTR)
        cmd = [*avrdude_command(f"net:{host}:{num}", image), "-x", "snooze=100"]
        steps.append(Step(" ".join(cmd), cmd=cmd))
    else:
        steps.append(Step(" ".join(avrdude_command(port, image)), cmd=avrdude_command(port, image)))
    return steps


def flash(port: str | None, hex_path: str | None = None, dry_run: bool = False,
          use_pio: str = "auto") -> Iterator[str]:
    """Run (or with dry_run just show) the build and upload; yields one line per step."""
    if not port:
        raise FlashError("flash needs the Mega's port: htetro --port /dev/ttyACM0 flash "
                         "(or socket://HOST:PORT)")
    if hex_path is not None and not Path(hex_path).is_file():
        raise FlashError(f"no such file: {hex_path}")
    root = source_root()
    for step in plan(port, hex_path, use_pio, root):
        if dry_run:
            yield step.text
            continue
        if step.action is not None:
            yield step.text
            step.action()
            continue
        assert step.cmd is not None
        if shutil.which(step.cmd[0]) is None:
            raise FlashError(f"{step.cmd[0]} is not installed (tools/setup.sh installs it)")
        yield f"running: {step.text}"
        result = subprocess.run(step.cmd, cwd=root, check=False)
        if result.returncode != 0:
            raise FlashError(f"{step.cmd[0]} failed with exit code {result.returncode} (its output is above)")
    if not dry_run:
        yield "flashed; the board restarts into the new firmware"
