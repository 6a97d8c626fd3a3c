"""Flashing through the Mega's real stk500v2 bootloader, end to end, on the emulated ATmega2560.

``htetro sim serve --avr --bootloader --erased`` runs Debian's stock ``stk500boot_v2_mega2560.hex`` in
the boot section, behind a TCP port; ``htetro --port socket://... flash`` and ``pio run -t upload``
upload with avrdude (``-c wiring``) as they would to a board: a DTR pulse over RFC 2217 resets it into
the bootloader. Then the new firmware boots and answers hello, keeps its parameters, and reports the
reset cause right although the bootloader clears MCUSR. In simulated time (no server): every reset
cause through the bootloader.
"""

from __future__ import annotations

import configparser
import json
import re
import shutil
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest

from _support import skip_unless_strict
from htetro import _protocol as p
from htetro._hexfile import read_hex
from htetro.sim.avr_fut import (
    AvrFirmware,
    default_bootloader_path,
    default_elf_path,
    read_elf,
    simavr_available,
)
from htetro.sim.host import SimHost
from htetro.sim.world import World

ROOT = Path(__file__).resolve().parents[2]
HEX = ROOT / "build/avr/firmware.hex"
PIO_HEX = ROOT / ".pio/build/mega/firmware.hex"


def _need_simavr_and_bootloader() -> Path:
    if not simavr_available() or not default_elf_path().exists() or not HEX.exists():
        skip_unless_strict("libhtetro_simavr.so or build/avr/firmware.{elf,hex} not built (`make`)")
    try:
        return default_bootloader_path()
    except FileNotFoundError as exc:
        skip_unless_strict(str(exc))


# ---- reset causes behind the bootloader, in simulated time ----

def test_every_reset_cause_is_reported_right_behind_the_stk500v2_bootloader() -> None:
    boot = _need_simavr_and_bootloader()
    fut = AvrFirmware(bootloader=boot)
    assert fut.bootloader_address == 0x3E000 and fut.pc() == 0x3E000   # BOOTRST: reset starts it
    world = World(fut=fut)
    host = SimHost(world)
    try:
        world.run_until(world.now_s() + 1.2)  # the bootloader waits 0.84 s for avrdude, then starts it
        hello = host.connect(telemetry_every_cycles=0)
        assert hello.reset_cause == p.ResetCause.POWER_ON
        assert fut.read_sram(0x54, 1) == b"\x00"                     # MCUSR: the bootloader cleared it

        fut.reset("external")                                         # the reset button, or DTR
        world.run_until(world.now_s() + 1.2)
        assert host.connect(telemetry_every_cycles=0).reset_cause == p.ResetCause.EXTERNAL

        fut.hang_main_loop()                  # a hang: the watchdog's interrupt notes it, then resets
        world.run_until(world.now_s() + 0.5)
        assert fut.watchdog_resets() == 1
        # This stock hex's "straight to the application" after WDRF lands in erased flash at 0x20000
        # (EICALL with EIND = 1) and runs on into the bootloader, which then waits as after any reset
        # with MCUSR cleared: only the firmware's own note says watchdog.
        world.run_until(world.now_s() + 1.2)
        assert host.connect(telemetry_every_cycles=0).reset_cause == p.ResetCause.WATCHDOG

        fut.reset("power_on")
        world.run_until(world.now_s() + 1.2)
        assert host.connect(telemetry_every_cycles=0).reset_cause == p.ResetCause.POWER_ON
    finally:
        world.close()


def test_without_the_bootloader_mcusr_still_decides() -> None:
    _need_simavr_and_bootloader()
    world = World(fut=AvrFirmware())
    host = SimHost(world)
    try:
        assert host.connect(telemetry_every_cycles=0).reset_cause == p.ResetCause.POWER_ON
        world.fut.reset("external")
        world.run_until(world.now_s() + 0.3)
        assert host.connect(telemetry_every_cycles=0).reset_cause == p.ResetCause.EXTERNAL
    finally:
        world.close()


