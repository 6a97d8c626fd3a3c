"""A platform wheel that works alone: `pip wheel .` builds the native library (CMake, as `make native`)
and the AVR firmware (`make avr`) and puts them in the package:

    htetro/_native/libhtetro_native.so       the firmware's core for htetro.native and the twin
    htetro/_native/libhtetro_simavr.so       the simavr harness (--avr), when libsimavr is installed
    htetro/firmware/firmware.hex, .elf       what `htetro flash` uploads without a source tree

The CMake build folders are build/wheel-native and build/wheel-avr (kept, so a second wheel build is
incremental). An editable install (tools/setup.sh: pip install -e .) builds nothing here: `make build`
puts the library into host/htetro/_native itself. Everything else is in pyproject.toml.
"""

from __future__ import annotations

import shutil
import subprocess
import sysconfig
from pathlib import Path

from setuptools import Distribution, setup
from setuptools.command.build_py import build_py

try:
    from setuptools.command.bdist_wheel import bdist_wheel
except ImportError:  # setuptools < 70.1
    from wheel.bdist_wheel import bdist_wheel

ROOT = Path(__file__).resolve().parent


def _cmake(build: Path, configure: list[str], targets: list[str], optional: tuple[str, ...] = ()) -> None:
    subprocess.run(["cmake", "-S", str(ROOT), "-B", str(build), *configure], check=True)
    subprocess.run(["cmake", "--build", str(build), "-j2", "--target", *targets], check=True)
    for target in optional:  # built only where its prerequisites are (libsimavr)
        subprocess.run(["cmake", "--build", str(build), "-j2", "--target", target], check=False)


class BuildWithFirmware(build_py):
    """build_py, then the native library and the firmware into the package being built."""

    def run(self) -> None:
        super().run()
        if getattr(self, "editable_mode", False):
            return
        package = Path(self.build_lib) / "htetro"
        native = ROOT / "build" / "wheel-native"
        _cmake(native, ["-DCMAKE_BUILD_TYPE=Release", "-DHTETRO_COPY_INTO_PACKAGE=OFF"], ["htetro_native"],
               optional=("htetro_simavr",))
        (package / "_native").mkdir(parents=True, exist_ok=True)
        for lib in ("libhtetro_native.so", "libhtetro_simavr.so"):
            if (native / lib).is_file():
                shutil.copy2(native / lib, package / "_native" / lib)
        if not (package / "_native" / "libhtetro_native.so").is_file():
            raise RuntimeError("the native build made no libhtetro_native.so")
        avr = ROOT / "build" / "wheel-avr"
        _cmake(avr, [f"-DCMAKE_TOOLCHAIN_FILE={ROOT / 'firmware/cmake/avr-gcc.cmake'}",
                     "-DCMAKE_BUILD_TYPE=MinSizeRel"], ["firmware"])
        (package / "firmware").mkdir(exist_ok=True)
        for image in ("firmware.hex", "firmware.elf"):
            shutil.copy2(avr / image, package / "firmware" / image)


class BinaryDistribution(Distribution):
    """A distribution with a shared library in it: its files go to the platform's site-packages."""

    def has_ext_modules(self) -> bool:
        return True


class PlatformWheel(bdist_wheel):
    """Tagged for this platform (the package carries a shared library), for any Python 3."""

    def finalize_options(self) -> None:
        super().finalize_options()
        self.root_is_pure = False

    def get_tag(self) -> tuple[str, str, str]:
        return "py3", "none", sysconfig.get_platform().replace("-", "_").replace(".", "_")


setup(distclass=BinaryDistribution, cmdclass={"build_py": BuildWithFirmware, "bdist_wheel": PlatformWheel})
