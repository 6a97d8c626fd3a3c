"""The simavr harness on its own test program (firmware/simavr/testprog/testprog.c).

These pin the harness's behaviour before the real firmware is involved: byte timing at the baud the
program set, no byte lost when the UART signals XOFF, EEPROM kept across a reset, the watchdog resetting
a hung program with WDRF in MCUSR, a dead core reported as an error, the stack watermark and profiler.
"""

from __future__ import annotations

import itertools
import shutil
import struct
import subprocess
from collections.abc import Iterator
from pathlib import Path

import pytest

from _support import require, skip_unless_strict
from htetro.sim.avr_fut import AvrFirmware, AvrFirmwareError, read_elf, repo_root, simavr_available

pytestmark = require(simavr_available(), "libhtetro_simavr.so not built (needs libsimavr)")

TESTPROG = repo_root() / "firmware" / "simavr" / "testprog" / "testprog.c"
MCUSR_PORF, MCUSR_EXTRF, MCUSR_WDRF = 0x01, 0x02, 0x08
BOOT = 0xA0


@pytest.fixture(scope="module")
def testprog_elf(tmp_path_factory: pytest.TempPathFactory) -> Path:
    gcc = shutil.which("avr-gcc")
    if gcc is None:
        skip_unless_strict("avr-gcc not installed: cannot build the harness test program")
    out = tmp_path_factory.mktemp("testprog") / "testprog.elf"
    subprocess.run([gcc, "-mmcu=atmega2560", "-DF_CPU=16000000UL", "-Os", "-std=gnu11", "-Wall", "-Wextra",
                    "-Werror", "-o", str(out), str(TESTPROG)], check=True)
    return out


@pytest.fixture
def board(testprog_elf: Path) -> Iterator[AvrFirmware]:
    fw = AvrFirmware(testprog_elf)
    assert [b for _, b in run_for(fw, 0.005)] == [BOOT, MCUSR_PORF]
    yield fw
    fw.close()


def run_for(fw: AvrFirmware, seconds: float, port: int = 0) -> list[tuple[float, int]]:
    end = fw.now_s() + seconds
    got: list[tuple[float, int]] = []
    while fw.now_s() < end:
        fw.advance(end)
        got += fw.read(port)
    return got


def test_baud_and_byte_time_follow_the_registers(board: AvrFirmware) -> None:
    assert board.actual_baud(0) == 16_000_000 // (8 * 17)   # U2X, UBRR 16: 115200 is 117647 on the chip
    assert board.baud(0) == 115200                          # the standard rate it serves (+2.1%)
    assert board.actual_baud(1) == board.actual_baud(2) == 16_000_000 // (8 * 52)
    assert board.baud(1) == board.baud(2) == 38400
    assert board.byte_cycles(0) == 10 * 8 * 17      # 8N1 is 10 bits, not simavr's 11


def test_echo_is_timed_on_the_wire(board: AvrFirmware) -> None:
    bt = board.byte_cycles(0)
    start = board.now_cycles()
    board.write(0, b"\x11", board.now_s())
    got = []
    while not got:
        board.advance(board.now_s() + 0.001)
        got = board.read_cycles(0)
    (done, value), = got
    rx_end = start + bt
    assert value == 0x11
    # The echo leaves after the RX stop bit plus the program's few instructions, then takes a byte time.
    assert rx_end + bt <= done <= rx_end + bt + 200


def test_echo_on_the_bus_ports(board: AvrFirmware) -> None:
    for port in (1, 2):
        board.write(port, b"\x01\x02\x03", board.now_s())
        assert [b for _, b in run_for(board, 0.005, port)] == [1, 2, 3]


def test_advance_returns_when_a_tx_burst_ends(board: AvrFirmware) -> None:
    board.write(0, b"\x05", board.now_s())
    t = board.advance(board.now_s() + 0.05)
    got = board.read(0)
    assert got and got[-1][0] == pytest.approx(t, abs=1e-9)   # returned exactly as the stop bit left
    assert t < board.now_s() + 0.05 - 0.04


def test_no_byte_lost_while_the_uart_signals_xoff(board: AvrFirmware) -> None:
    board.write(0, bytes([0xC1, 100]), board.now_s())          # the program stops reading for 100 ms
    data = bytes((i * 37) % 0x80 for i in range(300))          # 26 ms of bytes: far more than its FIFO
    board.write(0, data, board.now_s())
    got = run_for(board, 0.25)
    assert bytes(b for _, b in got) == data
    stats = board.uart_stats(0)
    assert stats["rx_held_by_xoff"] > 0
    # simavr's FIFO hid what the real two-byte FIFO would have lost: the harness counts it.
    assert stats["rx_hw_overruns"] > 200
    times = [t for t, _ in got]
    assert len(times) == len(data) >= 2
    assert all(b - a >= board.byte_cycles(0) / 16e6 - 1e-9 for a, b in itertools.pairwise(times))


