#!/usr/bin/env bash
# PlatformIO without its registry: builds .pio-local/ from the distribution's packages and writes
# .pio-local/platformio.ini, which platformio.ini reads (extra_configs) only when it exists.
#
#   .pio-local/core/                 PlatformIO's core_dir (its tool-scons lives here)
#   .pio-local/packages/<name>/      toolchain-atmelavr, framework-arduino-avr, tool-avrdude,
#                                    tool-scons (SCons from PyPI) and doctest, as symlinks into
#                                    the Debian packages
#   tools/pio/platform-{avr,native}  the two small platforms (in the repository)
#
# With PlatformIO's registry reachable none of this is needed: delete .pio-local/ (or never run
# this) and `pio run` fetches the stock atmelavr and native platforms. Called by tools/setup.sh;
# safe to run again. Needs: gcc-avr avr-libc binutils-avr arduino-core-avr avrdude doctest-dev.
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
LOCAL=$ROOT/.pio-local
PY=${PY:-$ROOT/.venv/bin/python}
ARDUINO_AVR=${ARDUINO_AVR:-/usr/share/arduino/hardware/arduino/avr}
AVRDUDE_CONF=${AVRDUDE_CONF:-/etc/avrdude.conf}
DOCTEST_INCLUDE=${DOCTEST_INCLUDE:-/usr/include/doctest}

fail() { echo "pio_local: $*" >&2; exit 1; }
[ -x "$PY" ] || fail "no Python at $PY (run tools/setup.sh)"
"$PY" -c "import platformio" 2>/dev/null || fail "PlatformIO is not installed in $PY (pip install -e .[dev])"
command -v avr-gcc >/dev/null || fail "avr-gcc not found (apt install gcc-avr avr-libc binutils-avr)"
command -v avrdude >/dev/null || fail "avrdude not found (apt install avrdude)"
[ -f "$ARDUINO_AVR/cores/arduino/Arduino.h" ] || fail "no Arduino AVR core at $ARDUINO_AVR (apt install arduino-core-avr)"
[ -f "$DOCTEST_INCLUDE/doctest.h" ] || fail "no doctest at $DOCTEST_INCLUDE (apt install doctest-dev)"
[ -f "$AVRDUDE_CONF" ] || fail "no $AVRDUDE_CONF"

PKG=$LOCAL/packages
rm -rf "$PKG"
mkdir -p "$PKG" "$LOCAL/core"

# package.json of a PlatformIO package: name and a version (the Debian one, in PlatformIO's
# x.yyyzz.0 scheme where the registry's own packages use it).
manifest() { printf '{"name": "%s", "version": "%s", "description": "%s"}\n' "$2" "$3" "$4" >"$1/package.json"; }
pio_version() { # 5.4.0 -> 1.50400.0 (toolchain scheme)
  local IFS=.; set -- $1; printf '1.%d%02d%02d.0' "$1" "${2:-0}" "${3:-0}"
}

# toolchain-atmelavr: bin/ with every avr-* tool of the distribution.
TC=$PKG/toolchain-atmelavr
mkdir -p "$TC/bin"
for tool in /usr/bin/avr-*; do ln -s "$tool" "$TC/bin/"; done
manifest "$TC" toolchain-atmelavr "$(pio_version "$(avr-gcc -dumpversion)")" "Debian's avr-gcc, binutils-avr and avr-libc"

# framework-arduino-avr: the core without WString.cpp (it does not compile with avr-gcc 5.4 and
# htetro uses no String), the variants and the bootloaders.
FW=$PKG/framework-arduino-avr
mkdir -p "$FW/cores/arduino"
for f in "$ARDUINO_AVR"/cores/arduino/*; do
  [ "$(basename "$f")" = WString.cpp ] || ln -s "$f" "$FW/cores/arduino/"
done
ln -s "$ARDUINO_AVR/variants" "$FW/variants"
ln -s "$ARDUINO_AVR/bootloaders" "$FW/bootloaders"
ARDUINO_VERSION=$(dpkg-query -W -f='${Version}' arduino-core-avr 2>/dev/null | sed 's/[^0-9.].*//' || true)
manifest "$FW" framework-arduino-avr "${ARDUINO_VERSION:-1.8.6}" "Debian's arduino-core-avr without WString.cpp"

