"""The native twin and the AVR binary are one firmware: what they report about themselves agrees."""

from __future__ import annotations

from _support import skip_unless_strict
from htetro.sim.avr_fut import AvrFirmware, default_elf_path, simavr_available
from htetro.sim.host import SimHost
from htetro.sim.world import World


def test_the_native_and_the_avr_build_report_one_parameter_table_hash() -> None:
    # Issue 9 item 9: the hash covered the row structs' bytes, padding included (0x5E25 native, 0xACA6 AVR).
    if not simavr_available() or not default_elf_path().exists():
        skip_unless_strict("simavr harness or firmware.elf not built")
    hashes = {}
    for name, world in (("native", World()), ("avr", World(fut=AvrFirmware()))):
        try:
            hashes[name] = SimHost(world).connect(telemetry_every_cycles=0).param_table_hash
        finally:
            world.close()
    assert hashes["native"] == hashes["avr"] != 0, {k: f"0x{v:04X}" for k, v in hashes.items()}


def board_limits() -> dict[str, int]:
    """The constants of firmware/core/board_limits.h, read from the header."""
    import re
    from pathlib import Path

    text = (Path(__file__).resolve().parents[2] / "firmware" / "core" / "board_limits.h").read_text()
    return {name: int(value) for name, value in re.findall(r"constexpr \w+ (k\w+) = (\d+);", text)}


def test_the_avr_image_allocates_the_rings_the_twin_simulates() -> None:
    # Issue 9: the twin had 64-byte rings and a 500 ms watchdog against 256/64/32 bytes and 250 ms on the
    # board. Both now take board_limits.h; here the ELF's own buffers are measured against it.
    import shutil
    import subprocess

    nm = shutil.which("avr-nm")
    if nm is None or not default_elf_path().exists():
        skip_unless_strict("avr-nm or firmware.elf missing")
    out = subprocess.run([nm, "-S", "-C", str(default_elf_path())], capture_output=True, text=True,
                         check=True).stdout
    sizes = {line.split()[-1].split("::")[-1]: int(line.split()[1], 16) for line in out.splitlines()
             if line.count(" ") >= 3 and "::" in line}
    limits = board_limits()
    for port in ("host", "roboclaw", "encoder"):
        for direction in ("rx", "tx"):
            want = limits[f"k{port.capitalize()}{direction.capitalize()}Bytes"]
            assert sizes[f"{port}_{direction}"] == want, (port, direction)
    assert limits["kWatchdogTimeoutMs"] == 250
