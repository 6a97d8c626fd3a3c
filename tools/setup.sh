#!/usr/bin/env bash
# Installs everything htetro needs on a Debian/Ubuntu machine and builds it.
# Safe to run again: apt and pip skip what is already there.
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PACKAGES=(
  build-essential cmake python3-venv python3-dev
  gcc-avr avr-libc binutils-avr arduino-core-avr avrdude
  simavr libsimavr-dev libelf-dev pkg-config
  doctest-dev clang valgrind nlohmann-json3-dev
)
sudo_if_needed() { if [ "$(id -u)" -eq 0 ]; then "$@"; else sudo "$@"; fi; }

missing=()
for pkg in "${APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || missing+=("$pkg")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "setup: installing ${missing[*]}"
  sudo_if_needed apt-get update -qq
  sudo_if_needed env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"
fi

# ---- live views (htetro dash): Debian's chromium, driven by playwright in the dashboard's browser
# test. Playwright's own browser download is not used (the test launches /usr/bin/chromium).
VIZ_APT_PACKAGES=(chromium fonts-dejavu-core)
viz_missing=()
for pkg in "${VIZ_APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || viz_missing+=("$pkg")
done
if [ ${#viz_missing[@]} -gt 0 ]; then
  echo "setup: installing ${viz_missing[*]} (dashboard browser test)"
  [ ${#missing[@]} -gt 0 ] || sudo_if_needed apt-get update -qq
  sudo_if_needed env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${viz_missing[@]}"
fi
# ---- end of live views

# ---- MQTT (htetro mqtt, the Home Assistant link): Debian's mosquitto broker, which the MQTT tests
# start on a free loopback port of their own (the system service, if any, is not used).
MQTT_APT_PACKAGES=(mosquitto)
mqtt_missing=()
for pkg in "${MQTT_APT_PACKAGES[@]}"; do
  dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || mqtt_missing+=("$pkg")
done
if [ ${#mqtt_missing[@]} -gt 0 ]; then
  echo "setup: installing ${mqtt_missing[*]} (MQTT tests)"
  sudo_if_needed apt-get update -qq
  sudo_if_needed env DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends "${mqtt_missing[@]}"
fi
# ---- end of MQTT

PYTHON=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e ".[dev]"

# Commit subjects of at most 72 characters (tools/commit-msg), checked as you commit.
./tools/install_hooks.sh

# ---- PlatformIO without its registry (tools/pio_local.sh): local platforms and packages -----
# from the Debian packages above, in .pio-local/ (platformio.ini reads its config when present).
# Set HTETRO_PIO_REGISTRY=1 to skip this and let PlatformIO fetch its stock packages.
if [ "${HTETRO_PIO_REGISTRY:-0}" != 1 ]; then
  ./tools/pio_local.sh
fi

make -s build
echo "setup: done"