def _sram_plan() -> dict[str, int]:
    """firmware/arduino/sram.ini, which the link, make size, pio and the AVR bench read."""
    parser = configparser.ConfigParser()
    assert parser.read(ROOT / "firmware/arduino/sram.ini")
    return {key: int(value, 0) for key, value in parser["htetro_sram"].items()}


def test_every_build_links_the_reset_markers_at_the_plans_address_below_the_static_data() -> None:
    plan = _sram_plan()
    elves = [path for path in (default_elf_path(), PIO_HEX.with_suffix(".elf")) if path.exists()]
    if not elves:
        skip_unless_strict("no firmware.elf built (`make`)")
    for path in elves:
        elf = read_elf(path)
        noinit_at, noinit_size = elf.sections[".noinit"]
        assert noinit_at == plan["noinit_address"], path
        assert elf.sections[".data"][0] == plan["data_address"] >= noinit_at + noinit_size, path
        marker = elf.symbols["htetro_warm_marker"]
        assert noinit_at <= marker.value and marker.value + marker.size <= noinit_at + noinit_size
        # Static data may grow to its budget without moving them, and leaves the plan's margin of stack.
        static_top = (plan["data_address"] & 0xFFFF) + plan["static_budget_bytes"]
        assert static_top + plan["stack_margin_bytes"] <= 0x200 + plan["total_bytes"]


def test_the_bootloader_leaves_the_reset_markers_as_the_firmware_left_them() -> None:
    boot = _need_simavr_and_bootloader()
    plan = _sram_plan()
    noinit = plan["noinit_address"] & 0xFFFF
    fut = AvrFirmware(bootloader=boot)
    try:
        fut.advance(1.5)                                     # through the bootloader into the firmware
        marker = fut.read_symbol("htetro_warm_marker")
        assert marker == (0x68746574).to_bytes(4, "little")  # written once the firmware runs
        fut.reset("external")
        fut.clear_sp_min()
        fut.advance(fut.now_s() + 0.5)                       # inside the bootloader's wait for avrdude
        assert fut.pc() >= 0x3E000
        assert fut.read_symbol("htetro_warm_marker") == marker
        assert fut.sp_min() > noinit + 16                    # its stack (~0.3 KB under RAMEND) far above
    finally:
        fut.close()


# ---- the flash round trip over the served socket, in real time ----

def _htetro(*args: str, timeout: float = 300.0) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "htetro.cli", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, check=False)


@pytest.fixture(scope="module")
def served() -> Iterator[str]:
    _need_simavr_and_bootloader()
    if shutil.which("avrdude") is None:
        skip_unless_strict("avrdude is not installed")
    proc = subprocess.Popen([sys.executable, "-m", "htetro.sim.serve", "--avr", "--bootloader", "--erased",
                             "--listen", "127.0.0.1:0"], cwd=ROOT, stderr=subprocess.PIPE, text=True)
    assert proc.stderr is not None
    line = proc.stderr.readline()
    found = re.search(r"socket://(127\.0\.0\.1:\d+)", line)
    assert found, line
    try:
        yield found[1]
    finally:
        proc.terminate()
        proc.wait(timeout=10)


def _info(addr: str) -> dict[str, object]:
    out = _htetro("--json", "--port", f"socket://{addr}", "info")
    assert out.returncode == 0, out.stderr
    info: dict[str, object] = json.loads(out.stdout)
    return info


def test_a_blank_board_is_flashed_through_its_bootloader_and_boots(served: str) -> None:
    out = _htetro("--port", f"socket://{served}", "--timeout", "1", "flash", "--hex", str(HEX))
    assert out.returncode == 0, out.stdout + out.stderr
    assert "parameters not saved" in out.stderr                  # a blank board has none
    assert "reset into the bootloader: DTR pulse over rfc2217://" in out.stdout
    assert "bytes of flash verified" in out.stderr                # avrdude read every page back
    info = _info(served)
    assert info["protocol_hash"] == p.PROTOCOL_HASH and info["build_id"] != 0


