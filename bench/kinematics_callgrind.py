#!/usr/bin/env python3
"""Cost of one full kinematic evaluation (LKM + RKM + BKM for all 16 wheels): callgrind instruction count
on x86-64, and (when avr-g++ and libsimavr are present) CPU cycles on a simulated ATmega2560.

x86: builds the ``htetro_kinematics_eval`` target in the native build tree (``make native`` configures it)
and runs it under ``valgrind --tool=callgrind`` collecting only inside ``evaluate_once()``. This figure tracks
the cost of the core's code from commit to commit.

AVR: compiles the same program and the kinematics sources with avr-g++ -Os for the ATmega2560, runs it in
libsimavr, and reads the cycle count the program measured with Timer1 (it writes "cycles N" to GPIOR0).
That is the figure that matters against the 66 ms control period at 16 MHz.

Usage: python3 bench/kinematics_callgrind.py [--build-dir build/native] [--no-avr]
Prints one JSON object.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import ctypes.util
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = "htetro_kinematics_eval"
FUNCTION = "evaluate_once"
AVR_CLOCK_HZ = 16_000_000
CONTROL_PERIOD_S = 0.066
AVR_SOURCES = ["bench/kinematics_eval.cpp", "firmware/core/kinematics.cpp", "firmware/core/collision.cpp"]
AVR_FLAGS = ["-std=gnu++14", "-mmcu=atmega2560", "-Os", "-fno-exceptions", "-fno-rtti", "-Ifirmware/core"]
GPIOR0_DATA_ADDRESS = 0x3E  # where the eval program writes its report
CPU_DONE, CPU_CRASHED = 6, 7  # simavr's cpu_Done and cpu_Crashed states


def build(build_dir: Path) -> Path:
    if not (build_dir / "CMakeCache.txt").is_file():
        sys.exit(f"{build_dir} is not a configured build tree: run `make native` first")
    subprocess.run(
        ["cmake", "--build", str(build_dir), "--target", TARGET, "-j2"], check=True, stdout=subprocess.DEVNULL
    )
    exe = build_dir / TARGET
    if not exe.is_file():
        sys.exit(f"{exe} was not built")
    return exe


def count_instructions(exe: Path) -> tuple[int, str]:
    if shutil.which("valgrind") is None:
        sys.exit("valgrind is not installed (apt-get install valgrind)")
    with tempfile.TemporaryDirectory() as tmp:
        out_file = Path(tmp) / "callgrind.out"
        run = subprocess.run(
            [
                "valgrind",
                "--tool=callgrind",
                f"--toggle-collect={FUNCTION}",
                f"--callgrind-out-file={out_file}",
                str(exe),
            ],
            check=True,
            capture_output=True,
            text=True,
        )
        text = out_file.read_text()
    match = re.search(r"^(?:summary|totals):\s+(\d+)", text, re.MULTILINE)
    if match is None:
        sys.exit("no instruction total in the callgrind output")
    return int(match.group(1)), run.stdout.strip()


def build_type(build_dir: Path) -> str:
    cache = (build_dir / "CMakeCache.txt").read_text()
    match = re.search(r"^CMAKE_BUILD_TYPE:\w+=(.*)$", cache, re.MULTILINE)
    return match.group(1) if match else ""


def avr_cycles() -> int | None:
    """Cycles of evaluate_once() on the simulated Mega, or None when the AVR tools are missing."""
    simavr_name = ctypes.util.find_library("simavr")
    if shutil.which("avr-g++") is None or simavr_name is None:
        return None
    with tempfile.TemporaryDirectory() as tmp:
        elf = Path(tmp) / "kinematics_eval.elf"
        subprocess.run(["avr-g++", *AVR_FLAGS, *AVR_SOURCES, "-o", str(elf), "-lm"], cwd=ROOT, check=True)
        report = _run_simavr(ctypes.CDLL(simavr_name), elf)
    match = re.fullmatch(r"cycles (\d+)\n", report)
    if match is None:
        sys.exit(f"unexpected report from the AVR run: {report!r}")
    return int(match.group(1))


@contextlib.contextmanager
def _quiet_stdout() -> Iterator[None]:
    sys.stdout.flush()
    saved = os.dup(1)
    try:
        with open(os.devnull, "w") as devnull:
            os.dup2(devnull.fileno(), 1)
            yield
    finally:
        libc = ctypes.CDLL(None)
        libc.fflush(None)  # C stdio buffers go to /dev/null too
        os.dup2(saved, 1)
        os.close(saved)


def _run_simavr(lib: ctypes.CDLL, elf: Path) -> str:
    vp = ctypes.c_void_p
    on_write = ctypes.CFUNCTYPE(None, vp, ctypes.c_uint16, ctypes.c_uint8, vp)
    lib.avr_make_mcu_by_name.restype = vp
    lib.avr_make_mcu_by_name.argtypes = [ctypes.c_char_p]
    lib.avr_init.argtypes = [vp]
    lib.elf_read_firmware.argtypes = [ctypes.c_char_p, vp]
    lib.avr_load_firmware.argtypes = [vp, vp]
    lib.avr_run.argtypes = [vp]
    lib.avr_register_io_write.argtypes = [vp, ctypes.c_uint16, on_write, vp]
    firmware = ctypes.create_string_buffer(1 << 20)  # elf_firmware_t, generously sized (it is opaque here)
    with _quiet_stdout():  # libsimavr prints "Loaded ..." on stdout, which must stay pure JSON
        status = lib.elf_read_firmware(str(elf).encode(), firmware)
    if status != 0:
        sys.exit(f"libsimavr could not read {elf}")
    avr = lib.avr_make_mcu_by_name(b"atmega2560")
    lib.avr_init(avr)
    lib.avr_load_firmware(avr, firmware)
    report = bytearray()
    callback = on_write(lambda _avr, _addr, value, _param: report.append(value))
    lib.avr_register_io_write(avr, GPIOR0_DATA_ADDRESS, callback, None)
    for _ in range(50_000_000):
        state = lib.avr_run(avr)
        if state in (CPU_DONE, CPU_CRASHED):
            break
    if state != CPU_DONE:
        sys.exit(f"the AVR run did not end cleanly (state {state})")
    return report.decode("ascii", errors="replace")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build-dir", type=Path, default=ROOT / "build" / "native")
    parser.add_argument("--no-avr", action="store_true", help="skip the simulated ATmega2560 run")
    args = parser.parse_args()
    exe = build(args.build_dir)
    instructions, wheels = count_instructions(exe)
    if instructions <= 0:
        sys.exit("callgrind counted nothing: was evaluate_once() inlined away?")
    result = {
        "benchmark": "kinematics_full_evaluation",
        "what": "locomotion_twists + reconfiguration_twists + add_twists + all_wheel_speeds (16 wheels)",
        "shape_deg": [35, 20, 90],
        "instructions": instructions,
        "tool": "valgrind --tool=callgrind --toggle-collect=" + FUNCTION,
        "build_type": build_type(args.build_dir),
        "wheel_rad_s": [float(x) for x in wheels.split()],
    }
    cycles = None if args.no_avr else avr_cycles()
    if cycles is not None:
        result["avr_cycles"] = cycles
        result["avr_time_ms_at_16MHz"] = round(1e3 * cycles / AVR_CLOCK_HZ, 3)
        result["avr_share_of_66ms_period"] = round(cycles / (AVR_CLOCK_HZ * CONTROL_PERIOD_S), 4)
        result["avr_build"] = "avr-g++ " + " ".join(AVR_FLAGS) + " (simulated in libsimavr)"
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
