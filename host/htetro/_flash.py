"""``htetro flash``: build the firmware and upload it to the Mega.

With PlatformIO installed and its AVR platform available, ``pio run -e mega -t upload``; otherwise the
CMake build of record (``make avr``) and avrdude with the Mega's stk500v2 bootloader
(``-c wiring``, which pulses DTR to enter it). Needs the source tree (or ``--hex FILE``).
"""

from __future__ import annotations

import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path

from .errors import HtetroError

AVRDUDE_BAUD = 115200  # the Mega 2560 bootloader's rate
PIO_ENV = "mega"
PIO_PROBE_TIMEOUT_S = 30


class FlashError(HtetroError):
    """The build or the upload failed, or a tool is missing."""


def source_root() -> Path | None:
    """The htetro source tree this package runs from, if it does (editable install / PYTHONPATH)."""
    root = Path(__file__).resolve().parents[2]
    return root if (root / "Makefile").is_file() and (root / "firmware" / "core").is_dir() else None


def pio_usable(root: Path | None) -> bool:
    if root is None or not (root / "platformio.ini").is_file() or shutil.which("pio") is None:
        return False
    try:
        probe = subprocess.run(["pio", "platform", "show", "atmelavr"], cwd=root, capture_output=True,
                               timeout=PIO_PROBE_TIMEOUT_S, check=False)
    except (OSError, subprocess.TimeoutExpired):
        return False
    return probe.returncode == 0


def plan(port: str, hex_path: str | None, use_pio: str, root: Path | None) -> list[list[str]]:
    """The commands to run, in order (cwd = the source root)."""
    if use_pio == "yes" or (use_pio == "auto" and hex_path is None and pio_usable(root)):
        if root is None:
            raise FlashError("PlatformIO needs the htetro source tree (platformio.ini)")
        return [["pio", "run", "-e", PIO_ENV, "-t", "upload", "--upload-port", port]]
    cmds: list[list[str]] = []
    if hex_path is None:
        if root is None:
            raise FlashError("no source tree to build from: pass --hex FILE")
        cmds.append(["make", "avr"])
        hex_path = str(root / "build" / "avr" / "firmware.hex")
    cmds.append(["avrdude", "-p", "atmega2560", "-c", "wiring", "-P", port, "-b", str(AVRDUDE_BAUD), "-D",
                 "-U", f"flash:w:{hex_path}:i"])
    return cmds


def flash(port: str | None, hex_path: str | None = None, dry_run: bool = False,
          use_pio: str = "auto") -> Iterator[str]:
    """Run (or with dry_run just show) the build and upload; yields one line per step."""
    if not port or "://" in port:
        raise FlashError("flash needs the Mega's serial device: htetro --port /dev/ttyACM0 flash")
    if hex_path is not None and not Path(hex_path).is_file():
        raise FlashError(f"no such file: {hex_path}")
    root = source_root()
    for cmd in plan(port, hex_path, use_pio, root):
        line = " ".join(cmd)
        if dry_run:
            yield line
            continue
        if shutil.which(cmd[0]) is None:
            raise FlashError(f"{cmd[0]} is not installed (tools/setup.sh installs it)")
        yield f"running: {line}"
        result = subprocess.run(cmd, cwd=root, check=False)
        if result.returncode != 0:
            raise FlashError(f"{cmd[0]} failed with exit code {result.returncode}")
    if not dry_run:
        yield "flashed; the board restarts into the new firmware"
