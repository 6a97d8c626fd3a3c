#!/usr/bin/env python3
"""Instruction count of one full kinematic evaluation (LKM + RKM + BKM for all 16 wheels), by callgrind.

Builds the ``htetro_kinematics_eval`` target in the native build tree (``make native`` configures it), runs
it under ``valgrind --tool=callgrind`` collecting only inside ``evaluate_once()``, and prints JSON.

Usage: python3 bench/kinematics_callgrind.py [--build-dir build/native]
The figure is for the x86-64 build (Release flags of the native tree); it tracks the cost of the core's
code from commit to commit, it is not an AVR cycle count.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = "htetro_kinematics_eval"
FUNCTION = "evaluate_once"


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


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--build-dir", type=Path, default=ROOT / "build" / "native")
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
    print(json.dumps(result, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
