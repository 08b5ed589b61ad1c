#!/usr/bin/env bash
# The project's one test command: the hardware-in-the-loop tests on a real
# SocketCAN vcan0 -- directly when this kernel has one, else inside a QEMU guest
# (tools/vcan_vm.py) -- run in the background while the unit tests run on the
# host (the guest needs one of the two cores, a unit run the other).
#   bash tools/test_all.sh [--unit-python PYTHON]...
# --unit-python: one more unit run with that interpreter, after the first (CI:
# the newest releases). The last unit run goes with WELDEMU_NO_C=1: every C
# extension off, the pure-Python install that users without a compiler get
# (canbus/c_extensions.py); without --unit-python that is a second run of the
# first interpreter. Two unit runs keep CI under 30 minutes on two cores.
# Test dependencies come from constraints/test.txt.
# Exits non-zero if anything fails. On CI (CI=true) HIL must run: no skip.
set -uo pipefail
cd "$(dirname "$0")/.."

PY=${PYTHON:-python3}
VM_TIMEOUT_S=${WELDEMU_VM_TIMEOUT_S:-3000}   # keeps the whole run well inside 90 minutes
HIL_PACKAGES=(qemu-system-x86 busybox-static cpio can-utils)   # and stress-ng, for test_determinism.py's CPU hog
# No .pytest_cache: the host's unit runs and the guest's HIL run share the tree.
PYTEST_ARGS=(-p no:cacheprovider)
HIL_ARGS=(--durations=15)   # each HIL test's time, for the guest time budget (docs/hil.md)

say() { echo "== test_all: $*"; }
is_root() { [ "$(id -u)" = 0 ]; }
on_ci() { [ "${CI:-}" = "true" ]; }
# pytest's closing line, with (default) or without (-q) its ==== frame
SUMMARY_RE='^(=+ )?([0-9]+ [a-z]+, )*[0-9]+ [a-z]+ in [0-9.]+s( \([0-9:]+\))?( =+)?$|^=+ no tests ran'

unit_pythons=()
while [ $# -gt 0 ]; do
    case $1 in
        --unit-python) [ $# -ge 2 ] || { say "--unit-python needs an interpreter"; exit 2; }
                       unit_pythons+=("$2"); shift 2 ;;
        *) say "unknown argument: $1 (usage: bash tools/test_all.sh [--unit-python PYTHON]...)"; exit 2 ;;
    esac
done

OUT=$(mktemp -d)
hil_pid=
# The HIL run is its own session (setsid): on an early exit its whole group goes, QEMU included.
trap '[ -n "$hil_pid" ] && kill -TERM -- "-$hil_pid" 2>/dev/null; rm -rf "$OUT"' EXIT
trap 'exit 130' INT
trap 'exit 143' TERM

