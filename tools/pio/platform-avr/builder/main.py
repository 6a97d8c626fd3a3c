# Build script of the offline AVR platform: the same targets and variables as PlatformIO's
# atmelavr platform (buildprog, size, checkprogsize, upload) for the one board htetro uses.
# The toolchain and avrdude come from the platform packages the project's extra config names.
import os
import sys
from time import sleep

from SCons.Script import ARGUMENTS, AlwaysBuild, Builder, Default, DefaultEnvironment  # pylint: disable=import-error

env = DefaultEnvironment()
board = env.BoardConfig()
platform = env.PioPlatform()
avrdude_dir = platform.get_package_dir("tool-avrdude") or ""

env.Replace(
    AR="avr-gcc-ar", AS="avr-as", CC="avr-gcc", CXX="avr-g++", GDB="avr-gdb",
    OBJCOPY="avr-objcopy", RANLIB="avr-gcc-ranlib", SIZETOOL="avr-size",
    ARFLAGS=["rc"],
    SIZEPROGREGEXP=r"^(?:\.text|\.data|\.bootloader)\s+(\d+).*",
    SIZEDATAREGEXP=r"^(?:\.data|\.bss|\.noinit)\s+(\d+).*",
    SIZEEEPROMREGEXP=r"^(?:\.eeprom)\s+(\d+).*",
    SIZECHECKCMD="$SIZETOOL -A -d $SOURCES",
    SIZEPRINTCMD="$SIZETOOL -A -d $SOURCES",
    UPLOADER="avrdude",
    UPLOADERFLAGS=["-p", "$BOARD_MCU", "-C", os.path.join(avrdude_dir, "avrdude.conf"),
                   "-c", "$UPLOAD_PROTOCOL", "-b", "$UPLOAD_SPEED", "-D"],
    UPLOADCMD="$UPLOADER $UPLOADERFLAGS -U flash:w:$SOURCES:i",
    PROGSUFFIX=".elf",
)
if int(ARGUMENTS.get("PIOVERBOSE", 0)):
    env.Prepend(UPLOADERFLAGS=["-v"])
if env.get("PROGNAME", "program") == "program":
    env.Replace(PROGNAME="firmware")

# What every translation unit gets from the board (the framework script adds its own).
mcu = board.get("build.mcu")
env.Append(
    ASFLAGS=["-x", "assembler-with-cpp", f"-mmcu={mcu}"],
    CCFLAGS=["-Os", "-Wall", "-ffunction-sections", "-fdata-sections", f"-mmcu={mcu}"],
    CFLAGS=["-std=gnu11"],
    CXXFLAGS=["-fno-exceptions", "-fno-threadsafe-statics", "-std=gnu++11"],
    CPPDEFINES=[("F_CPU", "$BOARD_F_CPU")],
    LINKFLAGS=["-Os", f"-mmcu={mcu}", "-Wl,--gc-sections"],
    BUILDERS=dict(
        ElfToHex=Builder(
            action=env.VerboseAction("$OBJCOPY -O ihex -R .eeprom $SOURCES $TARGET", "Building $TARGET"),
            suffix=".hex"),
    ),
)

target_elf = env.BuildProgram()
target_hex = env.ElfToHex(os.path.join("$BUILD_DIR", "${PROGNAME}"), target_elf)
AlwaysBuild(env.Alias("nobuild", target_hex))
target_buildprog = env.Alias("buildprog", target_hex, target_hex)
target_size = env.Alias("size", target_elf, env.VerboseAction("$SIZEPRINTCMD", "Calculating size $SOURCE"))
AlwaysBuild(target_size)


def before_upload(target, source, env):  # pylint: disable=unused-argument
    """As atmelavr does: find the port, then pulse DTR/RTS unless the board says not to."""
    env.AutodetectUploadPort()
    env.Append(UPLOADERFLAGS=["-P", '"$UPLOAD_PORT"'])
    if not board.get("upload.disable_flushing", False):
        env.FlushSerialBuffer("$UPLOAD_PORT")
        sleep(0.1)
    sys.stdout.flush()


upload_actions = [env.VerboseAction(before_upload, "Looking for upload port..."),
                  env.VerboseAction("$UPLOADCMD", "Uploading $SOURCE")]
env.AddPlatformTarget("upload", target_hex, upload_actions, "Upload")

Default([target_buildprog, target_size])
