#!/usr/bin/env bash
# One-time set-up on Debian/Ubuntu: system packages (apt) and the Python venv (.venv).
# Idempotent: installs only what is missing. Used by `make setup` (and so by every
# other make target that needs it).
set -euo pipefail
cd "$(dirname "$0")/.."

APT_PKGS=(build-essential cmake python3 python3-venv python3-pip gcc-arm-none-eabi
          libnewlib-arm-none-eabi cppcheck clang-format valgrind binutils qemu-system-arm iproute2 kmod
          can-utils qemu-system-x86 linux-image-amd64 busybox-static  # can-utils: the port check floods with cangen; these three: a vcan VM (tools/hil.sh)
          clang llvm  # libFuzzer (make fuzz), llvm-symbolizer for its reports
          frama-c-base why3 z3)  # make prove (EVA; WP proves with z3 through why3)
missing=()
for p in "${APT_PKGS[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  if ! command -v apt-get >/dev/null; then
    echo "setup: missing system packages: ${missing[*]}; install them with your package manager" >&2
    exit 1
  fi
  SUDO=""
  if [ "$(id -u)" -ne 0 ]; then
    if command -v sudo >/dev/null; then SUDO="sudo"; else
      echo "setup: need root (or sudo) to install: ${missing[*]}" >&2; exit 1; fi
  fi
  echo "setup: installing ${missing[*]}"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${missing[@]}" >/dev/null
fi

PY=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
  echo "setup: creating .venv"
  "$PY" -m venv .venv
fi
stamp=.venv/.pyhil-installed
if [ ! -f "$stamp" ] || [ pyproject.toml -nt "$stamp" ]; then
  echo "setup: installing the pyhil package and its dependencies into .venv"
  { .venv/bin/python -m pip install -q --upgrade pip &&
    .venv/bin/python -m pip install -q -e '.[dev,hil,mdf]'; } >.venv/pip.log 2>&1 ||
    { cat .venv/pip.log >&2; echo "setup: pip install failed (log above)" >&2; exit 1; }
  touch "$stamp"
fi
