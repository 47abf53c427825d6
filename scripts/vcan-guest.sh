#!/usr/bin/env bash
# Runs inside scripts/test-vcan's VM, as root, with the host's file system read-only except
# OUT. Brings up vcan0 and vcan1 and runs the socketcan tier; everything it leaves is in OUT.
# Usage (by scripts/test-vcan only): vcan-guest.sh ROOT OUT
set -uo pipefail
ROOT="$1" OUT="$2"
exec >"$OUT/guest.log" 2>&1
echo "guest: kernel $(uname -r), up $(cut -d' ' -f1 /proc/uptime) s at start"
fail() { echo "guest: $*"; echo 1 >"$OUT/guest.rc"; exit 1; }

modprobe vcan || fail "modprobe vcan failed"
for dev in vcan0 vcan1 vcan2; do
  ip link add dev "$dev" type vcan && ip link set up "$dev" || fail "cannot bring up $dev"
done
ip -details link show vcan0
tc qdisc show dev vcan0

export HOME=/tmp/home MPLCONFIGDIR="$OUT/mpl" PYTHONDONTWRITEBYTECODE=1
export CANARM_VCAN=vcan0 CANARM_VCAN_RT=vcan1 CANARM_VCAN_OUT="$OUT/results"
export CANARM_VCAN_REFERENCE="$OUT/udp-reference"
mkdir -p "$HOME" "$CANARM_VCAN_OUT"
cd "$ROOT" || fail "no $ROOT"
started=$(cut -d' ' -f1 /proc/uptime)
# Two pytest processes, one per file, to use both CPUs (Python is single-threaded and the VM
# is slow): the cross-process bench on vcan0/vcan1, and the in-process socketcan tests on
# vcan2 (a bus each: two benches on one bus hear each other's simulation frames).
pytest=("$ROOT/.venv/bin/python" -m pytest -m socketcan -p no:cacheprovider -rA -v)
"${pytest[@]}" --junitxml="$OUT/junit-bench.xml" tests/test_vcan_bench.py >"$OUT/pytest-bench.log" 2>&1 &
bench=$!
CANARM_VCAN=vcan2 "${pytest[@]}" --junitxml="$OUT/junit-socketcan.xml" tests/test_socketcan.py \
  >"$OUT/pytest-socketcan.log" 2>&1
rc=$?
wait "$bench" || rc=1
echo "guest: pytest exit $rc after $(awk -v s="$started" '{printf "%.0f", $1 - s}' /proc/uptime) s"
echo "$rc" >"$OUT/guest.rc"
