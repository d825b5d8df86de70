#!/usr/bin/env bash
# `make hil`: the HIL regression on a real SocketCAN vcan.
#   1. vcan0 exists: run on it.
#   2. else, as root with the vcan module: create vcan0 and run.
#   3. else (a kernel without CAN, like our CI's): boot the Debian kernel under QEMU
#      with virtme-ng, create vcan0 inside, run there (the host's files are visible;
#      results/ is mounted writable).
#   4. else: say how to get a vcan.
# Exit status: that of the regression (0 all checks passed).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
OUT=${HIL_OUT:-results/hil}
IFACE=${HIL_IFACE:-vcan0}
PY=.venv/bin/python
export MPLCONFIGDIR=${MPLCONFIGDIR:-/tmp/mpl-hil}
mkdir -p "$OUT"

run_here() {
  "$PY" -m pyhil hil --iface "$IFACE" --out "$OUT"
}

if ip link show "$IFACE" >/dev/null 2>&1; then
  echo "hil: using the existing $IFACE"
  run_here; exit $?
fi
if [ "$(id -u)" -eq 0 ] && modprobe vcan 2>/dev/null; then
  ip link add "$IFACE" type vcan && ip link set up "$IFACE"
  echo "hil: created $IFACE"
  run_here; exit $?
fi
if [ "${HIL_IN_GUEST:-0}" = 1 ]; then
  echo "hil: no vcan inside the VM either: the guest kernel lacks the vcan module" >&2
  exit 1
fi
kernel=$(ls /boot/vmlinuz-* 2>/dev/null | sort -V | tail -n 1 || true)
if [ -x .venv/bin/vng ] && [ -n "$kernel" ] && command -v qemu-system-x86_64 >/dev/null; then
  echo "hil: this kernel has no vcan; booting $kernel under QEMU (virtme-ng, no KVM: about 20 s)"
  mkdir -p "$ROOT/$OUT"
  guest=$(mktemp /tmp/hil-guest.XXXXXX.sh)
  cat >"$guest" <<GUEST
#!/bin/bash
cd "$ROOT" && HIL_IN_GUEST=1 HIL_OUT="$OUT" HIL_IFACE="$IFACE" bash tools/hil.sh
echo "hil-guest-exit=\$?"
GUEST
  chmod +x "$guest"
  log=$(mktemp /tmp/hil-vm.XXXXXX.log)
  PATH="$ROOT/.venv/bin:$PATH" timeout 1500 vng --disable-kvm --force-9p --memory 2G \
    --run "$kernel" --user root --rwdir "$ROOT/$OUT" --rwdir /tmp --exec "$guest" 2>&1 | tee "$log"
  code=$(sed -n 's/.*hil-guest-exit=\([0-9]*\).*/\1/p' "$log" | tail -n 1)
  rm -f "$guest"
  if [ -z "$code" ]; then echo "hil: the VM did not finish the run (log: $log)" >&2; exit 1; fi
  exit "$code"
fi
cat >&2 <<MSG
hil: no SocketCAN vcan here and no way to make one.
  - on a kernel with CAN: sudo modprobe vcan && sudo ip link add vcan0 type vcan && sudo ip link set up vcan0
  - on a kernel without CAN: make setup-vm (apt: qemu-system-x86 linux-image-amd64 busybox-static;
    pip: virtme-ng), then make hil boots a Debian kernel under QEMU and runs there
  - with a USB CAN adapter: .venv/bin/python -m pyhil run SCENARIO --bus socketcan:can0 --out DIR
MSG
exit 1
