#!/usr/bin/env bash
# Installs the Debian packages vmatch needs at run time, only those that are missing.
# EGL + Mesa (llvmpipe) render headless without a GPU; extra packages may be named as arguments.
set -euo pipefail
pkgs=(libegl1 libgl1-mesa-dri libegl-mesa0 "$@")
missing=()
for p in "${pkgs[@]}"; do
  # "install ok installed" only: a removed package leaves "deinstall ok config-files" behind.
  [ "$(dpkg-query -W -f='${Status}' "$p" 2>/dev/null)" = "install ok installed" ] || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  echo "installing system packages: ${missing[*]}" >&2
  SUDO=""; [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}"
fi
