# PlatformIO extra script: the compiler flags of firmware/build_flags.json, the file CMake reads too,
# so the two builds cannot drift apart. Run twice:
#   - as a pre: script of platformio.ini, on the project's environment. env:mega: the AVR flags on
#     every file (the Arduino framework's too), the core's warnings-as-errors on the project's own
#     sources only (the framework does not build with them); its board must have the file's MCU and
#     clock; the flash total PlatformIO reports against is the one `make size` checks
#     (tools/size_report.py; the RAM total is firmware/arduino/sram.ini's). env:native: the C++
#     standard.
#   - as the extraScript of firmware/core/library.json, on env:native's core library: the core's flags
#     for that library only (-fno-exceptions would empty doctest's REQUIRE in the tests).
import json
import os
import sys

Import("env")  # type: ignore[name-defined]  # noqa: F821  (SCons)

_project = env.subst("$PROJECT_DIR")  # noqa: F821
with open(os.path.join(_project, "firmware", "build_flags.json"), encoding="utf-8") as _file:
    flags = json.load(_file)

try:
    Import("pio_lib_builder")  # type: ignore[name-defined]  # noqa: F821  (only in a library's script)
    in_library = True
except Exception:  # SCons' UserError: the project's own environment
    in_library = False


def _stop(message):
    sys.stderr.write(f"tools/pio_flags.py: {message}\n")
    env.Exit(1)  # noqa: F821


if in_library:
    env.Append(CCFLAGS=flags["core"]["cxx"])  # noqa: F821
elif "BOARD" in env:  # noqa: F821  (env:mega; env:native has no board)
    avr = flags["avr"]
    board = env.BoardConfig()  # noqa: F821
    for key in ("mcu", "f_cpu"):
        theirs = board.get(f"build.{key}")
        if theirs != avr[key]:
            _stop(f"the board's {key} is {theirs}, firmware/build_flags.json says {avr[key]}")
    env.Append(  # noqa: F821
        BUILD_FLAGS=[f"-std=gnu++{flags['cxx_standard']}", *avr["common"], *avr["link"],
                     *(f"-D{name}" for name in avr["core_defines"])],
        CXXFLAGS=avr["cxx"],
        SRC_BUILD_FLAGS=flags["core"]["cxx"],
    )
    # The flash total `make size` checks (the RAM total is the SRAM plan's, set in platformio.ini).
    sys.path.insert(0, os.path.join(_project, "tools"))
    import size_report

    board.update("upload.maximum_size", size_report.FLASH_LIMIT_BYTES)
else:
    env.Append(BUILD_FLAGS=[f"-std=c++{flags['cxx_standard']}"])  # noqa: F821
