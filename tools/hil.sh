#!/usr/bin/env bash
# `make hil`: the HIL regression on a real SocketCAN vcan: the checks of `pyhil hil` and
# the vcan suite scenarios/hil (pyhil regress, JUnit in results/hil/regress).
#   1. vcan0 exists: run on it.
#   2. else, as root with the vcan module: create vcan0 and run.
#   3. else (a kernel without CAN, like our CI's): boot the Debian kernel under QEMU
#      with virtme-ng, create vcan0 inside, run there (the host's files are visible;
#      results/ is mounted writable).
#   4. else: say how to get a vcan.
# Exit status: that of the regression (0: no check failed; a check on the wall clock the
# machine did not keep time for is INCONCLUSIVE, a failure only with HIL_STRICT=1).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$(pwd)
OUT=${HIL_OUT:-results/hil}
# The VM's run is stopped only after this long (s): a loaded or slow machine makes the
# lockstep slower, never wrong, so the limit is only against a hang (CI stops at 90 min).
HIL_VM_TIMEOUT=${HIL_VM_TIMEOUT:-4800}
IFACE=${HIL_IFACE:-vcan0}
# The vcan suite: a folder of scenarios with [expect] tables, or one scenario file
# (make hil HIL_SUITE=my/scenarios runs the user's own, in the VM too).
SUITE=${HIL_SUITE:-scenarios/hil}
PY=.venv/bin/python
export MPLCONFIGDIR=${MPLCONFIGDIR:-/tmp/mpl-hil}
mkdir -p "$OUT"

# The checks of `pyhil hil` (lockstep against sim, controller death, its own clock, the
# port under a flood), then the vcan suite scenarios/hil through `pyhil regress` on the
# controller program (JUnit and HTML in $OUT/regress). Both run; the status is 0 only if
# both pass.
run_here() {
  local rc=0
  local strict=()
  [ "${HIL_STRICT:-0}" = 1 ] && strict=(--strict)
  "$PY" -m pyhil hil --iface "$IFACE" --out "$OUT" "${strict[@]}" || rc=$?
  "$PY" -m pyhil regress "$SUITE" --bus "socketcan:$IFACE" --workers 1 --out "$OUT/regress" || { r=$?; [ "$rc" -ne 0 ] || rc=$r; }
  return "$rc"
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
cd "$ROOT" && HIL_IN_GUEST=1 HIL_OUT="$OUT" HIL_IFACE="$IFACE" HIL_SUITE="$SUITE" HIL_STRICT="${HIL_STRICT:-0}" bash tools/hil.sh
echo "hil-guest-exit=\$?"
GUEST
  chmod +x "$guest"
  log=$(mktemp /tmp/hil-vm.XXXXXX.log)
  # A stale report must not pass for this run's: the old one goes before the VM starts.
  rm -rf "$ROOT/$OUT/hil_report.md" "$ROOT/$OUT/hil_checks.json" "$ROOT/$OUT/regress"
  set +e
  # One vCPU: under TCG the rig and the controller wake each other every step, and
  # a wake-up across emulated CPUs costs more than sharing one (0.93x against 0.76x
  # real time, measured on the same loaded machine).
  PATH="$ROOT/.venv/bin:$PATH" timeout "$HIL_VM_TIMEOUT" vng --disable-kvm --force-9p --memory 2G --cpus 1 \
    --run "$kernel" --user root --rwdir "$ROOT/$OUT" --rwdir /tmp --exec "$guest" 2>&1 | tee "$log"
  vm=${PIPESTATUS[0]}
  set -e
  code=$(sed -n 's/.*hil-guest-exit=\([0-9]*\).*/\1/p' "$log" | tail -n 1)
  rm -f "$guest"
  [ -z "$code" ] || rm -f "$log"  # the run finished: its output is above; keep the log only for a VM that did not
  if [ -z "$code" ]; then
    if [ "$vm" -eq 124 ]; then
      echo "hil: the VM run was stopped after HIL_VM_TIMEOUT=$HIL_VM_TIMEOUT s (a loaded machine? raise it: make hil HIL_VM_TIMEOUT=9000; log: $log)" >&2
    else
      echo "hil: the VM did not finish the run (exit $vm; log: $log)" >&2
    fi
    exit 1
  fi
  exit "$code"
fi
cat >&2 <<MSG
hil: no SocketCAN vcan here and no way to make one.
  - on a kernel with CAN: sudo modprobe vcan && sudo ip link add vcan0 type vcan && sudo ip link set up vcan0
  - on a kernel without CAN: make setup (apt: qemu-system-x86 linux-image-amd64 busybox-static;
    pip: virtme-ng), then make hil boots a Debian kernel under QEMU and runs there
  - with a USB CAN adapter: .venv/bin/python -m pyhil run SCENARIO --bus socketcan:can0 --out DIR
MSG
exit 1
