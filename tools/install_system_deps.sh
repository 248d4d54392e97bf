#!/usr/bin/env bash
# Installs the Debian packages the project needs, only those that are missing.
#   libegl1, libgl1-mesa-dri : headless VTK rendering through EGL + Mesa's swrast (RgbdSensor)
#   libusb-1.0-0             : needed by open3d's wheel at import time
#   chromium, chromium-driver: (with --test) headless check that the saved HTML replays load
set -euo pipefail
pkgs=(libegl1 libegl-mesa0 libgl1-mesa-dri libusb-1.0-0)
if [[ "${1:-}" == "--test" ]]; then pkgs+=(chromium chromium-driver); fi
missing=()
for p in "${pkgs[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [[ ${#missing[@]} -eq 0 ]]; then exit 0; fi
if ! command -v apt-get >/dev/null; then
  echo "install_system_deps: apt-get not found; please install: ${missing[*]}" >&2; exit 1
fi
SUDO=""; if [[ $(id -u) -ne 0 ]]; then SUDO="sudo"; fi
echo "install_system_deps: installing ${missing[*]}" >&2
$SUDO apt-get update -qq
DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq --no-install-recommends "${missing[@]}" >/dev/null