def test_bytes_are_lost_while_the_receiver_is_off(testprog_elf: Path) -> None:
    fw = AvrFirmware(testprog_elf)
    fw.write(0, b"\x33", 0.0)                                  # before main() enabled the UART
    got = run_for(fw, 0.01)
    assert [b for _, b in got] == [BOOT, MCUSR_PORF]
    assert fw.uart_stats(0)["rx_dropped_uart_off"] == 1
    fw.close()


def test_eeprom_survives_a_reset(board: AvrFirmware) -> None:
    board.write(0, bytes([0xC2, 0x23, 0x01, 0x5A]), board.now_s())
    assert [b for _, b in run_for(board, 0.01)] == [0xC2]
    assert board.eeprom()[0x123] == 0x5A
    assert board.eeprom()[0x124] == 0xFF                       # erased cells read 0xFF
    board.reset("external")
    assert [b for _, b in run_for(board, 0.01)] == [BOOT, MCUSR_EXTRF]
    board.write(0, bytes([0xC3, 0x23, 0x01]), board.now_s())
    assert [b for _, b in run_for(board, 0.01)] == [0xC3, 0x5A]
    assert board.reset_cause() == "external"


def test_eeprom_image_can_be_loaded(board: AvrFirmware) -> None:
    board.set_eeprom(bytes([7, 8, 9]))
    board.write(0, bytes([0xC3, 0x02, 0x00]), board.now_s())
    assert [b for _, b in run_for(board, 0.01)] == [0xC3, 9]
    with pytest.raises(ValueError, match="does not fit"):
        board.set_eeprom(bytes(5000))


def test_watchdog_resets_a_hung_program(board: AvrFirmware) -> None:
    t0 = board.now_s()
    board.write(0, bytes([0xC4]), t0)                          # watchdog on at 60 ms, then hang
    got = run_for(board, 0.2)
    assert [b for _, b in got] == [BOOT, MCUSR_WDRF]           # it came back and saw the cause
    assert 0.06 < got[0][0] - t0 < 0.08
    assert board.watchdog_resets() == 1
    assert board.reset_cause() == "watchdog"
    board.write(0, b"\x21", board.now_s())                     # and it works again
    assert [b for _, b in run_for(board, 0.01)] == [0x21]


def test_time_is_monotonic_across_resets(board: AvrFirmware) -> None:
    before = board.now_s()
    board.reset("power_on")
    assert board.now_s() >= before
    assert [b for _, b in run_for(board, 0.01)] == [BOOT, MCUSR_PORF]
    assert board.reset_count() == 1


def test_a_dead_core_is_an_error(board: AvrFirmware) -> None:
    board.write(0, bytes([0xC5]), board.now_s())               # sleep with interrupts off
    with pytest.raises(AvrFirmwareError, match="sleep with interrupts off"):
        run_for(board, 0.05)


def test_unknown_reset_cause_and_port_are_rejected(board: AvrFirmware) -> None:
    with pytest.raises(ValueError, match="watchdog"):
        board.reset("software")
    with pytest.raises(ValueError, match="no such port"):
        board.read(3)


def test_stack_watermark_sees_the_deepest_frame(board: AvrFirmware) -> None:
    board.clear_sp_min()
    board.write(0, bytes([0xC6]), board.now_s())
    got = [b for _, b in run_for(board, 0.01)]
    assert got[0] == 0xC6
    deepest_seen_by_program = got[1] | (got[2] << 8)
    assert board.sp_min() == deepest_seen_by_program
    assert board.sp_min() < board.ramend - 10 * 35             # ten nested frames of 32+ bytes


def test_profiler_times_each_call(board: AvrFirmware) -> None:
    slot = board.profile_symbol("uart_put")
    board.write(0, b"\x01\x02\x03", board.now_s())
    run_for(board, 0.01)
    calls = board.profile_take(slot)
    assert len(calls) == 3
    # uart_put waits for UDRE: the first returns at once, the others wait for the previous byte.
    assert all(0 < c < 2 * board.byte_cycles(0) for _, c in calls)
    assert board.profile_take(slot) == []


def test_elf_reader_finds_sections_and_symbols(testprog_elf: Path) -> None:
    info = read_elf(testprog_elf)
    assert info.section_size(".text") > 500
    assert info.find("main") is not None and info.find("main").kind == 2
    assert info.flash_bytes == info.section_size(".text") + info.section_size(".data")


def test_files_that_are_not_avr_firmware_are_refused(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="make avr"):
        AvrFirmware(tmp_path / "missing.elf")
    garbage = tmp_path / "garbage.elf"
    garbage.write_bytes(b"not an elf at all")
    with pytest.raises(ValueError, match="not a little-endian 32-bit ELF"):
        AvrFirmware(garbage)
    host_elf = tmp_path / "host.elf"
    host_elf.write_bytes(b"\x7fELF\x01\x01\x01" + bytes(10) + struct.pack("<H", 3) + bytes(40))
    with pytest.raises(ValueError, match="not for the AVR"):
        AvrFirmware(host_elf)