say "installing weldemu and its test dependencies (constraints/test.txt)"
"$PY" -m pip install -q -c constraints/test.txt -e '.[test]' || { say "pip install failed"; exit 1; }
PYEXE=$("$PY" -c 'import sys; print(sys.executable)')  # a real interpreter path, not a shim
unit_pythons=("$PYEXE" "${unit_pythons[@]}")
[ ${#unit_pythons[@]} -gt 1 ] || unit_pythons+=("$PYEXE")
# WELDEMU_NO_C per run, set either way: an inherited value must not turn the C off in the others.
unit_no_c=()
for i in "${!unit_pythons[@]}"; do unit_no_c+=(0); done
unit_no_c[-1]=1

if is_root && command -v apt-get >/dev/null; then
    missing=()
    command -v qemu-system-x86_64 >/dev/null || missing+=(qemu-system-x86)
    [ -x /bin/busybox ] || missing+=(busybox-static)
    command -v cpio >/dev/null || missing+=(cpio)
    command -v candump >/dev/null || missing+=(can-utils)
    command -v stress-ng >/dev/null || missing+=(stress-ng)
    if [ ${#missing[@]} -gt 0 ]; then
        say "apt-get install ${missing[*]}"
        { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}"; } >"$OUT/apt.txt" 2>&1 \
            || { cat "$OUT/apt.txt"; say "apt-get install failed"; }
    fi
fi

vcan_usable() {
    "$PYEXE" -c 'import sys; sys.path.insert(0, "hil_tests"); from conftest import vcan_problem; sys.exit(vcan_problem() is not None)' 2>/dev/null
}
if ! vcan_usable && is_root && ip link add dev vcan0 type vcan 2>/dev/null; then
    ip link set vcan0 mtu 72 up
fi

hil_status=0
hil_cmd=()
if vcan_usable; then
    hil_where="on this kernel's vcan0"
    hil_cmd=("$PYEXE" -m pytest "${PYTEST_ARGS[@]}" "${HIL_ARGS[@]}" hil_tests)
elif command -v qemu-system-x86_64 >/dev/null && [ -x /bin/busybox ] && command -v cpio >/dev/null; then
    hil_where="inside a QEMU guest (no vcan0 here; tools/vcan_vm.py)"
    hil_cmd=("$PYEXE" tools/vcan_vm.py --timeout "$VM_TIMEOUT_S" -- "$PYEXE" -m pytest --color=no "${PYTEST_ARGS[@]}" "${HIL_ARGS[@]}" hil_tests)
elif on_ci; then
    say "CI: no vcan0 and no QEMU (${HIL_PACKAGES[*]}): the hil tests cannot run" | tee "$OUT/hil.txt"
    hil_status=1
else
    say "hil tests SKIPPED: no vcan0 and no QEMU; as root run: apt-get install ${HIL_PACKAGES[*]}" | tee "$OUT/hil.txt"
fi
if [ ${#hil_cmd[@]} -gt 0 ]; then
    say "hil tests $hil_where: started in the background, output when they end"
    hil_start=$SECONDS
    # From here on a missing vcan0 is a failure, not a skip.
    WELDEMU_HIL_REQUIRED=1 setsid "${hil_cmd[@]}" </dev/null >"$OUT/hil.txt" 2>&1 &
    hil_pid=$!
fi

unit_status=0
for i in "${!unit_pythons[@]}"; do
    run="WELDEMU_NO_C=${unit_no_c[$i]} ${unit_pythons[$i]}"
    say "unit tests: $run -m pytest tests"
    start=$SECONDS
    WELDEMU_NO_C=${unit_no_c[$i]} "${unit_pythons[$i]}" -m pytest -q "${PYTEST_ARGS[@]}" tests 2>&1 \
        | tee "$OUT/unit$i.txt"
    status=${PIPESTATUS[0]}
    say "unit tests ($run) ended after $((SECONDS - start)) s, exit $status"
    [ "$status" -eq 0 ] || unit_status=$status
done

if [ -n "$hil_pid" ]; then
    say "waiting for the hil tests"
    wait "$hil_pid"
    hil_status=$?
    hil_pid=
    say "hil tests $hil_where: output"
    cat "$OUT/hil.txt"
    say "hil tests ended after $((SECONDS - hil_start)) s, exit $hil_status"
fi

say "summary"
for i in "${!unit_pythons[@]}"; do
    summary=$(grep -E "$SUMMARY_RE" "$OUT/unit$i.txt" | tail -n 1)
    echo "unit (WELDEMU_NO_C=${unit_no_c[$i]} ${unit_pythons[$i]}): $summary"
done
echo "hil:  $(grep -E "$SUMMARY_RE|SKIPPED: no vcan0|cannot run" "$OUT/hil.txt" | tail -n 1)"
grep -hE '^(FAILED|ERROR) ' "$OUT"/unit*.txt "$OUT/hil.txt"
if [ "$unit_status" -ne 0 ] || [ "$hil_status" -ne 0 ]; then
    say "FAILED (unit exit $unit_status, hil exit $hil_status)"
    exit 1
fi
say "all passed"
