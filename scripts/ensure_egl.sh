#!/usr/bin/env bash
# Make sure the Mesa EGL libraries that headless MuJoCo rendering needs are present.
# Installs them with apt when they are missing and we are root; otherwise says what to install.
set -eu
# OSMesa (libosmesa6) is only a fallback and is not installed here.
pkgs="libegl1 libegl-mesa0 libgl1-mesa-dri libgles2"
missing=""
for p in $pkgs; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing="$missing $p"
  fi
done
if [ -z "$missing" ]; then
  exit 0
fi
if ! command -v apt-get >/dev/null 2>&1; then
  echo "ensure_egl: cannot check Debian packages here; headless rendering needs:$missing" >&2
  exit 0
fi
if [ "$(id -u)" = "0" ]; then
  echo "ensure_egl: installing$missing"
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq || true
  apt-get install -y -qq --no-install-recommends $missing
else
  echo "ensure_egl: missing$missing; install them (sudo apt-get install$missing) for headless rendering" >&2
fi
