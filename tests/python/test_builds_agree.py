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