# tool-avrdude
AD=$PKG/tool-avrdude
mkdir -p "$AD/bin"
ln -s "$(command -v avrdude)" "$AD/bin/avrdude"
ln -s "$AVRDUDE_CONF" "$AD/avrdude.conf"
manifest "$AD" tool-avrdude "$(avrdude -? 2>&1 | sed -n 's/.*[Vv]ersion \([0-9.]*\).*/\1/p' | head -1)" "Debian's avrdude"

# doctest as a PlatformIO library (header only).
DT=$PKG/doctest
mkdir -p "$DT/src"
ln -s "$DOCTEST_INCLUDE" "$DT/src/doctest"
DOCTEST_VERSION=$(sed -n 's/^#define DOCTEST_VERSION_STR "\([0-9.]*\)".*/\1/p' "$DOCTEST_INCLUDE/doctest.h")
printf '{"name": "doctest", "version": "%s", "description": "Debian doctest-dev", "build": {"includeDir": "src"}}\n' \
  "$DOCTEST_VERSION" >"$DT/library.json"

# tool-scons: the SCons release PlatformIO asks for (~4.41101.0 = SCons 4.11.1), from PyPI, laid
# out as PlatformIO's package (scons.py next to the SCons package) and registered in core_dir.
SCONS_REQ=$("$PY" -c 'from platformio.dependencies import get_core_dependencies as d; print(d()["tool-scons"])')
SCONS_PIO=${SCONS_REQ#\~}
SCONS_VERSION=$("$PY" -c 'import sys; a, b, _ = sys.argv[1].split("."); print(f"{a}.{int(b[1:3])}.{int(b[3:5])}")' "$SCONS_PIO")  # 4.41101.0 -> 4.11.1
SC=$PKG/tool-scons
"$PY" -m pip install -q --no-deps --target "$SC/scons-local" "scons==$SCONS_VERSION"
cat >"$SC/scons.py" <<'PYEOF'
import os
import sys
sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "scons-local"))
import SCons.Script  # noqa: E402
SCons.Script.main()
PYEOF
manifest "$SC" tool-scons "$SCONS_PIO" "SCons $SCONS_VERSION from PyPI"
# PlatformIO looks its core packages up by owner/name/version in core_dir/packages.
rm -rf "$LOCAL/core/packages/tool-scons"
mkdir -p "$LOCAL/core/packages"
ln -s "$SC" "$LOCAL/core/packages/tool-scons"
printf '{"type": "tool", "name": "tool-scons", "version": "%s", "spec": {"owner": "platformio", "id": null, "name": "tool-scons", "requirements": null, "uri": null}}\n' \
  "$SCONS_PIO" >"$SC/.piopm"

cat >"$LOCAL/platformio.ini" <<EOF
; Written by tools/pio_local.sh: PlatformIO's packages from this machine's Debian packages.
; platformio.ini includes this file only when it exists; delete .pio-local/ to use the registry.
[platformio]
core_dir = $LOCAL/core

[env:mega]
platform = symlink://$ROOT/tools/pio/platform-avr
platform_packages =
  toolchain-atmelavr @ symlink://$TC
  framework-arduino-avr @ symlink://$FW
  tool-avrdude @ symlink://$AD

[env:native]
platform = symlink://$ROOT/tools/pio/platform-native
; the doctest runner minus its registry download of doctest (tests/native/test_custom_runner.py)
test_framework = custom
lib_deps =
  \${common.native_lib_deps}
  doctest=symlink://$DT
EOF
echo "pio_local: PlatformIO packages in .pio-local (SCons $SCONS_VERSION, avr-gcc $(avr-gcc -dumpversion))"
