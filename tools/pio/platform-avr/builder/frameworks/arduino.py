# The Arduino AVR core as PlatformIO's "arduino" framework: the core's sources as one static
# library (the linker takes only what the program references), the board's variant headers.
import os

from SCons.Script import DefaultEnvironment  # pylint: disable=import-error

env = DefaultEnvironment()
board = env.BoardConfig()
framework_dir = env.PioPlatform().get_package_dir("framework-arduino-avr")
assert framework_dir and os.path.isdir(framework_dir), "framework-arduino-avr is not installed"
core_dir = os.path.join(framework_dir, "cores", board.get("build.core"))
variant_dir = os.path.join(framework_dir, "variants", board.get("build.variant"))

env.Append(
    CPPDEFINES=[("ARDUINO", 10807), "ARDUINO_ARCH_AVR"],
    CPPPATH=[core_dir, variant_dir],
)
env.Prepend(LIBS=[env.BuildLibrary(os.path.join("$BUILD_DIR", "FrameworkArduino"), core_dir)])
