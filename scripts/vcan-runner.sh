#!/usr/bin/env bash
# Cargo target runner that runs a test binary inside a QEMU guest with a
# real vcan0 (see ../shared/docs/vcan-vm.md and scripts/vcan-setup.sh):
#
#   CARGO_TARGET_X86_64_UNKNOWN_LINUX_GNU_RUNNER=$PWD/scripts/vcan-runner.sh \
#       cargo test -p backend-can --features vcan-tests --test vcan
#
# It relays the binary's output and exits with its status. For the vcan
# suite (binaries named vcan-*) it also fails when the libtest summary is
# missing, reports no passed test, or any test reports that it skipped.
# A guest that hangs is killed after VCAN_TIMEOUT seconds (default 900).
set -uo pipefail

if [ $# -lt 1 ]; then
    echo "usage: $0 <binary> [args...]" >&2
    exit 2
fi
HERE=$(cd "$(dirname "$0")" && pwd)
WORK=${VCAN_WORK:-/tmp/armkit-vcan}
"$HERE/vcan-setup.sh" >/dev/null || { echo "vcan-runner: vcan-setup.sh failed" >&2; exit 1; }
KERNEL=$(cat "$WORK/kernel")
INITRD=$(cat "$WORK/initrd")

bin=$(readlink -f "$1")
shift
name=$(basename "$bin")
script=$(mktemp "$WORK/run.XXXXXX.sh")
log=$(mktemp "$WORK/log.XXXXXX")
trap 'rm -f "$script" "$log"' EXIT
{
    printf 'cd %q || exit 96\n' "$PWD"
    printf 'exec %q' "$bin"
    for a in "$@"; do printf ' %q' "$a"; done
    printf '\n'
} > "$script"
chmod 644 "$script"

echo "vcan-runner: booting $(basename "$KERNEL") in QEMU for $name" >&2
timeout --kill-after=10 "${VCAN_TIMEOUT:-900}" qemu-system-x86_64 \
    -accel tcg -cpu max -smp 2 -m 1024 \
    -kernel "$KERNEL" -initrd "$INITRD" \
    -append "console=ttyS0 panic=-1 loglevel=3 edd=off armkit.run=$script" \
    -virtfs local,path=/,mount_tag=host,security_model=none,readonly=on,multidevs=remap \
    -nographic -no-reboot -nic none \
    < /dev/null 2>&1 | tr -d '\r' | tee "$log" | grep -v -e '^VCAN-EXIT=' -e '^vcan-guest: ' -e '^\[ *[0-9.]*\]'
qemu_status=${PIPESTATUS[0]}

status=$(sed -n 's/^VCAN-EXIT=\([0-9]*\)$/\1/p' "$log" | tail -n1)
if [ -z "$status" ]; then
    grep '^vcan-guest: ' "$log" >&2
    if [ "$qemu_status" = 124 ] || [ "$qemu_status" = 137 ]; then
        echo "vcan-runner: the guest did not finish within ${VCAN_TIMEOUT:-900} s" >&2
    else
        echo "vcan-runner: no exit status from the guest (qemu exited $qemu_status)" >&2
    fi
    exit 1
fi
grep '^vcan-guest: ' "$log" | grep -v 'vcan0 up' >&2 || true
if [ "$status" != 0 ]; then
    exit "$status"
fi
case "$name" in
    vcan-*)
        # Listing tests (cargo test -- --list) has no summary to check.
        for a in "$@"; do [ "$a" = "--list" ] && exit 0; done
        summary=$(grep -E '^test result: ' "$log" | tail -n1)
        passed=$(echo "$summary" | sed -n 's/.* \([0-9]*\) passed.*/\1/p')
        if [ -z "$summary" ] || [ -z "$passed" ] || [ "$passed" -eq 0 ]; then
            echo "vcan-runner: no vcan test ran (summary: '${summary:-none}')" >&2
            exit 1
        fi
        if grep -q 'VCAN-SKIPPED' "$log"; then
            echo "vcan-runner: a vcan test skipped inside the guest" >&2
            exit 1
        fi
        echo "vcan-runner: $passed vcan tests passed on a real vcan0" >&2
        ;;
esac
exit 0
