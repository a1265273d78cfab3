#!/usr/bin/env bash
# Prepares the QEMU guest that gives the vcan test suite a real vcan0 on
# machines whose own kernel has no CAN (see ../shared/docs/vcan-vm.md):
# installs qemu, a stock Debian kernel with the CAN modules and a static
# busybox if missing, then builds a small initramfs holding busybox, the
# modules and an /init that sets up vcan0 and runs a host command in a
# chroot of the host's (read-only, 9p-shared) filesystem.
#
# Prints nothing on success but the paths it wrote. Idempotent: the
# initramfs is rebuilt only when missing or older than this script.
#
#   VCAN_WORK   where to put the initramfs (default /tmp/armkit-vcan)
set -euo pipefail

WORK=${VCAN_WORK:-/tmp/armkit-vcan}
mkdir -p "$WORK"

need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
ls /boot/vmlinuz-* >/dev/null 2>&1 || need+=(linux-image-amd64)
[ -x /bin/busybox ] && /bin/busybox --list 2>/dev/null | grep -qx insmod || need+=(busybox-static)
command -v modinfo >/dev/null || need+=(kmod)
command -v cpio >/dev/null || need+=(cpio)
[ -x /sbin/ip ] || [ -x /usr/sbin/ip ] || [ -x /bin/ip ] || need+=(iproute2)
if [ ${#need[@]} -gt 0 ]; then
    if [ "$(id -u)" != 0 ]; then
        echo "vcan-setup: need root to install: ${need[*]}" >&2
        exit 1
    fi
    echo "vcan-setup: installing ${need[*]}" >&2
    apt-get update -qq >&2
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${need[@]}" >&2
fi

# The newest installed kernel; never hard-code the version.
KVER=$(ls /boot/vmlinuz-* | sed 's|/boot/vmlinuz-||' | sort -V | tail -n1)
KERNEL=/boot/vmlinuz-$KVER
INITRD=$WORK/initramfs-$KVER.cpio.gz
echo "$KERNEL" > "$WORK/kernel"
echo "$INITRD" > "$WORK/initrd"

if [ -f "$INITRD" ] && [ "$INITRD" -nt "$0" ]; then
    echo "$INITRD"
    exit 0
fi

ROOT=$(mktemp -d "$WORK/root.XXXXXX")
trap 'rm -rf "$ROOT"' EXIT
mkdir -p "$ROOT"/{bin,dev,proc,sys,host,mods}
cp /bin/busybox "$ROOT/bin/busybox"

# Modules in load order: each one's dependencies first.
ORDER=()
add_module() {
    local m=$1 d
    for seen in "${ORDER[@]:-}"; do [ "$seen" = "$m" ] && return 0; done
    for d in $(modinfo -k "$KVER" -F depends "$m" | tr ',' ' '); do
        add_module "$d"
    done
    ORDER+=("$m")
}
for m in can can-raw can-dev vcan virtio_ring virtio virtio_pci_modern_dev \
         virtio_pci_legacy_dev virtio_pci netfs fscache 9pnet 9pnet_virtio 9p; do
    # Some of these are built in on some kernels: skip those.
    if modinfo -k "$KVER" -n "$m" >/dev/null 2>&1; then
        path=$(modinfo -k "$KVER" -n "$m")
        [ "$path" = "(builtin)" ] || add_module "$m"
    fi
done
: > "$ROOT/mods/order"
for m in "${ORDER[@]}"; do
    path=$(modinfo -k "$KVER" -n "$m")
    [ "$path" = "(builtin)" ] && continue
    base=$(basename "$path")
    case "$base" in
        *.ko.xz)  xz -dc "$path" > "$ROOT/mods/${base%.xz}"; base=${base%.xz} ;;
        *.ko.zst) zstd -qdc "$path" > "$ROOT/mods/${base%.zst}"; base=${base%.zst} ;;
        *.ko.gz)  gzip -dc "$path" > "$ROOT/mods/${base%.gz}"; base=${base%.gz} ;;
        *)        cp "$path" "$ROOT/mods/$base" ;;
    esac
    echo "$base" >> "$ROOT/mods/order"
done

cat > "$ROOT/init" <<'INIT'
#!/bin/busybox sh
# armkit vcan guest: load CAN and 9p, mount the host, make vcan0, run the
# command named on the kernel command line (armkit.run=<script>) in a
# chroot of the host, print its exit status, power off.
/bin/busybox --install -s /bin
export PATH=/bin
mount -t proc proc /proc
mount -t sysfs sys /sys
mount -t devtmpfs dev /dev
for m in $(cat /mods/order); do
    insmod /mods/$m || echo "vcan-guest: insmod $m failed"
done
status=97
run=$(tr ' ' '\n' < /proc/cmdline | sed -n 's/^armkit.run=//p')
if mount -t 9p -o trans=virtio,version=9p2000.L,ro host /host; then
    mount --bind /proc /host/proc
    mount --bind /sys /host/sys
    mount --bind /dev /host/dev
    # A writable scratch directory for the tests (the share is read-only).
    mount -t tmpfs tmpfs /host/run
    PATH=/usr/sbin:/usr/bin:/sbin:/bin
    if chroot /host ip link add dev vcan0 type vcan && chroot /host ip link set up vcan0; then
        echo "vcan-guest: vcan0 up"
        chroot /host /usr/bin/env -i PATH=/usr/local/bin:/usr/bin:/bin:/usr/sbin:/sbin \
            HOME=/run TMPDIR=/run ARMKIT_VCAN_REQUIRED=1 RUST_BACKTRACE=1 /bin/sh "$run"
        status=$?
    else
        echo "vcan-guest: could not create vcan0"
        status=98
    fi
else
    echo "vcan-guest: could not mount the host share"
    status=99
fi
echo "VCAN-EXIT=$status"
sync
poweroff -f
INIT
chmod +x "$ROOT/init"
(cd "$ROOT" && find . | cpio -o -H newc --quiet | gzip -1) > "$INITRD.tmp"
mv "$INITRD.tmp" "$INITRD"
echo "$INITRD"
