#!/usr/bin/env bash
# Installs the board firmware's toolchain and the hardware-in-the-loop emulator from apt
# (Debian / Ubuntu): gcc-avr avr-libc simavr libsimavr-dev libsimavrparts1, where it may:
# as root with apt-get. Never fails: without root, apt or network it says so, and the
# firmware and HIL tests skip with the reason. Called once by `make setup` (stamp in .venv).
set -u
pkgs=("$@")
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi
if [ "$(id -u)" -ne 0 ] || ! command -v apt-get >/dev/null 2>&1; then
  echo "setup: firmware toolchain not installed (${missing[*]}): needs root and apt-get;" \
       "the firmware and hardware-in-the-loop tests will skip"
  exit 0
fi
echo "setup: apt-get install ${missing[*]}"
export DEBIAN_FRONTEND=noninteractive
if ! timeout 600 apt-get install -y -qq "${missing[@]}" >/dev/null 2>&1; then
  timeout 300 apt-get update -qq >/dev/null 2>&1 || true
  if ! timeout 600 apt-get install -y -qq "${missing[@]}" >/dev/null 2>&1; then
    echo "setup: could not install ${missing[*]} (no network?);" \
         "the firmware and hardware-in-the-loop tests will skip"
  fi
fi
exit 0