def test_a_corrupt_or_foreign_image_is_refused_before_anything_is_sent(served: str, tmp_path: Path) -> None:
    lines = HEX.read_text().splitlines()
    lines[10] = lines[10][:-2] + f"{(int(lines[10][-2:], 16) + 1) & 0xFF:02X}"   # a bad checksum
    (tmp_path / "corrupt.hex").write_text("\n".join(lines) + "\n")
    corrupt = str(tmp_path / "corrupt.hex")
    out = _htetro("--port", f"socket://{served}", "flash", "--no-params", "--hex", corrupt)
    assert out.returncode == 1 and "checksum mismatch" in out.stderr and "avrdude" not in out.stdout
    # An ATmega328P image: 26 interrupt vectors, then code.
    vectors = b"".join(b"\x0c\x94\x34\x00" for _ in range(26)) + b"\x11\x24" * 64
    records = [f":{len(vectors[i:i + 16]):02X}{i:04X}00{vectors[i:i + 16].hex().upper()}"
               for i in range(0, len(vectors), 16)]
    records = [r + f"{(-sum(bytes.fromhex(r[1:]))) & 0xFF:02X}" for r in records] + [":00000001FF"]
    (tmp_path / "uno.hex").write_text("\n".join(records) + "\n")
    assert read_hex(tmp_path / "uno.hex").size == len(vectors)
    out = _htetro("--port", f"socket://{served}", "flash", "--no-params", "--hex", str(tmp_path / "uno.hex"))
    assert out.returncode == 1 and "not an ATmega2560 image" in out.stderr
    assert "26 interrupt vectors" in out.stderr


def test_a_second_flash_over_a_running_firmware_keeps_its_parameters(served: str, tmp_path: Path) -> None:
    addr = f"socket://{served}"
    assert _htetro("--port", addr, "param", "set", "settle_ms", "1500").returncode == 0
    assert _htetro("--port", addr, "param", "save").returncode == 0
    dump = tmp_path / "params.json"
    assert _htetro("--port", addr, "param", "dump", str(dump)).returncode == 0
    if shutil.which("pio") or (ROOT / ".venv/bin/pio").exists():
        pio = shutil.which("pio") or str(ROOT / ".venv/bin/pio")
        if not PIO_HEX.exists():
            skip_unless_strict(f"{PIO_HEX} not built (`make test-pio`)")
        out = subprocess.run([pio, "run", "-e", "mega", "-t", "upload", "--upload-port", addr], cwd=ROOT,
                             capture_output=True, text=True, timeout=300, check=False)
        assert out.returncode == 0, out.stdout[-2000:] + out.stderr[-2000:]
        assert "bytes of flash verified" in out.stdout + out.stderr
    else:
        skip_unless_strict("PlatformIO is not installed: `pio run -t upload` not tried")
    info = _info(served)
    assert info["reset_cause"] == "EXTERNAL"            # DTR, through the bootloader that clears MCUSR
    out = _htetro("--port", addr, "param", "get", "settle_ms")
    assert out.returncode == 0 and "1500" in out.stdout

    # param restore puts the dump back; a dump naming a parameter this firmware lacks is refused whole
    assert _htetro("--port", addr, "param", "set", "settle_ms", "900").returncode == 0
    out = _htetro("--port", addr, "param", "restore", str(dump))
    assert out.returncode == 0 and "settle_ms" in out.stdout, out.stderr
    assert "1500" in _htetro("--port", addr, "param", "get", "settle_ms").stdout
    other = json.loads(dump.read_text())
    other["param_table_hash"] = "00000000"
    other["params"]["settle_ms_v2"] = other["params"].pop("settle_ms")
    (tmp_path / "other.json").write_text(json.dumps(other))
    out = _htetro("--port", addr, "param", "restore", str(tmp_path / "other.json"))
    assert out.returncode == 1 and "nothing applied" in out.stderr and "Traceback" not in out.stderr
    assert "settle_ms_v2: no such parameter in this firmware" in out.stderr

